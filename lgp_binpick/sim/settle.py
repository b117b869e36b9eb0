"""Cluttered bins: drop a problem's objects into the bin and let physics settle them.

The problem's placement (:func:`lgp_binpick.problem.place_objects`) is free of interpenetration but
floats objects above one another; here they fall by ``drop_height`` [m] (each one a little higher than
the one placed before, so they land on each other in order), with the arms holding still at home, until
every object is at rest. The settled poses are the problem's new state (:meth:`Problem.with_poses`).
"""

from __future__ import annotations

import enum
import logging
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.sim.scene import Scene, SceneConfig, scene_from_problem

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SettleConfig:
    """How to settle a bin.

    Attributes:
        drop_height: extra height each object starts above its placed pose [m].
        drop_step: further height per object in placement order [m] (later objects land on earlier ones).
        max_time: longest simulated time [s].
        min_time: shortest simulated time [s].
        rest_speed: linear speed below which an object counts as at rest [m/s].
        rest_angular_speed: angular speed below which an object counts as at rest [rad/s] (MuJoCo's soft
            contacts can keep a heavy object rocking at ~0.1 rad/s, a few micrometres, on a pile).
        rest_time: how long all objects must be at rest [s].
        quench_time: if objects still move after ``max_time``, how long their damping is raised [s].
        bin_margin: an object's centre may be this far outside the bin's inner walls and still count as in [m].
    """

    drop_height: float = 0.01
    drop_step: float = 0.003
    max_time: float = 3.0
    min_time: float = 0.3
    rest_speed: float = 0.005
    rest_angular_speed: float = 0.15
    rest_time: float = 0.1
    bin_margin: float = 0.0
    quench_time: float = 0.2

    def __post_init__(self):
        if self.drop_height < 0 or self.drop_step < 0 or self.max_time <= 0 or self.rest_speed <= 0:
            raise InvalidInputError(f"invalid settle config {self}")


class SettleStatus(enum.Enum):
    SETTLED = "settled"
    TIMEOUT = "timeout"  # still moving at max_time
    LEFT_BIN = "left_bin"  # at rest, but some object ended outside the bin


@dataclass(frozen=True)
class SettleResult:
    """Outcome of settling.

    Attributes:
        success: all objects at rest inside the bin.
        status: see :class:`SettleStatus`.
        problem: the problem with the settled poses.
        sim_time: simulated time [s]; wall_time: compute time [s].
        max_speed: largest linear speed [m/s] of any object at the end.
        inside: per object, whether it lies in the bin (a cell without a bin: over the table, above its top).
        touching: pairs of object ids in contact at the end.
        max_angular_speed: largest angular speed [rad/s] of any object at the end.
    """

    success: bool
    status: SettleStatus
    problem: object
    sim_time: float
    wall_time: float
    max_speed: float
    inside: tuple[bool, ...]
    touching: tuple[tuple[int, int], ...] = field(default=())
    max_angular_speed: float = 0.0


def object_contacts(scene: Scene) -> list[tuple[int, int]]:
    """Pairs of object ids (sorted, unique) whose geoms are in contact now."""
    out = set()
    m, d = scene.model, scene.data
    for i in range(d.ncon):
        c = d.contact[i]
        a, b = scene.geom_owner(c.geom1), scene.geom_owner(c.geom2)
        if a[0] == "object" and b[0] == "object" and a[1] != b[1]:
            out.add(tuple(sorted((a[1], b[1]))))
    del m
    return sorted(out)


def in_bin(scene: Scene, i: int, margin: float = 0.0) -> bool:
    """Whether the ``i``-th object's centre lies inside the bin (inner walls grown by ``margin`` [m]).

    Raises:
        MissingSectionError: the cell has no bin (:func:`settle` judges such a cell's objects on the table).
    """
    scene.cell.require("bin", "sim.settle.in_bin")
    return scene.cell.bin.contains(scene.object_pose(i)[:3, 3], margin)


def _at_rest(speeds: np.ndarray, cfg: SettleConfig) -> bool:
    return len(speeds) == 0 or (
        speeds[:, 0].max() < cfg.rest_speed and speeds[:, 1].max() < cfg.rest_angular_speed
    )


def settle_scene(scene: Scene, config: SettleConfig | None = None) -> tuple[float, float, float]:
    """Step ``scene`` until its objects rest.

    Physics alone first, for up to ``max_time``. If something still moves then (an object rocking on
    another, which MuJoCo's soft contacts can sustain), the objects' joint damping is raised a hundredfold
    for ``quench_time`` to take out the residual motion, restored, and the rest test is run again under
    normal physics for ``rest_time``.

    Returns:
        simulated time [s], largest final linear [m/s] and angular [rad/s] object speed.
    """
    from lgp_binpick.sim.executor import check_state

    cfg = config or SettleConfig()
    m, d = scene.model, scene.data
    dt = m.opt.timestep
    rest_steps = max(1, int(round(cfg.rest_time / dt)))
    n_max = int(round(cfg.max_time / dt))
    n_min = int(round(cfg.min_time / dt))
    state = {"step": 0, "speeds": np.zeros((len(scene.objects), 2))}

    def run(n_steps: int, need_calm: bool) -> bool:
        calm = 0
        for i in range(1, n_steps + 1):
            mujoco.mj_step(m, d)
            state["step"] += 1
            if i % 10:
                continue
            check_state(scene, state["step"])
            state["speeds"] = scene.object_speeds()
            calm = calm + 10 if _at_rest(state["speeds"], cfg) else 0
            if need_calm and calm >= rest_steps and state["step"] >= n_min:
                return True
        return _at_rest(state["speeds"], cfg)

    if not run(n_max, True) and scene.objects:
        dofs = np.concatenate([np.arange(o.dof, o.dof + 6) for o in scene.objects])
        saved = m.dof_damping[dofs].copy()
        m.dof_damping[dofs] = np.maximum(saved * 100.0, 1e-3)
        try:
            run(int(round(cfg.quench_time / dt)), False)
        finally:
            m.dof_damping[dofs] = saved
        run(rest_steps + 10, True)
    sp = state["speeds"]
    return (
        state["step"] * dt,
        float(sp[:, 0].max()) if len(sp) else 0.0,
        float(sp[:, 1].max()) if len(sp) else 0.0,
    )


def settle(
    problem, config: SettleConfig | None = None, scene_config: SceneConfig | None = None
) -> SettleResult:
    """Drop the problem's objects into its bin, let them settle, and return the problem with those poses.

    On a cell without a bin (a goal on the table) the objects settle where they are, and an object that ends
    off the table or below its top counts as having left (``LEFT_BIN``).

    Args:
        problem: a :class:`~lgp_binpick.problem.Problem`.
        config: drop and rest settings.
        scene_config: physics settings of the scene.
    """
    cfg = config or SettleConfig()
    t0 = time.perf_counter()
    raised = []
    for k, o in enumerate(problem.objects):
        T = np.array(o.T_world_object, float)
        T[2, 3] += cfg.drop_height + k * cfg.drop_step
        raised.append(T)
    scene = scene_from_problem(problem.with_poses(raised), scene_config)
    sim_t, vmax, wmax = settle_scene(scene, cfg)
    poses = scene.object_poses()
    if problem.cell.has("bin"):
        inside = tuple(in_bin(scene, i, cfg.bin_margin) for i in range(len(poses)))
    else:  # a cell without a bin (a goal on the table): an object must rest over the table, above its top
        inside = tuple(problem.cell.on_table(T[:2, 3]) and T[2, 3] > problem.cell.table_top for T in poses)
    at_rest = vmax < cfg.rest_speed and wmax < cfg.rest_angular_speed
    status = (
        SettleStatus.SETTLED
        if at_rest and all(inside)
        else (SettleStatus.TIMEOUT if not at_rest else SettleStatus.LEFT_BIN)
    )
    settled = problem.with_poses(poses)
    res = SettleResult(
        status is SettleStatus.SETTLED,
        status,
        settled,
        sim_t,
        time.perf_counter() - t0,
        vmax,
        inside,
        tuple(object_contacts(scene)),
        wmax,
    )
    log.info(
        "settled %s seed %d: %s after %.2f s sim (%.2f s wall), %d touching pairs",
        problem.name,
        problem.seed,
        status.value,
        sim_t,
        res.wall_time,
        len(res.touching),
    )
    return res


def single_object_problem(cell, kind: str, library, seed: int):
    """One object of ``kind`` dropped near the bin centre (a random yaw and a few cm of offset from the seed)
    and settled: the scene of the single-object grasp trials (``bench sim --grasp-trials``, tests)."""
    import math

    from lgp_binpick.problem import ObjectInstance, Problem
    from lgp_binpick.transforms import rot_z

    cell.require("bin", "sim.settle.single_object_problem (it drops the object near the bin's centre)")
    rng = np.random.default_rng(seed)
    T = np.eye(4)
    T[:3, :3] = rot_z(rng.uniform(-math.pi, math.pi))
    T[:3, 3] = [
        cell.bin.center[0] + rng.uniform(-0.05, 0.05),
        cell.bin.center[1] - 0.05 + rng.uniform(-0.05, 0.05),
        library[kind].half_height() + 0.002,
    ]
    return settle(Problem("one", cell, (ObjectInstance(kind, T, 0),), library)).problem
