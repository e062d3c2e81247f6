"""Certificates of the aircraft problem and their kernel checks (trusted).

The trusted base of the aircraft problem is the kernel, this module,
:mod:`bbverify.aircraft.geometry`, :mod:`bbverify.aircraft.fleet` and the F-16 model
(:mod:`bbverify.aircraft.f16`): the architecture's assumption is that the model is the
plant. Nothing here imports a controller, the ACAS Xu networks, torch or a solver.

Every check re-simulates with the problem's :class:`~bbverify.aircraft.fleet.FleetModel`
(``problem.extra["fleet_model"]``) and re-evaluates every claim against the problem's
safety distance (``problem.extra["safety_distance"]``); the producer's numbers are
only the claims under test.

What "forever" rests on (stated in each certificate's docstring, and tested against
long simulations in ``tests/casestudies/test_aircraft_certificates.py``):

* **Diverging straight flight** (assumption A-SL): once every aircraft has flown
  straight and level, settled (|roll| <= ``settled_roll_deg``), through a window in
  which every ground velocity lies within ``track_tol`` of its nominal track and
  inside its speed interval, its ground velocity stays in that set forever (the
  autopilot holds wings level, altitude and speed, and the residual turn after
  settling is exponentially small). Under A-SL the witness test is a proof.
* **Circling** (assumption A-CIRCLE): under the constant circling command every
  aircraft settles onto a periodic orbit, the same steady turn (rate omega) for
  identical aircraft with identical set points; the deviation from the ideal circle
  measured over one full period after the transient bounds it forever.
* **The paper's condition** (roll < 15 deg and every pairwise distance increasing for
  several seconds) is *not* sound: two aircraft on crossing straight lines can have
  increasing distance now and meet later only if they turn, but an aircraft that is
  still rolling out can curve back. It is offered for reproduction only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from bbverify import kernel
from bbverify.aircraft import f16
from bbverify.aircraft.fleet import CIRCLE, STRAIGHT, FleetModel, is_valid_codes
from bbverify.aircraft.geometry import (
    ROUNDING,
    circling_pair_min_distance,
    diverging_witness_margin,
    pair_indices,
    pairwise_distances,
    swept_pairwise_distances,
)
from bbverify.certificates import Certificate, TerminalCertificate, register_certificate
from bbverify.errors import MalformedCertificate
from bbverify.verdict import CheckResult, Counterexample

__all__ = [
    "CirclingCertificate",
    "DivergingFlightCertificate",
    "FleetRolloutCertificate",
    "PaperDivergenceCertificate",
    "check_flight",
    "fleet_problem_parts",
]

FloatArray = NDArray[np.float64]

def curvature_allowance(dt: float) -> float:
    """Feet allowed for the true relative path straying from its chord over one step.

    Two aircraft at <= 1200 ft/s (the ACAS Xu speed range) turning with radius >=
    2000 ft (tighter than the model's load-factor limits allow at these speeds) stray
    at most ``2 (1200 dt)^2 / (8 * 2000)`` ft from the chord: 0.2 ft at dt = 1/30 s.
    """
    return 2.0 * (1200.0 * dt) ** 2 / (8.0 * 2000.0)


@register_certificate
@dataclass(frozen=True)
class FleetRolloutCertificate(Certificate):
    """A fleet command sequence flown from ``x0``, checked at every integration step.

    Attributes
    ----------
    x0
        Fleet state ``(16 N,)``.
    commands
        Command codes ``(k, N)`` (see :mod:`bbverify.aircraft.fleet`).
    min_separation
        The producer's minimum horizontal separation over the sequence (a claim).
    terminal
        Evidence for the repeated last command from the final state.
    """

    kind: ClassVar[str] = "aircraft_rollout"
    x0: FloatArray = field(repr=False)
    commands: FloatArray = field(repr=False)
    min_separation: float
    terminal: TerminalCertificate


@register_certificate
@dataclass(frozen=True)
class DivergingFlightCertificate(TerminalCertificate):
    """Every aircraft flies straight and level forever and every pair diverges.

    Claim: from ``state``, the repeated STRAIGHT command is flown for ``settle``
    seconds and then a ``window`` of seconds, all checked at every step (model
    limits, separation); through the window every aircraft is settled (|roll| <=
    ``settled_roll_deg``) and its ground velocity (from position differences over
    each step) lies within ``track_tol`` rad of ``track[i]`` with speed in
    ``[speed_lo[i], speed_hi[i]]``; at the window's end, for every pair (i, j) the
    unit witness ``witness[p]`` has ``w . (p_i - p_j) > d`` and ``w . (v_i - v_j) >= 0``
    for every pair of velocities in those sets. Under assumption A-SL (module
    docstring) the pair never comes closer than d.
    """

    kind: ClassVar[str] = "aircraft_diverging"
    settle: float = 10.0
    window: float = 10.0
    settled_roll_deg: float = 2.0
    track_tol: float = 0.0
    track: FloatArray = field(default_factory=lambda: np.zeros(0), repr=False)
    speed_lo: FloatArray = field(default_factory=lambda: np.zeros(0), repr=False)
    speed_hi: FloatArray = field(default_factory=lambda: np.zeros(0), repr=False)
    witness: FloatArray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)


@register_certificate
@dataclass(frozen=True)
class CirclingCertificate(TerminalCertificate):
    """Every aircraft circles forever; the periodic motions keep every pair apart.

    Claim: from ``state``, the repeated CIRCLE command is flown for ``settle``
    seconds of transient and then a ``window`` of at least one full period
    ``2 pi / |omega|``, all checked at every step; through the window aircraft i
    stays within ``deviation[i]`` of the uniform circular motion
    ``center[i] + radius[i] (cos a, sin a)``, ``a = phase[i] + omega t`` ((north,
    east) coordinates, t from the window's start); and for every pair the exact
    minimum distance of the two ideal motions minus both deviations exceeds d.
    Under assumption A-CIRCLE (module docstring) this holds forever. Circles may
    overlap: with a common rate the phases stay synchronised.
    """

    kind: ClassVar[str] = "aircraft_circling"
    settle: float = 30.0
    window: float = 0.0
    omega: float = 0.0
    center: FloatArray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    radius: FloatArray = field(default_factory=lambda: np.zeros(0), repr=False)
    phase: FloatArray = field(default_factory=lambda: np.zeros(0), repr=False)
    deviation: FloatArray = field(default_factory=lambda: np.zeros(0), repr=False)


@register_certificate
@dataclass(frozen=True)
class PaperDivergenceCertificate(TerminalCertificate):
    """The paper's terminal condition (iii); NOT sound, for reproduction only.

    Claim: flying the repeated STRAIGHT command for ``tail`` seconds (checked at
    every step), every aircraft ends with |roll| < ``roll_limit_deg`` and every
    pairwise distance increases at every step of the last ``increasing`` seconds.
    """

    kind: ClassVar[str] = "aircraft_paper_divergence"
    tail: float = 6.0
    increasing: float = 4.0
    roll_limit_deg: float = 15.0


def fleet_problem_parts(problem: kernel.Problem) -> tuple[FleetModel, float]:
    """The fleet model and the safety distance a problem declares."""
    model = problem.extra.get("fleet_model")
    d = problem.extra.get("safety_distance")
    if not isinstance(model, FleetModel) or not isinstance(d, float | int) or not d >= 0:
        raise MalformedCertificate(
            "problem: an aircraft problem needs extra['fleet_model'] (FleetModel) and "
            "extra['safety_distance'] (float >= 0)"
        )
    return model, float(d)


def _fleet_state(value: object, model: FleetModel, name: str) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.size != model.n * f16.NUM_STATES or not np.all(np.isfinite(arr)):
        raise MalformedCertificate(
            f"certificate: {name} must be a finite fleet state of {model.n * f16.NUM_STATES} values"
        )
    return arr.reshape(model.n, f16.NUM_STATES)


def check_flight(
    rollout: f16.Rollout, d: float, offset_steps: int = 0, last_step: int | None = None
) -> CheckResult | None:
    """None when every step was flown, admissible and separated by >= d; else UNSAFE.

    ``offset_steps`` shifts the reported step index (steps of the whole check).
    """
    end = rollout.positions.shape[0] if last_step is None else last_step + 1
    if not rollout.completed and rollout.completed_steps < end - 1:
        k = rollout.completed_steps + 1
        return CheckResult.unsafe(
            Counterexample(offset_steps + k, "model_domain", -math.inf,
                           np.asarray(rollout.states[-1]).reshape(-1).copy()),
            f"the fleet leaves the F-16 model's domain at integration step {offset_steps + k}",
        )
    adm = rollout.admissible[:end]
    if not adm.all():
        k = int(np.argmax(~adm.all(axis=1)))
        bad = int(np.argmax(~adm[k]))
        return CheckResult.unsafe(
            Counterexample(offset_steps + k, f"model_limits:aircraft{bad}", -1.0,
                           np.asarray(rollout.positions[k]).reshape(-1).copy()),
            f"aircraft {bad} leaves the model's limits at integration step {offset_steps + k}",
        )
    n = rollout.positions.shape[1]
    if n > 1:
        # Between samples: the exact distance to the chord of each step, less the
        # curvature allowance and the rounding slack.
        dist = swept_pairwise_distances(rollout.positions[:end], curvature_allowance(rollout.dt))
        slack = ROUNDING * (1.0 + np.abs(rollout.positions[:end]).max())
        low = dist - slack < d
        if low.any():
            k, p = np.unravel_index(int(np.argmax(low.reshape(-1))), low.shape)
            i, j = pair_indices(n)
            return CheckResult.unsafe(
                Counterexample(offset_steps + int(k), f"separation:{i[p]}-{j[p]}",
                               float(dist[k, p] - d),
                               np.asarray(rollout.positions[k]).reshape(-1).copy()),
                f"aircraft {i[p]} and {j[p]} come within {dist[k, p]:.1f} ft (< {d:g} ft) "
                f"at integration step {offset_steps + int(k)}",
            )
    return None


def _repeat(command: FloatArray, model: FleetModel, seconds: float, code: int) -> FloatArray:
    u = np.asarray(command, dtype=np.float64)
    if u.shape != (model.n,) or not np.all(u == code):
        raise MalformedCertificate(
            f"certificate: the repeated command must be code {code} for every aircraft"
        )
    periods = seconds / model.period
    k = round(periods)
    if k < 1 or abs(periods - k) > 1e-9:
        raise MalformedCertificate(
            f"certificate: {seconds} s is not a whole number of {model.period} s periods"
        )
    return np.tile(u, (k, 1))


def _fly_tail(
    cert: TerminalCertificate, model: FleetModel, d: float, code: int, seconds: float
) -> f16.Rollout | CheckResult:
    """Re-fly the repeated command ``code`` for ``seconds`` from the certificate's state,
    checked at every step; the rollout, or the UNSAFE result of its first violation."""
    x = _fleet_state(cert.state, model, "state")
    rollout = model.simulate(x, _repeat(cert.command, model, seconds, code), record_every=1)
    failure = check_flight(rollout, d)
    return rollout if failure is None else failure


@kernel.register(FleetRolloutCertificate)
def check_fleet_rollout(cert: FleetRolloutCertificate, problem: kernel.Problem) -> CheckResult:
    """Re-fly the sequence at every integration step, then re-check the terminal evidence."""
    model, d = fleet_problem_parts(problem)
    x = _fleet_state(cert.x0, model, "x0")
    commands = np.asarray(cert.commands, dtype=np.float64)
    if commands.ndim != 2 or commands.shape[1] != model.n or commands.shape[0] < 1:
        raise MalformedCertificate(f"certificate: commands must be (k, {model.n}), got {commands.shape}")
    if not is_valid_codes(commands):
        bad = int(np.argmax(~np.all((commands == np.round(commands)) & (commands >= 0) & (commands < 8), axis=1)))
        return CheckResult.unsafe(
            Counterexample(bad, "command:code", -1.0, x.reshape(-1).copy()),
            f"command {bad} holds an invalid code",
        )
    rollout = model.simulate(x, commands)
    failure = check_flight(rollout, d)
    if failure is not None:
        return failure
    final = np.asarray(rollout.states[-1]).reshape(-1)
    terminal = cert.terminal
    if not isinstance(terminal, TerminalCertificate):
        raise MalformedCertificate("certificate: terminal must be a TerminalCertificate")
    if not np.array_equal(np.asarray(terminal.state, dtype=np.float64).reshape(-1), final):
        return CheckResult.unknown("kernel: the terminal evidence is about another state than the re-flown final state")
    if not np.array_equal(np.asarray(terminal.command, dtype=np.float64), commands[-1]):
        return CheckResult.unknown("kernel: the terminal evidence is about another command than the last")
    result = kernel.check(terminal, problem)
    if not result.is_safe:
        return result
    sep = float(pairwise_distances(rollout.positions).min()) if model.n > 1 else math.inf
    return CheckResult.safe(cert, min(sep - d, result.min_margin), "kernel: fleet rollout and terminal re-checked")


def _window_velocities(positions: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """Ground speed and track (rad from north, clockwise) over each step: (K, N) each."""
    dp = np.diff(positions, axis=0) / dt
    return np.hypot(dp[..., 0], dp[..., 1]), np.arctan2(dp[..., 1], dp[..., 0])


@kernel.register(DivergingFlightCertificate)
def check_diverging(cert: DivergingFlightCertificate, problem: kernel.Problem) -> CheckResult:
    """Re-fly settle + window, re-check the settled window and every pair's witness."""
    model, d = fleet_problem_parts(problem)
    n = model.n
    rollout = _fly_tail(cert, model, d, STRAIGHT, cert.settle + cert.window)
    if isinstance(rollout, CheckResult):
        return rollout
    settle_steps = round(cert.settle / model.dt)
    track, lo, hi = (np.asarray(a, dtype=np.float64) for a in (cert.track, cert.speed_lo, cert.speed_hi))
    if track.shape != (n,) or lo.shape != (n,) or hi.shape != (n,) or not (0 <= cert.track_tol < math.pi / 4):
        raise MalformedCertificate("certificate: track, speed_lo, speed_hi must be (N,) and 0 <= track_tol < pi/4")
    states = np.asarray(rollout.states[settle_steps:])
    roll = np.abs(states[..., f16.PHI])
    if not np.all(roll <= math.radians(cert.settled_roll_deg)):
        return CheckResult.unknown(
            f"kernel: not settled: roll up to {math.degrees(float(roll.max())):.2f} deg in the window"
        )
    speed, heading = _window_velocities(np.asarray(rollout.positions[settle_steps:]), model.dt)
    gap = np.abs(np.mod(heading - track + math.pi, 2 * math.pi) - math.pi)
    if not (np.all(gap <= cert.track_tol) and np.all(speed >= lo) and np.all(speed <= hi)):
        return CheckResult.unknown("kernel: a window velocity lies outside the claimed track/speed set")
    if n == 1:
        return CheckResult.safe(cert, math.inf, "kernel: single aircraft")
    i, j = pair_indices(n)
    w = np.asarray(cert.witness, dtype=np.float64)
    if w.shape != (i.size, 2) or not np.all(np.isfinite(w)):
        raise MalformedCertificate(f"certificate: witness must be ({i.size}, 2)")
    norms = np.hypot(w[:, 0], w[:, 1])
    if not np.all(np.abs(norms - 1.0) <= 1e-9):
        return CheckResult.unknown("kernel: witness directions must be unit vectors")
    w = w / norms[:, None]
    end = np.asarray(rollout.positions[-1])
    dp = end[i] - end[j]
    pos_m, vel_m = diverging_witness_margin(
        dp, w, track[i], track[j], np.stack([lo[i], hi[i]], 1), np.stack([lo[j], hi[j]], 1), cert.track_tol
    )
    slack = ROUNDING * (1.0 + np.abs(end).max())
    bad = (pos_m - slack <= d) | (vel_m < 0)
    if bad.any():
        p = int(np.argmax(bad))
        return CheckResult.unknown(
            f"kernel: witness fails for pair {i[p]}-{j[p]} (position margin {pos_m[p] - d:.1f} ft, "
            f"velocity margin {vel_m[p]:.3f} ft/s)"
        )
    return CheckResult.safe(cert, float(pos_m.min() - d), "kernel: diverging straight flight (assumption A-SL)")


@kernel.register(CirclingCertificate)
def check_circling(cert: CirclingCertificate, problem: kernel.Problem) -> CheckResult:
    """Re-fly transient + one period, re-check the circle fits and the pair minima."""
    model, d = fleet_problem_parts(problem)
    n = model.n
    if not (math.isfinite(cert.omega) and cert.omega != 0):
        raise MalformedCertificate("certificate: omega must be finite and non-zero")
    if cert.window + 1e-9 < 2 * math.pi / abs(cert.omega):
        return CheckResult.unknown("kernel: the window is shorter than one period")
    rollout = _fly_tail(cert, model, d, CIRCLE, cert.settle + cert.window)
    if isinstance(rollout, CheckResult):
        return rollout
    settle_steps = round(cert.settle / model.dt)
    c, r, ph, dev = (np.asarray(a, dtype=np.float64) for a in (cert.center, cert.radius, cert.phase, cert.deviation))
    if c.shape != (n, 2) or r.shape != (n,) or ph.shape != (n,) or dev.shape != (n,) or np.any(dev < 0):
        raise MalformedCertificate("certificate: center (N, 2), radius, phase, deviation (N,) >= 0 required")
    pos = np.asarray(rollout.positions[settle_steps:])
    t = np.arange(pos.shape[0]) * model.dt
    ang = ph[None, :] + cert.omega * t[:, None]
    ideal = c[None] + r[None, :, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    err = np.hypot(*(pos - ideal).transpose(2, 0, 1)).max(axis=0)
    slack = ROUNDING * (1.0 + np.abs(pos).max())
    if np.any(err > dev + slack):
        k = int(np.argmax(err - dev))
        return CheckResult.unknown(
            f"kernel: aircraft {k} strays {err[k]:.1f} ft from its claimed circle (claimed {dev[k]:.1f})"
        )
    if n == 1:
        return CheckResult.safe(cert, math.inf, "kernel: single aircraft circling")
    i, j = pair_indices(n)
    low = circling_pair_min_distance(c[i], r[i], ph[i], c[j], r[j], ph[j]) - dev[i] - dev[j] - slack
    if np.any(low <= d):
        p = int(np.argmin(low))
        return CheckResult.unknown(
            f"kernel: circles of aircraft {i[p]} and {j[p]} come within {low[p]:.1f} ft (< {d:g})"
        )
    return CheckResult.safe(cert, float(low.min() - d), "kernel: synchronised circling (assumption A-CIRCLE)")


@kernel.register(PaperDivergenceCertificate)
def check_paper(cert: PaperDivergenceCertificate, problem: kernel.Problem) -> CheckResult:
    """The paper's check, re-evaluated (sound only for the flown tail)."""
    model, d = fleet_problem_parts(problem)
    rollout = _fly_tail(cert, model, d, STRAIGHT, cert.tail)
    if isinstance(rollout, CheckResult):
        return rollout
    roll = np.abs(np.asarray(rollout.states[-1])[:, f16.PHI])
    if np.any(roll >= math.radians(cert.roll_limit_deg)):
        return CheckResult.unknown("kernel: roll not below the paper's limit at the end")
    if model.n > 1:
        k = round(cert.increasing / model.dt)
        dist = pairwise_distances(np.asarray(rollout.positions[-k - 1:]))
        if not np.all(np.diff(dist, axis=0) > 0):
            return CheckResult.unknown("kernel: some pairwise distance is not increasing")
    return CheckResult.safe(cert, 0.0, "kernel: the paper's divergence condition (not sound)")
