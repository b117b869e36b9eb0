"""``lgp-binpick bench cycle``: the task-and-motion cycle of one round, against a reference collision check
timed in the same process.

The four-arm experiment's cycle (task planning + motion planning of its one round, ``cycle_ms`` of the round
records) is a wall-clock time and so depends on the machine: the same commit gave 175.9 ms on one machine
and 363.5 ms on another. This benchmark runs the experiment's episodes (``--problem`` with one round each,
by default the four-arm bins) one after another in this process, bin by bin with the policies interleaved,
and times, before and after each, a fixed reference workload: the exact mesh check of ``--reference-cell``
(:meth:`~lgp_binpick.collision.CollisionChecker.is_valid`, always with Coal's dynamic AABB-tree broadphase)
on ``--reference-samples`` seeded random states, the kind of operation most of a cycle consists of.
``cycle_in_reference_checks`` (each round's cycle divided by the time of one reference check around it,
median over rounds) is then a measure of the code that another machine can reproduce; ``cycle_ratio`` is
each policy's median cycle over the first policy's, in the same run.

Each episode is the experiment's (:func:`~lgp_binpick.commands.experiment.run_episode`, seeds
``bin * 1000 + trial``): perception, the round's task and motion planning, its MuJoCo execution (a second
look re-plans during it; that time is part of the cycle). Execution and perception are not timed.

JSON output (other tools read these keys)::

    {"problem": str, "bins": int, "trials": int, "policies": {name: {"cycle_ms_median": float,
     "cycle_cpu_ms_median": float, "cycle_in_reference_checks": float, "cycle_ratio": float, ...}},
     "reference": {"cell": str, "us_per_check": float, ...}, ...}
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

from lgp_binpick.commands.common import print_json

#: the policies timed by default: the four-arm experiment's best arm, then the paper's (kinematic feasibility)
DEFAULT_POLICIES = ("quality/stagger/tilt/carry/seen/look/fit", "kinematic")


def register(subparsers) -> None:
    from lgp_binpick.loop.config import EXECUTORS, GRASP_SOURCES

    p = subparsers.add_parser("cycle", help="task-and-motion cycle of one round [ms], with a reference check timed alongside")
    p.add_argument("--problem", default="four_arm", help="problem of the episodes (default: %(default)s)")
    p.add_argument("--bins", type=int, default=10, help="bins (problem seeds 0..B-1) (default: %(default)s)")
    p.add_argument("--trials", type=int, default=1, help="trials per bin (default: %(default)s)")
    p.add_argument("--policies", type=lambda v: [x for x in v.split(",") if x], default=list(DEFAULT_POLICIES),
                   metavar="P1,P2,...", help="policies with variants; the first is the ratios' baseline "
                                             f"(default: {','.join(DEFAULT_POLICIES)})")
    p.add_argument("--grasps", choices=GRASP_SOURCES, default="detector", help="grasp source (default: %(default)s)")
    p.add_argument("--executor", choices=EXECUTORS, default="mujoco", help="executor (default: %(default)s)")
    p.add_argument("--reference-cell", default="panda_dual", help="cell of the reference check (default: %(default)s)")
    p.add_argument("--reference-samples", type=int, default=500,
                   help="states per reference timing, one before and one after each episode (default: %(default)s)")
    p.add_argument("--json", action="store_true", help="print JSON (the default output is JSON too)")
    p.set_defaults(func=run)


class ReferenceCheck:
    """The reference workload: :meth:`CollisionChecker.is_valid` of ``cell`` with Coal's dynamic AABB-tree
    broadphase on ``samples`` random states (seed 0), timed as wall-clock and CPU time per state [µs]."""

    def __init__(self, cell: str = "panda_dual", samples: int = 500):
        from lgp_binpick.collision import AABB_TREE, CollisionChecker
        from lgp_binpick.workcell import Workcell

        self.workcell = Workcell.load(cell)
        # a fixed workload: Coal's dynamic AABB tree, whatever broadphase the library's checkers use
        self.checker = CollisionChecker(self.workcell, broadphase=AABB_TREE)
        rng = np.random.default_rng(0)
        self.states = [self.workcell.random_configuration(rng) for _ in range(samples)]
        self.wall_us: list[float] = []
        self.cpu_us: list[float] = []

    def time(self) -> float:
        """One timing over all states; returns its wall-clock µs per state (kept in :attr:`wall_us`)."""
        t0, c0 = time.perf_counter(), time.process_time()
        for q in self.states:
            self.checker.is_valid(q)
        n = len(self.states)
        self.wall_us.append((time.perf_counter() - t0) / n * 1e6)
        self.cpu_us.append((time.process_time() - c0) / n * 1e6)
        return self.wall_us[-1]


def bench_cycle(problem: str = "four_arm", bins: int = 10, trials: int = 1, policies=DEFAULT_POLICIES,
                grasps: str = "detector", executor: str = "mujoco", reference_cell: str = "panda_dual",
                reference_samples: int = 500, progress: bool = True) -> dict:
    """Run the benchmark and return the JSON dict (see the module docstring).

    Raises:
        InvalidInputError: no policy, a policy named twice, or fewer than one bin, trial or reference sample.
        UnknownNameError: an unknown policy, variant, problem or cell (lists the valid ones).
    """
    from lgp_binpick.commands.experiment import episode_spec, run_episode, variant_arm
    from lgp_binpick.errors import InvalidInputError, UnknownNameError
    from lgp_binpick.task import policy_names

    policies = list(policies)
    if not policies or len(set(policies)) != len(policies):
        raise InvalidInputError(f"--policies must name at least one policy, each once, got {policies}")
    if bins < 1 or trials < 1 or reference_samples < 1:
        raise InvalidInputError(f"--bins, --trials and --reference-samples must be >= 1, got {bins}, {trials}, {reference_samples}")
    for pol in policies:
        if pol.split("/")[0] not in policy_names():
            raise UnknownNameError("policy", pol.split("/")[0], policy_names())
    arms = [variant_arm(pol, problem, max_rounds=1) for pol in policies]
    options = argparse.Namespace(grasps=grasps, executor=executor, planner="sampling")
    ref = ReferenceCheck(reference_cell, reference_samples)
    ref.time()  # warm-up, not used
    episodes: dict[str, list[dict]] = {a.key: [] for a in arms}
    for b in range(bins):
        for t in range(trials):
            for arm in arms:
                before = ref.time()
                e = run_episode(episode_spec(arm, b, t, options))
                e["reference_us"] = 0.5 * (before + ref.time())  # the machine's speed around this episode
                if "error" in e:
                    raise InvalidInputError(f"problem {problem!r} bin {b}: {e['error']}")
                episodes[arm.key].append(e)
        if progress:
            print(f"bench cycle: bin {b + 1}/{bins}, reference check {ref.wall_us[-1]:.1f} µs", file=sys.stderr)
    out_pol = {}
    base = None
    for key, eps in episodes.items():
        rows = [(r, e["reference_us"]) for e in eps for r in e["rounds_detail"]]
        cyc = [r["cycle_ms"] for r, _ in rows]
        s = {
            "rounds": len(rows),
            "cycle_ms_median": float(np.median(cyc)),
            "cycle_ms_mean": float(np.mean(cyc)),
            "cycle_cpu_ms_median": float(np.median([r["cycle_cpu_ms"] for r, _ in rows])),
            "task_ms_median": float(np.median([r["task_ms"] for r, _ in rows])),
            "motion_ms_median": float(np.median([r["motion_ms"] for r, _ in rows])),
            "revise_ms_median": float(np.median([r.get("revise_ms", 0.0) for r, _ in rows])),
            # each round's cycle over the reference check timed around its episode
            "cycle_in_reference_checks": float(np.median([r["cycle_ms"] * 1e3 / us for r, us in rows])),
            "executed_share": float(np.mean([r["status"] == "executed" for r, _ in rows])),
            # per round, bin-major (bin 0 trial 0, bin 0 trial 1, ...): to pair runs of two commits by round
            "cycle_ms_rounds": [round(r["cycle_ms"], 3) for r, _ in rows],
            "cycle_cpu_ms_rounds": [round(r["cycle_cpu_ms"], 3) for r, _ in rows],
            "reference_us_rounds": [round(us, 3) for _, us in rows],
            "picked": sum(e["picked"] for e in eps),
            "grasp_attempts": sum(e["grasp_attempts"] for e in eps),
        }
        base = s["cycle_ms_median"] if base is None else base
        s["cycle_ratio"] = s["cycle_ms_median"] / base
        out_pol[key] = s
    runs = ref.wall_us[1:]
    return {
        "problem": problem,
        "bins": bins,
        "trials": trials,
        "grasps": grasps,
        "executor": executor,
        "baseline_policy": arms[0].key,
        "policies": out_pol,
        "reference": {"cell": reference_cell, "samples": reference_samples, "us_per_check": statistics.median(runs),
                      "us_per_check_min": min(runs), "us_per_check_max": max(runs),
                      "cpu_us_per_check": statistics.median(ref.cpu_us[1:]), "timings": len(runs)},
        "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }


def run(args: argparse.Namespace) -> int:
    print_json(bench_cycle(args.problem, args.bins, args.trials, args.policies, args.grasps, args.executor,
                           args.reference_cell, args.reference_samples))
    return 0
