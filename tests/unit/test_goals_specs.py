"""User constraints as specs: validation, and errors in a user's expression that name the phase and constraint."""

from __future__ import annotations

import numpy as np
import pytest

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.skeleton import ConstraintKind, ConstraintSpec


def _expr(knot, target):
    return target[0] - knot.tcp_position()[2]


def test_a_user_constraint_needs_an_expression_and_names_its_phase():
    with pytest.raises(InvalidInputError, match=r"'round0/a0/above'.*phase 'hover'.*expression"):
        ConstraintSpec("round0/a0/above", 0, "hover", ConstraintKind.USER, [0.2], "path")
    with pytest.raises(InvalidInputError, match="only"):
        ConstraintSpec("round0/a0/p", 0, "hover", ConstraintKind.TCP_HEIGHT, [0.2], expression=_expr)
    with pytest.raises(InvalidInputError, match="unknown kind 'sideways'.*valid kinds"):
        ConstraintSpec("round0/a0/p", 0, "hover", "sideways", [0.2])


def test_a_user_constraint_takes_any_number_of_parameters_and_keys_its_expression():
    c = ConstraintSpec("round0/a0/above", 0, "hover", "user", [0.2, 0.3, 0.4], "path", expression=_expr)
    assert c.target.shape == (3,) and not c.is_equality
    d = ConstraintSpec("round1/a0/above", 0, "hover", "user", [9.0, 9.0, 9.0], "path", expression=_expr)
    assert c.key == d.key  # the same structure: one program for both
    e = ConstraintSpec("round0/a0/above", 0, "hover", "user", [0.2, 0.3, 0.4], "path", expression=lambda k, t: t[0])
    assert e.key != c.key  # another expression is another program
    eq = ConstraintSpec("round0/a0/above", 0, "hover", "user", [], "end", expression=_expr, equality=True)
    assert eq.is_equality and eq.target.size == 0


def test_errors_in_the_expression_name_the_constraint_and_phase(single):
    from lgp_binpick.motion.optimize import OptimizeConfig, TrajectoryOptimizer
    from lgp_binpick.skeleton import PhaseSpec, Skeleton
    from lgp_binpick.types import Grasp, JointAction

    g = Grasp(np.array([0.5, 0.0, 0.05]), 0.0, 0.03)

    def broken(knot, target):
        return knot.tcp_position()[7]  # index out of range

    def other_arm(knot, target):
        return knot.tcp_position(1)[2]

    opt = TrajectoryOptimizer(single, OptimizeConfig(collisions=False))
    for fn, msg in ((broken, "raised"), (other_arm, "not moved by the skeleton"), (lambda k, t: "z", "CasADi")):
        def factory(ctx, fn=fn):
            return [ConstraintSpec(ctx.name("mine"), ctx.arm, ctx.phase, "user", [0.1], "path", expression=fn)]

        sk = Skeleton.from_action(JointAction((g,)), single, phases=[PhaseSpec("hover", factory)])
        with pytest.raises(InvalidInputError, match=rf"'round0/a0/mine' of phase 'hover'.*{msg}"):
            opt.build(sk)


def _high(knot, target):
    return knot.tcp_position()[2] - target[0]


def test_a_user_cost_term_is_named_in_the_program_and_shapes_the_motion(single):
    """A cost pulling the TCP towards z = 0.7 m over the approach raises it (checked with Pinocchio FK)."""
    from lgp_binpick.motion.optimize import OptimizeConfig, TrajectoryOptimizer
    from lgp_binpick.skeleton import CostSpec, PhaseSpec, Skeleton, pick_phases
    from lgp_binpick.types import Grasp, JointAction

    g = Grasp(np.array([0.55, 0.1, 0.05]), 0.3, 0.03)
    base = pick_phases()

    def lofty(ctx):
        return [*base[0].constraints(ctx), CostSpec(ctx.name("lofty"), ctx.arm, ctx.phase, ConstraintKind.USER, [0.7],
                                                    "path", expression=_high, weight=30.0)]

    opt = TrajectoryOptimizer(single, OptimizeConfig(collisions=False, fallback=""))
    heights = {}
    for name, first in (("plain", base[0]), ("lofty", PhaseSpec("approach", lofty))):
        sk = Skeleton.from_action(JointAction((g,)), single, phases=[first, *base[1:3]])
        prog = opt.build(sk)
        assert ("round0/a0/lofty" in prog.cost_terms) == (name == "lofty")
        assert not any("lofty" in n for n in prog.row_names)  # a cost, not a constraint
        r = opt.solve(sk, program=prog)
        assert r.success, r.message
        q = r.phase_path("approach").q
        heights[name] = float(np.mean([single.tcp_pose(single.compose(k, [0]), 0).translation[2] for k in q[1:-1]]))
    assert heights["lofty"] > heights["plain"] + 0.02
    with pytest.raises(InvalidInputError, match="weight must be finite"):
        CostSpec("round0/a0/c", 0, "approach", "user", [0.7], expression=_high, weight=-1.0)
    with pytest.raises(InvalidInputError, match="a cost term is a 'user' expression"):
        CostSpec("round0/a0/c", 0, "approach", "tcp_height", [0.7])


def test_a_contradictory_spec_names_its_phase_in_the_optimisers_result(single):
    """Without the goal layer: the optimiser's violations carry the phase of each skeleton constraint."""
    from lgp_binpick.motion.optimize import OptimizeConfig, TrajectoryOptimizer
    from lgp_binpick.skeleton import PhaseSpec, Skeleton, pick_phases
    from lgp_binpick.types import Grasp, JointAction

    g = Grasp(np.array([0.55, 0.1, 0.05]), 0.3, 0.03)
    base = pick_phases()

    def impossible(ctx):  # the whole approach above 0.6 m, yet it ends at the pre-grasp, 0.15 m high
        return [*base[0].constraints(ctx), ConstraintSpec(ctx.name("sky"), ctx.arm, ctx.phase, "user", [0.6], "path",
                                                          expression=_expr)]

    sk = Skeleton.from_action(JointAction((g,)), single, phases=[PhaseSpec("approach", impossible), *base[1:3]])
    r = TrajectoryOptimizer(single, OptimizeConfig(collisions=False, fallback="", max_iter=40)).solve(sk)
    assert not r.success
    assert ("round0/a0/sky", "approach") in {(v.name, v.phase) for v in r.violations}
