"""``lgp-binpick bench planners``: the motion planners on random pick scenarios (the paper's Fig. 2, right).

Protocol (the paper's): for every scenario, ten objects are placed at random in the bin (the problem
generator's cluttered placement, seeded), a kinematically feasible joint grasp for *all* arms of the cell
is chosen (:func:`lgp_binpick.motion.pick.choose_joint_grasp`: every arm reaches its grasp, the grasp
configurations are collision-free together; scenarios without one are redrawn), and the pick motion
home -> pre-grasp of all arms together is planned by each planner in turn, with the same start, goal,
budget of collision checks (``--max-checks``), wall-clock cap (``--time-limit``) and seed: only the planner varies.

The planners are run *without* the straight-line shortcut of the pipeline, so that they are really
compared (AORRTC is the exception: it cannot solve a query whose straight motion is valid, so it is
always given the straight check, marked ``straight_first`` in the JSON). ``planners_straight_first`` gives
what the pipeline sees (straight motion first, then the planner): composed from the same runs, since a
query whose straight motion is invalid runs the planner with the same seed either way.

``Prioritized`` is :class:`~lgp_binpick.motion.prioritized.PrioritizedPlanner` (arm by arm in
configuration-time space).

Times to the first solution of failed queries count as the wall-clock cap in the medians and percentiles
(``median_first_ms_solved`` is over the solved ones only). Writes ``DIR/planners.json`` and
``DIR/planners.png``; prints the JSON on stdout, a progress bar on stderr.

With ``--family NAME`` (crossing, swap, reach_around, narrow, handover_meet: :mod:`lgp_binpick.motion.scenarios`)
it runs the hard-motion table instead (:mod:`lgp_binpick.commands.bench_family`, planners only) and writes
``DIR/planners.json`` and ``DIR/planners.png``.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import numpy as np

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.commands.bench_family import PRIORITIZED

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    from lgp_binpick.motion.sampling import ALGORITHMS

    p = subparsers.add_parser("planners", help="motion planners on random pick scenarios (planners.json, planners.png)",
                              description=__doc__.splitlines()[0])
    p.add_argument("--cell", default="panda_dual", help="cell name or file (default panda_dual)")
    p.add_argument("--scenarios", type=int, default=100, help="number of scenarios (default 100)")
    p.add_argument("--max-checks", type=int, default=None,
                   help="each query's budget [collision checks of single states] (default: the library's, PlannerConfig.max_checks)")
    p.add_argument("--time-limit", type=float, default=10.0,
                   help="each query's wall-clock safety cap [s]; a query it stops is counted as capped (default 10)")
    p.add_argument("--seed", type=int, default=0, help="seed of the scenarios and planners (default 0)")
    p.add_argument("--out", default="results/bench_planners", help="output folder (default results/bench_planners)")
    p.add_argument("--planners", default=",".join((*ALGORITHMS, PRIORITIZED)),
                   help=f"comma-separated planners (default all: {', '.join((*ALGORITHMS, PRIORITIZED))})")
    p.add_argument("--resolution", type=float, default=0.02, help="collision-check resolution [rad] (default 0.02)")
    p.add_argument("--range", type=float, default=None, help="tree planners' range [rad] (default: the library's)")
    p.add_argument("--bitstar", default="{}", help='BIT* settings as JSON, e.g. \'{"samples_per_batch": 200}\'')
    p.add_argument("--objects", type=int, default=10, help="objects per scenario (default 10)")
    p.add_argument("--no-plot", action="store_true", help="do not write planners.png")
    p.add_argument("--family", default=None,
                   help="run the hard-motion table on a scenario family instead (crossing, swap, reach_around, narrow, "
                        "handover_meet; lgp_binpick.commands.bench_family)")
    p.add_argument("--planners-time-limit", dest="family_time_limit", type=float, default=None,
                   help="with --family: the planners' time limit [s] (default 1: success within 1 s)")
    p.set_defaults(func=run)


def _scenarios(workcell, checker, n: int, seed: int, n_objects: int, progress):
    """``n`` (start, goal, seed) pick-motion queries for all arms, with the number of placements drawn."""
    from lgp_binpick.errors import ProblemError
    from lgp_binpick.motion.pick import choose_joint_grasp
    from lgp_binpick.problem import make_bin_problem

    arms = list(range(workcell.n_arms))
    out = []
    drawn = 0
    while len(out) < n:
        s = seed * 1_000_003 + drawn
        drawn += 1
        if drawn > 20 * n + 20:
            raise RuntimeError(f"only {len(out)} of {n} scenarios with a feasible joint grasp after {drawn} placements")
        try:
            problem = make_bin_problem("bench_planners", workcell.spec, seed=s, n_objects=n_objects, placement="uniform", spread=0.15)
        except ProblemError:  # a placement that does not fit: draw the next one
            continue
        r = choose_joint_grasp(workcell, problem.grasps(spacing=0.02), arms, checker, np.random.default_rng(s))
        if r is None:
            continue
        _, gcs = r
        start = workcell.q_home[workcell.arm_indices(arms)]
        goal = np.concatenate([gcs[a].q_pregrasp for a in arms])
        out.append((start, goal, len(out)))
        progress.update(1)
    return out, drawn


def _stats(rows: list[dict], time_limit: float) -> dict:
    ok = [r for r in rows if r["success"]]
    cap = 1e3 * time_limit
    first = np.array([min(r["first_ms"], cap) if r["success"] else cap for r in rows])
    total_time = sum(r["total_ms"] for r in rows) / 1e3
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1

    def med(key):
        return float(np.median([r[key] for r in ok])) if ok else None

    return {
        "success_rate": len(ok) / len(rows) if rows else 0.0,
        "median_first_ms": float(np.median(first)) if rows else None,
        "p90_first_ms": float(np.percentile(first, 90)) if rows else None,
        "median_first_ms_solved": med("first_ms"),
        "median_final_ms": med("total_ms"),
        "median_length": med("length_raw"),
        "median_length_simplified": med("length"),
        "checks_per_s": float(sum(r["checks"] for r in rows) / total_time) if total_time > 0 else 0.0,
        "statuses": statuses,
        "capped": sum(bool(r.get("capped")) for r in rows),
        "median_checks_first_solved": float(np.median([r["checks_first"] for r in ok])) if ok else None,
        "runs": len(rows),
    }


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from tqdm import tqdm

    from lgp_binpick.errors import InvalidInputError
    from lgp_binpick.motion.prioritized import PrioritizedConfig, PrioritizedPlanner
    from lgp_binpick.motion.sampling import (
        ALGORITHMS,
        DEFAULT_ALGORITHM,
        BITstarConfig,
        PlannerConfig,
        SamplingPlanner,
    )
    from lgp_binpick.workcell import Workcell

    if args.family is not None:
        from lgp_binpick.commands.bench_motion import run_family_command

        return run_family_command(args, optimise=False)
    names = [s.strip() for s in args.planners.split(",") if s.strip()]
    valid = (*ALGORITHMS, PRIORITIZED)
    for n in names:
        if n not in valid:
            from lgp_binpick.errors import UnknownNameError

            raise UnknownNameError("planner", n, valid)
    if args.scenarios < 1 or args.time_limit <= 0 or (args.max_checks is not None and args.max_checks < 1):
        raise InvalidInputError("--scenarios and --max-checks must be >= 1 and --time-limit > 0")
    bit = BITstarConfig(**json.loads(args.bitstar))
    workcell = Workcell.load(args.cell)
    checker = CollisionChecker(workcell)
    arms = tuple(range(workcell.n_arms))
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    with tqdm(total=args.scenarios, desc=f"scenarios {workcell.name}", unit="scn") as bar:
        scen, drawn = _scenarios(workcell, checker, args.scenarios, args.seed, args.objects, bar)
    t_scen = time.perf_counter() - t0

    planner = SamplingPlanner(workcell, checker)
    prio = PrioritizedPlanner(workcell, checker)
    base = PlannerConfig(time_limit=args.time_limit, resolution=args.resolution, bitstar=bit)
    if args.max_checks is not None:
        base = replace(base, max_checks=args.max_checks)
    if args.range is not None:
        base = replace(base, range=args.range)
    # the straight check of every query, once (for the straight-first view)
    straight = []
    for start, goal, _ in scen:
        t = time.perf_counter()
        c = checker.checks
        ok = checker.motion_valid(workcell.compose(start, arms), workcell.compose(goal, arms), args.resolution, check_ends=False)
        straight.append({"valid": bool(ok), "ms": 1e3 * (time.perf_counter() - t), "checks": checker.checks - c})

    rows: dict[str, list[dict]] = {n: [] for n in names}
    with tqdm(total=len(names) * len(scen), desc=f"planners {workcell.name}", unit="plan") as bar:
        for start, goal, i in scen:
            for name in names:
                seed = args.seed * 1_000_003 + i
                if name == PRIORITIZED:
                    r = prio.plan(start, goal, arms, config=PrioritizedConfig(max_checks=base.max_checks, time_limit=args.time_limit,
                                                                              resolution=args.resolution, seed=seed))
                    row = {"success": r.success, "status": r.status.value, "first_ms": 1e3 * r.time_first,
                           "total_ms": 1e3 * r.time_total, "length_raw": r.length, "length": r.length, "checks": r.checks,
                           "checks_first": r.checks, "capped": r.capped}
                else:
                    cfg = replace(base, algorithm=name, seed=seed, try_straight=(name == "AORRTC"))
                    r = planner.plan(start, goal, arms, config=cfg)
                    row = {"success": r.success, "status": r.status.value, "first_ms": 1e3 * r.time_first,
                           "total_ms": 1e3 * r.time_total, "length_raw": r.length_raw, "length": r.length, "checks": r.checks,
                           "checks_first": r.checks_first, "capped": r.capped}
                rows[name].append(row)
                bar.update(1)

    result = {
        "cell": workcell.name,
        "scenarios": len(scen),
        "time_limit_s": float(args.time_limit),
        "max_checks": int(base.max_checks),
        "default": DEFAULT_ALGORITHM,
        "planners": {n: {**_stats(rows[n], args.time_limit), "straight_first": n == "AORRTC"} for n in names},
        "planners_straight_first": {},
        "straight_valid_fraction": float(np.mean([s["valid"] for s in straight])),
        "resolution_rad": args.resolution,
        "seed": args.seed,
        "arms": len(arms),
        "dof": 7 * len(arms),
        "motion": "home -> pre-grasp of all arms together",
        "placements_drawn": drawn,
        "scenario_time_s": t_scen,
        "wall_time_s": time.perf_counter() - t0,
        "bitstar": bit.__dict__,
    }
    for n in names:
        sf = []
        for j, (s, row) in enumerate(zip(straight, rows[n], strict=True)):
            if n != "AORRTC" and n != PRIORITIZED and s["valid"]:
                L = float(np.linalg.norm(scen[j][1] - scen[j][0]))
                sf.append({"success": True, "status": "straight", "first_ms": s["ms"], "total_ms": s["ms"],
                           "length_raw": L, "length": L, "checks": s["checks"], "checks_first": s["checks"], "capped": False})
            elif n != "AORRTC" and n != PRIORITIZED:
                sf.append({**row, "first_ms": row["first_ms"] + s["ms"], "total_ms": row["total_ms"] + s["ms"],
                           "checks": row["checks"] + s["checks"],
                           "checks_first": None if row["checks_first"] is None else row["checks_first"] + s["checks"]})
            else:
                sf.append(row)
        result["planners_straight_first"][n] = _stats(sf, args.time_limit)
    result["per_scenario"] = {n: [{k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in r.items()}
                                  for r in rows[n]] for n in names}
    (out_dir / "planners.json").write_text(json.dumps(result, indent=1))
    if not args.no_plot:
        _plot(result, rows, out_dir / "planners.png", args.time_limit)
    summary = {k: v for k, v in result.items() if k != "per_scenario"}
    print(json.dumps(summary, indent=1))
    return 0


def _plot(result: dict, rows: dict[str, list[dict]], path: Path, time_limit: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(rows)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4), gridspec_kw={"width_ratios": [3, 2]})
    data = [[min(r["first_ms"], 1e3 * time_limit) if r["success"] else 1e3 * time_limit for r in rows[n]] for n in names]
    ax1.boxplot(data, showfliers=True)
    ax1.set_xticks(range(1, len(names) + 1), names, rotation=30, ha="right")
    ax1.set_yscale("log")
    ax1.set_ylabel("time to first solution [ms] (failures at the limit)")
    ax1.axhline(1e3 * time_limit, color="grey", lw=0.8, ls="--")
    ax1.set_title(f"{result['cell']}: {result['scenarios']} scenarios, {result['dof']} DOF")
    rates = [100 * result["planners"][n]["success_rate"] for n in names]
    ax2.bar(range(len(names)), rates, color=["tab:orange" if n == result["default"] else "tab:blue" for n in names])
    ax2.set_xticks(range(len(names)), names, rotation=30, ha="right")
    ax2.set_ylabel(f"success rate within {time_limit:g} s [%]")
    ax2.set_ylim(0, 105)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
