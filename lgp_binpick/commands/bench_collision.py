"""``lgp-binpick bench collision``: broadphase against pairwise exact collision checking, in one run.

Draws ``--samples`` configurations uniformly inside the joint limits (seeded), then, ``--repeats`` times,
times :meth:`~lgp_binpick.collision.CollisionChecker.is_valid` (Coal broadphase + exact narrow phase),
:meth:`~lgp_binpick.collision.CollisionChecker.is_valid_pairwise` (every active pair, exact) and the
capsule-prefiltered check over all samples, and the same check with Coal's dynamic AABB tree instead of
the checkers' :data:`~lgp_binpick.collision.BROADPHASE` (``us_per_check_aabb_tree``, the broadphase the
checkers used before; ``speedup_over_aabb_tree``). Times per state [µs] are medians over the repeats, as
wall-clock time (``us_per_check_*``) and as this process's CPU time (``cpu_us_per_check_*``, less
sensitive to other jobs on a shared machine; the 1-minute load average is recorded too); the agreement is
the fraction of samples on which a verdict equals the pairwise one.

JSON output (other tools read these keys)::

    {"cell": str, "dof": int, "samples": int, "us_per_check_broadphase": float,
     "us_per_check_pairwise": float, "speedup": float, "agreement": float, ...}

With ``--model-check`` it measures instead how far each collision approximation (the checker's geometry,
convex hulls, capsules, the optimiser's spheres) lies inside the exact STL meshes on ``--states`` random
states (:func:`lgp_binpick.motion.model_check.model_check`) and prints::

    {"cell": str, "worst_under_approximation_mm": float, "per_link_mm": {link: float},
     "per_model_per_link_mm": {model: {link: float}}, ...}

(``--visual`` adds ``visual_outside_collision_model_mm``: how far the visual meshes, the real surfaces, lie
outside the collision model, :func:`~lgp_binpick.motion.model_check.visual_check`; about 20 s.)
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

from lgp_binpick.commands.common import add_cell_argument, print_json


def register(subparsers) -> None:
    p = subparsers.add_parser("collision", help="broadphase vs pairwise exact collision checking [µs per state]")
    add_cell_argument(p, default="panda_dual")
    p.add_argument("--samples", type=int, default=2000, help="random configurations (default: 2000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random configurations")
    p.add_argument("--repeats", type=int, default=3, help="timing repeats; medians are reported (default: 3)")
    p.add_argument("--json", action="store_true", help="print JSON (the default output is JSON too)")
    p.add_argument("--model-check", action="store_true",
                   help="measure the approximations' under-approximation of the exact meshes per link [mm] instead")
    p.add_argument("--states", type=int, default=8, help="random states of the model check (default: 8)")
    p.add_argument("--spacing", type=float, default=0.002,
                   help="model check: largest grid cell on the mesh triangles [m] (default: 0.002)")
    p.add_argument("--visual", action="store_true", help="model check: also the visual meshes against the collision model")
    p.set_defaults(func=run)


def _time_per_state(fn, Q) -> tuple[float, float, list[bool]]:
    """Wall-clock and CPU time per state [µs] of ``fn`` over the states ``Q``, and its verdicts."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = [fn(q) for q in Q]
    return (time.perf_counter() - t0) / len(Q) * 1e6, (time.process_time() - c0) / len(Q) * 1e6, out


def bench_collision(cell: str = "panda_dual", samples: int = 2000, seed: int = 0, repeats: int = 3) -> dict:
    """Run the benchmark and return the JSON dict (see the module docstring)."""
    from lgp_binpick.collision import AABB_TREE, CollisionChecker
    from lgp_binpick.errors import InvalidInputError
    from lgp_binpick.workcell import Workcell

    if samples < 1 or repeats < 1:
        raise InvalidInputError(f"--samples and --repeats must be >= 1, got {samples} and {repeats}")
    workcell = Workcell.load(cell)
    checker = CollisionChecker(workcell)
    pre = CollisionChecker(workcell, capsule_prefilter=True)
    tree = CollisionChecker(workcell, broadphase=AABB_TREE)
    rng = np.random.default_rng(seed)
    Q = [workcell.random_configuration(rng) for _ in range(samples)]
    t_b, t_p, t_c, t_caps, c_b, c_p, c_c, t_t = [], [], [], [], [], [], [], []
    for r in range(repeats):
        print(f"bench collision {workcell.name}: repeat {r + 1}/{repeats}", file=sys.stderr)
        tb, cb, vb = _time_per_state(checker.is_valid, Q)
        tp, cp, vp = _time_per_state(checker.is_valid_pairwise, Q)
        pre.reset_counters()
        tc, cc, vc = _time_per_state(pre.is_valid, Q)
        tcap, _, _ = _time_per_state(pre.capsules_free, Q)
        tt, _, vt = _time_per_state(tree.is_valid, Q)
        t_t.append(tt)
        t_b.append(tb)
        t_p.append(tp)
        t_c.append(tc)
        t_caps.append(tcap)
        c_b.append(cb)
        c_p.append(cp)
        c_c.append(cc)
    vb, vp, vc = np.array(vb), np.array(vp), np.array(vc)
    us_b, us_p, us_c = statistics.median(t_b), statistics.median(t_p), statistics.median(t_c)
    return {
        "cell": workcell.name,
        "dof": workcell.nq,
        "samples": samples,
        "us_per_check_broadphase": round(us_b, 2),
        "us_per_check_pairwise": round(us_p, 2),
        "speedup": round(us_p / us_b, 2),
        "agreement": float(np.mean(vb == vp)),
        "collision_pairs": len(workcell.geom_model.collisionPairs),
        "valid_fraction": float(np.mean(vp)),
        "repeats": repeats,
        "seed": seed,
        "us_per_check_capsule_prefilter": round(us_c, 2),
        "us_per_capsule_test": round(statistics.median(t_caps), 2),
        "capsule_accept_fraction": pre.prefilter_accepts / samples,
        "agreement_capsule_prefilter": float(np.mean(vc == vp)),
        "speedup_capsule_prefilter_over_broadphase": round(us_b / us_c, 2),
        "cpu_us_per_check_broadphase": round(statistics.median(c_b), 2),
        "cpu_us_per_check_pairwise": round(statistics.median(c_p), 2),
        "cpu_us_per_check_capsule_prefilter": round(statistics.median(c_c), 2),
        "cpu_speedup": round(statistics.median(c_p) / statistics.median(c_b), 2),
        "load_average_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
        "us_per_check_aabb_tree": round(statistics.median(t_t), 2),
        "speedup_over_aabb_tree": round(statistics.median(t_t) / us_b, 2),
        "agreement_aabb_tree": float(np.mean(np.array(vt) == vp)),
        "us_per_check_broadphase_repeats": [round(x, 2) for x in t_b],
        "us_per_check_pairwise_repeats": [round(x, 2) for x in t_p],
    }


def bench_model_check(cell: str = "panda_dual", states: int = 8, spacing: float = 0.002, seed: int = 0,
                      visual: bool = False) -> dict:
    """The ``--model-check`` JSON (see the module docstring)."""
    from lgp_binpick.motion.model_check import ModelCheckConfig, model_check, visual_check
    from lgp_binpick.workcell import Workcell

    cfg = ModelCheckConfig(states=states, spacing=spacing, seed=seed)
    workcell = Workcell.load(cell)
    t0 = time.perf_counter()
    out = model_check(workcell, cfg).to_json()
    if visual:
        out["visual_outside_collision_model_mm"] = {
            link: {k: round(1e3 * v, 2) for k, v in d.items()} for link, d in visual_check(workcell).items()}
    out["wall_time_s"] = round(time.perf_counter() - t0, 2)
    return out


def run(args: argparse.Namespace) -> int:
    if args.model_check:
        print_json(bench_model_check(args.cell, args.states, args.spacing, args.seed, args.visual))
        return 0
    print_json(bench_collision(args.cell, args.samples, args.seed, args.repeats))
    return 0
