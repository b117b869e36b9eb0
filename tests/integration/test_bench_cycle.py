"""``lgp-binpick bench cycle``: it times the experiment's own rounds, with its reference check beside them."""

from __future__ import annotations

import argparse
import json

import pytest

from lgp_binpick.cli import main
from lgp_binpick.experiments.registry import policy_arm
from lgp_binpick.experiments.runner import episode_spec, run_episode


def _run(capsys, *argv):
    rc = main(list(argv))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_bench_cycle_times_the_experiments_rounds(capsys):
    rc, out, err = _run(capsys, "bench", "cycle", "--bins", "1", "--policies", "kinematic,kinematic/stagger",
                        "--grasps", "oracle", "--executor", "kinematic", "--reference-samples", "50")
    assert rc == 0 and "bin 1/1" in err
    r = json.loads(out)
    assert (r["problem"], r["bins"], r["trials"], r["baseline_policy"]) == ("four_arm", 1, 1, "kinematic")
    ref = r["reference"]
    assert ref["timings"] == 4 and 0 < ref["us_per_check_min"] <= ref["us_per_check"] <= ref["us_per_check_max"]
    for pol, s in r["policies"].items():
        # the same round as the four-arm experiment's episode of bin 0 (seed 0), whose cycle it times
        arm = policy_arm(pol, "four_arm", max_rounds=1)
        e = run_episode(episode_spec(arm, 0, 0, argparse.Namespace(grasps="oracle", executor="kinematic", planner="sampling")))
        assert (s["rounds"], s["picked"], s["grasp_attempts"]) == (1, e["picked"], e["grasp_attempts"])
        assert s["grasp_attempts"] >= 1 and s["executed_share"] == 1.0
        c = s["cycle_ms_median"]
        assert c >= s["task_ms_median"] > 0 and c >= s["motion_ms_median"] > 0
        # the cycle in reference checks: its ms over a reference time from within the measured range
        assert c * 1e3 / ref["us_per_check_max"] - 1e-6 <= s["cycle_in_reference_checks"] <= c * 1e3 / ref["us_per_check_min"] + 1e-6
    s0, s1 = r["policies"]["kinematic"], r["policies"]["kinematic/stagger"]
    assert s0["cycle_ratio"] == 1.0 and s1["cycle_ratio"] == pytest.approx(s1["cycle_ms_median"] / s0["cycle_ms_median"])


def test_bench_cycle_bad_input_names_what_is_valid(capsys):
    rc, _, err = _run(capsys, "bench", "cycle", "--policies", "fastest")
    assert rc == 2 and "unknown policy 'fastest'" in err and "kinematic" in err
    rc, _, err = _run(capsys, "bench", "cycle", "--policies", "kinematic/turbo")
    assert rc == 2 and "turbo" in err and "stagger" in err
    rc, _, err = _run(capsys, "bench", "cycle", "--bins", "0")
    assert rc == 2 and "--bins" in err
    rc, _, err = _run(capsys, "bench", "cycle", "--policies", "kinematic,kinematic")
    assert rc == 2 and "each once" in err
