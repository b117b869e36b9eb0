"""Executing trajectories and pick rounds in MuJoCo, and measuring what happened."""

from __future__ import annotations

import mujoco
import numpy as np

from lgp_binpick.errors import SimulationError
from lgp_binpick.sim.scene import Scene

_BAD_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_CONTACTFULL,
    mujoco.mjtWarning.mjWARN_CNSTRFULL,
    mujoco.mjtWarning.mjWARN_INERTIA,
)


def check_state(scene: Scene, step: int) -> None:
    """Raise :class:`SimulationError` naming the step and body if the state is NaN or MuJoCo warned.

    Args:
        scene: the scene after ``step`` steps.
        step: step counter (for the message).
    """
    m, d = scene.model, scene.data
    for w in _BAD_WARNINGS:
        if d.warning[w].number > 0:
            idx = int(d.warning[w].lastinfo)
            body = (
                _dof_body(m, idx)
                if w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL)
                else ""
            )
            raise SimulationError(
                f"unstable simulation at step {step} (t = {d.time:.3f} s): MuJoCo warning {w.name} (info {idx}){body}"
            )
    bad = ~np.isfinite(d.qvel)
    if bad.any() or not np.all(np.isfinite(d.qpos)):
        dof = int(np.flatnonzero(bad)[0]) if bad.any() else 0
        raise SimulationError(
            f"unstable simulation at step {step} (t = {d.time:.3f} s): NaN state{_dof_body(m, dof)}"
        )


def _dof_body(m: mujoco.MjModel, dof: int) -> str:
    if 0 <= dof < m.nv:
        return f" at body {m.body(int(m.dof_bodyid[dof])).name!r}"
    return ""
