"""The browser viewer: a viser server showing a cell, a problem and up to two synchronised trajectories.

Layouts of two trajectories of one scenario:

* ``side_by_side``: the second copy of the cell stands next to the first (shifted along +y by the table
  width plus 0.4 m), each with its own environment;
* ``ghost``: the second copy is drawn transparent over the first, arms only.

Both copies play on one timeline (play, pause, a time slider and a speed factor in the GUI panel); the panel
shows the current time, each trajectory's phase (:meth:`JointTrajectory.phase_at`) and clearance (the
minimum distance between any two bodies, from :meth:`CollisionChecker.min_distance` on a time grid). Each
moving TCP leaves a trace coloured by clearance (red at 1 cm or less, green at 10 cm or more), and a red
marker with a label sits where the clearance is smallest.

Why viser and not meshcat: viser (used by PyRoki and by Pinocchio's own ``ViserVisualizer``) is maintained,
pip-installs with a prebuilt client, has a GUI API (sliders, buttons, checkboxes) in the same Python
process, and serialises a recorded scene into one self-contained HTML file with a playback bar
(:meth:`Viewer.export`) that opens without Python. meshcat needs hand-written JavaScript or a separate
animation API for the same, and has no GUI widgets.
"""

from __future__ import annotations

import contextlib
import io
import logging
import socket
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError, LgpError
from lgp_binpick.types import JointTrajectory
from lgp_binpick.viz.playback import ClearanceProfile, Track, clearance_colors, clearance_profile
from lgp_binpick.viz.scene import ARM_COLORS, CellScene
from lgp_binpick.workcell import Workcell

log = logging.getLogger(__name__)

LAYOUTS = ("side_by_side", "ghost")


class PortInUseError(LgpError, OSError):
    """The requested port is taken (names it)."""

    def __init__(self, host: str, port: int):
        self.host, self.port = host, port
        super().__init__(f"port {port} on {host} is already in use; choose another with --port, or let the viewer take the next free one (--next-free-port)")


def port_is_free(host: str, port: int) -> bool:
    """Whether a TCP server can bind ``host:port`` now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def choose_port(host: str, port: int, next_free: bool = False, tries: int = 100) -> int:
    """``port`` if it is free; otherwise the next free one above it (``next_free``) or :class:`PortInUseError`."""
    if not 0 <= int(port) <= 65535:
        raise InvalidInputError(f"port must be in 0..65535, got {port}")
    if port == 0 or port_is_free(host, port):
        return int(port)
    if not next_free:
        raise PortInUseError(host, port)
    for p in range(port + 1, min(port + 1 + tries, 65536)):
        if port_is_free(host, p):
            return p
    raise PortInUseError(host, port)


@contextlib.contextmanager
def _quiet():
    """Silence viser's console output (banner, 'Server stopped') while it starts or stops."""
    with contextlib.redirect_stdout(io.StringIO()):
        yield


def _as_tracks(workcell: Workcell, trajectories, q_rest) -> list[Track]:
    """Tracks from None, a JointTrajectory, a MotionRecord, a mapping label -> trajectory or (label, trajectory) pairs."""
    from lgp_binpick.motion_file import MotionRecord

    if trajectories is None:
        return []
    if isinstance(trajectories, MotionRecord):
        trajectories.validate(workcell)
        q_rest = trajectories.q_rest if q_rest is None else q_rest
        items = [(lt.label, lt.trajectory) for lt in trajectories.trajectories]
    elif isinstance(trajectories, JointTrajectory):
        items = [("motion", trajectories)]
    elif isinstance(trajectories, Mapping):
        items = list(trajectories.items())
    else:
        items = []
        for i, x in enumerate(trajectories):
            items.append(x if isinstance(x, tuple) else (f"motion{i}", x))
    if len(items) > 2:
        raise InvalidInputError(f"the viewer shows at most two trajectories side by side, got {len(items)}: {[k for k, _ in items]}")
    return [Track.make(workcell, str(k), v, q_rest) for k, v in items]


class Viewer:
    """A cell, a problem and up to two trajectories in the browser, on a viser server bound to ``host``.

    Args:
        workcell: the cell.
        problem: its problem (objects drawn), or None.
        trajectories: None, one :class:`JointTrajectory`, a mapping label -> trajectory, (label,
            trajectory) pairs, or a :class:`~lgp_binpick.motion_file.MotionRecord`; at most two.
        layout: ``side_by_side`` or ``ghost`` (see the module docstring).
        spheres: collision spheres to show in a toggled layer, ``(frame, centre [m], radius [m])`` triples.
        q_rest: configuration of the arms a trajectory does not move [rad] (default: home).
        host, port: where to serve (port 0: any free port).
        next_free_port: if ``port`` is taken, use the next free one instead of raising.
        clearance_samples: grid size of the clearance profile per trajectory.
        server: an existing ``viser.ViserServer`` to draw into (then host and port are ignored).
        environment_map: a viser HDRI name (``warehouse``...) for image-based lighting, or None for the
            default lights only: truer arm colours, and a page that loads about three times faster in a
            software-rendering browser (12 s against 30 s measured with headless Chromium on a loaded machine).

    Raises:
        PortInUseError: the port is taken (and ``next_free_port`` is False).
        InvalidInputError: bad trajectories (names the trajectory and what is wrong) or layout.
    """

    def __init__(
        self,
        workcell: Workcell,
        problem=None,
        trajectories=None,
        layout: str = "side_by_side",
        spheres=None,
        q_rest=None,
        host: str = "127.0.0.1",
        port: int = 8080,
        next_free_port: bool = False,
        clearance_samples: int = 120,
        server=None,
        environment_map: str | None = None,
    ):
        if layout not in LAYOUTS:
            raise InvalidInputError(f"unknown layout {layout!r}; valid: {', '.join(LAYOUTS)}")
        if problem is not None and problem.cell.name != workcell.name:
            raise InvalidInputError(f"problem {problem.name!r} is for cell {problem.cell.name!r}, not {workcell.name!r}")
        self.workcell = workcell
        self.problem = problem
        self.layout = layout
        self.tracks = _as_tracks(workcell, trajectories, q_rest)
        checker = CollisionChecker(workcell)
        self.profiles: list[ClearanceProfile] = [clearance_profile(workcell, tr, clearance_samples, checker) for tr in self.tracks]
        self.duration = max((tr.duration for tr in self.tracks), default=0.0)

        import viser

        self._own_server = server is None
        if server is None:
            chosen = choose_port(host, int(port), next_free_port)
            with _quiet():  # viser prints a banner; the library does not print (the CLI does)
                server = viser.ViserServer(host=host, port=chosen, verbose=False)
            if chosen != 0 and server.get_port() != chosen:  # taken between the check and the bind
                with _quiet():
                    server.stop()
                raise PortInUseError(host, chosen)
        try:
            self._build(server, host, problem, spheres, environment_map)
        except BaseException:
            if self._own_server:
                with _quiet():
                    server.stop()
            raise
        log.info("viewer of %s serving at %s", workcell.name, self.url)

    # ------------------------------------------------------------------------------------- building
    def _build(self, server, host: str, problem, spheres, environment_map) -> None:
        self.server = server
        self.host = host
        self.port = int(server.get_port())
        self.server.scene.set_up_direction("+z")
        self.server.scene.configure_environment_map(environment_map)

        workcell, spec = self.workcell, self.workcell.spec
        self.offset_b = np.array([0.0, spec.table.size[1] + 0.4, 0.0]) if self.layout == "side_by_side" else np.zeros(3)
        self.scenes: list[CellScene] = [CellScene(server.scene, workcell, problem, "/A", color=ARM_COLORS["A"], spheres=spheres)]
        if len(self.tracks) == 2:
            ghost = self.layout == "ghost"
            self.scenes.append(CellScene(server.scene, workcell, problem, "/B", offset=self.offset_b, color=ARM_COLORS["B"],
                                         opacity=0.35 if ghost else None, environment=not ghost, spheres=spheres))
        self._add_traces()
        self._set_initial_camera()
        self.time = 0.0
        self.speed = 1.0
        self._lock = threading.RLock()
        self._playing = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._build_gui()
        self.set_time(0.0)

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def _add_traces(self) -> None:
        sc = self.server.scene
        self.trace_nodes = []
        self.min_markers = []
        for scene, tr, prof in zip(self.scenes, self.tracks, self.profiles, strict=False):
            cols = clearance_colors(prof.distance)
            for a, pts in prof.tcp.items():
                segs = np.stack([pts[:-1], pts[1:]], axis=1)
                seg_cols = np.stack([cols[:-1], cols[1:]], axis=1)
                self.trace_nodes.append(sc.add_line_segments(f"{scene.root}/traces/{self.workcell.arms[a].name}", segs,
                                                             seg_cols, thickness=0.006))
            i = prof.argmin
            mid = 0.5 * (prof.point1[i] + prof.point2[i])
            self.min_markers.append(sc.add_icosphere(f"{scene.root}/min_clearance", radius=0.02, color=(255, 0, 0), position=mid))
            sc.add_label(f"{scene.root}/min_clearance/label", f"{tr.label}: min {1000 * prof.minimum:.1f} mm @ {prof.t_min:.2f} s")

    def _set_initial_camera(self) -> None:
        spec = self.workcell.spec
        c = np.array([spec.table.center[0], spec.table.center[1], 0.2])
        span = max(spec.table.size[0], spec.table.size[1])
        if len(self.scenes) == 2 and self.layout == "side_by_side":
            c = c + 0.5 * self.offset_b
            span = span + float(np.linalg.norm(self.offset_b))
        cam = self.server.initial_camera
        c = c + np.array([0.0, 0.1 * span, 0.0])  # the GUI panel covers the right of the page
        cam.look_at = c
        cam.position = c + span * np.array([0.62, -0.04, 0.4])
        cam.up = (0.0, 0.0, 1.0)

    def _build_gui(self) -> None:
        gui = self.server.gui
        names = [f"{s.root[1:]}: {t.label}" for s, t in zip(self.scenes, self.tracks, strict=False)]
        gui.add_markdown(f"**{self.workcell.name}**" + (f" · problem `{self.problem.name}` seed {self.problem.seed}" if self.problem else "")
                         + ("<br>" + " · ".join(names) if names else ""))
        with gui.add_folder("Playback"):
            self.gui_play = gui.add_button("Play", icon=None)
            self.gui_pause = gui.add_button("Pause")
            self.gui_time = gui.add_slider("time [s]", min=0.0, max=max(float(np.ceil(100 * self.duration)) / 100, 0.01),
                                           step=0.01, initial_value=0.0)
            self.gui_speed = gui.add_slider("speed", min=0.1, max=4.0, step=0.1, initial_value=1.0)
            self.gui_readout = [gui.add_text(f"{s.root[1:]} {t.label}", initial_value="", disabled=True)
                                for s, t in zip(self.scenes, self.tracks, strict=False)]
            for s, prof in zip(self.scenes, self.profiles, strict=False):
                i = prof.argmin
                gui.add_text(f"{s.root[1:]} closest", disabled=True,
                             initial_value=f"{1000 * prof.minimum:.1f} mm @ {prof.t_min:.2f} s: {prof.pair[i][0]} / {prof.pair[i][1]}")
        with gui.add_folder("Layers"):
            self.gui_arms = {}
            for a in self.workcell.arms:
                cb = gui.add_checkbox(f"arm {a.name}", initial_value=True)
                cb.on_update(lambda ev, name=a.name: self.set_arm_visible(name, ev.target.value))
                self.gui_arms[a.name] = cb
            self.gui_spheres = gui.add_checkbox("collision spheres", initial_value=True,
                                                disabled=not any(s.spheres for s in self.scenes))
            self.gui_spheres.on_update(lambda ev: self.set_spheres_visible(ev.target.value))
            self.gui_traces = gui.add_checkbox("TCP traces", initial_value=True)
            self.gui_traces.on_update(lambda ev: [setattr(n, "visible", ev.target.value) for n in self.trace_nodes])
        self.gui_play.on_click(lambda _: self.play())
        self.gui_pause.on_click(lambda _: self.pause())
        self.gui_time.on_update(lambda ev: None if self._setting_slider else self.set_time(ev.target.value, from_slider=True))
        self.gui_speed.on_update(lambda ev: setattr(self, "speed", float(ev.target.value)))
        self._setting_slider = False

    # -------------------------------------------------------------------------------------- control
    def states_at(self, t: float) -> list[np.ndarray]:
        """The full configuration each copy shows at time ``t`` [s] (home without a trajectory)."""
        if self.tracks:
            return [tr.state(t) for tr in self.tracks]
        return [self.workcell.q_home.copy()]

    def set_time(self, t: float, from_slider: bool = False) -> None:
        """Show every copy at time ``t`` [s] (clamped to [0, duration]) and update the panel."""
        t = float(np.clip(t, 0.0, self.duration))
        with self._lock:
            self.time = t
            for scene, q in zip(self.scenes, self.states_at(t), strict=False):
                scene.set_state(q)
            for box, tr, prof in zip(self.gui_readout, self.tracks, self.profiles, strict=False):
                box.value = f"t {t:.2f} s · phase {tr.phase(t) or '-'} · clearance {1000 * prof.at(t):.1f} mm"
            if not from_slider:
                self._setting_slider = True
                try:
                    self.gui_time.value = round(t, 2)
                finally:
                    self._setting_slider = False

    def readout(self) -> list[str]:
        """The panel's per-trajectory lines (time, phase, clearance) as currently shown."""
        return [box.value for box in self.gui_readout]

    def set_arm_visible(self, arm: int | str, visible: bool) -> None:
        for s in self.scenes:
            s.set_arm_visible(arm, visible)

    def set_spheres_visible(self, visible: bool) -> None:
        for s in self.scenes:
            s.set_spheres_visible(visible)

    def play(self) -> None:
        """Start playing from the current time (loops at the end) in a background thread."""
        if self.duration <= 0:
            return
        self._playing.set()
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="lgp-viewer-playback", daemon=True)
            self._thread.start()

    def pause(self) -> None:
        self._playing.clear()

    @property
    def playing(self) -> bool:
        return self._playing.is_set()

    def _run(self, fps: float = 30.0) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            if not self._playing.wait(0.1):
                last = time.monotonic()
                continue
            now = time.monotonic()
            t = self.time + (now - last) * self.speed
            last = now
            self.set_time(0.0 if t > self.duration else t)
            time.sleep(1.0 / fps)

    # ---------------------------------------------------------------------------------------- export
    def export(self, path: str | Path, fps: float = 20.0, dark_mode: bool = False) -> Path:
        """Record the whole playback (``fps`` frames per second of motion time) into a file that opens
        without Python: ``.html`` is viser's static client with the recording inlined (one self-contained
        page with a playback bar); ``.viser`` is the bare recording for viser's static viewer.

        Returns:
            The path written.
        """
        p = Path(path)
        if p.suffix not in (".html", ".viser"):
            raise InvalidInputError(f"export path must end in .html or .viser, got {p.name}")
        if fps <= 0:
            raise InvalidInputError(f"fps must be positive, got {fps}")
        was_playing = self.playing
        self.pause()
        t_keep = self.time
        with self._lock:
            self.set_time(0.0)
            ser = self.server.get_scene_serializer()
            n = max(1, int(np.ceil(self.duration * fps)))
            for k in range(1, n + 1):
                ser.insert_sleep(1.0 / fps)
                self.set_time(min(self.duration, k / fps))
            ser.insert_sleep(1.0 / fps)
            p.parent.mkdir(parents=True, exist_ok=True)
            if p.suffix == ".html":
                p.write_text(ser.as_html(dark_mode=dark_mode), encoding="utf-8")
            else:
                p.write_bytes(ser.serialize())
            self.set_time(t_keep)
        if was_playing:
            self.play()
        log.info("exported %d frames to %s", n, p)
        return p

    # -------------------------------------------------------------------------------------- lifetime
    def wait(self) -> None:
        """Block until interrupted (Ctrl+C), for scripts; the server runs in background threads."""
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        finally:
            self.close()

    def close(self) -> None:
        """Stop playback and, if the viewer made its own server, the server."""
        self._stop.set()
        self._playing.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._own_server and not getattr(self, "_closed", False):
            with _quiet():
                self.server.stop()
        self._closed = True

    def _repr_html_(self) -> str:
        """In a notebook, the live viewer inline (an iframe of :attr:`url`)."""
        return f'<iframe src="{self.url}" width="100%" height="520" style="border:1px solid #ddd"></iframe>'

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def show(
    workcell: Workcell | str,
    problem=None,
    trajectories=None,
    layout: str = "side_by_side",
    spheres: Sequence | None = None,
    port: int = 8080,
    **kwargs,
) -> Viewer:
    """Show a workcell (a :class:`Workcell` or a cell name), a problem and up to two trajectories in the
    browser; returns the :class:`Viewer` (its ``url``; call ``viewer.wait()`` at the end of a script).

    Example::

        from lgp_binpick import viz
        viewer = viz.show("panda_dual", problem, {"sampled": traj_a, "optimised": traj_b})
        print(viewer.url)
    """
    if not isinstance(workcell, Workcell):
        workcell = Workcell.load(workcell)
    return Viewer(workcell, problem, trajectories, layout=layout, spheres=spheres, port=port, **kwargs)
