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
from lgp_binpick.experiments.presets import split_policy


@dataclass(frozen=True)
class Arm:
    """One arm of an experiment: a policy with presets on a problem (``key`` names it in results.json).

    Attributes:
        key: its name in results.json and fingerprints.txt (``quality/stagger/tilt``).
        policy: the task policy (:func:`~lgp_binpick.task.policy_names`).
        problem: the problem it runs on (``centred``, ``four_arm``...).
        max_rounds: its round limit per bin [-] (``--max-rounds`` overrides it).
        params: keyword arguments of the problem factory (``(("layout", "centre"),)``).
        presets: the presets (:mod:`lgp_binpick.experiments.presets`) it applies, in order, after the
            command's ``--preset`` ones and before its ``--set`` overrides.
    """

    key: str
    policy: str
    problem: str
    max_rounds: int = 40
    params: tuple[tuple[str, float | str], ...] = ()
    presets: tuple[str, ...] = ()


def policy_arm(name: str, problem: str, max_rounds: int = 40, params: tuple = (), key: str | None = None) -> Arm:
    """The arm ``policy/preset/...`` on ``problem`` (the policy with those presets applied in order,
    :func:`~lgp_binpick.experiments.presets.split_policy`), keyed ``key`` (default ``name``).

    Raises:
        UnknownNameError: a name after the policy that is not a preset (lists the presets).
    """
    base, presets = split_policy(name)
    return Arm(name if key is None else key, base, problem, max_rounds=max_rounds, params=params, presets=presets)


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
               (*(policy_arm(n, "four_arm", max_rounds=1) for n in (
                   "kinematic", "kinematic_search", "kinematic/stagger", "kinematic_search/stagger")),
                policy_arm("kinematic_search/stagger", "four_arm", max_rounds=1, params=(("layout", "centre"),),
                            key="kinematic_search/stagger/centre"),
                *(policy_arm(n, "four_arm", max_rounds=1) for n in (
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
    optionally with presets after it (:func:`policy_arm`; e.g. ``kinematic/stagger``: joint actions may run
    in two waves). The sequential baseline is not added: name it to get the ``vs sequential`` column.

    Raises:
        UnknownNameError: an unknown experiment, policy or preset (lists the valid ones).
        InvalidInputError: ``policies`` for an experiment of fixed arms, or a policy named twice.
    """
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
        out.append(policy_arm(pol, problem, max_rounds=max_rounds))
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
