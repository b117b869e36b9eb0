"""Which arms can grasp each object of a problem, as the loop's task level decides it.

An arm can grasp an object when one of the object's oracle grasps (:func:`~lgp_binpick.perception.oracle.oracle_grasps`:
its analytic top-down grasps, none for an object tilted more than 35 degrees from lying flat), raised where
the finger pads would reach into the table as the loop raises its proposals
(:func:`~lgp_binpick.perception.oracle.raised_grasps`), is a candidate of that arm in the action space the loop builds
from them (:meth:`~lgp_binpick.task.ActionSpace.build` with the loop's default
:class:`~lgp_binpick.task.ActionSpaceConfig`: a few grasps kept per object, pre-grasp and grasp IK, each
configuration collision-free alone with the fingers open as the round opens them, against the loop's
planning checker with its default margins). Each object is judged alone, as in round 0 of the loop on a bin
holding only it: the objects lying over it leave the bin before it does. The verdict is a function of the
object's kind and pose (the IK restarts are seeded from the grasp; each object has a reachability cache of
its own), kept per pose.

The built-in problems draw again, from their seed, every object that :func:`ungraspable` names
(:func:`~lgp_binpick.problem.make_bin_problem`'s ``redraw``): each object they spawn is graspable by some
arm where it was placed (the kinematic world's pose) and once the MuJoCo world has settled it
(:func:`~lgp_binpick.sim.settle.settle`, deterministic: the world settles the same poses to the same state).
"""

from __future__ import annotations

from lgp_binpick.problem import ObjectInstance, Problem

_TOOLS: dict = {}
_VERDICTS: dict[tuple, tuple[int, ...]] = {}
#: verdicts kept at most (per kind and pose) [-]
_MAX_VERDICTS = 20000


def _tools(problem: Problem):
    """The workcell and the loop's planning checker of the problem's cell (built once per cell)."""
    if problem.cell not in _TOOLS:
        from lgp_binpick.loop.config import MotionConfig
        from lgp_binpick.motion.checkers import planning_checker
        from lgp_binpick.workcell import Workcell

        cfg = MotionConfig()
        workcell = Workcell.load(problem.cell)
        _TOOLS[problem.cell] = (workcell, planning_checker(workcell, cfg.arm_margin, cfg.wall_margin))
    return _TOOLS[problem.cell]


def _object_arms(problem: Problem, o: ObjectInstance, workcell, checker, spacing: float, first: bool) -> tuple[int, ...]:
    """The arms that can grasp ``o``: the candidates :meth:`~lgp_binpick.task.ActionSpace.build` finds, in its
    order (``first``: only the first one found, the same reach tests up to it)."""
    from lgp_binpick.perception.oracle import oracle_grasps, raised_grasps
    from lgp_binpick.perception.postprocess import GripperShape
    from lgp_binpick.perception.proposals import lowest_tcp
    from lgp_binpick.task.actions import ActionSpaceConfig, ReachabilityCache, reach, select_grasps

    cfg = ActionSpaceConfig()
    z_min = lowest_tcp(problem.cell.table_top, GripperShape(max_opening=problem.cell.gripper.max_opening))
    grasps = raised_grasps(oracle_grasps(problem, {o.id: o.T_world_object}, spacing), z_min)
    cache = ReachabilityCache(cfg.cache_resolution)
    workcell.open_grippers()
    arms: set[int] = set()
    for g, _ in select_grasps(grasps, cfg.grasps_per_object, cfg.grasp_spacing):
        for k in range(workcell.n_arms):
            if reach(workcell, checker, k, g, cfg, cache).success:
                if first:
                    return (k,)
                arms.add(k)
    return tuple(sorted(arms))


def _verdicts(problem: Problem, spacing: float, first: bool) -> dict[int, tuple[int, ...]]:
    """:func:`_object_arms` of every object, with the loop's planning checker, kept per kind and pose."""
    workcell, checker = _tools(problem)
    out = {}
    for o in problem.objects:
        key = (problem.cell, problem.objects_dir, o.kind, o.T_world_object.tobytes(), float(spacing), first)
        if key not in _VERDICTS:
            if len(_VERDICTS) >= _MAX_VERDICTS:
                _VERDICTS.clear()
            _VERDICTS[key] = _object_arms(problem, o, workcell, checker, spacing, first)
        out[o.id] = _VERDICTS[key]
    return out


def graspable_arms(problem: Problem, workcell=None, checker=None, spacing: float = 0.01) -> dict[int, tuple[int, ...]]:
    """Per object id, the arms that can grasp it at its pose in ``problem`` (see the module docstring).

    Args:
        problem: the objects and their poses.
        workcell, checker: the problem's cell and the checker to judge with; default (both None): the loop's
            planning checker with :class:`~lgp_binpick.loop.config.PipelineConfig`'s margins, and verdicts kept
            per object pose.
        spacing: of the oracle grasps along each grasp segment [m] (the loop's 0.01).
    """
    if workcell is not None and checker is not None:
        return {o.id: _object_arms(problem, o, workcell, checker, spacing, False) for o in problem.objects}
    return _verdicts(problem, spacing, False)


def ungraspable(problem: Problem) -> list[int]:
    """Ids of the objects that no arm can grasp where they were placed or, once the others are too, after
    settling in MuJoCo, or that settle outside the bin (the built-in problems' ``redraw``)."""
    from lgp_binpick.sim.settle import settle

    placed = sorted(i for i, a in _verdicts(problem, 0.01, True).items() if not a)
    if placed:  # drawn again before any settling
        return placed
    res = settle(problem)
    out = {i for i, a in _verdicts(res.problem, 0.01, True).items() if not a}
    out |= {o.id for o, inside in zip(problem.objects, res.inside, strict=True) if not inside}
    return sorted(out)
