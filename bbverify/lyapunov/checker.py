"""A checker and a look-ahead baseline controller that end sequences in an invariant ellipsoid.

Both are untrusted producers for Black-Box Simplex on a
:class:`~bbverify.plant.FeedbackModePlant`: :class:`LyapunovChecker` emits
:class:`~bbverify.kernel.lyapunov.LyapunovRolloutCertificate` s, which the decision
module re-checks in the kernel; :class:`EllipsoidLBC` proposes "the AC's command, a
saturated feedback until the state is back in the ellipsoid, then engage K".
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify import kernel
from bbverify._validation import as_finite_array, as_index, as_positive_float
from bbverify.errors import DimensionMismatch, InvalidArgument
from bbverify.kernel.lyapunov import (
    ConstrainedLinearSystem,
    LyapunovCertificate,
    LyapunovRolloutCertificate,
    ellipsoid_margin,
    linear_problem,
    rollout_margins,
)
from bbverify.plant import FeedbackModePlant, SafetySpec
from bbverify.sequence import CommandSequence
from bbverify.verdict import CheckResult

__all__ = ["EllipsoidLBC", "LyapunovChecker"]

FloatArray = NDArray[np.float64]


def _checked(system: ConstrainedLinearSystem, certificate: LyapunovCertificate) -> kernel.Problem:
    if not isinstance(certificate, LyapunovCertificate):
        raise InvalidArgument(f"certificate: expected a LyapunovCertificate, got {type(certificate).__name__}")
    problem = linear_problem(system, feedback=certificate.K)
    result = kernel.check(certificate, problem)
    if not result.is_safe:
        raise InvalidArgument(f"certificate: does not re-check in the kernel: {result.reason}")
    return problem


class LyapunovChecker:
    """Rollout checker whose terminal set is a kernel-checked invariant ellipsoid.

    Parameters
    ----------
    system
        The plant and constraints.
    certificate
        The invariant ellipsoid of the trusted feedback ``K`` (re-checked here once).
    tolerance
        The margin every state and input must clear (default 0).

    Attributes
    ----------
    problem
        The kernel problem (plant ``FeedbackModePlant(A, B, K)``), used by the
        decision module to re-check every certificate.

    Notes
    -----
    A sequence ``s`` (commands ``[u, mode]``) is safe from ``x`` when every state
    ``x_0 .. x_k`` is admissible, every applied input (``u``, or ``K x_i`` for the
    engage command) is within bounds, the last command is the engage command, and
    ``x_k`` lies in the ellipsoid. The first violated state or input is an UNSAFE
    counterexample; a final state outside the ellipsoid or a last command that does
    not engage ``K`` gives UNKNOWN ("forever" is not shown).
    """

    def __init__(self, system: ConstrainedLinearSystem, certificate: LyapunovCertificate, *, tolerance: float = 0.0) -> None:
        self.system = system
        self.certificate = certificate
        base = _checked(system, certificate)
        self.tolerance = as_positive_float(tolerance, "tolerance", allow_zero=True)
        self.problem = kernel.Problem(base.plant, base.spec, tolerance=self.tolerance, extra=base.extra)
        plant = self.problem.plant
        assert isinstance(plant, FeedbackModePlant)  # built by linear_problem with a feedback
        self.plant: FeedbackModePlant = plant
        self._P = np.asarray(certificate.P, dtype=np.float64)

    @property
    def spec(self) -> SafetySpec:
        """The admissible polytope as a safety specification."""
        return self.problem.spec

    def contains(self, x: FloatArray) -> bool:
        """True when ``x`` is shown inside the ellipsoid (with the rounding allowance)."""
        return ellipsoid_margin(self._P, self.certificate.level, np.asarray(x, dtype=np.float64)) >= 0.0

    def check(self, x: FloatArray, proposal: CommandSequence) -> CheckResult:
        """Roll ``proposal`` out from ``x`` and certify it, or return the first violation."""
        plant, tol = self.plant, self.tolerance
        x = as_finite_array(x, "x", shape=(plant.state_dim,))
        if not isinstance(proposal, CommandSequence):
            raise InvalidArgument(f"proposal: expected a CommandSequence, got {type(proposal).__name__}")
        if proposal.command_dim != plant.command_dim:
            raise DimensionMismatch(
                f"proposal: commands have {proposal.command_dim} entries, the plant takes {plant.command_dim}"
            )
        commands = proposal.commands
        if not plant.is_engage(commands[-1]):
            return CheckResult.unknown("the last command does not engage the trusted feedback K")
        rolled = rollout_margins(plant, self.system, self.problem.spec, x, commands, self.tolerance)
        if isinstance(rolled, CheckResult):
            return rolled
        margins, state = rolled
        if not self.contains(state):
            return CheckResult.unknown(f"the final state (step {len(proposal)}) is outside the ellipsoid")
        cert = LyapunovRolloutCertificate(
            x0=x, commands=commands, margins=margins, lyapunov=self.certificate, tolerance=tol,
        )
        return CheckResult.safe(cert, float(margins.min()))


class EllipsoidLBC:
    """Look-ahead baseline controller: ``[z, sat(G x_1), .., sat(G x_j), engage K]``.

    Parameters
    ----------
    plant
        The feedback-mode plant (its model is used for the look-ahead).
    certificate
        The invariant ellipsoid of ``plant.K``.
    umax
        (m,) input bounds used to saturate the continuation.
    gain
        (m, n) the continuation's feedback ``G`` (default: ``plant.K``); a more
        aggressive gain than ``K`` brings the state back sooner.
    horizon
        Most continuation steps (default 50).

    Notes
    -----
    After the AC's command ``z``, the continuation applies ``clip(G x, -umax, umax)``
    open loop until the predicted state is inside the ellipsoid, then appends the
    engage command. It is untrusted: the checker and the kernel decide. When the
    prediction does not reach the ellipsoid within ``horizon`` steps the proposal
    still ends with "engage" and will simply be rejected.
    """

    def __init__(
        self, plant: FeedbackModePlant, certificate: LyapunovCertificate, umax: Any, *,
        gain: Any | None = None, horizon: int = 50,
    ) -> None:
        if not isinstance(plant, FeedbackModePlant):
            raise InvalidArgument(f"plant: expected a FeedbackModePlant, got {type(plant).__name__}")
        self.plant = plant
        self.certificate = certificate
        self.umax = as_finite_array(umax, "umax", shape=(plant.input_dim,))
        self.gain = plant.K if gain is None else as_finite_array(gain, "gain", shape=(plant.input_dim, plant.state_dim))
        self.horizon = as_index(horizon, "horizon")
        self._P = np.asarray(certificate.P, dtype=np.float64)

    def __call__(self, x: FloatArray, z: FloatArray) -> CommandSequence:
        """The proposal from ``x`` starting with the AC's command ``z``."""
        plant = self.plant
        rows = [np.asarray(z, dtype=np.float64)]
        state = plant.step(x, rows[0])
        for _ in range(self.horizon):
            if ellipsoid_margin(self._P, self.certificate.level, state) >= 0.0:
                break
            cmd = plant.open_loop(np.clip(self.gain @ state, -self.umax, self.umax))
            rows.append(cmd)
            state = plant.step(state, cmd)
        rows.append(plant.engage)
        return CommandSequence(np.array(rows))
