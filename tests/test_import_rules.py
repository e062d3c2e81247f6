"""The trusted base imports no case study, controller, solver, torch or hypothesis.

The trusted base is listed once, in :mod:`bbverify._trusted`; this test holds every
module of it to the rules, and checks that the list covers every module loaded by
the kernel's registered checks.
"""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from bbverify._trusted import OPTIONAL, TRUSTED, TRUSTED_NUMERIC

ROOT = Path(__file__).resolve().parents[1]

# Modules outside the kernel's base that still may not pull in untrusted code (the
# decision module and the architecture around it).
CORE = [
    "bbverify.simplex",
    "bbverify.reachability_checker",
    "bbverify.decision",
    "bbverify.checkers",
    "bbverify.isolation",
    "bbverify.architecture",
]
# Never in any trusted module: controllers, solvers, learning, test generators.
ALWAYS_FORBIDDEN = (
    "cvxpy", "clarabel", "torch", "onnx", "matplotlib", "z3", "hypothesis",
    "scipy.optimize", "scipy.integrate", "bbverify.testing", "bbverify.fuzz",
    "bbverify.robots", "bbverify.lyapunov", "bbverify.aircraft.acasxu",
    "bbverify.aircraft.controllers", "bbverify.aircraft.checker", "bbverify.aircraft.system",
)
# The numpy-only part of the base also loads no aircraft code, numba or scipy.
PURE_FORBIDDEN = (*ALWAYS_FORBIDDEN, "bbverify.aircraft", "scipy", "numba")

PRESENT_OPTIONAL = [m for m in OPTIONAL if importlib.util.find_spec(m) is not None]


def _loaded(module: str) -> list[str]:
    code = (
        f"import sys, json; import importlib; importlib.import_module({module!r}); "
        "print(json.dumps(sorted(sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    return json.loads(out.stdout)


def _bad(loaded: list[str], forbidden: tuple[str, ...]) -> list[str]:
    return [m for m in loaded if any(m == f or m.startswith(f + ".") for f in forbidden)]


@pytest.mark.parametrize("module", [*TRUSTED, *PRESENT_OPTIONAL, *CORE])
def test_trusted_module_imports_nothing_untrusted(module):
    bad = _bad(_loaded(module), PURE_FORBIDDEN)
    assert not bad, f"{module} pulls in {bad}"


@pytest.mark.parametrize("module", TRUSTED_NUMERIC)
def test_trusted_aircraft_module_imports_nothing_untrusted(module):
    bad = _bad(_loaded(module), ALWAYS_FORBIDDEN)
    assert not bad, f"{module} pulls in {bad}"


def test_the_list_covers_every_module_a_registered_check_runs():
    # Importing the kernel and the aircraft checks registers every kernel check;
    # every bbverify/reach module they load must be in the trusted list (or be the
    # package __init__ / decision-side modules that `import bbverify` loads).
    loaded = _loaded("bbverify.aircraft.certificates")
    ours = [m for m in loaded if m.split(".")[0] in ("bbverify", "reach")]
    listed = set(TRUSTED) | set(TRUSTED_NUMERIC) | set(OPTIONAL) | set(CORE)
    package_side = {"bbverify", "bbverify.aircraft", "bbverify.isolation", "bbverify.trace"}
    missing = [m for m in ours if m not in listed and m not in package_side]
    assert not missing, f"modules run by kernel checks but not in bbverify._trusted: {missing}"


def test_every_trusted_file_is_under_strict_mypy():
    text = (ROOT / "pyproject.toml").read_text()
    files = re.search(r"\[tool\.mypy\].*?files = \[(.*?)\]", text, re.S)
    strict = re.search(r"\[\[tool\.mypy\.overrides\]\]\s*module = \[(.*?)\]\s*strict = true", text, re.S)
    assert files
    assert strict
    covered_files = re.findall(r'"([^"]+)"', files.group(1))
    strict_modules = re.findall(r'"([^"]+)"', strict.group(1))
    for module in [*TRUSTED, *TRUSTED_NUMERIC]:
        path = module.replace(".", "/")
        in_files = any(path == f.removesuffix(".py") or path.startswith(f.rstrip("/") + "/")
                       or path == f.rstrip("/") for f in covered_files)
        in_strict = any(module == s or (s.endswith(".*") and module.startswith(s[:-2]))
                        or module == s.removesuffix(".*") for s in strict_modules)
        assert in_files, f"{module} is not in [tool.mypy] files"
        assert in_strict, f"{module} is not in the strict override"


def test_import_bbverify_stays_light():
    code = "import sys, json, bbverify; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = json.loads(out.stdout)
    assert not [m for m in loaded if m.split(".")[0] in {"torch", "cvxpy", "matplotlib", "scipy"}]
