"""``lgp-binpick experiment NAME``: the paper's experiments, episodes in parallel worker processes or on Ray.

Experiments (IMAPIP, Sec. V):

* ``centred``: split space, kinematic feasibility and sequential on centred bins (Fig. 2 left: mean
  successful picks over grasp rounds with 95 % confidence bands).
* ``excentred``: split space and kinematic feasibility on excentred bins (Fig. 2 centre-left).
* ``policies``: grasp rounds to clear the bins for every geometry-aware variant, ours included.
* ``four-arm``: one round on the four-arm problem: success rate and task / motion cycle times (Table I).
* ``robot-usage``: share of rounds with one and with two robots, split space and kinematic feasibility,
  centred and excentred (Table II).

Bins are problem seeds ``0 .. B-1``; trials vary the policy's random choices on one bin. Each writes
``DIR/results.json``, ``DIR/episodes.json``, ``DIR/fingerprints.txt`` (one line per episode, for ``diff``), PNG plots
and ``DIR/table.md`` (our numbers next to the paper's).
``--policies P1,P2`` runs other policies on an experiment's problem (your own, registered ones included);
the picking rate's gain over ``sequential`` comes with a 95 % bootstrap interval over bins, paired with the
sequential run of the same bins; ``--from-episodes DIR`` writes the outputs again from an earlier run.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lgp_binpick.commands.common import add_torch_arguments
from lgp_binpick.errors import InvalidInputError, UnknownNameError
from lgp_binpick.loop.config import EXECUTORS, GRASP_SOURCES, PLANNERS
from lgp_binpick.loop.records import MOVED
from lgp_binpick.seeds import episode_seed

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Arm:
    """One arm of an experiment: a policy on a problem (``key`` names it in results.json).

    ``params`` are passed to the problem factory, ``action_space`` overrides fields of
    :class:`~lgp_binpick.task.ActionSpaceConfig` (e.g. ``configuration_variants``), ``pipeline`` those of
    :class:`~lgp_binpick.loop.config.PipelineConfig` (e.g. ``tilt_grasps``)."""

    key: str
    policy: str
    problem: str
    max_rounds: int = 40
    params: tuple[tuple[str, float | str], ...] = ()
    action_space: tuple[tuple[str, float | int | bool], ...] = ()
    pipeline: tuple[tuple[str, float | int | bool], ...] = ()


#: variants a policy name may carry after it, ``quality/stagger/tilt``: the fields of
#: :class:`~lgp_binpick.task.ActionSpaceConfig` (``action_space``) or of
#: :class:`~lgp_binpick.loop.config.PipelineConfig` (``pipeline``) each sets
VARIANTS: dict[str, tuple[tuple[str, str, object], ...]] = {
    "stagger": (("action_space", "stagger", True),),
    "tilt": (("pipeline", "perception.tilt_grasps", True),),
    # with /tilt: the surface's plane fitted to a strip along the object (15 mm each way along it, 3 mm
    # across), not to the 8 mm disk, so that a handle rolled onto its edge is approached along its face's normal
    "strip": (("pipeline", "perception.tilt_window", (0.015, 0.003)),),
    "carry": (("pipeline", "motion.carry_capsule", (0.22, 0.025)),),
    "seen": (("pipeline", "motion.carry_from_image", True),),
    # a capsule that collides where the transfer starts shrunk until it does not
    "fit": (("pipeline", "motion.fit_carried", True),),
    "width": (("pipeline", "perception.width_from_image", True),),
    "touch": (("pipeline", "task.touching_same_wave", True),),
    # a second image before the second wave of a staggered round; moved grasps re-detected, the rest re-planned
    "look": (("pipeline", "perception.second_look.enabled", True),),
    # which object a detection is on read from the depth image's segments, not from 4 cm clusters
    "segment": (("pipeline", "perception.segment_objects", True),),
    # principal-axis grasps on the depth image's regions in rounds where the detector's give nothing to execute
    "segfall": (("pipeline", "perception.segment_fallback", True),),
    # two arms only on grasps with the floor seen between them (not the two ends of one object)
    "apart": (("pipeline", "task.floor_between", True),),
    # no grasp whose fingers would close through a bin wall (a finger that came down beyond it)
    "close": (("action_space", "check_closing", True),),
    # half the quality for detections whose finger pads would not come down on seen floor
    "floor": (("pipeline", "perception.off_floor_quality", 0.5),),
    # fingers opened 2 cm or 1 cm wider than the object (not 3 cm) where the image shows a neighbour or wall
    "narrow": (("pipeline", "perception.narrow_openings", (0.02, 0.01)),),
    # in a round with nothing to grasp, an object lying along a bin wall pushed off it by one end
    "push": (("pipeline", "task.wall_push", True),),
    # no grasp within 2 cm of one that failed in the round before (the default since it was measured:
    # /avoid names it explicitly, /noavoid turns it off, as the README's earlier tables ran)
    "avoid": (("pipeline", "task.failed_radius", 0.02),),
    "noavoid": (("pipeline", "task.failed_radius", 0.0),),
    # the lift and the transfer timed at a quarter of the joint limits (not half): a pinched object swings
    # about the closing axis under the hand's acceleration
    "gentle": (("pipeline", "motion.carry_speed", 0.25),),
    # grasps far from their object's seen centre of mass ranked down: quality / (1 + (lever / 5 cm)^2)
    "balance": (("pipeline", "perception.balance_length", 0.05),),
    # the OMPL queries search at the round's own 0.05 rad (their paths re-checked at the planner's 0.02 rad)
    "coarse": (("pipeline", "motion.sampling_resolution", 0.05),),
    # the arms kept 1 mm off the bin and tray walls in the planning checks (not touching allowed)
    "wallmargin": (("pipeline", "motion.wall_margin", 0.001),),
    # more of the policy's ranked actions go to the planner before the sequential fallback
    "retry": (("pipeline", "task.max_actions", 8), ("pipeline", "task.max_attempts", 8)),
}


def variant_fields(name: str) -> tuple[str, tuple, tuple]:
    """``policy/variant/...`` (:data:`VARIANTS`) as (policy, action-space fields, pipeline fields), the
    fields as ``(name, value)`` pairs.

    Raises:
        UnknownNameError: a variant that is not in :data:`VARIANTS` (lists the valid ones).
    """
    base, *variants = name.split("/")
    fields: dict[str, list] = {"action_space": [], "pipeline": []}
    for v in variants:
        if v not in VARIANTS:
            raise UnknownNameError("policy variant", v, VARIANTS)
        for where, field_name, value in VARIANTS[v]:
            fields[where].append((field_name, value))
    return base, tuple(fields["action_space"]), tuple(fields["pipeline"])


def variant_arm(name: str, problem: str, max_rounds: int = 40, params: tuple = (), key: str | None = None) -> Arm:
    """The arm ``policy/variant/...`` (:func:`variant_fields`) on ``problem``, keyed ``key`` (default ``name``).

    Raises:
        UnknownNameError: a variant that is not in :data:`VARIANTS` (lists the valid ones).
    """
    base, action_space, pipeline = variant_fields(name)
    return Arm(name if key is None else key, base, problem, max_rounds=max_rounds, params=params,
               action_space=action_space, pipeline=pipeline)


EXPERIMENTS: dict[str, tuple[Arm, ...]] = {
    "centred": (Arm("split_space", "split_space", "centred"), Arm("kinematic", "kinematic", "centred"),
                Arm("sequential", "sequential", "centred")),
    "excentred": (Arm("split_space", "split_space", "excentred"), Arm("kinematic", "kinematic", "excentred")),
    "policies": tuple(Arm(p, p, "centred") for p in ("kinematic", "distance", "quality", "weighted", "clearance", "kinematic_search",
                                                   "joint_quality")),
    # simultaneous only (the paper's setting), then with staggered joint actions allowed (ours)
    "four-arm": (*(variant_arm(n, "four_arm", max_rounds=1) for n in (
                     "kinematic", "kinematic_search", "kinematic/stagger", "kinematic_search/stagger")),
                 variant_arm("kinematic_search/stagger", "four_arm", max_rounds=1, params=(("layout", "centre"),),
                             key="kinematic_search/stagger/centre"),
                 *(variant_arm(n, "four_arm", max_rounds=1) for n in (
                     "quality/stagger", "quality/stagger/tilt", "quality/stagger/tilt/carry/seen/look/fit"))),
    "robot-usage": (Arm("centred/split_space", "split_space", "centred"), Arm("centred/kinematic", "kinematic", "centred"),
                    Arm("excentred/split_space", "split_space", "excentred"), Arm("excentred/kinematic", "kinematic", "excentred")),
}

#: the problem (and round limit) each experiment runs ``--policies`` on
POLICY_PROBLEMS: dict[str, tuple[str, int]] = {"centred": ("centred", 40), "excentred": ("excentred", 40),
                                              "policies": ("centred", 40), "four-arm": ("four_arm", 1)}


def experiment_arms(name: str, policies: Sequence[str] | None = None) -> tuple[Arm, ...]:
    """The arms of experiment ``name``: its own, or those named in ``policies``: an arm of the experiment by
    its key (``kinematic_search/stagger/centre``), or any registered policy on the experiment's problem,
    optionally with :data:`VARIANTS` after it (:func:`variant_arm`; e.g. ``kinematic/stagger``: joint
    actions may run in two waves). The sequential baseline is not added: name it to get the ``vs
    sequential`` column."""
    if name not in EXPERIMENTS:
        raise UnknownNameError("experiment", name, EXPERIMENTS)
    if not policies:
        return EXPERIMENTS[name]
    if name not in POLICY_PROBLEMS:
        raise InvalidInputError(f"--policies applies to the experiments {', '.join(POLICY_PROBLEMS)}, not {name!r} "
                                f"(its arms are fixed pairs of policy and placement)")
    from lgp_binpick.task import policy_names

    own = {a.key: a for a in EXPERIMENTS[name]}
    if len(set(policies)) != len(policies):
        raise InvalidInputError(f"--policies names a policy twice: {list(policies)}")
    problem, max_rounds = POLICY_PROBLEMS[name]
    out = []
    for pol in policies:
        if pol in own:
            out.append(own[pol])
            continue
        if pol.split("/")[0] not in policy_names():
            raise UnknownNameError("policy or arm", pol, sorted(set(policy_names()) | set(own)))
        out.append(variant_arm(pol, problem, max_rounds=max_rounds))
    return tuple(out)


#: the paper's numbers (IMAPIP, Sec. V and Tables I-II)
PAPER = {
    "centred": "two arms (split space or kinematic feasibility) pick about 28 % faster than sequential; kinematic slightly better than split space",
    "excentred": "kinematic feasibility about 31 % better than split space",
    "policies": {"kinematic": 86, "distance": 88, "quality": 88},
    "four-arm": {"success_rate": 0.895, "task_ms": 546.9, "motion_ms": 59.1, "cycle_ms": 605.0},
    "robot-usage": {"centred/split_space": (34.4, 65.6), "centred/kinematic": (37.0, 63.0),
                    "excentred/split_space": (59.4, 40.6), "excentred/kinematic": (38.6, 61.4)},
}


# ------------------------------------------------------------------------------------------ episodes

#: per worker process: each cell's workcell and its planning checkers by (arm, wall) margin
_WORKCELLS: dict = {}


#: The journal of the episodes an experiment has finished, under its ``--out`` (``--resume`` reads it).
JOURNAL = "episodes.partial.jsonl"

#: one line per episode, ``key bin trial fingerprint`` (:meth:`~lgp_binpick.loop.records.EpisodeRecord.fingerprint`):
#: two runs of an experiment made the same episodes if ``diff`` finds no difference between their files
FINGERPRINTS = "fingerprints.txt"

#: the files an experiment writes under its ``--out`` (:func:`write_results`, :func:`plot`, the journal): a
#: fresh run refuses a folder that holds any of them, or clears them with ``--force``
OUTPUTS = ("results.json", "episodes.json", FINGERPRINTS, "table.md", "picks.png", "robot_usage.png",
           "cycle_ms.png", JOURNAL)


class ExperimentInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`experiment`: ``done`` of ``total`` episodes are in the journal (``--resume`` runs
    the rest); the worker processes have been stopped."""

    def __init__(self, done: int, total: int):
        self.done, self.total = done, total
        super().__init__(f"interrupted after {done} of {total} episodes; rerun with --resume")


def run_episode(spec: dict) -> dict:
    """One episode from a plain-data spec (runs in a worker process or a Ray task); returns its record."""
    from lgp_binpick.errors import ProblemError
    from lgp_binpick.loop.config import PipelineConfig
    from lgp_binpick.loop.pipeline import Pipeline
    from lgp_binpick.problem_sizes import load_sized_problem
    from lgp_binpick.workcell import Workcell

    try:
        problem = load_sized_problem(spec["problem"], spec["bin"], spec.get("cell"), spec.get("objects"), spec.get("n_objects"),
                                     **dict(spec.get("params", ())))
    except ProblemError as exc:  # a seed whose objects cannot be placed: recorded, left out of the statistics
        return {"key": spec["key"], "bin": spec["bin"], "trial": spec["trial"], "error": str(exc)}
    cfg = PipelineConfig(max_rounds=spec["max_rounds"]).with_overrides({
        "task.policy": spec["policy"], "perception.grasps": spec["grasps"], "motion.planner": spec["planner"],
        "execution.executor": spec["executor"],
        **{f"task.action_space.{k}": v for k, v in spec.get("action_space", ())}, **dict(spec.get("pipeline", ()))})
    name = problem.cell.name
    if name not in _WORKCELLS:
        _WORKCELLS[name] = (Workcell.load(problem.cell), {})
    w, checkers = _WORKCELLS[name]
    margins = (cfg.motion.arm_margin, cfg.motion.wall_margin)
    if margins not in checkers:
        from lgp_binpick.motion.checkers import planning_checker

        checkers[margins] = planning_checker(w, *margins)
    chk = checkers[margins]
    rec = Pipeline(problem, cfg, episode_seed(spec["bin"], spec["trial"]), workcell=w, checker=chk).run()
    d = rec.to_dict()
    d.update(key=spec["key"], bin=spec["bin"], trial=spec["trial"], n_arms=w.n_arms)
    return d


def episode_spec(arm: Arm, bin_seed: int, trial: int, args: argparse.Namespace | None = None) -> dict:
    """The plain-data spec of one episode of ``arm`` (:func:`run_episode`), with the options of ``args``
    (``--tilt-grasps``, ``--cell``, ``--objects``, ``--n-objects``, ``--grasps``, ``--planner``,
    ``--executor``, ``--max-rounds``; each absent one at its default)."""
    return {"key": arm.key, "policy": arm.policy, "problem": arm.problem, "bin": bin_seed, "trial": trial,
            "params": list(arm.params), "action_space": list(arm.action_space),
            "pipeline": list(arm.pipeline) + ([("perception.tilt_grasps", True)] if getattr(args, "tilt_grasps", False) else [])
            + _torch_fields(args),
            "cell": getattr(args, "cell", None), "objects": getattr(args, "objects", None),
            "n_objects": getattr(args, "n_objects", None), "grasps": getattr(args, "grasps", "oracle"),
            "planner": getattr(args, "planner", "sampling"), "executor": getattr(args, "executor", "auto"),
            "max_rounds": arm.max_rounds if getattr(args, "max_rounds", None) is None else args.max_rounds}


def _torch_fields(args: argparse.Namespace | None) -> list[tuple[str, object]]:
    """The detector's ``threads`` and ``dtype`` of ``args`` as pipeline fields (dotted paths), each only where not the
    default (1, fp32): the specs, and with them the journals of runs at the defaults, stay as they were."""
    fields = [("perception.threads", getattr(args, "threads", 1)), ("perception.dtype", getattr(args, "dtype", "fp32"))]
    return [(k, v) for (k, v), default in zip(fields, (1, "fp32"), strict=True) if v != default]


def episode_specs(name: str, bins: int, trials: int, args: argparse.Namespace) -> list[dict]:
    return [episode_spec(arm, b, t, args) for arm in experiment_arms(name, getattr(args, "policies", None))
            for b in range(bins) for t in range(trials)]


def _spec_id(spec: dict) -> str:
    """A spec's identity in a journal (its plain data, keys sorted)."""
    return json.dumps(spec, sort_keys=True)


def read_journal(path: Path) -> dict[str, dict]:
    """The records of a journal that :func:`run_episodes` wrote, by spec identity. A line that does not
    parse (the last one, when a run was killed while writing it) is skipped with a warning."""
    done: dict[str, dict] = {}
    if not path.exists():
        return done
    for n, line in enumerate(path.read_text().splitlines(), 1):
        try:
            entry = json.loads(line)
            done[_spec_id(entry["spec"])] = entry["record"]
        except (json.JSONDecodeError, KeyError, TypeError):
            log.warning("%s:%d: not a journal entry, skipped (a run killed while writing it?)", path, n)
    return done


def run_episodes(specs: list[dict], workers: int = 1, ray: str | None = None, progress: bool = True,
                 journal: Path | None = None, done: dict[str, dict] | None = None) -> list[dict]:
    """Run episodes in ``workers`` processes (1: in this process), or as Ray tasks when ``ray`` is given
    (``local``: a local Ray instance; ``auto``: the running cluster, else a local instance; or an address).
    Records come back in the order of ``specs``, as JSON gives them back (tuples as lists, keys as strings).

    With ``journal`` (a JSON-lines file), every finished episode is appended to it at once as ``{"spec",
    "record"}``, and the specs it already holds are not run again but take its records: an interrupted
    experiment resumes where it stopped (``experiment ... --resume``). ``done``: the journal as
    :func:`read_journal` gives it, if the caller has read it already."""
    if done is None:
        done = read_journal(journal) if journal is not None else {}
    out: list[dict | None] = [done.get(_spec_id(s)) for s in specs]
    todo = [i for i, r in enumerate(out) if r is None]
    if journal is not None and len(todo) < len(specs):
        log.info("%s: %d of %d episodes already run", journal, len(specs) - len(todo), len(specs))
    torn = False
    if journal is not None and journal.exists() and journal.stat().st_size:
        with open(journal, "rb") as f:
            f.seek(-1, os.SEEK_END)
            torn = f.read(1) != b"\n"
    jf = None if journal is None else open(journal, "a")  # noqa: SIM115 - closed below
    if torn:
        jf.write("\n")  # after a torn last line (a killed run), the next entry starts a line of its own
    try:
        if todo:  # all in the journal: nothing to start (a Ray instance, a process pool) for
            _run_todo(specs, todo, out, workers, ray, progress, jf)
    finally:
        if jf is not None:
            jf.close()
    return out  # type: ignore[return-value]


def _run_todo(specs: list[dict], todo: list[int], out: list, workers: int, ray: str | None, progress: bool, jf) -> None:
    """Run ``specs[i]`` for ``i`` in ``todo`` into ``out[i]``, each record appended to the open journal
    ``jf`` (None: none) as it finishes. On Ctrl-C (or any error) a process pool's workers are stopped at
    once (:func:`_stop_pool`) and the exception goes on; the finished episodes are in the journal."""
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc="episodes", unit="ep", file=sys.stderr)

    def finished(i: int, rec: dict) -> None:
        line = json.dumps({"spec": specs[i], "record": rec})
        out[i] = json.loads(line)["record"]  # as episodes.json and a journal hold it (tuples as lists...)
        if jf is not None:
            jf.write(line + "\n")
            jf.flush()
        if bar is not None:
            bar.update(1)

    try:
        if ray is not None:
            _run_ray(specs, todo, workers, ray, finished)
        elif workers <= 1:
            for i in todo:
                finished(i, run_episode(specs[i]))
        else:
            from concurrent.futures import as_completed

            # the workers ignore Ctrl-C (a terminal sends it to every process of the group): the parent stops them
            ex = ProcessPoolExecutor(max_workers=workers, initializer=signal.signal,
                                     initargs=(signal.SIGINT, signal.SIG_IGN))
            try:
                futs = {ex.submit(run_episode, specs[i]): i for i in todo}
                for f in as_completed(futs):
                    finished(futs[f], f.result())
            except BaseException:
                _stop_pool(ex)
                raise
            ex.shutdown()
    finally:
        if bar is not None:
            bar.close()


def _run_ray(specs: list[dict], todo: list[int], workers: int, ray: str, finished) -> None:
    """Run ``specs[i]`` for ``i`` in ``todo`` as Ray tasks, ``finished(i, record)`` as each ends."""
    import ray as _ray

    started = False
    if not _ray.is_initialized():
        started = True
        if ray == "local":
            _ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False)
        elif ray == "auto":
            try:
                _ray.init(address="auto", log_to_driver=False)
            except ConnectionError:
                _ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False)
        else:
            _ray.init(address=ray, log_to_driver=False)
    task = _ray.remote(run_episode)
    refs = {task.remote(specs[i]): i for i in todo}
    pending = list(refs)
    while pending:
        ready, pending = _ray.wait(pending, num_returns=1)
        for r in ready:
            finished(refs[r], _ray.get(r))
    if started:
        _ray.shutdown()


def _stop_pool(ex: ProcessPoolExecutor) -> None:
    """Cancel the pool's queued episodes and end its worker processes now, without waiting for the running
    episodes to finish (an interrupted or failed run)."""
    procs = list((getattr(ex, "_processes", None) or {}).values())  # terminate_workers() from Python 3.14
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=10)


# ------------------------------------------------------------------------------------------ statistics


def picks_curve(episodes: list[dict], rounds: int) -> np.ndarray:
    """(episodes, rounds + 1) cumulative successful picks after each executed grasp round."""
    out = np.zeros((len(episodes), rounds + 1))
    for i, e in enumerate(episodes):
        c = np.cumsum([0] + [len(r["picked"]) for r in e["rounds_detail"] if r["status"] in MOVED])
        out[i, : min(len(c), rounds + 1)] = c[: rounds + 1]
        out[i, len(c):] = c[-1]
    return out


def episode_exec_s(e: dict) -> float:
    """Simulated execution time of an episode's rounds [s] (the record's per-round ``exec_s`` summed)."""
    return float(sum(e["exec_s"]))


def bootstrap_rate_ci(episodes: list[dict], baseline: list[dict] | None = None, n: int = 2000, seed: int = 0,
                      level: float = 0.95, per: str = "rounds") -> tuple[float, float]:
    """Percentile bootstrap interval of the picking rate of ``episodes``, or, with ``baseline``, of the
    relative gain ``rate / rate_baseline - 1``. The rate is picks per grasp round (``per="rounds"``, the
    paper's measure) or picks per second of execution (``per="exec_s"``, the throughput).

    Bins are the resampled unit (the trials of one bin share its objects, so they are not independent):
    each of ``n`` resamples draws as many bins as there are, with replacement, and takes every trial of
    each drawn bin; with a baseline both policies get the same bins (a paired comparison). Deterministic
    for a given ``seed``.
    """
    if per not in ("rounds", "exec_s"):
        raise InvalidInputError(f"per must be 'rounds' or 'exec_s', got {per!r}")
    denom = (lambda e: e["rounds"]) if per == "rounds" else episode_exec_s
    by_bin: dict[int, list[float]] = {}
    for e in episodes:
        v = by_bin.setdefault(int(e["bin"]), [0.0, 0.0, 0.0, 0.0])
        v[0] += e["picked"]
        v[1] += denom(e)
    for e in baseline or ():
        if int(e["bin"]) in by_bin:
            v = by_bin[int(e["bin"])]
            v[2] += e["picked"]
            v[3] += denom(e)
    a = np.array([by_bin[b] for b in sorted(by_bin)]).reshape(-1, 4)
    return bootstrap_ratio_ci(a if baseline is not None else a[:, :2], baseline is not None, n, seed, level)


def bootstrap_ratio_ci(per_bin: np.ndarray, paired: bool = False, n: int = 2000, seed: int = 0,
                       level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of a ratio of sums over bins, resampling bins with replacement.

    ``per_bin`` is (bins, 2): numerator and denominator of each bin (e.g. picks and rounds), the statistic
    ``sum(num) / sum(den)``; or, with ``paired``, (bins, 4), the statistic ``(sum(num) / sum(den)) /
    (sum(num_b) / sum(den_b)) - 1`` on the same resampled bins. Resamples with a zero denominator are
    dropped; (nan, nan) if none is left. Deterministic for a given ``seed``.
    """
    a = np.asarray(per_bin, float).reshape(len(per_bin), 4 if paired else 2)
    if not len(a):
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    idx = rng.integers(len(a), size=(n, len(a)))
    sums = a[idx].sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = sums[:, 0] / sums[:, 1]
        stat = rate / (sums[:, 2] / sums[:, 3]) - 1.0 if paired else rate
    stat = stat[np.isfinite(stat)]
    if not len(stat):
        return float("nan"), float("nan")
    lo, hi = np.quantile(stat, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def _failed_picks(rounds: list[dict]) -> dict:
    """Failed grasps of executed ``rounds`` by what the simulator saw: ``not_lifted``, ``lost_after_lift``,
    ``unknown`` (records without the ``lifted`` field); and ``lost_in_phase``, the ``lost_after_lift`` ones
    by the phase in which the object left the fingers (``released``: it left them only when the gripper
    opened, and did not come to rest in the zone; records without ``lost_phase`` are not counted there).

    From records with the simulator's grasp diagnosis (``failure``, recorded since ``6b0a216``): ``not_lifted_as``, the ``not_lifted`` ones by
    :attr:`~lgp_binpick.sim.executor.ArmOutcome.failure` (closed on nothing, on several objects, on another
    object than the one aimed at, or slipped off the one aimed at); ``diagnosed``, the failed grasps with a
    diagnosis; of those, ``aimed_at_no_object`` (the grasp's approach ray met the floor or a wall first) and
    ``touched_before_closing`` (an open finger touched an object on the way down)."""
    from lgp_binpick.sim.executor import FAILURE_KINDS

    out = {"not_lifted": 0, "lost_after_lift": 0, "unknown": 0}
    phases: dict[str, int] = {}
    kinds = {k: 0 for k in FAILURE_KINDS if k != "lost_after_lift"}
    diagnosed = aimed_none = touched = 0
    for r in rounds:
        n = len(r["success"])
        lifted = r.get("lifted") or [None] * n
        lost = r.get("lost_phase") or [False] * n
        failure = r.get("failure") or [False] * n
        aims = r.get("aimed_at") or [False] * n
        touch = r.get("touched_open") or [()] * n
        for ok, up, ph, why, aim, tch in zip(r["success"], lifted, lost, failure, aims, touch, strict=True):
            if not ok:
                out["unknown" if up is None else "lost_after_lift" if up else "not_lifted"] += 1
                if up and ph is not False:
                    key = "released" if ph is None else str(ph)
                    phases[key] = phases.get(key, 0) + 1
                if why is not False and why is not None:
                    diagnosed += 1
                    aimed_none += aim is None
                    touched += bool(tch)
                    if why in kinds:
                        kinds[why] += 1
    out["lost_in_phase"] = dict(sorted(phases.items()))
    if diagnosed:
        out.update(not_lifted_as=kinds, diagnosed=diagnosed, aimed_at_no_object=aimed_none,
                   touched_before_closing=touched)
    return out


def _end_counts(e: dict) -> tuple[int, int]:
    """Objects in the bin and outside bin and zones at the end of episode ``e`` (its last executed round's
    counts; all in the bin where none executed)."""
    ex = [r for r in e["rounds_detail"] if r["status"] in MOVED]
    return (int(ex[-1]["in_bin"]), int(ex[-1].get("elsewhere", 0))) if ex else (int(e["objects"]), 0)


def summarise(episodes: list[dict], bins: int) -> dict:
    """The results.json entry of one policy (``episodes``: all its bins and trials).

    ``rounds_to_clear`` is the mean over trials of the grasp rounds summed over the bins, each episode
    counted until it ended (bin empty, or no grasp left); ``bins_cleared`` is the share of bins whose every
    object was picked, ``bins_emptied`` the share that ended with nothing in the bin (objects knocked out
    included), ``bins_to_zones`` the share whose every object ended in a drop zone (nothing left in the bin,
    nothing knocked out), and ``in_zones`` counts the objects that ended in a drop zone (picked, or carried
    along with a picked one, which ``picked`` does not count).
    ``failed_picks`` splits the failed grasps into those that never lifted their object and those that
    lost it after the lift (in transit, or released beside the zone); ``knocked_out`` counts the objects that
    ended neither in the bin nor in a drop zone (the last executed round's count, as for ``in_zones`` and
    ``bins_emptied``, so that those in the bins, ``in_zones`` and ``knocked_out`` add up to ``objects``).
    ``picks_per_exec_min`` is the throughput: picks per minute of simulated execution (rounds differ in
    length: a staggered round takes longer than a simultaneous one).
    """
    rounds = [r for e in episodes for r in e["rounds_detail"] if r["status"] == "executed"]
    n_arms = [len(r["arms"]) for r in rounds]
    picked = sum(e["picked"] for e in episodes)
    attempts = sum(e["grasp_attempts"] for e in episodes)
    n_rounds = sum(e["rounds"] for e in episodes)
    exec_s = sum(episode_exec_s(e) for e in episodes)
    trials = sorted({e["trial"] for e in episodes})
    # rounds to clear all bins of one trial (the paper's "grasp rounds to pick 100 objects of 10 bins")
    per_trial = [sum(e["rounds"] for e in episodes if e["trial"] == t) for t in trials]
    cleared = [e["cleared"] for e in episodes]
    ends = [_end_counts(e) for e in episodes]
    cyc = [r["cycle_ms"] for e in episodes for r in e["rounds_detail"]]
    usage = {str(k): n_arms.count(k) / len(n_arms) for k in sorted(set(n_arms))} if n_arms else {}
    motion_stages: dict[str, list[float]] = {}
    for r in rounds:
        for k, v in r.get("motion_stages_ms", {}).items():
            if k != "waves":  # a count, not a time
                motion_stages.setdefault(k, []).append(v)
    all_rounds = [r for e in episodes for r in e["rounds_detail"]]
    return {
        "episodes": len(episodes),
        "objects": sum(e["objects"] for e in episodes),
        "picked": picked,
        "rounds": n_rounds,
        "rounds_to_clear": float(np.mean(per_trial)) if per_trial else float("nan"),
        "rounds_to_clear_per_bin": float(n_rounds / len(episodes)) if episodes else float("nan"),
        "bins_cleared": float(np.mean(cleared)) if cleared else float("nan"),
        "bins_emptied": float(np.mean([b == 0 for b, _ in ends])) if ends else float("nan"),
        "bins_to_zones": float(np.mean([b == 0 and x == 0 for b, x in ends])) if ends else float("nan"),
        "in_zones": sum(e["objects"] - b - x for e, (b, x) in zip(episodes, ends, strict=True)),
        "picks_per_round": picked / n_rounds if n_rounds else 0.0,
        "picks_per_round_ci95": list(bootstrap_rate_ci(episodes)),
        "exec_s": exec_s,
        "picks_per_exec_min": 60.0 * picked / exec_s if exec_s else 0.0,
        "picks_per_exec_min_ci95": [60.0 * v for v in bootstrap_rate_ci(episodes, per="exec_s")],
        "grasp_attempts": attempts,
        "success_rate": picked / attempts if attempts else 0.0,
        "robot_usage": usage,
        "collisions": sum(e["collisions"] for e in episodes),
        "failed_picks": _failed_picks(rounds),
        "push_rounds": sum(1 for e in episodes for r in e["rounds_detail"] if r["status"] == "pushed"),
        "knocked_out": sum(x for _, x in ends),
        "left_in_bin": {r: sum(1 for e in episodes for v in e.get("left_in_bin", {}).values() if v == r)
                        for r in ("no_top_grasp", "covered", "failed", "unreachable", "missed")},
        "fallback_share": float(np.mean([r["fell_back"] for r in rounds])) if rounds else 0.0,
        "cycle_ms_median": float(np.median(cyc)) if cyc else float("nan"),
        "cycle_ms_mean": float(np.mean(cyc)) if cyc else float("nan"),
        "cycle_cpu_ms_median": float(np.median([r.get("cycle_cpu_ms", np.nan) for r in all_rounds])) if all_rounds else float("nan"),
        "task_ms_mean": float(np.mean([r["task_ms"] for r in all_rounds])) if all_rounds else float("nan"),
        "task_ms_median": float(np.median([r["task_ms"] for r in all_rounds])) if all_rounds else float("nan"),
        "motion_ms_mean": float(np.mean([r["motion_ms"] for r in all_rounds])) if all_rounds else float("nan"),
        "motion_ms_median": float(np.median([r["motion_ms"] for r in all_rounds])) if all_rounds else float("nan"),
        "motion_stages_ms_mean": {k: float(np.mean(v)) for k, v in motion_stages.items()},
        "exec_s_mean": float(np.mean([r["exec_s"] for r in rounds])) if rounds else float("nan"),
    }


def four_arm_stats(episodes: list[dict]) -> dict:
    """One-round success of the four-arm experiment.

    * ``one_round_pick_share``: objects picked in the round / objects (4 per bin);
    * ``robot_success_rate``: successful grasps / grasps executed in the round (all rounds);
    * ``all_arms_share``: share of the rounds in which every arm of the cell acted (the paper's setting);
    * ``all_arms_success_rate``: successful grasps / grasps in those rounds (the paper's 89.5 %), with
      ``all_arms_success_ci95``, its 95 % bootstrap interval over bins (:func:`bootstrap_ratio_ci`);
    * ``staggered_share``: share of the all-arm rounds whose arms acted in two waves
      (:meth:`~lgp_binpick.task.ActionSpace.schedule`), the others acted simultaneously;
    * ``arm_usage``: share of the rounds with 0, 1, ... arms.
    """
    rows = []
    for e in episodes:
        r = e["rounds_detail"][0] if e["rounds_detail"] else None
        used = 0 if r is None else len(r["arms"])
        waves = 1.0 if r is None else float(r.get("motion_stages_ms", {}).get("waves", 1.0))
        rows.append((0 if r is None else len(r["picked"]), e["objects"], used, 0 if r is None else sum(r["success"]),
                     waves, int(e.get("n_arms", 4))))
    a = np.array(rows, float)
    full = a[:, 2] == a[:, 5]
    by_bin: dict[int, list[float]] = {}
    for e, row, f in zip(episodes, a, full, strict=True):
        v = by_bin.setdefault(int(e["bin"]), [0.0, 0.0])
        if f:
            v[0] += row[3]
            v[1] += row[2]
    return {
        "one_round_pick_share": float(a[:, 0].sum() / a[:, 1].sum()),
        "robot_success_rate": float(a[:, 3].sum() / max(a[:, 2].sum(), 1)),
        "all_arms_share": float(np.mean(full)),
        "all_arms_success_rate": float(a[full, 3].sum() / a[full, 2].sum()) if full.any() else float("nan"),
        "all_arms_success_ci95": list(bootstrap_ratio_ci(np.array([by_bin[b] for b in sorted(by_bin)]))),
        "staggered_share": float(np.mean(a[full, 4] > 1)) if full.any() else float("nan"),
        "arms_used_mean": float(a[:, 2].mean()),
        "arm_usage": {str(k): float(np.mean(a[:, 2] == k)) for k in range(int(a[:, 5].max()) + 1)},
    }


# ------------------------------------------------------------------------------------------ outputs


def plot(name: str, by_key: dict[str, list[dict]], out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    if name in ("centred", "excentred", "policies", "robot-usage"):
        fig, ax = plt.subplots(figsize=(5, 3.6))
        R = max((e["rounds"] for eps in by_key.values() for e in eps), default=1)
        for key, eps in by_key.items():
            c = picks_curve(eps, R)
            m = c.mean(0)
            h = 1.96 * c.std(0, ddof=1) / np.sqrt(len(c)) if len(c) > 1 else np.zeros_like(m)
            x = np.arange(R + 1)
            ax.plot(x, m, label=key)
            ax.fill_between(x, m - h, m + h, alpha=0.25)
        ax.set_xlabel("grasp round")
        ax.set_ylabel("successful picks (mean, 95% CI)")
        ax.set_title(f"{name}")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / "picks.png", dpi=120)
        plt.close(fig)
        files.append("picks.png")
    if name in ("robot-usage", "centred", "excentred", "policies"):
        fig, ax = plt.subplots(figsize=(5, 3.2))
        keys = list(by_key)
        one = [summarise(by_key[k], 1)["robot_usage"].get("1", 0.0) * 100 for k in keys]
        ax.bar(np.arange(len(keys)), one, label="one robot")
        ax.bar(np.arange(len(keys)), [100 - v for v in one], bottom=one, label="two or more robots")
        ax.set_xticks(np.arange(len(keys)), keys, rotation=20, fontsize=7)
        ax.set_ylabel("share of rounds [%]")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "robot_usage.png", dpi=120)
        plt.close(fig)
        files.append("robot_usage.png")
    if name == "four-arm":
        fig, ax = plt.subplots(figsize=(4.5, 3.2))
        for key, eps in by_key.items():
            cyc = [r["cycle_ms"] for e in eps for r in e["rounds_detail"]]
            ax.hist(cyc, bins=20, alpha=0.6, label=key)
        ax.axvline(605.0, color="r", ls="--", label="paper mean 605 ms")
        ax.set_xlabel("task + motion planning [ms]")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "cycle_ms.png", dpi=120)
        plt.close(fig)
        files.append("cycle_ms.png")
    return files


def _gain(s: dict, key: str, with_ci: bool) -> str:
    """``+12.3 % [+5, +20]``: the relative gain ``s[key]`` and its interval ``s[key + '_ci95']``; ``-`` if absent."""
    if key not in s:
        return "-"
    out = f"{s[key] * 100:+.1f} %"
    ci = s.get(f"{key}_ci95")
    if with_ci and ci and all(v == v for v in ci):
        out += f" [{ci[0] * 100:+.0f}, {ci[1] * 100:+.0f}]"
    return out


def _pct(v) -> str:
    return "-" if v is None or v != v else f"{v * 100:.0f} %"


def table(name: str, results: dict, meta: dict) -> str:
    pol = results["policies"]
    lines = [f"# experiment `{name}`", "",
             f"{meta['bins']} bins x {meta['trials']} trials, {meta['n_objects'] or 'default'} objects per bin, "
             f"grasps {meta['grasps']}, planner {meta['planner']}, executor {meta['executor']}.", ""]
    if name in ("centred", "excentred", "policies", "robot-usage"):
        ref = "split_space" if name == "excentred" and "sequential" not in pol else "sequential"
        lines += ["Grasp rounds are counted until the episode ends (bin empty, or no grasp left for "
                  "`max_idle_rounds` rounds); `picked` says how much of the bins that cleared.", "",
                  f"Brackets: 95 % bootstrap interval over bins (paired with the {ref} run).", "",
                  f"| policy | picked / objects | grasp rounds (per trial, all bins) | picks / round | vs {ref} | picks / min of execution | vs {ref} | success rate | 1 robot | 2 robots | collisions | cycle ms (median, wall) | paper |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for k, s in pol.items():
            u = s["robot_usage"]
            against = s.get(f"vs_{ref}_key", ref)  # the arm this one was compared with
            vs, vs_t = (_gain(s, f"{what}_vs_{ref}", k != against) for what in ("picking_rate", "throughput"))
            if against not in (ref, k):  # compared with a variant of the reference
                vs += f" (vs {against})"
            paper = ""
            if name == "policies" and k in PAPER["policies"]:
                paper = f"{PAPER['policies'][k]} rounds / 100 objects"
            if name == "robot-usage" and k in PAPER["robot-usage"]:
                paper = "1 robot {:.1f} %, 2 robots {:.1f} %".format(*PAPER["robot-usage"][k])
            if name in ("centred", "excentred") and k != "sequential":
                paper = PAPER[name] if k == "kinematic" else ""
            lines.append(f"| {k} | {s['picked']} / {s['objects']} | {s['rounds_to_clear']:.1f} | {s['picks_per_round']:.2f} | {vs} | "
                         f"{s.get('picks_per_exec_min', float('nan')):.2f} | {vs_t} | {s['success_rate'] * 100:.1f} % | "
                         f"{u.get('1', 0) * 100:.1f} % | {sum(v for kk, v in u.items() if kk != '1') * 100:.1f} % | {s['collisions']} | "
                         f"{s['cycle_ms_median']:.1f} | {paper} |")
        reasons = ("no_top_grasp", "covered", "failed", "unreachable", "missed")
        lines += ["", "Where the objects that were not picked went: failed grasps by what the simulator saw, objects "
                  "outside bin and zones, objects left in the bin by reason (`left_reasons`).", "",
                  "| policy | grasps | failed: not lifted | failed: lost after the lift | of those, left the fingers in | knocked out | "
                  + " | ".join(f"left: {r}" for r in reasons) + " | in a drop zone | bins picked clear | bins emptied | bins all in the zones |",
                  "|---" * (10 + len(reasons)) + "|"]
        for k, s in pol.items():
            f = s.get("failed_picks", {})
            where = ", ".join(f"{ph} {n}" for ph, n in f.get("lost_in_phase", {}).items()) or "-"
            lines.append(f"| {k} | {s.get('grasp_attempts', '-')} | {f.get('not_lifted', '-')} | {f.get('lost_after_lift', '-')} | "
                         f"{where} | {s.get('knocked_out', '-')} | " + " | ".join(str(s["left_in_bin"].get(r, "-")) for r in reasons)
                         + f" | {s.get('in_zones', '-')} | {_pct(s.get('bins_cleared'))} | {_pct(s.get('bins_emptied'))} | "
                         f"{_pct(s.get('bins_to_zones'))} |")
        diag = {k: s["failed_picks"] for k, s in pol.items() if "diagnosed" in s.get("failed_picks", {})}
        if diag:
            lines += ["", "The grasps that never lifted their object, by what lay between both fingers once the gripper "
                      "closed (`failed_picks.not_lifted_as`), and all failed grasps by their aim and descent.", "",
                      "| policy | not lifted | closed on nothing | on several objects | on another than aimed at | "
                      "slipped off the one aimed at | failed grasps aimed at no object | failed grasps whose open "
                      "fingers touched an object |", "|---" * 8 + "|"]
            for k, f in diag.items():
                a = f["not_lifted_as"]
                lines.append(f"| {k} | {f['not_lifted']} | {a['closed_empty']} | {a['closed_several']} | {a['closed_other']} | "
                             f"{a['slipped']} | {f['aimed_at_no_object']} / {f['diagnosed']} | {f['touched_before_closing']} / {f['diagnosed']} |")
    if name == "four-arm":
        p = PAPER["four-arm"]
        keys = list(pol)
        lines += ["| four arms, one round | " + " | ".join(keys) + " | paper |", "|---" * (len(keys) + 2) + "|"]
        pct = lambda v: "—" if v != v else f"{v * 100:.1f} %"  # noqa: E731  (nan: no such round)
        rows = [("rounds in which all four arms act", lambda s: pct(s["all_arms_share"]), "100 % (all)"),
                ("grasp success in those rounds (the paper's measure)", lambda s: pct(s["all_arms_success_rate"]), f"{p['success_rate'] * 100:.1f} %"),
                ("its 95 % interval (bootstrap over bins)", lambda s: " – ".join(pct(v) for v in s.get("all_arms_success_ci95", (np.nan, np.nan))), ""),
                ("of those rounds, staggered (two waves)", lambda s: pct(s["staggered_share"]), "0 % (simultaneous)"),
                ("share of the 4 objects picked in the round", lambda s: pct(s["one_round_pick_share"]), ""),
                ("grasp success of the arms used (all rounds)", lambda s: pct(s["robot_success_rate"]), ""),
                ("rounds using 2 / 3 / 4 arms", lambda s: " / ".join(f"{s['arm_usage'].get(str(k), 0) * 100:.0f}" for k in (2, 3, 4)) + " %", "0 / 0 / 100 %"),
                ("arms used (mean)", lambda s: f"{s['arms_used_mean']:.2f}", "4"),
                ("task planning [ms] mean / median", lambda s: f"{s['task_ms_mean']:.1f} / {s['task_ms_median']:.1f}", f"{p['task_ms']} (mean)"),
                ("motion planning [ms] mean / median", lambda s: f"{s['motion_ms_mean']:.1f} / {s['motion_ms_median']:.1f}", f"{p['motion_ms']} (mean)"),
                ("task + motion [ms] mean / median", lambda s: f"{s['cycle_ms_mean']:.1f} / {s['cycle_ms_median']:.1f}", f"{p['cycle_ms']} (mean)"),
                ("task + motion, CPU time [ms] median", lambda s: f"{s['cycle_cpu_ms_median']:.1f}", "")]
        for label, f, paper in rows:
            lines.append(f"| {label} | " + " | ".join(f(pol[k]) for k in keys) + f" | {paper} |")
    return "\n".join(lines) + "\n"


def experiment(name: str, bins: int, trials: int, out: Path, args: argparse.Namespace, workers: int = 1,
               ray: str | None = None, progress: bool = True) -> dict:
    """Run experiment ``name`` and write its outputs under ``out``; returns results.json's content.

    ``args.resume``: take the episodes ``out``'s journal holds and run the rest (an error if it holds none).
    Otherwise the run is fresh: a folder that holds an earlier run's outputs (:data:`OUTPUTS`) is refused,
    or, with ``args.force``, cleared of them first.

    Raises:
        InvalidInputError: ``bins``, ``trials`` or ``workers`` below 1, an episode setting out of range
            (:func:`check_episode_args`), ``out`` not a folder, or an ``out`` that does not suit the run.
        ExperimentInterrupted: Ctrl-C; the finished episodes are in the journal, the workers stopped.
    """
    for option, v in (("--bins", bins), ("--trials", trials), ("--workers", workers)):
        if v < 1:
            raise InvalidInputError(f"{option} must be an integer >= 1, got {v}")
    check_episode_args(args)
    specs = episode_specs(name, bins, trials, args)
    journal = prepare_out(out, bool(getattr(args, "resume", False)), bool(getattr(args, "force", False)))
    done = read_journal(journal)
    ids = {_spec_id(s) for s in specs}
    resumed = len(ids & set(done))
    t0 = time.perf_counter()
    try:
        eps = run_episodes(specs, workers, ray, progress, journal=journal, done=done)
    except KeyboardInterrupt as exc:
        raise ExperimentInterrupted(len(ids & set(read_journal(journal))), len(ids)) from exc
    wall = time.perf_counter() - t0
    meta = {"experiment": name, "bins": bins, "trials": trials, "n_objects": getattr(args, "n_objects", None),
            "grasps": getattr(args, "grasps", "oracle"), "planner": getattr(args, "planner", "sampling"),
            "tilt_grasps": bool(getattr(args, "tilt_grasps", False)),
            "threads": getattr(args, "threads", 1), "dtype": getattr(args, "dtype", "fp32"),
            "executor": sorted({e["executor"] for e in eps if "error" not in e}), "workers": workers, "ray": ray,
            "policies": [a.key for a in experiment_arms(name, getattr(args, "policies", None))],
            "wall_s": round(wall, 1), "resumed_episodes": resumed}
    return write_results(name, eps, meta, out)


def check_episode_args(args: argparse.Namespace) -> None:
    """Raise :class:`InvalidInputError` for episode options of ``args`` that no episode could run with
    (``--max-rounds`` or ``--n-objects`` below 1, ``--threads`` below 1, an unknown ``--dtype``), before any
    episode starts: in a worker the error would come only once the pool runs."""
    from lgp_binpick.perception import check_torch_settings

    for option, attr in (("--max-rounds", "max_rounds"), ("--n-objects", "n_objects")):
        v = getattr(args, attr, None)
        if v is not None and v < 1:
            raise InvalidInputError(f"{option} must be an integer >= 1, got {v}")
    check_torch_settings(getattr(args, "threads", 1), getattr(args, "dtype", "fp32"))


def prepare_out(out: Path, resume: bool, force: bool) -> Path:
    """Make ``out`` ready for a run and return its journal's path.

    With ``resume`` the journal must exist. Without it the run is fresh: the files of :data:`OUTPUTS` that
    ``out`` holds (an earlier run's results, plots or journal) are removed with ``force`` and refused
    without it, so that no earlier run's results end up beside the new ones. Other files are left alone.

    Raises:
        InvalidInputError: ``out`` is a file, cannot be made, holds no journal to resume, or holds an
            earlier run's outputs (without ``force``); ``resume`` and ``force`` both given.
    """
    if resume and force:
        raise InvalidInputError("--resume continues the journal in --out and --force clears it: give one of them")
    if out.exists() and not out.is_dir():
        raise InvalidInputError(f"--out {out} is a file, not a folder: name a folder (it is made if missing)")
    journal = out / JOURNAL
    if resume:
        if not journal.is_file():
            raise InvalidInputError(f"--resume: {out} holds no journal ({JOURNAL}) of an earlier run to resume; "
                                    "run without --resume to start afresh")
        return journal
    old = [f for f in OUTPUTS if (out / f).exists()]
    if old and not force:
        hint = ", --resume to run the rest of its episodes" if JOURNAL in old else ""
        raise InvalidInputError(f"--out {out} holds an earlier run's outputs ({', '.join(old)}): pass --force to "
                                f"clear them{hint}, or name another folder")
    for f in old:
        (out / f).unlink()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidInputError(f"--out {out}: cannot make the folder ({exc.strerror})") from exc
    return journal


def baseline_key(key: str, ref: str, keys) -> str | None:
    """The arm of ``keys`` that arm ``key`` is compared with: ``ref`` with the same variants
    (``kinematic/avoid`` -> ``sequential/avoid``, like for like) if it ran, else plain ``ref``, else None."""
    variants = key.split("/")[1:]
    like = "/".join([ref, *variants])
    return like if like in keys else (ref if ref in keys else None)




def fingerprints(eps: list[dict]) -> str:
    """The :data:`FINGERPRINTS` file of episode records ``eps`` (sorted; an episode that could not be set up
    shows ``error``)."""
    rows = sorted((str(e["key"]), int(e["bin"]), int(e["trial"]), e.get("fingerprint", "error")) for e in eps)
    return "".join(f"{k} {b} {t} {f}\n" for k, b, t, f in rows)


def write_results(name: str, eps: list[dict], meta: dict, out: Path) -> dict:
    """Summarise the episode records ``eps`` of experiment ``name`` and write results.json, episodes.json,
    the plots and table.md under ``out``; returns results.json's content."""
    by_key: dict[str, list[dict]] = {}
    errors = [e for e in eps if "error" in e]
    for e in eps:
        if "error" not in e:
            by_key.setdefault(e["key"], []).append(e)
    bins = int(meta["bins"])
    pol = {}
    for k, v in by_key.items():
        pol[k] = summarise(v, bins)
        if name == "four-arm":
            pol[k].update(four_arm_stats(v))
    meta = dict(meta, skipped_episodes=[(e["key"], e["bin"], e["trial"], e["error"]) for e in errors])
    for ref in ("sequential", "split_space"):  # the paper compares with sequential, and excentred with split space
        if not (ref == "sequential" or name == "excentred"):
            continue
        for k, s in pol.items():
            r = baseline_key(k, ref, pol)
            base = None if r is None else pol[r].get("picks_per_round")
            if not base:
                continue
            s[f"vs_{ref}_key"] = r
            s[f"picking_rate_vs_{ref}"] = s["picks_per_round"] / base - 1.0
            s[f"picking_rate_vs_{ref}_ci95"] = list(bootstrap_rate_ci(by_key[k], by_key[r]))
            if pol[r]["picks_per_exec_min"]:
                s[f"throughput_vs_{ref}"] = s["picks_per_exec_min"] / pol[r]["picks_per_exec_min"] - 1.0
                s[f"throughput_vs_{ref}_ci95"] = list(bootstrap_rate_ci(by_key[k], by_key[r], per="exec_s"))
    results = {"meta": meta, "policies": pol, "paper": PAPER.get(name, {})}
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "episodes.json").write_text(json.dumps(eps))
    (out / FINGERPRINTS).write_text(fingerprints(eps))
    results["meta"]["plots"] = plot(name, by_key, out)
    (out / "table.md").write_text(table(name, results, meta))
    (out / "results.json").write_text(json.dumps(results, indent=1))
    return results


def register(subparsers) -> None:
    p = subparsers.add_parser("experiment", help="run one of the paper's experiments", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", help=f"one of: {', '.join(EXPERIMENTS)}")
    p.add_argument("--bins", type=int, default=10, help="bins (problem seeds 0..B-1) (default: %(default)s)")
    p.add_argument("--trials", type=int, default=10, help="trials per bin (default: %(default)s)")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--cell", default=None, help="cell (default: each problem's own)")
    p.add_argument("--objects", default=None, metavar="DIR", help="folder of real object meshes (default: stand-ins)")
    p.add_argument("--n-objects", type=int, default=None, help="objects per bin (default: the problem's own)")
    p.add_argument("--grasps", choices=GRASP_SOURCES, default="oracle")
    p.add_argument("--planner", choices=PLANNERS, default="sampling")
    p.add_argument("--executor", choices=EXECUTORS, default="auto")
    p.add_argument("--max-rounds", type=int, default=None, help="round limit per bin (default: 40; 1 for four-arm)")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="worker processes (default: %(default)s)")
    p.add_argument("--ray", default=None, metavar="auto|local|ADDRESS", help="run the episodes on Ray instead (extra lgp-binpick[ray])")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--resume", action="store_true",
                   help=f"take the episodes that --out's {JOURNAL} already holds (an interrupted run of the same "
                        "code) and run the rest (wall_s then counts the rest only); without it a run starts afresh")
    p.add_argument("--force", action="store_true",
                   help=f"a fresh run into an --out that holds an earlier run's outputs ({', '.join(OUTPUTS)}) "
                        "removes them first (without it the run is refused)")
    p.add_argument("--tilt-grasps", action="store_true",
                   help="every arm: detector grasps on tilted flat surfaces approach along the surface normal")
    add_torch_arguments(p)
    p.add_argument("--policies", type=lambda v: [x for x in v.split(",") if x], default=None, metavar="P1,P2,...",
                   help="run these policies on the experiment's problem instead of its own arms (centred, excentred, "
                        "policies, four-arm; include sequential for the 'vs sequential' column)")
    p.add_argument("--from-episodes", type=Path, default=None, metavar="DIR",
                   help="re-summarise the episodes.json of an earlier run in DIR into --out, without running")
    p.set_defaults(func=run)


def resummarise(name: str, source: Path, out: Path) -> dict:
    """Write the outputs of experiment ``name`` again from the records of an earlier run in ``source``
    (its episodes.json and results.json), e.g. after the statistics gained a column; nothing is re-run."""
    try:
        eps = json.loads((source / "episodes.json").read_text())
        meta = json.loads((source / "results.json").read_text())["meta"]
    except FileNotFoundError as exc:
        raise InvalidInputError(f"--from-episodes {source}: no {Path(exc.filename).name} there (the folder of an "
                                f"earlier `lgp-binpick experiment ... --out DIR`)") from exc
    except (json.JSONDecodeError, KeyError) as exc:
        raise InvalidInputError(f"--from-episodes {source}: malformed episodes.json or results.json ({exc})") from exc
    if meta.get("experiment") != name:
        raise InvalidInputError(f"--from-episodes {source} holds experiment {meta.get('experiment')!r}, not {name!r}")
    for k in ("plots", "skipped_episodes"):
        meta.pop(k, None)
    return write_results(name, eps, meta, out)


def run(args: argparse.Namespace) -> int:
    if args.name not in EXPERIMENTS:
        raise UnknownNameError("experiment", args.name, EXPERIMENTS)
    if args.from_episodes is not None:
        res = resummarise(args.name, args.from_episodes, args.out)
        print((args.out / "table.md").read_text())
        print(json.dumps({"out": str(args.out), "from": str(args.from_episodes)}))
        return 0
    try:
        res = experiment(args.name, args.bins, args.trials, args.out, args, args.workers, args.ray, not args.no_progress)
    except ExperimentInterrupted as exc:
        print(f"lgp-binpick: {exc}", file=sys.stderr)
        return 130  # the shell's code for a run ended by SIGINT
    print((args.out / "table.md").read_text())
    print(json.dumps({"out": str(args.out), "wall_s": res["meta"]["wall_s"]}))
    return 0
