"""Which arms can grasp each object of a problem, as the loop's task level decides it.

An arm can grasp an object when one of the object's oracle grasps (:func:`~lgp_binpick.pipeline.oracle_grasps`:
its analytic top-down grasps, none for an object tilted more than 35 degrees from lying flat), raised where
the finger pads would reach into the table as the loop raises its proposals
(:func:`~lgp_binpick.pipeline.raised_grasps`), is a candidate of that arm in the action space the loop builds
from them (:meth:`~lgp_binpick.task.ActionSpace.build` with the loop's default
:class:`~lgp_binpick.task.ActionSpaceConfig`: a few grasps kept per object, pre-grasp and grasp IK, each
configuration collision-free alone with the fingers open as the round opens them, against the loop's
planning checker with its default margins). Each object is judged alone: the objects lying over it leave
the bin before it does.

The built-in problems draw again, from their seed, every object that :func:`ungraspable` names
(:func:`~lgp_binpick.problem.make_bin_problem`'s ``redraw``): each object they spawn is graspable by some
arm where it was placed (the kinematic world's pose) and once the MuJoCo world has settled it
(:func:`~lgp_binpick.sim.settle.settle`, deterministic: the world settles the same poses to the same state).
"""

from __future__ import annotations

from lgp_binpick.problem import Problem

_TOOLS: dict = {}


def _tools(problem: Problem):
    """The workcell and the loop's planning checker of the problem's cell (built once per cell)."""
    if problem.cell not in _TOOLS:
        from lgp_binpick.pipeline import PipelineConfig, planning_checker
        from lgp_binpick.workcell import Workcell

        cfg = PipelineConfig()
        workcell = Workcell.load(problem.cell)
        _TOOLS[problem.cell] = (workcell, planning_checker(workcell, cfg.arm_margin, cfg.wall_margin))
    return _TOOLS[problem.cell]


def graspable_arms(problem: Problem, workcell=None, checker=None, spacing: float = 0.01) -> dict[int, tuple[int, ...]]:
    """Per object id, the arms that can grasp it at its pose in ``problem`` (see the module docstring).

    Args:
        problem: the objects and their poses.
        workcell, checker: the problem's cell and the checker to judge with (default: the loop's planning
            checker with :class:`~lgp_binpick.pipeline.PipelineConfig`'s margins).
        spacing: of the oracle grasps along each grasp segment [m] (the loop's 0.01).
    """
    from lgp_binpick.perception.postprocess import GripperShape
    from lgp_binpick.pipeline import PipelineConfig, oracle_grasps, raised_grasps
    from lgp_binpick.pipeline_perception import lowest_tcp
    from lgp_binpick.task import ActionSpace

    if workcell is None or checker is None:
        workcell, checker = _tools(problem)
    z_min = lowest_tcp(problem.cell.table_top, GripperShape(max_opening=problem.cell.gripper.max_opening))
    grasps = [g for o in problem.objects
              for g in raised_grasps(oracle_grasps(problem, {o.id: o.T_world_object}, spacing), z_min)]
    space = ActionSpace.build(workcell, checker, grasps, PipelineConfig().action_space)
    arms: dict[int, set[int]] = {o.id: set() for o in problem.objects}
    for k, cands in enumerate(space.candidates):
        for c in cands:
            arms[c.object_key].add(k)
    return {i: tuple(sorted(a)) for i, a in arms.items()}


def ungraspable(problem: Problem) -> list[int]:
    """Ids of the objects that no arm can grasp where they were placed or once settled in MuJoCo, or that
    settle outside the bin (the built-in problems' ``redraw``)."""
    from lgp_binpick.sim.settle import settle

    res = settle(problem)
    out = {i for i, a in graspable_arms(problem).items() if not a}
    out |= {i for i, a in graspable_arms(res.problem).items() if not a}
    out |= {o.id for o, inside in zip(problem.objects, res.inside, strict=True) if not inside}
    return sorted(out)
