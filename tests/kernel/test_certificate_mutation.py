"""Certificate mutation fuzzing (issue #14): mutants the kernel calls SAFE must be safe.

For every certificate type with a registered kernel check (rollout, at rest,
invariant, planar divergence, the paper's rays, Lyapunov rollouts, zonotope reach
sets, aircraft rollouts with diverging, circling and paper terminals), an honest SAFE certificate
from a small, fast scene is serialised (:func:`to_dict`), one or more of its fields
are mutated (values, signs, NaN, inf, null, huge, tiny, types, lengths, shapes,
swapped pairs, dropped and extra fields), and the mutant is rebuilt
(:func:`from_dict`) and re-checked. A mutant may be malformed, UNKNOWN or UNSAFE;
when the kernel still calls it SAFE, its sequence is replayed by an independent long
simulation (robots and linear plants: 10^4 steps of the plant's own arithmetic,
checked at and between samples; reach sets: 40 sampled initial states, vertices and
interior, 10^4 steps each; aircraft: 30 simulated minutes with the project's
F-16 model, checked at every integration step) and the bound must hold. The paper's
certificates are unsound by design: a SAFE verdict on them must say so.

Profiles: the default (fast, seeded, a few examples per type, < 30 s) runs in the
default suite; ``BBVERIFY_MUTANTS=N`` sets the examples per type, and
``-m slow`` runs :func:`test_mutants_long_profile` with 2000 per type unless
``BBVERIFY_MUTANTS`` says otherwise (README, "Certificate mutation fuzzing").
"""

from __future__ import annotations

import collections
import copy
import functools
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from bbverify import Verdict, kernel
from bbverify.certificates import (
    AtRestCertificate,
    InvariantCertificate,
    RolloutCertificate,
    from_dict,
    to_dict,
)
from bbverify.errors import InvalidArgument, MalformedCertificate
from bbverify.kernel.divergence import DEFAULT_ARENA, planar_agents_extra
from bbverify.plant import LinearPlant, SafetySpec
from bbverify.robots.model import RobotParams, robot_plant, robot_spec
from bbverify.robots.terminal import DivergenceTerminal, PaperRayTerminal

from .aircraft_scenes import SAFETY, circling, diverging

FAST = int(os.environ.get("BBVERIFY_MUTANTS", "6"))
LONG = int(os.environ.get("BBVERIFY_MUTANTS", "2000"))
ROBOT_STEPS = 10_000
AIRCRAFT_SECONDS = 30 * 60.0


@dataclass(frozen=True)
class Case:
    """An honest SAFE certificate, its problem and an independent long replay."""

    name: str
    cert: Any
    problem: kernel.Problem
    replay: Callable[[Any, kernel.Problem], bool]  # True when the bound holds
    unsound: bool = False


# --- robots (double integrators) ----------------------------------------------------

ROBOTS = RobotParams(n_agents=3, dt=0.3)


def _robot_problem() -> kernel.Problem:
    kinds = {"separation": "pairwise_separation", "speed": "velocity_only",
             "separation_between_samples": "pairwise_segment"}
    return kernel.Problem(plant=robot_plant(ROBOTS), spec=robot_spec(ROBOTS, between_samples=True),
                          extra=planar_agents_extra(3, ROBOTS.dt, ROBOTS.d_min, kinds))


def _iterate_linear(A: np.ndarray, B: np.ndarray, x: np.ndarray, commands: np.ndarray,
                    steps: int) -> np.ndarray:
    """States x_0 .. x_{k+steps}: the sequence, then its last command repeated."""
    out = [x]
    for u in commands:
        x = A @ x + B @ u
        out.append(x)
    u = commands[-1]
    for _ in range(steps):
        x = A @ x + B @ u
        out.append(x)
    return np.array(out)


def _robot_replay(cert: RolloutCertificate, problem: kernel.Problem) -> bool:
    plant = problem.plant
    xs = _iterate_linear(plant.A, plant.B, np.asarray(cert.x0, float),
                         np.asarray(cert.commands, float), ROBOT_STEPS)
    n = ROBOTS.n_agents
    agents = xs.reshape(xs.shape[0], n, 4)
    P, V = agents[..., :2], agents[..., 2:]
    inside = np.all(np.abs(P) <= DEFAULT_ARENA, axis=(1, 2))  # the problem's arena
    last = int(np.argmin(inside)) if not inside.all() else xs.shape[0]
    i, j = np.triu_indices(n, 1)
    rel = P[:last, i] - P[:last, j]
    a, b = rel[:-1], rel[1:]
    seg = b - a
    s = np.clip(-np.einsum("kpi,kpi->kp", a, seg) / np.maximum(np.einsum("kpi,kpi->kp", seg, seg), 1e-300), 0, 1)
    closest = a + s[..., None] * seg
    sep_ok = bool(np.all(np.hypot(*np.moveaxis(rel, -1, 0)) >= ROBOTS.d_min)
                  and np.all(np.hypot(*np.moveaxis(closest, -1, 0)) >= ROBOTS.d_min * (1 - 1e-12)))
    speed_ok = bool(np.all(np.hypot(V[:last, :, 0], V[:last, :, 1]) <= ROBOTS.v_max))
    return sep_ok and speed_ok


def _robot_rollout(terminal_kind: str) -> Case:
    problem = _robot_problem()
    # Three agents moving apart from a triangle, coasting after two steps.
    P = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]])
    V = np.array([[-0.5, -0.5], [1.0, 0.1], [0.1, 1.0]]) if terminal_kind != "at_rest" else np.zeros((3, 2))
    x0 = np.concatenate([P, V], axis=1).reshape(-1)
    commands = np.zeros((2, 6))
    x = x0
    for u in commands:
        x = problem.plant.step(x, u)
    if terminal_kind == "divergence":
        term = DivergenceTerminal().certify(problem, x, commands[-1])
    elif terminal_kind == "paper_rays":
        term = PaperRayTerminal().certify(problem, x, commands[-1])
    else:
        term = AtRestCertificate(state=x, command=commands[-1])
    assert not isinstance(term, str), term
    margins = np.array([problem.spec.min_margin(x0)[1]] * 3)
    cert = RolloutCertificate(x0=x0, commands=commands, margins=margins, terminal=term)
    assert kernel.check(cert, problem).is_safe
    return Case(f"robots_{terminal_kind}", cert, problem, _robot_replay,
                unsound=terminal_kind == "paper_rays")


# --- a scalar contraction with a user invariant --------------------------------------------


def _invariant_case() -> Case:
    plant = LinearPlant([[0.5]], [[0.25]])
    spec = SafetySpec({"box": lambda x: 1.0 - abs(float(x[0]))})
    inv = kernel.Invariant(lambda x: abs(float(x[0])) <= 0.5,
                           "|x| <= 0.5 is invariant under u = 0: |0.5 x| <= |x|")
    problem = kernel.Problem(plant, spec, invariants={"half": inv})
    x0 = np.array([0.8])
    commands = np.zeros((1, 1))
    x1 = plant.step(x0, commands[0])
    cert = RolloutCertificate(x0=x0, commands=commands, margins=np.array([0.2, 0.6]),
                              terminal=InvariantCertificate(state=x1, command=commands[0], invariant="half"))
    assert kernel.check(cert, problem).is_safe

    def replay(c: RolloutCertificate, p: kernel.Problem) -> bool:
        xs = _iterate_linear(plant.A, plant.B, np.asarray(c.x0, float), np.asarray(c.commands, float),
                             ROBOT_STEPS)
        return bool(np.all(np.abs(xs) <= 1.0))

    return Case("invariant", cert, problem, replay)


# --- Lyapunov rollouts ------------------------------------------------------------------


def _lyapunov_case() -> Case:
    pytest.importorskip("cvxpy")
    from bbverify.lyapunov import synthesize_lyapunov
    from bbverify.lyapunov.checker import LyapunovChecker
    from bbverify.lyapunov.scene import double_integrator
    from bbverify.sequence import CommandSequence

    system = double_integrator()
    ellipsoid = synthesize_lyapunov(system)
    checker = LyapunovChecker(system, ellipsoid)
    plant = checker.problem.plant
    x0 = np.array([0.05, -0.05])
    result = checker.check(x0, CommandSequence(np.array([plant.open_loop([0.1]), plant.engage])))
    assert result.is_safe, result.reason

    def replay(c: Any, p: kernel.Problem) -> bool:
        A, B, K = plant.A, plant.B, plant.K
        x = np.asarray(c.x0, float)
        for u in np.asarray(c.commands, float):
            x = A @ x + B @ (K @ x if u[-1] == 1.0 else u[:-1])
            if not (np.all(system.state_margins(x) >= 0)):
                return False
        for _ in range(ROBOT_STEPS):
            v = K @ x
            if not (np.all(system.state_margins(x) >= 0) and np.all(np.abs(v) <= system.umax)):
                return False
            x = A @ x + B @ v
        return True

    return Case("lyapunov_rollout", result.certificate, checker.problem, replay)


# --- aircraft ---------------------------------------------------------------------------


def _aircraft_replay(cert: Any, problem: kernel.Problem) -> bool:
    model = problem.extra["fleet_model"]
    commands = np.asarray(cert.commands, float)
    tail = max(0, math.ceil(AIRCRAFT_SECONDS / model.period) - commands.shape[0])
    codes = np.vstack([commands, np.tile(commands[-1], (tail, 1))])
    rollout = model.simulate(np.asarray(cert.x0, float), codes)
    if not (rollout.completed and rollout.admissible.all()):
        return False
    pos = np.asarray(rollout.positions)
    return bool(np.hypot(*(pos[:, 0] - pos[:, 1]).T).min() >= SAFETY)


def _aircraft_paper() -> Case:
    from bbverify.aircraft.checker import FleetChecker, TerminalSettings
    from bbverify.sequence import CommandSequence

    checker, x, _ = diverging()
    paper = FleetChecker(checker.model, SAFETY, TerminalSettings(kind="paper"))
    result = paper.check(x, CommandSequence(np.full((1, 2), 6.0)))
    assert result.is_safe, result.reason
    return Case("aircraft_paper", result.certificate, paper.problem, _aircraft_replay, unsound=True)


# --- zonotope reach sets (uncertain robots) -------------------------------------------------


def _reach_case() -> Case:
    from bbverify.reachability_checker import robot_scene

    checker, x, proposal = robot_scene("A", n_agents=3)
    result = checker.check(x, proposal)
    assert result.is_safe, result.reason
    spec = checker.spec

    def replay(c: Any, p: kernel.Problem) -> bool:
        rng = np.random.default_rng(0)
        N = spec.system.n_agents
        A, B, G0 = spec.system.A, spec.system.B, spec.initial.generators
        U = np.asarray(c.commands, float).reshape(-1, N, 2)
        if not np.all(np.hypot(U[..., 0], U[..., 1]) <= spec.a_max):
            return False
        a = rng.uniform(-1, 1, size=(40, N, G0.shape[1]))
        a[::2] = np.sign(a[::2])  # vertices and interior points
        X = np.asarray(c.x0, float).reshape(N, 4)[None] + spec.initial.center + a @ G0.T
        i, j = np.triu_indices(N, 1)
        for k in range(U.shape[0] + ROBOT_STEPS):
            dp = X[:, i, :2] - X[:, j, :2]
            if not (np.all(np.hypot(dp[..., 0], dp[..., 1]) > spec.d_min)
                    and np.all(np.hypot(X[..., 2], X[..., 3]) <= spec.v_max)):
                return False
            u = U[min(k, U.shape[0] - 1)]
            X = X @ A.T + u @ B.T
        return True

    return Case("reach", result.certificate, checker.problem, replay)


def _hold_case() -> Case:
    """The RPI hold terminal under persistent disturbance (THM-RPI): three agents, a
    one-step prefix then the hold; replayed for 10^4 steps under random and switching
    vertex disturbances, separation checked at and between samples (chords)."""
    from bbverify.robots import uncertain
    from bbverify.robots.hold import hold_command, hold_points
    from bbverify.sequence import CommandSequence

    params = RobotParams(n_agents=3)
    checker = uncertain.uncertain_checker(params, "disturbance")
    dt, n = params.dt, 3
    ang = 2 * np.pi * np.arange(n) / n
    radial = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    x = np.hstack([5.0 * radial, 0.3 * radial]).reshape(-1)
    gain, w = checker.hold.gain, checker.hold.w
    hold = hold_command(hold_points(x, n, gain, dt))
    result = checker.check(x, CommandSequence(hold[None]))
    assert result.is_safe, result.reason
    spec = checker.spec
    A1 = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
    B1 = np.array([[0, 0], [0, 0], [dt, 0], [0, dt]], dtype=float)

    def replay(c: Any, p: kernel.Problem) -> bool:
        rng = np.random.default_rng(0)
        U = np.asarray(c.commands, float)
        if U.ndim != 2 or U.shape[1] != 2 * n + 1:
            return False
        XH = np.zeros((n, 4))
        XH[:, :2] = U[-1, :-1].reshape(n, 2)
        batch = 40
        G0 = spec.initial.generators
        a0 = rng.uniform(-1, 1, size=(batch, n, G0.shape[1]))
        a0[::2] = np.sign(a0[::2])
        X = np.asarray(c.x0, float).reshape(n, 4)[None] + spec.initial.center + a0 @ G0.T
        dwell = rng.choice([-1.0, 1.0], size=(batch, n, 4))
        i, j = np.triu_indices(n, 1)
        for k in range(U.shape[0] - 1 + ROBOT_STEPS):
            if k < U.shape[0] - 1:
                acc = np.broadcast_to(U[k, :-1].reshape(n, 2), (batch, n, 2))
            else:
                acc = -(X - XH) @ gain.T
            if not np.all(np.hypot(acc[..., 0], acc[..., 1]) <= spec.a_max * (1 + 1e-12)):
                return False
            signs = rng.choice([-1.0, 1.0], size=(batch, n, 4))
            if k % 7 == 0:
                dwell = np.where(rng.random((batch, 1, 1)) < 0.5, -dwell, dwell)
            signs[1::2] = dwell[1::2]  # half the flights switch between held vertices
            nxt = X @ A1.T + acc @ B1.T + w * signs
            a_rel, b_rel = X[:, i, :2] - X[:, j, :2], nxt[:, i, :2] - nxt[:, j, :2]
            seg = b_rel - a_rel
            t = np.clip(-np.einsum("bpi,bpi->bp", a_rel, seg)
                        / np.maximum(np.einsum("bpi,bpi->bp", seg, seg), 1e-300), 0, 1)
            closest = a_rel + t[..., None] * seg
            if not (np.all(np.hypot(closest[..., 0], closest[..., 1]) > spec.d_min)
                    and np.all(np.hypot(nxt[..., 2], nxt[..., 3]) <= spec.v_max)):
                return False
            X = nxt
        return True

    return Case("reach_hold", result.certificate, checker.problem, replay)


BUILDERS: dict[str, Callable[[], Case]] = {
    "robots_divergence": lambda: _robot_rollout("divergence"),
    "robots_paper_rays": lambda: _robot_rollout("paper_rays"),
    "robots_at_rest": lambda: _robot_rollout("at_rest"),
    "invariant": _invariant_case,
    "lyapunov_rollout": _lyapunov_case,
    "aircraft_diverging": lambda: Case("aircraft_diverging", diverging()[2], diverging()[0].problem,
                                       _aircraft_replay),
    "aircraft_circling": lambda: Case("aircraft_circling", circling()[2], circling()[0].problem,
                                      _aircraft_replay),
    "aircraft_paper": _aircraft_paper,
    "reach": _reach_case,
    "reach_hold": _hold_case,
}


@functools.cache
def case(name: str) -> Case:
    return BUILDERS[name]()


# --- mutations ----------------------------------------------------------------------------

SPECIALS = [math.nan, math.inf, -math.inf, None, 0.0, -0.0, 1e308, -1e308, 5e-324, 1e-300,
            "x", True, [], {}, {"__float__": "nan"}]


def _field_paths(data: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    for key, value in data.items():
        if key == "kind":
            continue
        out.append((*prefix, key))
        if isinstance(value, dict) and "kind" in value:
            out.extend(_field_paths(value, (*prefix, key)))
    return out


def _parent(data: dict[str, Any], path: tuple[str, ...]) -> dict[str, Any]:
    for key in path[:-1]:
        data = data[key]
    return data


@st.composite
def mutants(draw: st.DrawFn, base: dict[str, Any]) -> dict[str, Any]:
    data = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        paths = _field_paths(data)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = _parent(data, path)
        key = path[-1]
        value = parent[key]
        op = draw(st.sampled_from(["special", "drop", "extra", "swap_fields", "scale", "negate",
                                   "perturb", "element", "length", "shape", "swap_elements",
                                   "dtype", "kind"]))
        if op == "special":
            parent[key] = draw(st.sampled_from(SPECIALS))
        elif op == "drop":
            del parent[key]
        elif op == "extra":
            parent[draw(st.sampled_from(["bogus", "margin", "note"]))] = draw(st.sampled_from(SPECIALS[:6]))
        elif op == "swap_fields":
            other = draw(st.sampled_from([k for k in parent if k != "kind"]))
            parent[key], parent[other] = parent[other], value
        elif op == "kind" and isinstance(value, dict) and "kind" in value:
            value["kind"] = draw(st.sampled_from(["at_rest", "aircraft_circling", "planar_divergence",
                                                  "aircraft_diverging", "nope"]))
        elif isinstance(value, dict) and "__array__" in value:
            arr = np.array(value["__array__"], dtype=float)
            flat = arr.reshape(-1).copy()
            if op == "scale":
                flat = flat * draw(st.sampled_from([0.0, 0.5, 1.0001, 2.0, 1e3, 1e300]))
            elif op == "negate":
                flat = -flat
            elif op == "perturb" and flat.size:
                k = draw(st.integers(0, flat.size - 1))
                flat[k] = flat[k] * (1 + draw(st.floats(-1e-3, 1e-3))) + draw(st.floats(-1.0, 1.0))
            elif op == "element" and flat.size:
                k = draw(st.integers(0, flat.size - 1))
                flat = flat.astype(object)
                flat[k] = draw(st.sampled_from([math.nan, math.inf, -math.inf, None, 1e308, 5e-324, 0.0]))
            elif op == "length":
                flat = flat[:-1] if flat.size and draw(st.booleans()) else np.append(flat, 1.0)
                value["shape"] = [flat.size]
            elif op == "shape":
                value["shape"] = [1, flat.size] if draw(st.booleans()) else [flat.size]
            elif op == "swap_elements" and flat.size >= 2:
                a, b = draw(st.integers(0, flat.size - 1)), draw(st.integers(0, flat.size - 1))
                flat[a], flat[b] = flat[b], flat[a]
            elif op == "dtype":
                value["dtype"] = draw(st.sampled_from(["int64", "float32", "object", "complex128", "<U3"]))
            value["__array__"] = [None if (isinstance(v, float) and math.isnan(v)) else v
                                  for v in flat.tolist()] if flat.dtype == object else flat.tolist()
            if op not in ("length", "shape"):
                value["shape"] = list(arr.shape) if flat.size == arr.size else [flat.size]
        elif isinstance(value, float | int) and not isinstance(value, bool):
            if op == "scale":
                parent[key] = value * draw(st.sampled_from([0.0, 0.5, 1.0001, 2.0, 1e3, 1e300]))
            elif op == "negate":
                parent[key] = -value
            else:
                parent[key] = value + draw(st.floats(-10.0, 10.0))
        else:
            parent[key] = draw(st.sampled_from(SPECIALS))
    return data


def _check_mutant(c: Case, data: dict[str, Any]) -> str:
    try:
        mutant = from_dict(data)
    except MalformedCertificate:
        return "malformed at load"
    try:
        result = kernel.check(mutant, c.problem)
    except MalformedCertificate:
        return "malformed in the kernel"
    except InvalidArgument as exc:  # e.g. a state the plant refuses: never SAFE
        return f"refused: {exc}"
    if result.verdict is not Verdict.SAFE:
        return result.verdict.name
    if c.unsound:
        assert "not sound" in result.reason.lower() or "unsound" in result.reason.lower(), result.reason
        return "safe (unsound certificate, says so)"
    assert c.replay(mutant, c.problem), f"{c.name}: the kernel called an unsafe mutant SAFE: {data}"
    return "safe and replayed"


TALLY: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)


def _run(name: str, examples: int) -> None:
    c = case(name)
    base = to_dict(c.cert)
    assert _check_mutant(c, copy.deepcopy(base)) == ("safe (unsound certificate, says so)" if c.unsound
                                                    else "safe and replayed")

    @settings(max_examples=examples, derandomize=True, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(mutants(base))
    def run(data: dict[str, Any]) -> None:
        outcome = _check_mutant(c, data).split(":")[0]
        event(outcome)
        TALLY[name][outcome] += 1

    run()
    print(f"{name}: {dict(TALLY[name])}")  # the README's figures (pytest -s)


@pytest.mark.parametrize("name", list(BUILDERS))
def test_mutants_fast_profile(name):
    _run(name, FAST)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(BUILDERS))
def test_mutants_long_profile(name):
    _run(name, LONG)
