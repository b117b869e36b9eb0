"""Tutorial 06: a new task policy in a few lines, and a bin cleared with it.

The policy below prefers, for every robot, the grasps closest to its own base (short motions, arms kept
apart), among the reachability-filtered and jointly feasible joint actions. Registering it makes it
available everywhere by name (``lgp-binpick clear --policy nearest_base`` in a script that imports it).

Run:  python examples/06_custom_policy.py          (a bin of 10 objects, MuJoCo)
      python examples/06_custom_policy.py --test   (2 objects, fast)
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from lgp_binpick import (
    GeometryAware,
    PerceptionConfig,
    PipelineConfig,
    TaskConfig,
    TaskContext,
    clear_bin,
    load_sized_problem,
    register_policy,
)


@register_policy("nearest_base")
class NearestBase(GeometryAware):
    """Score of a joint action: minus the sum over robots of the grasp's distance to the robot's base [m]."""

    def scores(self, context: TaskContext, arms, idx: np.ndarray) -> np.ndarray:
        space = context.space
        total = np.zeros(len(idx))
        for j, arm in enumerate(arms):
            base = np.asarray(space.workcell.arm(arm).T_world_base.translation)[:2]
            d = np.array([np.linalg.norm(c.grasp.position[:2] - base) for c in space.candidates[arm]])
            total -= d[idx[:, j]]
        return total


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--test", action="store_true", help="fast mode: a bin of two objects")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    problem = load_sized_problem("centred", args.seed, n_objects=2 if args.test else None)
    record = clear_bin(problem, PipelineConfig(perception=PerceptionConfig(grasps="oracle"), task=TaskConfig(policy="nearest_base"), max_rounds=6 if args.test else 30), seed=args.seed)
    d = record.to_dict()
    print(json.dumps({k: d[k] for k in ("policy", "executor", "objects", "picked", "rounds", "grasp_attempts", "collisions",
                                        "stop_reason")}))
    return 0 if d["picked"] > 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
