"""The trust boundary is one room: the DM, the loop, the wrapper and the kernel accept
only what came through :mod:`bbverify.boundary`.

Two kinds of evidence: a property (whatever controllers return, the DM's stored
sequence is an exact ``CommandSequence`` whose array shares memory with nothing a
controller ever saw), and static checks of the source (the trusted entry points
call boundary functions and never build a ``CommandSequence`` or an array from an
untrusted value themselves; ``check_proposal`` reads the certificate once).
"""

from __future__ import annotations

import ast
import inspect
import textwrap
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify import CommandSequence

from .conftest import assert_admissible, system

ROOT = Path(__file__).resolve().parents[2] / "bbverify"
SLOT = CommandSequence.__dict__["_commands"]


def _arrays_in(obj):
    if isinstance(obj, np.ndarray):
        yield obj
    elif issubclass(type(obj), CommandSequence):
        try:
            inner = SLOT.__get__(obj)
        except AttributeError:
            return
        if isinstance(inner, np.ndarray):
            yield inner
    elif isinstance(obj, list | tuple):
        for item in obj:
            yield from _arrays_in(item)


class Sub(CommandSequence):
    __slots__ = ()


@settings(max_examples=30, deadline=None)
@given(kinds=st.lists(st.sampled_from(["seq", "sub", "array", "list", "none"]), min_size=1, max_size=8))
def test_stored_sequence_is_exact_and_shares_memory_with_nothing_a_controller_saw(kinds):
    seen: list[np.ndarray] = []
    it = iter(kinds + ["seq"] * 20)

    def ac(x):
        seen.append(x)
        z = np.array([0.3]) if x[0] < 0.5 else np.array([-0.3])
        seen.append(z)
        return z

    def lbc(x, z):
        seen.extend([x, z])
        kind = next(it)
        rows = np.array([z, [0.0]])
        out = {"seq": lambda: CommandSequence(rows), "sub": lambda: Sub(rows), "array": lambda: rows,
               "list": lambda: [z, np.zeros(1)], "none": lambda: None}[kind]()
        seen.extend(_arrays_in(out))
        seen.append(rows)
        return out

    bsa = system(ac=ac, lbc=lbc)
    x = np.zeros(1)
    states = [x]
    for _ in range(len(kinds) + 1):
        record = bsa.step(x)
        stored = bsa.dm._stored
        assert type(stored) is CommandSequence
        arr = SLOT.__get__(stored)
        assert type(arr) is np.ndarray
        assert arr.dtype == np.float64
        for other in seen:
            assert not np.shares_memory(arr, other)
        assert not np.shares_memory(record.x, seen[-1])
        x = record.x_next
        states.append(x)

    class T:
        pass

    trace = T()
    trace.states = np.array(states)
    assert_admissible(trace)


# ------------------------------------------------------------------ static checks

#: (module, qualified function) -> boundary functions it must call.
ENTRY_POINTS = {
    ("decision.py", "decide"): {"trusted_state", "trusted_sequence"},
    ("decision.py", "_decide_trusted"): {"trusted_sequence", "trusted_result", "untrusted_copy"},
    ("decision.py", "DecisionModule.__init__"): {"trusted_sequence"},
    ("decision.py", "DecisionModule.update"): {"trusted_state", "trusted_sequence"},
    ("decision.py", "DecisionModule.step"): {"untrusted_copy"},
    ("architecture.py", "BlackBoxSimplex.step"): {"trusted_state", "read_command", "read_proposal", "untrusted_copy"},
    ("architecture.py", "_validate_command"): {"read_command"},
    ("architecture.py", "_validate_proposal"): {"read_proposal"},
    ("gym.py", "BlackBoxSimplexWrapper.step"): {"read_command", "read_proposal", "untrusted_copy"},
    ("gym.py", "BlackBoxSimplexWrapper.__init__"): {"trusted_sequence"},
    ("simplex.py", "ClassicalSimplex.step"): {"read_command", "untrusted_copy"},
    ("kernel/__init__.py", "check"): {"trusted_certificate"},
    ("kernel/__init__.py", "check_proposal"): {"trusted_certificate", "trusted_state", "trusted_sequence"},
}

#: Conversions that only the boundary may apply to untrusted values.
FORBIDDEN_CALLS = {"CommandSequence", "asarray", "array", "as_finite_array", "ascontiguousarray", "frombuffer"}


def _function(module: str, qualname: str) -> ast.FunctionDef:
    tree = ast.parse((ROOT / module).read_text())
    scope: ast.AST = tree
    for part in qualname.split("."):
        scope = next(
            node for node in ast.iter_child_nodes(scope)
            if isinstance(node, ast.FunctionDef | ast.ClassDef) and node.name == part
        )
    assert isinstance(scope, ast.FunctionDef)
    return scope


def _called_names(fn: ast.AST) -> set[str]:
    names = set()
    for node in ast.walk(fn):
        if isinstance(node, ast.Call):
            f = node.func
            names.add(f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else "")
    return names


def test_entry_points_convert_through_the_boundary_only():
    for (module, qualname), required in ENTRY_POINTS.items():
        called = _called_names(_function(module, qualname))
        assert required <= called, f"{module}:{qualname} does not call {sorted(required - called)}"
        bad = called & FORBIDDEN_CALLS
        assert not bad, f"{module}:{qualname} converts untrusted values itself with {sorted(bad)}"


def test_check_proposal_reads_the_original_certificate_once():
    fn = _function("kernel/__init__.py", "check_proposal")
    loads = [n for n in ast.walk(fn) if isinstance(n, ast.Name) and n.id == "cert" and isinstance(n.ctx, ast.Load)]
    assert len(loads) == 1, "check_proposal must canonicalise cert once and read only the canonical copy"
    call = next(
        n for n in ast.walk(fn)
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id == "trusted_certificate"
    )
    assert any(isinstance(a, ast.Name) and a.id == "cert" for a in call.args)


def test_boundary_imports_only_plain_data_modules():
    allowed_roots = {"__future__", "dataclasses", "fractions", "typing", "numpy"}
    allowed_bbverify = {"bbverify.errors", "bbverify._validation", "bbverify.sequence", "bbverify.verdict",
                        "bbverify.certificates", "bbverify"}
    tree = ast.parse((ROOT / "boundary.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            mods = [node.module or ""]
            if node.module == "bbverify":
                assert {a.name for a in node.names} <= {"certificates"}, ast.dump(node)
        else:
            continue
        for mod in mods:
            assert mod.split(".")[0] in allowed_roots or mod in allowed_bbverify, mod


def test_kernel_module_uses_the_boundary():
    import bbverify.kernel as kernel

    source = textwrap.dedent(inspect.getsource(kernel))
    assert "from bbverify.boundary import" in source
