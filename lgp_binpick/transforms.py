"""Rigid transforms: the one module that converts between pose conventions.

Names follow ``T_parent_child`` (a 4x4 homogeneous matrix or :class:`pinocchio.SE3` mapping points of
``child`` into ``parent``). Quaternions always carry their order in the name: Pinocchio and Coal use
``quat_xyzw``, MuJoCo uses ``quat_wxyz``. Convert only here.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def rpy_to_matrix(rpy) -> np.ndarray:
    """Rotation matrix of roll-pitch-yaw angles [rad] (URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll))."""
    r, p, y = (float(v) for v in rpy)
    return pin.rpy.rpyToMatrix(r, p, y)


def se3_from_xyz_rpy(xyz, rpy=(0.0, 0.0, 0.0)) -> pin.SE3:
    """:class:`pinocchio.SE3` from a translation [m] and roll-pitch-yaw [rad]."""
    return pin.SE3(rpy_to_matrix(rpy), np.asarray(xyz, dtype=float).reshape(3))


def se3_to_matrix(T: pin.SE3) -> np.ndarray:
    return np.asarray(T.homogeneous, dtype=float).copy()


def matrix_to_se3(M: np.ndarray) -> pin.SE3:
    M = np.asarray(M, dtype=float)
    return pin.SE3(M[:3, :3].copy(), M[:3, 3].copy())


def quat_wxyz_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (MuJoCo's order)."""
    q = pin.Quaternion(np.asarray(R, dtype=float))
    q.normalize()
    return np.array([q.w, q.x, q.y, q.z])


def quat_xyzw_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Pinocchio's and Coal's order)."""
    w, x, y, z = quat_wxyz_from_matrix(R)
    return np.array([x, y, z, w])


def matrix_from_quat_wxyz(quat_wxyz) -> np.ndarray:
    w, x, y, z = (float(v) for v in quat_wxyz)
    q = pin.Quaternion(w, x, y, z)
    q.normalize()
    return q.toRotationMatrix()


def matrix_from_quat_xyzw(quat_xyzw) -> np.ndarray:
    x, y, z, w = (float(v) for v in quat_xyzw)
    return matrix_from_quat_wxyz((w, x, y, z))


def rot_z(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def grasp_rotation(approach, yaw: float) -> np.ndarray:
    """Orientation R_world_tcp of a parallel-jaw grasp.

    The TCP z axis points along ``approach`` (the direction the hand moves in to grasp; (0, 0, -1) for a
    top-down grasp) and the TCP y axis, the fingers' closing direction, is the world direction
    (cos yaw, sin yaw, 0) projected onto the plane normal to ``approach``. For a top-down grasp ``yaw`` [rad]
    is therefore simply the angle of the closing direction in the table plane.

    Args:
        approach: approach direction (3,), normalised here.
        yaw: angle of the closing direction about the approach axis [rad].
    """
    z = np.asarray(approach, dtype=float).reshape(3)
    n = np.linalg.norm(z)
    if not np.isfinite(n) or n < 1e-9:
        raise ValueError(f"approach axis must be a non-zero finite vector, got {approach!r}")
    z = z / n
    y = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    y = y - z * float(z @ y)
    if np.linalg.norm(y) < 1e-6:  # approach horizontal along the yaw direction: use world z instead
        y = np.array([0.0, 0.0, 1.0]) - z * z[2]
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return np.column_stack([x, y, z])
