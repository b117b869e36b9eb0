"""The detector end to end: missing depth, wrong sizes, RGB-D models, world grasps; example 05."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from lgp_binpick.camera import DepthImage, project
from lgp_binpick.cell import load_cell
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.perception.detector import GraspDetector, shipped_checkpoint
from lgp_binpick.perception.grconvnet import GRConvNet, GRConvNetConfig
from lgp_binpick.perception.labels import GraspMaps, rasterise

ROOT = Path(__file__).resolve().parents[1]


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
            torch.from_numpy(a)[None, None]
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
    assert g.position[2] == pytest.approx(0.04 - 0.015, abs=1e-3)  # 15 mm below the seen surface
    assert g.width == pytest.approx(0.04, rel=0.1)
    assert 0.0 < res.missing_fraction < 0.2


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
