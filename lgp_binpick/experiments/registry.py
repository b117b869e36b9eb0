"""The paper's experiments (IMAPIP, Sec. V) as a registry: name -> the arms it runs and what it measures.

An *arm* of an experiment is one policy with its settings on one problem (:class:`Arm`); an experiment
(:class:`Experiment`) is a tuple of arms, each run on bins ``0 .. B-1`` (problem seeds) for trials
``0 .. T-1`` (policy seeds, :func:`~lgp_binpick.seeds.episode_seed`) by :mod:`lgp_binpick.experiments.runner`.

* ``centred``: split space, kinematic feasibility and sequential on centred bins (Fig. 2 left: mean
  successful picks over grasp rounds with 95 % confidence bands).
* ``excentred``: split space and kinematic feasibility on excentred bins (Fig. 2 centre-left).
* ``policies``: grasp rounds to clear the bins for every geometry-aware policy, ours included.
* ``four-arm``: one round on the four-arm problem: success rate and task / motion cycle times (Table I).
* ``robot-usage``: share of rounds with one and with two robots, split space and kinematic feasibility,
  centred and excentred (Table II).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from lgp_binpick.errors import InvalidInputError, UnknownNameError


@dataclass(frozen=True)
class Arm:
    """One arm of an experiment: a policy on a problem (``key`` names it in results.json).

    ``params`` are passed to the problem factory, ``action_space`` overrides fields of
    :class:`~lgp_binpick.task.ActionSpaceConfig` (e.g. ``configuration_variants``), ``pipeline`` those of
    :class:`~lgp_binpick.pipeline.PipelineConfig` (e.g. ``tilt_grasps``)."""

    key: str
    policy: str
    problem: str
    max_rounds: int = 40
    params: tuple[tuple[str, float | str], ...] = ()
    action_space: tuple[tuple[str, float | int | bool], ...] = ()
    pipeline: tuple[tuple[str, float | int | bool], ...] = ()


#: variants a policy name may carry after it, ``quality/stagger/tilt``: the fields of
#: :class:`~lgp_binpick.task.ActionSpaceConfig` (``action_space``) or of
#: :class:`~lgp_binpick.pipeline.PipelineConfig` (``pipeline``) each sets
VARIANTS: dict[str, tuple[tuple[str, str, object], ...]] = {
    "stagger": (("action_space", "stagger", True),),
    "tilt": (("pipeline", "tilt_grasps", True),),
    # with /tilt: the surface's plane fitted to a strip along the object (15 mm each way along it, 3 mm
    # across), not to the 8 mm disk, so that a handle rolled onto its edge is approached along its face's normal
    "strip": (("pipeline", "tilt_window", (0.015, 0.003)),),
    "carry": (("pipeline", "carry_capsule", (0.22, 0.025)),),
    "seen": (("pipeline", "carry_from_image", True),),
    # a capsule that collides where the transfer starts shrunk until it does not
    "fit": (("pipeline", "fit_carried", True),),
    "width": (("pipeline", "width_from_image", True),),
    "touch": (("pipeline", "touching_same_wave", True),),
    # a second image before the second wave of a staggered round; moved grasps re-detected, the rest re-planned
    "look": (("pipeline", "second_look", True),),
    # which object a detection is on read from the depth image's segments, not from 4 cm clusters
    "segment": (("pipeline", "segment_objects", True),),
    # principal-axis grasps on the depth image's regions in rounds where the detector's give nothing to execute
    "segfall": (("pipeline", "segment_fallback", True),),
    # two arms only on grasps with the floor seen between them (not the two ends of one object)
    "apart": (("pipeline", "floor_between", True),),
    # no grasp whose fingers would close through a bin wall (a finger that came down beyond it)
    "close": (("action_space", "check_closing", True),),
    # half the quality for detections whose finger pads would not come down on seen floor
    "floor": (("pipeline", "off_floor_quality", 0.5),),
    # fingers opened 2 cm or 1 cm wider than the object (not 3 cm) where the image shows a neighbour or wall
    "narrow": (("pipeline", "narrow_openings", (0.02, 0.01)),),
    # in a round with nothing to grasp, an object lying along a bin wall pushed off it by one end
    "push": (("pipeline", "wall_push", True),),
    # no grasp within 2 cm of one that failed in the round before (the default since it was measured:
    # /avoid names it explicitly, /noavoid turns it off, as the README's earlier tables ran)
    "avoid": (("pipeline", "failed_radius", 0.02),),
    "noavoid": (("pipeline", "failed_radius", 0.0),),
    # the lift and the transfer timed at a quarter of the joint limits (not half): a pinched object swings
    # about the closing axis under the hand's acceleration
    "gentle": (("pipeline", "carry_speed", 0.25),),
    # grasps far from their object's seen centre of mass ranked down: quality / (1 + (lever / 5 cm)^2)
    "balance": (("pipeline", "balance_length", 0.05),),
    # the OMPL queries search at the round's own 0.05 rad (their paths re-checked at the planner's 0.02 rad)
    "coarse": (("pipeline", "sampling_resolution", 0.05),),
    # the arms kept 1 mm off the bin and tray walls in the planning checks (not touching allowed)
    "wallmargin": (("pipeline", "wall_margin", 0.001),),
    # more of the policy's ranked actions go to the planner before the sequential fallback
    "retry": (("pipeline", "max_actions", 8), ("pipeline", "max_attempts", 8)),
}


def variant_fields(name: str) -> tuple[str, tuple, tuple]:
    """``policy/variant/...`` (:data:`VARIANTS`) as (policy, action-space fields, pipeline fields), the
    fields as ``(name, value)`` pairs.

    Raises:
        UnknownNameError: a variant that is not in :data:`VARIANTS` (lists the valid ones).
    """
    base, *variants = name.split("/")
    fields: dict[str, list] = {"action_space": [], "pipeline": []}
    for v in variants:
        if v not in VARIANTS:
            raise UnknownNameError("policy variant", v, VARIANTS)
        for where, field_name, value in VARIANTS[v]:
            fields[where].append((field_name, value))
    return base, tuple(fields["action_space"]), tuple(fields["pipeline"])


def variant_arm(name: str, problem: str, max_rounds: int = 40, params: tuple = (), key: str | None = None) -> Arm:
    """The arm ``policy/variant/...`` (:func:`variant_fields`) on ``problem``, keyed ``key`` (default ``name``).

    Raises:
        UnknownNameError: a variant that is not in :data:`VARIANTS` (lists the valid ones).
    """
    base, action_space, pipeline = variant_fields(name)
    return Arm(name if key is None else key, base, problem, max_rounds=max_rounds, params=params,
               action_space=action_space, pipeline=pipeline)


@dataclass(frozen=True)
class Experiment:
    """One of the paper's experiments.

    Attributes:
        name: its name on the command line (``lgp-binpick experiment NAME``).
        summary: what it measures, one line (``--help`` prints it).
        arms: the arms it runs by default, keyed in results.json by :attr:`Arm.key`.
        policy_problem: the problem ``--policies`` runs other policies on (None: its arms are fixed pairs of
            policy and placement, ``--policies`` does not apply).
        max_rounds: the round limit of those ``--policies`` arms [-].
    """

    name: str
    summary: str
    arms: tuple[Arm, ...]
    policy_problem: str | None = None
    max_rounds: int = 40


def _experiments(*experiments: Experiment) -> dict[str, Experiment]:
    return {e.name: e for e in experiments}


#: the paper's experiments by name
EXPERIMENTS: dict[str, Experiment] = _experiments(
    Experiment("centred", "split space, kinematic feasibility and sequential on centred bins (Fig. 2 left)",
               (Arm("split_space", "split_space", "centred"), Arm("kinematic", "kinematic", "centred"),
                Arm("sequential", "sequential", "centred")), policy_problem="centred"),
    Experiment("excentred", "split space and kinematic feasibility on excentred bins (Fig. 2 centre-left)",
               (Arm("split_space", "split_space", "excentred"), Arm("kinematic", "kinematic", "excentred")),
               policy_problem="excentred"),
    Experiment("policies", "grasp rounds to clear the centred bins for every geometry-aware policy",
               tuple(Arm(p, p, "centred") for p in ("kinematic", "distance", "quality", "weighted", "clearance",
                                                     "kinematic_search", "joint_quality")), policy_problem="centred"),
    # simultaneous only (the paper's setting), then with staggered joint actions allowed (ours)
    Experiment("four-arm", "one round on four arms: grasp success and task / motion planning times (Table I)",
               (*(variant_arm(n, "four_arm", max_rounds=1) for n in (
                   "kinematic", "kinematic_search", "kinematic/stagger", "kinematic_search/stagger")),
                variant_arm("kinematic_search/stagger", "four_arm", max_rounds=1, params=(("layout", "centre"),),
                            key="kinematic_search/stagger/centre"),
                *(variant_arm(n, "four_arm", max_rounds=1) for n in (
                    "quality/stagger", "quality/stagger/tilt", "quality/stagger/tilt/carry/seen/look/fit"))),
               policy_problem="four_arm", max_rounds=1),
    Experiment("robot-usage", "share of rounds with one and with two robots, centred and excentred (Table II)",
               (Arm("centred/split_space", "split_space", "centred"), Arm("centred/kinematic", "kinematic", "centred"),
                Arm("excentred/split_space", "split_space", "excentred"),
                Arm("excentred/kinematic", "kinematic", "excentred"))),
)


def get_experiment(name: str) -> Experiment:
    """The registered experiment ``name``.

    Raises:
        UnknownNameError: no experiment of that name (lists the valid ones).
    """
    if name not in EXPERIMENTS:
        raise UnknownNameError("experiment", name, EXPERIMENTS)
    return EXPERIMENTS[name]


def experiment_arms(name: str, policies: Sequence[str] | None = None) -> tuple[Arm, ...]:
    """The arms of experiment ``name``: its own, or those named in ``policies``: an arm of the experiment by
    its key (``kinematic_search/stagger/centre``), or any registered policy on the experiment's problem,
    optionally with :data:`VARIANTS` after it (:func:`variant_arm`; e.g. ``kinematic/stagger``: joint
    actions may run in two waves). The sequential baseline is not added: name it to get the ``vs
    sequential`` column."""
    exp = get_experiment(name)
    if not policies:
        return exp.arms
    if exp.policy_problem is None:
        valid = ", ".join(e.name for e in EXPERIMENTS.values() if e.policy_problem is not None)
        raise InvalidInputError(f"--policies applies to the experiments {valid}, not {name!r} "
                                f"(its arms are fixed pairs of policy and placement)")
    from lgp_binpick.task import policy_names

    own = {a.key: a for a in exp.arms}
    if len(set(policies)) != len(policies):
        raise InvalidInputError(f"--policies names a policy twice: {list(policies)}")
    problem, max_rounds = exp.policy_problem, exp.max_rounds
    out = []
    for pol in policies:
        if pol in own:
            out.append(own[pol])
            continue
        if pol.split("/")[0] not in policy_names():
            raise UnknownNameError("policy or arm", pol, sorted(set(policy_names()) | set(own)))
        out.append(variant_arm(pol, problem, max_rounds=max_rounds))
    return tuple(out)


#: the paper's numbers (IMAPIP, Sec. V and Tables I-II)
PAPER = {
    "centred": "two arms (split space or kinematic feasibility) pick about 28 % faster than sequential; kinematic slightly better than split space",
    "excentred": "kinematic feasibility about 31 % better than split space",
    "policies": {"kinematic": 86, "distance": 88, "quality": 88},
    "four-arm": {"success_rate": 0.895, "task_ms": 546.9, "motion_ms": 59.1, "cycle_ms": 605.0},
    "robot-usage": {"centred/split_space": (34.4, 65.6), "centred/kinematic": (37.0, 63.0),
                    "excentred/split_space": (59.4, 40.6), "excentred/kinematic": (38.6, 61.4)},
}
