"""Training GR-ConvNet on the synthetic bins of :mod:`lgp_binpick.perception.dataset`.

Loss (Kumra et al. 2020): the sum over the four maps (quality, cos 2θ, sin 2θ, width) of the smooth-L1
loss between prediction and the rasterised target. Adam. Each epoch sees every training sample once,
freshly augmented (noise, dropout, 90-degree rotations and flips). Validation per epoch: the loss and the
grasp-rectangle accuracy of the top-1 detection (IoU >= 0.25 with a labelled rectangle and angle within
30 degrees). The checkpoint with the best validation accuracy is kept. float32 by default on a fixed
number of threads (``TrainConfig.dtype``, ``threads``); bf16 autocast only when asked for.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from lgp_binpick.errors import InvalidInputError, LgpError
from lgp_binpick.perception import check_torch_settings
from lgp_binpick.perception.dataset import AugmentConfig, augment, load_dataset
from lgp_binpick.perception.grconvnet import GRConvNet, GRConvNetConfig, save_checkpoint
from lgp_binpick.perception.labels import GraspMaps, GraspRect, rasterise, rect_matches
from lgp_binpick.perception.postprocess import DecodeConfig, decode, normalise_depth

log = logging.getLogger(__name__)


def cpu_has_bf16() -> bool:
    """Whether the CPU computes bf16 natively (AVX512-BF16 or AMX-BF16 in /proc/cpuinfo): only for a
    warning where bf16 is asked for without it (it then runs emulated, slowly); it never chooses the dtype."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return "avx512_bf16" in flags or "amx_bf16" in flags


@dataclass(frozen=True)
class TrainConfig:
    """Training settings.

    Attributes:
        epochs: passes over the training set.
        batch_size: samples per step.
        lr: Adam learning rate (cosine-annealed to 5 % of it).
        channels: network width C.
        dropout: head dropout while training.
        val_fraction: share of the data held out for validation when no validation folder is given.
        seed: seed of the initial weights, the split, the shuffling and the augmentation.
        dtype: number format of the passes, ``fp32`` (default) or ``bf16`` autocast
            (:data:`~lgp_binpick.perception.DTYPES`; never chosen from the CPU).
        threads: torch CPU threads [-].
        max_batches: stop each epoch after this many batches (0: the whole set; for quick tests).
        pos_weight: extra loss weight of the labelled (quality 1) pixels; 0 gives the authors' plain loss.
    """

    epochs: int = 10
    batch_size: int = 8
    lr: float = 1e-3
    channels: int = 16
    dropout: float = 0.1
    val_fraction: float = 0.1
    seed: int = 0
    dtype: str = "fp32"
    threads: int = 1
    max_batches: int = 0
    pos_weight: float = 5.0
    augment: AugmentConfig = field(default_factory=AugmentConfig)

    def __post_init__(self):
        if self.epochs < 1 or self.batch_size < 1 or self.lr <= 0:
            raise InvalidInputError(
                f"epochs and batch_size must be >= 1 and lr > 0, got {self.epochs}, {self.batch_size}, {self.lr}"
            )
        check_torch_settings(self.threads, self.dtype)


@dataclass(frozen=True)
class EpochStats:
    """Metrics of one epoch: mean training loss, validation loss and grasp accuracy, wall time [s]."""

    epoch: int
    train_loss: float
    val_loss: float
    val_accuracy: float
    seconds: float


@dataclass(frozen=True)
class TrainResult:
    """Outcome of a training run."""

    success: bool
    checkpoint: Path | None
    epochs: tuple[EpochStats, ...]
    best_val_accuracy: float
    seconds: float
    dtype: str
    config: TrainConfig

    def record(self) -> dict:
        return {
            "best_val_accuracy": self.best_val_accuracy,
            "seconds": round(self.seconds, 1),
            "dtype": self.dtype,
            "epochs": [asdict(e) for e in self.epochs],
            "train_config": {k: v for k, v in asdict(self.config).items()},
        }


def _batch(depths: np.ndarray, rects: list[list[GraspRect]], idx, rng, aug: AugmentConfig | None):
    xs, ys = [], []
    s = depths.shape[1]
    for i in idx:
        d, r = (depths[i], rects[i]) if aug is None else augment(depths[i], rects[i], rng, aug)
        xs.append(normalise_depth(d)[None])
        ys.append(rasterise(r, s).stack())
    return torch.from_numpy(np.stack(xs)), torch.from_numpy(np.stack(ys))


def grasp_loss(out, y: torch.Tensor, pos_weight: float = 0.0) -> torch.Tensor:
    """Sum over the four maps of the smooth-L1 loss, each pixel weighted by ``1 + pos_weight * q_target``.

    ``pos_weight = 0`` is the authors' loss. Our labelled regions are small (a few pixels across), so the
    shipped model upweights them (see :class:`TrainConfig`).
    """
    w = 1.0 + pos_weight * y[:, :1]
    return sum(
        (w * F.smooth_l1_loss(o.float(), y[:, k : k + 1], reduction="none")).mean() for k, o in enumerate(out)
    )


def top1_accuracy(
    maps: list[GraspMaps], rects: list[list[GraspRect]], decode_config: DecodeConfig | None = None
) -> float:
    """Share of images whose top-1 detection matches a labelled rectangle (images without labels skipped)."""
    decode_config = decode_config or DecodeConfig(k=1)
    hits, n = 0, 0
    for m, truth in zip(maps, rects, strict=True):
        if not truth:
            continue
        n += 1
        det = decode(m, DecodeConfig(**{**decode_config.__dict__, "k": 1}))
        if det and rect_matches(det[0].rect, truth):
            hits += 1
    return hits / n if n else float("nan")


def predict(
    model: GRConvNet, depths: np.ndarray, batch_size: int = 32, dtype: str = "fp32"
) -> tuple[list[GraspMaps], float]:
    """Raw maps for depth crops (N, S, S) [m], and the mean loss-free forward time per image [s]."""
    model.eval()
    out, t = [], 0.0
    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=dtype == "bf16"):
        for i in range(0, len(depths), batch_size):
            x = torch.from_numpy(np.stack([normalise_depth(d)[None] for d in depths[i : i + batch_size]]))
            t0 = time.perf_counter()
            o = [a.float().numpy() for a in model(x)]
            t += time.perf_counter() - t0
            out.extend(GraspMaps(o[0][k, 0], o[1][k, 0], o[2][k, 0], o[3][k, 0]) for k in range(len(x)))
    return out, t / max(len(depths), 1)


def evaluate_split(
    model: GRConvNet, depths: np.ndarray, rects: list[list[GraspRect]], dtype: str = "fp32"
) -> tuple[float, float]:
    """Validation loss and top-1 grasp accuracy."""
    maps, _ = predict(model, depths, dtype=dtype)
    s = depths.shape[1]
    losses = []
    for m, r in zip(maps, rects, strict=True):
        y = torch.from_numpy(rasterise(r, s).stack())[None]
        out = [torch.from_numpy(a)[None, None] for a in (m.quality, m.cos2, m.sin2, m.width)]
        losses.append(float(grasp_loss(out, y)))
    return float(np.mean(losses)), top1_accuracy(maps, rects)


def train(
    data: str | Path,
    out: str | Path,
    config: TrainConfig = TrainConfig(),
    val_data: str | Path | None = None,
    progress: bool = True,
    extra: dict | None = None,
    init: str | Path | None = None,
) -> TrainResult:
    """Train a depth-only GR-ConvNet on a dataset folder and write the best checkpoint to ``out``.

    Args:
        init: checkpoint to start from (continued training / fine-tuning) instead of fresh weights
            drawn from ``config.seed``; its architecture must match the data (depth only, same input
            size, ``config.channels``). The optimiser and learning-rate schedule start afresh.

    The process's torch thread count and global random state are left as they were: training sets
    ``config.threads`` and seeds torch for itself only (a thread count left at 1 changed the detector's
    float sums, and with them a later episode's grasps, in the test suite).
    """
    threads = torch.get_num_threads()
    try:
        with torch.random.fork_rng(devices=[]):
            return _train(data, out, config, val_data, progress, extra, init)
    finally:
        torch.set_num_threads(threads)


def _training_window(manifest: dict, size: int) -> tuple[str | None, float | None]:
    """The cell a dataset was rendered in (its manifest's ``config.cell``) and the width [m at the table] of
    the window its images show (:func:`~lgp_binpick.perception.detector.training_window_m`), for the
    checkpoint's record: :meth:`GraspDetector.from_checkpoint` shows the network bins at that scale. (None,
    None) when the manifest names no cell, or a cell file that cannot be read any more."""
    from lgp_binpick.perception.detector import training_window_m

    cell = (manifest.get("config") or {}).get("cell")
    if cell is None:
        return None, None
    try:
        return str(cell), training_window_m(str(cell), size)
    except LgpError as exc:  # an unknown cell name, a cell file gone or malformed
        log.warning("the checkpoint will not record its training window: %s", exc)
        return str(cell), None


def _train(data, out, config, val_data, progress, extra, init) -> TrainResult:
    from tqdm import tqdm

    t_start = time.perf_counter()
    torch.manual_seed(config.seed)
    torch.set_num_threads(config.threads)
    rng = np.random.default_rng(config.seed)
    depths, rects, manifest = load_dataset(data)
    if val_data is not None:
        vd, vr, _ = load_dataset(val_data)
        td, tr = depths, rects
    else:
        perm = rng.permutation(len(depths))
        nv = max(1, int(round(config.val_fraction * len(depths))))
        vi, ti = perm[:nv], perm[nv:]
        vd, vr = depths[vi], [rects[i] for i in vi]
        td, tr = depths[ti], [rects[i] for i in ti]
    if len(td) == 0:
        raise InvalidInputError(f"dataset {data} has no training samples after the validation split")
    size = depths.shape[1]
    cell, window_m = _training_window(manifest, size)
    arch = GRConvNetConfig(
        channels=config.channels, input_channels=1, input_size=size, dropout=config.dropout
    )
    model = GRConvNet(arch)
    if init is not None:
        from lgp_binpick.perception.grconvnet import load_checkpoint

        start, _ = load_checkpoint(init)
        sc = start.config
        if (sc.channels, sc.input_channels, sc.input_size) != (arch.channels, 1, size):
            raise InvalidInputError(
                f"--init checkpoint {init} is a GR-ConvNet with C={sc.channels}, N_in={sc.input_channels}, "
                f"input {sc.input_size}; training here needs C={arch.channels}, N_in=1, input {size}"
            )
        model.load_state_dict(start.state_dict())
        log.info("initialised from %s", init)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    n_batches = math.ceil(len(td) / config.batch_size)
    if config.max_batches:
        n_batches = min(n_batches, config.max_batches)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(
        opt, T_max=config.epochs * n_batches, eta_min=0.05 * config.lr
    )
    bf16 = config.dtype == "bf16"
    if bf16 and not cpu_has_bf16():
        log.warning("dtype bf16 on a CPU without native bf16 (AVX512-BF16 or AMX): emulated, slow")
    stats: list[EpochStats] = []
    best, best_path = -1.0, None
    out = Path(out)
    for epoch in range(1, config.epochs + 1):
        t0 = time.perf_counter()
        model.train()
        perm = rng.permutation(len(td))
        losses = []
        bar = tqdm(
            range(n_batches),
            desc=f"epoch {epoch}/{config.epochs}",
            disable=not progress,
            unit="batch",
            leave=False,
        )
        for b in bar:
            x, y = _batch(
                td, tr, perm[b * config.batch_size : (b + 1) * config.batch_size], rng, config.augment
            )
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                o = model(x)
            loss = grasp_loss(o, y, config.pos_weight)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            losses.append(float(loss.detach()))
            bar.set_postfix(loss=f"{np.mean(losses[-20:]):.4f}")
        vl, va = evaluate_split(model, vd, vr, config.dtype)
        st = EpochStats(epoch, float(np.mean(losses)), vl, va, time.perf_counter() - t0)
        stats.append(st)
        msg = f"epoch {epoch}: train loss {st.train_loss:.4f}, val loss {vl:.4f}, val grasp accuracy {va:.3f} ({st.seconds:.0f} s)"
        log.info(msg)
        if progress:
            tqdm.write(msg)
        if va > best or best_path is None:
            best = va
            rec = {
                "epoch": epoch,
                "val_accuracy": va,
                "val_loss": vl,
                "data": str(data),
                "data_seed": manifest.get("seed"),
                "cell": cell,
                "window_m": window_m,
                **(extra or {}),
            }
            best_path = save_checkpoint(model.eval(), out, extra=rec)
    return TrainResult(True, best_path, tuple(stats), best, time.perf_counter() - t_start, config.dtype, config)
