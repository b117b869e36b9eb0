"""Tutorial 08: revise a round while it runs, a second look at the bin before the second wave.

Four arms over one bin act in two waves (``ActionSpaceConfig(stagger=True)``). The second wave's grasps
come from the image taken before the round, and the first wave's picks may have moved the objects under
them. With ``PipelineConfig(second_look=True)`` the executor stops before the segment in which the second
wave sets out, the pipeline takes a new depth image, replaces the second-wave grasps whose surface changed,
and re-plans the rest of the round (``Executor.execute(plan, revise=...)`` is the hook; ``Pipeline.
second_look`` builds the callback). The same bin is run without and with it, and the simulator's verdicts
are printed side by side.

Run:  python examples/08_second_look.py            (bin 27 of the four-arm experiment, MuJoCo)
      python examples/08_second_look.py --test     (the same: one round each)
"""

from __future__ import annotations

import argparse
import json

from lgp_binpick import (
    ActionSpaceConfig,
    ExecutionConfig,
    MotionConfig,
    PerceptionConfig,
    Pipeline,
    PipelineConfig,
    SecondLookConfig,
    TaskConfig,
    episode_seed,
    load_sized_problem,
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--test", action="store_true", help="accepted for the examples' test; the run is one round anyway")
    ap.add_argument("--bin", type=int, default=27, help="bin of the four-arm experiment (default: %(default)s)")
    args = ap.parse_args(argv)
    problem = load_sized_problem("four_arm", args.bin)
    out = {}
    for look in (False, True):
        cfg = PipelineConfig(perception=PerceptionConfig(grasps="detector", tilt_grasps=True, second_look=SecondLookConfig(enabled=look)), task=TaskConfig(policy="quality", action_space=ActionSpaceConfig(stagger=True)), motion=MotionConfig(carry_from_image=True), execution=ExecutionConfig(executor="mujoco"), max_rounds=1)
        pipe = Pipeline(problem, cfg, seed=episode_seed(args.bin, 0))
        r = pipe.run().rounds_detail[0]
        out["second look" if look else "first image only"] = {
            "arms": list(r.arms), "waves (delay per arm)": list(r.delays), "success": list(r.success),
            "looked again": r.looked, "grasps replaced (arms)": list(r.revised), "re-planning [ms]": round(r.revise_ms, 1)}
    for name, r in out.items():
        print(f"{name:>16}: {json.dumps(r)}")
    return 0 if out["second look"]["arms"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
