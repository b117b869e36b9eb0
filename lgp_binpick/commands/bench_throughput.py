"""``lgp-binpick bench throughput``: picks per hour of the round optimiser against today's default planner.

Runs the same bins (``--seeds``, policy seeds ``seed * 1000`` as ``clear``) with each planner of
``--planners`` (default ``round,sampling``) in one process, MuJoCo executing and the detector proposing, and
writes ``DIR/throughput.json``::

    {"runs": [{"planner", "cell", "problem", "policy", "seeds", "objects", "picks", "rounds", "exec_s",
      "critical_planning_s", "hidden_planning_s", "critical_cycle_ms_median", "picks_per_hour", "picks_per_hour_exec", "round_s_median", "bound_s_median",
      "ratio_to_bound_median", "phase_s_median": {phase: s}, "nlp_ms_median", "nlp_success_rate",
      "fallbacks", "grasp_success_rate", "dropped", "collisions", "collisions_unreported", "carried_contacts"}, ...]}

and ``DIR/throughput.png``, each arm's phases over the first rounds, the planners one above the other.

``--paired`` compares the two planners on the same grasps: the two runs' episodes part after their first rounds,
so their counts compare different grasps. In the round planner's run (the *reference*) every grasp round is
executed twice from the same MuJoCo state (:meth:`~lgp_binpick.loop.world.MujocoWorld.snapshot` and
``restore``: ``mj_copyData`` and the executor's own state, bit-identical): first the ``sampling`` plan of the
round's joint action (the *baseline*; the plan the round planner made of it as its fallback, the one the
sampling planner makes of that action from that state), then the round plan, with which the episode goes on. The
reference's record is the unpaired run's (the same fingerprint), so its ``runs`` entry is that run's. The JSON
then has a ``paired`` section::

    {"paired": {"reference": "round", "baseline": "sampling", "seeds", "rounds", "same_plan_rounds",
      "planners": {planner: {"grasps", "picked", "dropped", "slipped", "collisions", "collisions_unreported", "carried_contacts",
                             "exec_s_per_round_median"}},
      "discordant": {"picked_by_round_only", "picked_by_sampling_only", "sign_test_p"},
      "collisions": [{"seed", "round", "planner", "bodies", "t"}, ...],
      "pairs": [{"seed", "round", "arm", "object", "same_plan", "outcome": {planner: outcome}}, ...]}}

with, per arm of a round, ``outcome`` ``picked`` (delivered), ``dropped`` (lost after the lift) or ``slipped``
(never lifted); ``same_plan_rounds``: rounds whose round plan was the fallback (both executions the same plan);
``exec_s_per_round_median``: the paired executions' simulated time with the settle [s]; ``discordant``: grasps
picked by one planner's plan and not the other's, and the two-sided exact sign (McNemar) test of the two counts
(the probability of a split at least as unbalanced if either plan were as likely to deliver the discordant grasp).

Definitions:

* ``policy``: ``--policy`` as given (the task policy and the presets applied on top, ``quality/two-arm-best``);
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
  those the plan's own check had not flagged (every executed plan passed its own check, so all of them);
  ``carried_contacts``: contacts MuJoCo saw of a carried object (lifted, not yet released) with another arm,
  another carried object or the world but its own tray (the record's
  :attr:`~lgp_binpick.loop.records.RoundRecord.carried_contacts`), counted apart from ``collisions``: no
  planning check models two carried objects, nor one at all without ``motion.carry_capsule`` /
  ``carry_from_image``, so every one is unreported too (the paired section counts them the same way).
"""

from __future__ import annotations

import json
import statistics
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lgp_binpick.commands.common import print_json

#: the planners compared by default: the round optimiser, then today's default
DEFAULT_PLANNERS = ("round", "sampling")

#: the keys of a run, in order (other tools read them)
RUN_KEYS = ("planner", "cell", "problem", "policy", "seeds", "objects", "picks", "rounds", "exec_s", "critical_planning_s",
            "hidden_planning_s", "critical_cycle_ms_median", "picks_per_hour", "picks_per_hour_exec", "round_s_median", "bound_s_median", "ratio_to_bound_median",
            "phase_s_median", "nlp_ms_median", "nlp_success_rate", "fallbacks", "grasp_success_rate", "dropped",
            "collisions", "collisions_unreported", "carried_contacts")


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
    p.add_argument("--paired", action="store_true",
                   help=f"also execute each round of the {PAIRED_REFERENCE} planner's episodes with the {PAIRED_BASELINE} "
                        "plan of the same joint action, from the same MuJoCo state (the JSON's \"paired\" section)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder of throughput.json and throughput.png")
    p.set_defaults(func=run)


def rest_to_rest(workcell, arm: int, a, b):
    """TOPPRA's rest-to-rest time-optimal retiming, at the full limits, of ``arm``'s straight move from ``a`` to ``b``
    (7,) [rad] (a :class:`~lgp_binpick.motion.retime.RetimeResult`), or None where the arm does not move: the
    moves the bounds are made of (``round_bound``, ``bench bound``)."""
    from lgp_binpick.motion.retime import RetimeConfig, retime
    from lgp_binpick.types import JointPath

    a, b = np.asarray(a), np.asarray(b)
    if np.max(np.abs(b - a)) < 1e-9:
        return None
    return retime(workcell, JointPath((arm,), np.vstack([a, b])), config=RetimeConfig(check_collisions=False))


def round_bound(workcell, plan) -> float:
    """The rest-to-rest time-optimal time of ``plan``'s round (module docstring) [s]."""
    holds = sum(s.trajectory.duration for s in plan.segments if s.phase in ("grasp", "place"))
    moves = [s.trajectory for s in plan.segments if s.phase not in ("grasp", "place")]
    worst = 0.0
    for j, arm in enumerate(plan.arms):
        cols = slice(7 * j, 7 * j + 7)
        # the waypoints the round visits: every moving segment's ends
        times = (rest_to_rest(workcell, arm, tr.q[0, cols], tr.q[-1, cols]) for tr in moves)
        worst = max(worst, sum(r.duration for r in times if r is not None))
    return worst + holds


#: ``--paired``: the planner whose episodes run (the reference) and the planner each of its rounds is paired with
PAIRED_REFERENCE, PAIRED_BASELINE = "round", "sampling"

#: what became of one arm's grasp in a paired execution: delivered to its zone, lost after the lift, or never lifted
PAIR_OUTCOMES = ("picked", "dropped", "slipped")

#: the keys of each planner's counts in the ``paired`` section, in order
PAIRED_KEYS = ("grasps", "picked", "dropped", "slipped", "collisions", "collisions_unreported", "carried_contacts",
               "exec_s_per_round_median")


@dataclass(frozen=True)
class RoundPair:
    """One grasp round of a reference episode, executed with both planners' plans of its joint action.

    Attributes:
        seed: the bin seed; index: the round's index in its episode (``RoundRecord.index``) [-].
        arms: the active arms; objects: the object each arm was sent for (the grasp's, else the one the simulator
            saw the reference's grasp aimed at; None: neither).
        same_plan: the reference planner's plan is the baseline's (the round planner fell back to it).
        outcomes: per planner, per arm, one of :data:`PAIR_OUTCOMES`.
        collisions: per planner, the arms' contacts MuJoCo saw (:class:`~lgp_binpick.loop.records.Collision`).
        carried: per planner, the carried objects' contacts MuJoCo saw (the same type).
        exec_s: per planner, the simulated execution time with the executor's settle [s].
        start_qpos: per planner, MuJoCo's ``qpos`` as its execution started (equal: the same state).
    """

    seed: int
    index: int
    arms: tuple[int, ...]
    objects: tuple[int | None, ...]
    same_plan: bool
    outcomes: dict[str, tuple[str, ...]]
    collisions: dict[str, tuple]
    carried: dict[str, tuple]
    exec_s: dict[str, float]
    start_qpos: dict[str, np.ndarray] = field(repr=False, compare=False)


def _outcomes(out, arms) -> tuple[str, ...]:
    """Each arm's :data:`PAIR_OUTCOMES` entry in an :class:`~lgp_binpick.loop.records.ExecutionOutcome`."""
    return tuple("picked" if out.success.get(k, False) else "dropped" if out.lifted.get(k, False) else "slipped"
                 for k in arms)


class _FallbackRecorder:
    """The round planner's linear planner, noting the plan it makes of each joint action (the round's fallback,
    the baseline's plan of that action); everything else passes through to it."""

    def __init__(self, linear):
        self._linear = linear
        self.plans: list[tuple] = []  # (action, plan) of the round being planned

    def __getattr__(self, name):
        return getattr(self._linear, name)

    def plan(self, action, space, **kw):
        r = self._linear.plan(action, space, **kw)
        if r.success:
            self.plans.append((action, r.plan))
        return r

    def baseline_of(self, action):
        """The linear (sampling) plan of ``action`` made in this round, or None."""
        return next((p for a, p in self.plans if a is action), None)


class PairedWorld:
    """A :class:`~lgp_binpick.loop.world.MujocoWorld` that executes every grasp round twice from the same state:
    first the baseline's plan of the round's joint action, then (after :meth:`~lgp_binpick.loop.world.MujocoWorld.restore`)
    the reference's, which the episode continues from. Everything else passes through to the world."""

    def __init__(self, world, recorder: _FallbackRecorder):
        self._world = world
        self._recorder = recorder
        #: per execution: (arms, objects, same_plan, {planner: (outcome, start qpos)}), None for an unpaired one
        self.executions: list = []

    def __getattr__(self, name):
        return getattr(self._world, name)

    def _qpos(self) -> np.ndarray:
        return self._world.executor.scene.data.qpos.copy()

    def execute(self, plan, revise=None):
        base = self._recorder.baseline_of(plan.action)
        self._recorder.plans = []  # the round is planned; the next one starts afresh
        if base is None:  # a push round (no joint action planned)
            self.executions.append(None)
            return self._world.execute(plan, revise=revise)
        snap = self._world.snapshot()
        q_base = self._qpos()
        out_base = self._world.execute(base)  # the baseline has no early image or second look to take
        self._world.restore(snap)
        q_ref = self._qpos()
        out = self._world.execute(plan, revise=revise)
        # the grasp's object where the task level knows it (oracle grasps), else the one MuJoCo saw it aimed at
        objects = tuple(plan.action.grasps[k].object_id if plan.action.grasps[k].object_id is not None
                        else out.aimed_at.get(k) for k in plan.arms)
        self.executions.append((plan.arms, objects, base.segments is plan.segments,
                                {PAIRED_BASELINE: (out_base, q_base), PAIRED_REFERENCE: (out, q_ref)}))
        return out

    def pairs_of(self, seed: int, record) -> list[RoundPair]:
        """The :class:`RoundPair` of each paired round of the episode ``record`` (this world's episode)."""
        moved = record.moved
        if len(moved) != len(self.executions):
            raise RuntimeError(f"{len(self.executions)} executions for {len(moved)} rounds that moved")
        out = []
        for r, e in zip(moved, self.executions, strict=True):
            if e is None:
                continue
            arms, objects, same, runs = e
            pair = RoundPair(int(seed), int(r.index), tuple(arms), objects, bool(same),
                             {p: _outcomes(o, arms) for p, (o, _) in runs.items()},
                             {p: tuple(o.collisions) for p, (o, _) in runs.items()},
                             {p: tuple(o.carried_contacts) for p, (o, _) in runs.items()},
                             {p: float(o.duration) for p, (o, _) in runs.items()},
                             {p: q for p, (_, q) in runs.items()})
            if tuple(r.success) != tuple(o == "picked" for o in pair.outcomes[PAIRED_REFERENCE]):
                raise RuntimeError(f"round {r.index}: the record's success {r.success} is not the paired reference's")
            out.append(pair)
        return out


def pair_episode(pipe) -> PairedWorld:
    """Make ``pipe`` (a :class:`~lgp_binpick.loop.pipeline.Pipeline` of the round planner, MuJoCo executing)
    execute each grasp round with both plans of its joint action (:class:`PairedWorld`); returns the world,
    whose :meth:`PairedWorld.pairs_of` gives the pairs after ``pipe.run()``.

    Raises:
        InvalidInputError: ``pipe`` does not plan with the round planner, or does not execute in MuJoCo.
    """
    from lgp_binpick.errors import InvalidInputError
    from lgp_binpick.loop.world import MujocoWorld
    from lgp_binpick.motion.round_planner import OptimisedRoundPlanner

    rp = getattr(pipe.planner, "__self__", None)
    if not isinstance(rp, OptimisedRoundPlanner):
        raise InvalidInputError(f"paired execution needs a pipeline of planner {PAIRED_REFERENCE!r}, "
                                f"got {pipe.config.motion.planner!r}")
    if not isinstance(pipe.world, MujocoWorld):
        raise InvalidInputError(f"paired execution needs the MuJoCo executor, got {pipe.executor_name!r}")
    recorder = _FallbackRecorder(rp.linear)
    rp.linear = recorder
    pipe.world = PairedWorld(pipe.world, recorder)
    return pipe.world


def _sign_test(b: int, c: int) -> float:
    """Two-sided exact sign (McNemar) test of ``b`` against ``c`` discordant pairs: P(as unbalanced | p = 1/2)."""
    from math import comb

    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    return min(1.0, 2.0 * sum(comb(n, i) for i in range(k + 1)) / 2.0**n)


def paired_summary(pairs: list[RoundPair], seeds) -> dict:
    """The ``paired`` section of ``throughput.json`` (module docstring) of ``pairs``."""
    planners = (PAIRED_REFERENCE, PAIRED_BASELINE)
    counts = {}
    for p in planners:
        outs = [o for pr in pairs for o in pr.outcomes[p]]
        n_col = sum(len(pr.collisions[p]) for pr in pairs)
        n_car = sum(len(pr.carried[p]) for pr in pairs)
        counts[p] = dict(zip(PAIRED_KEYS, (len(outs), outs.count("picked"), outs.count("dropped"), outs.count("slipped"),
                                           n_col, n_col, n_car, _median(pr.exec_s[p] for pr in pairs)), strict=True))
    rows, only = [], dict.fromkeys(planners, 0)
    for pr in pairs:
        for j, k in enumerate(pr.arms):
            o = {p: pr.outcomes[p][j] for p in planners}
            rows.append({"seed": pr.seed, "round": pr.index, "arm": k, "object": pr.objects[j],
                         "same_plan": pr.same_plan, "outcome": o})
            picked = [p for p in planners if o[p] == "picked"]
            if len(picked) == 1:
                only[picked[0]] += 1
    b, c = only[PAIRED_REFERENCE], only[PAIRED_BASELINE]
    return {
        "reference": PAIRED_REFERENCE, "baseline": PAIRED_BASELINE, "seeds": list(seeds), "rounds": len(pairs),
        "same_plan_rounds": sum(pr.same_plan for pr in pairs), "planners": counts,
        "discordant": {f"picked_by_{PAIRED_REFERENCE}_only": b, f"picked_by_{PAIRED_BASELINE}_only": c,
                       "sign_test_p": round(_sign_test(b, c), 4)},
        "collisions": [{"seed": pr.seed, "round": pr.index, "planner": p, "bodies": [c.body1, c.body2], "t": round(c.time, 3)}
                       for pr in pairs for p in planners for c in pr.collisions[p]],
        "pairs": rows,
    }


def _median(xs) -> float | None:
    xs = list(xs)
    return round(float(statistics.median(xs)), 4) if xs else None


def run_planner(planner: str, cell: str, problem: str, seeds, policy: str = "kinematic", progress: bool = True,
                max_rounds: int = 40, overlap: bool = True, pairs: list | None = None) -> tuple[dict, list]:
    """One planner over the bins ``seeds``: the run's dict (:data:`RUN_KEYS`) and the plans of the first bin;
    ``overlap``: the next round's image taken early and its planning overlapped with execution
    (``execution.early_image``, ``execution.overlap``). With ``pairs`` (a list, ``planner`` the
    :data:`PAIRED_REFERENCE`), every grasp round is also executed with the baseline's plan of the same joint
    action from the same state (:class:`PairedWorld`) and its :class:`RoundPair` is appended to ``pairs``."""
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
    picks = rounds = objects = attempts = successes = dropped = collisions = carried = 0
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
        paired = None
        if pairs is not None:
            paired = pair_episode(pipe)
        rec = pipe.run()
        if paired is not None:
            pairs.extend(paired.pairs_of(seed, rec))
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
            carried += len(r.carried_contacts)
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
        "planner": planner, "cell": cell, "problem": problem, "policy": policy, "seeds": list(seeds), "objects": objects,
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
        "carried_contacts": carried,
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
                     timeline_rounds: int = 4, progress: bool = True, max_rounds: int = 40, overlap: bool = True,
                     paired: bool = False) -> dict:
    """Run the benchmark, write ``throughput.json`` and ``throughput.png`` into ``out_dir``; return the JSON dict.
    ``paired``: the reference planner's run also executes each of its grasp rounds with the baseline's plan
    (:func:`pair_episode`; its record is the unpaired run's) and the JSON has a ``paired`` section.

    Raises:
        InvalidInputError: no seeds, or no planner, or a planner named twice, or ``paired`` without both the
            reference and the baseline planner.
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
    if paired and not {PAIRED_REFERENCE, PAIRED_BASELINE} <= set(planners):
        raise InvalidInputError(f"--paired compares {PAIRED_REFERENCE!r} with {PAIRED_BASELINE!r}: --planners must "
                                f"name both, got {planners}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _warm_up(cell, problem, seeds[0])
    runs, plans = [], []
    pairs: list[RoundPair] = []
    for p in planners:
        r, first = run_planner(p, cell, problem, seeds, policy, progress, max_rounds, overlap,
                               pairs if paired and p == PAIRED_REFERENCE else None)
        runs.append(r)
        plans.append((p, first))
    data: dict = {"runs": runs}
    if paired:
        data["paired"] = paired_summary(pairs, seeds)
    (out / "throughput.json").write_text(json.dumps(data, indent=1))
    timeline(plans, out / "throughput.png", timeline_rounds)
    return data


def run(args) -> int:
    print_json(bench_throughput(args.cell, args.problem, args.seeds, args.out, args.planners, args.policy,
                                args.timeline_rounds, max_rounds=args.max_rounds, overlap=args.overlap,
                                paired=args.paired))
    return 0
