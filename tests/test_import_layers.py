"""The import graph runs one way: no module imports one that imports it back.

Every ``import`` and ``from ... import`` in ``bbverify/`` and ``reach/`` counts, lazy
ones inside functions included (a lazy import is still a dependency), except those
under ``if TYPE_CHECKING:``. One cycle is by design and listed: the kernel package
imports its registered checks so that they register, and the checks import the
registry from the package. The concrete sets of ``reach.sets`` convert into each other
(``Zonotope.box``, ``Box.to_zonotope``, ``Zonotope.to_polygon``) through the role
registry of ``ConvexSet`` instead of importing each other back (tested below).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

ALLOWED = [
    {"bbverify.kernel", "bbverify.kernel._rollout", "bbverify.kernel.divergence",
     "bbverify.kernel.lyapunov", "bbverify.kernel.reach_certificate", "bbverify.kernel.rpi"},
]


def _modules() -> dict[str, Path]:
    mods = {}
    for path in [*ROOT.glob("bbverify/**/*.py"), *ROOT.glob("reach/**/*.py")]:
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        mods[name] = path
    return mods


def _imports(name: str, path: Path, mods: dict[str, Path]) -> set[str]:
    tree = ast.parse(path.read_text())
    typing_only: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            typing_only.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            for alias in node.names:
                full = f"{base}.{alias.name}"
                out.add(full if full in mods else base)
        elif isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
    return {m for m in out if m in mods and m != name}


def _cycles(graph: dict[str, set[str]]) -> list[set[str]]:
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(comp)

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_no_import_cycles_beyond_the_listed_ones():
    mods = _modules()
    graph = {name: _imports(name, path, mods) for name, path in mods.items()}
    unexpected = [sorted(c) for c in _cycles(graph) if c not in ALLOWED]
    assert unexpected == []


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [{"a", "b", "c"}]


def test_the_sets_convert_through_the_role_registry():
    import numpy as np
    import pytest

    from bbverify.errors import UnsupportedOperation
    from reach.sets import Box, ConvexSet, Polygon, Zonotope

    assert ConvexSet._set_type("interval_hull") is Box
    assert ConvexSet._set_type("zonotope") is Zonotope
    assert ConvexSet._set_type("polygon") is Polygon
    Z = Box([-1.0, -2.0], [1.0, 2.0]).to_zonotope()
    assert isinstance(Z, Zonotope)
    assert np.all(np.diag(Z.generators) >= [1.0, 2.0])
    P = Z.to_polygon()
    assert isinstance(P, Polygon)
    assert P.n_vertices == 4
    assert isinstance(Box([0.0], [1.0]).linear_map([[2.0]]), Zonotope)
    with pytest.raises(TypeError, match="already Box"):
        type("Box2", (Box,), {}, role="interval_hull")
    with pytest.raises(TypeError, match="role must be one of"):
        type("Odd", (Box,), {}, role="ellipsoid")
    with pytest.raises(UnsupportedOperation, match=r"is not defined: import reach\.sets"):
        ConvexSet._set_type("no such role")
