"""The reachability checker and its kernel check import no solver, JIT or case study."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

FORBIDDEN = ("bbverify.robots", "bbverify.aircraft", "cvxpy", "clarabel", "torch", "scipy",
             "onnx", "matplotlib", "numba", "z3", "hypothesis")


@pytest.mark.parametrize("module", ["reach", "bbverify.kernel.reach_certificate", "bbverify.reachability_checker"])
def test_module_imports_only_the_trusted_base(module):
    code = (
        f"import sys, json, importlib; importlib.import_module({module!r}); "
        "print(json.dumps(sorted(sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = json.loads(out.stdout)
    bad = [m for m in loaded if any(m == f or m.startswith(f + ".") for f in FORBIDDEN)]
    assert not bad, f"{module} pulls in {bad}"
