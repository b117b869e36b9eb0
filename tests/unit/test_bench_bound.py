"""``bench bound``'s parts against analytic truths: a one-joint move's rest-to-rest time (bang-coast-bang) and
the best split of a bin into rounds, worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from lgp_binpick.commands.bench_bound import bench_bound, best_episode, move_times
from lgp_binpick.errors import InvalidInputError


@pytest.mark.parametrize("distance", [0.05, 1.2])
def test_a_one_joint_move_takes_the_bang_coast_bang_time(dual, distance):
    """One joint moving, the others still: TOPPRA's rest-to-rest time is the trapezoid's (or the triangle's)."""
    j = 3
    q0 = np.array(dual.arm(0).home, float)
    q1 = q0.copy()
    q1[j] += distance if q0[j] + distance < dual.upper[j] else -distance
    vmax, amax = dual.velocity_limit[j], dual.acceleration_limit[j]
    exact = distance / vmax + vmax / amax if distance > vmax**2 / amax else 2.0 * np.sqrt(distance / amax)
    (t,) = move_times(dual, 0, [q0, q1])
    assert abs(t / exact - 1.0) < 0.02
    assert move_times(dual, 0, [q0, q0]) == [0.0]


def test_the_best_split_of_a_bin_into_rounds():
    """Objects 1, 2, 3: one round of all three (7 s) or two rounds (1, 2 in 3 s; 3 in 2 s), 0.6 s settle each,
    the return home of the last round: the two rounds win (3.6 + 2.6 + 0.4 = 6.6 s for 3 picks), and picking
    only 1 and 2 is faster still per pick (3.6 + 0.5 s for 2 picks: 1756 per hour against 1636)."""
    best = {frozenset({1, 2}): (3.0, {"home_s": 0.5}, (0, 0), (0, 1)),
            frozenset({3}): (2.0, {"home_s": 0.4}, (0,), (2,)),
            frozenset({1, 2, 3}): (7.0, {"home_s": 0.3}, (0, 0, 5), (0, 1, 2))}
    clear = best_episode(best, 3, 0.6, clear=True)
    assert clear["picks"] == 3 and abs(clear["episode_bound_s"] - 6.6) < 1e-9
    assert [r["arms"] for r in clear["rounds"]] == [[0, 1], [2]]
    any_ = best_episode(best, 3, 0.6)
    assert any_["picks"] == 2 and abs(any_["episode_bound_s"] - 4.1) < 1e-9
    assert abs(any_["picks_per_hour_bound"] - round(2 / 4.1 * 3600, 1)) < 1e-9
    assert best_episode({}, 3, 0.6) is None


def test_bad_input_is_refused(tmp_path):
    with pytest.raises(InvalidInputError, match="--seeds"):
        bench_bound("panda_quad", "four_arm", [], tmp_path)
    with pytest.raises(InvalidInputError, match="--max-actions"):
        bench_bound("panda_quad", "four_arm", [0], tmp_path, max_actions=0)


def test_clearing_takes_as_many_grasp_clusters_as_the_bin_has_objects():
    """Detections are told apart by clusters (two may lie on one object): with 3 clusters on a 2-object bin,
    clearing it needs 2 of them, here the fastest single round (1 and 3 together, 2.5 s)."""
    best = {frozenset({1, 2}): (3.0, {"home_s": 0.5}, (0, 0), (0, 1)),
            frozenset({1, 3}): (2.5, {"home_s": 0.5}, (0, 0), (0, 2)),
            frozenset({2}): (2.0, {"home_s": 0.4}, (0,), (1,))}
    clear = best_episode(best, 2, 0.6, clear=True)
    assert clear["picks"] == 2 and abs(clear["episode_bound_s"] - 3.6) < 1e-9
