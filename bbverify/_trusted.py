"""The trusted base, drawn once: every module a registered kernel check runs.

A SAFE verdict is only as sound as the code that produced it, so every module that
runs under :func:`bbverify.kernel.check` is held to the kernel's rules:

* it imports no controller, no solver (cvxpy, clarabel, scipy.optimize), no torch,
  onnx or hypothesis, and no case-study controller or producer module
  (``tests/test_import_rules.py`` imports each in a fresh interpreter and checks);
* it type-checks under ``mypy --strict`` (``[tool.mypy]`` in ``pyproject.toml``
  lists exactly these files);
* its assumptions are listed in ``proofs/ASSUMPTIONS.md``.

:data:`TRUSTED` holds the kernel, the plain-data modules, the set library ``reach``,
and the aircraft checks with the F-16 model they re-fly (the model is the plant by
the architecture's assumption, so its code is trusted). :data:`OPTIONAL` names
modules that join the base once they exist. The boundary (:mod:`bbverify.boundary`,
with the process wire's frame decoder :mod:`bbverify._wire`) is trusted: it is where
untrusted data becomes the plain data the decision module and the kernel use. So is the
worker's seccomp filter (:mod:`bbverify._sandbox`): it is what keeps a controller in
the worker from reaching the decision module through the operating system.
"""

from __future__ import annotations

__all__ = ["OPTIONAL", "TRUSTED", "TRUSTED_NUMERIC"]

#: Trusted modules that may import numpy and the standard library only (besides
#: each other).
TRUSTED: tuple[str, ...] = (
    "bbverify.kernel",
    "bbverify.kernel._guard",
    "bbverify.kernel._rollout",
    "bbverify.kernel.divergence",
    "bbverify.kernel.lyapunov",
    "bbverify.kernel.reach_certificate",
    "bbverify.kernel.rpi",
    "bbverify.boundary",
    "bbverify._wire",
    "bbverify._sandbox",
    "bbverify.sequence",
    "bbverify.certificates",
    "bbverify.verdict",
    "bbverify.errors",
    "bbverify.plant",
    "bbverify._validation",
    "bbverify._trusted",
    "reach",
    "reach._tolerance",
    "reach._validate",
    "reach.geometry2d",
    "reach.ops",
    "reach.reachability",
    "reach.sets",
    "reach.sets.base",
    "reach.sets.box",
    "reach.sets.polygon",
    "reach.sets.zonotope",
)

#: Trusted modules that re-fly the F-16 model: they may also import numba (the
#: model's compiler; it loads scipy's top-level package, never a solver).
TRUSTED_NUMERIC: tuple[str, ...] = (
    "bbverify.aircraft.certificates",
    "bbverify.aircraft.geometry",
    "bbverify.aircraft.fleet",
    "bbverify.aircraft.f16",
    "bbverify.aircraft.f16._constants",
    "bbverify.aircraft.f16._kernels",
    "bbverify.aircraft.f16._model",
    "bbverify.aircraft.f16._interval",
    "bbverify.aircraft.f16._asl_field",
    "bbverify.aircraft.f16._asl_verify",
    "bbverify.aircraft.f16.asl",
    "bbverify.aircraft.f16._validate",
    "bbverify.aircraft.f16.autopilots",
    "bbverify.aircraft.f16.dynamics",
    "bbverify.aircraft.f16.limits",
    "bbverify.aircraft.f16.reference",
    "bbverify.aircraft.f16.simulate",
)

#: Trusted once they exist (none at present).
OPTIONAL: tuple[str, ...] = ()
