"""The loop's records: what one round and one episode decided and what the simulator saw.

:class:`RoundRecord` (one round), :class:`EpisodeRecord` (a whole bin, the ``clear --json`` output contract,
with its :meth:`~EpisodeRecord.fingerprint`), and what a world reports of one round's execution
(:class:`ExecutionOutcome`, its contacts :class:`Collision`). :data:`FINAL_STATES` names what became of each
object, :data:`DECISION_FIELDS` the fields of a round that the fingerprint covers. A record is written and read
back with :meth:`EpisodeRecord.to_json` / :meth:`EpisodeRecord.from_json`.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, fields
from enum import StrEnum

import numpy as np

from lgp_binpick.errors import InvalidInputError


@dataclass(frozen=True)
class Collision:
    """A contact between two arms, or an arm and the table / bin, or of a carried object, during execution.

    Attributes:
        time: since the start of the round [s]; body1, body2: names.
        phase: the plan's phase at first contact ('' where the world does not tell).
    """

    time: float
    body1: str
    body2: str
    phase: str = ""


@dataclass(frozen=True)
class ExecutionOutcome:
    """What the executor saw in one round.

    Attributes:
        success: per active arm, whether its object was lifted and released in its drop zone.
        picked: ids of the objects delivered.
        collisions: contacts between arms or arm and environment.
        carried_contacts: contacts of a carried object (lifted, not yet released) with another arm, another
            carried object, or the world but its own tray (``carried_object``,
            :class:`~lgp_binpick.sim.executor.Contact`); empty if the world does not tell.
        duration: simulated time of the round [s].
        wall_s: wall-clock time the execution took [s].
        lifted: per active arm, whether its object rose between the fingers (a failed pick that lifted
            lost the object afterwards); empty if the world does not tell.
        elsewhere: objects neither in the bin nor in a drop zone after the round (knocked out, dropped in
            transit or beside a zone, or still held), counted over the whole episode [-].
        lost_phase: per active arm whose object was lifted and not delivered, the phase in which it left the
            fingers before the release (None: it was released and did not come to rest in the zone); empty
            if the world does not tell (:attr:`~lgp_binpick.sim.executor.ArmOutcome.lost_phase`).
        aimed_at, closed_on, touched_open, failure: per active arm, what the simulator saw of its grasp
            (:class:`~lgp_binpick.sim.executor.ArmOutcome`: the object it was aimed at, those between the
            fingers when they had closed, those the open fingers touched on the way down, and why a failed
            pick failed); empty if the world does not tell.
        index: the world's number of this round (its executions, from 0) [-].
        pending: the release is judged later (``ExecutionConfig.defer_release``): ``success`` is False and
            ``picked`` empty until then; ``lifted``, ``lost_phase``, ``closed_on``, ``touched_open`` and
            ``aimed_at`` are what the round saw (the gripper's knowledge: an object ``lifted`` with no
            ``lost_phase`` was held to the open command), ``failure`` None for every arm.
        judged: the outcomes of earlier rounds whose pending release was judged during this round's
            execution (each with that round's ``index``; its ``collisions`` and ``duration`` are those of a
            final settle, :meth:`~lgp_binpick.loop.world.World.finish`, and empty / 0 otherwise).
    """

    success: dict[int, bool]
    picked: tuple[int, ...]
    collisions: tuple[Collision, ...] = ()
    duration: float = 0.0
    wall_s: float = 0.0
    lifted: dict[int, bool] = field(default_factory=dict)
    elsewhere: int = 0
    lost_phase: dict[int, str | None] = field(default_factory=dict)
    aimed_at: dict[int, int | None] = field(default_factory=dict)
    closed_on: dict[int, tuple[int, ...]] = field(default_factory=dict)
    touched_open: dict[int, tuple[int, ...]] = field(default_factory=dict)
    failure: dict[int, str | None] = field(default_factory=dict)
    index: int = -1
    pending: bool = False
    judged: tuple[ExecutionOutcome, ...] = ()
    carried_contacts: tuple[Collision, ...] = ()


#: when a round's release was judged (:attr:`RoundRecord.release`)
RELEASE_STATES = ("settled", "pending", "next_round", "final_settle")

#: round statuses in which an arm moved (the others: ``no_grasp``, ``planning_failed``)
MOVED = ("executed", "pushed")


@dataclass(frozen=True)
class RoundRecord:
    """One round of the loop.

    Attributes:
        index: round number [-].
        status: ``executed``, ``no_grasp`` (no reachable grasp), ``planning_failed``, ``pushed`` (an arm
            pushed an object off a bin wall, ``PipelineConfig.task.wall_push``; ``arms`` names it, nothing was
            grasped).
        arms: robots used [-].
        objects: per used arm, the object id of its grasp (None if unknown).
        success: per used arm, success of its pick.
        lifted: per used arm, whether it lifted its object (True with success False: lost after the lift);
            empty if the world does not tell.
        lost_phase: per used arm, for an object lost after the lift the phase in which it left the fingers
            (None otherwise, and where it left them only at the release); empty if the world does not tell.
        aimed_at, closed_on, touched_open, failure: per used arm, the simulator's view of its grasp (see
            :class:`ExecutionOutcome`); ``failure`` is one of
            :data:`~lgp_binpick.sim.executor.FAILURE_KINDS`, ``put_back`` (the lift check put the round back:
            :attr:`lifted_along`), or None for a success. Empty if the world does not tell.
        openings: per used arm, the finger opening [m] its hand came down with
            (:func:`~lgp_binpick.task.actions.grasp_opening`: the grasp's own, or its width + 3 cm).
        widths: per used arm, its grasp's width [m] (an opening narrower than width + 3 cm was narrowed,
            ``PipelineConfig.perception.narrow_openings``).
        qualities: per used arm, its grasp's quality (the detector's score, scaled by the pipeline's rules).
        poses: per used arm, its grasp as (x, y, z [m], yaw [rad], tilt [rad]): the TCP position, the
            closing direction about the approach axis and the approach's angle from straight down.
        picked: object ids delivered.
        origins: per used arm, where its grasp's object lay: ``bin`` (the grasp point over the bin's floor) or
            ``table`` (beside the bin, ``PipelineConfig.perception.table_margin``).
        fell_back: the sequential fallback was used.
        grasps: grasps proposed; candidates: reachable grasps per arm.
        task_ms: task planning (action space + policy) [ms]; ik_ms: of which IK [ms].
        motion_ms: motion planning of all attempts [ms]; motion_stages_ms: the planned action's split by stage.
        perception_ms: grasp proposal [ms].
        cycle_cpu_ms: CPU time of this thread for task and motion planning [ms] (wall-clock times grow with
            the machine's load; this does not).
        exec_s: simulated execution time of the round [s]: its segments and the executor's settle; with
            ``ExecutionConfig.defer_release`` the segments only (the settle overlaps the next round), except
            in the episode's last round, whose release is judged in a final settle that ``exec_s`` includes.
        collisions: the contacts the world saw between arms, or an arm and the table / bin (time since the
            round's start [s] and the two bodies, :class:`Collision`), and, with ``defer_release``, between an
            arm and an object an earlier round released that was still settling; attempts: planner attempts
            (arms, status).
        carried_contacts: the contacts the world saw of a carried object (held, lifted, not yet released)
            with another arm, another carried object, or the table / a bin wall / another arm's tray
            (:class:`Collision`, with the phase). Apart from ``collisions`` (and outside the fingerprint, which
            they do not change: they come from the same simulation) because goals that put an object down or
            hand it over make such contacts on purpose; every one of them is unreported (the planning checks
            model no carried object, unless ``motion.carry_capsule`` / ``carry_from_image``, and never two carried
            objects against each other). ``bench throughput`` counts them as ``carried_contacts``.
        in_bin: objects left in the bin after the round.
        elsewhere: objects neither in the bin nor in a drop zone after the round, over the episode so far.
        delays: per used arm, phases its pick started late in a staggered round (empty: simultaneous).
        looked: the bin was observed again before the second wave (``PipelineConfig.perception.second_look.enabled``).
        revised: the arms whose grasp that second look replaced.
        revise_ms: task and motion planning of that replacement [ms] (part of :attr:`cycle_ms`; the second
            image's detection is in ``perception_ms``).
        segment_grasps: principal-axis grasps added because the detector's gave nothing to execute
            (``PipelineConfig.perception.segment_fallback``; 0: none were needed or proposed).
        hidden_ms: the part of this round's perception, task and motion planning that ran while the round
            before executed (``PipelineConfig.execution.overlap``): at most the execution time left after the
            instant its depth image was taken [ms] (0 without overlap); :attr:`critical_ms` the rest.
        capped: OMPL queries of the round stopped by the wall-clock cap instead of their budget
            (``PipelineConfig.motion.sampling_time_limit``; 0 normally): a round with some may not reproduce.
        release: when the simulator judged the round's release (where each released object came to rest):
            ``settled`` (after the round's own settle, before the next round: the default), ``pending`` (not
            yet: ``success`` all False, ``picked`` empty, ``failure`` None; ``ExecutionConfig.defer_release``),
            ``next_round`` (during a later round's execution, once the settle time had passed) or
            ``final_settle`` (in the settle at the episode's end, before the arms go home). A record the loop
            returns is ``pending`` until then; the episode's record holds the judged one.
        lifted_along: per used arm, the objects it lifted along with its own, where the check at the end of the
            lift found any (``PipelineConfig.execution.lift_check``): the round was then put back, the
            ``failure`` of every arm that had lifted its object ``put_back`` (an arm that lifted nothing keeps
            its own); empty otherwise.
    """

    # the round and its joint action (task)
    index: int
    status: str
    arms: tuple[int, ...] = ()
    objects: tuple[int | None, ...] = ()
    # what the simulator saw of each arm's grasp (execution)
    success: tuple[bool, ...] = ()
    lifted: tuple[bool, ...] = ()
    lost_phase: tuple[str | None, ...] = ()
    aimed_at: tuple[int | None, ...] = ()
    closed_on: tuple[tuple[int, ...], ...] = ()
    touched_open: tuple[tuple[int, ...], ...] = ()
    failure: tuple[str | None, ...] = ()
    # the grasps themselves (perception)
    openings: tuple[float, ...] = ()
    widths: tuple[float, ...] = ()
    qualities: tuple[float, ...] = ()
    poses: tuple[tuple[float, float, float, float, float], ...] = ()
    origins: tuple[str, ...] = ()
    # the outcome, and how the task level got there
    picked: tuple[int, ...] = ()
    fell_back: bool = False
    grasps: int = 0
    candidates: tuple[int, ...] = ()
    # timings, outside the fingerprint
    task_ms: float = 0.0
    ik_ms: float = 0.0
    motion_ms: float = 0.0
    motion_stages_ms: dict = field(default_factory=dict)
    perception_ms: float = 0.0
    cycle_cpu_ms: float = 0.0
    exec_s: float = 0.0
    # execution and the motion level's attempts
    collisions: tuple[Collision, ...] = ()
    carried_contacts: tuple[Collision, ...] = ()
    attempts: tuple[tuple[tuple[int, ...], str], ...] = ()
    in_bin: int = 0
    elsewhere: int = 0
    # staggered rounds, the second look, fallbacks and caps
    delays: tuple[int, ...] = ()
    looked: bool = False
    revised: tuple[int, ...] = ()
    revise_ms: float = 0.0
    segment_grasps: int = 0
    capped: int = 0
    hidden_ms: float = 0.0
    release: str = "settled"
    lifted_along: tuple[tuple[int, ...], ...] = ()

    @property
    def held(self) -> tuple[int, ...]:
        """The arms whose object the gripper held until the open command (lifted, never lost before): what a
        cell knows of the round before its release is judged."""
        if not self.lifted:
            return ()
        lost = self.lost_phase or (None,) * len(self.arms)
        return tuple(k for k, up, ph in zip(self.arms, self.lifted, lost, strict=False) if up and ph is None)

    @property
    def cycle_ms(self) -> float:
        """Task and motion planning of the round [ms], the second look's re-planning included."""
        return self.task_ms + self.motion_ms + self.revise_ms

    @property
    def critical_ms(self) -> float:
        """The round's perception, task and motion planning on the critical path [ms]: all of it less the
        :attr:`hidden_ms` that ran during the round before."""
        return max(0.0, self.perception_ms + self.cycle_ms - self.hidden_ms)

    def to_json(self) -> str:
        """The round as JSON text, every field (timings included); :meth:`from_json` reads it back to an equal
        record."""
        return json.dumps(asdict(self), default=_json_default)

    @classmethod
    def from_json(cls, text: str) -> RoundRecord:
        """The round that :meth:`to_json` wrote.

        Raises:
            InvalidInputError: text that is not a round's JSON (named: the unknown or missing fields).
        """
        return cls._from_data(json.loads(text))

    @classmethod
    def _from_data(cls, data: dict) -> RoundRecord:
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown or not isinstance(data.get("index"), int) or "status" not in data:
            raise InvalidInputError(f"not a RoundRecord: unknown fields {unknown}, or no index / status; "
                                    f"the fields: {', '.join(names)}")
        kw = {k: _as_tuples(v) for k, v in data.items()
              if k not in ("collisions", "carried_contacts", "motion_stages_ms")}
        for key in ("collisions", "carried_contacts"):
            kw[key] = tuple(Collision(**c) for c in data.get(key, ()))
        kw["motion_stages_ms"] = dict(data.get("motion_stages_ms", {}))
        return cls(**kw)


def _json_default(x):
    """JSON form of the record's numpy scalars, arrays and enums (for :meth:`EpisodeRecord.fingerprint`)."""
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, StrEnum):
        return str(x)
    raise TypeError(f"not JSON-serialisable in a record: {type(x).__name__}")


def _as_tuples(x):
    """JSON's lists as the records' tuples, nested ones included."""
    return tuple(_as_tuples(v) for v in x) if isinstance(x, list) else x


#: the ``format`` tag of :meth:`EpisodeRecord.to_json`
RECORD_FORMAT = "lgp_binpick.EpisodeRecord/1"

#: what became of each object at the end of an episode (:attr:`EpisodeRecord.final`): ``picked`` (delivered to a
#: drop zone by a pick the simulator confirmed), ``carried`` (in a drop zone without a pick of its own: carried
#: along with another object or pushed in), ``in_bin`` (left in the bin), ``elsewhere`` (dropped beside a zone,
#: knocked out of the bin, or still held); every object is in exactly one of them
FINAL_STATES = ("picked", "carried", "in_bin", "elsewhere")

#: the fields of a round that the fingerprint covers (:meth:`EpisodeRecord.fingerprint`): what was decided and
#: what happened, never how long it took
DECISION_FIELDS = ("index", "status", "arms", "objects", "poses", "openings", "success", "lifted", "picked",
                   "failure", "delays", "revised")


@dataclass
class EpisodeRecord:
    """A whole bin (the ``clear --json`` output contract).

    Attributes:
        cell, problem, policy, seed, objects, grasps_source, planner, executor: what ran [-].
        rounds_detail: every round, those in which nothing moved included (``idle_rounds``).
        stop_reason: ``bin_empty`` (nothing left in the bin, nor on the table beside it where the loop clears a
            strip there, ``PerceptionConfig.table_margin``), ``no_grasp``, ``no_progress`` or ``max_rounds``.
        wall_s: wall-clock time of the episode [s] (a timing, outside the fingerprint).
        left: why each object left in the bin was not picked (:meth:`Pipeline.left_reasons`).
        final: per object id, its state at the end (one of :data:`FINAL_STATES`).
        home_s: simulated time of the arms' return home at the end of the episode [s] (from their park poses,
            ``PipelineConfig.motion.park``; 0 when every arm ended at home).
        home_collisions: the contacts the world saw in that return (:class:`Collision`).
        final_positions: per object id, its position at the end, rounded to a millimetre [m] (None where the
            world does not tell, e.g. the kinematic world's delivered objects).
    """

    cell: str
    problem: str
    policy: str
    seed: int
    objects: int
    grasps_source: str = "oracle"
    planner: str = "linear"
    executor: str = "kinematic"
    rounds_detail: list[RoundRecord] = field(default_factory=list)
    stop_reason: str = ""
    wall_s: float = 0.0
    left: dict = field(default_factory=dict)
    final: dict[int, str] = field(default_factory=dict)
    final_positions: dict[int, tuple[float, float, float] | None] = field(default_factory=dict)
    home_s: float = 0.0
    home_collisions: tuple = ()

    @property
    def executed(self) -> list[RoundRecord]:
        """The grasp rounds executed."""
        return [r for r in self.rounds_detail if r.status == "executed"]

    @property
    def moved(self) -> list[RoundRecord]:
        """The rounds in which an arm moved: grasp rounds and push rounds (``PipelineConfig.task.wall_push``)."""
        return [r for r in self.rounds_detail if r.status in MOVED]

    @property
    def picked(self) -> int:
        return sum(len(r.picked) for r in self.rounds_detail)

    @property
    def rounds(self) -> int:
        """Rounds executed [-]: grasp rounds, and push rounds where there were any."""
        return len(self.moved)

    @property
    def idle_rounds(self) -> int:
        """Rounds in which no arm moved (``no_grasp``, ``planning_failed``) [-]: ``rounds + idle_rounds`` is the
        length of :attr:`rounds_detail`."""
        return len(self.rounds_detail) - self.rounds

    @property
    def final_counts(self) -> dict[str, int]:
        """How many objects ended in each of :data:`FINAL_STATES` (they add up to :attr:`objects`)."""
        vals = list(self.final.values())
        return {k: vals.count(k) for k in FINAL_STATES}

    def summary(self) -> str:
        """One line that tells the episode in the record's own counts, e.g. ``picked 8/10 in 5 rounds (2 idle);
        final: 8 picked, 1 carried, 1 in_bin, 0 elsewhere; ...``; the final counts add up to the objects. Its
        collisions are the arms' (:attr:`collisions`), told apart from the carried objects' contacts
        (:attr:`carried_contacts`)."""
        c = self.final_counts
        final = ", ".join(f"{c[k]} {k}" for k in FINAL_STATES)
        return (f"picked {self.picked}/{self.objects} in {self.rounds} rounds ({self.idle_rounds} idle); final: {final}; "
                f"{self.grasp_attempts} grasp attempts, {self.collisions} collisions, {self.carried_contacts} carried-object "
                f"contacts; {self.stop_reason}; "
                f"fingerprint {self.fingerprint()}")

    def fingerprint(self) -> str:
        """A hash of the record's decisions and outcomes, for comparing runs with one ``diff``.

        It covers what the loop decided and what happened — per round the fields of :data:`DECISION_FIELDS`
        and the bodies of every contact; the stop reason; every object's final state and position (rounded to a
        millimetre) — and no timing (wall-clock, planning or simulated durations). The same seed gives the same
        fingerprint on any machine; a different fingerprint means a different episode.
        """
        rounds = []
        for r in self.rounds_detail:
            d = {k: getattr(r, k) for k in DECISION_FIELDS}
            d["collisions"] = sorted((c.body1, c.body2) for c in r.collisions)
            rounds.append(d)
        data = {"cell": self.cell, "problem": self.problem, "policy": self.policy, "seed": self.seed,
                "objects": self.objects, "grasps": self.grasps_source, "planner": self.planner,
                "executor": self.executor, "rounds": rounds, "stop_reason": self.stop_reason,
                "final": sorted((int(k), v) for k, v in self.final.items()),
                "final_positions": sorted((int(k), v) for k, v in self.final_positions.items())}
        text = json.dumps(data, sort_keys=True, default=_json_default, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def grasp_attempts(self) -> int:
        return sum(len(r.arms) for r in self.executed)

    @property
    def collisions(self) -> int:
        """The arms' contacts the world saw over the episode [-] (each with its bodies and time in its round; the
        carried objects' are :attr:`carried_contacts`)."""
        return sum(len(r.collisions) for r in self.rounds_detail)

    @property
    def carried_contacts(self) -> int:
        """Contacts of carried objects over the episode [-] (:attr:`RoundRecord.carried_contacts`)."""
        return sum(len(r.carried_contacts) for r in self.rounds_detail)

    @property
    def cleared(self) -> bool:
        return self.picked == self.objects

    def to_json(self) -> str:
        """The whole record as JSON text: every field of the episode and of each of its rounds (timings
        included), unlike :meth:`to_dict`'s summary; :meth:`from_json` reads it back to an equal record, with
        the same :meth:`fingerprint`."""
        return json.dumps({"format": RECORD_FORMAT, **asdict(self)}, default=_json_default)

    @classmethod
    def from_json(cls, text: str) -> EpisodeRecord:
        """The record that :meth:`to_json` wrote.

        Raises:
            InvalidInputError: text that is not such a record (another ``format``, unknown fields), named.
        """
        data = json.loads(text)
        if not isinstance(data, dict) or data.get("format") != RECORD_FORMAT:
            raise InvalidInputError(f"not an episode record of format {RECORD_FORMAT!r} (EpisodeRecord.to_json): "
                                    f"format {data.get('format') if isinstance(data, dict) else None!r}")
        data = {k: v for k, v in data.items() if k != "format"}
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise InvalidInputError(f"unknown fields {unknown} of an EpisodeRecord; the fields: {', '.join(names)}")
        data["rounds_detail"] = [RoundRecord._from_data(r) for r in data.get("rounds_detail", [])]
        data["home_collisions"] = tuple(Collision(**c) for c in data.get("home_collisions", ()))
        for key in ("left", "final", "final_positions"):
            data[key] = {int(k): _as_tuples(v) for k, v in data.get(key, {}).items()}
        return cls(**data)

    def to_dict(self, timings: bool = True) -> dict:
        """The record as JSON-ready data; ``timings=False`` drops wall-clock times (for comparisons)."""
        rd = []
        for r in self.rounds_detail:
            d = asdict(r)
            d["cycle_ms"] = r.cycle_ms
            if not timings:
                for k in ("task_ms", "ik_ms", "motion_ms", "motion_stages_ms", "perception_ms", "cycle_ms", "cycle_cpu_ms", "revise_ms",
                          "hidden_ms"):
                    d.pop(k)
            rd.append(d)
        out = {
            "cell": self.cell, "problem": self.problem, "policy": self.policy, "seed": self.seed,
            "objects": self.objects, "picked": self.picked, "rounds": self.rounds,
            "idle_rounds": self.idle_rounds,
            "grasp_attempts": self.grasp_attempts, "collisions": self.collisions,
            "carried_contacts": self.carried_contacts, "cleared": self.cleared,
            "final": self.final_counts,
            "final_objects": {str(k): {"state": self.final[k], "position": self.final_positions.get(k)}
                              for k in sorted(self.final)},
            "fingerprint": self.fingerprint(),
            "stop_reason": self.stop_reason, "left_in_bin": {str(k): v for k, v in sorted(self.left.items())},
            "grasps_source": self.grasps_source, "planner": self.planner,
            "executor": self.executor,
            "exec_s": [r.exec_s for r in self.moved],
            "home_s": self.home_s, "home_collisions": [asdict(c) for c in self.home_collisions],
            "capped": sum(r.capped for r in self.rounds_detail),
            "rounds_detail": rd,
        }
        if timings:
            out["task_ms"] = [round(r.task_ms, 3) for r in self.executed]
            out["motion_ms"] = [round(r.motion_ms, 3) for r in self.executed]
            out["wall_s"] = round(self.wall_s, 3)
        return out
