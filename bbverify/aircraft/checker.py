"""The DM's checker for F-16 fleets: producers of the aircraft certificates.

:class:`FleetChecker` flies a proposed command sequence through the fleet model,
checks model limits and horizontal separation at every integration step, and builds
the terminal evidence for the repeated last command (diverging straight flight,
circling, or the paper's condition). Its certificates re-check in the kernel
(:mod:`bbverify.aircraft.certificates`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bbverify import kernel
from bbverify._validation import as_finite_array
from bbverify.aircraft import f16
from bbverify.aircraft.certificates import (
    ASSUMPTIONS_KEY,
    AircraftAssumptions,
    CirclingCertificate,
    DivergingFlightCertificate,
    FleetRolloutCertificate,
    PaperDivergenceCertificate,
    check_flight,
    forever_velocity_sets,
    proved_straight_level,
)
from bbverify.aircraft.f16._constants import G0
from bbverify.aircraft.f16.asl import ProvedCone
from bbverify.aircraft.fleet import (
    CIRCLE,
    STRAIGHT,
    FleetModel,
    FleetPlant,
    is_valid_codes,
)
from bbverify.aircraft.geometry import (
    circling_pair_min_distance,
    diverging_witness_margin,
    min_pairwise_distance,
    pair_indices,
    pairwise_distances,
    ray_min_distance,
)
from bbverify.certificates import TerminalCertificate
from bbverify.errors import DimensionMismatch, InvalidArgument
from bbverify.plant import SafetySpec
from bbverify.sequence import CommandSequence
from bbverify.verdict import CheckResult, Counterexample

__all__ = ["FleetChecker", "TerminalSettings", "fleet_problem"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TerminalSettings:
    """Parameters of the terminal evidence the checker builds.

    Attributes
    ----------
    kind
        ``"diverging"`` (default, sound under A-SL) or ``"paper"`` (the paper's
        condition, not sound).
    settle, window
        Seconds of straight flight flown before and during the settled window.
    track_tol_deg
        Track tolerance of the A-SL velocity set, deg.
    speed_slack
        Added on both sides of the observed window speeds, ft/s.
    settled_roll_deg
        Roll bound through the window.
    circle_settle
        Seconds of circling transient before the fitted period.
    paper_tail, paper_increasing
        The paper variant's tail and "increasing for several seconds".
    proved_extension
        Seconds of STRAIGHT flight the diverging evidence may add after settle +
        window (whole periods) until every aircraft lies in THM-ASL's invariant set,
        so that the certificate rests on the theorem rather than on A-SL; 0 never
        extends (aircraft already inside at settle + window are still proved).
    """

    kind: str = "diverging"
    settle: float = 10.0
    window: float = 6.0
    track_tol_deg: float = 0.1
    speed_slack: float = 1.0
    settled_roll_deg: float = 0.5
    circle_settle: float = 30.0
    paper_tail: float = 6.0
    paper_increasing: float = 4.0
    proved_extension: float = 20.0

    def __post_init__(self) -> None:
        if self.kind not in ("diverging", "paper"):
            raise InvalidArgument(f"kind: expected 'diverging' or 'paper', got {self.kind!r}")
        if not (isinstance(self.proved_extension, float | int) and 0.0 <= self.proved_extension <= 600.0):
            raise InvalidArgument(
                f"proved_extension: expected seconds in [0, 600], got {self.proved_extension!r}"
            )

    def check_granted(self, a: AircraftAssumptions) -> None:
        """Raise unless every certificate these settings produce needs only what ``a`` grants.

        A producer must never emit a certificate that needs a looser assumption
        premise than the trusted problem grants (issue #14).
        """
        looser = [
            name for name, ok in (
                ("settle", self.settle >= a.settle),
                ("window", self.window >= a.window),
                ("settled_roll_deg", self.settled_roll_deg <= a.settled_roll_deg),
                ("track_tol_deg", math.radians(self.track_tol_deg) <= a.track_tol),
                ("speed_slack", self.speed_slack >= a.speed_slack),
                ("circle_settle", self.circle_settle >= a.circle_settle),
                ("paper_tail", self.paper_tail >= a.paper_tail),
                ("paper_increasing", self.paper_increasing >= a.paper_increasing),
            ) if not ok
        ]
        if looser:
            raise InvalidArgument(
                f"terminal: settings {looser} are looser than the problem's assumptions grant ({a})"
            )


def _best_witness(
    rel: FloatArray, dv: FloatArray, track_i: FloatArray, track_j: FloatArray,
    speed_i: FloatArray, speed_j: FloatArray, tol_i: FloatArray, tol_j: FloatArray, d: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per pair, a witness among directions between unit(dp) and unit(dv): unit(dp)
    when it passes, else the one that maximises the smaller of the two margins
    (position margin over d, velocity margin in ft/s scaled by 10 s); returns (w,
    position margin, velocity margin). A pair passes here iff some direction of the
    search passes (the same answer as maximising for every pair)."""
    a_p = np.arctan2(rel[:, 1], rel[:, 0])
    a_v = np.arctan2(dv[:, 1], dv[:, 0])
    gap = np.mod(a_v - a_p + math.pi, 2 * math.pi) - math.pi
    best_w = np.stack([np.cos(a_p), np.sin(a_p)], 1)
    best_p, best_v = diverging_witness_margin(rel, best_w, track_i, track_j, speed_i, speed_j, tol_i, tol_j)
    best_score = np.minimum(best_p - d, 10.0 * best_v)
    # Pairs the first direction already proves keep it (the search could only raise
    # their score, never turn a pass into a fail): far, diverging pairs (most of a large
    # fleet) cost one test; the rest search as before.
    todo = np.flatnonzero(~((best_p > d) & (best_v >= 0)))
    if todo.size == 0:
        return best_w, best_p, best_v
    rel_t, a_pt, gap_t = rel[todo], a_p[todo], gap[todo]
    args_t = (track_i[todo], track_j[todo], speed_i[todo], speed_j[todo], tol_i[todo], tol_j[todo])
    for f in np.linspace(0.1, 1.0, 10):
        ang = a_pt + f * gap_t
        w = np.stack([np.cos(ang), np.sin(ang)], 1)
        pm, vm = diverging_witness_margin(rel_t, w, *args_t)
        score = np.minimum(pm - d, 10.0 * vm)
        better = score > best_score[todo]
        rows = todo[better]
        best_w[rows], best_p[rows], best_v[rows], best_score[rows] = (
            w[better], pm[better], vm[better], score[better]
        )
    return best_w, best_p, best_v


def fleet_problem(
    model: FleetModel, safety_distance: float, assumptions: AircraftAssumptions | None = None
) -> kernel.Problem:
    """The kernel problem of a fleet with a horizontal safety distance (ft).

    ``assumptions`` are the premises of A-SL, the circling horizon and the paper's
    tail the kernel grants (:class:`~bbverify.aircraft.certificates.AircraftAssumptions`;
    its documented defaults when None), stored in ``extra[ASSUMPTIONS_KEY]``.
    """
    if assumptions is None:
        assumptions = AircraftAssumptions()
    if not isinstance(assumptions, AircraftAssumptions):
        raise InvalidArgument(f"assumptions: expected AircraftAssumptions, got {type(assumptions).__name__}")
    if not (math.isfinite(safety_distance) and safety_distance >= 0):
        raise InvalidArgument(f"safety_distance: expected a finite number >= 0, got {safety_distance!r}")
    n = model.n

    def separation(x: FloatArray) -> float:
        if n == 1:
            return math.inf
        pos = x.reshape(n, f16.NUM_STATES)[:, [f16.PN, f16.PE]]
        return float(pairwise_distances(pos).min() - safety_distance)

    def limits(x: FloatArray) -> float:
        return float(f16.limit_margins(x.reshape(n, f16.NUM_STATES)).min())

    return kernel.Problem(
        plant=FleetPlant(model),
        spec=SafetySpec({"separation": separation, "model_limits": limits}),
        extra={"fleet_model": model, "safety_distance": float(safety_distance),
               ASSUMPTIONS_KEY: assumptions},
        command_spec=SafetySpec({"code": lambda u: 0.0 if is_valid_codes(u) else -1.0}),
    )


class FleetChecker:
    """Check fleet command sequences for permanent safety.

    Parameters
    ----------
    model
        The fleet model (the plant, by the architecture's assumption).
    safety_distance
        Horizontal separation every pair must keep at every integration step, ft.
    terminal
        How to certify the repeated STRAIGHT command (:class:`TerminalSettings`).

    accept_flights
        Take the flights an LBC offers (:meth:`offer_flight`) instead of flying the
        same sequence again (default False). Only for a DM that re-checks every
        certificate in the kernel (``recheck=True``): the kernel flies the sequence
        and the tail itself, so an offered flight can shorten the producer's work
        but never change a verdict that counts.

    Notes
    -----
    A sequence must end in a command that has a terminal certificate: STRAIGHT for
    every aircraft (diverging straight flight, or the paper's condition) or CIRCLE
    for every aircraft (circling). Anything else is UNKNOWN.
    """

    def __init__(
        self, model: FleetModel, safety_distance: float, terminal: TerminalSettings | None = None,
        assumptions: AircraftAssumptions | None = None, *, accept_flights: bool = False,
    ) -> None:
        self.accept_flights = bool(accept_flights)
        self._offered: tuple[bytes, f16.Rollout, f16.Rollout] | None = None
        self.model = model
        self.safety_distance = float(safety_distance)
        self.terminal = terminal or TerminalSettings()
        self.problem = fleet_problem(model, self.safety_distance, assumptions)
        self.assumptions: AircraftAssumptions = self.problem.extra[ASSUMPTIONS_KEY]
        self.terminal.check_granted(self.assumptions)

    @property
    def spec(self) -> SafetySpec:
        """The per-state safety specification (used for trace margins)."""
        return self.problem.spec

    # --- producers of terminal evidence ------------------------------------------
    def certify_terminal(self, state: FloatArray, command: FloatArray) -> TerminalCertificate | str:
        """Terminal evidence for the repeated ``command`` from fleet ``state``, or why not."""
        u = np.asarray(command, dtype=np.float64)
        if np.all(u == STRAIGHT):
            if self.terminal.kind == "paper":
                return self._paper(state, u)
            return self._diverging(state, u)
        if np.all(u == CIRCLE):
            return self._circling(state, u)
        return "the last command is neither STRAIGHT nor CIRCLE for every aircraft"

    def quick_diverging(self, state: FloatArray) -> bool:
        """Cheap necessary-looking test: straight-line extrapolations stay apart now."""
        n = self.model.n
        if n == 1:
            return True
        x = np.asarray(state).reshape(n, f16.NUM_STATES)
        pos = x[:, [f16.PN, f16.PE]]
        vel = x[:, [f16.VT]] * np.stack([np.cos(x[:, f16.PSI]), np.sin(x[:, f16.PSI])], 1)
        i, j = pair_indices(n)
        return bool(np.all(ray_min_distance(pos[i] - pos[j], vel[i] - vel[j]) > self.safety_distance))

    @property
    def straight_tail_periods(self) -> int:
        """Periods of STRAIGHT flight the diverging evidence flies (settle + window)."""
        ts = self.terminal
        return math.ceil((ts.settle + ts.window) / self.model.period - 1e-9)

    def _diverging(self, state: FloatArray, u: FloatArray) -> DivergingFlightCertificate | str:
        m = self.model
        x = np.asarray(state).reshape(m.n, f16.NUM_STATES)
        rollout = m.simulate(x, np.tile(u, (self.straight_tail_periods, 1)), record_every=1)
        return self.diverging_from_tail(state, rollout)

    def diverging_from_tail(self, state: FloatArray, rollout: f16.Rollout) -> DivergingFlightCertificate | str:
        """Diverging-flight evidence from ``state`` given its STRAIGHT tail, or why not.

        ``rollout`` must be the flight of :attr:`straight_tail_periods` periods of
        STRAIGHT from ``state`` with every state recorded (``record_every=1``), as
        :meth:`certify_terminal` flies it; the LBC passes one assembled from reused
        per-aircraft flights. The DM never takes it on trust: its own check flies
        the tail again, and the kernel flies it once more.
        """
        ts, m, d = self.terminal, self.model, self.safety_distance
        u = np.full(m.n, float(STRAIGHT))
        failure = check_flight(rollout, d)
        if failure is not None:
            return f"flying straight: {failure.reason}"
        states, positions = np.asarray(rollout.states), np.asarray(rollout.positions)
        proof = self._proved_cones(states, positions)
        if isinstance(proof, str):
            return proof
        cones, proved_after, states, positions = proof
        n = m.n
        assumed = np.array([c is None for c in cones], dtype=bool)
        k0 = round(ts.settle / m.dt)
        dp = np.diff(positions[k0:], axis=0) / m.dt
        speed = np.hypot(dp[..., 0], dp[..., 1])
        heading = np.arctan2(dp[..., 1], dp[..., 0])
        track = heading[-1]
        tol = math.radians(ts.track_tol_deg)
        if assumed.any():
            # A-SL's premises, for the aircraft outside THM-ASL's invariant set.
            roll = np.abs(states[k0:, assumed, f16.PHI])
            if roll.max() > math.radians(ts.settled_roll_deg):
                return f"not settled after {ts.settle} s (roll {math.degrees(roll.max()):.1f} deg)"
            gap = np.abs(np.mod(heading[:, assumed] - track[assumed] + math.pi, 2 * math.pi) - math.pi)
            if gap.max() > tol:
                return f"track still turning in the window ({math.degrees(gap.max()):.2f} deg)"
        # The kernel requires the window speeds inside [lo + slack, hi - slack] for the
        # problem's slack (<= ours); 1e-6 ft/s more absorbs the rounding of lo + slack.
        lo = np.maximum(speed.min(axis=0) - ts.speed_slack - 1e-6, 0.0)
        hi = speed.max(axis=0) + ts.speed_slack + 1e-6
        # The velocity sets the kernel will use: THM-ASL's cone where it covers.
        center, half, s_lo, s_hi = forever_velocity_sets(cones, track, tol, lo, hi)
        if n == 1:
            w = np.zeros((0, 2))
        else:
            i, j = pair_indices(n)
            end = positions[-1]
            rel = end[i] - end[j]
            w, pos_m, vel_m = _best_witness(
                rel, dp[-1, i] - dp[-1, j], center[i], center[j],
                np.stack([s_lo[i], s_hi[i]], 1), np.stack([s_lo[j], s_hi[j]], 1), half[i], half[j], d,
            )
            bad = (pos_m <= d) | (vel_m < 0)
            if bad.any():
                p = int(np.argmax(bad))
                return f"pair {i[p]}-{j[p]} is not diverging (velocity margin {vel_m[p]:.2f} ft/s)"
        return DivergingFlightCertificate(
            state=np.asarray(state, dtype=np.float64).reshape(-1), command=u, settle=ts.settle,
            window=ts.window, settled_roll_deg=ts.settled_roll_deg, track_tol=tol, track=track,
            speed_lo=lo, speed_hi=hi, witness=w, proved_after=proved_after,
        )

    def _proved_cones(
        self, states: FloatArray, positions: FloatArray
    ) -> tuple[list[ProvedCone | None], float, FloatArray, FloatArray] | str:
        """THM-ASL's cones at the end of the straight tail, extended while that helps.

        Returns the per-aircraft cones (None: outside the invariant set), the
        certificate's ``proved_after`` and the states and positions of the flight the
        kernel will check. ``proved_after`` is 0 when the tail as flown is used (every
        aircraft proved already, or no extension of at most ``proved_extension``
        seconds brings them all in), else the seconds of the extended flight. A
        string says why the extension failed (a limit or a separation).
        """
        m, d = self.model, self.safety_distance
        invariant = proved_straight_level(m) if self.assumptions.thm_asl else None
        if invariant is None:
            return [None] * m.n, 0.0, states, positions
        cones = [invariant.covers(x) for x in states[-1]]
        extra = math.floor(self.terminal.proved_extension / m.period + 1e-9)
        if all(c is not None for c in cones) or extra < 1:
            return cones, 0.0, states, positions
        u = np.full(m.n, float(STRAIGHT))
        ext = m.simulate(states[-1], np.tile(u, (extra, 1)), record_every=1)
        spp = m.steps_per_period
        ext_states, ext_positions = np.asarray(ext.states), np.asarray(ext.positions)
        for k in range(1, extra + 1):
            if ext.completed_steps < k * spp:
                break
            at = [invariant.covers(x) for x in ext_states[k * spp]]
            if all(c is not None for c in at):
                failure = check_flight(ext, d, last_step=k * spp)
                if failure is not None:
                    return f"flying straight into THM-ASL's set: {failure.reason}", 0.0
                periods = (states.shape[0] - 1) // spp + k
                return (at, periods * m.period,
                        np.concatenate([states, ext_states[1 : k * spp + 1]]),
                        np.concatenate([positions, ext_positions[1 : k * spp + 1]]))
        return cones, 0.0, states, positions

    def _paper(self, state: FloatArray, u: FloatArray) -> PaperDivergenceCertificate | str:
        ts, m = self.terminal, self.model
        periods = round(ts.paper_tail / m.period)
        rollout = m.simulate(np.asarray(state).reshape(m.n, -1), np.tile(u, (periods, 1)), record_every=1)
        failure = check_flight(rollout, self.safety_distance)
        if failure is not None:
            return f"flying straight: {failure.reason}"
        if np.any(np.abs(np.asarray(rollout.states[-1])[:, f16.PHI]) >= math.radians(15.0)):
            return "roll not below 15 deg"
        if m.n > 1:
            k = round(ts.paper_increasing / m.dt)
            dist = pairwise_distances(np.asarray(rollout.positions[-k - 1:]))
            if not np.all(np.diff(dist, axis=0) > 0):
                return "a pairwise distance is not increasing"
        return PaperDivergenceCertificate(
            state=np.asarray(state, dtype=np.float64).reshape(-1), command=u,
            tail=ts.paper_tail, increasing=ts.paper_increasing,
        )

    def _circling(self, state: FloatArray, u: FloatArray) -> CirclingCertificate | str:
        ts, m, d = self.terminal, self.model, self.safety_distance
        x = np.asarray(state).reshape(m.n, f16.NUM_STATES)
        # Ideal level-turn rate g tan(bank) / v gives the first window; a window of
        # whole decision periods covering at least 1.1 turns.
        omega = G0 * math.tan(math.radians(abs(m.circle_bank_deg))) / m.v_set
        # The kernel flies (and checks) the problem's circling horizon: the fit must
        # hold over all of it.
        horizon = self.assumptions.circling_horizon
        for _ in range(2):
            window = m.period * math.ceil(max(1.1 * 2 * math.pi / abs(omega), horizon) / m.period - 1e-9)
            periods = round((ts.circle_settle + window) / m.period)
            rollout = m.simulate(x, np.tile(u, (periods, 1)), record_every=1)
            failure = check_flight(rollout, d)
            if failure is not None:
                return f"circling: {failure.reason}"
            k0 = round(ts.circle_settle / m.dt)
            pos = np.asarray(rollout.positions[k0:])
            t = np.arange(pos.shape[0]) * m.dt
            psi = np.unwrap(np.asarray(rollout.states[k0:])[..., f16.PSI], axis=0)
            # The common rate: the mean heading rate over the window.
            omega = float(np.mean((psi[-1] - psi[0]) / t[-1]))
            if window + 1e-9 >= 2 * math.pi / abs(omega):
                return self._fit_circles(state, u, pos, t, omega, window)
        return "the turn is slower than the window allows"

    def _fit_circles(
        self, state: FloatArray, u: FloatArray, pos: FloatArray, t: FloatArray, omega: float, window: float
    ) -> CirclingCertificate | str:
        m, d = self.model, self.safety_distance
        # Least squares for centre and the complex amplitude of a uniform circle with
        # the common rate: p(t) = c + a cos(omega t) + b sin(omega t) per coordinate.
        basis = np.stack([np.ones_like(t), np.cos(omega * t), np.sin(omega * t)], 1)
        coef, *_ = np.linalg.lstsq(basis, pos.reshape(pos.shape[0], -1), rcond=None)
        coef = coef.reshape(3, m.n, 2)
        center = coef[0]
        # p = c + r (cos(ph + w t), sin(ph + w t)): north = r cos ph cos wt - r sin ph sin wt.
        r_cos, r_sin = coef[1, :, 0], -coef[2, :, 0]
        radius = np.hypot(r_cos, r_sin)
        phase = np.arctan2(r_sin, r_cos)
        ang = phase[None] + omega * t[:, None]
        ideal = center[None] + radius[None, :, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
        err = np.hypot(*(pos - ideal).transpose(2, 0, 1)).max(axis=0)
        deviation = err * 1.05 + 1.0
        if m.n > 1:
            i, j = pair_indices(m.n)
            low = circling_pair_min_distance(center[i], radius[i], phase[i], center[j], radius[j], phase[j])
            low = low - deviation[i] - deviation[j]
            if np.any(low <= d):
                p = int(np.argmin(low))
                return f"circles of aircraft {i[p]} and {j[p]} come within {low[p]:.0f} ft"
        return CirclingCertificate(
            state=np.asarray(state, dtype=np.float64).reshape(-1), command=u,
            settle=self.terminal.circle_settle, window=window, omega=omega, center=center,
            radius=radius, phase=phase, deviation=deviation,
        )

    # --- flights offered by the LBC ----------------------------------------------------
    @staticmethod
    def _flight_key(x: FloatArray, commands: FloatArray) -> bytes:
        return (np.ascontiguousarray(x, dtype=np.float64).tobytes() + b"|"
                + np.ascontiguousarray(commands, dtype=np.float64).tobytes())

    def offer_flight(self, x: FloatArray, commands: FloatArray, flight: f16.Rollout, tail: f16.Rollout) -> None:
        """Remember the flight of ``commands`` from ``x`` and the STRAIGHT tail after it.

        ``flight`` holds positions and admissibility at every integration step of the
        whole sequence and (at least) its final state as ``states[-1]``; ``tail`` is
        the :attr:`straight_tail_periods` STRAIGHT tail from that final state with
        every state recorded. The next :meth:`check` of exactly this ``(x, commands)``
        uses them instead of flying (only with ``accept_flights``; one offer is kept).
        """
        if self.accept_flights:
            self._offered = (self._flight_key(x, commands), flight, tail)

    def _take_offer(self, x: FloatArray, commands: FloatArray) -> tuple[f16.Rollout, f16.Rollout] | None:
        offer = self._offered  # one read: an abandoned LBC may offer concurrently
        if (offer is None or not self.accept_flights or self.terminal.kind != "diverging"
                or not np.all(commands[-1] == STRAIGHT)):
            return None
        key, flight, tail = offer
        if key != self._flight_key(x, commands):
            return None
        return flight, tail

    # --- the checker protocol -----------------------------------------------------------
    def check(self, x: FloatArray, proposal: CommandSequence) -> CheckResult:
        """Fly ``proposal`` from fleet state ``x`` and certify it, or say why not."""
        m, d = self.model, self.safety_distance
        x = as_finite_array(x, "x", shape=(m.n * f16.NUM_STATES,))
        if not isinstance(proposal, CommandSequence):
            raise InvalidArgument(f"proposal: expected a CommandSequence, got {type(proposal).__name__}")
        if proposal.command_dim != m.n:
            raise DimensionMismatch(f"proposal: commands have {proposal.command_dim} entries, expected {m.n}")
        commands = proposal.commands
        for k, row in enumerate(commands):
            if not is_valid_codes(row):
                return CheckResult.unsafe(
                    Counterexample(k, "command:code", -1.0, np.array(x)),
                    f"command {k} holds an invalid code (integers 0..7 only)",
                )
        offered = self._take_offer(x, commands)
        if offered is None:
            rollout = m.simulate(x.reshape(m.n, f16.NUM_STATES), commands)
        else:
            rollout = offered[0]
        failure = check_flight(rollout, d)
        if failure is not None:
            return failure
        final = np.asarray(rollout.states[-1]).reshape(-1)
        if offered is None:
            evidence = self.certify_terminal(final, commands[-1])
        else:
            evidence = self.diverging_from_tail(final, offered[1])
        if isinstance(evidence, str):
            return CheckResult.unknown(f"terminal not certified after {len(proposal)} commands: {evidence}")
        sep = min_pairwise_distance(np.asarray(rollout.positions)) if m.n > 1 else math.inf
        cert = FleetRolloutCertificate(x0=x, commands=commands, min_separation=sep, terminal=evidence)
        return CheckResult.safe(cert, sep - d)
