"""Training: a short run on a small generated set lowers the loss; the shipped checkpoint."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from lgp_binpick.perception.dataset import AugmentConfig, DatasetConfig, write_dataset
from lgp_binpick.perception.grconvnet import load_checkpoint
from lgp_binpick.perception.postprocess import BinCrop
from lgp_binpick.perception.train import TrainConfig, grasp_loss, train


def test_short_training_lowers_the_loss(tmp_path):
    write_dataset(
        tmp_path / "d", 6, seed=11, config=DatasetConfig(min_objects=4, max_objects=6), progress=False
    )
    cfg = TrainConfig(
        epochs=4,
        batch_size=1,
        channels=4,
        lr=1e-2,
        val_fraction=0.2,
        seed=0,
        dtype="fp32",
        threads=1,
        augment=AugmentConfig(rotate=False),
    )
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        rng_state = torch.random.get_rng_state()
        res = train(tmp_path / "d", tmp_path / "c.safetensors", cfg, progress=False)
        # the process's thread count and torch's global random state as they were (training used 1 thread)
        assert torch.get_num_threads() == 2 and torch.equal(torch.random.get_rng_state(), rng_state)
    finally:
        torch.set_num_threads(before)
    assert res.success and res.checkpoint.is_file() and len(res.epochs) == 4
    losses = [e.train_loss for e in res.epochs]
    # mean training loss (same weighting, training mode) of the last epoch against the first
    assert losses[-1] < 0.5 * losses[0], losses
    model, extra = load_checkpoint(res.checkpoint)
    assert extra["epoch"] in range(1, 5) and model.config.channels == 4
    assert all(np.isfinite([e.val_loss for e in res.epochs]))
    # the record names the cell the images were rendered in and the width of their window, and a detector
    # from the checkpoint sees a wider area through windows of that width (one window on the cell itself)
    from lgp_binpick.cell import load_cell
    from lgp_binpick.perception.detector import GraspDetector

    dual, table = load_cell("panda_dual"), load_cell("panda_dual_table")
    cam = dual.camera
    side = BinCrop.around_bin(dual, 96).side
    assert extra["cell"] == "panda_dual"
    assert extra["window_m"] == pytest.approx(side * (cam.position[2] - dual.table_top) / cam.K[1, 1])
    assert len(GraspDetector.from_checkpoint(dual, res.checkpoint).windows) == 1
    wide = GraspDetector.from_checkpoint(table, res.checkpoint).windows
    assert len(wide) == 2 and all(w.side == pytest.approx(side, abs=1) for w in wide)
    assert len(GraspDetector.from_checkpoint(table, res.checkpoint, window_m=None).windows) == 1


def test_a_dataset_whose_cell_cannot_be_read_records_no_training_window(tmp_path, caplog):
    from lgp_binpick.perception.train import _training_window

    gone = str(tmp_path / "gone.toml")
    with caplog.at_level("WARNING"):
        assert _training_window({"config": {"cell": gone}}, 96) == (gone, None)
    assert "training window" in caplog.text and "gone.toml" in caplog.text
    assert _training_window({"config": {}}, 96) == (None, None)


def test_positive_weight_only_scales_labelled_pixels():
    y = torch.zeros(1, 4, 8, 8)
    y[0, 0, 2:4, 2:4] = 1.0
    out = [torch.full((1, 1, 8, 8), 0.5) for _ in range(4)]
    l0, l5 = grasp_loss(out, y, 0.0), grasp_loss(out, y, 5.0)
    # smooth-L1(0.5) = 0.125 everywhere; 4 of 64 pixels weighted 6 instead of 1 in each map
    assert float(l0) == pytest.approx(4 * 0.125)
    assert float(l5) == pytest.approx(4 * 0.125 * (60 + 4 * 6) / 64)


ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "lgp_binpick" / "data" / "grconvnet_d_c16_s96.safetensors"


@pytest.mark.skipif(not SHIPPED.is_file(), reason="no shipped checkpoint in this build")
def test_shipped_checkpoint_reaches_its_recorded_accuracy():
    from lgp_binpick.cell import load_cell
    from lgp_binpick.perception.detector import GraspDetector
    from lgp_binpick.perception.evaluate import EvalConfig, evaluate

    record = json.loads(SHIPPED.with_suffix(".json").read_text())
    check = record[
        "test_check"
    ]  # from `lgp-binpick eval-grasp --source raycast ... --per-bin` (command inside)
    model, _ = load_checkpoint(SHIPPED)
    assert model.config.input_channels == 1 and model.config.input_size == 96
    det = GraspDetector(model, load_cell("panda_dual"))
    res = evaluate(det, EvalConfig(bins=check["bins"], seed=check["seed"], execute=False), progress=False)
    got = [b["correct"] for b in res.per_bin]
    want = [b["correct"] for b in check["per_bin"]]
    # the same held-out bins (seeds never used in training) give the recorded top-1 results, within one bin
    assert sum(a != b for a, b in zip(got, want, strict=True)) <= 1, (got, want)
    assert abs(res.grasp_accuracy - check["grasp_accuracy"]) <= 1.0 / check["bins"] + 1e-9
