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


class Chromium:
    """A headless Chromium driven through its DevTools protocol (a websocket); a context manager.

    Chromium runs with :data:`CHROMIUM_FLAGS`. :meth:`screenshot` polls real-time screenshots until a
    condition on the image holds (for example: the arms have appeared). Polling replaces
    ``--virtual-time-budget``, whose budget is spent one software-rendered frame at a time and took more than
    120 s on a loaded 2-core machine. The browser's whole process group is killed on exit.

    Args:
        size: window size [px].
        timeout: default time limit of a screenshot [s].

    Raises:
        BrowserError: no Chromium, or it did not start.
    """

    def __init__(self, size: tuple[int, int] = (1280, 800), timeout: float = 60.0):
        self.size = (int(size[0]), int(size[1]))
        self.timeout = float(timeout)
        self.exe = find_chromium()
        if self.exe is None:
            raise BrowserError(f"no Chromium found (tried $LGP_CHROMIUM and {', '.join(CHROMIUM_NAMES)}); apt-get install chromium")
        self._proc = None
        self._ws = None
        self._ids = iter(range(1, 1 << 30))

    def __enter__(self) -> Chromium:
        import json
        import threading
        import urllib.request

        from websockets.sync.client import connect

        self._profile = tempfile.TemporaryDirectory(prefix="lgp_chromium_")
        cmd = [self.exe, *CHROMIUM_FLAGS, f"--user-data-dir={self._profile.name}", f"--window-size={self.size[0]},{self.size[1]}",
               "--remote-debugging-port=0", "--remote-allow-origins=*", "about:blank"]
        self._proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
        self._lines: list[str] = []
        ready = threading.Event()

        def drain():  # keep reading stderr so that Chromium never blocks on a full pipe
            for line in self._proc.stderr:
                self._lines.append(line)
                if "DevTools listening on" in line:
                    ready.set()

        self._reader = threading.Thread(target=drain, daemon=True)
        self._reader.start()
        try:
            if not ready.wait(30.0):
                raise BrowserError("chromium did not start its DevTools endpoint:\n" + "".join(self._lines[-5:]))
            ws_browser = next(ln for ln in self._lines if "DevTools listening on" in ln).split("listening on", 1)[1].strip()
            host = ws_browser.split("//", 1)[1].split("/", 1)[0]
            with urllib.request.urlopen(f"http://{host}/json/list", timeout=10) as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
            if not pages:
                raise BrowserError("chromium opened no page")
            self._ws = connect(pages[0]["webSocketDebuggerUrl"], max_size=64 * 2**20, open_timeout=10)
            self.call("Page.enable")
            self.call("Emulation.setDeviceMetricsOverride", width=self.size[0], height=self.size[1], deviceScaleFactor=1, mobile=False)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        if self._ws is not None:
            try:
                self._ws.close()
            except Exception:  # pragma: no cover - the browser may already be gone
                pass
            self._ws = None
        if self._proc is not None:
            if self._proc.poll() is None:
                os.killpg(self._proc.pid, signal.SIGKILL)
            self._proc.wait()
            self._reader.join(timeout=5)
            self._proc = None
            self._profile.cleanup()

    def call(self, method: str, **params) -> dict:
        """One DevTools protocol command; returns its result."""
        import json

        i = next(self._ids)
        self._ws.send(json.dumps({"id": i, "method": method, "params": params}))
        while True:
            msg = json.loads(self._ws.recv(timeout=60))
            if msg.get("id") == i:
                if "error" in msg:
                    raise BrowserError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def open(self, url: str) -> None:
        """Navigate to ``url`` (``http://...`` of a served viewer, ``file://...`` of an exported page)."""
        self.call("Page.navigate", url=url)

    def screenshot(self, path: str | Path, until=None, timeout: float | None = None, interval: float = 1.0) -> np.ndarray:
        """Take a screenshot every ``interval`` [s] until ``until(image)`` holds or ``timeout`` [s] passes
        (then the last one is kept; nothing raises); save it as PNG at ``path`` and return it (H, W, 3)."""
        import base64
        import time

        out = Path(path).resolve()
        out.parent.mkdir(parents=True, exist_ok=True)
        limit = self.timeout if timeout is None else float(timeout)
        t0 = time.monotonic()
        while True:
            time.sleep(interval)
            out.write_bytes(base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"]))
            img = read_png(out)
            if until is None or until(img) or time.monotonic() - t0 > limit:
                log.info("screenshot after %.1f s -> %s", time.monotonic() - t0, out)
                return img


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


def arm_shares(image: np.ndarray) -> dict[str, float]:
    """Share of the image's pixels in each copy's arm colour (``A`` magenta, ``B`` teal)."""
    from lgp_binpick.viz.scene import ARM_COLORS

    return {k: color_share(image, c) for k, c in ARM_COLORS.items()}


def arms_visible(min_share: float = 0.003):
    """Predicate on an image: copy ``A``'s arms cover at least ``min_share`` of it."""
    return lambda img: arm_shares(img)["A"] >= min_share


def arms_hidden(max_share: float = 2e-4):
    """Predicate on an image: no copy's arm colour covers more than ``max_share`` of it."""
    return lambda img: max(arm_shares(img).values()) <= max_share


def screenshot_viewer(url: str, path: str | Path, size: tuple[int, int] = (1280, 800), min_share: float = 0.003,
                      timeout: float = 60.0, settle: float = 3.0) -> tuple[np.ndarray, dict[str, float]]:
    """Screenshot a viewer page (served, or an exported ``file://`` page) ``settle`` [s] after copy ``A``'s
    arms first cover at least ``min_share`` of the frame (or after ``timeout`` [s]), so that the GUI panel
    and the labels have arrived too, and measure its arm pixels.

    This is what made ``docs/viewer.png`` (``examples/07_view_sampled_vs_optimised.py --screenshot``), with
    the same :class:`Chromium` the real-browser test drives.

    Returns:
        The RGB image and the arm-pixel shares per copy (:func:`arm_shares`).
    """
    with Chromium(size, timeout) as browser:
        browser.open(url)
        browser.screenshot(path, until=arms_visible(min_share))
        img = browser.screenshot(path, interval=settle)
    return img, arm_shares(img)
