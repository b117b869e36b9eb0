"""Loading a registered problem with a different number of objects (small bins for tests and sweeps)."""

from __future__ import annotations

import inspect
from pathlib import Path

from lgp_binpick import problem as _problem
from lgp_binpick.errors import InvalidInputError, ProblemError, UnknownNameError
from lgp_binpick.problem import Problem, load_problem


def load_sized_problem(name_or_path: str | Path, seed: int = 0, cell=None, objects_dir=None, n_objects: int | None = None,
                       **params) -> Problem:
    """:func:`~lgp_binpick.problem.load_problem`, passing ``n_objects`` and other factory ``params`` (e.g.
    ``spread`` [m]) to a registered factory when given.

    Raises:
        ProblemError: the factory takes no such argument.
        InvalidInputError: a seed below 0, or ``n_objects`` below 1.
    """
    _problem.check_seed(seed)
    if n_objects is not None and n_objects < 1:
        raise InvalidInputError(f"n_objects must be an integer >= 1 (objects in the bin), got {n_objects}")
    if n_objects is None and not params:
        return load_problem(name_or_path, seed, cell, objects_dir)
    s = str(name_or_path)
    if s.endswith(".toml") and not params:
        from lgp_binpick.problem_file import load_problem_file

        return load_problem_file(s, seed, cell, objects_dir, n_objects)
    names = _problem.problem_names()
    if s not in names:
        raise UnknownNameError("problem", s, names)
    fn = _problem._REGISTRY[s]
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
