"""The hard-motion table: every planner and the optimiser on one family of :mod:`lgp_binpick.motion.scenarios`.

``lgp-binpick bench planners --family NAME`` (planners only) and ``lgp-binpick bench motion --family NAME``
(planners and optimiser) run it. Same problems, same limits for every method:

* the planners :data:`PLANNERS` (OMPL, :class:`~lgp_binpick.motion.sampling.SamplingPlanner`), each with
  the same time limit (``--time-limit``, 1 s) and seed, *without* the straight-line shortcut except AORRTC
  (which cannot solve a query whose straight line is valid, so it is given the straight check first): the
  raw path (``NAME``) and the same run's simplified path (``NAME+simplify``); time limit
  :data:`FAMILY_TIME_LIMIT` (1 s, ``--planners-time-limit``);
* the CasADi optimiser (:class:`~lgp_binpick.motion.optimize.TrajectoryOptimizer`) as the loop uses it on
  a segment (:func:`segment_optimizer_config`: the default config, one phase ``move`` of 8 intervals, no fallback;
  :func:`segment_problem`: joints at the start, joints at the goal), seeded by each planner's simplified
  path (``opt<-NAME``) and by the straight joint line alone (``opt<-straight``).

Every path is retimed by TOPPRA (:func:`~lgp_binpick.motion.retime.retime`, the Panda limits, rest at both
ends, at least ``--retime-grid`` grid points, up to 5 densifications of a spline that collides) and the
retimed trajectory is checked densely on the exact meshes (the retiming's own check, 0.02 rad). A method
*succeeds* on a problem when it returns a path within the time limit, the retiming succeeds and the
trajectory is collision-free (its check, and a positive exact clearance at every clearance sample: a
sample in contact counts as a collision). Columns per method (medians over the problems it solved unless said):
success rate, time to the first solution [ms] (a planner's first exact path; a simplified path's whole
query; the optimiser's seed time plus the time to its first valid iterate, ``OptimizeResult.first_valid``,
where that iterate, retimed and checked the same way, passes, else its whole solve, slot selection and
exact-mesh verification), total compute
[ms] (including the retiming), joint and TCP path length, executed duration [s], minimum clearance [m] on
the exact meshes (Coal mesh distance, :meth:`~lgp_binpick.collision.CollisionChecker.exact_min_distance`,
at ``--clearance-samples`` instants evenly spread in time), RMS and largest jerk.

Summary (the output contract): ``straight_valid_rate``, ``success_rate_best`` (share of problems some
method solves), ``optimised_first_ms_median`` (``opt<-straight``'s time to its first valid trajectory, over
all problems, a failure counting as infinite; ``optimised_first_iterations_median``: the IPOPT iterations to
it), ``duration_ratio_optimised_vs_best_sampled_median`` (per
problem, the best successful optimised duration over the best successful planner duration), the same for
``opt<-straight`` alone (``optimised_first_cpu_ms_median_solved``: the process time of its successful
solves, what a loaded machine inflates less), ``min_clearance_optimised_m`` (smallest exact clearance of a successful optimised
trajectory), ``collisions_optimised`` (optimiser results that reported success whose retimed trajectory
collides or fails to retime); and ``duration_lower_bound_vs_best_sampled_median`` (per problem,
:func:`duration_lower_bound` over the best planner duration: no method's ratio is below it),
``duration_ratio_optimised_vs_lower_bound_median``, ``optimised_below_margin`` (successful optimised
trajectories whose exact clearance is below ``margin_m``, the optimiser's environment margin, where their
problem's start and goal are not).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lgp_binpick.collision import CollisionChecker

#: The planners of the table (OMPL names).
PLANNERS = ("BITstar", "AORRTC", "RRTConnect", "PRMstar")

#: the name of the prioritised planner (:mod:`lgp_binpick.motion.prioritized`) beside the sampling algorithms in
#: ``bench planners --planners`` and ``bench motion``
PRIORITIZED = "Prioritized"
#: The optimiser's seed from the straight joint line.
STRAIGHT = "straight"
#: The planners' time limit of the table [s] (the issue's "success within 1 s"; ``--planners-time-limit``).
FAMILY_TIME_LIMIT = 1.0


def duration_lower_bound(workcell, q_start: np.ndarray, q_goal: np.ndarray) -> float:
    """A lower bound [s] of the duration of any motion ``q_start -> q_goal`` from rest to rest within the
    joint velocity and acceleration limits, collisions ignored: the slowest joint alone, bang-coast-bang
    (``D / v + v / a`` when it reaches ``v``, else ``2 sqrt(D / a)``; every joint must cover its distance
    ``D`` within its own limits, whatever the others do)."""
    v, a = workcell.velocity_limit, workcell.acceleration_limit
    D = np.abs(np.asarray(q_goal, float) - np.asarray(q_start, float))
    return float(np.max(np.where(D > v**2 / a, D / v + v / a, 2.0 * np.sqrt(D / a))))


def segment_problem(workcell, q_start: np.ndarray, q_goal: np.ndarray):
    """The loop's one-phase segment skeleton (:func:`lgp_binpick.motion.optimising_planner.segment_skeleton`, phase
    ``move``: joints at ``q_start``, joints at ``q_goal``) for every arm of the cell."""
    from lgp_binpick.motion.optimising_planner import segment_skeleton

    return segment_skeleton(workcell, q_start, q_goal, tuple(range(workcell.n_arms)))


def segment_optimizer_config(**overrides):
    """The loop's segment optimiser (:mod:`lgp_binpick.motion.optimising_planner`): the default
    :class:`~lgp_binpick.motion.optimize.OptimizeConfig` with one phase ``move`` of 8 intervals (the
    approach's default) and no fallback formulation; ``overrides`` replace fields."""
    from lgp_binpick.motion.optimising_planner import SEGMENT_PHASE
    from lgp_binpick.motion.optimize import OptimizeConfig

    return OptimizeConfig(**{"intervals": {SEGMENT_PHASE: 8}, "fallback": "", **overrides})


def method_names(optimise: bool, planners: Sequence[str] = PLANNERS) -> list[str]:
    out = [n for p in planners for n in (p, f"{p}+simplify")]
    if optimise:
        out += [f"opt<-{p}" for p in planners] + [f"opt<-{STRAIGHT}"]
    return out


def _exact_clearance(workcell, checker, traj, samples: int) -> tuple[float, tuple[str, str]]:
    idx = np.unique(np.linspace(0, len(traj.t) - 1, max(2, samples)).round().astype(int))
    best, pair = np.inf, ("", "")
    for i in idx:
        d = checker.exact_min_distance(workcell.compose(traj.q[i], traj.arms))
        if d.distance < best:
            best, pair = d.distance, (d.name1, d.name2)
    return float(best), pair


def _timed(workcell, checker, path, rcfg, samples: int, rest=(), s=None) -> dict:
    """Retime a path, check it, measure it."""
    from lgp_binpick.motion.retime import retime, trajectory_metrics

    rr = retime(workcell, path, s=s, rest=rest, config=rcfg, checker=checker)
    out = {"retime_success": bool(rr.success), "retime_status": rr.status.value,
           "retime_ms": rr.timings_ms.get("retime", 0.0) + rr.timings_ms.get("check", 0.0),
           "collision": bool(rr.colliding_pairs)}
    if rr.trajectory is not None and rr.success:
        m = trajectory_metrics(workcell, rr.trajectory)
        c, pair = _exact_clearance(workcell, checker, rr.trajectory, samples)
        out.update({"duration_s": m["duration_s"], "joint_length_rad": m["joint_length_rad"],
                    "tcp_length_m": m["tcp_length_total_m"], "jerk_rms": m["jerk_rms"], "jerk_max": m["jerk_max"],
                    "min_clearance_m": c, "clearance_pair": list(pair)})
        if c <= 0.0:  # a sampled instant in contact that the retiming's check (0.02 rad apart) stepped over
            out["collision"] = True
    return out


def run_problem(workcell, checker, optimizer, problem, time_limit: float, seed: int, rcfg, samples: int,
                optimise: bool, planners: Sequence[str] = PLANNERS) -> dict:
    """Every method of the table on one problem (see the module docstring)."""
    from lgp_binpick.motion.sampling import PlannerConfig, SamplingPlanner
    from lgp_binpick.types import JointPath

    arms = tuple(range(workcell.n_arms))
    planner = SamplingPlanner(workcell, checker)
    rec: dict = {"index": problem.index, "straight_valid": problem.straight_valid, "moving": list(problem.moving),
                 "duration_lower_bound_s": duration_lower_bound(workcell, problem.q_start, problem.q_goal),
                 "end_clearance_m": min(checker.exact_min_distance(q).distance for q in (problem.q_start, problem.q_goal)),
                 "methods": {}}
    seeds: dict[str, tuple[JointPath, float]] = {}
    for p in planners:
        cfg = PlannerConfig(algorithm=p, time_limit=time_limit, seed=seed * 1_000_003 + problem.index,
                            try_straight=(p == "AORRTC"))
        c0 = time.process_time()
        r = planner.plan(problem.q_start, problem.q_goal, arms, config=cfg)
        base = {"status": r.status.value, "checks": r.checks, "query_cpu_ms": 1e3 * (time.process_time() - c0)}
        if not r.success:
            rec["methods"][p] = rec["methods"][f"{p}+simplify"] = {**base, "success": False}
            continue
        for name, path, first in ((p, r.path_raw, r.time_first), (f"{p}+simplify", r.path, r.time_total)):
            m = _timed(workcell, checker, path, rcfg, samples)
            m.update(base, first_ms=1e3 * first, total_ms=1e3 * r.time_total + m["retime_ms"])
            m["success"] = bool(first <= time_limit and m["retime_success"] and not m["collision"])
            rec["methods"][name] = m
        seeds[p] = (r.path, r.time_total)
    if not optimise:
        return rec
    seeds[STRAIGHT] = (JointPath(arms, np.vstack([problem.q_start, problem.q_goal])), 0.0)
    from lgp_binpick.motion.optimising_planner import SEGMENT_PHASE

    sk = segment_problem(workcell, problem.q_start, problem.q_goal)
    for p in (*planners, STRAIGHT):
        name = f"opt<-{p}"
        if p not in seeds:
            rec["methods"][name] = {"success": False, "status": "no_seed"}
            continue
        path, t_seed = seeds[p]
        c0 = time.process_time()
        o = optimizer.solve(sk, seed={SEGMENT_PHASE: path})
        cpu = 1e3 * (time.process_time() - c0) - o.timings_ms.get("build", 0.0)  # the one-off build apart
        t_opt = sum(o.timings_ms.get(k, 0.0) for k in ("solve", "select", "check"))
        m = {"status": o.status.value, "optimiser_success": bool(o.success), "optimise_ms": t_opt, "optimise_cpu_ms": cpu,
             "first_ms": 1e3 * t_seed + t_opt, "first_cpu_ms": cpu, "iterations": int(o.timings_ms.get("iterations", 0)),
             "repairs": o.timings_ms.get("repairs", 0),
             "solves": o.timings_ms.get("solves", 1), "refined": int(o.timings_ms.get("refined", 0)),
             "violations": [v.name for v in o.violations],
             "optimiser_colliding_pairs": [list(c) for c in o.colliding_pairs[:3]]}
        if o.success:
            m.update(_timed(workcell, checker, o.path, rcfg, samples, rest=o.rest_knots))
            m["success"] = bool(m["retime_success"] and not m["collision"])
        else:
            m["success"] = False
        m["total_ms"] = 1e3 * t_seed + t_opt + m.get("retime_ms", 0.0)
        if o.first_valid is not None:
            # the first IPOPT iterate that passed the optimiser's verification, retimed and checked the same way:
            # where it passes, it is the time to the first valid trajectory (else the converged solve's)
            f = _timed(workcell, checker, o.first_valid, rcfg, samples, rest=o.rest_knots)
            ok = bool(f["retime_success"] and not f["collision"])
            m.update(first_valid_iteration=int(o.timings_ms["first_valid_iteration"]), first_valid_success=ok,
                     first_valid_duration_s=f.get("duration_s"), first_valid_min_clearance_m=f.get("min_clearance_m"))
            if ok:
                m["first_ms"] = 1e3 * t_seed + o.timings_ms["first_valid"]
                m["first_cpu_ms"] = o.timings_ms["first_valid_cpu"]
                m["first_valid_counts"] = True
        rec["methods"][name] = m
    return rec


def _med(x) -> float | None:
    x = [float(v) for v in x if v is not None and np.isfinite(v)]
    return float(np.median(x)) if x else None


def summarise(records: list[dict], methods: Sequence[str], time_limit: float, margin: float = 0.01) -> tuple[dict, dict]:
    """The table (per method) and the summary (output contract) of a family's records (``margin``: the
    optimiser's environment margin [m], against which ``optimised_below_margin`` counts)."""
    table = {}
    for n in methods:
        rows = [r["methods"].get(n, {"success": False}) for r in records]
        ok = [x for x in rows if x.get("success")]
        table[n] = {
            "success_rate": len(ok) / len(rows) if rows else 0.0,
            "first_ms_median": _med([x.get("first_ms") for x in ok]),
            "first_ms_median_all": _med([x["first_ms"] if x.get("success") else np.inf for x in rows])
            if rows and sum(x.get("success", False) for x in rows) * 2 > len(rows) else None,
            "total_ms_median": _med([x.get("total_ms") for x in ok]),
            "joint_length_rad_median": _med([x.get("joint_length_rad") for x in ok]),
            "tcp_length_m_median": _med([x.get("tcp_length_m") for x in ok]),
            "duration_s_median": _med([x.get("duration_s") for x in ok]),
            "min_clearance_m_min": min([x["min_clearance_m"] for x in ok], default=None),
            "min_clearance_m_median": _med([x.get("min_clearance_m") for x in ok]),
            "jerk_rms_median": _med([x.get("jerk_rms") for x in ok]),
            "jerk_max_median": _med([x.get("jerk_max") for x in ok]),
            "collisions_after_retiming": int(sum(bool(x.get("collision")) for x in rows)),
        }
    sampled = [n for n in methods if not n.startswith("opt<-")]
    optimised = [n for n in methods if n.startswith("opt<-")]

    def best(r, names):
        d = [r["methods"][n]["duration_s"] for n in names if r["methods"].get(n, {}).get("success")]
        return min(d) if d else None

    ratios, ratios_straight, bounds, vs_bound = [], [], [], []
    for r in records:
        o = best(r, optimised)
        if o is not None and r.get("duration_lower_bound_s"):
            vs_bound.append(o / r["duration_lower_bound_s"])
        b = best(r, sampled)
        if b is None:
            continue
        if r.get("duration_lower_bound_s") is not None:
            bounds.append(r["duration_lower_bound_s"] / b)
        o, s = best(r, optimised), best(r, [f"opt<-{STRAIGHT}"])
        if o is not None:
            ratios.append(o / b)
        if s is not None:
            ratios_straight.append(s / b)
    first = [r["methods"].get(f"opt<-{STRAIGHT}", {}) for r in records]
    opt_ok = [r["methods"][n] for r in records for n in optimised if r["methods"].get(n, {}).get("success")]
    summary = {
        "problems": len(records),
        "straight_valid_rate": float(np.mean([r["straight_valid"] for r in records])) if records else None,
        "success_rate_best": float(np.mean([any(r["methods"].get(n, {}).get("success") for n in methods)
                                            for r in records])) if records else None,
        "best_method_by_success": max(methods, key=lambda n: table[n]["success_rate"]) if methods else None,
        "time_limit_s": time_limit,
    }
    if optimised:
        summary.update({
            "optimised_first_ms_median": _med([x["first_ms"] if x.get("success") else np.inf for x in first])
            if sum(x.get("success", False) for x in first) * 2 > len(first) else float("inf"),
            "optimised_first_ms_median_solved": _med([x.get("first_ms") for x in first if x.get("success")]),
            # process time of the same solves (less inflated by other jobs on a shared machine)
            "optimised_first_cpu_ms_median_solved": _med([x.get("first_cpu_ms") for x in first if x.get("success")]),
            # IPOPT iterations to the first valid iterate (over the solves), where it counted
            "optimised_first_iterations_median": _med([x.get("first_valid_iteration") for x in first
                                                       if x.get("success") and x.get("first_valid_counts")]),
            "optimised_first_from_first_valid_iterate": int(sum(bool(x.get("first_valid_counts")) for x in first
                                                                if x.get("success"))),
            "optimised_success_rate_straight_seed": float(np.mean([bool(x.get("success")) for x in first])),
            "duration_ratio_optimised_vs_best_sampled_median": _med(ratios),
            "duration_ratio_optimised_straight_vs_best_sampled_median": _med(ratios_straight),
            "duration_ratios_compared": len(ratios),
            "min_clearance_optimised_m": min([x["min_clearance_m"] for x in opt_ok], default=None),
            # successful optimised trajectories closer than the environment margin (the smallest margin) where
            # their problem's start and goal are not (a start or goal closer than it caps every method)
            "margin_m": margin,
            "optimised_below_margin": int(sum(1 for r in records for n in optimised
                                              if r["methods"].get(n, {}).get("success")
                                              and r["methods"][n]["min_clearance_m"] < min(margin, r["end_clearance_m"]) - 1e-4)),
            "duration_lower_bound_vs_best_sampled_median": _med(bounds),
            "duration_ratio_optimised_vs_lower_bound_median": _med(vs_bound),
            "collisions_optimised": int(sum(1 for r in records for n in optimised
                                            if r["methods"].get(n, {}).get("optimiser_success")
                                            and (r["methods"][n].get("collision") or not r["methods"][n].get("retime_success")))),
            "optimiser_collision_status": int(sum(1 for r in records for n in optimised
                                                  if r["methods"].get(n, {}).get("status") == "collision")),
            # solves whose repairs left a collision and that were solved again with more intervals
            "optimiser_refined": int(sum(r["methods"].get(n, {}).get("refined", 0) for r in records for n in optimised)),
            "optimiser_repaired": int(sum(bool(r["methods"].get(n, {}).get("repairs")) for r in records for n in optimised)),
        })
    return table, summary


def run_family(cell: str, family: str, n: int, seed: int, time_limit: float, optimise: bool, retime_grid: int = 200,
               clearance_samples: int = 12, optimizer_config=None, planners: Sequence[str] = PLANNERS,
               progress=None) -> dict:
    """Draw ``n`` problems of ``family`` on ``cell`` and run the table; returns the JSON dict."""
    from lgp_binpick.errors import InvalidInputError
    from lgp_binpick.motion.optimize import TrajectoryOptimizer
    from lgp_binpick.motion.retime import RetimeConfig
    from lgp_binpick.motion.scenarios import scenarios
    from lgp_binpick.workcell import Workcell

    if n < 1 or not time_limit > 0 or retime_grid < 2 or clearance_samples < 2:
        raise InvalidInputError("--scenarios >= 1, --time-limit > 0, --retime-grid >= 2, --clearance-samples >= 2")
    t0 = time.perf_counter()
    w = Workcell.load(cell)
    checker = CollisionChecker(w)
    problems = scenarios(w, family, n, seed, checker)
    t_draw = time.perf_counter() - t0
    ocfg = optimizer_config or segment_optimizer_config()
    optimizer = TrajectoryOptimizer(w, ocfg) if optimise else None
    rcfg = RetimeConfig(min_grid=retime_grid, densify_repairs=5)
    methods = method_names(optimise, planners)
    records = []
    for p in problems:
        records.append(run_problem(w, checker, optimizer, p, time_limit, seed, rcfg, clearance_samples, optimise, planners))
        if progress is not None:
            progress.update(1)
    table, summary = summarise(records, methods, time_limit, ocfg.margin_env)
    summary["draws"] = int(sum(p.draws for p in problems))
    summary["draw_s"] = round(t_draw, 2)
    summary["wall_time_s"] = round(time.perf_counter() - t0, 2)
    if optimise:
        summary["optimizer_builds"] = optimizer.builds
    return {"cell": w.name, "family": family, "scenarios": n, "seed": seed, "arms": w.n_arms, "methods": methods,
            "optimizer_config": dataclasses.asdict(ocfg) if optimise else None,
            "summary": summary, "table": table, "scenarios_detail": records}


def plot_family(result: dict, path: Path) -> None:
    """Success rate, time to the first solution and executed duration per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = result["methods"]
    rows = {n: [r["methods"].get(n, {}) for r in result["scenarios_detail"]] for n in names}
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5))
    ax[0].bar(range(len(names)), [100 * result["table"][n]["success_rate"] for n in names],
              color=["tab:green" if n.startswith("opt<-") else "tab:blue" for n in names])
    ax[0].set_ylabel(f"success within {result['summary']['time_limit_s']:g} s [%]")
    ax[0].set_ylim(0, 105)
    first = [[x["first_ms"] for x in rows[n] if x.get("success")] or [np.nan] for n in names]
    ax[1].boxplot(first, positions=range(len(names)))
    ax[1].set_yscale("log")
    ax[1].set_ylabel("time to first solution [ms]")
    dur = [[x["duration_s"] for x in rows[n] if x.get("success")] or [np.nan] for n in names]
    ax[2].boxplot(dur, positions=range(len(names)))
    ax[2].set_ylabel("executed duration after TOPPRA [s]")
    for a in ax:  # after the box plots, which set their own ticks
        a.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=7)
    s = result["summary"]
    fig.suptitle(f"{result['cell']} / {result['family']}: {result['scenarios']} problems, straight line valid in "
                 f"{100 * s['straight_valid_rate']:.0f} %")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown(result: dict) -> str:
    """The family's table and summary as the Markdown of ``docs/benchmarks.md`` (``bench motion --family``
    writes it to ``DIR/motion.md``)."""

    def f(v, scale=1.0, fmt="{:.0f}"):
        return "–" if v is None else fmt.format(scale * v)

    s = result["summary"]
    lines = [f"### `{result['family']}` — {result['cell']}, {result['scenarios']} problems, seed {result['seed']}", "",
             f"Straight joint line valid: {100 * s['straight_valid_rate']:.0f} %; solved by some method: "
             f"{100 * s['success_rate_best']:.0f} %; draws {s['draws']}; wall time {s['wall_time_s']:.0f} s.", "",
             f"| method | success ≤ {s['time_limit_s']:g} s | first [ms] | total [ms] | joint length [rad] | TCP length [m] "
             "| duration [s] | min clearance [mm] (min / median) | jerk RMS [rad/s³] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for n in result["methods"]:
        r = result["table"][n]
        lines.append(f"| {n} | {100 * r['success_rate']:.0f} % | {f(r['first_ms_median'])} | {f(r['total_ms_median'])} | "
                     f"{f(r['joint_length_rad_median'], fmt='{:.2f}')} | {f(r['tcp_length_m_median'], fmt='{:.2f}')} | "
                     f"{f(r['duration_s_median'], fmt='{:.2f}')} | {f(r['min_clearance_m_min'], 1e3, '{:.1f}')} / "
                     f"{f(r['min_clearance_m_median'], 1e3, '{:.1f}')} | {f(r['jerk_rms_median'])} |")
    if "optimised_first_ms_median" in s:
        lines += ["", f"Summary: optimiser from the straight line: success {100 * s['optimised_success_rate_straight_seed']:.0f} %, "
                  f"first valid {f(s['optimised_first_ms_median'])} ms wall (median over all, failures infinite), "
                  f"{f(s['optimised_first_cpu_ms_median_solved'])} ms process time and "
                  f"{f(s['optimised_first_iterations_median'], fmt='{:.1f}')} IPOPT iterations over the solved "
                  f"({s['optimised_first_from_first_valid_iterate']} from the first valid iterate); duration ratio optimised / "
                  f"best sampled {f(s['duration_ratio_optimised_vs_best_sampled_median'], fmt='{:.3f}')} (straight seed alone "
                  f"{f(s['duration_ratio_optimised_straight_vs_best_sampled_median'], fmt='{:.3f}')}; "
                  f"{s['duration_ratios_compared']} problems); lower bound / best sampled "
                  f"{f(s['duration_lower_bound_vs_best_sampled_median'], fmt='{:.3f}')}, optimised / lower bound "
                  f"{f(s['duration_ratio_optimised_vs_lower_bound_median'], fmt='{:.3f}')}; smallest exact clearance of an "
                  f"optimised trajectory {f(s['min_clearance_optimised_m'], 1e3, '{:.1f}')} mm, "
                  f"{s['optimised_below_margin']} below the {1e3 * s['margin_m']:.0f} mm margin; collisions_optimised "
                  f"{s['collisions_optimised']}; optimiser results with status collision {s['optimiser_collision_status']}."]
    return "\n".join(lines) + "\n"
