"""See cells, plans and executions in the browser (viser).

A few lines for scripts and notebooks::

    from lgp_binpick import Workcell, viz
    from lgp_binpick.problem_catalog import load_problem

    workcell = Workcell.load("panda_dual")
    problem = load_problem("centred", seed=0)
    viewer = viz.show(workcell, problem, {"sampled": traj_a, "optimised": traj_b})  # side by side
    print(viewer.url)          # http://127.0.0.1:8080
    viewer.export("motion.html")  # a self-contained page with a playback bar, no Python needed
    viewer.wait()              # scripts: serve until Ctrl+C

Modules: :mod:`~lgp_binpick.viz.scene` (the scene of one copy of the cell, collision-sphere layer),
:mod:`~lgp_binpick.viz.playback` (trajectory states, clearance profiles; no viser),
:mod:`~lgp_binpick.viz.viewer` (the server, GUI, playback and export). Motion files are
:mod:`lgp_binpick.motion_file`.
"""

from lgp_binpick.viz.playback import ClearanceProfile, Track, clearance_profile
from lgp_binpick.viz.scene import ARM_COLORS, CellScene, CollisionSphere, link_bounding_spheres
from lgp_binpick.viz.viewer import LAYOUTS, PortInUseError, Viewer, choose_port, show

__all__ = [
    "ARM_COLORS",
    "LAYOUTS",
    "CellScene",
    "ClearanceProfile",
    "CollisionSphere",
    "PortInUseError",
    "Track",
    "Viewer",
    "choose_port",
    "clearance_profile",
    "link_bounding_spheres",
    "show",
]
