"""Shared fixtures: fixed seeds, the shipped workcells built once per session, the shared YCB assets."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

SEED = 20240611
#: ``../shared`` next to the repository root (CI checks it out there; ``LGP_BINPICK_SHARED`` overrides it, e.g.
#: from a git worktree); tests that need it skip without it.
SHARED = Path(os.environ.get("LGP_BINPICK_SHARED") or Path(__file__).resolve().parents[1].parent / "shared")
YCB_DIR = SHARED / "assets" / "ycb"


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh generator with the suite's fixed seed."""
    return np.random.default_rng(SEED)


@pytest.fixture(scope="session")
def dual():
    from lgp_binpick.workcell import Workcell

    return Workcell.load("panda_dual")


@pytest.fixture(scope="session")
def quad():
    from lgp_binpick.workcell import Workcell

    return Workcell.load("panda_quad")


@pytest.fixture(scope="session")
def single():
    from lgp_binpick.workcell import Workcell

    return Workcell.load("panda_single")


@pytest.fixture(scope="session")
def tri():
    from lgp_binpick.workcell import Workcell

    return Workcell.load("panda_tri")


@pytest.fixture(scope="session")
def tri_space(tri):
    """The action space of a grid of grasps over panda_tri's bin (18 grasps, each arm's candidates)."""
    import itertools

    from lgp_binpick.motion.checkers import planning_checker
    from lgp_binpick.task import ActionSpace
    from lgp_binpick.types import Grasp

    grasps = [Grasp((x, y, 0.03), yaw, 0.03, object_id=i) for i, (x, y, yaw) in
              enumerate(itertools.product((-0.1, 0.0, 0.1), (-0.12, 0.0, 0.12), (0.0, 1.57)))]
    return ActionSpace.build(tri, planning_checker(tri), grasps)


@pytest.fixture(scope="session")
def ycb_dir() -> Path:
    """The five real YCB objects of ``../shared/assets/ycb`` (skips when absent)."""
    if not (YCB_DIR / "objects.json").is_file():
        pytest.skip(f"shared YCB assets not found at {YCB_DIR}")
    return YCB_DIR


@pytest.fixture(scope="session")
def loop_arms():
    """``loop_arms(problem, workcell, checker=None, first=False) -> tuple of arm indices``: the arms with a
    candidate in round 0 of the loop on ``problem`` (oracle grasps, kinematic world): its own proposals and
    action space. ``first``: the first such arm only (an arm's candidates do not depend on the other arms':
    the action space's IK restarts and warm starts are per arm)."""
    from lgp_binpick.loop.config import ExecutionConfig, PerceptionConfig, PipelineConfig
    from lgp_binpick.loop.pipeline import Pipeline
    from lgp_binpick.task import ActionSpace

    def arms(problem, workcell, checker=None, first: bool = False) -> tuple[int, ...]:
        pipe = Pipeline(problem, PipelineConfig(perception=PerceptionConfig(grasps="oracle"), execution=ExecutionConfig(executor="kinematic")), workcell=workcell, checker=checker)
        grasps = pipe.propose()
        if not first:
            return tuple(ActionSpace.build(pipe.workcell, pipe.checker, grasps, pipe.config.task.action_space).arms_with_candidates())
        for k in range(workcell.n_arms):
            if ActionSpace.build(pipe.workcell, pipe.checker, grasps, pipe.config.task.action_space, arms=[k]).candidates[k]:
                return (k,)
        return ()

    return arms


@pytest.fixture(scope="session")
def straight_transfers():
    """``straight_transfers(workcell, checker, space, choices, valid_ends=False) -> (free, colliding)``: the first
    feasible joint action among ``choices`` (tuples of candidates of ``space``) whose straight transfer, from the
    arms' lift to their drop configurations, Coal finds free (at 5 cm steps), and the first whose straight
    transfer collides (``valid_ends``: with both ends free); None where there is none. The independent truth the
    carrier-limit tests compare the planners with."""

    def find(workcell, checker, space, choices, valid_ends: bool = False):
        free = colliding = None
        for cs in choices:
            if not space.feasible(cs):
                continue
            arms = tuple(c.arm for c in cs)
            q_lift = workcell.compose(np.concatenate([space.lift_configuration(c) for c in cs]), arms)
            q_drop = workcell.compose(np.concatenate([space.drop_configuration(c) for c in cs]), arms)
            if checker.motion_valid(q_lift, q_drop, 0.05):
                free = free or cs
            elif not valid_ends or (checker.is_valid(q_lift) and checker.is_valid(q_drop)):
                colliding = colliding or cs
            if free and colliding:
                break
        return free, colliding

    return find
