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

* **Diverging straight flight**, proved forever by THM-ASL (``proofs/THM-ASL.md``)
  where it applies: when the fleet flies the STRAIGHT autopilot at the set points
  the theorem holds for (:func:`bbverify.aircraft.f16.asl.proved_invariant`) and an
  aircraft's state at the end of the re-flown tail lies in the proved invariant set
  S, its ground track stays forever within a proved cone around its heading and its
  ground speed within proved bounds (the ODE of the model contracts on S). The
  witness test over those cones is then a proof. An aircraft the theorem does not
  cover falls back on **assumption A-SL**: once it has flown straight and level,
  settled (|roll| <= ``settled_roll_deg``), through a window in which every ground
  velocity lies within ``track_tol`` of its nominal track and inside its speed
  interval, its ground velocity stays in that set forever. The verdict's reason says
  which aircraft rest on which (:data:`PROVED_TAG`, :data:`ASSUMED_TAG`).
* **Circling** (bounded horizon; assumption A-CIRCLE beyond it): the kernel flies the
  constant circling command for the problem's ``circling_horizon`` seconds (after the
  transient) and checks model limits and separation at every integration step: that
  much is *proved* (model = plant). The circle fit (``center``, ``radius``, ``phase``,
  ``deviation``) is a claim re-derived over that whole horizon, not a proof of
  "forever": flown for 60 min the measured deviation grows past any one-period fit
  (issue #14). Beyond the horizon the verdict rests on A-CIRCLE (the orbits stay the
  periodic circles measured), and the verdict's reason says so.

Assumption premises (settle time, window, roll bound, track cone, speed slack, the
circling horizon, the paper's tail) are **parameters of the trusted problem**
(:class:`AircraftAssumptions` in ``problem.extra[ASSUMPTIONS_KEY]``, with the
documented defaults when absent), never of the certificate: a certificate field with
the same name can only make the check stricter (the kernel takes the max of time
lengths, the min of roll bounds, the min of the window track cone and the max of the
witness track cone). Every field is validated finite and within physical bounds at
load (:meth:`~bbverify.certificates.Certificate.validate`) and again in the kernel,
and every acceptance test is written so that NaN fails it.
* **The paper's condition** (roll < 15 deg and every pairwise distance increasing for
  several seconds) is *not* sound: two aircraft on crossing straight lines can have
  increasing distance now and meet later only if they turn, but an aircraft that is
  still rolling out can curve back. It is offered for reproduction only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import ClassVar, TypeVar

import numpy as np
from numpy.typing import NDArray

from bbverify import kernel
from bbverify.aircraft import f16
from bbverify.aircraft.f16 import asl
from bbverify.aircraft.f16._model import MODEL_MORELLI
from bbverify.aircraft.fleet import CIRCLE, STRAIGHT, FleetModel, is_valid_codes
from bbverify.aircraft.geometry import (
    ROUNDING,
    circling_pair_min_distance,
    diverging_witness_margin,
    min_pairwise_distance,
    pair_indices,
    pairwise_distances,
    swept_low_pairs,
)
from bbverify.certificates import Certificate, TerminalCertificate, register_certificate
from bbverify.errors import InvalidArgument, MalformedCertificate
from bbverify.kernel._guard import guarded, identical
from bbverify.verdict import CheckResult, Counterexample

__all__ = [
    "ASSUMED_TAG",
    "ASSUMPTIONS_KEY",
    "AircraftAssumptions",
    "CirclingCertificate",
    "DivergingFlightCertificate",
    "FleetRolloutCertificate",
    "PROVED_TAG",
    "PaperDivergenceCertificate",
    "assumptions_of",
    "check_flight",
    "fleet_problem_parts",
    "forever_velocity_sets",
    "proved_straight_level",
]

FloatArray = NDArray[np.float64]
_C = TypeVar("_C")

ASSUMPTIONS_KEY = "aircraft_assumptions"

#: In a SAFE diverging-flight verdict's reason: every aircraft is covered by THM-ASL.
PROVED_TAG = "forever by THM-ASL"
#: In a SAFE diverging-flight verdict's reason: some aircraft rest on assumption A-SL.
ASSUMED_TAG = "under assumption A-SL"

#: Physical bounds of certificate fields: anything outside is malformed. No F-16
#: turns faster than ~26 deg/s even instantaneously (9 g at ~650 ft/s); no ACAS Xu
#: scene flies faster than 3000 ft/s or farther out than 1e8 ft; no kernel check
#: flies a terminal tail longer than an hour (a bound on the kernel's own work).
MAX_TURN_RATE = math.radians(30.0)
MAX_SPEED = 3000.0
MAX_COORDINATE = 1e8
MAX_TAIL_SECONDS = 3600.0


@dataclass(frozen=True)
class AircraftAssumptions:
    """Premises of the aircraft assumptions, granted by the trusted problem.

    A certificate may carry a field of the same name; the kernel uses it only where
    it tightens the check (longer settle/window/tail, smaller roll bound).

    Attributes
    ----------
    settle, window
        A-SL: seconds of STRAIGHT flight before the settled window, and the window.
    settled_roll_deg
        A-SL: |roll| bound through the window, deg.
    track_tol
        A-SL: half-angle of the track cone (rad) the window velocities must lie in
        and the future velocities are assumed to stay in.
    speed_slack
        A-SL: ft/s the claimed speed interval must extend beyond the window speeds
        on each side (the future speeds are assumed to stay in the interval).
    circle_settle
        Circling: seconds of transient before the fitted orbit.
    circling_horizon
        Circling: seconds after the transient flown and checked at every step (the
        proved part of the circling certificate).
    paper_tail, paper_increasing, paper_roll_limit_deg
        The paper's (unsound) condition.
    thm_asl
        Use THM-ASL where it applies (default). False makes every aircraft of a
        diverging-flight certificate rest on A-SL, as before the theorem (for
        comparisons, and to exercise the A-SL path).
    """

    settle: float = 10.0
    window: float = 6.0
    settled_roll_deg: float = 0.5
    track_tol: float = math.radians(0.1)
    speed_slack: float = 1.0
    circle_settle: float = 30.0
    circling_horizon: float = 600.0
    paper_tail: float = 6.0
    paper_increasing: float = 4.0
    paper_roll_limit_deg: float = 15.0
    thm_asl: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.thm_asl, bool):
            raise InvalidArgument(f"thm_asl: expected True or False, got {self.thm_asl!r}")
        for f in fields(self):
            if f.name == "thm_asl":
                continue
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, float | int) or not (0.0 < v <= MAX_TAIL_SECONDS):
                raise InvalidArgument(f"{f.name}: expected a number in (0, {MAX_TAIL_SECONDS:g}], got {v!r}")
        if not self.track_tol < math.pi / 4 or not self.settled_roll_deg <= 5.0:
            raise InvalidArgument("track_tol must be < pi/4 rad and settled_roll_deg <= 5 deg")
        if not self.paper_roll_limit_deg < 90.0:
            raise InvalidArgument("paper_roll_limit_deg must be < 90 deg")


def assumptions_of(problem: kernel.Problem) -> AircraftAssumptions:
    """The problem's :class:`AircraftAssumptions` (the documented defaults when absent)."""
    a = problem.extra.get(ASSUMPTIONS_KEY, AircraftAssumptions())
    if not isinstance(a, AircraftAssumptions):
        raise MalformedCertificate(f"problem: extra[{ASSUMPTIONS_KEY!r}] must be AircraftAssumptions")
    return a


def _real(value: object, name: str, lo: float, hi: float) -> float:
    """A finite real in [lo, hi], else MalformedCertificate (NaN fails)."""
    if isinstance(value, bool) or not isinstance(value, float | int | np.floating | np.integer):
        raise MalformedCertificate(f"certificate: {name} must be a real number, got {type(value).__name__}")
    v = float(value)
    if not (lo <= v <= hi):
        raise MalformedCertificate(f"certificate: {name} must lie in [{lo:g}, {hi:g}], got {v!r}")
    return v


def _array(value: object, name: str, shape: tuple[int, ...], lo: float, hi: float) -> FloatArray:
    """A float array of ``shape`` with every entry in [lo, hi] (so finite), else malformed."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise MalformedCertificate(f"certificate: {name} must be a numeric array") from None
    if arr.shape != shape:
        raise MalformedCertificate(f"certificate: {name} must have shape {shape}, got {arr.shape}")
    if not np.all((arr >= lo) & (arr <= hi)):
        raise MalformedCertificate(f"certificate: {name} must be finite and within [{lo:g}, {hi:g}]")
    return arr

def curvature_allowance(dt: float) -> float:
    """Feet allowed for the true relative path straying from its chord over one step.

    Two aircraft at <= 1200 ft/s (the ACAS Xu speed range) turning with radius >=
    2000 ft (tighter than the model's load-factor limits allow at these speeds) stray
    at most ``2 (1200 dt)^2 / (8 * 2000)`` ft from the chord: 0.2 ft at dt = 1/30 s.
    """
    return 2.0 * (1200.0 * dt) ** 2 / (8.0 * 2000.0)



def _terminal_fields(cert: TerminalCertificate) -> None:
    _array(cert.state, "state", np.shape(cert.state), -MAX_COORDINATE, MAX_COORDINATE)
    if np.ndim(cert.state) != 1 or np.size(cert.state) % f16.NUM_STATES:
        raise MalformedCertificate("certificate: state must be a flat fleet state of 16 N values")
    _array(cert.command, "command", (np.size(cert.state) // f16.NUM_STATES,), 0.0, 7.0)


@register_certificate
@dataclass(frozen=True)
class FleetRolloutCertificate(Certificate):
    """A fleet command sequence flown from ``x0``, checked at every integration step.

    Claims (all re-derived): the flight of ``commands`` from ``x0`` stays in the model's
    limits and separated at every step; ``terminal`` holds for its final state.
    ``min_separation`` is informative only (the kernel recomputes it). Parameters: the
    fleet model and the safety distance, from the problem.

    Attributes
    ----------
    x0
        Fleet state ``(16 N,)``.
    commands
        Command codes ``(k, N)`` (see :mod:`bbverify.aircraft.fleet`).
    min_separation
        The producer's minimum horizontal separation over the sequence (informative;
        ``inf`` for one aircraft).
    terminal
        Evidence for the repeated last command from the final state.
    """

    kind: ClassVar[str] = "aircraft_rollout"
    infinite_ok: ClassVar[frozenset[str]] = frozenset({"min_separation", "margins"})
    x0: FloatArray = field(repr=False)
    commands: FloatArray = field(repr=False)
    min_separation: float
    terminal: TerminalCertificate

    def validate(self) -> None:
        """Load-time bounds: finite state, integer-range codes, a terminal certificate."""
        x = _array(self.x0, "x0", np.shape(self.x0), -MAX_COORDINATE, MAX_COORDINATE)
        if x.ndim != 1 or x.size == 0 or x.size % f16.NUM_STATES:
            raise MalformedCertificate("certificate: x0 must be a flat fleet state of 16 N values")
        _array(self.commands, "commands", np.shape(self.commands), 0.0, 7.0)
        if np.ndim(self.commands) != 2:
            raise MalformedCertificate("certificate: commands must be (k, N)")
        if isinstance(self.min_separation, bool) or not isinstance(self.min_separation, float | int) \
                or math.isnan(self.min_separation):
            raise MalformedCertificate("certificate: min_separation must be a number (not NaN)")
        if not isinstance(self.terminal, TerminalCertificate):
            raise MalformedCertificate("certificate: terminal must be a TerminalCertificate")


@register_certificate
@dataclass(frozen=True)
class DivergingFlightCertificate(TerminalCertificate):
    """Every aircraft flies straight and level forever and every pair diverges.

    Claim: from ``state``, the repeated STRAIGHT command is flown for ``S`` seconds and
    then a window of ``W`` seconds, all checked at every step (model limits,
    separation); through the window every aircraft is settled (|roll| <= ``R``) and
    its ground velocity (from position differences over each step) lies within
    ``T_w`` rad of ``track[i]`` with speed in ``[speed_lo[i] + s, speed_hi[i] - s]``;
    at the window's end, for every pair (i, j) the unit witness ``witness[p]`` has
    ``w . (p_i - p_j) > d`` and ``w . (v_i - v_j) >= 0`` for every pair of velocities
    in the cones of half-angle ``T_v`` with speeds in ``[speed_lo, speed_hi]``. Under
    assumption A-SL (module docstring) the pair never comes closer than d.

    THM-ASL (module docstring): the kernel flies ``max(S + W, proved_after)``
    seconds; every aircraft whose end state lies in the theorem's invariant set takes
    the theorem's cone (centred on its heading, half-angle from its Lyapunov value)
    and speed bounds in place of the claimed ones, and needs no settled window; the
    others are checked as above, under A-SL. ``proved_after`` (s, 0 for none) is the
    producer's hint of how long to fly until every aircraft is in that set; it only
    lengthens the flight the kernel checks.

    Claims (re-derived by the kernel): ``track``, ``speed_lo``, ``speed_hi``,
    ``witness``, ``proved_after``. Parameters (from the problem's :class:`AircraftAssumptions` ``P``;
    the certificate's fields of the same name only tighten):
    ``S = max(settle, P.settle)``, ``W = max(window, P.window)``,
    ``R = min(settled_roll_deg, P.settled_roll_deg)``, ``T_w = min(track_tol,
    P.track_tol)``, ``T_v = max(track_tol, P.track_tol)``, ``s = P.speed_slack``.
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
    proved_after: float = 0.0

    def validate(self) -> None:
        """Load-time bounds of every field (NaN, inf and unphysical values are malformed)."""
        _terminal_fields(self)
        n = np.size(self.state) // f16.NUM_STATES
        _real(self.proved_after, "proved_after", 0.0, MAX_TAIL_SECONDS)
        _real(self.settle, "settle", 0.0, MAX_TAIL_SECONDS)
        _real(self.window, "window", 0.0, MAX_TAIL_SECONDS)
        _real(self.settled_roll_deg, "settled_roll_deg", 0.0, 90.0)
        _real(self.track_tol, "track_tol", 0.0, math.pi / 4)
        _array(self.track, "track", (n,), -4 * math.pi, 4 * math.pi)
        _array(self.speed_lo, "speed_lo", (n,), 0.0, MAX_SPEED)
        _array(self.speed_hi, "speed_hi", (n,), 0.0, MAX_SPEED)
        _array(self.witness, "witness", (n * (n - 1) // 2, 2), -2.0, 2.0)


@register_certificate
@dataclass(frozen=True)
class CirclingCertificate(TerminalCertificate):
    """Every aircraft circles; separation proved for a bounded horizon, A-CIRCLE beyond.

    Claim: from ``state``, the repeated CIRCLE command is flown for ``S`` seconds of
    transient and then ``H`` seconds, all checked at every step (model limits,
    separation: this part is proved, model = plant); through those ``H`` seconds
    aircraft i stays within ``deviation[i]`` of the uniform circular motion
    ``center[i] + radius[i] (cos a, sin a)``, ``a = phase[i] + omega t`` ((north,
    east) coordinates, t from the end of the transient); and for every pair the exact
    minimum distance of the two ideal motions minus both deviations exceeds d.

    What is *not* proved: that the fit still holds after ``H`` (flown for 60 min the
    deviation grows, issue #14). Beyond ``H`` the verdict rests on assumption
    A-CIRCLE, and the verdict's reason says so.

    Claims (re-derived): ``omega``, ``center``, ``radius``, ``phase``, ``deviation``.
    Parameters (from the problem's :class:`AircraftAssumptions` ``P``; the fields
    only tighten): ``S = max(settle, P.circle_settle)``, ``H = max(window,
    P.circling_horizon, one period 2 pi / |omega|)``.
    """

    kind: ClassVar[str] = "aircraft_circling"
    settle: float = 30.0
    window: float = 0.0
    omega: float = 0.0
    center: FloatArray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    radius: FloatArray = field(default_factory=lambda: np.zeros(0), repr=False)
    phase: FloatArray = field(default_factory=lambda: np.zeros(0), repr=False)
    deviation: FloatArray = field(default_factory=lambda: np.zeros(0), repr=False)

    def validate(self) -> None:
        """Load-time bounds of every field (NaN, inf and unphysical values are malformed)."""
        _terminal_fields(self)
        n = np.size(self.state) // f16.NUM_STATES
        _real(self.settle, "settle", 0.0, MAX_TAIL_SECONDS)
        _real(self.window, "window", 0.0, MAX_TAIL_SECONDS)
        w = _real(self.omega, "omega", -MAX_TURN_RATE, MAX_TURN_RATE)
        if not abs(w) >= 1e-4:
            raise MalformedCertificate("certificate: omega must be a turn rate, |omega| >= 1e-4 rad/s")
        _array(self.center, "center", (n, 2), -MAX_COORDINATE, MAX_COORDINATE)
        _array(self.radius, "radius", (n,), 0.0, MAX_COORDINATE)
        _array(self.phase, "phase", (n,), -4 * math.pi, 4 * math.pi)
        _array(self.deviation, "deviation", (n,), 0.0, MAX_COORDINATE)


@register_certificate
@dataclass(frozen=True)
class PaperDivergenceCertificate(TerminalCertificate):
    """The paper's terminal condition (iii); NOT sound, for reproduction only.

    Claim: flying the repeated STRAIGHT command for ``tail`` seconds (checked at
    every step), every aircraft ends with |roll| < ``roll_limit_deg`` and every
    pairwise distance increases at every step of the last ``increasing`` seconds.
    All three are parameters (the problem's ``paper_tail``, ``paper_increasing``,
    ``paper_roll_limit_deg``; the fields only tighten: max, max, min).
    """

    kind: ClassVar[str] = "aircraft_paper_divergence"
    tail: float = 6.0
    increasing: float = 4.0
    roll_limit_deg: float = 15.0

    def validate(self) -> None:
        """Load-time bounds of every field."""
        _terminal_fields(self)
        _real(self.tail, "tail", 0.0, MAX_TAIL_SECONDS)
        _real(self.increasing, "increasing", 0.0, MAX_TAIL_SECONDS)
        _real(self.roll_limit_deg, "roll_limit_deg", 0.0, 90.0)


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
        # curvature allowance and the rounding slack. Pairs are pruned per chunk of
        # steps by their bounding boxes (swept_low_pairs: same failures as the brute
        # force over every pair, the first one included).
        positions = np.asarray(rollout.positions[:end])
        slack = ROUNDING * (1.0 + np.abs(positions).max())
        ks, ps, dist = swept_low_pairs(positions, d, curvature_allowance(rollout.dt), slack)
        if ks.size:
            ki, pi_, dk = int(ks[0]), int(ps[0]), float(dist[0])
            i, j = pair_indices(n)
            return CheckResult.unsafe(
                Counterexample(offset_steps + ki, f"separation:{i[pi_]}-{j[pi_]}",
                               dk - d, np.asarray(rollout.positions[ki]).reshape(-1).copy()),
                f"aircraft {i[pi_]} and {j[pi_]} come within {dk:.1f} ft (< {d:g} ft) "
                f"at integration step {offset_steps + ki}",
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
@guarded
def check_fleet_rollout(cert: FleetRolloutCertificate, problem: kernel.Problem) -> CheckResult:
    """Re-fly the sequence at every integration step, then re-check the terminal evidence."""
    model, d = fleet_problem_parts(problem)
    x = _fleet_state(cert.x0, model, "x0")
    commands = np.asarray(cert.commands, dtype=np.float64)
    if commands.ndim != 2 or commands.shape[1] != model.n or commands.shape[0] < 1:
        raise MalformedCertificate(f"certificate: commands must be (k, {model.n}), got {commands.shape}")
    if not is_valid_codes(commands):
        ok_rows = np.all(np.isfinite(commands) & (commands == np.round(commands)) & (commands >= 0) & (commands < 8), axis=1)
        bad = int(np.argmax(~ok_rows))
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
    if not identical(np.asarray(terminal.state, dtype=np.float64).reshape(-1), final):
        return CheckResult.unknown("kernel: the terminal evidence is about another state than the re-flown final state")
    if not identical(np.asarray(terminal.command, dtype=np.float64), commands[-1]):
        return CheckResult.unknown("kernel: the terminal evidence is about another command than the last")
    result = kernel.check(terminal, problem)
    if not result.is_safe:
        return result
    sep = min_pairwise_distance(np.asarray(rollout.positions)) if model.n > 1 else math.inf
    return CheckResult.safe(cert, min(sep - d, result.min_margin),
                            f"kernel: fleet rollout re-flown; terminal: {result.reason}")


def _window_velocities(positions: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """Ground speed and track (rad from north, clockwise) over each step: (K, N) each."""
    dp = np.diff(positions, axis=0) / dt
    return np.hypot(dp[..., 0], dp[..., 1]), np.arctan2(dp[..., 1], dp[..., 0])


def _seconds(value: object, name: str) -> float:
    return _real(value, name, 0.0, MAX_TAIL_SECONDS)


def proved_straight_level(model: FleetModel) -> asl.StraightLevelInvariant | None:
    """THM-ASL's invariant for the fleet's STRAIGHT set points, or None where it does not apply.

    The theorem is proved for the Morelli model with the default flags at stored set
    points (:func:`bbverify.aircraft.f16.asl.proved_invariant`); the fleet model flies
    those flags always, so only the aerodynamic model and the set points decide.
    """
    if model.model != "morelli":
        return None
    return asl.proved_invariant(model.h_set, model.v_set, MODEL_MORELLI, 0)


def forever_velocity_sets(
    cones: list[asl.ProvedCone | None], track: FloatArray, halfwidth: float,
    speed_lo: FloatArray, speed_hi: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Each aircraft's velocity set for all future time: ``(center, halfwidth, lo, hi)``.

    THM-ASL's proved cone and speed bounds where ``cones[k]`` is not None; elsewhere
    the claimed track cone (``track[k]`` +- ``halfwidth``) and speeds, which hold
    under assumption A-SL only. One function for the kernel and for the producer,
    so that the certificate is built over the sets the kernel will use.
    """
    n = len(cones)
    center = np.array(track, dtype=np.float64, copy=True)
    half = np.full(n, float(halfwidth))
    lo = np.array(speed_lo, dtype=np.float64, copy=True)
    hi = np.array(speed_hi, dtype=np.float64, copy=True)
    for k, cone in enumerate(cones):
        if cone is not None:
            center[k], half[k] = cone.track_center, cone.track_halfwidth
            lo[k], hi[k] = cone.speed_lo, cone.speed_hi
    return center, half, lo, hi


@kernel.register(DivergingFlightCertificate)
@guarded
def check_diverging(cert: DivergingFlightCertificate, problem: kernel.Problem) -> CheckResult:
    """Re-fly the straight tail, then prove every pair's witness over each aircraft's cone.

    Every aircraft whose end state lies in THM-ASL's invariant set takes the theorem's
    cone and speed bounds (proved forever); the others take the claimed cone and
    speeds, checked over the settled window, under A-SL. The premises of A-SL come
    from the problem (:class:`AircraftAssumptions`); the certificate's ``settle``,
    ``window``, ``settled_roll_deg``, ``track_tol`` and ``proved_after`` can only
    tighten them or lengthen the flight (see :class:`DivergingFlightCertificate`).
    """
    model, d = fleet_problem_parts(problem)
    a = assumptions_of(problem)
    n = model.n
    settle = max(_seconds(cert.settle, "settle"), a.settle)
    window = max(_seconds(cert.window, "window"), a.window)
    proved_after = _real(cert.proved_after, "proved_after", 0.0, MAX_TAIL_SECONDS)
    roll_bound = min(_real(cert.settled_roll_deg, "settled_roll_deg", 0.0, 90.0), a.settled_roll_deg)
    cert_tol = _real(cert.track_tol, "track_tol", 0.0, math.pi / 4)
    tol_window, tol_future = min(cert_tol, a.track_tol), max(cert_tol, a.track_tol)
    track = _array(cert.track, "track", (n,), -4 * math.pi, 4 * math.pi)
    lo = _array(cert.speed_lo, "speed_lo", (n,), 0.0, MAX_SPEED)
    hi = _array(cert.speed_hi, "speed_hi", (n,), 0.0, MAX_SPEED)
    # Whole periods covering the flight (the window only grows by rounding up).
    flown = max(settle + window, proved_after)
    periods = math.ceil(flown / model.period - 1e-9)
    rollout = _fly_tail(cert, model, d, STRAIGHT, periods * model.period)
    if isinstance(rollout, CheckResult):
        return rollout
    settle_steps = math.ceil(settle / model.dt - 1e-9)
    states = np.asarray(rollout.states[settle_steps:])
    positions = np.asarray(rollout.positions[settle_steps:])
    if positions.shape[0] < 2:
        return CheckResult.unknown("kernel: the settled window is empty")
    invariant = proved_straight_level(model) if a.thm_asl else None
    end_states = np.asarray(rollout.states[-1])
    cones = [None if invariant is None else invariant.covers(end_states[k]) for k in range(n)]
    assumed = np.array([c is None for c in cones], dtype=bool)
    if assumed.any():
        # A-SL's premises, for the aircraft THM-ASL does not cover.
        roll = np.abs(states[:, assumed, f16.PHI])
        if not np.all(roll <= math.radians(roll_bound)):
            return CheckResult.unknown(
                f"kernel: not settled: roll up to {math.degrees(float(np.nanmax(roll))):.2f} deg in the "
                f"window (bound {roll_bound:g} deg) of an aircraft outside THM-ASL's invariant set"
            )
        speed, heading = _window_velocities(positions[:, assumed], model.dt)
        gap = np.abs(np.mod(heading - track[assumed] + math.pi, 2 * math.pi) - math.pi)
        with np.errstate(over="raise", invalid="raise"):
            inside = (np.all(gap <= tol_window) and np.all(speed >= lo[assumed] + a.speed_slack)
                      and np.all(speed <= hi[assumed] - a.speed_slack))
        if not inside:
            return CheckResult.unknown(
                "kernel: a window velocity lies outside the claimed track/speed set "
                f"(cone {tol_window:.3g} rad, speed slack {a.speed_slack:g} ft/s)"
            )
    center, half, s_lo, s_hi = forever_velocity_sets(cones, track, tol_future, lo, hi)
    proved = n - int(assumed.sum())
    if proved == n:
        basis = f"{PROVED_TAG} for all {n} aircraft (each in the proved invariant set after {flown:g} s)"
    else:
        basis = (f"THM-ASL covers {proved} of {n} aircraft, the other {n - proved} {ASSUMED_TAG} "
                 f"(roll <= {roll_bound:g} deg, track cone {tol_future:.3g} rad)")
    if n == 1:
        return CheckResult.safe(cert, math.inf, f"kernel: single aircraft, straight flight "
                                f"(settle {settle:g} s, window {window:g} s); {basis}")
    i, j = pair_indices(n)
    w = _array(cert.witness, "witness", (i.size, 2), -2.0, 2.0)
    norms = np.hypot(w[:, 0], w[:, 1])
    if not np.all(np.abs(norms - 1.0) <= 1e-9):
        return CheckResult.unknown("kernel: witness directions must be unit vectors")
    w = w / norms[:, None]
    end = np.asarray(rollout.positions[-1])
    dp = end[i] - end[j]
    with np.errstate(over="raise", invalid="raise"):
        pos_m, vel_m = diverging_witness_margin(
            dp, w, center[i], center[j], np.stack([s_lo[i], s_hi[i]], 1),
            np.stack([s_lo[j], s_hi[j]], 1), half[i], half[j],
        )
        slack = ROUNDING * (1.0 + np.abs(end).max())
        # The velocity margin is computed in floats (arctan2, mod, cos, products: a few
        # ulps of the speeds, ~1e-12 ft/s at 1000 ft/s) and a computed 0 can be an exact
        # -4e-13: forever, that closes any position margin. Outward by ROUNDING per
        # ft/s of the largest speed (1e-7 ft/s at 1000 ft/s), as the positions are.
        vslack = ROUNDING * (1.0 + float(np.max(s_hi)))
        good = (pos_m - slack > d) & (vel_m >= vslack)
    if not np.all(good):
        p = int(np.argmax(~good))
        return CheckResult.unknown(
            f"kernel: witness fails for pair {i[p]}-{j[p]} (position margin {pos_m[p] - d:.1f} ft, "
            f"velocity margin {vel_m[p]:.3f} ft/s)"
        )
    return CheckResult.safe(
        cert, float(pos_m.min() - d),
        f"kernel: diverging straight flight checked for {periods * model.period:g} s flown "
        f"(settle {settle:g} s, window {window:g} s); {basis}",
    )


@kernel.register(CirclingCertificate)
@guarded
def check_circling(cert: CirclingCertificate, problem: kernel.Problem) -> CheckResult:
    """Re-fly transient + horizon at every step, re-check the circle fits and pair minima.

    Proved: limits and separation at every integration step of ``S + H`` seconds of
    circling (see :class:`CirclingCertificate`). Beyond: assumption A-CIRCLE.
    """
    model, d = fleet_problem_parts(problem)
    a = assumptions_of(problem)
    n = model.n
    omega = _real(cert.omega, "omega", -MAX_TURN_RATE, MAX_TURN_RATE)
    if not abs(omega) >= 1e-4:
        raise MalformedCertificate("certificate: omega must be a turn rate, |omega| >= 1e-4 rad/s")
    period = 2 * math.pi / abs(omega)
    if not period <= MAX_TAIL_SECONDS:
        # The horizon covers one period; the work must stay bounded by the kernel's own
        # longest flight (|omega| >= 1e-4 alone would let a certificate ask for 17 h).
        return CheckResult.unknown(
            f"kernel: one circle of {period:.0f} s exceeds the longest flight the kernel "
            f"re-flies ({MAX_TAIL_SECONDS:g} s)"
        )
    settle = max(_seconds(cert.settle, "settle"), a.circle_settle)
    horizon = max(_seconds(cert.window, "window"), a.circling_horizon, period)
    c = _array(cert.center, "center", (n, 2), -MAX_COORDINATE, MAX_COORDINATE)
    r = _array(cert.radius, "radius", (n,), 0.0, MAX_COORDINATE)
    ph = _array(cert.phase, "phase", (n,), -4 * math.pi, 4 * math.pi)
    dev = _array(cert.deviation, "deviation", (n,), 0.0, MAX_COORDINATE)
    settle_periods = math.ceil(settle / model.period - 1e-9)
    periods = settle_periods + math.ceil(horizon / model.period - 1e-9)
    rollout = _fly_tail(cert, model, d, CIRCLE, periods * model.period)
    if isinstance(rollout, CheckResult):
        return rollout
    settle_steps = round(settle_periods * model.period / model.dt)
    flown = periods * model.period
    with np.errstate(over="raise", invalid="raise"):
        pos = np.asarray(rollout.positions[settle_steps:])
        t = np.arange(pos.shape[0]) * model.dt
        ang = ph[None, :] + omega * t[:, None]
        ideal = c[None] + r[None, :, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        err = np.hypot(*(pos - ideal).transpose(2, 0, 1)).max(axis=0)
        slack = ROUNDING * (1.0 + np.abs(pos).max())
        fits = err <= dev + slack
    if not np.all(fits):
        k = int(np.argmax(~fits))
        return CheckResult.unknown(
            f"kernel: aircraft {k} strays {err[k]:.1f} ft from its claimed circle (claimed {dev[k]:.1f})"
        )
    sep = min_pairwise_distance(np.asarray(rollout.positions)) - d if n > 1 else math.inf
    what = (f"kernel: circling proved separated at every step for {flown:g} s "
            f"({settle_periods * model.period:g} s transient + {flown - settle_periods * model.period:g} s); "
            "beyond that the circle fit is assumed to persist (assumption A-CIRCLE, not proved)")
    if n == 1:
        return CheckResult.safe(cert, math.inf, what)
    i, j = pair_indices(n)
    with np.errstate(over="raise", invalid="raise"):
        # Each fit was accepted up to dev + slack, so each aircraft may lie dev + slack
        # off its ideal motion: one slack per aircraft, and a third for the rounding of
        # the ideal motions' minimum distance itself (cos, sin, hypot and the cancelling
        # difference of two norms: ~1e-15 of the coordinates, far below slack). Red team
        # 2: with one slack in all, a pair fitted at dev + 0.9 slack each was claimed
        # ~0.8 slack farther apart than its fits allow.
        low = circling_pair_min_distance(c[i], r[i], ph[i], c[j], r[j], ph[j]) - dev[i] - dev[j] - 3.0 * slack
        apart = low > d
    if not np.all(apart):
        p = int(np.argmax(~apart))
        return CheckResult.unknown(
            f"kernel: circles of aircraft {i[p]} and {j[p]} come within {low[p]:.1f} ft (< {d:g})"
        )
    return CheckResult.safe(cert, float(min(sep, low.min() - d)), what)


@kernel.register(PaperDivergenceCertificate)
@guarded
def check_paper(cert: PaperDivergenceCertificate, problem: kernel.Problem) -> CheckResult:
    """The paper's check, re-evaluated (sound only for the flown tail)."""
    model, d = fleet_problem_parts(problem)
    a = assumptions_of(problem)
    tail = max(_seconds(cert.tail, "tail"), a.paper_tail)
    increasing = max(_seconds(cert.increasing, "increasing"), a.paper_increasing)
    roll_limit = min(_real(cert.roll_limit_deg, "roll_limit_deg", 0.0, 90.0), a.paper_roll_limit_deg)
    tail = max(tail, increasing + model.dt)
    rollout = _fly_tail(cert, model, d, STRAIGHT, math.ceil(tail / model.period - 1e-9) * model.period)
    if isinstance(rollout, CheckResult):
        return rollout
    roll = np.abs(np.asarray(rollout.states[-1])[:, f16.PHI])
    if not np.all(roll < math.radians(roll_limit)):
        return CheckResult.unknown("kernel: roll not below the paper's limit at the end")
    if model.n > 1:
        k = max(1, math.ceil(increasing / model.dt - 1e-9))
        dist = pairwise_distances(np.asarray(rollout.positions[-k - 1:]))
        if not np.all(np.diff(dist, axis=0) > 0):
            return CheckResult.unknown("kernel: some pairwise distance is not increasing")
    return CheckResult.safe(cert, 0.0, "kernel: the paper's divergence condition (not sound)")
