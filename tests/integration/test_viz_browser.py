"""The viewer in a real browser: headless Chromium (SwiftShader WebGL) loads the served page and the
exported static page; the arms must be visible in the screenshots (arm-coloured pixels), and must vanish
when their GUI toggles are off.

Skipped, with the reason, when no Chromium is installed (``.ci/run`` installs Debian's ``chromium``).
"""

from __future__ import annotations

import numpy as np
import pytest

from lgp_binpick import Workcell, viz
from lgp_binpick.problem_catalog import load_problem
from lgp_binpick.types import JointTrajectory
from lgp_binpick.viz.browser import Chromium, arm_shares, arms_hidden, color_mask, find_chromium
from lgp_binpick.viz.scene import ARM_COLORS

pytestmark = pytest.mark.skipif(find_chromium() is None, reason="no Chromium installed (apt-get install chromium); the real-browser viewer test needs it")


def quintic(q0, q1, duration: float, arms, n: int = 26) -> JointTrajectory:
    """Rest-to-rest quintic q0 -> q1 over ``duration`` [s]."""
    t = np.linspace(0.0, duration, n)
    s = t / duration
    h, hd = 10 * s**3 - 15 * s**4 + 6 * s**5, (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    hdd = (60 * s - 180 * s**2 + 120 * s**3) / duration**2
    dq = q1 - q0
    return JointTrajectory(tuple(arms), t, q0 + h[:, None] * dq, hd[:, None] * dq, hdd[:, None] * dq)


def two_motions(cell: Workcell):
    """Two rest-to-rest motions of both arms from home (quintic time laws of different durations)."""
    rng = np.random.default_rng(8)
    q1 = np.clip(cell.q_home + rng.uniform(-0.4, 0.4, cell.nq), cell.lower + 0.05, cell.upper - 0.05)
    return {"sampled": quintic(cell.q_home, q1, 2.0, (0, 1)), "optimised": quintic(cell.q_home, q1, 1.5, (0, 1))}


@pytest.fixture(scope="module")
def viewer():
    cell = Workcell.load("panda_dual")
    v = viz.Viewer(cell, load_problem("centred", seed=0), two_motions(cell), layout="side_by_side", port=0, clearance_samples=15)
    v.set_time(1.0)
    yield v
    v.close()


@pytest.fixture(scope="module")
def browser():
    with Chromium((1280, 800), timeout=90) as b:
        yield b


def both_copies(min_share: float = 0.002):
    return lambda im: min(arm_shares(im).values()) >= min_share


def test_served_side_by_side_view_shows_both_copies_of_the_arms(viewer, browser, tmp_path):
    browser.open(viewer.url)
    img = browser.screenshot(tmp_path / "served.png", until=both_copies())
    shares = arm_shares(img)
    assert shares["A"] >= 0.002 and shares["B"] >= 0.002, f"arm pixels {shares}: the arms are not visible"
    # side by side: copy B (offset along +y) appears to the right of copy A in this camera view
    xa = np.nonzero(color_mask(img, ARM_COLORS["A"]))[1].mean()
    xb = np.nonzero(color_mask(img, ARM_COLORS["B"]))[1].mean()
    assert xb > xa + 100
    # the GUI toggles hide the arms in the browser (the pixel test can fail)
    for a in viewer.workcell.arms:
        viewer.gui_arms[a.name].value = False
    img_off = browser.screenshot(tmp_path / "hidden.png", until=arms_hidden(), timeout=30)
    for a in viewer.workcell.arms:
        viewer.gui_arms[a.name].value = True
    assert max(arm_shares(img_off).values()) <= 2e-4, f"arm pixels {arm_shares(img_off)} with every arm hidden"


def test_exported_page_plays_without_python(viewer, browser, tmp_path):
    page = viewer.export(tmp_path / "motion.html", fps=5)
    viewer.close()  # nothing serves the scene any more: the page carries it
    browser.open(page.resolve().as_uri())
    img = browser.screenshot(tmp_path / "static.png", until=both_copies())
    shares = arm_shares(img)
    assert shares["A"] >= 0.0015 and shares["B"] >= 0.0015, f"arm pixels {shares} in the exported page"
