"""Screenshots of the viewer in a real browser: headless Chromium rendering WebGL in software (SwiftShader).

Used by the real-browser test and to make the README picture (``docs/viewer.png``), so that both come from
the same code. Chromium is found as ``$LGP_CHROMIUM`` or ``chromium`` / ``chromium-browser`` /
``google-chrome`` on the ``PATH``; Debian's ``chromium`` package works.
"""

from __future__ import annotations

import logging
import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from lgp_binpick.errors import LgpError

log = logging.getLogger(__name__)

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")

#: Flags that make headless Chromium render WebGL in software on a machine without a GPU or display.
CHROMIUM_FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)


class BrowserError(LgpError, RuntimeError):
    """Chromium is missing, failed or timed out (carries its last output lines)."""


def find_chromium() -> str | None:
    """Path of a Chromium executable, or None."""
    env = os.environ.get("LGP_CHROMIUM")
    if env:
        return env if Path(env).is_file() else shutil.which(env)
    for n in CHROMIUM_NAMES:
        p = shutil.which(n)
        if p:
            return p
    return None


def screenshot(url: str, path: str | Path, size: tuple[int, int] = (1280, 800), budget_ms: int = 1500,
               timeout: float = 120.0) -> Path:
    """Load ``url`` in headless Chromium and save a PNG of the page after ``budget_ms`` of virtual time.

    Virtual time advances as fast as the page lets it (one software-rendered frame at a time), so a small
    budget (1.5 s) is enough for viser to connect, receive the scene and draw it; larger budgets cost real
    seconds per virtual frame.

    Raises:
        BrowserError: no Chromium, a non-zero exit, no file written, or ``timeout`` [s] exceeded (the
            browser's whole process group is killed).
    """
    exe = find_chromium()
    if exe is None:
        raise BrowserError(f"no Chromium found (tried $LGP_CHROMIUM and {', '.join(CHROMIUM_NAMES)}); apt-get install chromium")
    out = Path(path).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.exists():
        out.unlink()
    with tempfile.TemporaryDirectory(prefix="lgp_chromium_") as profile:
        cmd = [exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}",
               f"--virtual-time-budget={int(budget_ms)}", f"--screenshot={out}", url]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            _, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired as exc:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
            raise BrowserError(f"chromium did not finish within {timeout} s loading {url}") from exc
        finally:
            if proc.poll() is None:  # pragma: no cover - defensive
                os.killpg(proc.pid, signal.SIGKILL)
    if proc.returncode != 0 or not out.is_file():
        tail = "\n".join(err.strip().splitlines()[-5:])
        raise BrowserError(f"chromium exited with {proc.returncode} and wrote no screenshot of {url}:\n{tail}")
    log.info("screenshot of %s -> %s", url, out)
    return out


def read_png(path: str | Path) -> np.ndarray:
    """RGB image (H, W, 3) uint8 of a PNG."""
    import imageio.v3 as iio

    img = np.asarray(iio.imread(path))
    return img[..., :3] if img.ndim == 3 else np.repeat(img[..., None], 3, axis=2)


def color_mask(image: np.ndarray, rgb, min_saturation: float = 0.25, max_hue_error_deg: float = 20.0) -> np.ndarray:
    """Pixels (H, W) bool whose hue is within ``max_hue_error_deg`` of ``rgb``'s and that are saturated
    (shaded, lit or fogged versions of one distinctive colour; greys and whites never match)."""
    def hue_sat(a):
        a = np.asarray(a, float) / 255.0
        mx, mn = a.max(-1), a.min(-1)
        d = mx - mn
        r, g, b = a[..., 0], a[..., 1], a[..., 2]
        with np.errstate(invalid="ignore", divide="ignore"):
            h = np.where(mx == r, ((g - b) / d) % 6, np.where(mx == g, (b - r) / d + 2, (r - g) / d + 4)) * 60.0
            s = np.where(mx > 0, d / mx, 0.0)
        return np.nan_to_num(h), s

    h, s = hue_sat(image)
    h0, _ = hue_sat(np.asarray(rgb, float)[None, :])
    dh = np.abs((h - float(h0[0]) + 180.0) % 360.0 - 180.0)
    return (s >= min_saturation) & (dh <= max_hue_error_deg)


def color_share(image: np.ndarray, rgb, **kwargs) -> float:
    """Share of the image's pixels in the colour family of ``rgb`` (see :func:`color_mask`)."""
    return float(color_mask(image, rgb, **kwargs).mean())
