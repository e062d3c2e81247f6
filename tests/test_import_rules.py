"""The trusted core imports no case study, controller, solver or torch."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

TRUSTED = [
    "bbverify.kernel",
    "bbverify.kernel.divergence",
    "bbverify.kernel.lyapunov",
    "bbverify.simplex",
    "bbverify.kernel.reach_certificate",
    "bbverify.reachability_checker",
    "bbverify.decision",
    "bbverify.checkers",
    "bbverify.certificates",
    "bbverify.sequence",
    "bbverify.boundary",
    "bbverify.verdict",
    "bbverify.architecture",
    "reach",
]
FORBIDDEN = ("bbverify.robots", "bbverify.aircraft", "cvxpy", "clarabel", "torch", "scipy",
             "onnx", "matplotlib", "numba", "z3", "hypothesis", "bbverify.testing")


@pytest.mark.parametrize("module", TRUSTED)
def test_trusted_module_imports_nothing_untrusted(module):
    code = (
        f"import sys, json; import importlib; importlib.import_module({module!r}); "
        "print(json.dumps(sorted(sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = json.loads(out.stdout)
    bad = [m for m in loaded if any(m == f or m.startswith(f + ".") for f in FORBIDDEN)]
    assert not bad, f"{module} pulls in {bad}"


def test_import_bbverify_stays_light():
    code = "import sys, json, bbverify; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = json.loads(out.stdout)
    assert not [m for m in loaded if m.split(".")[0] in {"torch", "cvxpy", "matplotlib", "scipy"}]
