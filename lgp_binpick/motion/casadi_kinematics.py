"""Symbolic forward kinematics in CasADi, generated from a Pinocchio model.

The pip wheels of Pinocchio do not ship ``pinocchio.casadi``, so the expressions are built here by walking
the model: for every joint ``j`` with parent ``λ(j)``, fixed placement ``M_j = model.jointPlacements[j]``
and joint motion ``X_j(q_j)`` (a rotation about, or a translation along, the joint axis),

    oMi[j] = oMi[λ(j)] · M_j · X_j(q_j),

and a frame or geometry with parent joint ``j`` and placement ``F`` sits at ``oMi[j] · F``. Rotations about
an axis ``u`` use Rodrigues' formula ``R = I + sin θ [u]x + (1 - cos θ) [u]x²``. Supported joint types:
RX, RY, RZ, RevoluteUnaligned, PX, PY, PZ, PrismaticUnaligned (the Panda and every serial arm).

The expressions work on CasADi ``SX`` / ``MX`` symbols (for the optimiser) and evaluate to floats through
:meth:`SymbolicKinematics.function`. Tests compare them with Pinocchio to 1e-9.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as cs
import numpy as np
import pinocchio as pin

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.workcell import Workcell

_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}


@dataclass(frozen=True)
class _Joint:
    id: int
    parent: int
    idx_q: int
    revolute: bool
    axis: np.ndarray
    R0: np.ndarray  # jointPlacements rotation
    p0: np.ndarray  # jointPlacements translation


def _skew(u: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])


def _joint_info(model: pin.Model, j: int) -> _Joint:
    jm = model.joints[j]
    name = jm.shortname()
    M = model.jointPlacements[j]
    if name in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        revolute, axis = True, _AXES[name[-1]]
    elif name in ("JointModelPX", "JointModelPY", "JointModelPZ"):
        revolute, axis = False, _AXES[name[-1]]
    elif name == "JointModelRevoluteUnaligned":
        revolute, axis = True, np.asarray(jm.extract().axis, float)
    elif name == "JointModelPrismaticUnaligned":
        revolute, axis = False, np.asarray(jm.extract().axis, float)
    else:
        raise InvalidInputError(f"joint {model.names[j]!r} has type {name}, which the symbolic kinematics do not support")
    return _Joint(j, model.parents[j], jm.idx_q, revolute, axis / np.linalg.norm(axis), M.rotation.copy(),
                  M.translation.copy())


class SymbolicKinematics:
    """CasADi expressions of joint, frame, TCP and geometry placements of a :class:`Workcell`.

    Placements are pairs ``(R, p)``: rotation (3, 3) and translation (3,) of the frame in the world [m].

    Args:
        workcell: the cell whose Pinocchio model is walked.
    """

    def __init__(self, workcell: Workcell):
        self.workcell = workcell
        self.model = workcell.model
        self.joints = {j: _joint_info(self.model, j) for j in range(1, self.model.njoints)}

    # ---------------------------------------------------------------------------------------- joints
    def _motion(self, jt: _Joint, qj):
        """(R, p) of the joint motion X_j(q_j)."""
        if jt.revolute:
            K = _skew(jt.axis)
            R = np.eye(3) + cs.sin(qj) * K + (1 - cs.cos(qj)) * (K @ K)
            return R, cs.DM.zeros(3, 1)
        return cs.DM.eye(3), cs.DM(jt.axis) * qj

    def joint_placements(self, q, joint_ids=None) -> dict[int, tuple]:
        """World placements oMi of joints.

        Args:
            q: configuration, full (nq,) or a dict ``joint id -> q_j`` (CasADi symbols or floats) [rad, m].
            joint_ids: joints to return (with their ancestors computed on the way); all by default.

        Returns:
            ``{joint id: (R, p)}`` for the requested joints and their ancestors.
        """
        wanted = list(self.joints) if joint_ids is None else sorted(set(joint_ids))
        out: dict[int, tuple] = {0: (cs.DM.eye(3), cs.DM.zeros(3, 1))}

        def get(j: int):
            if j in out:
                return out[j]
            jt = self.joints[j]
            Rp, pp = get(jt.parent)
            qj = q[j] if isinstance(q, dict) else q[jt.idx_q]
            Rm, pm = self._motion(jt, qj)
            R0, p0 = cs.DM(jt.R0), cs.DM(jt.p0)
            R = cs.mtimes(Rp, cs.mtimes(R0, Rm))
            p = pp + cs.mtimes(Rp, p0 + cs.mtimes(R0, pm))
            out[j] = (R, p)
            return out[j]

        for j in wanted:
            get(j)
        return out

    def arm_placements(self, q_arm, arm: int) -> dict[int, tuple]:
        """Placements of the joints of one arm from its own 7 joint values ``q_arm`` (symbols or floats)."""
        a = self.workcell.arm(arm)
        ids = [self.model.getJointId(n) for n in a.joint_names]
        qmap = {j: q_arm[i] for i, j in enumerate(ids)}
        for j in ids:  # every ancestor must belong to the arm (a serial chain on the world)
            p = self.joints[j].parent
            if p != 0 and p not in qmap:
                raise InvalidInputError(f"joint {self.model.names[j]} of arm {a.name} hangs on a joint of another arm")
        return self.joint_placements(qmap, ids)

    # ---------------------------------------------------------------------------------- frames, points
    @staticmethod
    def compose(placement: tuple, R_local, p_local) -> tuple:
        """(R, p) of a placement followed by a fixed local transform."""
        R, p = placement
        return cs.mtimes(R, cs.DM(R_local)), p + cs.mtimes(R, cs.DM(np.asarray(p_local, float).reshape(3, 1)))

    def frame_placement(self, q, frame_id: int) -> tuple:
        """World placement (R, p) of a Pinocchio frame from the full configuration ``q``."""
        f = self.model.frames[frame_id]
        oMi = self.joint_placements(q, [f.parentJoint] if f.parentJoint else [])
        return self.compose(oMi[f.parentJoint], f.placement.rotation, f.placement.translation)

    def tcp(self, q_arm, arm: int) -> tuple:
        """World TCP placement (R, p) of ``arm`` from its 7 joint values."""
        a = self.workcell.arm(arm)
        f = self.model.frames[a.tcp_frame_id]
        oMi = self.arm_placements(q_arm, arm)
        return self.compose(oMi[f.parentJoint], f.placement.rotation, f.placement.translation)

    def points(self, q_arm, arm: int, joint_ids, local_points) -> list:
        """World positions (3, 1) of points fixed to joints of ``arm``: ``p_world = oMi[j] · p_local``."""
        oMi = self.arm_placements(q_arm, arm)
        out = []
        for j, pl in zip(joint_ids, local_points, strict=True):
            R, p = oMi[int(j)] if int(j) else (cs.DM.eye(3), cs.DM.zeros(3, 1))
            out.append(p + cs.mtimes(R, cs.DM(np.asarray(pl, float).reshape(3, 1))))
        return out

    # ------------------------------------------------------------------------------------- functions
    def function(self, kind: str = "tcp", arm: int = 0) -> cs.Function:
        """A compiled-on-demand CasADi Function of one arm, ``q_arm (7) -> (R (3x3), p (3))``.

        Args:
            kind: ``"tcp"`` (the only kind for now: the TCP frame of the cell file).
            arm: arm index.
        """
        if kind != "tcp":
            raise InvalidInputError(f"unknown kinematics function kind {kind!r}; valid: tcp")
        q = cs.SX.sym("q", 7)
        R, p = self.tcp(q, arm)
        return cs.Function(f"tcp_{self.workcell.arm(arm).name}", [q], [R, p], ["q"], ["R", "p"])

    def full_function(self, frame_id: int) -> cs.Function:
        """``q (nq) -> (R, p)`` of any Pinocchio frame from the full configuration."""
        q = cs.SX.sym("q", self.model.nq)
        R, p = self.frame_placement(q, frame_id)
        return cs.Function(f"frame_{frame_id}", [q], [R, p], ["q"], ["R", "p"])
