"""``lgp-binpick bench bound``: the picks per hour no motion can beat in a bin, from its best joint actions.

For each bin (``--seeds``; the loop's first round: the detector's grasps of the first depth image, the
kinematic policy's action space with the presets of ``--policy``, ``kinematic/stagger`` by default) it
enumerates the joint actions of all the cell's arms on distinct objects (candidates in the action space's
order, at most ``--max-actions`` of them) and keeps those the task level finds a schedule for
(:meth:`~lgp_binpick.task.actions.ActionSpace.schedule`: simultaneous, or two waves). For each it computes,
from the arms' states (:meth:`~lgp_binpick.task.actions.ActionSpace.arm_states`), each straight move's
rest-to-rest time-optimal time at the full joint limits (TOPPRA, as ``bench throughput``'s ``bound_s``):

* ``wave_bound_s``: the first wave's slowest arm through approach, descend, close, lift and transfer, then
  the second wave's slowest arm through its whole pick (the second wave sets out when the first has
  transferred, as the schedule has it, but nothing else is shared); a simultaneous action: the slowest arm's
  pick. The last wave parks (no retreat), as the round planner's rounds do;
* ``step_bound_s``: the round as its steps run (every step as long as its slowest arm's move or its hold);
* ``episode_bound_s``: over the rounds of an episode, each action's ``wave_bound_s`` plus the executor's
  settle (``ExecutorConfig.settle_time``), and the last round's parked arms' return home (TOPPRA, the slowest
  arm); every round starts from home (the arms' states);
* ``picks_per_hour_bound``: the picks over ``episode_bound_s`` of the best split of the bin's reachable
  objects into such rounds (``rounds``; every grasp succeeding, no planning time, the later rounds' grasps
  those of the first image): no motion through these grasps picks faster; ``clear``: the same with every
  reachable object picked, as the loop clears the bin.

It also runs the loop's first round with the round planner (MuJoCo, the early image and the overlap as in
``bench throughput``) and reports its plan (``round_s``, ``delays``), its execution (``exec_s``) and its
critical path: perception, task and motion [ms], the linear plan and the NLP inside the motion [ms]. Writes
``DIR/bound.json`` ``{"bins": [...], "summary": {...}}`` (and each bin, as it is done, a line of
``DIR/bins.jsonl``); the summary's ``picks_per_hour_bound`` is over all
bins (objects over the summed ``episode_bound_s``).
"""

from __future__ import annotations

import itertools
import json
import statistics
import sys
from pathlib import Path

from lgp_binpick.commands.common import print_json


def register(subparsers) -> None:
    p = subparsers.add_parser("bound", help="picks per hour no motion can beat, from each bin's best joint actions",
                              description=__doc__.splitlines()[0])
    p.add_argument("--cell", default="panda_quad", help="cell (default: %(default)s)")
    p.add_argument("--problem", default="four_arm", help="problem (default: %(default)s)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4], help="bin seeds (default: 0 1 2 3 4)")
    p.add_argument("--policy", default="kinematic/stagger",
                   help="task policy with its presets (default: %(default)s)")
    p.add_argument("--max-actions", type=int, default=400,
                   help="joint actions of all arms enumerated per bin, at most (default: %(default)s)")
    p.add_argument("--no-round", dest="run_round", action="store_false",
                   help="do not run the first round with the round planner")
    p.add_argument("--out", required=True, metavar="DIR", help="folder of bound.json")
    p.set_defaults(func=run)


def move_times(workcell, arm: int, states) -> list[float]:
    """Rest-to-rest time-optimal time [s] at the full limits (TOPPRA) of each straight move between
    consecutive ``states`` (7,) [rad] of ``arm`` (0 where the arm does not move)."""
    from lgp_binpick.commands.bench_throughput import rest_to_rest

    out = []
    for a, b in zip(states, states[1:], strict=False):
        r = rest_to_rest(workcell, arm, a, b)
        if r is None:
            out.append(0.0)
            continue
        if not r.success:
            raise RuntimeError(f"TOPPRA failed on a straight move of arm {arm}: {r.status}")
        out.append(float(r.duration))
    return out


def action_bounds(workcell, space, choice, delays, close_hold: float, open_hold: float) -> dict:
    """``wave_bound_s``, ``step_bound_s`` and the parked arms' ``home_s`` [s] of one joint action (module
    docstring); the arms of the last wave end at their drop configurations."""
    from lgp_binpick.types import PICK_PHASES

    last = max(delays)
    per_arm = []
    for c, d in zip(choice, delays, strict=True):
        S = space.arm_states(c)
        t = move_times(workcell, c.arm, S)  # one per phase of PICK_PHASES; grasp and place do not move
        if d == last:
            t[PICK_PHASES.index("retreat")] = 0.0  # parked
        t[PICK_PHASES.index("grasp")] = close_hold
        t[PICK_PHASES.index("place")] = open_hold
        per_arm.append(t)
    n_first = PICK_PHASES.index("transfer") + 1  # approach ... transfer: what the second wave waits for
    if last == 0:
        wave = max(sum(t) for t in per_arm)
    else:
        first = max(sum(t[:n_first]) for t, d in zip(per_arm, delays, strict=True) if d == 0)
        second = max(sum(t) for t, d in zip(per_arm, delays, strict=True) if d == last)
        wave = first + second
    steps = 0.0
    for s in range(len(PICK_PHASES) + last):
        steps += max([t[s - d] for t, d in zip(per_arm, delays, strict=True) if 0 <= s - d < len(PICK_PHASES)] + [0.0])
    home = max([move_times(workcell, c.arm, [space.arm_states(c)[5], space.arm_states(c)[7]])[0]
                for c, d in zip(choice, delays, strict=True) if d == last])
    return {"wave_bound_s": round(wave, 4), "step_bound_s": round(steps, 4), "home_s": round(home, 4)}


def best_episode(best: dict, n_objects: int, settle: float, clear: bool = False) -> dict | None:
    """The fastest way through the bin by these actions: over every set of objects the actions reach (with
    ``clear``, only sets of as many as the bin has, or all the actions reach if fewer) and every split of it into rounds (each round one action on exactly its
    objects, ``best``: objects -> (wave bound, bounds, delays, arms)), the most picks per hour with ``settle``
    [s] after each round and the slowest return home of the last round's parked arms; the picks at most
    ``n_objects``."""
    keys = sorted({o for key in best for o in key})

    def splits(items):  # set partitions of ``items``
        if not items:
            yield []
            return
        first, rest = items[0], items[1:]
        for part in splits(rest):
            for i in range(len(part)):
                yield part[:i] + [part[i] | {first}] + part[i + 1:]
            yield part + [frozenset({first})]

    out = None
    # objects are told apart by their candidates' object keys, which for detections are clusters of grasps
    # (two may lie on one object): the picks are at most ``n_objects``, and clearing takes that many keys
    for m in range(min(len(keys), n_objects) if clear else 1, (min(len(keys), n_objects) if clear else len(keys)) + 1):
        for subset in itertools.combinations(keys, m):
            for part in splits(list(subset)):
                part = [frozenset(p) for p in part]
                if not all(p in best for p in part):
                    continue
                rounds = sorted((best[p] for p in part), key=lambda v: -len(v[3]))
                # the round with the quickest return home last (any order of the rounds is possible)
                last = min(range(len(rounds)), key=lambda i: rounds[i][1]["home_s"])
                t = sum(v[0] + settle for v in rounds) + rounds[last][1]["home_s"]
                picks = min(m, n_objects)
                rate = picks / t * 3600
                if out is None or rate > out["picks_per_hour_bound"] + 1e-9:
                    out = {"picks_per_hour_bound": round(rate, 1), "episode_bound_s": round(t, 4), "picks": picks,
                           "rounds": [{"arms": list(v[3]), "delays": list(v[2]), **v[1]} for v in rounds]}
    return out


def _config(policy: str, planner: str):
    from lgp_binpick.experiments.presets import resolve_config, split_policy
    from lgp_binpick.loop.config import (
        ExecutionConfig,
        MotionConfig,
        PerceptionConfig,
        PipelineConfig,
        TaskConfig,
    )

    base, presets = split_policy(policy)
    cfg = PipelineConfig(perception=PerceptionConfig(grasps="detector"), task=TaskConfig(policy=base),
                         motion=MotionConfig(planner=planner),
                         execution=ExecutionConfig(executor="mujoco", early_image=True, overlap=True))
    return resolve_config(presets, base=cfg)


def bin_bound(cell: str, problem: str, seed: int, policy: str = "kinematic/stagger", max_actions: int = 400,
              run_round: bool = True) -> dict:
    """The bound of one bin and, with ``run_round``, its first round with the round planner (module docstring)."""
    from lgp_binpick.commands.clear import episode_seed
    from lgp_binpick.loop.pipeline import Pipeline
    from lgp_binpick.motion.round_optimizer import RoundOptimizerConfig
    from lgp_binpick.problem_catalog import load_sized_problem
    from lgp_binpick.sim.executor import ExecutorConfig
    from lgp_binpick.task.actions import ActionSpace

    cfg = _config(policy, "round")
    prob = load_sized_problem(problem, seed, cell, None, None)
    # the action space does not depend on the planner: the linear one builds no NLP programs
    pipe = Pipeline(prob, _config(policy, "linear"), episode_seed(seed, 0))
    grasps = pipe.propose()
    space = ActionSpace.build(pipe.workcell, pipe.checker, grasps, cfg.task.action_space, pipe.cache,
                              arm_checker=pipe.arm_checker)
    n = pipe.workcell.n_arms
    opt = RoundOptimizerConfig()
    settle = ExecutorConfig().settle_time
    # every joint action of k arms on k distinct objects (at most max_actions per k), the task level's schedule
    best: dict[frozenset, tuple] = {}  # objects of an action -> (wave bound, bounds, delays, arms)
    tried: dict[int, int] = {}
    feasible: dict[int, int] = {}
    for k in range(n, 0, -1):
        tried[k] = feasible[k] = 0
        for arms in itertools.combinations(range(n), k):
            for combo in itertools.product(*[space.candidates[a] for a in arms]):
                if len({c.object_key for c in combo}) < k or tried[k] >= max_actions:
                    continue
                tried[k] += 1
                delays = space.schedule(list(combo))
                if delays is None:
                    continue
                feasible[k] += 1
                b = action_bounds(pipe.workcell, space, combo, delays, opt.close_hold, opt.open_hold)
                key = frozenset(c.object_key for c in combo)
                if key not in best or b["wave_bound_s"] < best[key][0]:
                    best[key] = (b["wave_bound_s"], b, tuple(int(d) for d in delays), arms)
    out = {"seed": seed, "objects": len(prob.objects), "grasps": len(grasps), "candidates": list(space.sizes),
           "actions_tried": tried, "actions_feasible": feasible, "settle_s": settle}
    all_arms = [v for key, v in best.items() if len(key) == n]
    if all_arms:
        w, b, delays, _ = min(all_arms, key=lambda v: v[0])
        out["all_arms"] = {"delays": list(delays), **b,
                           "wave_bound_s_median": round(statistics.median(v[0] for v in all_arms), 4)}
    episode = best_episode(best, len(prob.objects), settle)
    if episode is not None:
        out.update(episode)
        out["clear"] = best_episode(best, len(prob.objects), settle, clear=True)
    if run_round:
        pipe2 = Pipeline(load_sized_problem(problem, seed, cell, None, None), cfg, episode_seed(seed, 0))
        r = pipe2.step(0)
        plan = pipe2.plans[-1] if pipe2.plans else None
        m = r.motion_stages_ms
        out["first_round"] = {
            "arms": list(r.arms), "picked": int(sum(r.success)), "delays": list(plan.delays) if plan else [],
            "round_s": round(plan.duration, 4) if plan else None, "exec_s": round(r.exec_s, 4),
            "optimised": m.get("round_optimised"), "perception_ms": round(r.perception_ms, 1),
            "task_ms": round(r.task_ms, 1), "motion_ms": round(r.motion_ms, 1),
            "nlp_ms": round(m.get("round_nlp", 0.0), 1), "nlp_build_ms": round(m.get("round_build", 0.0), 1),
            "check_ms": round(m.get("round_check", 0.0), 1),
            "linear_ms": round(sum(m.get(k, 0.0) for k in ("ik", "check", "sample", "retime")), 1),
            "critical_ms": round(r.critical_ms, 1)}
    return out


def bench_bound(cell: str, problem: str, seeds, out_dir, policy: str = "kinematic/stagger", max_actions: int = 400,
                run_round: bool = True, progress: bool = True) -> dict:
    """Run the bound over ``seeds``, write ``bound.json`` into ``out_dir``; return the JSON dict.

    Raises:
        InvalidInputError: no seeds, or ``max_actions`` < 1.
    """
    from lgp_binpick.errors import InvalidInputError

    seeds = [int(s) for s in seeds]
    if not seeds:
        raise InvalidInputError("--seeds must name at least one bin seed")
    if max_actions < 1:
        raise InvalidInputError(f"--max-actions must be >= 1, got {max_actions}")
    bins = []
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for s in seeds:
        b = bin_bound(cell, problem, s, policy, max_actions, run_round)
        bins.append(b)
        with (out / "bins.jsonl").open("a") as f:  # each bin as it is done (a long run)
            f.write(json.dumps(b) + "\n")
        if progress:
                print(f"seed {s}: feasible {b['actions_feasible']} of {b['actions_tried']} (by arm count), bound "
                  f"{b.get('picks_per_hour_bound')} picks/h", file=sys.stderr)
    bounded = [b for b in bins if "episode_bound_s" in b]
    summary = {"cell": cell, "problem": problem, "policy": policy, "seeds": seeds,
               "bins_with_an_all_arm_action": sum(1 for b in bins if "all_arms" in b)}
    if bounded:
        summary["picks_per_hour_bound"] = round(sum(b["picks"] for b in bounded)
                                                / sum(b["episode_bound_s"] for b in bounded) * 3600, 1)
        for k in ("episode_bound_s", "picks_per_hour_bound"):
            summary[f"{k}_median"] = round(statistics.median(b[k] for b in bounded), 4)
        # every object the actions reach picked (the loop clears the bin)
        summary["clear_picks_per_hour_bound"] = round(sum(b["clear"]["picks"] for b in bounded)
                                                      / sum(b["clear"]["episode_bound_s"] for b in bounded) * 3600, 1)
        alls = [b["all_arms"] for b in bins if "all_arms" in b]
        for k in ("wave_bound_s", "step_bound_s"):
            if alls:
                summary[f"all_arms_{k}_median"] = round(statistics.median(a[k] for a in alls), 4)
    firsts = [b["first_round"] for b in bins if "first_round" in b]
    for k in ("round_s", "exec_s", "perception_ms", "task_ms", "motion_ms", "linear_ms", "nlp_ms", "check_ms",
              "critical_ms"):
        xs = [f[k] for f in firsts if f.get(k) is not None]
        if xs:
            summary[f"first_round_{k}_median"] = round(statistics.median(xs), 4)
    data = {"bins": bins, "summary": summary}
    (out / "bound.json").write_text(json.dumps(data, indent=1))
    return data


def run(args) -> int:
    print_json(bench_bound(args.cell, args.problem, args.seeds, args.out, args.policy, args.max_actions,
                           args.run_round))
    return 0
