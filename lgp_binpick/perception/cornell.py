"""The authors' published GR-ConvNet weights (Cornell RGB-D, Kumra et al. 2020) as a second detector.

The weights are not part of this project: the user passes the path of a safetensors state_dict converted
from ``github.com/skumra/robotic-grasping`` (BSD 3-Clause, see the licence next to the file), e.g.
``../shared/reference/grconvnet/cornell-rgbd-grconvnet3-ch16-epoch30.safetensors``. Its parameter names are
those of :class:`~lgp_binpick.perception.grconvnet.GRConvNet`, so it loads into our class unchanged.

Preprocessing as the authors' code does it: a 224 x 224 crop at native resolution, input channels
(depth, R, G, B); depth [m] minus the crop's mean depth, clipped to [-1, 1]; RGB divided by 255 minus one
scalar (the mean over the crop's pixels and channels). Missing depth is inpainted first (their Cornell
training data were inpainted). The width output is read as a fraction of S/2 = 112 px (what the network
was trained on), not the 150 px the authors' post-processing uses.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.perception.grconvnet import GRConvNet, infer_config

log = logging.getLogger(__name__)

#: input side of the Cornell models [px]
CORNELL_INPUT_SIZE = 224


def load_cornell(path: str | Path) -> GRConvNet:
    """Load an authors' GR-ConvNet3 state_dict (safetensors) into :class:`GRConvNet`, in eval mode.

    Args:
        path: the safetensors file the user was given (never shipped with this project).

    Raises:
        InvalidInputError: the file is missing, not safetensors, or not a GR-ConvNet3 state_dict.
    """
    from safetensors.torch import load_file

    path = Path(path)
    if not path.is_file():
        raise InvalidInputError(
            f"GR-ConvNet weights {path} do not exist (pass the path of the authors' safetensors file)"
        )
    try:
        state = load_file(str(path))
    except Exception as exc:
        raise InvalidInputError(f"{path} is not a safetensors file: {exc}") from exc
    config = infer_config(state, input_size=CORNELL_INPUT_SIZE)
    model = GRConvNet(config)
    model.load_state_dict(state, strict=True)
    model.eval()
    log.info(
        "loaded authors' GR-ConvNet from %s (C=%d, N_in=%d)", path, config.channels, config.input_channels
    )
    return model


def preprocess_cornell(depth: np.ndarray, rgb: np.ndarray | None) -> torch.Tensor:
    """The authors' normalisation of a (S, S) depth crop [m] and optional (S, S, 3) uint8 RGB crop.

    Returns (1, 4, S, S) when ``rgb`` is given, (1, 1, S, S) otherwise. ``depth`` must be hole-free
    (see :func:`lgp_binpick.perception.postprocess.fill_missing`).
    """
    d = np.asarray(depth, np.float32)
    if d.ndim != 2 or not np.all(np.isfinite(d)):
        raise InvalidInputError(
            "Cornell preprocessing needs a finite 2-D depth crop (fill missing pixels first)"
        )
    chans = [np.clip(d - d.mean(), -1.0, 1.0)]
    if rgb is not None:
        c = np.asarray(rgb)
        if c.shape != d.shape + (3,):
            raise InvalidInputError(f"RGB crop has shape {c.shape}; the depth crop needs {d.shape + (3,)}")
        c = c.astype(np.float32) / 255.0
        c -= c.mean()
        chans.extend(np.moveaxis(c, -1, 0))
    return torch.from_numpy(np.stack(chans)[None].astype(np.float32))
