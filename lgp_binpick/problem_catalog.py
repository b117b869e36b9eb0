"""The catalogue of problems: the registered problem factories (the shipped ones in ``problems/``, Python
and TOML files), :func:`register` for one's own, and :func:`load_problem`, which takes a registered name,
a problem file (``.toml``, :mod:`lgp_binpick.problem_file`) or a Python file that registers a problem.

It sits above :mod:`lgp_binpick.problem` (the problem's data and :func:`~lgp_binpick.problem.make_bin_problem`)
and :mod:`lgp_binpick.problem_file` (which builds a file's problem, with the graspability redraws of
:mod:`lgp_binpick.graspable`), so that neither imports it back.
"""

from __future__ import annotations

import importlib
import importlib.resources
import importlib.util
import inspect
import pkgutil
from collections.abc import Callable
from pathlib import Path

from lgp_binpick.cell import CellSpec
from lgp_binpick.errors import InvalidInputError, ProblemError, UnknownNameError
from lgp_binpick.problem import Problem, check_seed
from lgp_binpick.problem_file import load_problem_file

# ------------------------------------------------------------------------------------------ registry

ProblemFactory = Callable[..., Problem]
_REGISTRY: dict[str, ProblemFactory] = {}


def register(name: str) -> Callable[[ProblemFactory], ProblemFactory]:
    """Decorator: register ``factory(seed=0, cell=None, objects_dir=None) -> Problem`` under ``name``."""

    def deco(fn: ProblemFactory) -> ProblemFactory:
        _REGISTRY[name] = fn
        return fn

    return deco


def _file_factory(path: str) -> ProblemFactory:
    def factory(seed: int = 0, cell=None, objects_dir=None, n_objects: int | None = None) -> Problem:
        return load_problem_file(path, seed, cell, objects_dir, n_objects)

    factory.__name__ = Path(path).stem
    return factory


def _discover() -> None:
    import lgp_binpick.problems as pkg

    for m in pkgutil.iter_modules(pkg.__path__):
        importlib.import_module(f"lgp_binpick.problems.{m.name}")
    for f in importlib.resources.files(pkg).iterdir():
        if f.name.endswith(".toml") and f.name[:-5] not in _REGISTRY:
            _REGISTRY[f.name[:-5]] = _file_factory(str(f))


def problem_names() -> list[str]:
    _discover()
    return sorted(_REGISTRY)



def _call(fn: Callable, seed: int, cell, objects_dir) -> Problem:
    kwargs = {"seed": seed}
    params = inspect.signature(fn).parameters
    if cell is not None:
        if "cell" not in params:
            raise ProblemError(f"problem factory {fn.__name__} takes no cell argument")
        kwargs["cell"] = cell
    if objects_dir is not None:
        if "objects_dir" not in params:
            raise ProblemError(f"problem factory {fn.__name__} takes no objects_dir argument")
        kwargs["objects_dir"] = objects_dir
    p = fn(**kwargs)
    if not isinstance(p, Problem):
        raise ProblemError(f"problem factory {fn.__name__} returned {type(p).__name__}, not a Problem")
    return p


def load_problem(name_or_path: str | Path, seed: int = 0, cell: str | CellSpec | None = None, objects_dir: str | Path | None = None) -> Problem:
    """A registered problem by name, a problem file (``.toml``), or the problem defined in a Python file.

    Raises:
        UnknownNameError: neither a registered name nor an existing file (lists the valid names).
        ProblemFileError: a malformed problem file (names the file and the key).
        ProblemError: a Python file that defines no problem.
        InvalidInputError: a seed below 0.
    """
    check_seed(seed)
    s = str(name_or_path)
    if s.endswith(".toml"):
        if not Path(s).is_file():
            raise UnknownNameError("problem", s, problem_names())
        return load_problem_file(s, seed, cell, objects_dir)
    if s.endswith(".py") or "/" in s:
        p = Path(s)
        if not p.is_file():
            raise UnknownNameError("problem", s, problem_names())
        before = dict(_REGISTRY)
        spec = importlib.util.spec_from_file_location(f"lgp_binpick_user_problem_{abs(hash(str(p.resolve())))}", p)
        mod = importlib.util.module_from_spec(spec)
        try:
            spec.loader.exec_module(mod)
        except Exception as exc:
            raise ProblemError(f"{p}: could not be executed: {exc}") from exc
        # factories the file registered (a file loaded again re-registers the same names with new functions)
        new = [n for n, fn in _REGISTRY.items() if before.get(n) is not fn]
        if new:
            return _call(_REGISTRY[new[0]], seed, cell, objects_dir)
        if hasattr(mod, "make_problem"):
            return _call(mod.make_problem, seed, cell, objects_dir)
        if isinstance(getattr(mod, "PROBLEM", None), Problem):
            return mod.PROBLEM
        raise ProblemError(f"{p} defines no problem: register a factory with @register, or define make_problem(seed) or PROBLEM")
    names = problem_names()
    if s not in _REGISTRY:
        raise UnknownNameError("problem", s, names)
    return _call(_REGISTRY[s], seed, cell, objects_dir)


def load_sized_problem(name_or_path: str | Path, seed: int = 0, cell=None, objects_dir=None, n_objects: int | None = None,
                       **params) -> Problem:
    """:func:`~lgp_binpick.problem_catalog.load_problem`, passing ``n_objects`` and other factory ``params`` (e.g.
    ``spread`` [m]) to a registered factory when given.

    Raises:
        ProblemError: the factory takes no such argument.
        InvalidInputError: a seed below 0, or ``n_objects`` below 1.
    """
    check_seed(seed)
    if n_objects is not None and n_objects < 1:
        raise InvalidInputError(f"n_objects must be an integer >= 1 (objects in the bin), got {n_objects}")
    if n_objects is None and not params:
        return load_problem(name_or_path, seed, cell, objects_dir)
    s = str(name_or_path)
    if s.endswith(".toml") and not params:
        return load_problem_file(s, seed, cell, objects_dir, n_objects)
    names = problem_names()
    if s not in names:
        raise UnknownNameError("problem", s, names)
    fn = _REGISTRY[s]
    accepted = inspect.signature(fn).parameters
    kwargs = {"seed": seed, **params}
    if n_objects is not None:
        kwargs["n_objects"] = int(n_objects)
    for k in kwargs:
        if k not in accepted:
            raise ProblemError(f"problem {s} takes no {k} argument; it takes {', '.join(accepted)}")
    if cell is not None:
        kwargs["cell"] = cell
    if objects_dir is not None:
        kwargs["objects_dir"] = objects_dir
    return fn(**kwargs)
