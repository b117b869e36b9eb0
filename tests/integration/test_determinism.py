"""The seed, and nothing else, decides a record (issue 29).

The same short episode (MuJoCo executor, detector perception, two arms) runs in separate processes under
conditions that change the machine but not the seed: one or two torch threads, a collision checker slowed
down (every ``is_valid`` sleeps, so any decision taken on elapsed time would change), and a second CPU-heavy
process running beside it. Their record fingerprints (:meth:`~lgp_binpick.loop.records.EpisodeRecord.fingerprint`:
decisions and outcomes, no timings) must be identical.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

HAS_SIM = __import__("importlib").util.find_spec("mujoco") is not None

CHILD = textwrap.dedent(
    """
    import json, sys, time

    threads, slow = int(sys.argv[1]), float(sys.argv[2])
    import torch

    torch.set_num_threads(threads)
    from lgp_binpick.collision import CollisionChecker

    if slow > 0:  # the real checker, made slower: a decision taken on the clock would now come out otherwise
        real = CollisionChecker.is_valid

        def is_valid(self, *args, **kwargs):
            time.sleep(slow)
            return real(self, *args, **kwargs)

        CollisionChecker.is_valid = is_valid
    from lgp_binpick.commands.clear import episode_seed
    from lgp_binpick.loop.config import PipelineConfig
    from lgp_binpick.loop.pipeline import Pipeline
    from lgp_binpick.problem_sizes import load_sized_problem

    cfg = PipelineConfig(max_rounds=3).with_overrides({"task.policy": "kinematic", "perception.grasps": "detector",
                                                       "execution.executor": "mujoco"})
    rec = Pipeline(load_sized_problem("centred", 5, n_objects=5), cfg, seed=episode_seed(5, 0)).run()
    d = rec.to_dict()
    print(json.dumps({"fingerprint": d["fingerprint"], "rounds": len(d["rounds_detail"]), "picked": d["picked"],
                      "threads": torch.get_num_threads()}))
    """
)

BUSY = "import time\nt = time.time()\nwhile time.time() - t < 120: sum(i * i for i in range(10000))\n"


def _start(threads: int, slow: float) -> subprocess.Popen:
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    return subprocess.Popen([sys.executable, "-c", CHILD, str(threads), str(slow)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _result(p: subprocess.Popen) -> dict:
    out, err = p.communicate(timeout=300)
    assert p.returncode == 0, err[-3000:]
    return json.loads(out.strip().splitlines()[-1])


@pytest.mark.skipif(not HAS_SIM, reason="needs MuJoCo")
def test_the_same_seed_gives_the_same_fingerprint_on_one_or_two_threads_slowed_down_or_under_load():
    from lgp_binpick.perception.detector import shipped_checkpoint

    if not shipped_checkpoint().is_file():
        pytest.skip(f"no GR-ConvNet checkpoint at {shipped_checkpoint()}")
    busy = subprocess.Popen([sys.executable, "-c", BUSY])
    try:
        # all at once beside the busy process: each competes for the two cores with three others
        runs = [_start(1, 0.0), _start(2, 0.0), _start(2, 2e-4)]
        r1, r2, slowed = (_result(p) for p in runs)
    finally:
        busy.kill()
        busy.wait()
    assert r1["threads"] == 1 and r2["threads"] == 2  # the conditions were what they say
    assert r1["rounds"] >= 2 and r1["picked"] >= 1  # an episode that decided something
    assert r1["fingerprint"] == r2["fingerprint"] == slowed["fingerprint"], (r1, r2, slowed)
