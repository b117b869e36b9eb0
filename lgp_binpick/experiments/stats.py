"""The statistics of an experiment's episode records: picking rates with bootstrap intervals over bins,
failed grasps by what the simulator saw, the four-arm round's success, cycle times.

Every function takes the episode records as :func:`~lgp_binpick.experiments.runner.run_episodes` returns
them (plain JSON data, :meth:`~lgp_binpick.loop.records.EpisodeRecord.to_dict` plus ``key``, ``bin``,
``trial``) and is deterministic: the bootstrap draws from a fixed seed.
"""

from __future__ import annotations

import numpy as np

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.loop.records import MOVED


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


def failed_picks(rounds: list[dict]) -> dict:
    """Failed grasps of executed ``rounds`` by what the simulator saw: ``not_lifted``, ``lost_after_lift``,
    ``unknown`` (records without the ``lifted`` field); and ``lost_in_phase``, the ``lost_after_lift`` ones
    by the phase in which the object left the fingers (``released``: it left them only when the gripper
    opened, and did not come to rest in the zone; records without ``lost_phase`` are not counted there).

    From records with the simulator's grasp diagnosis (``failure``, recorded since ``6b0a216``): ``not_lifted_as``, the ``not_lifted`` ones by
    :attr:`~lgp_binpick.sim.executor.ArmOutcome.failure` (closed on nothing, on several objects, on another
    object than the one aimed at, or slipped off the one aimed at); ``diagnosed``, the failed grasps with a
    diagnosis; of those, ``aimed_at_no_object`` (the grasp's approach ray met the floor or a wall first) and
    ``touched_before_closing`` (an open finger touched an object on the way down); ``put_back``, where any, the
    grasps of rounds the lift check put back (``PipelineConfig.execution.lift_check``), counted nowhere else."""
    from lgp_binpick.sim.executor import FAILURE_KINDS

    out = {"not_lifted": 0, "lost_after_lift": 0, "unknown": 0}
    phases: dict[str, int] = {}
    kinds = {k: 0 for k in FAILURE_KINDS if k != "lost_after_lift"}
    diagnosed = aimed_none = touched = put_back = 0
    for r in rounds:
        n = len(r["success"])
        lifted = r.get("lifted") or [None] * n
        lost = r.get("lost_phase") or [False] * n
        failure = r.get("failure") or [False] * n
        aims = r.get("aimed_at") or [False] * n
        touch = r.get("touched_open") or [()] * n
        for ok, up, ph, why, aim, tch in zip(r["success"], lifted, lost, failure, aims, touch, strict=True):
            if why == "put_back":  # lifted, then put back by the lift check (not lost)
                put_back += 1
            elif not ok:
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
    if put_back:
        out["put_back"] = put_back
    if diagnosed:
        out.update(not_lifted_as=kinds, diagnosed=diagnosed, aimed_at_no_object=aimed_none,
                   touched_before_closing=touched)
    return out


def end_counts(e: dict) -> tuple[int, int]:
    """Objects in the bin and outside bin and zones at the end of episode ``e`` (its last executed round's
    counts; all in the bin where none executed)."""
    ex = [r for r in e["rounds_detail"] if r["status"] in MOVED]
    return (int(ex[-1]["in_bin"]), int(ex[-1].get("elsewhere", 0))) if ex else (int(e["objects"]), 0)


def summarise_arm(episodes: list[dict], bins: int) -> dict:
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
    ends = [end_counts(e) for e in episodes]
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
        "failed_picks": failed_picks(rounds),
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


def baseline_key(key: str, ref: str, keys) -> str | None:
    """The arm of ``keys`` that arm ``key`` is compared with: ``ref`` with the same variants
    (``kinematic/stagger`` -> ``sequential/stagger``, like for like) if it ran, else plain ``ref``, else None."""
    variants = key.split("/")[1:]
    like = "/".join([ref, *variants])
    return like if like in keys else (ref if ref in keys else None)


def by_key(eps: list[dict]) -> dict[str, list[dict]]:
    """The episode records ``eps`` that ran (not those whose bin could not be set up) by their arm's key."""
    out: dict[str, list[dict]] = {}
    for e in eps:
        if "error" not in e:
            out.setdefault(e["key"], []).append(e)
    return out


def summarise_experiment(name: str, eps: list[dict], bins: int) -> dict[str, dict]:
    """results.json's ``policies`` of experiment ``name``: each arm's :func:`summarise_arm` (and
    :func:`four_arm_stats` for ``four-arm``), with its picking rate and throughput relative to the
    ``sequential`` arm (and, for ``excentred``, to ``split_space``) of the same variants
    (:func:`baseline_key`), each with a 95 % bootstrap interval paired by bin."""
    groups = by_key(eps)
    pol = {}
    for k, v in groups.items():
        pol[k] = summarise_arm(v, bins)
        if name == "four-arm":
            pol[k].update(four_arm_stats(v))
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
            s[f"picking_rate_vs_{ref}_ci95"] = list(bootstrap_rate_ci(groups[k], groups[r]))
            if pol[r]["picks_per_exec_min"]:
                s[f"throughput_vs_{ref}"] = s["picks_per_exec_min"] / pol[r]["picks_per_exec_min"] - 1.0
                s[f"throughput_vs_{ref}_ci95"] = list(bootstrap_rate_ci(groups[k], groups[r], per="exec_s"))
    return pol


def _totals(episodes: list[dict]) -> dict:
    """Picks, rounds, execution time and contacts summed over ``episodes``, with the two picking rates."""
    picked = sum(e["picked"] for e in episodes)
    rounds = sum(e["rounds"] for e in episodes)
    exec_s = sum(episode_exec_s(e) for e in episodes)
    carried = [e.get("carried_contacts") for e in episodes]
    return {
        "picked": picked, "objects": sum(e["objects"] for e in episodes), "rounds": rounds, "exec_s": exec_s,
        "picks_per_round": picked / rounds if rounds else float("nan"),
        "picks_per_exec_min": 60.0 * picked / exec_s if exec_s else float("nan"),
        "collisions": sum(e["collisions"] for e in episodes),
        # records from before the count (``EpisodeRecord.carried_contacts``) have none: None, not 0
        "carried_contacts": None if any(c is None for c in carried) else int(sum(carried)),
    }


def compare_runs(baseline: list[dict], other: list[dict], n: int = 2000, seed: int = 0) -> dict[str, dict]:
    """Two runs of the same experiment compared policy by policy, paired by bin: ``other`` against
    ``baseline`` (e.g. the ``round`` planner's run against the ``sampling`` planner's, or a setting against the
    default), each given as its ``episodes.json`` records.

    For every policy key of both runs: each run's totals (picks, rounds, execution time [s], picking rates,
    arm contacts, carried-object contacts), ``exec_rate_ratio`` (picks per minute of execution of ``other``
    over ``baseline``) and ``round_rate_gain`` (picks per round of ``other`` over ``baseline``, minus one),
    each with a 95 % bootstrap interval that resamples the same bins for both runs
    (:func:`bootstrap_rate_ci`), and ``same_fingerprints``, how many of the paired episodes made the same
    decisions in both (:meth:`~lgp_binpick.loop.records.EpisodeRecord.fingerprint`).

    Raises:
        InvalidInputError: the runs share no policy, or a policy's (bin, trial) episodes differ between them
            (the message names the missing ones).
    """
    a, b = by_key(baseline), by_key(other)
    shared = sorted(set(a) & set(b))
    if not shared:
        raise InvalidInputError(f"the two runs share no policy: baseline has {sorted(a)}, the other {sorted(b)}")
    out = {}
    for k in shared:
        ea = {(int(e["bin"]), int(e["trial"])): e for e in a[k]}
        eb = {(int(e["bin"]), int(e["trial"])): e for e in b[k]}
        if set(ea) != set(eb):
            raise InvalidInputError(
                f"policy {k!r}: the runs hold different episodes (bin, trial): only in the baseline "
                f"{sorted(set(ea) - set(eb))}, only in the other {sorted(set(eb) - set(ea))}")
        ta, tb = _totals(a[k]), _totals(b[k])
        gain_exec = tb["picks_per_exec_min"] / ta["picks_per_exec_min"] - 1.0
        lo, hi = bootstrap_rate_ci(b[k], a[k], n=n, seed=seed, per="exec_s")
        out[k] = {
            "bins": len({i for i, _ in ea}), "episodes": len(ea), "baseline": ta, "other": tb,
            "exec_rate_ratio": 1.0 + gain_exec, "exec_rate_ratio_ci95": [1.0 + lo, 1.0 + hi],
            "round_rate_gain": tb["picks_per_round"] / ta["picks_per_round"] - 1.0,
            "round_rate_gain_ci95": list(bootstrap_rate_ci(b[k], a[k], n=n, seed=seed)),
            "same_fingerprints": sum(ea[i].get("fingerprint") is not None
                                     and ea[i].get("fingerprint") == eb[i].get("fingerprint") for i in ea),
        }
    return out
