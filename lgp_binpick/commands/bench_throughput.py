"""``lgp-binpick bench throughput``: picks per hour of the round optimiser against today's default planner.

Runs the same bins (``--seeds``, policy seeds ``seed * 1000`` as ``clear``) with each planner of
``--planners`` (default ``round,sampling``) in one process, MuJoCo executing and the detector proposing, and
writes ``DIR/throughput.json``::

    {"runs": [{"planner", "cell", "problem", "seeds", "objects", "picks", "rounds", "exec_s",
      "critical_planning_s", "hidden_planning_s", "critical_cycle_ms_median", "picks_per_hour", "picks_per_hour_exec", "round_s_median", "bound_s_median",
      "ratio_to_bound_median", "phase_s_median": {phase: s}, "nlp_ms_median", "nlp_success_rate",
      "fallbacks", "grasp_success_rate", "dropped", "collisions", "collisions_unreported"}, ...]}

and ``DIR/throughput.png``, each arm's phases over the first rounds, the planners one above the other.

Definitions:

* ``picks``: objects MuJoCo confirms resting in a drop zone; ``rounds``: rounds in which an arm moved;
* ``exec_s``: simulated execution time [s] (the executor's records: the plan's segments plus its 0.6 s settle
  before it judges the release, ``ExecutorConfig.settle_time``; and each episode's final return home of the
  parked arms, ``EpisodeRecord.home_s``);
* every planner runs in the same loop: the next round's depth image taken during this round's execution as
  soon as the arms have left the camera's view, and its planning overlapped with the rest of the execution
  (``execution.early_image``, ``execution.overlap``; ``--no-overlap``: the image after the round, nothing
  hidden);
* ``critical_planning_s``: the perception, task and motion planning on the critical path [s] (wall-clock,
  ``RoundRecord.critical_ms``: what did not fit in the execution time left after the image's instant; the
  first round's all of it; torch's first detection is made before the timed runs); ``hidden_planning_s``:
  the rest (``hidden_ms``); ``critical_cycle_ms_median``: per round, the task and motion planning on the
  critical path (the hidden time counted against perception first) [ms], median;
* ``picks_per_hour``: ``picks`` over ``exec_s + critical_planning_s``; ``picks_per_hour_exec`` over
  ``exec_s`` alone;
* ``round_s``: an executed plan's duration (segments with holds, no settle) [s]; ``bound_s``: per arm, the
  rest-to-rest time-optimal time (TOPPRA at the full limits, :func:`~lgp_binpick.motion.retime.retime`) of
  the straight moves between the waypoints the round visits, plus the round's holds; the slowest arm's;
  ``ratio_to_bound_median``: median over rounds of ``round_s / bound_s``;
* ``phase_s_median``: median duration of each phase over executed rounds [s];
* ``nlp_ms_median``, ``nlp_success_rate``: the round NLP's solve time and success over the rounds it ran
  (None for planners without it); ``fallbacks``: rounds executed with the fallback plan, by reason
  (:data:`~lgp_binpick.motion.round_planner.FALLBACK_REASONS`);
* ``grasp_success_rate``: successful picks over grasp attempts; ``dropped``: objects lifted and not
  delivered;
* ``collisions``: contacts of an arm with the world or another arm that MuJoCo saw; ``collisions_unreported``:
  those the plan's own check had not flagged (every executed plan passed its own check, so all of them).
"""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path

import numpy as np

from lgp_binpick.commands.common import print_json

#: the planners compared by default: the round optimiser, then today's default
DEFAULT_PLANNERS = ("round", "sampling")

#: the keys of a run, in order (other tools read them)
RUN_KEYS = ("planner", "cell", "problem", "seeds", "objects", "picks", "rounds", "exec_s", "critical_planning_s",
            "hidden_planning_s", "critical_cycle_ms_median", "picks_per_hour", "picks_per_hour_exec", "round_s_median", "bound_s_median", "ratio_to_bound_median",
            "phase_s_median", "nlp_ms_median", "nlp_success_rate", "fallbacks", "grasp_success_rate", "dropped",
            "collisions", "collisions_unreported")


def register(subparsers) -> None:
    from lgp_binpick.loop.config import PLANNERS

    p = subparsers.add_parser("throughput", help="picks per hour of the round optimiser and today's default planner",
                              description=__doc__.splitlines()[0])
    p.add_argument("--cell", default="panda_dual", help="cell (default: %(default)s)")
    p.add_argument("--problem", default="centred", help="problem (default: %(default)s)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="bin seeds (default: 0 1 2)")
    p.add_argument("--planners", type=lambda v: [x for x in v.split(",") if x], default=list(DEFAULT_PLANNERS),
                   metavar="P1,P2", help=f"planners, of {', '.join(PLANNERS)} (default: {','.join(DEFAULT_PLANNERS)})")
    p.add_argument("--policy", default="kinematic",
                   help="task policy, optionally with presets after it (kinematic/stagger) (default: %(default)s)")
    p.add_argument("--timeline-rounds", type=int, default=4, help="rounds shown in the timeline (default: %(default)s)")
    p.add_argument("--max-rounds", type=int, default=40, help="round limit per bin (default: %(default)s)")
    p.add_argument("--no-overlap", dest="overlap", action="store_false",
                   help="take each depth image after its round and hide no planning")
    p.add_argument("--out", required=True, metavar="DIR", help="folder of throughput.json and throughput.png")
    p.set_defaults(func=run)


def round_bound(workcell, plan) -> float:
    """The rest-to-rest time-optimal time of ``plan``'s round (module docstring) [s]."""
    from lgp_binpick.motion.retime import RetimeConfig, retime
    from lgp_binpick.types import JointPath

    holds = sum(s.trajectory.duration for s in plan.segments if s.phase in ("grasp", "place"))
    moves = [s.trajectory for s in plan.segments if s.phase not in ("grasp", "place")]
    cfg = RetimeConfig(check_collisions=False)
    worst = 0.0
    for j, arm in enumerate(plan.arms):
        cols = slice(7 * j, 7 * j + 7)
        # the waypoints the round visits: every moving segment's ends
        total = 0.0
        for tr in moves:
            a, b = tr.q[0, cols], tr.q[-1, cols]
            if np.max(np.abs(b - a)) < 1e-9:
                continue
            r = retime(workcell, JointPath((arm,), np.vstack([a, b])), config=cfg)
            total += r.duration
        worst = max(worst, total)
    return worst + holds


def _median(xs) -> float | None:
    xs = list(xs)
    return round(float(statistics.median(xs)), 4) if xs else None


def run_planner(planner: str, cell: str, problem: str, seeds, policy: str = "kinematic", progress: bool = True,
                max_rounds: int = 40, overlap: bool = True) -> tuple[dict, list]:
    """One planner over the bins ``seeds``: the run's dict (:data:`RUN_KEYS`) and the plans of the first bin;
    ``overlap``: the next round's image taken early and its planning overlapped with execution
    (``execution.early_image``, ``execution.overlap``)."""
    from lgp_binpick.commands.clear import episode_seed
    from lgp_binpick.experiments.presets import resolve_config, split_policy
    from lgp_binpick.loop.config import (
        ExecutionConfig,
        MotionConfig,
        PerceptionConfig,
        PipelineConfig,
        TaskConfig,
    )
    from lgp_binpick.loop.pipeline import Pipeline
    from lgp_binpick.motion.round_planner import FALLBACK_REASONS
    from lgp_binpick.problem_catalog import load_sized_problem

    base_policy, presets = split_policy(policy)
    picks = rounds = objects = attempts = successes = dropped = collisions = 0
    exec_s = plan_s = hidden_s = 0.0
    cycle_critical: list[float] = []
    round_s, bound_s, ratios, nlp_ms = [], [], [], []
    nlp_ok = nlp_runs = 0
    phases: dict[str, list[float]] = {}
    fallbacks = {r: 0 for r in FALLBACK_REASONS} if planner == "round" else {}
    first_plans: list = []
    for seed in seeds:
        prob = load_sized_problem(problem, seed, cell, None, None)
        cfg = PipelineConfig(perception=PerceptionConfig(grasps="detector"),
                             task=TaskConfig(policy=base_policy), motion=MotionConfig(planner=planner),
                             execution=ExecutionConfig(executor="mujoco", early_image=overlap, overlap=overlap),
                             max_rounds=max_rounds)
        # ``policy/preset/...`` (``kinematic/stagger``): the presets' fields on top, as ``clear`` applies them
        pipe = Pipeline(prob, resolve_config(presets, base=cfg), episode_seed(seed, 0))
        rec = pipe.run()
        if not first_plans:
            first_plans = list(pipe.plans)
        objects += rec.objects
        picks += rec.picked
        rounds += rec.rounds
        for r in rec.rounds_detail:
            plan_s += r.critical_ms / 1e3
            hidden_s += r.hidden_ms / 1e3
            # task and motion planning on the critical path: what the hidden part leaves after perception
            cycle_critical.append(max(0.0, r.cycle_ms - max(0.0, r.hidden_ms - r.perception_ms)))
        exec_s += rec.home_s  # the parked arms' return home at the end of the episode
        collisions += len(rec.home_collisions)
        for r in rec.moved:
            exec_s += r.exec_s
            collisions += len(r.collisions)
        executed = rec.executed
        for r in executed:
            attempts += len(r.arms)
            successes += sum(r.success)
            dropped += sum(1 for ok, lifted in zip(r.success, r.lifted, strict=False) if lifted and not ok)
            m = r.motion_stages_ms
            if "round_nlp" in m and (m.get("round_nlp", 0.0) > 0.0 or m.get("round_fallback_solver")):
                nlp_runs += 1
                nlp_ms.append(m["round_nlp"])
                nlp_ok += 0 if m.get("round_fallback_solver") else 1
            for reason in fallbacks:
                fallbacks[reason] += int(m.get(f"round_fallback_{reason}", 0.0))
        for plan in pipe.plans:
            if plan.delays and any(plan.delays):
                continue  # a staggered round's segments are steps of several phases
            rs = plan.duration
            bs = round_bound(pipe.workcell, plan)
            round_s.append(rs)
            bound_s.append(bs)
            ratios.append(rs / bs)
            for s in plan.segments:
                phases.setdefault(s.phase, []).append(s.trajectory.duration)
        if progress:
            print(f"{planner} seed {seed}: {rec.picked}/{rec.objects} in {rec.rounds} rounds", file=sys.stderr)
    total = exec_s + plan_s
    out = {
        "planner": planner, "cell": cell, "problem": problem, "seeds": list(seeds), "objects": objects,
        "picks": picks, "rounds": rounds, "exec_s": round(exec_s, 3), "critical_planning_s": round(plan_s, 3),
        "hidden_planning_s": round(hidden_s, 3), "critical_cycle_ms_median": _median(cycle_critical),
        "picks_per_hour": round(picks / total * 3600, 1) if total > 0 else 0.0,
        "picks_per_hour_exec": round(picks / exec_s * 3600, 1) if exec_s > 0 else 0.0,
        "round_s_median": _median(round_s), "bound_s_median": _median(bound_s),
        "ratio_to_bound_median": _median(ratios),
        "phase_s_median": {k: _median(v) for k, v in phases.items()},
        "nlp_ms_median": _median(nlp_ms), "nlp_success_rate": round(nlp_ok / nlp_runs, 4) if nlp_runs else None,
        "fallbacks": fallbacks, "grasp_success_rate": round(successes / attempts, 4) if attempts else None,
        # every executed plan passed its planner's own collision check (both planners execute only checked
        # plans), so each contact MuJoCo saw is one that check had not flagged
        "dropped": dropped, "collisions": collisions, "collisions_unreported": collisions,
    }
    assert tuple(out) == RUN_KEYS
    return out, first_plans


def timeline(runs: list[tuple[str, list]], path: Path, n_rounds: int = 4) -> None:
    """Each arm's phases over the first ``n_rounds`` plans of each run, the runs one above the other."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"approach": "#4c72b0", "descend": "#55a868", "grasp": "#c44e52", "lift": "#8172b2",
               "transfer": "#ccb974", "place": "#64b5cd", "retreat": "#999999"}
    fig, axes = plt.subplots(len(runs), 1, figsize=(11, 1.6 + 1.2 * len(runs)), sharex=True, squeeze=False)
    for ax, (name, plans) in zip(axes[:, 0], runs, strict=True):
        t0 = 0.0
        arms = sorted({k for p in plans[:n_rounds] for k in p.arms})
        for p in plans[:n_rounds]:
            t = t0
            for s in p.segments:
                for k in p.arms:
                    row = arms.index(k)
                    ax.barh(row, s.trajectory.duration, left=t, color=colours.get(s.phase.split("+")[0], "#dddddd"),
                            edgecolor="white", linewidth=0.3)
                t += s.trajectory.duration
            ax.axvline(t0, color="black", linewidth=0.5)
            t0 = t
        ax.set_yticks(range(len(arms)), [f"a{k}" for k in arms])
        ax.set_title(f"{name}: first {min(n_rounds, len(plans))} rounds", fontsize=9, loc="left")
    axes[-1, 0].set_xlabel("time [s] (planned segments; the executor's settle between rounds not shown)")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in colours.values()]
    fig.legend(handles, list(colours), loc="upper right", ncol=7, fontsize=7)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _warm_up(cell: str, problem: str, seed: int) -> None:
    """One untimed observation and detection (torch's and the detector's first call take seconds), so that
    the first planner's first round is not charged for them."""
    from lgp_binpick.loop.config import (
        ExecutionConfig,
        MotionConfig,
        PerceptionConfig,
        PipelineConfig,
    )
    from lgp_binpick.loop.pipeline import Pipeline
    from lgp_binpick.problem_catalog import load_sized_problem

    prob = load_sized_problem(problem, seed, cell, None, None)
    Pipeline(prob, PipelineConfig(perception=PerceptionConfig(grasps="detector"), motion=MotionConfig(planner="linear"), execution=ExecutionConfig(executor="mujoco"))).propose()


def bench_throughput(cell: str, problem: str, seeds, out_dir, planners=DEFAULT_PLANNERS, policy: str = "kinematic",
                     timeline_rounds: int = 4, progress: bool = True, max_rounds: int = 40, overlap: bool = True) -> dict:
    """Run the benchmark, write ``throughput.json`` and ``throughput.png`` into ``out_dir``; return the JSON dict.

    Raises:
        InvalidInputError: no seeds, or no planner, or a planner named twice.
        UnknownNameError: an unknown planner (lists the valid ones).
    """
    from lgp_binpick.errors import InvalidInputError, UnknownNameError
    from lgp_binpick.loop.config import PLANNERS

    planners, seeds = list(planners), [int(s) for s in seeds]
    if not seeds:
        raise InvalidInputError("--seeds must name at least one bin seed")
    if max_rounds < 1 or timeline_rounds < 1:
        raise InvalidInputError(f"--max-rounds and --timeline-rounds must be >= 1, got {max_rounds}, {timeline_rounds}")
    if not planners or len(set(planners)) != len(planners):
        raise InvalidInputError(f"--planners must name at least one planner, each once, got {planners}")
    for p in planners:
        if p not in PLANNERS:
            raise UnknownNameError("planner", p, PLANNERS)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _warm_up(cell, problem, seeds[0])
    runs, plans = [], []
    for p in planners:
        r, first = run_planner(p, cell, problem, seeds, policy, progress, max_rounds, overlap)
        runs.append(r)
        plans.append((p, first))
    data = {"runs": runs}
    (out / "throughput.json").write_text(json.dumps(data, indent=1))
    timeline(plans, out / "throughput.png", timeline_rounds)
    return data


def run(args) -> int:
    print_json(bench_throughput(args.cell, args.problem, args.seeds, args.out, args.planners, args.policy,
                                args.timeline_rounds, max_rounds=args.max_rounds, overlap=args.overlap))
    return 0
