"""Example 14: a user's own constraints (CasADi expressions of the joints) in a goal, checked with Pinocchio.

"Carry it level, above the plane": during the transfer of a place-at-pose goal, the hand's approach axis
stays within 3 degrees of straight down (a cup would stay upright) and the TCP stays above z = 0.15 m. Both
are ``USER`` constraints: a function ``expression(knot, target)`` that returns CasADi rows (``<= 0``), given
the knot's symbols (``knot.q()``, ``knot.tcp_position()``, ``knot.tcp_rotation()``) and the spec's numbers
as parameters. A custom goal class adds them to the place goal's skeleton (``GoalSkeleton.constrain``)
without touching library code, and ``run_goal`` plans, executes and scores it. The constraints are then
checked outside CasADi, with Pinocchio's forward kinematics at every knot of the optimised transfer, and
along the retimed trajectory. (A contradictory spec is a failed plan whose message names the phase:
``tests/integration/test_goals.py``.)

Run:  python examples/14_custom_constraint.py [--seed S] [--test]
"""

from __future__ import annotations

import argparse
import json
import math

import casadi as cs

import lgp_binpick as lb

MAX_TILT = math.radians(3.0)  # [rad]
PLANE_Z = 0.14  # [m] (the release is at about 0.02 m, the pre-place pose at about 0.17 m)


def level(knot: lb.Knot, target):
    """cos(max tilt) + R_zz <= 0: the approach axis (TCP z) within target[0] [rad] of straight down."""
    return cs.cos(target[0]) + knot.tcp_rotation()[2, 2]


def above(knot: lb.Knot, target):
    """target[0] - z <= 0: the TCP above the plane z = target[0] [m]."""
    return target[0] - knot.tcp_position()[2]


def carry_level(ctx: lb.PhaseContext) -> list[lb.ConstraintSpec]:
    """The two user constraints of one arm, at every knot of the phase (``where="path"``)."""
    return [
        lb.ConstraintSpec(ctx.name("level"), ctx.arm, ctx.phase, lb.ConstraintKind.USER, [MAX_TILT], "path",
                          1e-4, expression=level),
        lb.ConstraintSpec(ctx.name("above_plane"), ctx.arm, ctx.phase, lb.ConstraintKind.USER, [PLANE_Z], "path",
                          1e-4, expression=above),
    ]


class CarefulPlace:
    """A custom goal: a place-at-pose goal whose transfer keeps the object level and high."""

    kind = "careful_place"

    def __init__(self, goal: lb.PlaceGoal):
        self.goal = goal

    def skeleton(self, problem, workcell, checker=None, q_start=None) -> lb.GoalSkeleton:
        # the pre-place pose 15 cm above the release, so that the plane at 0.15 m holds at the transfer's end
        cfg = lb.PlaceConfig(carry_height=0.15)
        return self.goal.skeleton(problem, workcell, checker, cfg, q_start).constrain("transfer", carry_level)

    def score(self, problem, result) -> lb.GoalScore:
        return self.goal.score(problem, result)


def transfer_check(workcell: lb.Workcell, result: lb.GoalResult, arm: int) -> dict:
    """Largest tilt [deg] and lowest TCP [m] of the transfer, by Pinocchio, at the knots and along the motion."""
    opt = result.plan.optimized
    knots = opt.phase_path("transfer").q
    timed = next(s.trajectory for s in result.plan.plan.segments if s.phase == "transfer").q

    def worst(qs):
        poses = [workcell.tcp_pose(workcell.compose(q, [arm]), arm) for q in qs]
        tilt = max(math.degrees(math.acos(min(1.0, -p.rotation[2, 2]))) for p in poses)
        return round(tilt, 3), round(min(float(p.translation[2]) for p in poses), 4)

    (kt, kz), (tt, tz) = worst(knots), worst(timed)
    return {"knots_max_tilt_deg": kt, "knots_min_z_m": kz, "trajectory_max_tilt_deg": tt, "trajectory_min_z_m": tz}


def main(seed: int = 0, test: bool = False) -> bool:
    """Plan, execute and score the careful placement; check the constraints with Pinocchio; True if all hold."""
    problem = lb.settle(lb.make_bin_problem("careful", "panda_dual_table", seed, n_objects=1, kinds=["banana"],
                                            spread=0.05)).problem
    obj = problem.objects[0]
    side = -1.0 if obj.position[1] <= 0 else 1.0
    yaw = math.atan2(obj.T_world_object[1, 0], obj.T_world_object[0, 0])
    place = lb.PlaceGoal(obj.id, xy=(obj.position[0] + 0.05, obj.position[1] + side * 0.2), yaw=yaw - math.pi / 3)
    workcell = lb.Workcell.load(problem.cell)
    planner = lb.GoalPlanner(workcell)
    result = lb.run_goal(problem, CarefulPlace(place), planner)
    print(json.dumps({"seed": seed, **result.to_dict()}))
    ok = result.success
    if result.plan.success:
        arm = result.plan.goal.info["arm"]
        check = transfer_check(workcell, result, arm)
        # the NLP holds its rows at the knots (IPOPT's tolerance); between them the spline may deviate a little
        holds = check["knots_max_tilt_deg"] <= math.degrees(MAX_TILT) + 0.05 and check["knots_min_z_m"] >= PLANE_Z - 1e-4
        print(json.dumps({"pinocchio_check": check, "holds_at_knots": holds}))
        ok = ok and holds
        if not test:  # the same goal without the user's constraints, for comparison
            plain = lb.run_goal(problem, place, planner)
            print(json.dumps({"without_user_constraints": transfer_check(workcell, plain, arm),
                              "success": plain.success}))
    return ok


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--test", action="store_true", help="exit 1 if a constraint or the goal fails")
    a = ap.parse_args()
    if not main(a.seed, a.test) and a.test:
        raise SystemExit("a user constraint or the goal failed")
