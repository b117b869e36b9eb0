"""The detector end to end: missing depth, wrong sizes, RGB-D models, world grasps; example 05."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from lgp_binpick.cell import load_cell
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.perception.detector import GraspDetector, shipped_checkpoint
from lgp_binpick.perception.grconvnet import GRConvNet, GRConvNetConfig
from lgp_binpick.perception.labels import GraspMaps, rasterise
from lgp_binpick.pinhole import DepthImage, project

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def cell():
    return load_cell("panda_dual")


class _MapsNet(GRConvNet):
    """A GR-ConvNet whose output is replaced by fixed maps (to test the decoding chain, not the weights)."""

    def __init__(self, maps: GraspMaps, n_in: int = 1):
        super().__init__(GRConvNetConfig(channels=2, input_channels=n_in, input_size=maps.quality.shape[0]))
        self.maps = maps

    def forward(self, x):
        super().forward(x)  # shape checks
        return tuple(
            torch.from_numpy(a)[None, None].expand(x.shape[0], 1, -1, -1)  # the same maps for every window
            for a in (self.maps.quality, self.maps.cos2, self.maps.sin2, self.maps.width)
        )


def test_detection_back_projects_to_the_labelled_world_grasp(cell):
    det0 = GraspDetector(_MapsNet(rasterise([], 96)), cell)
    crop = det0.crop
    p = np.array([0.47, 0.06, 0.04])  # grasp centre on a surface 40 mm above the table
    r, c, z = project(cell.camera, p)
    from lgp_binpick.perception.labels import GraspRect

    width_px = 0.04 * cell.camera.fy / float(z)  # 40 mm opening
    rect = crop.rect_to_input(GraspRect(float(r), float(c), math.radians(30), width_px, width_px / 2))
    det = GraspDetector(_MapsNet(rasterise([rect], 96)), cell)
    depth = np.full((cell.camera.height, cell.camera.width), float(z), np.float32)
    depth[::7, ::5] = np.nan  # missing pixels are filled, not read as depth
    depth[3::11, ::3] = 0.0
    res = det.detect(DepthImage(depth, cell.camera), k=3)
    assert res.success and len(res.grasps) == 1
    g = res.grasps[0]
    # image angle 30 deg with image-up = world +x and image-right = world -y: world yaw = 30 - 90 deg
    assert math.degrees(g.yaw) == pytest.approx(-60.0, abs=3.0)
    np.testing.assert_allclose(g.position[:2], p[:2], atol=0.004)  # about one input pixel (5 mm)
    assert g.position[2] == pytest.approx(0.04, abs=1e-3)  # flat surface: no visible thickness
    assert g.width == pytest.approx(0.04 - 0.02, abs=0.004)  # opening minus the finger clearances
    assert 0.0 < res.missing_fraction < 0.2


def test_windows_keep_each_grasp_from_the_window_nearest_it():
    """On the flat table's area (two windows at the trained scale) a network that sees one grasp in the
    middle of its input yields it in both windows, each nearest its own window's centre: two grasps. One at
    the input's right edge lies, from the first window, nearer the second window's centre: only the second
    window's copy is kept, where that window puts it in the image."""
    from lgp_binpick.perception.detector import training_window_m
    from lgp_binpick.perception.labels import GraspRect

    table = load_cell("panda_dual_table")
    depth = np.full((table.camera.height, table.camera.width), 1.0, np.float32)
    image = DepthImage(depth, table.camera)
    for col, kept in ((48.0, [0, 1]), (88.0, [1])):
        maps = rasterise([GraspRect(48.0, col, 0.3, 12.0, 6.0)], 96)
        det = GraspDetector(_MapsNet(maps), table, window_m=training_window_m("panda_dual"))
        assert len(det.windows) == 2 and det.crop == det.windows[0]
        res = det.detect(image, k=5)
        assert res.info["window_of"] == kept and len(res.grasps) == len(kept)
        for g, w in zip(res.grasps, (det.windows[i] for i in kept), strict=True):
            r, c = w.to_image(48.0, col)
            rg, cg, _ = project(table.camera, g.position)
            assert (float(rg), float(cg)) == (pytest.approx(float(r), abs=1.5), pytest.approx(float(c), abs=1.5))
    # the walled bin (the training size) keeps its one window
    assert len(GraspDetector(_MapsNet(maps), load_cell("panda_dual"), window_m=training_window_m()).windows) == 1


def test_bad_images(cell):
    det = GraspDetector(GRConvNet(GRConvNetConfig(channels=2, input_size=96)), cell)
    with pytest.raises(InvalidInputError, match="no valid pixel"):
        det.detect(DepthImage(np.full((cell.camera.height, cell.camera.width), np.nan), cell.camera))
    other = load_cell("panda_dual").camera
    small = type(other)(other.position, other.look_at, other.up, 160, 120, other.fovy_deg)
    with pytest.raises(InvalidInputError, match="shape"):
        det.detect(DepthImage(np.ones((120, 160)), small))
    rgbd = GraspDetector(GRConvNet(GRConvNetConfig(channels=2, input_channels=4, input_size=96)), cell)
    img = DepthImage(np.ones((cell.camera.height, cell.camera.width)), cell.camera)
    with pytest.raises(InvalidInputError, match="needs an RGB image"):
        rgbd.detect(img)
    rgb = np.zeros((cell.camera.height, cell.camera.width, 3), np.uint8)
    res = rgbd.detect(DepthImage(img.depth, cell.camera, rgb))
    assert res.maps.quality.shape == (96, 96)


@pytest.mark.skipif(not shipped_checkpoint().is_file(), reason="no shipped checkpoint in this build")
def test_example_05_runs_in_test_mode():
    env = dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "05_detect_grasps.py"), "--test"],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    png = Path(out.stdout.strip().splitlines()[-1].removeprefix("wrote "))
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _two_grasp_maps(cell, crop):
    """Network maps with two labelled grasps: ``a`` at quality 0.9, ``b`` slightly worse (0.855 at its centre)."""
    from lgp_binpick.perception.labels import GraspRect

    a, b = np.array([0.45, 0.05, 0.0]), np.array([0.55, -0.08, 0.0])
    rects = []
    for p in (a, b):
        r, c, _ = project(cell.camera, p)
        rects.append(crop.rect_to_input(GraspRect(float(r), float(c), 0.0, 28.0, 14.0)))
    maps = rasterise(rects, 96)
    q = maps.quality.copy()
    q[maps.quality > 0] = 0.9
    rb, cb = int(round(rects[1].row)), int(round(rects[1].col))
    q[rb - 3 : rb + 4, cb - 3 : cb + 4] *= 0.95  # b slightly worse than a
    maps = GraspMaps(q, maps.cos2, maps.sin2, maps.width)
    return a, b, maps


def test_prefer_top_ranks_near_best_grasps_by_height(cell):

    crop = GraspDetector(_MapsNet(rasterise([], 96)), cell).crop
    a, b, maps = _two_grasp_maps(cell, crop)
    depth = np.full((cell.camera.height, cell.camera.width), 1.0, np.float32)
    r, c, _ = project(cell.camera, b)
    depth[int(r) - 8 : int(r) + 9, int(c) - 8 : int(c) + 9] = 0.95  # b lies 5 cm higher
    img = DepthImage(depth, cell.camera)
    by_quality = GraspDetector(_MapsNet(maps), cell).detect(img, k=2).grasps
    by_height = GraspDetector(_MapsNet(maps), cell, prefer_top=0.1).detect(img, k=2).grasps
    assert by_quality[0].quality > by_quality[1].quality
    np.testing.assert_allclose(by_quality[0].position[:2], a[:2], atol=0.006)
    np.testing.assert_allclose(by_height[0].position[:2], b[:2], atol=0.006)
    with pytest.raises(InvalidInputError, match="prefer_top"):
        GraspDetector(_MapsNet(maps), cell, prefer_top=-1.0)


def test_gripper_check_ranks_reachable_grasps_first(cell):
    from lgp_binpick.perception.postprocess import GripperShape, gripper_collision, surface_heights
    from lgp_binpick.pinhole import backproject

    cam = cell.camera
    crop = GraspDetector(_MapsNet(rasterise([], 96)), cell).crop
    a, b, maps = _two_grasp_maps(cell, crop)
    rows, cols = np.indices((cam.height, cam.width))
    o = backproject(cam, rows, cols, np.zeros(rows.shape))
    v = backproject(cam, rows, cols, np.ones(rows.shape)) - o

    def depth_of(heights):  # depth [m] at which each pixel's ray reaches the given height [m]
        return ((heights - o[..., 2]) / v[..., 2]).astype(np.float32)

    flat = np.zeros(rows.shape)
    g_a = GraspDetector(_MapsNet(maps), cell).detect(DepthImage(depth_of(flat), cam), k=2).grasps[0]
    np.testing.assert_allclose(g_a.position[:2], a[:2], atol=0.006)
    # a 40 mm tall neighbour where a's +closing finger pad comes down
    closing = np.array([math.cos(g_a.yaw), math.sin(g_a.yaw)])
    pad = a[:2] + (g_a.width / 2 + 0.015 + 0.0076) * closing
    p0 = o + ((0.04 - o[..., 2]) / v[..., 2])[..., None] * v
    heights = np.where(np.linalg.norm(p0[..., :2] - pad, axis=-1) < 0.012, 0.04, 0.0)
    p1 = o + ((0.014 - o[..., 2]) / v[..., 2])[..., None] * v
    for p in (a, b):  # a 14 mm thick object under each grasp, narrower than the grasp
        on = np.linalg.norm(p1[..., :2] - p[:2], axis=-1) < 0.4 * g_a.width
        heights[on] = 0.014
    img = DepthImage(depth_of(heights), cam)
    plain = GraspDetector(_MapsNet(maps), cell).detect(img, k=2)
    checked = GraspDetector(_MapsNet(maps), cell, gripper=GripperShape()).detect(img, k=2)
    np.testing.assert_allclose(plain.grasps[0].position[:2], a[:2], atol=0.006)
    np.testing.assert_allclose(checked.grasps[0].position[:2], b[:2], atol=0.006)
    assert checked.info["gripper"][0] == "" and checked.info["gripper"][1].startswith("pad")
    hs = surface_heights(img.depth, cam)
    assert [gripper_collision(g, hs, cam).free for g in checked.grasps] == [True, False]


# ------------------------------------------------------------------------ the same grasps on any machine

#: settled bins the thread test detects in: (cell, seed, objects); the table cell is seen through two windows
_BINS = (("panda_dual", 0, 10), ("panda_dual", 1, 10), ("panda_dual", 2, 4), ("panda_dual_table", 0, 10))

#: run in a fresh process: the shipped detector on the saved images with ``threads`` torch threads (the
#: process itself set to the other count); prints each image's grasps and the thread counts seen
_DETECT = """
import json, sys
import numpy as np, torch
from lgp_binpick.pinhole import DepthImage
from lgp_binpick.cell import load_cell
from lgp_binpick.perception.detector import GraspDetector

threads, own = int(sys.argv[2]), 3 - int(sys.argv[2])
torch.set_num_threads(own)
seen = []
out = {}
images = np.load(sys.argv[1])
for key in images.files:
    cell = load_cell(key.split(":")[0])
    det = GraspDetector.from_checkpoint(cell, threads=threads)
    det.model.register_forward_pre_hook(lambda m, x: seen.append(torch.get_num_threads()))
    res = det.detect(DepthImage(images[key], cell.camera), k=30)
    out[key] = [[g.position.tolist(), g.yaw, g.width, g.quality, list(g.pixel)] for g in res.grasps]
    out[key + ":windows"] = res.info["window_of"]
print(json.dumps({"grasps": out, "in_forward": sorted(set(seen)), "after": torch.get_num_threads(), "own": own}))
"""


def _bin_images(path: Path) -> Path:
    """The depth images of :data:`_BINS` (settled in MuJoCo, cast by the cell's camera), saved to ``path``."""
    from lgp_binpick.commands.grasp_sim import render_bin_sim
    from lgp_binpick.problem import make_bin_problem

    images = {f"{c}:{s}:{n}": render_bin_sim(make_bin_problem("centred", c, seed=s, n_objects=n)).depth
              for c, s, n in _BINS}
    np.savez(path, **images)
    return path


@pytest.mark.skipif(not shipped_checkpoint().is_file(), reason="no shipped checkpoint in this build")
def test_fp32_grasps_are_the_same_on_one_and_two_threads(tmp_path):
    """The shipped detector (fp32, the default) on one and on two torch threads, each in a process of its own
    (torch's pool cannot be resized reliably in one process), finds the same grasps in the same order:
    positions, yaw, width, quality, pixel and window, bit for bit. Each pass runs on the detector's threads
    whatever the process's own count, which it gets back afterwards."""
    images = _bin_images(tmp_path / "bins.npz")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("OMP_NUM_THREADS", None)
    runs = {}
    for threads in (1, 2):
        p = subprocess.run([sys.executable, "-c", _DETECT, str(images), str(threads)], capture_output=True, text=True,
                           env=env, timeout=300)
        assert p.returncode == 0, p.stderr[-2000:]
        runs[threads] = json.loads(p.stdout.strip().splitlines()[-1])
        assert runs[threads]["in_forward"] == [threads]
        assert runs[threads]["after"] == runs[threads]["own"]
    one, two = runs[1]["grasps"], runs[2]["grasps"]
    assert one == two
    assert all(len(one[f"{c}:{s}:{n}"]) >= 3 for c, s, n in _BINS)  # real detections, not empty lists
    assert set(one["panda_dual_table:0:10:windows"]) == {0, 1}  # both windows of the batched pass contribute


def _network_maps(images: Path) -> list[GraspMaps]:
    det = GraspDetector.from_checkpoint(load_cell("panda_dual"))
    z = np.load(images)
    return [det.detect(DepthImage(z[k], det.cell.camera)).maps for k in z.files if k.startswith("panda_dual:")]


@pytest.mark.skipif(not shipped_checkpoint().is_file(), reason="no shipped checkpoint in this build")
def test_decoded_grasps_ignore_last_bit_differences_in_the_maps(tmp_path):
    """The shipped network's maps and the same maps with a relative error of 1e-6 (fp32 sums taken in another
    order: another kernel, thread count or CPU) decode to the same detections; without the rounding
    (steps 0) they do not, so the rounding is what keeps them."""
    from lgp_binpick.perception.postprocess import DecodeConfig, decode

    rng = np.random.default_rng(7)
    exact = DecodeConfig(k=30, quality_step=0.0, angle_step=0.0, width_step=0.0)
    differ = 0
    for m in _network_maps(_bin_images(tmp_path / "bins.npz")):
        noisy = GraspMaps(*(a * (1 + 1e-6 * rng.standard_normal(a.shape)).astype(np.float32)
                            for a in (m.quality, m.cos2, m.sin2, m.width)))
        dets = decode(m, DecodeConfig(k=30))
        assert len(dets) >= 3 and dets == decode(noisy, DecodeConfig(k=30))
        differ += decode(m, exact) != decode(noisy, exact)
    assert differ >= 1


def test_the_default_detector_is_fp32_and_never_asks_the_cpu(cell, monkeypatch):
    """The default detector runs plain fp32 (its maps are the network's own fp32 output) without consulting
    ``cpu_has_bf16``; bf16 runs only when asked for; other settings are refused, naming the valid ones."""
    from lgp_binpick.errors import UnknownNameError
    from lgp_binpick.perception import train

    def asked():
        raise AssertionError("the detector consulted cpu_has_bf16")

    monkeypatch.setattr(train, "cpu_has_bf16", asked)
    torch.manual_seed(0)
    model = GRConvNet(GRConvNetConfig(channels=4, input_size=96)).eval()
    det = GraspDetector(model, cell)
    assert (det.dtype, det.threads) == ("fp32", 1)
    depth = np.random.default_rng(0).uniform(0.9, 1.0, (cell.camera.height, cell.camera.width)).astype(np.float32)
    x, _ = det.input_tensor(DepthImage(depth, cell.camera))
    with torch.inference_mode():
        want = model(x)[0][0, 0].numpy()
    np.testing.assert_array_equal(det.predict_maps(x)[0].quality, want)
    half = GraspDetector(model, cell, dtype="bf16").predict_maps(x)[0].quality
    assert half.dtype == np.float32 and 0 < np.abs(half - want).max() < 0.1  # rounded to bf16, not fp32
    with pytest.raises(UnknownNameError, match="unknown dtype 'auto'; valid dtypes: bf16, fp32"):
        GraspDetector(model, cell, dtype="auto")
    for bad in (0, -1, 1.5):
        with pytest.raises(InvalidInputError, match="threads"):
            GraspDetector(model, cell, threads=bad)
