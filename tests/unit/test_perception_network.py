"""GR-ConvNet: published layer structure, output shapes, checkpoints, and the authors' weights."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.perception.grconvnet import (
    GRConvNet,
    GRConvNetConfig,
    expected_shapes,
    load_checkpoint,
    save_checkpoint,
)

# ../shared next to the repository root (LGP_BINPICK_SHARED overrides it, e.g. from a git worktree)
SHARED = Path(os.environ.get("LGP_BINPICK_SHARED", Path(__file__).resolve().parents[2].parent / "shared"))
CORNELL = SHARED / "reference" / "grconvnet" / "cornell-rgbd-grconvnet3-ch16-epoch30.safetensors"


def test_layer_structure_is_grconvnet3():
    net = GRConvNet(GRConvNetConfig(channels=16, input_channels=4, input_size=224))
    c = 16
    # (module, type, in, out, kernel, stride, padding)
    spec = [
        ("conv1", nn.Conv2d, 4, c, 9, 1, 4),
        ("conv2", nn.Conv2d, c, 2 * c, 4, 2, 1),
        ("conv3", nn.Conv2d, 2 * c, 4 * c, 4, 2, 1),
        ("conv4", nn.ConvTranspose2d, 4 * c, 2 * c, 4, 2, 1),
        ("conv5", nn.ConvTranspose2d, 2 * c, c, 4, 2, 2),
        ("conv6", nn.ConvTranspose2d, c, c, 9, 1, 4),
    ] + [(f"{h}_output", nn.Conv2d, c, 1, 2, 1, 0) for h in ("pos", "cos", "sin", "width")]
    for name, typ, cin, cout, k, s, p in spec:
        m = getattr(net, name)
        assert type(m) is typ, name
        assert (m.in_channels, m.out_channels, m.kernel_size, m.stride, m.padding) == (
            cin,
            cout,
            (k, k),
            (s, s),
            (p, p),
        ), name
    assert net.conv4.output_padding == (1, 1) and net.conv5.output_padding == (1, 1)
    for i in range(1, 6):
        blk = getattr(net, f"res{i}")
        assert blk.conv1.in_channels == blk.conv2.out_channels == 4 * c
        assert blk.conv1.kernel_size == (3, 3)
    state = net.state_dict()
    assert {k: tuple(v.shape) for k, v in state.items()} == expected_shapes(net.config)
    assert len(state) == 115  # as in the authors' file
    n_params = sum(p.numel() for p in net.parameters())
    assert n_params == 479_156  # the authors' C=16 RGB-D count (README of the reference weights)


@pytest.mark.parametrize("channels,n_in,size", [(8, 1, 96), (16, 4, 64), (4, 1, 100)])
def test_output_shapes(channels, n_in, size):
    net = GRConvNet(GRConvNetConfig(channels=channels, input_channels=n_in, input_size=size)).eval()
    with torch.inference_mode():
        out = net(torch.zeros(2, n_in, size, size))
    assert len(out) == 4
    assert all(tuple(o.shape) == (2, 1, size, size) for o in out)


def test_residual_block_adds_input():
    net = GRConvNet(GRConvNetConfig(channels=4)).eval()
    blk = net.res1
    with torch.no_grad():
        for p in blk.bn2.parameters():
            p.zero_()  # bn2 output = 0 (weight and bias zero) -> block is the identity
    x = torch.randn(1, 16, 8, 8, generator=torch.Generator().manual_seed(0))
    assert torch.equal(blk(x), x)


def test_bad_inputs():
    with pytest.raises(InvalidInputError, match="multiple of 4"):
        GRConvNetConfig(input_size=98)
    with pytest.raises(InvalidInputError, match="input_channels"):
        GRConvNetConfig(input_channels=3)
    net = GRConvNet(GRConvNetConfig(channels=4))
    with pytest.raises(InvalidInputError, match=r"\(N, 1, H, W\)"):
        net(torch.zeros(1, 4, 32, 32))
    with pytest.raises(InvalidInputError, match="multiples of 4"):
        net(torch.zeros(1, 1, 30, 32))


def test_checkpoint_round_trip_and_wrong_architecture(tmp_path):
    torch.manual_seed(0)
    net = GRConvNet(GRConvNetConfig(channels=4, input_size=32)).eval()
    path = save_checkpoint(net, tmp_path / "a.safetensors", extra={"seed": 3})
    loaded, extra = load_checkpoint(path)
    assert extra == {"seed": 3} and loaded.config == net.config
    x = torch.randn(1, 1, 32, 32)
    with torch.inference_mode():
        assert all(torch.equal(a, b) for a, b in zip(net(x), loaded(x), strict=True))
    # a state_dict of another architecture (a plain conv net) is refused with the offending key named
    from safetensors.torch import save_file

    save_file(
        {"conv1.weight": torch.zeros(4, 1, 3, 3), "fc.weight": torch.zeros(2, 2)},
        str(tmp_path / "b.safetensors"),
    )
    with pytest.raises(InvalidInputError, match="not a GR-ConvNet3"):
        load_checkpoint(tmp_path / "b.safetensors")
    with pytest.raises(InvalidInputError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.safetensors")
    (tmp_path / "c.safetensors").write_bytes(b"not a checkpoint")
    with pytest.raises(InvalidInputError, match="not a safetensors"):
        load_checkpoint(tmp_path / "c.safetensors")


def _fixed_input(size: int = 64) -> torch.Tensor:
    r, c = np.mgrid[0:size, 0:size] / size
    x = np.stack(
        [0.05 * np.sin(6 * r) * np.cos(4 * c), np.cos(3 * r + c) * 0.3, 0.2 * r - 0.1, 0.2 * c * r - 0.05]
    )
    return torch.from_numpy(x[None].astype(np.float32))


@pytest.mark.skipif(not CORNELL.is_file(), reason=f"authors' GR-ConvNet weights not found at {CORNELL}")
def test_authors_weights_load_and_reproduce_recorded_outputs():
    from safetensors.torch import load_file

    from lgp_binpick.perception.cornell import load_cornell

    state = load_file(str(CORNELL))
    net = load_cornell(CORNELL)
    assert net.config.channels == 16 and net.config.input_channels == 4
    # every key and shape matches exactly (strict load), and the tensors are the file's
    ours = net.state_dict()
    assert set(ours) == set(state)
    assert all(torch.equal(ours[k], state[k]) for k in state)
    x = _fixed_input()
    with torch.inference_mode():
        out1 = net(x)
        out2 = net(x)
    assert all(torch.equal(a, b) for a, b in zip(out1, out2, strict=True))  # deterministic (eval-mode BN)
    # Values recorded once from this load (torch 2.13 CPU) for the fixed analytic input above; they are a
    # regression record of our load, not an independent truth. The reference README reports that a
    # model rebuilt from the same facts matched the authors' class bit for bit.
    recorded = {  # head: (mean, value at (10, 20), value at (40, 33))
        "pos": (0.13866236583453428, 0.03884366899728775, 0.11506231129169464),
        "cos": (0.8227508637573919, 0.9926254749298096, 0.8772051334381104),
        "sin": (-0.03392709949622841, 0.009818637743592262, -0.02140338346362114),
        "width": (0.09413730872802262, 0.015408448874950409, 0.07182160764932632),
    }
    for o, (mean, a, b) in zip(out1, recorded.values(), strict=True):
        o = o[0, 0].double()
        np.testing.assert_allclose(
            [float(o.mean()), float(o[10, 20]), float(o[40, 33])], [mean, a, b], atol=2e-5
        )
    # refused as our depth-only detector's checkpoint (another input layout, no training record)
    from lgp_binpick.cell import load_cell
    from lgp_binpick.perception.detector import GraspDetector

    with pytest.raises(InvalidInputError, match="not a checkpoint of our depth-only detector"):
        GraspDetector.from_checkpoint(load_cell("panda_dual"), CORNELL)
    # cos head bias the README quotes (0.88): background angle target is 0 -> cos 2θ = 1
    assert abs(float(state["cos_output.bias"]) - 0.88) < 0.01
