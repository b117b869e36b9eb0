"""Trajectory optimisation: sphere model, program structure, Jacobians, solved pick motions, failures."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.motion.optimize import OptimizeConfig, OptimizeStatus, TrajectoryOptimizer
from lgp_binpick.motion.spheres import fit_sphere_model
from lgp_binpick.skeleton import ConstraintKind, Skeleton
from lgp_binpick.types import Grasp, JointAction, JointPath

PHASES = ["approach", "descend", "grasp"]


@pytest.fixture(scope="module")
def opt(dual):
    return TrajectoryOptimizer(dual, OptimizeConfig())


def _action(p0, p1, yaw0=0.3, yaw1=0.0):
    return JointAction((Grasp(p0, yaw0, 0.04), Grasp(p1, yaw1, 0.04)))


# ------------------------------------------------------------------------------------------ spheres
def test_spheres_contain_every_mesh_vertex(dual):
    """Every STL vertex (read independently with trimesh) and every finger-box corner lies in a sphere of its link."""
    sm = fit_sphere_model(dual)
    gm = dual.geom_model
    for gid, go in enumerate(gm.geometryObjects):
        k = dual.geometry_arm(gid)
        if k is None:
            continue
        link = dual.geometry_link(gid)
        sph = [s for s in sm.spheres if s.arm == k and s.link == link]
        assert sph, f"no sphere on {go.name}"
        if go.meshPath and go.meshPath.endswith((".stl", ".STL")):
            V = np.asarray(trimesh.load(go.meshPath, force="mesh").vertices) * np.asarray(go.meshScale)
            V = V @ go.placement.rotation.T + go.placement.translation
            sets = [V]
        else:  # finger boxes at the current opening, closed and fully open
            sets = []
            for opening in np.linspace(0.0, 0.08, 33):
                dual.set_gripper(k, opening)
                h = np.asarray(gm.geometryObjects[gid].geometry.halfSide)
                c = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
                P = gm.geometryObjects[gid].placement
                sets.append(c @ P.rotation.T + P.translation)
            dual.set_gripper(k, dual.spec.gripper.max_opening)
        for V in sets:
            inside = np.zeros(len(V), bool)
            for s in sph:
                assert s.joint_id == go.parentJoint
                inside |= np.linalg.norm(V - s.center, axis=1) <= s.radius + 1e-9
            assert inside.all(), f"{go.name}: {np.count_nonzero(~inside)} vertices outside the spheres"


def test_gated_pairs_really_stay_apart(dual, rng):
    """Pairs the reach gate drops are never within the gate distance on random configurations."""
    sm = fit_sphere_model(dual)
    gate = 0.1
    kept = set(sm.arm_arm_pairs(0, 1, gate))
    dropped = [(a, b) for a in sm.arm_spheres(0) for b in sm.arm_spheres(1) if (a, b) not in kept]
    assert dropped and len(kept) < len(sm.arm_spheres(0)) * len(sm.arm_spheres(1))
    rad = np.array([s.radius for s in sm.spheres])
    for _ in range(200):
        C = sm.centers(dual, dual.random_configuration(rng))
        for a, b in dropped:
            assert np.linalg.norm(C[a] - C[b]) - rad[a] - rad[b] > gate


# ------------------------------------------------------------------------------------------ program
def test_program_is_named_and_built_once(dual, opt):
    sk = Skeleton.from_action(_action([0.40, -0.08, 0.04], [0.52, 0.08, 0.04]), dual).sub(PHASES)
    prog = opt.build(sk)
    d = prog.describe()
    for name in ("round0/a0/grasp_position", "round0/a1/pregrasp_yaw", "round0/a0/descend_line"):
        assert name in d["rows"]
    assert any(n.startswith("collision/a0-a1/") for n in prog.row_names)
    assert set(prog.cost_terms) == {"duration", "smoothness", "path"}  # the default time-optimal formulation
    assert prog.free_time and prog.n_x == prog.n_knots * prog.dof + len(prog.phase_knots)
    builds = opt.builds
    sk2 = Skeleton.from_action(_action([0.45, -0.05, 0.03], [0.50, 0.1, 0.05], 1.0, -0.5), dual, round_index=4).sub(PHASES)
    assert opt.build(sk2) is prog and opt.builds == builds


def test_constraint_jacobian_matches_finite_differences(dual, opt, rng):
    sk = Skeleton.from_action(_action([0.40, -0.08, 0.04], [0.52, 0.08, 0.04]), dual).sub(PHASES)
    prog = opt.build(sk)
    Q = opt._seed_knots(prog, sk, None, None)
    Q = Q + rng.normal(0, 0.05, Q.shape)
    T = opt._seed_durations(prog, Q)
    p = opt.parameters(prog, sk, None, None, Q, T)
    x = prog.pack_x(Q, T) + rng.normal(0, 1e-3, prog.n_x)
    J = np.array(prog.jac_fn(x, p))
    cols = rng.choice(prog.n_x, 40, replace=False)
    eps = 1e-6
    for c in cols:
        e = np.zeros(prog.n_x)
        e[c] = eps
        fd = (np.array(prog.g_fn(x + e, p)) - np.array(prog.g_fn(x - e, p))).ravel() / (2 * eps)
        np.testing.assert_allclose(J[:, c], fd, atol=1e-5, rtol=1e-4)


# -------------------------------------------------------------------------------------------- solve
def test_optimised_motion_reaches_the_grasp_respects_bounds_and_is_collision_free(dual, opt):

    action = _action([0.40, -0.08, 0.04], [0.52, 0.08, 0.04])
    sk = Skeleton.from_action(action, dual).sub(PHASES)
    r = opt.solve(sk)
    assert r.success, r.message
    assert r.status == OptimizeStatus.SUCCESS and not r.violations
    q = r.path.q
    # grasp and pre-grasp poses by Pinocchio (independent of the CasADi expressions)
    for k, g in enumerate(action.grasps):
        T = dual.tcp_pose(dual.compose(q[-1], (0, 1)), k)
        assert np.linalg.norm(T.translation - g.position) < 1e-3
        assert T.rotation[:, 2] @ g.approach > 0.999
        assert abs(T.rotation[:, 1] @ g.rotation[:, 0]) < 1e-3  # yaw up to the half turn
        end_approach = r.phase_knots[0][2]
        Tp = dual.tcp_pose(dual.compose(q[end_approach], (0, 1)), k)
        assert np.linalg.norm(Tp.translation - g.T_world_tcp(dual.spec.gripper.pregrasp_offset)[:3, 3]) < 1e-3
    assert r.max_position_error < 1e-3
    np.testing.assert_allclose(q[0], dual.q_home, atol=1e-6)
    assert np.all(q >= dual.lower - 1e-9) and np.all(q <= dual.upper + 1e-9)
    dt = np.diff(r.times)
    assert np.all(np.abs(np.diff(q, axis=0)) <= dual.velocity_limit * dt[:, None] + 1e-6)
    full = np.array([dual.compose(x, (0, 1)) for x in q])
    assert CollisionChecker(dual).path_valid(full, 0.01)
    # the reported clearance (the sphere model at the knots) is a lower bound of the exact-mesh one there,
    # to the model check's 2 mm grid
    exact = min(CollisionChecker(dual).exact_min_distance(x).distance for x in full)
    assert r.min_clearance <= exact + 2e-3
    # the first valid iterate passes the same independent checks, no later than the converged solve
    fv = r.first_valid
    assert fv is not None and 0 <= r.timings_ms["first_valid_iteration"] <= r.timings_ms["iterations"]
    np.testing.assert_allclose(fv.q[0], dual.q_home, atol=1e-4)
    assert CollisionChecker(dual).path_valid(np.array([dual.compose(x, (0, 1)) for x in fv.q]), 0.01)
    for k, g in enumerate(action.grasps):
        assert np.linalg.norm(dual.tcp_pose(dual.compose(fv.q[-1], (0, 1)), k).translation - g.position) < 1e-3
    # a second grasp reuses the program
    builds = opt.builds
    r2 = opt.solve(Skeleton.from_action(_action([0.42, -0.06, 0.05], [0.50, 0.06, 0.04], 0.0, 0.5), dual).sub(PHASES))
    assert r2.success, r2.message
    assert opt.builds == builds and r2.timings_ms["build"] == 0.0


def test_unreachable_grasp_is_a_failed_result_naming_the_constraint(dual, opt):
    sk = Skeleton.from_action(_action([1.4, -0.05, 0.04], [0.52, 0.08, 0.04]), dual).sub(PHASES)
    r = opt.solve(sk)
    assert not r.success and r.status == OptimizeStatus.SEED_FAILED
    # with a seed (a straight line to somewhere) it is the solver that fails, naming the constraints
    seed = JointPath((0, 1), np.linspace(dual.q_home, dual.q_home + 0.3, 12))
    r = opt.solve(sk, seed=seed)
    assert not r.success
    assert r.status in (OptimizeStatus.SOLVER_FAILED, OptimizeStatus.CONSTRAINT_VIOLATION)
    names = [v.name for v in r.violations]
    assert any(n.startswith("round0/a0/") and "position" in n for n in names), names


def test_bad_input_raises(dual, opt):
    sk = Skeleton.from_action(_action([0.40, -0.08, 0.04], [0.52, 0.08, 0.04]), dual).sub(PHASES)
    with pytest.raises(InvalidInputError):
        opt.solve(sk, seed=np.zeros((5, 7)))
    with pytest.raises(InvalidInputError):
        opt.solve(sk, seed=JointPath((0,), np.zeros((4, 7))))
    with pytest.raises(InvalidInputError):
        OptimizeConfig(margin_arms=float("nan"))
    with pytest.raises(InvalidInputError):
        OptimizeConfig(t_min=2.0, t_max=1.0)
    with pytest.raises(InvalidInputError):
        Skeleton.from_action(JointAction((None, None)), dual)
    with pytest.raises(InvalidInputError):
        Skeleton.from_action(_action([0.4, 0, 0.04], [0.5, 0, 0.04]), dual, q_start=np.zeros(3))


def test_skeleton_translates_actions_into_named_specs(dual):
    action = JointAction((None, Grasp([0.5, 0.1, 0.04], 0.2, 0.04)))
    sk = Skeleton.from_action(action, dual, round_index=3)
    assert sk.arms == (1,)
    assert sk.phase_names == ("approach", "descend", "grasp", "lift", "transfer", "place", "retreat")
    c = sk.constraint("round3/a1/grasp_position")
    np.testing.assert_allclose(c.target, [0.5, 0.1, 0.04])
    lift = sk.constraint("round3/a1/lift_position")
    assert lift.target[2] == pytest.approx(0.04 + dual.spec.gripper.lift_height)
    place = sk.constraint("round3/a1/place_height")
    assert place.target[0] == pytest.approx(dual.spec.arms[1].drop_zone.center[2] + dual.spec.gripper.transfer_height)
    assert sk.constraint("round3/a1/home").kind == ConstraintKind.JOINT_STATE
    assert all(not n.startswith("round3/a0/") for n in sk.names)
    with pytest.raises(KeyError):
        sk.constraint("round3/a1/nope")


# ------------------------------------------------------------------------------- time-optimal program
def _swing_skeleton(dual, distance: float):
    """One moving phase: arm a0's first joint turns by ``distance`` [rad] from home, rest to rest; a1 stays."""
    from lgp_binpick.skeleton import PhaseSpec

    def swing(ctx):
        goal = ctx.q_start.copy()
        if ctx.arm == 0:
            goal[0] += distance
        return [ctx.spec("start", ConstraintKind.JOINT_STATE, ctx.q_start, where="start"),
                ctx.spec("goal", ConstraintKind.JOINT_STATE, goal)]

    return Skeleton.from_action(_action([0.40, -0.08, 0.04], [0.52, 0.08, 0.04]), dual, phases=[PhaseSpec("swing", swing)])


@pytest.mark.parametrize("distance", [1.0, 0.2])
def test_time_optimal_program_reaches_the_analytic_minimum_time(dual, distance):
    """A single joint at its velocity and acceleration limits: bang-coast-bang, T* = D/v + v/a when D > v²/a,
    bang-bang T* = 2 sqrt(D/a) otherwise; the program's duration and TOPPRA's retiming of its path match it."""
    from lgp_binpick.motion.retime import retime

    v, a = dual.velocity_limit[0], dual.acceleration_limit[0]
    t_star = distance / v + v / a if distance > v * v / a else 2 * np.sqrt(distance / a)
    opt = TrajectoryOptimizer(dual, OptimizeConfig(collisions=False, default_intervals=8, fallback=""))
    r = opt.solve(_swing_skeleton(dual, distance))
    assert r.success, r.message
    assert abs(r.times[-1] - t_star) < 0.01 * t_star
    rr = retime(dual, r.path, rest=r.rest_knots)
    assert rr.success and abs(rr.duration - t_star) < 0.02 * t_star
    # its finite-difference velocities and accelerations respect the limits (an independent numpy check)
    q, t = r.path.q, r.times
    h = np.diff(t)[:, None]
    assert np.all(np.abs(np.diff(q, axis=0)) <= dual.velocity_limit * h + 1e-4)
    acc = np.diff(q, 2, axis=0) / h[1:] ** 2
    assert np.all(np.abs(acc) <= dual.acceleration_limit * 1.01 + 1e-4 / h[1:] ** 2)


def test_smooth_formulation_is_still_available(dual):
    opt = TrajectoryOptimizer(dual, OptimizeConfig(formulation="smooth", collisions=False))
    prog = opt.build(_swing_skeleton(dual, 0.5))
    assert {"acceleration", "length", "duration"} <= set(prog.cost_terms) and not prog.free_time
    r = opt.solve(_swing_skeleton(dual, 0.5))
    assert r.success, r.message
    with pytest.raises(InvalidInputError, match="formulation"):
        OptimizeConfig(formulation="fastest")
    with pytest.raises(InvalidInputError, match="fallback"):
        OptimizeConfig(fallback="sqp")


def test_timed_seed_is_sampled_at_uniform_times_per_phase(dual, opt):
    from lgp_binpick.types import JointTrajectory

    sk = Skeleton.from_action(_action([0.40, -0.08, 0.04], [0.52, 0.08, 0.04]), dual).sub(PHASES)
    prog = opt.build(sk)
    # a linear trajectory of both arms in 1.2 s whose descend starts at 0.9 s
    t = np.linspace(0.0, 1.2, 121)
    q0, q1 = dual.q_home, dual.q_home + 0.3
    q = q0 + (t / 1.2)[:, None] * (q1 - q0)
    qd = np.repeat(((q1 - q0) / 1.2)[None], len(t), 0)
    tr = JointTrajectory((0, 1), t, q, qd, np.zeros_like(q), (("approach", 0.0), ("descend", 0.9)))
    Q, T = opt.trajectory_seed(prog, tr)
    np.testing.assert_allclose(T, [0.9, 0.3])
    (_, a0, b0), (_, a1, b1) = prog.phase_knots
    np.testing.assert_allclose(Q[b0], q0 + 0.75 * (q1 - q0), atol=1e-9)  # the phase boundary at t = 0.9 s
    np.testing.assert_allclose(Q[a0 + 1], q0 + (0.9 / (b0 - a0) / 1.2) * (q1 - q0), atol=1e-9)
    np.testing.assert_allclose(Q[-1], q1, atol=1e-9)
    with pytest.raises(InvalidInputError, match="descend"):
        opt.trajectory_seed(prog, JointTrajectory((0, 1), t, q, qd, np.zeros_like(q), (("approach", 0.0),)))


def test_a_collision_left_by_the_repairs_is_refined_with_more_intervals(dual):
    """One interval on a two-arm swap is the straight joint line, which collides (so do its repairs); with
    ``refine_factor`` 8 the program is solved again with 8 intervals and passes the exact-mesh check."""
    from lgp_binpick.motion.optimising_planner import SEGMENT_PHASE, segment_skeleton
    from lgp_binpick.motion.scenarios import scenarios

    p = scenarios(dual, "swap", 1, seed=0)[0]
    assert not p.straight_valid
    sk = segment_skeleton(dual, p.q_start, p.q_goal, (0, 1))
    seed = {SEGMENT_PHASE: JointPath((0, 1), np.vstack([p.q_start, p.q_goal]))}
    coarse = dict(intervals={SEGMENT_PHASE: 1}, fallback="")
    r1 = TrajectoryOptimizer(dual, OptimizeConfig(**coarse, refine_factor=1)).solve(sk, seed=seed)
    assert r1.status == OptimizeStatus.COLLISION and "refined" not in r1.timings_ms
    r8 = TrajectoryOptimizer(dual, OptimizeConfig(**coarse, refine_factor=8)).solve(sk, seed=seed)
    assert r8.success and r8.timings_ms["refined"] == 1 and len(r8.path.q) == 9
    checker = CollisionChecker(dual)
    assert checker.path_valid(np.array([dual.compose(q, (0, 1)) for q in r8.path.q]), 0.01)
    with pytest.raises(InvalidInputError, match="refine_factor"):
        OptimizeConfig(refine_factor=0)


def test_a_sphere_pair_left_inside_its_margin_fails_the_result_by_name(dual):
    """Without slot re-selections or repairs (the previous 4 slots), a two-arm swap's solution leaves an arm pair
    inside its margin at a knot where no slot watched it; measured here independently (Pinocchio's sphere
    centres, every pair of the two arms), the named knot is inside the margin and the result fails by that name."""
    from lgp_binpick.collision import CollisionChecker
    from lgp_binpick.commands.bench_family import segment_optimizer_config, segment_problem
    from lgp_binpick.motion.scenarios import scenarios

    p = scenarios(dual, "swap", 4, seed=0, checker=CollisionChecker(dual))[3]
    cfg = segment_optimizer_config(arm_slots=4, env_slots=3, reselect=0, repair_attempts=0, refine_factor=1,
                                   first_valid=False)
    opt = TrajectoryOptimizer(dual, cfg)
    r = opt.solve(segment_problem(dual, p.q_start, p.q_goal), seed={"move": JointPath((0, 1), np.vstack([p.q_start, p.q_goal]))})
    assert not r.success and r.status == OptimizeStatus.CONSTRAINT_VIOLATION, r.message
    v = r.violations[0]
    assert v.name == f"collision/a0-a1/k{v.knot}" and 0 < v.knot < len(r.path.q) - 1  # an interior knot
    sm = opt.spheres
    rad = np.array([s.radius for s in sm.spheres])
    a0, a1 = sm.arm_spheres(0), sm.arm_spheres(1)
    C = sm.centers(dual, dual.compose(r.path.q[v.knot], (0, 1)))
    d = np.linalg.norm(C[a0][:, None] - C[a1][None], axis=2) - rad[a0][:, None] - rad[a1][None]
    assert d.min() - cfg.margin_arms == pytest.approx(-v.value, abs=1e-6)
