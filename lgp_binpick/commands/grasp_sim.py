"""Wiring between perception and the MuJoCo executor for the grasp commands and the example.

Perception must not import the execution layer (``lgp_binpick.sim``), so the commands connect them here:
:func:`render_bin_sim` settles a bin with ``lgp_binpick.sim.settle`` in the full cell (arms, table, bin)
and takes the overhead picture with its GL-free :class:`~lgp_binpick.sim.camera.RayCamera` (RGB from
OpenGL where available); :func:`execute_top_grasp` plans a pick round with
:func:`~lgp_binpick.sim.simple_plan.simple_pick_round` and runs it in a fresh MuJoCo scene of the bin,
so that success is what the simulator measured (lifted and released in the arm's drop zone).
"""

from __future__ import annotations

import logging

import numpy as np

from lgp_binpick.perception.dataset import RenderedBin
from lgp_binpick.types import Grasp

log = logging.getLogger(__name__)


def render_bin_sim(problem, settle_time: float = 1.0, window=None, rgb: bool = False) -> RenderedBin:
    """Settle ``problem`` in the MuJoCo cell and ray-cast its overhead camera (``window`` is ignored)."""
    from lgp_binpick.sim.camera import GLCamera, RayCamera, gl_available
    from lgp_binpick.sim.scene import scene_from_problem
    from lgp_binpick.sim.settle import SettleConfig, settle

    res = settle(problem, SettleConfig(max_time=max(settle_time, 1.0)))
    scene = scene_from_problem(res.problem)
    scene.forward()
    hits = RayCamera(scene).cast()
    owner = np.full(hits.geom.shape, -1, int)
    ids = np.unique(hits.geom[hits.geom >= 0])
    for g in ids:
        what, who = scene.geom_owner(int(g))
        if what == "object":
            owner[hits.geom == g] = who
    image, source = None, ""
    if rgb and gl_available():
        cam = GLCamera(scene)
        try:
            image, source = cam.rgb(sites=False), "opengl"
        finally:
            cam.close()
    return RenderedBin(res.problem, hits.depth, owner, image, source)


def choose_arm(workcell, grasp: Grasp) -> list[int]:
    """Arms to try for ``grasp``, nearest base first (in the table plane)."""
    d = [
        float(np.linalg.norm(np.asarray(a.T_world_base.translation)[:2] - grasp.position[:2]))
        for a in workcell.arms
    ]
    return [int(k) for k in np.argsort(d)]


def execute_top_grasp(problem, grasp: Grasp | None, workcell) -> dict:
    """Pick ``grasp`` in MuJoCo with the nearest arm that reaches it.

    Returns ``{"success": bool, "reason": str, "arm": int | None, "object_id": ...}``; a grasp no arm can
    reach (IK) counts as a failure with its reason.
    """
    from lgp_binpick.sim.executor import Executor
    from lgp_binpick.sim.simple_plan import simple_pick_round

    if grasp is None:
        return {"success": False, "reason": "no grasp", "arm": None, "object_id": None}
    reason = ""
    for k in choose_arm(workcell, grasp):
        plan = simple_pick_round(workcell, {k: grasp}, rng=np.random.default_rng(0))
        if not plan.success:
            reason = plan.reason
            continue
        ex = Executor.from_problem(problem)
        res = ex.execute(plan.plan)
        out = res.arms[0]
        return {
            "success": bool(out.success),
            "reason": res.status.value,
            "arm": k,
            "object_id": out.object_id,
            "lifted": bool(out.lifted),
        }
    return {"success": False, "reason": reason or "unreachable", "arm": None, "object_id": grasp.object_id}
