"""No import circles in lgp_binpick: the module graph, read from the source with ``ast``, has no cycle.

Every ``import`` counts, at module level and inside functions alike: an import that a function makes on
first use (MuJoCo, torch, OMPL behind :mod:`lgp_binpick.sim`, :mod:`lgp_binpick.perception.detector`,
:mod:`lgp_binpick.motion.sampling`) still ties the two modules together, and a circle through it would
break as soon as the import moved to the top. Only imports under ``if TYPE_CHECKING:`` (never executed)
are left out. ``from package import name`` is an import of the submodule ``package.name`` where there is
one, of ``package`` (its ``__init__``) otherwise; a parent package is not an edge of its own (Python
initialises it before any of its submodules, whoever imports them).
"""

from __future__ import annotations

import ast
from pathlib import Path

import lgp_binpick

ROOT = Path(lgp_binpick.__file__).parent
PACKAGE = "lgp_binpick"


def _modules() -> dict[str, Path]:
    """Every module of the package by dotted name (a package by its ``__init__``)."""
    out = {}
    for path in sorted(ROOT.rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join((PACKAGE, *parts))] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.Module) -> list[tuple[ast.stmt, int]]:
    """The import statements of ``tree`` (module level and in functions), not those under TYPE_CHECKING."""
    found = []

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                for c in child.orelse:
                    visit(ast.Module(body=[c], type_ignores=[]))
                continue
            if isinstance(child, ast.Import | ast.ImportFrom):
                found.append((child, child.lineno))
            visit(child)

    visit(tree)
    return found


def _targets(stmt: ast.stmt, module: str, is_package: bool, known: dict[str, Path]) -> set[str]:
    """The package's modules that ``stmt`` (in ``module``) imports."""
    names: set[str] = set()
    if isinstance(stmt, ast.Import):
        for a in stmt.names:
            names.add(a.name)
    else:
        if stmt.level:  # relative: from . import x, from ..a import b
            base = module.split(".") if is_package else module.split(".")[:-1]
            base = base[: len(base) - (stmt.level - 1)]
            src = ".".join(base + ([stmt.module] if stmt.module else []))
        else:
            src = stmt.module or ""
        for a in stmt.names:  # a submodule where it is one, else a name of ``src`` itself
            names.add(f"{src}.{a.name}" if f"{src}.{a.name}" in known else src)
    out = set()
    for n in names:
        # the longest known module the name is, or is inside of (``a.b.Name`` -> ``a.b``)
        parts = n.split(".")
        while parts and ".".join(parts) not in known:
            parts.pop()
        if parts and ".".join(parts) != module:
            out.add(".".join(parts))
    return out


def import_graph() -> dict[str, dict[str, int]]:
    """module -> {imported module: line of the first such import}."""
    known = _modules()
    graph: dict[str, dict[str, int]] = {}
    for name, path in known.items():
        tree = ast.parse(path.read_text(), str(path))
        edges = graph.setdefault(name, {})
        for stmt, line in _imports(tree):
            for t in _targets(stmt, name, path.name == "__init__.py", known):
                edges.setdefault(t, line)
    return graph


def cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """One cycle (a list of modules, the first repeated at the end) per strongly connected component of
    more than one module (Tarjan's algorithm), or a module that imports itself."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    comps: list[list[str]] = []
    counter = [0]

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, {})):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph.get(v, {}):
                comps.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    out = []
    for comp in comps:  # a concrete circle through the component, from its first module
        members, start = set(comp), comp[0]
        path, seen = [start], {start}
        while True:
            nxt = sorted(w for w in graph[path[-1]] if w in members)
            back = [w for w in nxt if w == start]
            if back and len(path) > 1 or (back and len(comp) == 1):
                out.append([*path, start])
                break
            step = next((w for w in nxt if w not in seen), None)
            if step is None:  # a dead end inside the component: the component itself names the circle
                out.append([*comp, comp[0]])
                break
            path.append(step)
            seen.add(step)
    return out


def _describe(cycle: list[str], graph: dict[str, dict[str, int]]) -> str:
    return " -> ".join(f"{a} (line {graph[a][b]})" for a, b in zip(cycle, cycle[1:], strict=False)) + f" -> {cycle[-1]}"


def test_the_package_has_no_import_circle():
    graph = import_graph()
    assert len(graph) > 50 and "lgp_binpick.loop.pipeline" in graph  # the whole package was read
    found = cycles(graph)
    assert not found, "import circles:\n" + "\n".join(_describe(c, graph) for c in found)


def test_the_cycle_finder_finds_a_planted_circle():
    """The test can fail: a graph with a circle of three (and a tail) gives that circle, named."""
    graph = {"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3, "d": 4}, "d": {}, "e": {"e": 5}}
    found = cycles(graph)
    assert sorted(map(tuple, found)) == [("a", "b", "c", "a"), ("e", "e")]
    assert _describe(found[0], graph) == "a (line 1) -> b (line 2) -> c (line 3) -> a"


def test_imports_in_functions_and_relative_ones_count(tmp_path):
    """``from package import submodule`` inside a function is an edge to the submodule, ``from package import
    name`` one to the package; relative imports resolve; TYPE_CHECKING ones are not edges."""
    tree = ast.parse("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from lgp_binpick.loop import world\n"
                     "def f():\n    from lgp_binpick.motion import linear\n    from . import records\n    from lgp_binpick.loop import X\n")
    known = {"lgp_binpick.loop": Path(), "lgp_binpick.loop.world": Path(), "lgp_binpick.loop.records": Path(),
             "lgp_binpick.motion": Path(), "lgp_binpick.motion.linear": Path()}
    got = set()
    for stmt, _ in _imports(tree):
        got |= _targets(stmt, "lgp_binpick.loop.pipeline", False, known)
    assert got == {"lgp_binpick.motion.linear", "lgp_binpick.loop.records", "lgp_binpick.loop"}
