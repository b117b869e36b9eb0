"""The cell in MuJoCo: an ``MjModel`` generated from the same :class:`~lgp_binpick.cell.CellSpec` and
:class:`~lgp_binpick.problem.Problem` that the Pinocchio/Coal workcell is built from.

Nothing here describes the cell a second time. The Panda comes from the ``example-robot-data`` URDF
(collision STLs only: MuJoCo cannot read the DAE visuals), parsed by MuJoCo's own URDF importer into an
:class:`mujoco.MjSpec`, and attached once per arm with the arm's prefix (``a0/panda_joint1``...) at the base
pose of the cell file. Table, bin walls, drop zones (non-colliding sites) and the overhead camera come from
the cell; the objects from the problem: primitive stand-ins (``ObjectSpec.primitives``) or real meshes
(convex pieces ``collision_XX.stl`` as colliding geoms, ``visual.obj`` as a non-colliding visual geom).

Control (see :class:`SceneConfig`):

- arm joint ``j`` of every arm carries a position actuator and a velocity actuator; with
  ``ctrl_pos = q_des`` and ``ctrl_vel = qd_des`` the joint torque is
  ``tau = kp (q_des - q) + kv (qd_des - qd)`` (PD with velocity feed-forward), clamped to the URDF effort
  limit, plus gravity compensation (``gravcomp`` on the arm bodies, as the Panda's own controller does) and
  an optional acceleration feed-forward ``M(q) qdd_des`` written by the executor into ``qfrc_applied``;
- the two finger joints are coupled by the URDF's mimic (an equality constraint, made stiff:
  ``SceneConfig.finger_coupling``) and driven together by one force-limited position actuator on a fixed
  tendon, their mean, whose control is the opening of one finger (half the pad distance) [m]; commanding
  "closed" on an object squeezes it with at most ``gripper_force`` [N] from each side. (Before this
  the actuator drove the first finger alone and MuJoCo's default, soft equality let the object push the
  second one out: holding a 2 cm handle, the fingers stood at 2 and 17 mm, the object 7 mm off the hand's
  centre, and a finger could be pushed past its open position onto a bin wall.)

Geom groups (used by the ray-cast camera): 0 robot and environment, 1 stand-in parts, 2 mesh visuals
(non-colliding), 3 mesh convex pieces (colliding, hidden).
"""

from __future__ import annotations

import functools
import logging
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import mujoco
import numpy as np

from lgp_binpick import assets
from lgp_binpick.cell import ArmSpec, CellSpec, load_cell
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.objects import ObjectSpec
from lgp_binpick.transforms import matrix_from_quat_wxyz, quat_wxyz_from_matrix, rpy_to_matrix

log = logging.getLogger(__name__)

#: Joint effort limits of the Panda [N m] (the URDF's ``<limit effort>``; read from the URDF at build time).
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")

GROUP_ROBOT_ENV, GROUP_PARTS, GROUP_MESH_VISUAL, GROUP_MESH_COLLISION = 0, 1, 2, 3


@dataclass(frozen=True)
class SceneConfig:
    """Physics and control settings of the MuJoCo cell.

    Attributes:
        timestep: integration step [s].
        kp: proportional gain per arm joint [N m/rad] (7,).
        kv: derivative gain per arm joint [N m s/rad] (7,).
        armature: reflected rotor inertia added to each arm joint [kg m^2].
        gripper_kp: position gain of each finger [N/m].
        gripper_force: largest force of each finger [N] (the Panda hand: 70 N continuous).
        finger_speed: closing speed of each finger at full force [m/s] (sets the finger joint damping
            ``gripper_force / finger_speed``; the Panda hand closes at about 0.05-0.1 m/s per finger).
        friction: sliding, torsional [m] and rolling [m] friction of objects and fingers.
        impratio: ratio of frictional to normal constraint impedance [-] (higher holds grasps better).
        object_solref: contact time constant [s] and damping ratio [-] of the objects (stiffer than
            MuJoCo's default 0.02 so thin objects such as the knife do not keep rocking).
        object_damping: damping of the objects' free joints [N s/m, N m s/rad].
        object_condim: contact dimensionality of object geoms (4: with torsional friction).
        iterations: solver iterations.
        finger_coupling: solref (time constant [s], damping ratio) and solimp of the equality that keeps
            the two fingers symmetric (the Panda hand's mechanical coupling; MuJoCo's default 0.02 s let the
            fingers stand 15 mm apart from symmetric under the grip's force); solimp has MuJoCo's 5 values.
    """

    timestep: float = 0.002
    kp: tuple[float, ...] = (4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0)
    kv: tuple[float, ...] = (450.0, 450.0, 350.0, 350.0, 200.0, 200.0, 200.0)
    armature: float = 0.1
    gripper_kp: float = 10000.0
    gripper_force: float = 55.0
    finger_speed: float = 0.1
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)
    impratio: float = 10.0
    object_solref: tuple[float, float] = (0.005, 1.0)
    object_damping: float = 0.0005
    object_condim: int = 4
    iterations: int = 50
    finger_coupling: tuple[tuple[float, float], tuple[float, ...]] = ((0.005, 1.0), (0.95, 0.99, 0.001, 0.5, 2.0))

    def __post_init__(self):
        if not (0 < self.timestep <= 0.01):
            raise InvalidInputError(f"timestep must be in (0, 0.01] s, got {self.timestep}")
        if len(self.kp) != 7 or len(self.kv) != 7 or min(self.kp) <= 0 or min(self.kv) < 0:
            raise InvalidInputError(
                f"kp and kv must be 7 gains (kp > 0, kv >= 0), got kp={self.kp}, kv={self.kv}"
            )
        if self.gripper_force <= 0 or self.gripper_kp <= 0 or self.impratio < 1:
            raise InvalidInputError("gripper_force and gripper_kp must be positive and impratio >= 1")
        if self.object_solref[0] < 2 * self.timestep:
            raise InvalidInputError(
                f"object_solref time constant {self.object_solref[0]} s must be >= 2 timesteps"
            )
        (tc, _), solimp = self.finger_coupling
        if tc < 2 * self.timestep or len(solimp) != 5:
            raise InvalidInputError(
                f"finger_coupling must be ((time constant >= 2 timesteps [s], damping ratio), solimp of 5 "
                f"values), got {self.finger_coupling}"
            )
        if self.object_condim not in (1, 3, 4, 6):
            raise InvalidInputError(f"object_condim must be 1, 3, 4 or 6, got {self.object_condim}")


@dataclass(frozen=True)
class ArmIndex:
    """Addresses of one arm in the MuJoCo model.

    Attributes:
        name: arm prefix (``a0``).
        qpos: qpos addresses of the 7 arm joints; dof: their dof addresses.
        joint_ids: MuJoCo joint ids of the 7 arm joints.
        act_pos, act_vel: ids of the position and velocity actuators (7 each).
        act_gripper: id of the finger actuator; finger_qpos: qpos addresses of the two finger joints.
        tcp_site: id of the TCP site; body_ids: every body of the arm.
    """

    name: str
    qpos: np.ndarray
    dof: np.ndarray
    joint_ids: np.ndarray
    act_pos: np.ndarray
    act_vel: np.ndarray
    act_gripper: int
    finger_qpos: np.ndarray
    tcp_site: int
    body_ids: frozenset


@dataclass(frozen=True)
class ObjectIndex:
    """Addresses of one object: its id in the problem, kind, body, free joint and geoms."""

    id: int
    kind: str
    body: int
    qpos: int
    dof: int
    geoms: tuple[int, ...]


# ------------------------------------------------------------------------------------- the arm spec


@functools.cache
def _arm_urdf_xml(model: str) -> str:
    """The robot's URDF with visuals removed and mesh paths made absolute, plus MuJoCo compiler options."""
    share = str(assets.erd_share_dir())
    root = ET.fromstring(assets.urdf_path(model).read_text())
    for link in root.iter("link"):
        for v in list(link.findall("visual")):
            link.remove(v)
    for m in root.iter("mesh"):
        m.attrib["filename"] = m.attrib["filename"].replace("package://", share + "/")
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(mj, "compiler", {"fusestatic": "false", "discardvisual": "false", "strippath": "false"})
    return ET.tostring(root, encoding="unicode")


@functools.cache
def _urdf_limits(model: str, attribute: str) -> dict[str, float]:
    """Per joint, one attribute of the URDF's ``<limit>`` (``effort`` [N m or N], ``velocity`` [rad/s or m/s])."""
    root = ET.fromstring(assets.urdf_path(model).read_text())
    return {j.attrib["name"]: float(j.find("limit").attrib[attribute]) for j in root.iter("joint") if j.find("limit") is not None}


def arm_velocity_limits(scene: Scene) -> np.ndarray:
    """Joint velocity limits of all arms in workcell order [rad/s] (the URDF's ``<limit velocity>``)."""
    v = _urdf_limits(scene.cell.robot_model, "velocity")
    return np.tile([v[j] for j in ARM_JOINTS], scene.n_arms)


def _srdf_disabled(model: str) -> list[tuple[str, str]]:
    root = ET.parse(assets.srdf_path(model)).getroot()
    return [(d.attrib["link1"], d.attrib["link2"]) for d in root.iter("disable_collisions")]


def _pose_attrs(T: np.ndarray) -> tuple[list[float], list[float]]:
    T = np.asarray(T, float)
    return T[:3, 3].tolist(), quat_wxyz_from_matrix(T[:3, :3]).tolist()


# ------------------------------------------------------------------------------------------ building


def build_spec(
    cell: CellSpec | str,
    objects: list[tuple[int, ObjectSpec, np.ndarray]] | None = None,
    config: SceneConfig | None = None,
) -> mujoco.MjSpec:
    """The :class:`mujoco.MjSpec` of a cell with objects (inspect or edit it before compiling).

    The elements are added in a fixed order (options, environment, arms, objects): their MuJoCo ids, and so
    the simulation, depend on it.

    Args:
        cell: the cell (or its name / path).
        objects: ``(id, spec, T_world_object)`` per object; None for the empty cell.
        config: physics and control settings.
    """
    cell = load_cell(cell)
    cfg = config or SceneConfig()
    spec = mujoco.MjSpec()
    _set_options(spec, cell, cfg)
    _add_environment(spec, cell, cfg)
    efforts = _urdf_limits(cell.robot_model, "effort")
    disabled = _srdf_disabled(cell.robot_model)
    for k, arm in enumerate(cell.arms):
        _add_arm(spec, cell, k, arm, cfg, efforts, disabled)
    added_meshes: set[str] = set()
    for oid, ospec, T in objects or []:
        _add_object(spec, oid, ospec, np.asarray(T, float), cfg, added_meshes)
    return spec


def _set_options(spec: mujoco.MjSpec, cell: CellSpec, cfg: SceneConfig) -> None:
    """The model's name, solver options (time step [s], implicit-fast integrator, elliptic cones) and the
    offscreen buffer (at least the cell camera's image size [px])."""
    spec.modelname = cell.name
    spec.option.timestep = cfg.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = cfg.impratio
    spec.option.iterations = cfg.iterations
    spec.compiler.degree = False
    spec.visual.global_.offwidth = max(640, 0 if cell.camera is None else cell.camera.width)
    spec.visual.global_.offheight = max(480, 0 if cell.camera is None else cell.camera.height)


def _add_environment(spec: mujoco.MjSpec, cell: CellSpec, cfg: SceneConfig) -> None:
    """The light, the table, the bin walls and the obstacles as static geoms (``env/<name>``), the camera."""
    wb = spec.worldbody
    # light and floor-less environment: table and bin walls as static boxes, the obstacles
    above = cell.bin.center if cell.bin is not None else cell.table.center[:2]
    light = wb.add_light(pos=[above[0], above[1], 2.0], dir=[-0.3, -0.2, -1.0])
    light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    light.diffuse = [0.7, 0.7, 0.7]
    light.ambient = [0.3, 0.3, 0.3]
    env_rgba = [0.6, 0.5, 0.4, 1.0]
    # a round table collides as its bounding box (drawn as its cylinder, a visual geom): with MuJoCo's cylinder
    # contacts, objects settling in panda_tri's bin jumped out of it (2 of 9 objects in 1 of 6 seeds, one of them
    # 7 m away); the box's corners lie outside the disc, beyond every bin, zone and arm
    round_table = cell.table.shape == "cylinder"
    wb.add_geom(
        name="env/table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=(np.asarray(cell.table.size) / 2).tolist(),
        pos=list(cell.table.center),
        rgba=[0.75, 0.72, 0.66, 0.0 if round_table else 1.0],
        group=GROUP_ROBOT_ENV,
        friction=list(cfg.friction),
    )
    if round_table:
        wb.add_geom(name="env/table_visual", type=mujoco.mjtGeom.mjGEOM_CYLINDER, contype=0, conaffinity=0,
                    size=[cell.table.size[0] / 2, cell.table.size[2] / 2, 0.0], pos=list(cell.table.center),
                    rgba=[0.75, 0.72, 0.66, 1.0], group=GROUP_MESH_VISUAL)
    for name, box in cell.walls().items():
        wb.add_geom(
            name=f"env/{name}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=(np.asarray(box.size) / 2).tolist(),
            pos=list(box.center),
            rgba=env_rgba,
            group=GROUP_ROBOT_ENV,
            friction=list(cfg.friction),
        )
    for ob in cell.obstacles:
        _add_obstacle(spec, ob, env_rgba, cfg)
    # camera: MuJoCo cameras look along -z with +y up; the cell's is an OpenCV frame (z forward, y down)
    if cell.camera is not None:
        T_cv = cell.camera.T_world_camera
        R_mj = T_cv[:3, :3] @ np.diag([1.0, -1.0, -1.0])
        wb.add_camera(
            name="overhead",
            pos=T_cv[:3, 3].tolist(),
            quat=quat_wxyz_from_matrix(R_mj).tolist(),
            fovy=cell.camera.fovy_deg,
        )


def _add_arm(
    spec: mujoco.MjSpec,
    cell: CellSpec,
    k: int,
    arm: ArmSpec,
    cfg: SceneConfig,
    efforts: dict[str, float],
    disabled: list[tuple[str, str]],
) -> None:
    """Arm ``k`` attached under its prefix (``a0/``...): its drop-zone site, the SRDF's excluded pairs, the TCP
    site, gravity compensation, a position and a velocity actuator per joint (force range: the URDF's effort
    [N m]) and its gripper (:func:`_add_gripper`)."""
    wb = spec.worldbody
    p = arm.name + "/"
    child = mujoco.MjSpec.from_string(_arm_urdf_xml(cell.robot_model))
    for eq in child.equalities:  # the fingers' mimic: as stiff as the hand's mechanical coupling
        eq.solref, eq.solimp = list(cfg.finger_coupling[0]), list(cfg.finger_coupling[1])
    frame = wb.add_frame(
        pos=list(arm.base_xyz), quat=quat_wxyz_from_matrix(rpy_to_matrix(arm.base_rpy)).tolist()
    )
    spec.attach(child, prefix=p, frame=frame)
    dz = arm.drop_zone
    if dz is not None:
        wb.add_site(
            name=f"{p}drop_zone",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[dz.size[0] / 2, dz.size[1] / 2, 0.001],
            pos=[dz.center[0], dz.center[1], dz.center[2] + 0.001],
            rgba=[0.2, 0.7, 0.3, 0.5] if k % 2 == 0 else [0.3, 0.4, 0.8, 0.5],
        )
    for a, b in disabled:
        spec.add_exclude(bodyname1=p + a, bodyname2=p + b)
    spec.body(p + cell.tcp_frame).add_site(name=f"{p}tcp", size=[0.005, 0.005, 0.005], rgba=[1, 0, 0, 1])
    for body in spec.bodies:
        if body.name.startswith(p):
            body.gravcomp = 1.0
    for j, jn in enumerate(ARM_JOINTS):
        jt = spec.joint(p + jn)
        jt.armature = cfg.armature
        jt.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        jt.actfrcrange = [-efforts[jn], efforts[jn]]
        a_pos = spec.add_actuator(name=f"{p}{jn}/pos", target=p + jn, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a_pos.set_to_position(kp=cfg.kp[j], kv=0.0)
        a_vel = spec.add_actuator(name=f"{p}{jn}/vel", target=p + jn, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a_vel.set_to_velocity(kv=cfg.kv[j])
    _add_gripper(spec, p, cell, cfg)


def _add_gripper(spec: mujoco.MjSpec, p: str, cell: CellSpec, cfg: SceneConfig) -> None:
    """The hand of the arm of prefix ``p``: finger joints damped to the closing speed [m/s] under the grip force
    [N], one position actuator on a tendon of the fingers' mean position (range: half the cell's opening [m]),
    and the finger geoms' friction."""
    for jn in FINGER_JOINTS:
        spec.joint(p + jn).armature = 0.01
        spec.joint(p + jn).damping = [cfg.gripper_force / cfg.finger_speed, 0.0, 0.0]
    # one actuator on the fingers' mean position: each finger gets half the tendon's force, so the
    # tendon's gain and force range are twice a finger's
    fingers = spec.add_tendon(name=f"{p}fingers")
    for jn in FINGER_JOINTS:
        fingers.wrap_joint(p + jn, 0.5)
    g = spec.add_actuator(name=f"{p}gripper", target=f"{p}fingers", trntype=mujoco.mjtTrn.mjTRN_TENDON)
    g.set_to_position(kp=2 * cfg.gripper_kp, kv=0.0)
    g.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    g.forcerange = [-2 * cfg.gripper_force, 2 * cfg.gripper_force]
    g.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    g.ctrlrange = [0.0, cell.gripper.max_opening / 2]
    # finger geoms: same friction as the objects. Their contacts keep MuJoCo's default time constant
    # (0.02 s; mixed with an object's, 0.0125 s), a soft pad: under the full grip the pads sink about
    # 4 mm into each side of a held handle. With the objects' stiff 0.005 s (0.8 mm) the wrench, held
    # off its centre of mass, turned out of the fingers in transit.
    for body in (spec.body(p + "panda_leftfinger"), spec.body(p + "panda_rightfinger")):
        for geom in body.geoms:
            geom.friction = list(cfg.friction)


def _add_obstacle(spec: mujoco.MjSpec, ob, rgba, cfg: SceneConfig) -> None:
    """A cell obstacle as a static geom of the world body (``env/<name>``), the pose and shape of the Coal
    geometry (:func:`lgp_binpick.workcell.obstacle_geometry`)."""
    pos, quat = _pose_attrs(ob.T_world_obstacle)
    common = dict(name=f"env/{ob.name}", pos=pos, quat=quat, rgba=rgba, group=GROUP_ROBOT_ENV,
                  friction=list(cfg.friction))
    if ob.shape == "box":
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[v / 2 for v in ob.size], **common)
    elif ob.shape == "cylinder":
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[ob.size[0], ob.size[1] / 2, 0.0], **common)
    else:
        mesh = spec.add_mesh(name=f"env_mesh_{ob.name}", file=ob.mesh, scale=list(ob.size))
        del mesh
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"env_mesh_{ob.name}", **common)


def _add_object(
    spec: mujoco.MjSpec, oid: int, o: ObjectSpec, T: np.ndarray, cfg: SceneConfig, added: set[str]
) -> None:
    """Object ``oid`` as a free body ``o<oid>/<name>`` at ``T`` (T_world_object): its primitives' geoms, or its
    convex pieces and visual mesh (``added``: the mesh assets already in ``spec``, shared by copies)."""
    pos, quat = _pose_attrs(T)
    p = f"o{oid}/"
    body = spec.worldbody.add_body(name=f"{p}{o.name}", pos=pos, quat=quat)
    fj = body.add_freejoint(name=f"{p}free")
    fj.damping = [cfg.object_damping, 0.0, 0.0]
    common = dict(
        friction=list(cfg.friction),
        solref=list(cfg.object_solref),
        condim=cfg.object_condim,
        rgba=list(o.rgba),
    )
    if not o.is_mesh:
        _add_primitive_geoms(body, p, o, common)
    else:
        _add_mesh_geoms(spec, body, p, o, common, added)


def _add_primitive_geoms(body: mujoco.MjsBody, p: str, o: ObjectSpec, common: dict) -> None:
    """One collision geom per primitive (``<p>part<i>``), the object's mass [kg] shared by volume."""
    total = sum(pr.volume for pr in o.primitives)
    for i, pr in enumerate(o.primitives):
        ppos, pquat = _pose_attrs(pr.T_object_part)
        if pr.kind == "box":
            gtype, size = mujoco.mjtGeom.mjGEOM_BOX, [s / 2 for s in pr.size]
        elif pr.kind == "cylinder":
            gtype, size = mujoco.mjtGeom.mjGEOM_CYLINDER, [pr.size[0], pr.size[1] / 2]
        elif pr.kind == "capsule":
            gtype, size = mujoco.mjtGeom.mjGEOM_CAPSULE, [pr.size[0], pr.size[1] / 2]
        elif pr.kind == "sphere":
            gtype, size = mujoco.mjtGeom.mjGEOM_SPHERE, [pr.size[0]]
        else:
            raise InvalidInputError(f"object {o.name}: unknown primitive kind {pr.kind!r}")
        body.add_geom(
            name=f"{p}part{i}",
            type=gtype,
            size=size,
            pos=ppos,
            quat=pquat,
            mass=o.mass * pr.volume / total,
            group=GROUP_PARTS,
            **common,
        )


def _add_mesh_geoms(
    spec: mujoco.MjSpec, body: mujoco.MjsBody, p: str, o: ObjectSpec, common: dict, added: set[str]
) -> None:
    """A mesh object: a collision geom per convex piece (the mass [kg] shared equally), a massless visual geom,
    and the object's inertia [kg m^2] when it has one."""
    pieces = o.convex_piece_paths()
    for path in pieces:
        mname = f"{o.name}/{path.stem}"
        if mname not in added:
            spec.add_mesh(name=mname, file=str(path.resolve()))
            added.add(mname)
        body.add_geom(
            name=f"{p}{path.stem}",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=mname,
            group=GROUP_MESH_COLLISION,
            mass=o.mass / len(pieces),
            **common,
        )
    vname = f"{o.name}/visual"
    if vname not in added:
        spec.add_mesh(name=vname, file=str(o.visual_mesh_path().resolve()))
        added.add(vname)
    body.add_geom(
        name=f"{p}visual",
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=vname,
        contype=0,
        conaffinity=0,
        group=GROUP_MESH_VISUAL,
        mass=0.0,
        density=0.0,
        rgba=list(o.rgba),
    )
    if o.inertia is not None:
        body.explicitinertial = True
        body.mass = o.mass
        body.ipos = [0.0, 0.0, 0.0]
        inertia = np.asarray(o.inertia, float)
        body.fullinertia = [inertia[i, j] for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))]


# ------------------------------------------------------------------------------------------- the scene


@dataclass
class Scene:
    """A compiled MuJoCo cell: model, data and the addresses of arms and objects.

    Build it with :func:`build_scene`. Between stages only standard data types travel: poses as (4, 4)
    arrays, configurations as arrays in the workcell's joint order; ``model``/``data`` stay inside ``sim``.

    Attributes:
        cell: the cell description.
        model, data: MuJoCo model and data.
        arms: one :class:`ArmIndex` per arm.
        objects: one :class:`ObjectIndex` per object, in problem order.
        config: the settings it was built with.
        env_geoms: geom ids of the table and bin walls, by name (``table``, ``wall_xneg``...).
    """

    cell: CellSpec
    model: mujoco.MjModel
    data: mujoco.MjData
    arms: list[ArmIndex]
    objects: list[ObjectIndex]
    config: SceneConfig
    env_geoms: dict[str, int] = field(default_factory=dict)
    spec: mujoco.MjSpec | None = field(default=None, repr=False)
    _body_owner: dict = field(default_factory=dict, repr=False)

    # --------------------------------------------------------------------------------------- names
    def joint_names(self) -> list[str]:
        """Arm joint names in the workcell's order (arm 0's seven, then arm 1's...)."""
        return [self.model.joint(int(j)).name for a in self.arms for j in a.joint_ids]

    @property
    def n_arms(self) -> int:
        return len(self.arms)

    def body_name(self, body_id: int) -> str:
        return self.model.body(int(body_id)).name

    def geom_owner(self, geom_id: int) -> tuple[str, int | None]:
        """What a geom belongs to: (``"arm"``, arm index), (``"env"``, None), (``"object"``, object id)."""
        b = int(self.model.geom_bodyid[geom_id])
        return self._body_owner[b]

    # ---------------------------------------------------------------------------------------- state
    def arm_q(self, arms=None) -> np.ndarray:
        """Joint positions of ``arms`` (all by default) [rad], workcell order."""
        arms = range(self.n_arms) if arms is None else arms
        return np.concatenate([self.data.qpos[self.arms[k].qpos] for k in arms])

    def arm_qd(self, arms=None) -> np.ndarray:
        arms = range(self.n_arms) if arms is None else arms
        return np.concatenate([self.data.qvel[self.arms[k].dof] for k in arms])

    def set_arm_q(self, q, arms=None, hold: bool = True) -> None:
        """Teleport ``arms`` to ``q`` [rad] with zero velocity (and, with ``hold``, command them to stay)."""
        arms = list(range(self.n_arms)) if arms is None else list(arms)
        q = np.asarray(q, float).reshape(len(arms), 7)
        for k, qk in zip(arms, q, strict=True):
            a = self.arms[k]
            self.data.qpos[a.qpos] = qk
            self.data.qvel[a.dof] = 0.0
            if hold:
                self.data.ctrl[a.act_pos] = qk
                self.data.ctrl[a.act_vel] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def set_gripper(self, arm: int, opening: float, teleport: bool = False) -> None:
        """Command the distance between the finger pads of ``arm`` [m] (0 closes on whatever is between)."""
        if not np.isfinite(opening) or not (-1e-9 <= opening <= self.cell.gripper.max_opening + 1e-9):
            raise InvalidInputError(
                f"gripper opening of arm {self.arms[arm].name} must be in [0, {self.cell.gripper.max_opening}] m, got {opening}"
            )
        a = self.arms[arm]
        self.data.ctrl[a.act_gripper] = opening / 2
        if teleport:
            self.data.qpos[a.finger_qpos] = opening / 2
            mujoco.mj_forward(self.model, self.data)

    def gripper_opening(self, arm: int) -> float:
        """Current distance between the finger pads [m]."""
        return float(self.data.qpos[self.arms[arm].finger_qpos].sum())

    def tcp_pose(self, arm: int) -> np.ndarray:
        """T_world_tcp (4, 4) of ``arm`` from the current MuJoCo state (after ``mj_forward``/``mj_step``)."""
        s = self.arms[arm].tcp_site
        T = np.eye(4)
        T[:3, :3] = self.data.site_xmat[s].reshape(3, 3)
        T[:3, 3] = self.data.site_xpos[s]
        return T

    def object_pose(self, i: int) -> np.ndarray:
        """T_world_object (4, 4) of the ``i``-th object (problem order)."""
        o = self.objects[i]
        T = np.eye(4)
        T[:3, :3] = matrix_from_quat_wxyz(self.data.qpos[o.qpos + 3 : o.qpos + 7])
        T[:3, 3] = self.data.qpos[o.qpos : o.qpos + 3]
        return T

    def object_poses(self) -> list[np.ndarray]:
        return [self.object_pose(i) for i in range(len(self.objects))]

    def set_object_pose(self, i: int, T: np.ndarray) -> None:
        o = self.objects[i]
        T = np.asarray(T, float)
        self.data.qpos[o.qpos : o.qpos + 3] = T[:3, 3]
        self.data.qpos[o.qpos + 3 : o.qpos + 7] = quat_wxyz_from_matrix(T[:3, :3])
        self.data.qvel[o.dof : o.dof + 6] = 0.0

    def object_speeds(self) -> np.ndarray:
        """Linear [m/s] and angular [rad/s] speed of every object (N, 2)."""
        out = np.zeros((len(self.objects), 2))
        for i, o in enumerate(self.objects):
            v = self.data.qvel[o.dof : o.dof + 6]
            out[i] = np.linalg.norm(v[:3]), np.linalg.norm(v[3:])
        return out

    def forward(self) -> None:
        mujoco.mj_forward(self.model, self.data)

    def reset(self) -> None:
        """Back to the initial state: arms at home holding still, grippers open, objects at their start poses."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self.model.qpos0
        self.set_arm_q(np.concatenate([np.asarray(a.home, float) for a in self.cell.arms]))
        for k in range(self.n_arms):
            self.set_gripper(k, self.cell.gripper.max_opening, teleport=True)


def build_scene(
    cell: CellSpec | str,
    objects: list[tuple[int, ObjectSpec, np.ndarray]] | None = None,
    config: SceneConfig | None = None,
) -> Scene:
    """Compile the MuJoCo cell (arms at home, grippers open) with ``objects`` = ``(id, spec, T_world_object)``."""
    cell = load_cell(cell)
    cfg = config or SceneConfig()
    objects = list(objects or [])
    spec = build_spec(cell, objects, cfg)
    model = spec.compile()
    data = mujoco.MjData(model)
    arms = []
    for arm in cell.arms:
        p = arm.name + "/"
        jids = np.array([model.joint(p + jn).id for jn in ARM_JOINTS])
        bodies = frozenset(b for b in range(model.nbody) if model.body(b).name.startswith(p))
        arms.append(
            ArmIndex(
                arm.name,
                model.jnt_qposadr[jids].copy(),
                model.jnt_dofadr[jids].copy(),
                jids,
                np.array([model.actuator(f"{p}{jn}/pos").id for jn in ARM_JOINTS]),
                np.array([model.actuator(f"{p}{jn}/vel").id for jn in ARM_JOINTS]),
                model.actuator(f"{p}gripper").id,
                np.array([model.jnt_qposadr[model.joint(p + jn).id] for jn in FINGER_JOINTS]),
                model.site(f"{p}tcp").id,
                bodies,
            )
        )
    objs = []
    for oid, o, _T in objects:
        b = model.body(f"o{oid}/{o.name}").id
        j = model.joint(f"o{oid}/free").id
        geoms = tuple(g for g in range(model.ngeom) if model.geom_bodyid[g] == b)
        objs.append(ObjectIndex(oid, o.name, b, int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j]), geoms))
    env = {model.geom(g).name[4:]: g for g in range(model.ngeom) if model.geom(g).name.startswith("env/")}
    scene = Scene(cell, model, data, arms, objs, cfg, env, spec)
    owner: dict[int, tuple[str, int | None]] = {0: ("env", None)}
    for k, a in enumerate(arms):
        for b in a.body_ids:
            owner[b] = ("arm", k)
    for o in objs:
        owner[o.body] = ("object", o.id)
    scene._body_owner = owner
    scene.reset()
    log.info(
        "scene %s: %d arms, %d objects, %d bodies, %d geoms, dt %.4f s",
        cell.name,
        len(arms),
        len(objs),
        model.nbody,
        model.ngeom,
        cfg.timestep,
    )
    return scene


def scene_from_problem(problem, config: SceneConfig | None = None) -> Scene:
    """The MuJoCo cell of a :class:`~lgp_binpick.problem.Problem` with its objects at their poses."""
    objs = [(o.id, problem.spec(o), o.T_world_object) for o in problem.objects]
    return build_scene(problem.cell, objs, config)
