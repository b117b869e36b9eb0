"""Build the HTML API reference from the docstrings with pdoc (offline): ``make docs`` runs this.

pdoc reads a package's ``__all__`` from its ``__dict__``; the packages that import their names on first use
(``lgp_binpick``, ``lgp_binpick.motion``) have every name resolved into their ``__dict__`` first.

    python docs/make_api.py [OUT]        # default build/docs; open OUT/index.html
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import sys
import warnings
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import pdoc  # noqa: E402
import pdoc.render  # noqa: E402

import lgp_binpick  # noqa: E402


def modules() -> list[str]:
    """Every module of the package (``__main__`` left out: importing it runs the CLI)."""
    names = ["lgp_binpick"]
    for info in pkgutil.walk_packages(lgp_binpick.__path__, "lgp_binpick."):
        if not info.name.endswith("__main__"):
            names.append(info.name)
    return names


def main(out: str = "build/docs") -> int:
    names = modules()
    for name in names:
        mod = importlib.import_module(name)
        for attr in getattr(mod, "__all__", ()):
            if attr not in vars(mod):
                try:
                    setattr(mod, attr, getattr(mod, attr))  # into the module's __dict__, where pdoc looks
                except AttributeError:
                    importlib.import_module(f"{name}.{attr}")  # a submodule listed in __all__
    # every module is named once here and pdoc walks the packages too: its notes on the repeats are noise
    warnings.filterwarnings("ignore", message="The module specification .* adds a module named")
    pdoc.render.configure(docformat="google", footer_text=f"lgp_binpick {lgp_binpick.__version__}")
    pdoc.pdoc(*names, output_directory=Path(out))
    print(f"API reference: {Path(out) / 'index.html'} ({len(names)} modules)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(*sys.argv[1:]))
