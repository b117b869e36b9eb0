"""The N-arm workcell: one Pinocchio model and one Coal geometry model for all arms of a cell.

Every joint, frame and geometry of arm ``k`` carries the prefix ``a{k}/`` (the arm name of the cell file),
the way multi-arm MJCF attach does. The finger joints are not planning degrees of freedom: the model is
reduced to the 7 arm joints per arm, and the gripper opening is a parameter (:meth:`Workcell.set_gripper`)
that moves the finger collision geometries. Self-collision pairs are filtered per arm by the SRDF; every
arm-arm pair and every arm-environment pair (table, bin walls, obstacles) is kept, except each arm's base
link against the table it stands on (a base on the table top, :meth:`~lgp_binpick.cell.CellSpec.base_on_table`).

Joint order of ``q``: arm 0's seven joints, then arm 1's, and so on (``Workcell.arm_slice(k)``).
"""

from __future__ import annotations

import logging
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from lgp_binpick import assets
from lgp_binpick.cell import BoxSpec, CellSpec, ObstacleSpec, load_cell
from lgp_binpick.errors import InvalidInputError, JointLimitError, UnknownNameError
from lgp_binpick.transforms import se3_from_xyz_rpy

log = logging.getLogger(__name__)

#: Franka Panda joint acceleration limits [rad/s^2] (Franka Control Interface documentation).
PANDA_ACCELERATION_LIMITS = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
#: Franka Panda joint jerk limits [rad/s^3] (Franka Control Interface documentation).
PANDA_JERK_LIMITS = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
#: Finger joint travel of the Panda hand: each finger moves 0 ... 0.04 m, the pads 0 ... 0.08 m apart.
PANDA_FINGER_TRAVEL = 0.04

ENV_PREFIX = "env/"
#: Size of the URDF's "diagonal finger" collision box [m] (x across the finger, y, z), and the size the cell
#: gives it: 3.5 mm wider across the finger. With the URDF's 17.5 mm the real finger (the visual mesh,
#: ``finger.dae``) stood up to 1.44 mm outside the four finger boxes, on the sides of the diagonal part;
#: with 21 mm it stands at most 0.91 mm outside (:func:`lgp_binpick.motion.model_check.visual_check`). The
#: closing direction (y) is unchanged.
URDF_FINGER_DIAGONAL_BOX = (0.0175, 0.007, 0.0235)
FINGER_DIAGONAL_BOX = (0.021, 0.007, 0.0235)


@dataclass(frozen=True)
class ArmInfo:
    """Indices and names of one arm inside the composite model.

    Attributes:
        index: arm index k.
        name: prefix (``a0``...).
        q_slice: slice of this arm's joints in the composite configuration.
        joint_names: the seven joint names (prefixed).
        tcp_frame_id: Pinocchio frame id of the TCP.
        hand_frame_id: Pinocchio frame id of the hand.
        T_world_base: base placement.
        home: home configuration (7,) [rad].
    """

    index: int
    name: str
    q_slice: slice
    joint_names: tuple[str, ...]
    tcp_frame_id: int
    hand_frame_id: int
    T_world_base: pin.SE3
    home: np.ndarray


def _prefixed_urdf(xml: str, prefix: str) -> str:
    """The URDF text with every link and joint name prefixed (``panda_link1`` -> ``a0/panda_link1``)."""
    root = ET.fromstring(xml)
    for el in root.iter():
        if el.tag in ("link", "joint") and "name" in el.attrib:
            el.attrib["name"] = prefix + el.attrib["name"]
        if el.tag in ("parent", "child") and "link" in el.attrib:
            el.attrib["link"] = prefix + el.attrib["link"]
        if el.tag == "mimic" and "joint" in el.attrib:
            el.attrib["joint"] = prefix + el.attrib["joint"]
    return ET.tostring(root, encoding="unicode")


def _srdf_disabled_pairs(path) -> list[tuple[str, str]]:
    root = ET.parse(path).getroot()
    return [(d.attrib["link1"], d.attrib["link2"]) for d in root.iter("disable_collisions")]


def _box_geometry(name: str, box: BoxSpec) -> pin.GeometryObject:
    placement = pin.SE3(np.eye(3), np.asarray(box.center, float))
    if getattr(box, "shape", "box") == "cylinder":  # a round table
        shape = coal.Cylinder(box.size[0] / 2, box.size[2])
    else:
        shape = coal.Box(*box.size)
    g = pin.GeometryObject(ENV_PREFIX + name, 0, 0, placement, shape)
    g.meshColor = np.array([0.6, 0.5, 0.4, 1.0])
    return g


def obstacle_geometry(ob: ObstacleSpec) -> pin.GeometryObject:
    """The Coal geometry of a cell's obstacle, fixed to the world (``env/<name>``): a box, a cylinder along
    its local z, or the mesh file (scaled)."""
    T = ob.T_world_obstacle
    placement = pin.SE3(T[:3, :3], T[:3, 3])
    if ob.shape == "box":
        shape = coal.Box(*ob.size)
    elif ob.shape == "cylinder":
        shape = coal.Cylinder(ob.size[0], ob.size[1])
    else:
        shape = coal.MeshLoader().load(ob.mesh, np.asarray(ob.size, float))
    g = pin.GeometryObject(ENV_PREFIX + ob.name, 0, 0, placement, shape)
    if ob.shape == "mesh":
        g.meshPath, g.meshScale = ob.mesh, np.asarray(ob.size, float)
    g.meshColor = np.array([0.5, 0.5, 0.55, 1.0])
    return g


def _composite_model(spec: CellSpec) -> tuple[pin.Model, pin.Model, pin.GeometryModel]:
    """All arms of ``spec`` in one Pinocchio model, each URDF prefixed (``a0/``...) and placed at its base.

    Returns:
        the full model (with the finger joints), the model with the finger joints locked at neutral (the
        gripper is a parameter, not a planning DOF; 7 DOF per arm) and its collision geometry.
    """
    share = str(assets.erd_share_dir())
    urdf = assets.urdf_path(spec.robot_model).read_text()
    model = pin.Model()
    geom = pin.GeometryModel()
    for k, arm in enumerate(spec.arms):
        prefix = arm.name + "/"
        xml = _prefixed_urdf(urdf, prefix)
        m = pin.buildModelFromXML(xml)
        g = pin.buildGeomFromUrdfString(m, xml, pin.GeometryType.COLLISION, package_dirs=[share])
        T = se3_from_xyz_rpy(arm.base_xyz, arm.base_rpy)
        if k == 0:
            # appendModel needs a non-empty A: start from the first arm, placed at its base
            model, geom = pin.appendModel(pin.Model(), m, pin.GeometryModel(), g, 0, T)
        else:
            model, geom = pin.appendModel(model, m, geom, g, 0, T)
    # Lock the finger joints: the gripper is a parameter, not a planning DOF.
    finger_joints = [j for j in range(1, model.njoints) if "finger_joint" in model.names[j]]
    q_ref = pin.neutral(model)
    reduced, reduced_geom = pin.buildReducedModel(model, geom, finger_joints, q_ref)
    reduced.name = spec.name
    if reduced.nq != 7 * spec.n_arms:
        raise AssertionError(f"expected {7 * spec.n_arms} DOF, got {reduced.nq}")
    return model, reduced, reduced_geom


class Workcell:
    """All arms of a cell in one Pinocchio model and one Coal geometry model.

    Build it with :meth:`Workcell.load` (a cell name or file) or from a :class:`CellSpec`.

    Attributes:
        spec: the cell description.
        model, data: the composite Pinocchio model (7 DOF per arm).
        geom_model, geom_data: the collision geometry (STL meshes, finger boxes, table, bin walls).
        arms: one :class:`ArmInfo` per arm.
        lower, upper: joint position limits [rad].
        velocity_limit: [rad/s]; acceleration_limit: [rad/s^2]; jerk_limit: [rad/s^3].
    """

    def __init__(self, spec: CellSpec):
        self.spec = spec
        disabled = _srdf_disabled_pairs(assets.srdf_path(spec.robot_model))
        self._full_model, self.model, self.geom_model = _composite_model(spec)
        self.arms: list[ArmInfo] = self._arm_infos()
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self.velocity_limit = self.model.velocityLimit.copy()
        self.acceleration_limit = np.tile(PANDA_ACCELERATION_LIMITS, spec.n_arms)
        self.jerk_limit = np.tile(PANDA_JERK_LIMITS, spec.n_arms)
        self.q_home = np.concatenate([a.home for a in self.arms])
        self.check_limits(self.q_home, what="home configuration")
        self.env_geometry_ids: dict[str, int] = self._add_environment()
        self._widen_finger_boxes()
        self._finger_geoms: dict[int, list[tuple[int, pin.SE3, float]]] = self._finger_geometries()
        self._gripper_opening = np.zeros(spec.n_arms)

        self._add_collision_pairs(disabled)
        self.data = self.model.createData()
        self.geom_data = pin.GeometryData(self.geom_model)
        self.open_grippers()
        log.info("workcell %s: %d arms, %d DOF, %d geometries, %d collision pairs", spec.name, spec.n_arms,
                 self.model.nq, self.geom_model.ngeoms, len(self.geom_model.collisionPairs))

    def _arm_infos(self) -> list[ArmInfo]:
        """One :class:`ArmInfo` per arm: its joints' contiguous slice of q, TCP and hand frames, base, home."""
        spec = self.spec
        arms = []
        for k, arm in enumerate(spec.arms):
            prefix = arm.name + "/"
            jnames = tuple(f"{prefix}panda_joint{i}" for i in range(1, 8))
            jids = [self.model.getJointId(n) for n in jnames]
            idx_q = [self.model.joints[j].idx_q for j in jids]
            if idx_q != list(range(idx_q[0], idx_q[0] + 7)):
                raise AssertionError(f"joints of arm {arm.name} are not contiguous: {idx_q}")
            arms.append(
                ArmInfo(
                    k,
                    arm.name,
                    slice(idx_q[0], idx_q[0] + 7),
                    jnames,
                    self.model.getFrameId(prefix + spec.tcp_frame),
                    self.model.getFrameId(prefix + "panda_hand"),
                    se3_from_xyz_rpy(arm.base_xyz, arm.base_rpy),
                    np.asarray(arm.home, float),
                )
            )
        return arms

    def _add_environment(self) -> dict[str, int]:
        """Table, bin walls, drop-zone tray walls and obstacles, fixed to the world: their geometry ids by name."""
        ids = {"table": self.geom_model.addGeometryObject(_box_geometry("table", self.spec.table))}
        for name, box in self.spec.walls().items():
            ids[name] = self.geom_model.addGeometryObject(_box_geometry(name, box))
        for ob in self.spec.obstacles:
            ids[ob.name] = self.geom_model.addGeometryObject(obstacle_geometry(ob))
        return ids

    def _widen_finger_boxes(self) -> None:
        """The fingers' diagonal boxes widened to contain the real finger (FINGER_DIAGONAL_BOX)."""
        for go in self.geom_model.geometryObjects:
            g = go.geometry
            if isinstance(g, coal.Box) and np.allclose(2 * np.asarray(g.halfSide), URDF_FINGER_DIAGONAL_BOX, atol=1e-9):
                go.geometry = coal.Box(*FINGER_DIAGONAL_BOX)

    def _finger_geometries(self) -> dict[int, list[tuple[int, pin.SE3, float]]]:
        """Per arm, its finger geometries (id, placement at opening 0, side: +1 left, -1 right): they move with
        the gripper opening."""
        finger_geoms: dict[int, list[tuple[int, pin.SE3, float]]] = {k: [] for k in range(self.spec.n_arms)}
        for gid, go in enumerate(self.geom_model.geometryObjects):
            frame = self.model.frames[go.parentFrame].name if go.parentFrame < len(self.model.frames) else ""
            for k, arm in enumerate(self.spec.arms):
                if frame.startswith(arm.name + "/") and "finger" in frame:
                    sign = 1.0 if "leftfinger" in frame else -1.0
                    finger_geoms[k].append((gid, pin.SE3(go.placement), sign))
        return finger_geoms

    # ------------------------------------------------------------------------------------ construction
    @classmethod
    def load(cls, cell: str | CellSpec) -> Workcell:
        """Build the workcell of a shipped cell name, a cell file path, or a :class:`CellSpec`."""
        return cls(cell if isinstance(cell, CellSpec) else load_cell(cell))

    def geometry_arm(self, gid: int) -> int | None:
        """Index of the arm a geometry belongs to, or None for the environment."""
        name = self.geom_model.geometryObjects[gid].name
        for k, arm in enumerate(self.spec.arms):
            if name.startswith(arm.name + "/"):
                return k
        return None

    def geometry_link(self, gid: int) -> str:
        """Unprefixed link name of a geometry (``panda_link3``), or its environment name (``table``)."""
        go = self.geom_model.geometryObjects[gid]
        if go.name.startswith(ENV_PREFIX):
            return go.name[len(ENV_PREFIX):]
        frame = self.model.frames[go.parentFrame].name
        return frame.split("/", 1)[1]

    def _add_collision_pairs(self, disabled: Sequence[tuple[str, str]]) -> None:
        gm = self.geom_model
        disabled_set = {frozenset(p) for p in disabled}
        n = gm.ngeoms
        arm_of = [self.geometry_arm(i) for i in range(n)]
        link_of = [self.geometry_link(i) for i in range(n)]
        for i in range(n):
            for j in range(i + 1, n):
                ai, aj = arm_of[i], arm_of[j]
                if ai is None and aj is None:
                    continue  # environment against environment
                if ai is None or aj is None:
                    link = link_of[j] if ai is None else link_of[i]
                    env = link_of[i] if ai is None else link_of[j]
                    arm = ai if ai is not None else aj
                    if link == "panda_link0" and env == "table" and self.spec.base_on_table(arm):
                        continue  # the base stands on the table
                    gm.addCollisionPair(pin.CollisionPair(i, j))
                    continue
                if ai == aj:
                    li, lj = link_of[i], link_of[j]
                    if li == lj or frozenset((li, lj)) in disabled_set:
                        continue
                    if gm.geometryObjects[i].parentJoint == gm.geometryObjects[j].parentJoint:
                        continue  # rigidly attached to each other
                gm.addCollisionPair(pin.CollisionPair(i, j))

    # ------------------------------------------------------------------------------------- properties
    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def n_arms(self) -> int:
        return len(self.arms)

    @property
    def name(self) -> str:
        return self.spec.name

    def arm(self, arm: int | str) -> ArmInfo:
        """An arm by index or name; raises :class:`UnknownNameError` listing the valid ones."""
        if isinstance(arm, int | np.integer) and 0 <= int(arm) < self.n_arms:
            return self.arms[int(arm)]
        for a in self.arms:
            if a.name == arm:
                return a
        raise UnknownNameError("arm", str(arm), [a.name for a in self.arms] + [str(a.index) for a in self.arms])

    def arm_slice(self, arm: int | str) -> slice:
        return self.arm(arm).q_slice

    def arm_indices(self, arms: Iterable[int]) -> np.ndarray:
        """Indices into ``q`` of the joints of the given arms, in order."""
        return np.concatenate([np.arange(self.arm(a).q_slice.start, self.arm(a).q_slice.stop) for a in arms])

    def compose(self, q_sub, arms: Sequence[int], q_rest=None) -> np.ndarray:
        """Full configuration: ``q_sub`` for ``arms``, ``q_rest`` (default: home) for the others."""
        q = np.array(self.q_home if q_rest is None else q_rest, dtype=float, copy=True)
        q[self.arm_indices(arms)] = np.asarray(q_sub, float).reshape(-1)
        return q

    def joint_names(self) -> list[str]:
        return [n for a in self.arms for n in a.joint_names]

    # ----------------------------------------------------------------------------------------- checks
    def check_q(self, q, what: str = "configuration", size: int | None = None) -> np.ndarray:
        """Return ``q`` as a float array after checking its size and finiteness.

        Raises:
            InvalidInputError: wrong size or NaN/inf entries.
        """
        q = np.asarray(q, dtype=float).reshape(-1)
        n = self.nq if size is None else size
        if q.shape[0] != n:
            raise InvalidInputError(f"{what} has {q.shape[0]} entries; expected {n}")
        if not np.all(np.isfinite(q)):
            bad = [self.joint_names()[i] if size is None else str(i) for i in np.flatnonzero(~np.isfinite(q))]
            raise InvalidInputError(f"{what} has non-finite entries at joints {bad}")
        return q

    def check_limits(self, q, what: str = "configuration", tol: float = 1e-9, arms: Sequence[int] | None = None) -> np.ndarray:
        """Check ``q`` (full, or for ``arms`` only) against the joint limits.

        Raises:
            JointLimitError: naming the arm, the joint, the value and the limits.
        """
        idx = np.arange(self.nq) if arms is None else self.arm_indices(arms)
        q = self.check_q(q, what, size=len(idx))
        lo, hi = self.lower[idx], self.upper[idx]
        bad = np.flatnonzero((q < lo - tol) | (q > hi + tol))
        if bad.size:
            i = int(bad[0])
            name = self.joint_names()[idx[i]]
            raise JointLimitError(
                f"{what}: joint {name} (arm {name.split('/')[0]}) = {q[i]:.4f} rad is outside [{lo[i]:.4f}, {hi[i]:.4f}]"
            )
        return q

    # ------------------------------------------------------------------------------------- kinematics
    def forward(self, q) -> None:
        """Forward kinematics of all frames and geometry placements for ``q``."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        pin.updateGeometryPlacements(self.model, self.data, self.geom_model, self.geom_data)

    def tcp_pose(self, q, arm: int | str = 0) -> pin.SE3:
        """T_world_tcp of one arm at configuration ``q`` (full composite configuration)."""
        a = self.arm(arm)
        pin.forwardKinematics(self.model, self.data, np.asarray(q, float))
        return pin.updateFramePlacement(self.model, self.data, a.tcp_frame_id).copy()

    def tcp_poses(self, q) -> list[pin.SE3]:
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        return [self.data.oMf[a.tcp_frame_id].copy() for a in self.arms]

    def random_configuration(self, rng: np.random.Generator, arms: Sequence[int] | None = None) -> np.ndarray:
        """Uniform sample inside the joint limits of ``arms`` (all arms by default)."""
        idx = np.arange(self.nq) if arms is None else self.arm_indices(arms)
        return rng.uniform(self.lower[idx], self.upper[idx])

    # ----------------------------------------------------------------------------------------- gripper
    def open_grippers(self) -> None:
        """Every arm's fingers at the hand's largest opening (the state joint feasibility is checked in)."""
        for k in range(self.n_arms):
            self.set_gripper(k, self.spec.gripper.max_opening)

    def set_gripper(self, arm: int | str, opening: float) -> None:
        """Set the distance between the finger pads of one arm [m] (0 closed ... max_opening)."""
        a = self.arm(arm)
        opening = float(opening)
        if not (0.0 <= opening <= 2 * PANDA_FINGER_TRAVEL + 1e-12) or not np.isfinite(opening):
            raise InvalidInputError(f"gripper opening of arm {a.name} must be in [0, 0.08] m, got {opening}")
        if opening == self._gripper_opening[a.index]:
            return  # the fingers stand there already (the placements below depend on the opening only)
        for gid, M in self.finger_placements(a.index, opening):
            self.geom_model.geometryObjects[gid].placement = M
        self._gripper_opening[a.index] = opening

    def finger_placements(self, arm: int | str, opening: float) -> list[tuple[int, pin.SE3]]:
        """Each finger geometry of ``arm`` (its id) with its placement in its parent joint's frame at the
        opening ``opening`` [m] (what :meth:`set_gripper` sets; the geometry model is not changed): each
        finger slides by ``opening / 2`` along the hand's y axis (left +y, right -y)."""
        a = self.arm(arm)
        y_hand = self._hand_y_in_joint(a)
        return [(gid, pin.SE3(T0.rotation, T0.translation + sign * (float(opening) / 2) * y_hand))
                for gid, T0, sign in self._finger_geoms[a.index]]

    def gripper_opening(self, arm: int | str) -> float:
        return float(self._gripper_opening[self.arm(arm).index])

    def _hand_y_in_joint(self, a: ArmInfo) -> np.ndarray:
        """Direction of the hand's y axis (finger travel) in the frame of the hand's parent joint (read
        once per arm: the model's frames do not move)."""
        cache = self.__dict__.setdefault("_hand_y", {})
        if a.index not in cache:
            cache[a.index] = np.array(self.model.frames[a.hand_frame_id].placement.rotation[:, 1])
        return cache[a.index]

    def describe(self) -> dict:
        return {
            "cell": self.name,
            "arms": self.n_arms,
            "dof": self.nq,
            "geometries": self.geom_model.ngeoms,
            "collision_pairs": len(self.geom_model.collisionPairs),
            "arm_names": [a.name for a in self.arms],
        }


def strip_prefix(name: str) -> str:
    return re.sub(r"^[^/]+/", "", name)
