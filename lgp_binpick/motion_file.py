"""Motion files: planned or executed motions saved for later viewing (``lgp-binpick view --motion FILE``).

A motion file is a NumPy ``.npz`` archive (``np.savez_compressed``, no pickled objects) that holds one or
more labelled :class:`~lgp_binpick.types.JointTrajectory` of one scenario, exactly as they were planned:
the arrays are stored as float64, so a record made from a seed replays bit for bit.

Layout (format version 1):

* ``meta``: a 0-d unicode array holding a JSON object::

      {"format": "lgp_binpick.motion", "version": 1,
       "cell": "panda_dual", "problem": "centred", "seed": 0,
       "nq": 14, "joint_names": ["a0/panda_joint1", ...],   # the composite model's joint order
       "q_rest": [...],                                      # configuration of the arms a trajectory
                                                             #   does not move [rad] (default: home)
       "source": "bench motion", "info": {...},              # free-form provenance
       "trajectories": [{"label": "sampled", "arms": [0, 1],
                         "phases": [["approach", 0.0], ...]}, ...]}

* per trajectory ``i``: ``traj{i}/t`` (K,) [s], ``traj{i}/q`` (K, 7 * len(arms)) [rad],
  ``traj{i}/qd`` [rad/s] and ``traj{i}/qdd`` [rad/s^2].

Save with :func:`save_motion` (what ``bench motion`` and ``clear`` call), read with :func:`load_motion`, and
check against a cell with :meth:`MotionRecord.validate` before showing it: a file made for another cell, with
the wrong joint count or NaNs raises :class:`MotionFileError` naming the file and what is wrong.

From planned rounds: :func:`concatenate_segments` joins the segments of one
:class:`~lgp_binpick.types.RoundPlan` into one trajectory with a phase mark per segment, and
:func:`episode_trajectory` joins the rounds of a whole episode into one all-arm trajectory (idle arms hold
still). For example, in ``clear``::

    record = MotionRecord.from_trajectories(workcell, {"executed": episode_trajectory(workcell, plans)},
                                            problem=problem.name, seed=seed, source="clear")
    save_motion(out / "motion.npz", record)
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.types import JointTrajectory, MotionSegment

log = logging.getLogger(__name__)

FORMAT = "lgp_binpick.motion"
VERSION = 1


class MotionFileError(InvalidInputError):
    """A motion file that cannot be read or does not fit the cell it is shown on (names the file)."""


@dataclass(frozen=True)
class LabelledTrajectory:
    """One trajectory of a motion record.

    Attributes:
        label: what it is (``sampled``, ``optimised``, ``executed``...), unique within a record.
        trajectory: the timed motion of ``trajectory.arms`` [s, rad].
    """

    label: str
    trajectory: JointTrajectory


@dataclass(frozen=True)
class MotionRecord:
    """Labelled trajectories of one scenario (a cell, a problem and its seed).

    Attributes:
        cell: cell name.
        problem: problem name ('' when the motion belongs to no registered problem).
        seed: problem seed.
        joint_names: the composite model's joint names, in ``q`` order.
        trajectories: the motions.
        q_rest: configuration (nq,) of the arms a trajectory does not move [rad]; None for the home pose.
        source: what produced it (``bench motion``, ``clear``, a script name).
        info: free-form JSON-serialisable provenance (planner, timings...).
    """

    cell: str
    problem: str
    seed: int
    joint_names: tuple[str, ...]
    trajectories: tuple[LabelledTrajectory, ...]
    q_rest: np.ndarray | None = None
    source: str = ""
    info: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "joint_names", tuple(str(n) for n in self.joint_names))
        object.__setattr__(self, "trajectories", tuple(self.trajectories))
        labels = [lt.label for lt in self.trajectories]
        if len(set(labels)) != len(labels):
            raise MotionFileError(f"trajectory labels must be unique, got {labels}")
        if self.q_rest is not None:
            q = np.array(self.q_rest, dtype=float).reshape(-1)
            if q.shape[0] != len(self.joint_names) or not np.all(np.isfinite(q)):
                raise MotionFileError(f"q_rest must hold {len(self.joint_names)} finite values, got {q.tolist()}")
            q.setflags(write=False)
            object.__setattr__(self, "q_rest", q)

    @property
    def labels(self) -> list[str]:
        return [lt.label for lt in self.trajectories]

    def trajectory(self, label: str) -> JointTrajectory:
        """The trajectory with this label (:class:`~lgp_binpick.errors.UnknownNameError` lists the valid ones)."""
        for lt in self.trajectories:
            if lt.label == label:
                return lt.trajectory
        from lgp_binpick.errors import UnknownNameError

        raise UnknownNameError("trajectory label", label, self.labels)

    @classmethod
    def from_trajectories(
        cls,
        workcell,
        trajectories: dict[str, JointTrajectory] | Sequence[tuple[str, JointTrajectory]],
        problem: str = "",
        seed: int = 0,
        q_rest=None,
        source: str = "",
        info: dict | None = None,
    ) -> MotionRecord:
        """A record of ``trajectories`` (label -> trajectory) planned on ``workcell`` (a :class:`Workcell`)."""
        items = list(trajectories.items()) if isinstance(trajectories, dict) else list(trajectories)
        rec = cls(
            workcell.name,
            problem,
            int(seed),
            tuple(workcell.joint_names()),
            tuple(LabelledTrajectory(str(k), v) for k, v in items),
            None if q_rest is None else np.asarray(q_rest, float),
            source,
            dict(info or {}),
        )
        rec.validate(workcell)
        return rec

    def validate(self, workcell, where: str = "motion record") -> None:
        """Check that this record fits ``workcell``: same cell, joint names, arm indices and joint counts.

        Raises:
            MotionFileError: naming ``where`` (the file), what differs and what the cell expects.
        """
        if self.cell != workcell.name:
            raise MotionFileError(f"{where}: recorded for cell {self.cell!r}, cannot be shown on cell {workcell.name!r}")
        names = tuple(workcell.joint_names())
        if self.joint_names != names:
            raise MotionFileError(
                f"{where}: {len(self.joint_names)} joints {list(self.joint_names)[:3]}...; cell {workcell.name} has "
                f"{len(names)} joints {list(names)[:3]}..."
            )
        if self.q_rest is not None:
            workcell.check_limits(self.q_rest, what=f"{where}: q_rest")
        if not self.trajectories:
            raise MotionFileError(f"{where}: holds no trajectory")
        for lt in self.trajectories:
            tr = lt.trajectory
            bad = [a for a in tr.arms if not 0 <= a < workcell.n_arms]
            if bad or len(set(tr.arms)) != len(tr.arms):
                raise MotionFileError(
                    f"{where}: trajectory {lt.label!r} moves arms {list(tr.arms)}; cell {workcell.name} has arms "
                    f"0..{workcell.n_arms - 1}"
                )
            if tr.dof != 7 * len(tr.arms):
                raise MotionFileError(f"{where}: trajectory {lt.label!r} has {tr.dof} joints for {len(tr.arms)} arms")


def save_motion(path: str | Path, record: MotionRecord) -> Path:
    """Write ``record`` to ``path`` (``.npz`` appended when missing); returns the path written."""
    p = Path(path)
    if p.suffix != ".npz":
        p = p.with_name(p.name + ".npz")
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "cell": record.cell,
        "problem": record.problem,
        "seed": int(record.seed),
        "nq": len(record.joint_names),
        "joint_names": list(record.joint_names),
        "q_rest": None if record.q_rest is None else [float(x) for x in record.q_rest],
        "source": record.source,
        "info": record.info,
        "trajectories": [
            {"label": lt.label, "arms": list(lt.trajectory.arms), "phases": [[n, float(t)] for n, t in lt.trajectory.phases]}
            for lt in record.trajectories
        ],
    }
    arrays: dict[str, np.ndarray] = {"meta": np.array(json.dumps(meta))}
    for i, lt in enumerate(record.trajectories):
        tr = lt.trajectory
        for name in ("t", "q", "qd", "qdd"):
            arrays[f"traj{i}/{name}"] = np.asarray(getattr(tr, name), dtype=np.float64)
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "wb") as f:
        np.savez_compressed(f, **arrays)
    log.info("saved motion %s: %s", p, ", ".join(record.labels))
    return p


def load_motion(path: str | Path) -> MotionRecord:
    """Read a motion file written by :func:`save_motion`.

    Raises:
        MotionFileError: a missing or unreadable file, another format, missing arrays, NaNs or inconsistent
            shapes (names the file and the trajectory).
    """
    p = Path(path)
    if not p.is_file():
        raise MotionFileError(f"motion file {p} does not exist")
    try:
        z = np.load(p, allow_pickle=False)
    except Exception as exc:
        raise MotionFileError(f"{p}: not a motion file (.npz written by lgp_binpick.motion_file.save_motion): {exc}") from exc
    with z:
        if "meta" not in z.files:
            raise MotionFileError(f"{p}: no 'meta' entry; not a motion file")
        try:
            meta = json.loads(str(z["meta"][()]))
        except json.JSONDecodeError as exc:
            raise MotionFileError(f"{p}: 'meta' is not valid JSON: {exc}") from exc
        if meta.get("format") != FORMAT:
            raise MotionFileError(f"{p}: format {meta.get('format')!r}; expected {FORMAT!r}")
        if int(meta.get("version", -1)) > VERSION:
            raise MotionFileError(f"{p}: format version {meta.get('version')} is newer than this library's {VERSION}")
        for key in ("cell", "joint_names", "trajectories"):
            if key not in meta:
                raise MotionFileError(f"{p}: 'meta' has no {key!r}")
        trajs = []
        for i, tm in enumerate(meta["trajectories"]):
            label = str(tm.get("label", f"traj{i}"))
            arrs = {}
            for name in ("t", "q", "qd", "qdd"):
                key = f"traj{i}/{name}"
                if key not in z.files:
                    raise MotionFileError(f"{p}: trajectory {label!r} has no array {key!r}")
                a = np.asarray(z[key])
                if not np.all(np.isfinite(a)):
                    bad = np.argwhere(~np.isfinite(a))[0].tolist()
                    raise MotionFileError(f"{p}: trajectory {label!r}: {name} holds NaN or infinite values (first at index {bad})")
                arrs[name] = a
            try:
                tr = JointTrajectory(tuple(tm["arms"]), arrs["t"], arrs["q"], arrs["qd"], arrs["qdd"],
                                     tuple((str(n), float(t)) for n, t in tm.get("phases", [])))
            except InvalidInputError as exc:
                raise MotionFileError(f"{p}: trajectory {label!r}: {exc}") from exc
            trajs.append(LabelledTrajectory(label, tr))
    if int(meta.get("nq", len(meta["joint_names"]))) != len(meta["joint_names"]):
        raise MotionFileError(f"{p}: nq = {meta['nq']} but {len(meta['joint_names'])} joint names")
    try:
        return MotionRecord(
            str(meta["cell"]),
            str(meta.get("problem", "")),
            int(meta.get("seed", 0)),
            tuple(meta["joint_names"]),
            tuple(trajs),
            None if meta.get("q_rest") is None else np.asarray(meta["q_rest"], float),
            str(meta.get("source", "")),
            dict(meta.get("info", {})),
        )
    except MotionFileError as exc:
        raise MotionFileError(f"{p}: {exc}") from exc


def concatenate_segments(segments: Sequence[MotionSegment]) -> JointTrajectory:
    """One trajectory from consecutive segments of the same arms, with a phase mark at each segment start.

    Each segment's first sample coincides with the previous segment's last one (a round is continuous), so
    it is dropped; a segment made of one sample (a hold) keeps a 1e-6 s step so times stay increasing.

    Raises:
        InvalidInputError: no segment, or segments of different arms.
    """
    if not segments:
        raise InvalidInputError("concatenate_segments needs at least one segment")
    arms = segments[0].trajectory.arms
    t_parts, q_parts, qd_parts, qdd_parts, phases = [], [], [], [], []
    t0 = 0.0
    for k, seg in enumerate(segments):
        tr = seg.trajectory
        if tr.arms != arms:
            raise InvalidInputError(f"segment {k} ({seg.phase}) moves arms {tr.arms}, segment 0 moves {arms}")
        phases.append((seg.phase, t0))
        start = 1 if k > 0 and len(tr.t) > 1 else 0
        t = tr.t[start:] - tr.t[0] + t0
        if k > 0 and start == 0:
            t = t + 1e-6
        t_parts.append(t)
        q_parts.append(tr.q[start:])
        qd_parts.append(tr.qd[start:])
        qdd_parts.append(tr.qdd[start:])
        t0 = float(t[-1])
    return JointTrajectory(arms, np.concatenate(t_parts), np.concatenate(q_parts), np.concatenate(qd_parts),
                           np.concatenate(qdd_parts), tuple(phases))


def expand_to_arms(workcell, trajectory: JointTrajectory, arms: Sequence[int] | None = None, q_rest=None) -> JointTrajectory:
    """The same motion as a trajectory of ``arms`` (default: all arms of ``workcell``); the arms it does not
    move hold their ``q_rest`` values (default: home) with zero velocity.

    Raises:
        InvalidInputError: ``arms`` does not include every arm the trajectory moves.
    """
    arms = tuple(range(workcell.n_arms)) if arms is None else tuple(int(a) for a in arms)
    missing = [a for a in trajectory.arms if a not in arms]
    if missing:
        raise InvalidInputError(f"expand_to_arms: the trajectory moves arms {missing} that are not among {list(arms)}")
    rest = workcell.check_q(workcell.q_home if q_rest is None else q_rest, "q_rest")
    n = len(trajectory.t)
    q = np.tile(rest[workcell.arm_indices(arms)], (n, 1))
    qd = np.zeros_like(q)
    qdd = np.zeros_like(q)
    for k, a in enumerate(trajectory.arms):
        j = arms.index(a)
        q[:, 7 * j : 7 * j + 7] = trajectory.q[:, 7 * k : 7 * k + 7]
        qd[:, 7 * j : 7 * j + 7] = trajectory.qd[:, 7 * k : 7 * k + 7]
        qdd[:, 7 * j : 7 * j + 7] = trajectory.qdd[:, 7 * k : 7 * k + 7]
    return JointTrajectory(arms, trajectory.t, q, qd, qdd, trajectory.phases)


def episode_trajectory(workcell, rounds: Sequence, q_rest=None) -> JointTrajectory:
    """One all-arm trajectory of consecutive :class:`~lgp_binpick.types.RoundPlan` (what ``clear`` plans):
    each round's segments in order, the idle arms of a round holding still, phases named
    ``round{i}/{phase}``. The idle arms hold ``q_rest`` (default: home) in the first round and their last
    position afterwards.

    Raises:
        InvalidInputError: no round or a round without segments.
    """
    if not rounds:
        raise InvalidInputError("episode_trajectory needs at least one round")
    rest = np.array(workcell.check_q(workcell.q_home if q_rest is None else q_rest, "q_rest"), copy=True)
    segs = []
    for i, plan in enumerate(rounds):
        if not plan.segments:
            raise InvalidInputError(f"round {i} has no segments")
        for seg in plan.segments:
            full = expand_to_arms(workcell, seg.trajectory, None, rest)
            segs.append(MotionSegment(f"round{i}/{seg.phase}", full))
            rest = full.q[-1].copy()
    return concatenate_segments(segs)
