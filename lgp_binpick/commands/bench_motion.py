"""``lgp-binpick bench motion``: sampled vs optimised pick motions, each retimed by TOPPRA.

Protocol. Each scenario is a two-phase pick motion of *all* arms of the cell together: ``approach``
(start -> pre-grasp) and ``descend`` (pre-grasp -> grasp), stopping at the grasp. Start and grasps are
drawn so that the arms cross or work close together (:func:`draw_crossing_action`): with probability ``--cross``
every arm starts high over the other arm's half of the bin and grasps on its own half (the arms swap
sides), otherwise they start at home and both grasp within 0.16 m of the bin centre. A scenario is kept
when the start is collision-free, every arm reaches its grasp (pre-grasp and grasp IK), the pre-grasp and
grasp configurations of all arms are collision-free together, and so is the straight descend between them. It is *hard* when the straight joint
motion start -> pre-grasp collides. Scenarios are drawn until at least ``--hard-fraction`` of them are hard
(easy ones beyond the remaining quota are redrawn; ``scenarios_drawn`` counts every draw).

Per scenario, three paths, each retimed with :func:`lgp_binpick.motion.retime.retime` with the *same*
settings (TOPPRA, the Panda limits, rest at both ends, at least ``--retime-grid`` = 200 grid points per piece
and 10 per path segment beyond that, the chord-length path parameter, the dense limit check within 2 %,
re-checked on the exact meshes, up to 5 densifications of a spline that collides):

* ``sampled_raw``: the sampling planner's path (:class:`~lgp_binpick.motion.sampling.SamplingPlanner`,
  default algorithm, straight motion first) before simplification, plus the straight descend;
* ``sampled``: the same after simplification (the baseline of the ratios);
* ``optimised``: :class:`~lgp_binpick.motion.optimize.TrajectoryOptimizer` on the skeleton's
  ``approach, descend, grasp`` phases (TCP at the pre-grasp and grasp poses), warm-started from the
  simplified sampled path with its TOPPRA timing (time-optimal formulation; the smooth one starts from the
  path). If the chord-length spline of the optimised knots fails the retiming's checks, it is retimed with
  the knot times as the parameter (``retime_parameter``); a sampled path has no second parameterisation.

Lower bounds, to read the ratios against: ``joint_bound_s`` is the time that the slowest joint alone needs,
at its limits, from rest at the start to rest at the scenario's grasp configuration; ``joint_bound_ik_s``
the same minimised over IK solutions of the grasp poses (both yaw branches, 8 seeds each), a bound for any
motion ending at the grasp (:func:`joint_bound_ik`).

Metrics: execution duration [s], joint-space and TCP path lengths, RMS and max jerk, minimum clearance on
the meshes (convex hulls, at states along the trajectory) [m], and compute time per stage [ms]. The
refinement time is the optimiser's solve time (IPOPT, re-selections of the collision slots included),
without the one-off build of the program and without the exact-mesh verification (reported apart); it is
reported as wall time (``median_refine_ms``) and as process time (``median_refine_cpu_ms``, which is what a
loaded machine does not inflate); ``median_refine_with_select_ms`` adds the (Python) selection of the
collision slots between the solves.
Writes ``DIR/motion.json`` and ``DIR/motion.png``; prints the summary JSON; a progress bar on stderr.

With ``--family NAME`` (crossing, swap, reach_around, narrow, handover_meet: :mod:`lgp_binpick.motion.scenarios`)
it runs the hard-motion table instead (:mod:`lgp_binpick.commands.bench_family`, planners and optimiser) and writes
``DIR/motion.json`` and ``DIR/motion.png``.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

VARIANTS = ("sampled_raw", "sampled", "optimised")


def register(subparsers) -> None:
    p = subparsers.add_parser("motion", help="sampled vs optimised motions, retimed (motion.json, motion.png)",
                              description=__doc__.splitlines()[0])
    p.add_argument("--cell", default="panda_dual", help="cell name or file (default panda_dual)")
    p.add_argument("--scenarios", type=int, default=100, help="number of scenarios (default 100)")
    p.add_argument("--seed", type=int, default=0, help="seed of the scenarios and planners (default 0)")
    p.add_argument("--out", default="results/bench_motion", help="output folder (default results/bench_motion)")
    p.add_argument("--cross", type=float, default=0.8, help="probability of a crossing start (default 0.8)")
    p.add_argument("--hard-fraction", type=float, default=0.4,
                   help="at least this fraction of the scenarios has a colliding straight motion (default 0.4)")
    p.add_argument("--time-limit", type=float, default=10.0,
                   help="sampling planner wall-clock safety cap [s]; its budget is PlannerConfig.max_checks (default 10)")
    p.add_argument("--clearance-samples", type=int, default=12, help="states per trajectory for the clearance")
    p.add_argument("--optimizer", default="{}", help='OptimizeConfig fields as JSON, e.g. \'{"w_acc": 1.0}\'')
    p.add_argument("--retime-grid", type=int, default=200,
                   help="TOPPRA grid points per piece at least (10 per path segment beyond), for every variant (default 200)")
    p.add_argument("--bound-ik-tries", type=int, default=8,
                   help="IK seeds per yaw branch and arm for the lower bound joint_bound_ik_s (default 8)")
    p.add_argument("--no-plot", action="store_true", help="do not write motion.png")
    p.add_argument("--save-motions", action="store_true",
                   help="also write DIR/motions/scenario_NNN.npz (sampled and optimised, retimed) for `lgp-binpick view`")
    p.add_argument("--family", default=None,
                   help="run the hard-motion table on a scenario family instead (crossing, swap, reach_around, narrow, "
                        "handover_meet; lgp_binpick.commands.bench_family)")
    p.add_argument("--planners-time-limit", dest="family_time_limit", type=float, default=None,
                   help="with --family: the planners' time limit [s] (default 1: success within 1 s)")
    p.set_defaults(func=run)


def draw_crossing_action(workcell, checker, rng: np.random.Generator, cross: float, max_tries: int = 200):
    """A start state and a joint action of all arms that make the arms work close together or cross.

    With probability ``cross`` every arm grasps on its own half of the bin, and one arm (drawn at random)
    starts low in the bin on the next arm's half, beyond that arm's grasp (which lies within 6 cm of the
    centre line; a top-down IK pose 0.05-0.15 m over the table, 0.12-0.2 m from the centre line), the others
    at home: the crossing arm must sweep back across the other arm's way in. Otherwise the arms start at home and both grasp within 0.16 m of the bin centre.
    Returns ``(q_start (nq,), action, grasp configurations, crossing)`` or None.
    """
    from lgp_binpick.kinematics import IKConfig, grasp_configurations, solve_grasp_ik
    from lgp_binpick.transforms import grasp_rotation
    from lgp_binpick.types import Grasp, JointAction

    spec = workcell.spec
    spec.require("bin", "bench motion's grasps (drawn in the bin)")
    cx, cy = spec.bin.center
    lx, ly, _ = spec.bin.inner_size
    inset = 0.1
    arms = list(range(workcell.n_arms))
    for _ in range(max_tries):
        crossing = bool(rng.random() < cross)
        crosser = int(rng.integers(len(arms)))
        grasps, starts = [], []
        ok = True
        for k in arms:
            own = float(np.sign(workcell.arms[k].T_world_base.translation[1] - cy)) or 1.0
            if crossing:  # every arm grasps on its own half, the crossed arm near the centre line
                x = rng.uniform(cx - lx / 2 + inset, cx + lx / 2 - inset)
                y = cy + own * (rng.uniform(0.0, 0.06) if k == (crosser + 1) % len(arms) else rng.uniform(0.0, ly / 2 - inset))
            else:  # both near the centre
                rr, a = 0.16 * np.sqrt(rng.random()), rng.uniform(0, 2 * np.pi)
                x = float(np.clip(cx + rr * np.cos(a), cx - lx / 2 + inset, cx + lx / 2 - inset))
                y = float(np.clip(cy + rr * np.sin(a), cy - ly / 2 + inset, cy + ly / 2 - inset))
            grasps.append(Grasp([x, y, rng.uniform(0.03, 0.05)], rng.uniform(-np.pi / 2, np.pi / 2), 0.04))
        for k in arms:
            if not crossing or k != crosser:
                starts.append(workcell.arm(k).home)
                continue
            # the crossing arm starts low in the bin beyond the next arm's grasp, on that arm's half
            nxt = (k + 1) % len(arms)
            other = grasps[nxt].position
            side = float(np.sign(workcell.arms[nxt].T_world_base.translation[1] - cy)) or 1.0
            T = np.eye(4)
            T[:3, :3] = grasp_rotation([0, 0, -1], rng.uniform(-np.pi / 2, np.pi / 2))
            T[:3, 3] = [other[0] + rng.uniform(-0.05, 0.05), cy + side * rng.uniform(0.12, 0.2), rng.uniform(0.05, 0.15)]
            r = solve_grasp_ik(workcell, k, T, None, IKConfig(restarts=4), rng)
            if not r.success:
                ok = False
                break
            starts.append(r.q)
        if not ok:
            continue
        q_start = workcell.compose(np.concatenate(starts), arms)
        if not checker.is_valid(q_start):
            continue
        gcs = {}
        for k, g in enumerate(grasps):
            gc = grasp_configurations(workcell, k, g, checker)
            if not gc.success:
                break
            gcs[k] = gc
        if len(gcs) < len(grasps):
            continue
        q_pre = workcell.compose(np.concatenate([gcs[k].q_pregrasp for k in arms]), arms)
        q_g = workcell.compose(np.concatenate([gcs[k].q_grasp for k in arms]), arms)
        if checker.is_valid(q_pre) and checker.is_valid(q_g) and checker.motion_valid(q_pre, q_g, 0.01):
            return q_start, JointAction(tuple(grasps)), gcs, crossing
    return None


def joint_bound(workcell, arms, q_from: np.ndarray, q_to: np.ndarray) -> float:
    """Lower bound [s] on the duration of any rest-to-rest motion between two configurations of ``arms``.

    Each joint alone, at its velocity and acceleration limits, needs ``D/v + v/a`` for a distance ``D > v²/a``
    [rad] and ``2 sqrt(D/a)`` otherwise; the motion takes at least the largest of these. (An optimiser that
    ends at another IK solution of the same grasp pose can go below the bound of these configurations.)
    """
    idx = workcell.arm_indices(arms)
    v, a = workcell.velocity_limit[idx], workcell.acceleration_limit[idx]
    D = np.abs(np.asarray(q_to, float) - np.asarray(q_from, float))
    return float(np.max(np.where(D > v * v / a, D / v + v / a, 2 * np.sqrt(D / a))))


def joint_bound_ik(workcell, action, q_from: np.ndarray, q_grasp: np.ndarray, rng: np.random.Generator,
                   tries: int = 8) -> float:
    """:func:`joint_bound` minimised over IK solutions of every arm's grasp pose [s].

    Per arm, the scenario's grasp configuration and up to ``2 * tries`` more IK solutions of the same grasp
    pose (both yaw branches, seeds drawn around the start) are bounded; the arm's bound is the smallest, the
    motion's the largest over arms. A lower bound (up to the sampling of the IK solutions) for *any* motion
    that starts at rest at ``q_from`` and stops at the grasp, whatever configuration it ends in.
    """
    from lgp_binpick.kinematics import IKConfig, flip_yaw, solve_ik

    out = 0.0
    for i, k in enumerate(action.active_arms):
        sl = slice(7 * i, 7 * i + 7)
        best = joint_bound(workcell, (k,), q_from[sl], q_grasp[sl])
        T = action.grasps[k].T_world_tcp(0.0)
        lo, hi = workcell.lower[workcell.arm_slice(k)], workcell.upper[workcell.arm_slice(k)]
        for Tt in (T, flip_yaw(T)):
            for j in range(tries):
                seed = q_from[sl] if j == 0 else np.clip(q_from[sl] + rng.normal(0.0, 0.3, 7), lo, hi)
                r = solve_ik(workcell, k, Tt, seed, IKConfig(restarts=0), rng)
                if r.success:
                    best = min(best, joint_bound(workcell, (k,), q_from[sl], r.q))
        out = max(out, best)
    return float(out)


def _concat(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.vstack([a, b[1:]]) if np.allclose(a[-1], b[0]) else np.vstack([a, b])


def _metrics(workcell, checker, rr, samples: int) -> dict:
    from lgp_binpick.motion.optimize import clearance
    from lgp_binpick.motion.retime import trajectory_metrics

    if rr.trajectory is None:
        return {"retime_success": False, "retime_status": rr.status.value}
    tr = rr.trajectory
    m = trajectory_metrics(workcell, tr)
    full = np.array([workcell.compose(x, tr.arms) for x in tr.q])
    c, pair = clearance(checker, full, samples)
    m.update({"retime_success": rr.success, "retime_status": rr.status.value, "min_clearance_m": c,
              "clearance_pair": list(pair), "collision": bool(rr.colliding_pairs),
              "worst_velocity_ratio": rr.worst_velocity_ratio, "worst_acceleration_ratio": rr.worst_acceleration_ratio,
              "start_speed": rr.start_speed, "end_speed": rr.end_speed, "densified": rr.densified,
              "retime_ms": rr.timings_ms["retime"], "retime_check_ms": rr.timings_ms["check"]})
    return m


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from lgp_binpick.collision import CollisionChecker
    from lgp_binpick.errors import InvalidInputError
    from lgp_binpick.motion.optimize import OptimizeConfig, TrajectoryOptimizer
    from lgp_binpick.motion.retime import RetimeConfig, retime
    from lgp_binpick.motion.sampling import PlannerConfig, SamplingPlanner
    from lgp_binpick.skeleton import Skeleton
    from lgp_binpick.types import JointPath
    from lgp_binpick.workcell import Workcell

    if args.family is not None:
        return run_family_command(args, optimise=True)
    if args.scenarios < 1:
        raise InvalidInputError(f"--scenarios must be >= 1, got {args.scenarios}")
    if getattr(args, "bound_ik_tries", 8) < 1:
        raise InvalidInputError(f"--bound-ik-tries must be >= 1, got {args.bound_ik_tries}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    w = Workcell.load(args.cell)
    checker = CollisionChecker(w)
    arms = tuple(range(w.n_arms))
    planner = SamplingPlanner(w, checker, PlannerConfig(time_limit=args.time_limit, seed=args.seed))
    try:
        opt_kwargs = json.loads(args.optimizer)
        ocfg = OptimizeConfig(**opt_kwargs)
    except (json.JSONDecodeError, TypeError) as exc:
        raise InvalidInputError(f"--optimizer must be a JSON object of OptimizeConfig fields: {exc}") from exc
    opt = TrajectoryOptimizer(w, ocfg)
    if args.retime_grid < 2:
        raise InvalidInputError(f"--retime-grid must be >= 2, got {args.retime_grid}")
    # the same TOPPRA settings for every variant: at least --retime-grid points per piece (the default of 10
    # per waypoint segment would give the optimiser's 11 segments a finer grid than a 3-segment sampled
    # path), the same limits, the same dense checks
    # and up to 5 densifications of a path whose spline collides (the default 3 left the optimised path of one
    # scenario in 100, where the hands nearly touch at the grasp, without a collision-free spline)
    rcfg = RetimeConfig(min_grid=args.retime_grid, densify_repairs=5)
    rng = np.random.default_rng(args.seed)
    details = []
    t_build = 0.0
    n_hard_quota = int(np.ceil(args.hard_fraction * args.scenarios))
    n_hard = n_easy = drawn = 0
    for i in tqdm(range(args.scenarios), desc="bench motion", unit="scenario"):
        while True:  # draw until the scenario fits the quota of hard / easy scenarios
            drawn += 1
            sc = draw_crossing_action(w, checker, rng, args.cross)
            if sc is None:
                continue
            q_start, action, gcs, crossing = sc
            home = q_start[w.arm_indices(arms)]
            pre = np.concatenate([gcs[k].q_pregrasp for k in arms])
            grasp = np.concatenate([gcs[k].q_grasp for k in arms])
            hard = not checker.motion_valid(w.compose(home, arms), w.compose(pre, arms), 0.02)
            if hard or n_easy < args.scenarios - n_hard_quota:
                break
        n_hard += hard
        n_easy += not hard
        d = {"index": i, "crossing": crossing, "hard": hard,
             "grasps": [[*map(float, g.position), float(g.yaw)] for g in action.grasps]}
        t0 = time.perf_counter()
        pr = planner.plan(home, pre, arms, config=PlannerConfig(time_limit=args.time_limit, seed=args.seed + i))
        d["sample_ms"] = 1e3 * (time.perf_counter() - t0)
        d["sample_status"] = pr.status.value if hasattr(pr.status, "value") else str(pr.status)
        d["simplify_ms"] = 1e3 * pr.time_simplify
        if not pr.success:
            d["sample_success"] = False
            details.append(d)
            continue
        d["sample_success"] = True
        descend = np.vstack([pre, grasp])
        paths = {"sampled_raw": _concat(pr.path_raw.q, descend), "sampled": _concat(pr.path.q, descend)}
        res = {}
        timed = {}
        i_pre = len(paths["sampled"]) - 2 if len(descend) == 2 and np.allclose(paths["sampled"][-2], pre) else None
        for name, q in paths.items():
            ph = [("approach", 0), ("descend", i_pre)] if name == "sampled" and i_pre is not None else []
            rr = retime(w, JointPath(arms, q), config=rcfg, checker=checker, phases=ph)
            res[name] = _metrics(w, checker, rr, args.clearance_samples)
            if rr.trajectory is not None:
                timed[name] = rr.trajectory
        # optimised, seeded by the simplified sampled path
        sk = Skeleton.from_action(action, w, q_start=q_start).sub(["approach", "descend", "grasp"])
        builds = opt.builds
        # the time-optimal program starts from the sampled path *with its TOPPRA timing* (knots at uniform
        # times per phase, phase durations from the retimed trajectory); the smooth one from the path
        timed_seed = timed.get("sampled")
        if ocfg.formulation == "time_optimal" and timed_seed is not None and len(timed_seed.phases) == 2:
            seed = timed_seed
        else:
            seed = {"approach": pr.path, "descend": JointPath(arms, descend)}
        o = opt.solve(sk, seed=seed)
        if opt.builds > builds:
            t_build += o.timings_ms["build"]
        od = {"success": o.success, "status": o.status.value, "message": o.message, "iterations": o.iterations,
              "refine_ms": o.timings_ms.get("solve", 0.0), "refine_cpu_ms": o.timings_ms.get("solve_cpu", 0.0),
              "verify_ms": o.timings_ms.get("check", 0.0), "select_ms": o.timings_ms.get("select", 0.0),
              "iterations_total": o.timings_ms.get("iterations", o.iterations), "seed_ms": o.timings_ms.get("seed", 0.0),
              "solves": o.timings_ms.get("solves", 1), "repairs": o.timings_ms.get("repairs", 0),
              "max_position_error_m": o.max_position_error, "min_clearance_knots_m": o.min_clearance,
              "violations": [v.name for v in o.violations]}
        od["fallback"] = bool(o.timings_ms.get("fallback", 0))
        if o.success:
            # parameterised by chord length like the sampled paths; if that spline fails its checks, by the
            # optimiser's knot times (the sampled paths have no second parameterisation)
            rr = retime(w, o.path, rest=o.rest_knots, config=rcfg, checker=checker)
            od["retime_parameter"] = "chord"
            if not rr.success:
                rr2 = retime(w, o.path, s=o.times, rest=o.rest_knots, config=rcfg, checker=checker)
                if rr2.success:
                    rr, od["retime_parameter"] = rr2, "knot_times"
            od.update(_metrics(w, checker, rr, args.clearance_samples))
            if rr.trajectory is not None:
                timed["optimised"] = rr.trajectory
        res["optimised"] = od
        d["variants"] = res
        if o.success and res["optimised"].get("retime_success") and res["sampled"].get("retime_success"):
            d["duration_ratio"] = res["optimised"]["duration_s"] / res["sampled"]["duration_s"]
        d["joint_bound_s"] = joint_bound(w, arms, home, grasp)
        d["joint_bound_ik_s"] = joint_bound_ik(w, action, home, grasp, np.random.default_rng(args.seed + i),
                                               tries=getattr(args, "bound_ik_tries", 8))
        if res["sampled"].get("retime_success"):
            d["joint_bound_ratio"] = d["joint_bound_s"] / res["sampled"]["duration_s"]
            d["joint_bound_ik_ratio"] = d["joint_bound_ik_s"] / res["sampled"]["duration_s"]
        if args.save_motions and timed:
            _save_scenario(w, out, i, args.seed, q_start, timed)
        details.append(d)

    summary = summarise(details)
    summary["build_ms"] = t_build
    summary["scenarios_drawn"] = drawn
    result = {"cell": w.name, "scenarios": args.scenarios, "seed": args.seed, "optimizer_config": opt_kwargs,
              "summary": summary,
              "optimizer": next(iter(opt._programs.values())).describe() if opt._programs else {},
              "scenarios_detail": details}
    (out / "motion.json").write_text(json.dumps(result, indent=1, default=float))
    if not args.no_plot:
        plot(details, out / "motion.png")
    print(json.dumps({"cell": w.name, "scenarios": args.scenarios, "summary": summary}, indent=1, default=float))
    return 0


def run_family_command(args: argparse.Namespace, optimise: bool) -> int:
    """``bench motion --family NAME`` (optimise) and ``bench planners --family NAME``: the hard-motion table
    (:mod:`lgp_binpick.commands.bench_family`); writes ``DIR/motion.json``, ``DIR/motion.md`` (the table in
    Markdown) and ``DIR/motion.png`` (or ``planners.*``), prints the summary and the table."""
    from tqdm import tqdm

    from lgp_binpick.commands.bench_family import (
        FAMILY_TIME_LIMIT,
        PLANNERS,
        markdown,
        plot_family,
        run_family,
        segment_optimizer_config,
    )
    from lgp_binpick.errors import InvalidInputError, UnknownNameError
    from lgp_binpick.motion.scenarios import FAMILIES

    if args.family not in FAMILIES:
        raise UnknownNameError("scenario family", args.family, FAMILIES)
    ocfg = None
    if optimise:
        try:
            ocfg = segment_optimizer_config(**json.loads(args.optimizer))
        except (json.JSONDecodeError, TypeError) as exc:
            raise InvalidInputError(f"--optimizer must be a JSON object of OptimizeConfig fields: {exc}") from exc
    planners = PLANNERS
    if not optimise and getattr(args, "planners", None) and args.planners != ",".join(_all_planners()):
        planners = tuple(s.strip() for s in args.planners.split(",") if s.strip())
        bad = [p for p in planners if p not in _all_planners()[:-1]]
        if bad:
            raise UnknownNameError("planner", bad[0], _all_planners()[:-1])
    time_limit = getattr(args, "family_time_limit", None) or FAMILY_TIME_LIMIT
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with tqdm(total=args.scenarios, desc=f"bench {args.family}", unit="problem") as bar:
        result = run_family(args.cell, args.family, args.scenarios, args.seed, time_limit, optimise,
                            retime_grid=getattr(args, "retime_grid", 200),
                            clearance_samples=getattr(args, "clearance_samples", 12), optimizer_config=ocfg,
                            planners=planners, progress=bar)
    stem = "motion" if optimise else "planners"
    (out / f"{stem}.json").write_text(json.dumps(result, indent=1, default=float))
    (out / f"{stem}.md").write_text(markdown(result))
    if not args.no_plot:
        plot_family(result, out / f"{stem}.png")
    print(json.dumps({"cell": result["cell"], "family": result["family"], "scenarios": result["scenarios"],
                      "summary": result["summary"], "table": result["table"]}, indent=1, default=float))
    return 0


def _all_planners() -> tuple[str, ...]:
    from lgp_binpick.commands.bench_family import PRIORITIZED
    from lgp_binpick.motion.sampling import ALGORITHMS

    return (*ALGORITHMS, PRIORITIZED)


def _save_scenario(w, out: Path, index: int, seed: int, q_start, timed: dict) -> Path:
    """Write one scenario's retimed trajectories as a motion file (see :mod:`lgp_binpick.motion_file`)."""
    from lgp_binpick.motion_file import MotionRecord, save_motion

    rec = MotionRecord.from_trajectories(w, timed, problem="", seed=seed, q_rest=q_start, source="bench motion",
                                         info={"scenario": index})
    (out / "motions").mkdir(exist_ok=True)
    return save_motion(out / "motions" / f"scenario_{index:03d}.npz", rec)


def _med(x) -> float:
    x = [v for v in x if v is not None and np.isfinite(v)]
    return float(np.median(x)) if x else float("nan")


def summarise(details: list[dict]) -> dict:
    """The output-contract summary of the per-scenario records."""
    ran = [d for d in details if d.get("sample_success")]
    opt = [d["variants"]["optimised"] for d in ran]
    ok = [d for d in ran if "duration_ratio" in d]
    hard = [d for d in ok if d["hard"]]
    coll = 0
    for d in ran:
        o = d["variants"]["optimised"]
        if o.get("success") and (o.get("collision") or not o.get("retime_success", False)):
            coll += 1
    s = {
        "success_rate_optimised": float(np.mean([o["success"] and o.get("retime_success", False) for o in opt])) if opt else 0.0,
        "sampled_success": len(ran),
        "median_duration_sampled_s": _med([d["variants"]["sampled"].get("duration_s") for d in ran]),
        "median_duration_sampled_raw_s": _med([d["variants"]["sampled_raw"].get("duration_s") for d in ran]),
        "median_duration_optimised_s": _med([o.get("duration_s") for o in opt]),
        "duration_ratio_median": _med([d["duration_ratio"] for d in ok]),
        "duration_ratio_median_hard": _med([d["duration_ratio"] for d in hard]),
        "duration_ratio_median_easy": _med([d["duration_ratio"] for d in ok if not d["hard"]]),
        "hard_scenarios": int(sum(d["hard"] for d in ran)),
        "hard_compared": len(hard),
        "fallbacks_optimised": int(sum(bool(o.get("fallback")) for o in opt)),
        "retimed_by_knot_times": int(sum(o.get("retime_parameter") == "knot_times" for o in opt)),
        "joint_bound_ratio_median_hard": _med([d.get("joint_bound_ratio") for d in ran if d["hard"]]),
        "joint_bound_ratio_median": _med([d.get("joint_bound_ratio") for d in ran]),
        "joint_bound_ik_ratio_median_hard": _med([d.get("joint_bound_ik_ratio") for d in ran if d["hard"]]),
        "joint_bound_ik_ratio_median": _med([d.get("joint_bound_ik_ratio") for d in ran]),
        "median_select_ms": _med([o.get("select_ms") for o in opt]),
        "median_refine_with_select_ms": _med([o["refine_ms"] + o.get("select_ms", 0.0) for o in opt]),
        "collisions_optimised": coll,
        "collisions_sampled": int(sum(bool(d["variants"]["sampled"].get("collision")) for d in ran)),
        "median_refine_ms": _med([o["refine_ms"] for o in opt]),
        "median_refine_cpu_ms": _med([o["refine_cpu_ms"] for o in opt]),
        "median_refine_ms_hard": _med([d["variants"]["optimised"]["refine_ms"] for d in ran if d["hard"]]),
        "median_verify_ms": _med([o["verify_ms"] for o in opt]),
        "median_retime_ms": _med([d["variants"][v].get("retime_ms") for d in ran for v in VARIANTS]),
        "median_sample_ms": _med([d["sample_ms"] for d in ran]),
        "median_min_clearance_optimised_m": _med([o.get("min_clearance_m") for o in opt]),
        "min_clearance_optimised_m": float(min([o.get("min_clearance_m", np.inf) for o in opt], default=np.nan)),
        # over the retimed trajectories that passed their checks; a retiming whose dense check stays above
        # the tolerance after its repairs is a failure, counted per variant in retime_failures
        "worst_limit_ratio": float(max([max(d["variants"][v].get("worst_velocity_ratio", 0),
                                            d["variants"][v].get("worst_acceleration_ratio", 0))
                                        for d in ran for v in VARIANTS if d["variants"].get(v, {}).get("retime_success")],
                                       default=np.nan)),
        "retime_failures": {v: sum(1 for d in ran if d["variants"].get(v, {}).get("retime_success") is False)
                            for v in VARIANTS},
    }
    for v in VARIANTS:
        vals = [d["variants"][v] for d in ran if d["variants"][v].get("duration_s") is not None]
        s[f"median_joint_length_{v}_rad"] = _med([x["joint_length_rad"] for x in vals])
        s[f"median_tcp_length_{v}_m"] = _med([x["tcp_length_total_m"] for x in vals])
        s[f"median_jerk_rms_{v}"] = _med([x["jerk_rms"] for x in vals])
    return s


def plot(details: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [d for d in details if "duration_ratio" in d]
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for hard, c in ((False, "tab:blue"), (True, "tab:red")):
        xs = [d["variants"]["sampled"]["duration_s"] for d in ok if d["hard"] == hard]
        ys = [d["variants"]["optimised"]["duration_s"] for d in ok if d["hard"] == hard]
        ax[0].scatter(xs, ys, s=12, c=c, label="straight motion collides" if hard else "straight motion free")
    lim = max([d["variants"]["sampled"]["duration_s"] for d in ok] + [1.0])
    ax[0].plot([0, lim], [0, lim], "k--", lw=0.8)
    ax[0].set_xlabel("simplified sampled + TOPPRA [s]")
    ax[0].set_ylabel("optimised + TOPPRA [s]")
    ax[0].legend(fontsize=8)
    ax[0].set_title("execution time per scenario")
    data = [[d["variants"][v]["duration_s"] for d in ok] for v in VARIANTS]
    ax[1].boxplot(data, tick_labels=list(VARIANTS))
    ax[1].set_ylabel("execution time [s]")
    ax[1].set_title("all compared scenarios")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
