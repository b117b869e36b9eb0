"""``lgp-binpick bench goals``: goal kinds planned, executed in MuJoCo and scored, over seeds.

Output (JSON on stdout): ``{"kind", "cell", "seeds", "reached", "n", "rate", "median_position_error_mm",
"max_position_error_mm", "median_yaw_error_deg", "max_yaw_error_deg", "median_plan_duration_s",
"median_optimise_ms", "build_ms", "runs": [...]}``; each run is :meth:`GoalResult.to_dict` with its seed.
``reached`` counts the seeds whose goal MuJoCo confirmed. ``optimise_ms`` is wall-clock time (the machine may
be loaded; ``iterations`` is the solver's count); the first solve includes the one program build
(``build_ms``), the median is over the later ones.
"""

from __future__ import annotations

import statistics

from lgp_binpick.commands.common import print_json

KINDS = ("place_at_pose", "handover", "tray")


def register(sub) -> None:
    p = sub.add_parser("goals", help="goal kinds (place at pose...) planned, executed in MuJoCo and scored over seeds")
    p.add_argument("--kind", choices=KINDS, default="place_at_pose", help="goal kind (default: place_at_pose)")
    p.add_argument("--seeds", type=int, nargs="+", default=list(range(10)), help="case seeds (default: 0..9)")
    p.add_argument("--object", default="banana", help="object kind of the place cases (default: banana; the handover "
                                                     "cases hand over a 28 cm baton)")
    p.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    p.set_defaults(func=run)


def _case(kind: str, seed: int, obj: str):
    from lgp_binpick.goals.cases import handover_case, place_case, tray_case

    if kind == "place_at_pose":
        return place_case(seed, obj)
    if kind == "handover":
        return handover_case(seed)
    if kind == "tray":
        return tray_case(seed)
    raise AssertionError(kind)  # pragma: no cover - argparse restricts the choices


def run(args) -> int:
    from lgp_binpick.errors import InvalidInputError
    from lgp_binpick.goals import GoalPlanner, run_goal
    from lgp_binpick.problem import check_seed
    from lgp_binpick.workcell import Workcell

    for s in args.seeds:
        check_seed(s, "--seeds value")
    if not args.seeds:
        raise InvalidInputError("--seeds needs at least one seed")
    planner, runs, results = None, [], []
    for seed in args.seeds:
        problem, goal = _case(args.kind, seed, args.object)
        planner = planner or GoalPlanner(Workcell.load(problem.cell))
        r = run_goal(problem, goal, planner)
        results.append(r)
        runs.append({"seed": seed, **r.to_dict()})
    objs = [o for r in results if r.score is not None for o in r.score.objects]
    pe = [1e3 * o.position_error for o in objs]
    ye = [o.yaw_error * 57.29577951308232 for o in objs]
    opt = [r.timings_ms.get("optimise", 0.0) - r.timings_ms.get("build", 0.0) for r in results if "optimise" in r.timings_ms]
    durations = [r.plan.duration for r in results if r.plan.plan is not None]
    reached = sum(r.success for r in results)
    print_json({
        "kind": args.kind, "cell": planner.workcell.spec.name, "seeds": list(args.seeds), "n": len(results),
        "reached": reached, "rate": round(reached / len(results), 3),
        "median_position_error_mm": round(statistics.median(pe), 2) if pe else None,
        "max_position_error_mm": round(max(pe), 2) if pe else None,
        "median_yaw_error_deg": round(statistics.median(ye), 2) if ye else None,
        "max_yaw_error_deg": round(max(ye), 2) if ye else None,
        "median_plan_duration_s": round(statistics.median(durations), 3) if durations else None,
        "median_optimise_ms": round(statistics.median(opt), 1) if opt else None,
        "build_ms": round(max(r.timings_ms.get("build", 0.0) for r in results), 1),
        "machine_note": "wall-clock times on a shared, loaded 2-core machine",
        "runs": runs,
    })
    return 0
