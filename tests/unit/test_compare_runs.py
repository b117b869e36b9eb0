"""Two runs compared by bin (experiments.stats.compare_runs, ``lgp-binpick compare``): the point estimates are
the ratios of the runs' sums, worked out by hand here, the intervals contain them, a run compared with itself
gives ratio 1 and gain 0 exactly, and runs of different episodes are refused."""

import json

import pytest

from lgp_binpick.cli import main
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.experiments.stats import compare_runs


def _ep(bin_, trial, picked, rounds, exec_s, fp, key="kinematic", carried=0):
    return {"key": key, "bin": bin_, "trial": trial, "picked": picked, "objects": 10, "rounds": rounds,
            "exec_s": exec_s, "collisions": 0, "carried_contacts": carried, "fingerprint": fp,
            "rounds_detail": []}


A = [_ep(0, 0, 10, 8, [3.0] * 8, "a0"), _ep(1, 0, 9, 7, [4.0] * 7, "a1"), _ep(2, 0, 10, 6, [3.5] * 6, "a2")]
B = [_ep(0, 0, 10, 8, [1.0] * 8, "a0", carried=2), _ep(1, 0, 10, 8, [1.5] * 8, "b1"),
     _ep(2, 0, 8, 5, [1.2] * 5, "b2", carried=1)]


def test_point_estimates_are_the_ratios_of_the_sums():
    r = compare_runs(A, B)["kinematic"]
    rate_a = 60 * 29 / (24 + 28 + 21)  # picks per minute of execution, summed over the bins
    rate_b = 60 * 28 / (8 + 12 + 6)
    assert r["exec_rate_ratio"] == pytest.approx(rate_b / rate_a)
    assert r["round_rate_gain"] == pytest.approx((28 / 21) / (29 / 21) - 1)
    lo, hi = r["exec_rate_ratio_ci95"]
    assert lo <= r["exec_rate_ratio"] <= hi
    lo, hi = r["round_rate_gain_ci95"]
    assert lo <= r["round_rate_gain"] <= hi
    assert r["bins"] == 3 and r["episodes"] == 3 and r["same_fingerprints"] == 1
    assert r["other"]["carried_contacts"] == 3 and r["baseline"]["carried_contacts"] == 0
    assert r["baseline"]["picked"] == 29 and r["other"]["rounds"] == 21


def test_a_run_against_itself():
    r = compare_runs(A, A)["kinematic"]
    assert r["exec_rate_ratio"] == 1.0 and r["exec_rate_ratio_ci95"] == [1.0, 1.0]
    assert r["round_rate_gain"] == 0.0 and r["round_rate_gain_ci95"] == [0.0, 0.0]
    assert r["same_fingerprints"] == 3


def test_different_episodes_are_refused():
    with pytest.raises(InvalidInputError, match=r"only in the baseline \[\(2, 0\)\]"):
        compare_runs(A, B[:2])
    with pytest.raises(InvalidInputError, match="share no policy"):
        compare_runs(A, [dict(e, key="quality") for e in B])


def test_command(tmp_path, capsys):
    for name, eps in (("a", A), ("b", B)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "episodes.json").write_text(json.dumps(eps))
        (tmp_path / name / "results.json").write_text(json.dumps({"meta": {"experiment": "centred"}}))
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "c.json")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["experiment"] == "centred" and set(out["policies"]) == {"kinematic"}
    assert json.loads((tmp_path / "c.json").read_text()) == out
    (tmp_path / "b" / "results.json").write_text(json.dumps({"meta": {"experiment": "excentred"}}))
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b")]) != 0
    assert "compare runs of one experiment" in capsys.readouterr().err
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "missing")]) != 0
    assert "no episodes.json there" in capsys.readouterr().err
