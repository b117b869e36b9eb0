"""The loop's records read back from their JSON whole: equal records, the same fingerprint."""

from __future__ import annotations

import dataclasses
import json

import pytest

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.loop.records import DECISION_FIELDS, FINAL_STATES, Collision, EpisodeRecord, RoundRecord


def _record() -> EpisodeRecord:
    """A record with every kind of field filled: nested tuples, None entries, contacts, int-keyed dicts."""
    r0 = RoundRecord(0, "executed", arms=(0, 1), objects=(3, None), success=(True, False), lifted=(True, True),
                     lost_phase=(None, "transfer"), aimed_at=(3, 4), closed_on=((3,), (4, 5)), touched_open=((), (5,)),
                     failure=(None, "closed_several"), openings=(0.061, 0.05), widths=(0.031, 0.02),
                     qualities=(0.9, 0.4), poses=((0.41, 0.02, 0.03, 1.2, 0.0), (0.5, -0.1, 0.03, -0.3, 0.4)),
                     picked=(3,), grasps=12, candidates=(4, 5), task_ms=12.5, motion_ms=40.25,
                     motion_stages_ms={"ik": 3.0, "waves": 2}, perception_ms=8.0, cycle_cpu_ms=50.0, exec_s=9.5,
                     collisions=(Collision(1.25, "a0/panda_hand", "bin_wall_x+"),),
                     carried_contacts=(Collision(2.5, "o3/knife", "o4/banana", "lift"),
                                       Collision(3.0, "world", "o3/knife", "transfer")),
                     attempts=(((0, 1), "success"),), in_bin=7, delays=(0, 5), looked=True, revised=(1,))
    r1 = RoundRecord(1, "no_grasp", in_bin=7)
    return EpisodeRecord("panda_dual", "centred", "kinematic", 2001, 9, "detector", "sampling", "mujoco",
                         [r0, r1], "no_grasp", 31.5, {4: "covered", 5: "missed"},
                         {i: s for i, s in zip(range(9), ("picked", *FINAL_STATES[1:], *["in_bin"] * 5), strict=True)},
                         {i: (0.1 * i, 0.0, 0.02) if i % 2 else None for i in range(9)})


def test_an_episode_record_reads_back_whole():
    rec = _record()
    text = rec.to_json()
    back = EpisodeRecord.from_json(text)
    assert back == rec and back.fingerprint() == rec.fingerprint()
    assert back.rounds_detail[0].collisions[0] == Collision(1.25, "a0/panda_hand", "bin_wall_x+")
    assert back.rounds_detail[0].carried_contacts[1] == Collision(3.0, "world", "o3/knife", "transfer")
    assert back.carried_contacts == 2 and back.to_dict()["carried_contacts"] == 2 and back.collisions == 1
    assert isinstance(back.rounds_detail[0].closed_on[1], tuple) and back.final_positions[1] == (0.1, 0.0, 0.02)
    assert back.to_dict() == rec.to_dict() and EpisodeRecord.from_json(back.to_json()) == rec


def test_a_round_record_reads_back_whole():
    r = _record().rounds_detail[0]
    assert RoundRecord.from_json(r.to_json()) == r


def test_the_fingerprint_covers_decisions_not_timings():
    rec = _record()
    slow = dataclasses.replace(rec, wall_s=99.0, rounds_detail=[dataclasses.replace(rec.rounds_detail[0], task_ms=1e4),
                                                                rec.rounds_detail[1]])
    assert slow.fingerprint() == rec.fingerprint()
    for name in DECISION_FIELDS[2:]:  # every decision field of round 0 changes it
        other = ("changed",)
        changed = dataclasses.replace(rec, rounds_detail=[dataclasses.replace(rec.rounds_detail[0], **{name: other}),
                                                          rec.rounds_detail[1]])
        assert changed.fingerprint() != rec.fingerprint(), name


def test_text_that_is_not_a_record_is_refused_by_name():
    with pytest.raises(InvalidInputError, match="format"):
        EpisodeRecord.from_json(json.dumps(_record().to_dict()))  # the summary, not the record
    data = json.loads(_record().to_json())
    data["colour"] = "red"
    with pytest.raises(InvalidInputError, match=r"unknown fields \['colour'\]"):
        EpisodeRecord.from_json(json.dumps(data))
    with pytest.raises(InvalidInputError, match="not a RoundRecord"):
        RoundRecord.from_json(json.dumps({"index": 0, "status": "executed", "speed": 1}))


def test_carried_contacts_are_counted_apart_and_leave_the_fingerprint():
    """A carried object's contacts are not the arms' collisions; the same episode with or without them has one
    fingerprint (they come from the same simulation), while an arm's contact changes it."""
    rec = _record()
    r0 = rec.rounds_detail[0]
    none = dataclasses.replace(rec, rounds_detail=[dataclasses.replace(r0, carried_contacts=()), rec.rounds_detail[1]])
    assert none.carried_contacts == 0 and rec.carried_contacts == 2 and none.collisions == rec.collisions == 1
    assert none.fingerprint() == rec.fingerprint()
    more = dataclasses.replace(rec, rounds_detail=[dataclasses.replace(r0, collisions=r0.collisions + r0.carried_contacts[:1]),
                                                   rec.rounds_detail[1]])
    assert more.fingerprint() != rec.fingerprint()
