"""The robots' terminal hold mode (untrusted producer side; issue 15, THM-RPI).

Under a persistent disturbance a double integrator with zero command drifts without
bound, so no "zero acceleration forever" sequence is permanently safe. The hold mode
ends a sequence with a fixed linear feedback per agent, ``a_i = -K (x_i - (h_i, 0))``,
that brings agent i to rest at its hold point ``h_i`` and keeps it inside a robust
positively invariant set ``Omega`` around it (:mod:`bbverify.kernel.rpi`, the trusted
side, verifies ``Omega`` and every certificate).

This module designs ``K`` (pole placement per axis), sizes ``Omega`` (the number of
Minkowski terms ``N`` for a given ``alpha``), chooses hold points, wraps the
controllers and the LBC so that proposals read ``[ac, bc, ..., hold]``, and provides
the hold-mode plant and the set-based checker that emits
:class:`~bbverify.kernel.rpi.HoldReachCertificate`.

A command has ``2 N + 1`` entries: ``[a_1x, a_1y, ..., 0]`` (open loop) or
``[h_1x, h_1y, ..., 1]`` (hold at the points ``h``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify._validation import as_finite_array
from bbverify.errors import DimensionMismatch, InvalidArgument
from bbverify.kernel import Problem
from bbverify.kernel.rpi import (
    HOLD,
    HoldReachCertificate,
    HoldSet,
    HoldSpec,
    disturbance_covered,
    hold_terminal_margins,
    split_hold_commands,
    verify_hold_set,
)
from bbverify.plant import SafetySpec
from bbverify.sequence import CommandSequence
from bbverify.verdict import CheckResult

__all__ = [
    "HOLD_POLES",
    "HoldModePlant",
    "HoldReachabilityChecker",
    "design_gain",
    "disturbance_box",
    "hold_command",
    "hold_points",
    "hold_spec",
    "make_hold_ac",
    "make_hold_lbc",
    "hold_simplex",
    "open_loop_view",
]

FloatArray = NDArray[np.float64]

#: Closed-loop poles of each axis under hold (ours): slow enough that the feedback
#: on the final reach set's spread (about +-0.6 m and +-0.22 m/s after 11 disturbed
#: steps) stays below a_max, fast enough that Omega stays small (for w = 0.02,
#: dt = 0.3: hull half-widths 0.62 m in position, 0.18 m/s in velocity).
HOLD_POLES = (0.8, 0.9)
#: Peak nominal hold command the LBC aims for when it picks a hold point (ours).
HOLD_ACCEL = 0.8


def design_gain(dt: float, poles: tuple[float, float] = HOLD_POLES) -> FloatArray:
    """The hold gain ``K`` (2, 4) placing each axis's closed-loop poles at ``poles``.

    Per axis ``p+ = p + dt v``, ``v+ = v + dt a`` with ``a = -kp p - kv v``: the
    characteristic polynomial is ``z^2 - (2 - dt kv) z + (1 - dt kv + dt^2 kp)``.
    """
    z1, z2 = poles
    kv = (2.0 - z1 - z2) / dt
    kp = (z1 * z2 - 1.0 + dt * kv) / dt**2
    return np.array([[kp, 0.0, kv, 0.0], [0.0, kp, 0.0, kv]])


def disturbance_box(spec: Any) -> FloatArray:
    """Half-widths ``(s,)`` of a box containing the reach spec's disturbance (rounded up)."""
    W = spec.disturbance
    ext = np.abs(W.center) + np.abs(W.generators).sum(axis=1)
    out: FloatArray = np.nextafter(ext + 8 * np.spacing(ext), np.inf)
    return out


def hold_spec(dt: float, w: float | FloatArray, *, alpha: float = 0.05, transient: int = 60,
              poles: tuple[float, float] = HOLD_POLES) -> HoldSpec:
    """The hold mode for the double integrator with disturbance box ``[-w, w]`` (per component).

    ``N`` is the smallest number of terms with ``A_K^N W ⊆ alpha W`` in floats (with
    a small safety factor); the kernel re-verifies the claim exactly.
    """
    K = design_gain(dt, poles)
    A = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
    B = np.array([[0, 0], [0, 0], [dt, 0], [0, dt]], dtype=float)
    AK = A - B @ K
    wv = np.broadcast_to(np.asarray(w, dtype=np.float64), (4,)).copy()
    M = np.eye(4)
    for n in range(1, 1000):
        M = AK @ M
        if np.all(np.abs(M) @ wv <= 0.9 * alpha * wv):
            return HoldSpec(K, wv, n, alpha, transient)
    raise InvalidArgument(f"poles: the closed loop with poles {poles} does not contract W")


def hold_command(holds: FloatArray) -> FloatArray:
    """The hold command ``[h_1x, h_1y, ..., 1]`` for hold points ``(N, 2)``."""
    return np.append(np.asarray(holds, dtype=np.float64).reshape(-1), HOLD)


class HoldModePlant:
    """N double integrators with the trusted hold mode (command ``2 N + 1`` entries).

    Mode 0: ``x_i+ = A x_i + B a_i (+ w_i)``; mode 1: ``a_i = -K (x_i - (h_i, 0))``.
    The feedback belongs to the actuation layer, like
    :class:`~bbverify.plant.FeedbackModePlant`.
    """

    def __init__(self, dt: float, n_agents: int, gain: FloatArray, *, disturbance: bool = False) -> None:
        self.dt = float(dt)
        self.n_agents = int(n_agents)
        self.gain = np.array(gain, dtype=np.float64)
        self.A = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
        self.B = np.array([[0, 0], [0, 0], [dt, 0], [0, dt]], dtype=float)
        self.state_dim = 4 * self.n_agents
        self.command_dim = 2 * self.n_agents + 1
        self.disturbance_dim = self.state_dim if disturbance else 0

    def accelerations(self, x: FloatArray, command: FloatArray) -> FloatArray:
        """The accelerations ``(N, 2)`` that ``command`` applies at ``x``."""
        x = as_finite_array(x, "x", shape=(self.state_dim,))
        c = as_finite_array(command, "command", shape=(self.command_dim,))
        mode = c[-1]
        X = x.reshape(self.n_agents, 4)
        if mode == 0.0:
            return c[:-1].reshape(self.n_agents, 2).copy()
        if mode == HOLD:
            E = X.copy()
            E[:, :2] -= c[:-1].reshape(self.n_agents, 2)
            out: FloatArray = -E @ self.gain.T
            return out
        raise InvalidArgument(f"command: the mode entry must be exactly 0 or 1, got {mode!r}")

    def step(self, x: FloatArray, u: FloatArray, w: FloatArray | None = None) -> FloatArray:
        """Return the next state (``w`` an additive disturbance ``(4 N,)`` if enabled)."""
        a = self.accelerations(x, u)
        X = np.asarray(x, dtype=np.float64).reshape(self.n_agents, 4)
        out: FloatArray = (X @ self.A.T + a @ self.B.T).reshape(-1)
        if w is not None:
            if self.disturbance_dim == 0:
                raise InvalidArgument("w: this HoldModePlant has no disturbance input")
            out = out + as_finite_array(w, "w", shape=(self.state_dim,))
        return out


def _unit_peak(gain: FloatArray, dt: float, taus: FloatArray, steps: int = 120) -> FloatArray:
    """Peak |a| of the nominal hold from unit speed with the hold point tau ahead, per tau."""
    kp, kv = gain[0, 0], gain[0, 2]
    ep, ev = -taus.copy(), np.ones_like(taus)
    peak = np.zeros_like(taus)
    for _ in range(steps):
        a = -kp * ep - kv * ev
        peak = np.maximum(peak, np.abs(a))
        ep, ev = ep + dt * ev, ev + dt * a
    return peak


def hold_points(x: FloatArray, n_agents: int, gain: FloatArray, dt: float,
                accel: float | None = None) -> FloatArray:
    """Hold points ``(N, 2)``: each agent's point ``tau v`` ahead (the nearest with a
    nominal peak command <= ``accel``; the mildest one when none is)."""
    accel = HOLD_ACCEL if accel is None else float(accel)
    X = np.asarray(x, dtype=np.float64).reshape(n_agents, 4)
    P, V = X[:, :2], X[:, 2:]
    taus = np.linspace(0.0, 8.0, 161)
    peak = _unit_peak(gain, dt, taus)
    speed = np.hypot(V[:, 0], V[:, 1])
    tau = np.empty(n_agents)
    for i in range(n_agents):
        ok = np.nonzero(peak * speed[i] <= accel)[0]
        tau[i] = taus[ok[0]] if ok.size else taus[int(np.argmin(peak))]
    out: FloatArray = P + tau[:, None] * V
    return out


def make_hold_ac(ac: Callable[[FloatArray], FloatArray]) -> Callable[[FloatArray], FloatArray]:
    """The AC with the open-loop mode entry appended: ``[a, 0]``."""

    def hold_ac(x: FloatArray) -> FloatArray:
        return np.append(np.asarray(ac(x), dtype=np.float64).reshape(-1), 0.0)

    return hold_ac


def make_hold_lbc(
    lbc: Callable[[FloatArray, FloatArray], CommandSequence], n_agents: int, gain: FloatArray, dt: float
) -> Callable[[FloatArray, FloatArray], CommandSequence]:
    """Wrap the paper's LBC ``[z, bc(x'), 0]`` into ``[z, bc(x'), hold]``.

    The zero tail is replaced by the hold command at :func:`hold_points` of the
    nominal state after the open-loop part.
    """
    A = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
    B = np.array([[0, 0], [0, 0], [dt, 0], [0, dt]], dtype=float)

    def hold_lbc(x: FloatArray, z: FloatArray) -> CommandSequence:
        base = lbc(x, np.asarray(z, dtype=np.float64)[:-1]).commands[:-1]
        X = np.asarray(x, dtype=np.float64).reshape(n_agents, 4)
        for u in base:
            X = X @ A.T + u.reshape(n_agents, 2) @ B.T
        rows = np.hstack([base, np.zeros((base.shape[0], 1))])
        last = hold_command(hold_points(X.reshape(-1), n_agents, gain, dt))
        return CommandSequence(np.vstack([rows, last]))

    return hold_lbc


def open_loop_view(commands: FloatArray, x: FloatArray, plant: HoldModePlant, extra: int = 0) -> FloatArray:
    """The nominal accelerations ``(K + extra, 2 N)`` of a hold-mode sequence from ``x``.

    For plots and reports that expect plain accelerations: the open-loop rows as
    they are, then the hold feedback's nominal accelerations (no disturbance).
    """
    U = np.asarray(commands, dtype=np.float64)
    out = []
    for k in range(U.shape[0] + extra):
        u = U[min(k, U.shape[0] - 1)]
        out.append(plant.accelerations(x, u).reshape(-1))
        x = plant.step(x, u)
    return np.array(out)


class HoldReachabilityChecker:
    """Set-based checker for ``[open loop ..., hold]`` sequences under persistent disturbance.

    Wraps a :class:`~bbverify.reachability_checker.ReachabilityChecker` (its reach
    spec, the prefix's separation evidence and its replayed counterexamples) and adds
    the hold terminal (THM-RPI; with the spec's continuous separation the pairs are
    also separated between samples over the hold, forever, THM-RPI (H6), through the
    same trusted :func:`~bbverify.kernel.rpi.hold_terminal_margins` the kernel runs).
    SAFE results carry a
    :class:`~bbverify.kernel.rpi.HoldReachCertificate`; :attr:`problem` is the kernel
    problem with ``extra = {"reach": spec, "hold": hold}``.

    Parameters
    ----------
    base
        The reach checker of the open-loop part (its disturbance must lie in the
        hold box).
    hold
        The hold mode.
    """

    def __init__(self, base: Any, hold: HoldSpec) -> None:
        self.base = base
        self.spec = base.spec
        self.hold = hold
        system = self.spec.system
        N = system.n_agents
        dt = float(system.A[0, 2])
        self.plant = HoldModePlant(dt, N, hold.gain)
        a_max = float(self.spec.a_max)

        def accel(u: FloatArray) -> float:
            if u[-1] != 0.0:
                return a_max  # the hold input is bounded over the sets by the certificate
            A2 = np.asarray(u[:-1]).reshape(N, 2)
            return float(a_max - np.hypot(A2[:, 0], A2[:, 1]).max())

        self.problem = Problem(
            self.plant, base.problem.spec, extra={"reach": self.spec, "hold": hold},
            command_spec=SafetySpec({"acceleration": accel}),
        )

    def hold_set(self) -> HoldSet | str:
        """The kernel-verified invariant set (or why it fails)."""
        spec = self.spec
        return verify_hold_set(self.hold, spec.system.A, spec.system.B, spec.position_dims, spec.velocity_dims)

    def check(self, x: FloatArray, proposal: CommandSequence) -> CheckResult:
        """Check ``proposal`` (open loop, ..., hold) from ``x`` for every state and disturbance."""
        spec = self.spec
        N, s = spec.system.n_agents, spec.system.agent_states
        x = as_finite_array(x, "x", shape=(N * s,))
        if not isinstance(proposal, CommandSequence):
            raise InvalidArgument(f"proposal: expected a CommandSequence, got {type(proposal).__name__}")
        if proposal.commands.shape[1] == 2 * N:
            return CheckResult.unknown(
                "a sequence of plain accelerations (its last command repeated forever) is not "
                "permanently safe under a persistent disturbance; end it in the hold mode "
                f"({2 * N + 1} entries per command)"
            )
        if proposal.commands.shape[1] != 2 * N + 1:
            raise DimensionMismatch(f"proposal: commands have {proposal.commands.shape[1]} entries, expected {2 * N + 1}")
        split = split_hold_commands(proposal.commands, N)
        if isinstance(split, str):
            return CheckResult.unknown(split)
        prefix, holds = split
        hset = self.hold_set()
        if isinstance(hset, str):
            return CheckResult.unknown(hset)
        why = disturbance_covered(spec, self.hold)
        if why:
            return CheckResult.unknown(why)
        Kp = prefix.shape[0]
        if Kp:
            evidence = self.base.check_prefix(x, prefix)
            if isinstance(evidence, CheckResult):
                return evidence
            seq, method, dirs, margins, seg_dirs, margin = evidence
        else:
            P = spec.pairs[0].shape[0]
            seq = spec.plan(0).propagate(x, prefix)
            method, dirs, margins = np.zeros((1, P), np.int8), np.zeros((1, P, 2)), np.zeros(1)
            seg_dirs, margin = None, np.inf
        term, why = hold_terminal_margins(seq, spec, self.hold, hset, holds)
        if why:
            return CheckResult.unknown(why)
        cert = HoldReachCertificate(
            x0=x, commands=np.array(proposal.commands), separation_method=method,
            separation_directions=dirs, margins=margins, segment_directions=seg_dirs,
        )
        where = "at and between samples" if spec.separation == "continuous" else "at the samples"
        return CheckResult.safe(cert, min(margin, term),
                                f"reach sets separated ({where}) and within limits; RPI hold forever")


def hold_simplex(system: Any, checker: HoldReachabilityChecker) -> Any:
    """The BSA loop of a robot ``system`` in hold mode: ``[ac, bc, ..., hold]`` proposals.

    The controllers are the system's MPCs (timed into ``system.timings``, withheld by
    its gate as in :func:`~bbverify.robots.system.make_system`); the AC's command
    gets the open-loop mode entry, the LBC's zero tail becomes the hold command, and
    the initial stored sequence holds every agent at its start (at rest).
    """
    import time

    from bbverify.architecture import BlackBoxSimplex
    from bbverify.decision import DecisionModule
    from bbverify.robots.system import make_lbc

    params = system.params
    n, dt = params.n_agents, params.dt
    timings = system.timings

    def timed_ac(x: FloatArray) -> FloatArray:
        system.gate.check()
        start = time.perf_counter()
        out = system.ac(x)
        timings["ac"].append(time.perf_counter() - start)
        return np.append(np.asarray(out, dtype=np.float64).reshape(-1), 0.0)

    def timed_bc(x: FloatArray) -> FloatArray:
        start = time.perf_counter()
        out = system.bc(x)
        timings["bc"].append(time.perf_counter() - start)
        return np.asarray(out, dtype=np.float64)

    lbc = make_hold_lbc(make_lbc(params, timed_bc), n, checker.hold.gain, dt)
    start_hold = hold_command(np.asarray(system.x0).reshape(n, 4)[:, :2])
    dm = DecisionModule(checker, CommandSequence(start_hold[None]))
    return BlackBoxSimplex(checker.plant, timed_ac, lbc, dm, spec=checker.problem.spec,
                           isolation=getattr(system.scenario, "isolation", None))
