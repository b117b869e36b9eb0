"""The joint-to-joint skeleton: structure, names and bad input (no grasp anywhere)."""

from __future__ import annotations

import numpy as np
import pytest

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.skeleton import ConstraintKind, Skeleton, joint_to_joint


def test_one_phase_without_via_points_pins_both_ends_of_every_moving_arm():
    q0, q1 = np.zeros(14), np.full(14, 0.1)
    sk = joint_to_joint("panda_dual", q0, q1)
    assert sk.action is None and sk.arms == (0, 1) and sk.phase_names == ("move",)
    assert [(c.name, c.where, c.kind) for c in sk.constraints] == [
        ("round0/a0/start", "start", ConstraintKind.JOINT_STATE), ("round0/a0/goal", "end", ConstraintKind.JOINT_STATE),
        ("round0/a1/start", "start", ConstraintKind.JOINT_STATE), ("round0/a1/goal", "end", ConstraintKind.JOINT_STATE)]
    np.testing.assert_array_equal(sk.constraint("round0/a1/goal").target, q1[7:])
    # sub() keeps it motion-only
    assert sk.sub(["move"]).arms == (0, 1)


def test_via_points_end_phases_and_name_their_arms():
    q = np.zeros(14)
    sk = joint_to_joint("panda_dual", q, q, (1, 0), tcp_waypoints=[{1: (0.4, 0.2, 0.3)}, {0: (0.4, -0.2, 0.3), 1: (0.5, 0.2, 0.3)}],
                        round_index=3)
    assert sk.arms == (1, 0) and sk.phase_names == ("move0", "move1", "move2")
    via = [(c.name, c.phase) for c in sk.constraints if c.kind == ConstraintKind.TCP_POSITION]
    assert via == [("round3/a1/via0", "move0"), ("round3/a1/via1", "move1"), ("round3/a0/via1", "move1")]
    assert all(c.phase == "move2" for c in sk.constraints if c.name.endswith("/goal"))
    one = joint_to_joint("panda_single", np.zeros(7), np.zeros(7), tcp_waypoints=[(0.4, 0.0, 0.3)])
    assert one.constraint("round0/a0/via0").target.tolist() == [0.4, 0.0, 0.3]


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(q_start=np.zeros(13)), "q_start must be 14 finite numbers"),
        (dict(q_goal=np.full(14, np.nan)), "q_goal must be 14 finite numbers"),
        (dict(arms=(0, 0)), "distinct indices"),
        (dict(arms=(2,), q_start=np.zeros(7), q_goal=np.zeros(7)), "distinct indices of the 2 arms"),
        (dict(tcp_waypoints=[(0.4, 0.0, 0.3)]), "must map arms to TCP positions"),
        (dict(arms=(0,), q_start=np.zeros(7), q_goal=np.zeros(7), tcp_waypoints=[{1: (0.4, 0.0, 0.3)}]),
         "names arm 1, which does not move"),
        (dict(tcp_waypoints=[{0: (0.4, 0.0)}]), "finite (3,) position"),
    ],
)
def test_bad_input_names_what_is_wrong(kwargs, words):
    args = dict(q_start=np.zeros(14), q_goal=np.zeros(14))
    args.update(kwargs)
    with pytest.raises(InvalidInputError, match=words.replace("(", r"\(").replace(")", r"\)")):
        joint_to_joint("panda_dual", **args)


def test_a_skeleton_has_an_action_or_motion_arms():
    with pytest.raises(InvalidInputError, match="either a joint action"):
        Skeleton(None, joint_to_joint("panda_single", np.zeros(7), np.zeros(7)).phases, ())
