"""The public API: ``lgp_binpick.__all__`` resolves, is documented, and ``import lgp_binpick`` stays light."""

from __future__ import annotations

import subprocess
import sys

import pytest

import lgp_binpick

HEAVY = ("torch", "mujoco", "ompl", "casadi", "toppra")


def test_the_public_api_has_at_least_25_names_without_duplicates():
    assert len(lgp_binpick.__all__) >= 25
    assert len(set(lgp_binpick.__all__)) == len(lgp_binpick.__all__)


@pytest.mark.parametrize("name", lgp_binpick.__all__)
def test_every_public_name_resolves_and_has_its_own_docstring(name: str):
    obj = getattr(lgp_binpick, name)
    assert getattr(obj, "__name__", name) == name  # exported under its own name, not an alias
    doc = (obj.__doc__ or "").strip()
    assert doc, f"{name} has no docstring"
    assert not doc.startswith(f"{name}("), f"{name}'s docstring is the one dataclasses generate"


def test_an_unknown_name_raises_attribute_error():
    with pytest.raises(AttributeError, match="no_such_name"):
        lgp_binpick.no_such_name  # noqa: B018


def test_importing_the_package_loads_no_heavy_dependency():
    code = f"import sys, lgp_binpick; print(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == ""


def test_episode_seed_is_one_function_and_distinct_per_bin_and_trial():
    from lgp_binpick.commands import clear

    assert clear.episode_seed is lgp_binpick.episode_seed
    seeds = {lgp_binpick.episode_seed(b, t) for b in range(20) for t in range(20)}
    assert len(seeds) == 400
    assert lgp_binpick.episode_seed(3, 7) == 3007


def test_no_two_public_classes_share_a_name():
    """One name per concept: across every public module of the package, no two public classes are called the
    same (a second ``PlanResult`` or ``Collision`` would mean two meanings of one word)."""
    import importlib
    import inspect
    import pkgutil

    where: dict[str, set[str]] = {}
    for m in pkgutil.walk_packages(lgp_binpick.__path__, "lgp_binpick."):
        if any(part.startswith("_") for part in m.name.split(".")[1:]):
            continue
        mod = importlib.import_module(m.name)
        for name, obj in vars(mod).items():
            if inspect.isclass(obj) and obj.__module__ == m.name and not name.startswith("_"):
                where.setdefault(name, set()).add(m.name)
    twice = {name: sorted(mods) for name, mods in where.items() if len(mods) > 1}
    assert not twice, twice


#: the command protocol: every ``lgp_binpick.commands`` module has a ``register(subparsers)`` and a ``run(args)``
COMMAND_PROTOCOL = ("register", "run")


def test_no_two_public_functions_share_a_name():
    """One name per concept for verbs too: no two public functions of the library's modules are called the
    same (two ``oracle_grasps`` with different arguments would be two meanings of one word), and no command
    module's function takes a library function's name. The command modules (the CLI) share the names of
    their protocol, :data:`COMMAND_PROTOCOL`, and may each have their own helpers (a ``plot`` per command)."""
    import importlib
    import inspect
    import pkgutil

    library: dict[str, set[str]] = {}
    commands: dict[str, set[str]] = {}
    for m in pkgutil.walk_packages(lgp_binpick.__path__, "lgp_binpick."):
        if any(part.startswith("_") for part in m.name.split(".")[1:]):
            continue
        mod = importlib.import_module(m.name)
        where = commands if m.name.startswith("lgp_binpick.commands.") else library
        for name, obj in vars(mod).items():
            if inspect.isfunction(obj) and obj.__module__ == m.name and not name.startswith("_"):
                where.setdefault(name, set()).add(m.name)
    twice = {name: sorted(mods) for name, mods in library.items() if len(mods) > 1}
    assert not twice, twice
    shadowed = {name: sorted(mods | library[name]) for name, mods in commands.items()
                if name in library and name not in COMMAND_PROTOCOL}
    assert not shadowed, shadowed
    assert "oracle_grasps" in library and "register" in commands  # both kinds were read
