"""GR-ConvNet: generative residual grasp network (Kumra, Joshi, Sahin, IROS 2020, arXiv:1909.04810).

The published "GR-ConvNet3" structure, with the parameter names of the authors' state_dicts so that their
checkpoints load unchanged (see :mod:`lgp_binpick.perception.cornell`):

=====  ===============================  ===========  ======  ======  =======================
step   layer                            channels     kernel  stride  then
=====  ===============================  ===========  ======  ======  =======================
1      ``conv1`` Conv2d (pad 4)          N_in -> C    9       1       BN, ReLU
2      ``conv2`` Conv2d (pad 1)          C -> 2C      4       2       BN, ReLU
3      ``conv3`` Conv2d (pad 1)          2C -> 4C     4       2       BN, ReLU
4-8    ``res1..res5`` residual blocks    4C -> 4C     3       1       conv-BN-ReLU-conv-BN + x
9      ``conv4`` ConvTranspose2d         4C -> 2C     4       2       BN, ReLU (pad 1, out_pad 1)
10     ``conv5`` ConvTranspose2d         2C -> C      4       2       BN, ReLU (pad 2, out_pad 1)
11     ``conv6`` ConvTranspose2d         C -> C       9       1       (pad 4, linear)
12     heads ``pos/cos/sin/width_output`` C -> 1      2       1       linear
=====  ===============================  ===========  ======  ======  =======================

The network is fully convolutional; its output has the input's size when the side is a multiple of 4.
Outputs per pixel: grasp quality q, cos 2θ, sin 2θ and the opening width w normalised by half the input
side (GR-ConvNet's convention, see :mod:`lgp_binpick.perception.labels`).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn

from lgp_binpick.errors import InvalidInputError

log = logging.getLogger(__name__)

#: key of the architecture record in a checkpoint's safetensors metadata
ARCH_KEY = "lgp_binpick.grconvnet"

@contextmanager
def torch_threads(threads: int) -> Iterator[None]:
    """Run the block on ``threads`` torch CPU threads and give the process its own count back afterwards."""
    before = torch.get_num_threads()
    if threads != before:
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)


@dataclass(frozen=True)
class GRConvNetConfig:
    """Architecture of a GR-ConvNet.

    Attributes:
        channels: width C of the first layer (2C and 4C further down); the authors use 16 or 32.
        input_channels: 1 for depth only (default), 4 for RGB-D (order depth, R, G, B).
        input_size: side S of the square input [px]; a multiple of 4.
        dropout: dropout probability in front of each head during training (0 disables it).
    """

    channels: int = 16
    input_channels: int = 1
    input_size: int = 96
    dropout: float = 0.0

    def __post_init__(self):
        if self.channels < 1:
            raise InvalidInputError(f"channels must be >= 1, got {self.channels}")
        if self.input_channels not in (1, 4):
            raise InvalidInputError(
                f"input_channels must be 1 (depth) or 4 (RGB-D), got {self.input_channels}"
            )
        if self.input_size < 8 or self.input_size % 4:
            raise InvalidInputError(f"input_size must be a multiple of 4 and >= 8, got {self.input_size}")
        if not 0.0 <= self.dropout < 1.0:
            raise InvalidInputError(f"dropout must be in [0, 1), got {self.dropout}")


class ResidualBlock(nn.Module):
    """conv3x3 -> BN -> ReLU -> conv3x3 -> BN, plus the input (no ReLU after the sum)."""

    def __init__(self, channels: int):
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.bn1 = nn.BatchNorm2d(channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)
        self.bn2 = nn.BatchNorm2d(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.bn1(self.conv1(x)))
        return self.bn2(self.conv2(y)) + x


class GRConvNet(nn.Module):
    """GR-ConvNet3 with the authors' layer names.

    ``forward(x)`` takes (N, input_channels, S, S) and returns the four maps (pos, cos, sin, width), each
    (N, 1, S, S), linear (not clamped).
    """

    def __init__(self, config: GRConvNetConfig | None = None):
        super().__init__()
        self.config = config or GRConvNetConfig()
        c, n_in = self.config.channels, self.config.input_channels
        self.conv1 = nn.Conv2d(n_in, c, 9, stride=1, padding=4)
        self.bn1 = nn.BatchNorm2d(c)
        self.conv2 = nn.Conv2d(c, 2 * c, 4, stride=2, padding=1)
        self.bn2 = nn.BatchNorm2d(2 * c)
        self.conv3 = nn.Conv2d(2 * c, 4 * c, 4, stride=2, padding=1)
        self.bn3 = nn.BatchNorm2d(4 * c)
        self.res1 = ResidualBlock(4 * c)
        self.res2 = ResidualBlock(4 * c)
        self.res3 = ResidualBlock(4 * c)
        self.res4 = ResidualBlock(4 * c)
        self.res5 = ResidualBlock(4 * c)
        self.conv4 = nn.ConvTranspose2d(4 * c, 2 * c, 4, stride=2, padding=1, output_padding=1)
        self.bn4 = nn.BatchNorm2d(2 * c)
        self.conv5 = nn.ConvTranspose2d(2 * c, c, 4, stride=2, padding=2, output_padding=1)
        self.bn5 = nn.BatchNorm2d(c)
        self.conv6 = nn.ConvTranspose2d(c, c, 9, stride=1, padding=4)
        self.pos_output = nn.Conv2d(c, 1, 2)
        self.cos_output = nn.Conv2d(c, 1, 2)
        self.sin_output = nn.Conv2d(c, 1, 2)
        self.width_output = nn.Conv2d(c, 1, 2)
        p = self.config.dropout
        # Parameter-free, so the authors' state_dicts (which have none) still load.
        self.dropout_pos = nn.Dropout(p)
        self.dropout_cos = nn.Dropout(p)
        self.dropout_sin = nn.Dropout(p)
        self.dropout_wid = nn.Dropout(p)
        for m in self.modules():
            if isinstance(m, nn.Conv2d | nn.ConvTranspose2d):
                nn.init.xavier_uniform_(m.weight, gain=1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        if x.ndim != 4 or x.shape[1] != self.config.input_channels:
            raise InvalidInputError(
                f"GR-ConvNet input must be (N, {self.config.input_channels}, H, W), got {tuple(x.shape)}"
            )
        if x.shape[2] % 4 or x.shape[3] % 4:
            raise InvalidInputError(
                f"GR-ConvNet input sides must be multiples of 4, got {tuple(x.shape[2:])}"
            )
        x = torch.relu(self.bn1(self.conv1(x)))
        x = torch.relu(self.bn2(self.conv2(x)))
        x = torch.relu(self.bn3(self.conv3(x)))
        x = self.res5(self.res4(self.res3(self.res2(self.res1(x)))))
        x = torch.relu(self.bn4(self.conv4(x)))
        x = torch.relu(self.bn5(self.conv5(x)))
        x = self.conv6(x)
        return (
            self.pos_output(self.dropout_pos(x)),
            self.cos_output(self.dropout_cos(x)),
            self.sin_output(self.dropout_sin(x)),
            self.width_output(self.dropout_wid(x)),
        )


def expected_shapes(config: GRConvNetConfig) -> dict[str, tuple[int, ...]]:
    """The state_dict key -> tensor shape of a GR-ConvNet of ``config`` (the authors' names)."""
    c, n = config.channels, config.input_channels
    out: dict[str, tuple[int, ...]] = {}

    def bn(name: str, ch: int) -> None:
        for k in ("weight", "bias", "running_mean", "running_var"):
            out[f"{name}.{k}"] = (ch,)
        out[f"{name}.num_batches_tracked"] = ()

    out["conv1.weight"], out["conv1.bias"] = (c, n, 9, 9), (c,)
    bn("bn1", c)
    out["conv2.weight"], out["conv2.bias"] = (2 * c, c, 4, 4), (2 * c,)
    bn("bn2", 2 * c)
    out["conv3.weight"], out["conv3.bias"] = (4 * c, 2 * c, 4, 4), (4 * c,)
    bn("bn3", 4 * c)
    for i in range(1, 6):
        for j in (1, 2):
            out[f"res{i}.conv{j}.weight"], out[f"res{i}.conv{j}.bias"] = (4 * c, 4 * c, 3, 3), (4 * c,)
            bn(f"res{i}.bn{j}", 4 * c)
    out["conv4.weight"], out["conv4.bias"] = (4 * c, 2 * c, 4, 4), (2 * c,)  # transposed: (in, out, k, k)
    bn("bn4", 2 * c)
    out["conv5.weight"], out["conv5.bias"] = (2 * c, c, 4, 4), (c,)
    bn("bn5", c)
    out["conv6.weight"], out["conv6.bias"] = (c, c, 9, 9), (c,)
    for h in ("pos", "cos", "sin", "width"):
        out[f"{h}_output.weight"], out[f"{h}_output.bias"] = (1, c, 2, 2), (1,)
    return out


def infer_config(state: dict[str, torch.Tensor], input_size: int = 224) -> GRConvNetConfig:
    """The architecture a state_dict was saved from, checked tensor by tensor.

    Raises:
        InvalidInputError: the keys or shapes are not those of a GR-ConvNet3 (names the first mismatch).
    """
    if "conv1.weight" not in state:
        raise InvalidInputError("not a GR-ConvNet state_dict: no 'conv1.weight' tensor")
    w = state["conv1.weight"]
    if w.ndim != 4:
        raise InvalidInputError(f"not a GR-ConvNet state_dict: conv1.weight has shape {tuple(w.shape)}")
    config = GRConvNetConfig(channels=int(w.shape[0]), input_channels=int(w.shape[1]), input_size=input_size)
    check_state_dict(state, config)
    return config


def check_state_dict(state: dict[str, torch.Tensor], config: GRConvNetConfig) -> None:
    """Raise :class:`InvalidInputError` unless ``state`` has exactly the keys and shapes of ``config``."""
    want = expected_shapes(config)
    missing = sorted(set(want) - set(state))
    extra = sorted(set(state) - set(want))
    if missing or extra:
        raise InvalidInputError(
            f"checkpoint is not a GR-ConvNet3 with C={config.channels}, N_in={config.input_channels}: "
            f"missing {missing[:5]}{'...' if len(missing) > 5 else ''}, unexpected {extra[:5]}{'...' if len(extra) > 5 else ''}"
        )
    for k, shape in want.items():
        if tuple(state[k].shape) != shape:
            raise InvalidInputError(
                f"checkpoint tensor {k!r} has shape {tuple(state[k].shape)}; a GR-ConvNet3 with "
                f"C={config.channels}, N_in={config.input_channels} needs {shape}"
            )


def save_checkpoint(model: GRConvNet, path: str | Path, extra: dict | None = None) -> Path:
    """Write ``model`` as safetensors with its architecture (and ``extra``, JSON) in the metadata."""
    from safetensors.torch import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {ARCH_KEY: json.dumps(asdict(model.config))}
    if extra:
        meta["lgp_binpick.extra"] = json.dumps(extra)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    save_file(state, str(path), metadata=meta)
    return path


def load_checkpoint(path: str | Path) -> tuple[GRConvNet, dict]:
    """Load a checkpoint written by :func:`save_checkpoint` (in eval mode) and its ``extra`` record.

    Raises:
        InvalidInputError: the file is missing, not safetensors, or holds another architecture.
    """
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise InvalidInputError(f"checkpoint {path} does not exist")
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
            state = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
    except Exception as exc:  # safetensors raises its own error types
        raise InvalidInputError(f"{path} is not a safetensors checkpoint: {exc}") from exc
    if ARCH_KEY in meta:
        config = GRConvNetConfig(**json.loads(meta[ARCH_KEY]))
        check_state_dict(state, config)
    else:
        config = infer_config(state)
    model = GRConvNet(config)
    model.load_state_dict(state)
    model.eval()
    extra = json.loads(meta.get("lgp_binpick.extra", "{}"))
    return model, extra
