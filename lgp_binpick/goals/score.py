"""Scoring an executed goal against what the simulator measured.

Every number here comes from the object poses MuJoCo reports after the round has settled
(:attr:`~lgp_binpick.sim.executor.RoundResult.poses`), never from the plan:

* position error: distance in the table plane between the object's frame and its target [m];
* yaw error: angle about the world z axis between the object's x axis and the target's, wrapped to
  [-π, π] [rad] (no symmetry is assumed);
* tilt: angle between the object's z axis after the round and before it [rad] (upright: tilt within the
  goal's tolerance; an object that rolled over or stands on end is not upright).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def yaw_of(T: np.ndarray) -> float:
    """Yaw [rad] of a pose's x axis about the world z axis."""
    return math.atan2(float(T[1, 0]), float(T[0, 0]))


def wrap(angle: float) -> float:
    """An angle wrapped to [-π, π] [rad]."""
    return (float(angle) + math.pi) % (2 * math.pi) - math.pi


def tilt_between(T_a: np.ndarray, T_b: np.ndarray) -> float:
    """Angle between the z axes of two poses [rad]."""
    c = float(np.clip(np.asarray(T_a)[:3, 2] @ np.asarray(T_b)[:3, 2], -1.0, 1.0))
    return math.acos(c)


@dataclass(frozen=True)
class ObjectScore:
    """How one object ended against its target.

    Attributes:
        object_id: the object.
        position_error: distance to the target in the table plane [m].
        yaw_error: |yaw - target yaw| wrapped [rad].
        tilt: tilt against the object's pose before the round [rad].
        upright: tilt within the goal's tolerance.
        at_target: within the position and yaw tolerances and upright.
        slot: the tray slot it was meant for (-1 when not a tray goal).
    """

    object_id: int
    position_error: float
    yaw_error: float
    tilt: float
    upright: bool
    at_target: bool
    slot: int = -1

    def to_dict(self) -> dict:
        return {"object_id": self.object_id, "position_error_mm": round(1e3 * self.position_error, 2),
                "yaw_error_deg": round(math.degrees(self.yaw_error), 2), "tilt_deg": round(math.degrees(self.tilt), 2),
                "upright": self.upright, "at_target": self.at_target, "slot": self.slot}


def object_score(object_id: int, T_final: np.ndarray, T_target: np.ndarray, T_before: np.ndarray,
                 position_tolerance: float, yaw_tolerance: float, upright_tolerance: float,
                 slot: int = -1) -> ObjectScore:
    """Score one object's final pose (4, 4) against its target (4, 4); tolerances [m, rad]."""
    pe = float(np.linalg.norm(np.asarray(T_final)[:2, 3] - np.asarray(T_target)[:2, 3]))
    ye = abs(wrap(yaw_of(T_final) - yaw_of(T_target)))
    tilt = tilt_between(T_final, T_before)
    upright = tilt <= upright_tolerance
    return ObjectScore(object_id, pe, ye, tilt, upright, pe <= position_tolerance and ye <= yaw_tolerance and upright,
                       slot)


@dataclass(frozen=True)
class GoalScore:
    """A goal's score: the objects against their targets, as MuJoCo measured them.

    Attributes:
        kind: the goal kind (``place_at_pose``, ``handover``, ``tray``, or a user's).
        success: every object at its target, every arm's object was lifted, no unplanned contact.
        objects: per object, an :class:`ObjectScore`.
        lifted: every arm lifted its object (the executor's measurement).
        collisions: arm-arm and arm-environment contacts during the round [-].
        message: the first reason for a failure ('' on success).
    """

    kind: str
    success: bool
    objects: tuple[ObjectScore, ...]
    lifted: bool
    collisions: int
    message: str = ""

    def to_dict(self) -> dict:
        return {"kind": self.kind, "success": self.success, "lifted": self.lifted, "collisions": self.collisions,
                "message": self.message, "objects": [o.to_dict() for o in self.objects]}


def combine(kind: str, objects, lifted: bool, collisions: int, extra_failure: str = "") -> GoalScore:
    """A :class:`GoalScore` from object scores; the message names the first failure."""
    objects = tuple(objects)
    msg = ""
    if extra_failure:
        msg = extra_failure
    elif not lifted:
        msg = "an object was not lifted"
    elif collisions:
        msg = f"{collisions} unplanned contacts"
    else:
        for o in objects:
            if not o.at_target:
                why = "not upright" if not o.upright else "off target"
                msg = (f"object {o.object_id} {why}: {1e3 * o.position_error:.1f} mm, "
                       f"{math.degrees(o.yaw_error):.1f} deg, tilt {math.degrees(o.tilt):.1f} deg")
                break
    return GoalScore(kind, not msg, objects, lifted, collisions, msg)
