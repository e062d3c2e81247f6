"""The classical Simplex architecture (Seto and Sha), beside Black-Box Simplex.

Classical Simplex needs a *verified* baseline controller and a recoverable region,
obtained offline: here the state feedback ``K`` and the invariant ellipsoid
``E = {x : x^T P x <= level}`` of a kernel-checked
:class:`~bbverify.kernel.lyapunov.LyapunovCertificate` (synthesise one with
:func:`bbverify.lyapunov.synthesize_lyapunov`). One step from ``x`` in ``E``:

1. ``z = ac(x)``                                   (untrusted, capped by ac_deadline)
2. if ``z`` is admissible (finite, the right shape, inputs within bounds) and the
   next state ``A x + B z`` lies in ``E`` (with its rounding allowance), apply ``z``;
3. otherwise apply the baseline ``K x`` (the engage command of the
   :class:`~bbverify.plant.FeedbackModePlant`).

Switching back is immediate: every step judges the AC's command on its own. Since
``E`` is invariant under ``K`` and inside the admissible set, every state stays in
``E`` and is admissible, whatever the AC does (for a deterministic plant equal to
the model). A faulty AC (raises, hangs past its deadline, NaN, wrong shape) gets the
baseline. The AC gets a fresh copy of ``x``, and its command crosses into trusted
data in :mod:`bbverify.boundary` inside its deadline-capped call.

The runner has Black-Box Simplex's interfaces: the same ``ac(x) -> command`` (here
commands are ``[u, mode]`` of the feedback-mode plant), :class:`StepRecord` s and a
:class:`~bbverify.trace.Trace` whose ``sources`` are ``"advanced"`` (the AC's command
actuated) or ``"baseline"`` (``K`` actuated), so the two architectures compare alike.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify import kernel
from bbverify._validation import as_finite_array, as_index, as_positive_float
from bbverify.architecture import StepRecord, call_converted, records_to_trace
from bbverify.boundary import read_command, trusted_state, untrusted_copy
from bbverify.decision import Decision
from bbverify.errors import InvalidArgument
from bbverify.isolation import InProcessRunner, ProcessRunner
from bbverify.kernel.lyapunov import (
    ConstrainedLinearSystem,
    LyapunovCertificate,
    ellipsoid_margin,
    linear_problem,
)
from bbverify.plant import FeedbackModePlant
from bbverify.trace import SOURCE_ADVANCED, Trace
from bbverify.verdict import Verdict
from reach import _tolerance as tol

__all__ = ["SOURCE_BASELINE", "ClassicalSimplex"]

FloatArray = NDArray[np.float64]

SOURCE_BASELINE = "baseline"


class ClassicalSimplex:
    """Classical Simplex: an untrusted AC, a verified feedback ``K`` and its ellipsoid.

    Parameters
    ----------
    plant
        The plant (simulated here), a :class:`~bbverify.plant.FeedbackModePlant`
        whose ``K`` is the certificate's.
    ac
        ``ac(x) -> z``, a command ``[u, mode]`` of shape ``(m + 1,)``.
    certificate
        The invariant ellipsoid of ``K`` (re-checked by the kernel here; an
        unchecked one is refused).
    system
        The plant's constraints (``A``, ``B`` must be the plant's).
    ac_deadline
        Seconds the AC may take (None: no cap).
    isolation
        ``None`` (in-process) or ``"process"`` (a worker process), as for
        :class:`~bbverify.architecture.BlackBoxSimplex`.
    sandbox
        With ``isolation="process"``, the worker's seccomp filter (default on), as
        for :class:`~bbverify.architecture.BlackBoxSimplex`.

    Raises
    ------
    InvalidArgument
        If the certificate does not re-check, or belongs to another plant.

    Examples
    --------
    >>> import numpy as np
    >>> from bbverify.kernel.lyapunov import ConstrainedLinearSystem
    >>> from bbverify.lyapunov import synthesize_lyapunov
    >>> sys = ConstrainedLinearSystem(A=[[1.1]], B=[[1.0]], H=[[1.0], [-1.0]],
    ...                               h=[1.0, 1.0], umax=[0.5])
    >>> cert = synthesize_lyapunov(sys)
    >>> plant = FeedbackModePlant(sys.A, sys.B, cert.K)
    >>> push = lambda x: np.array([0.5, 0.0])   # an AC that always pushes right
    >>> simplex = ClassicalSimplex(plant, push, cert, sys)
    >>> trace = simplex.run(np.zeros(1), steps=20)
    >>> bool(np.all(np.abs(trace.states) <= 1.0)), trace.sources[:2]
    (True, ('advanced', 'baseline'))
    """

    def __init__(
        self,
        plant: FeedbackModePlant,
        ac: Callable[[FloatArray], Any],
        certificate: LyapunovCertificate,
        system: ConstrainedLinearSystem,
        ac_deadline: float | None = None,
        isolation: str | None = None,
        sandbox: bool = True,
    ) -> None:
        if not isinstance(plant, FeedbackModePlant):
            raise InvalidArgument(f"plant: expected a FeedbackModePlant, got {type(plant).__name__}")
        if not callable(ac):
            raise InvalidArgument("ac: expected a callable ac(x)")
        if not isinstance(certificate, LyapunovCertificate):
            raise InvalidArgument(f"certificate: expected a LyapunovCertificate, got {type(certificate).__name__}")
        if not isinstance(system, ConstrainedLinearSystem):
            raise InvalidArgument(f"system: expected a ConstrainedLinearSystem, got {type(system).__name__}")
        if not (np.array_equal(plant.A, system.A) and np.array_equal(plant.B, system.B)
                and np.array_equal(plant.K, np.asarray(certificate.K))):
            raise InvalidArgument("plant: its A, B and K must be the system's and the certificate's")
        result = kernel.check(certificate, linear_problem(system, feedback=plant.K))
        if not result.is_safe:
            raise InvalidArgument(f"certificate: does not re-check in the kernel: {result.reason}")
        self.ac_deadline = None if ac_deadline is None else as_positive_float(ac_deadline, "ac_deadline")
        if isolation is None:
            self._runner: InProcessRunner | ProcessRunner = InProcessRunner({"ac": ac})
        elif isolation == "process":
            self._runner = ProcessRunner({"ac": ac}, sandbox=sandbox)
        else:
            raise InvalidArgument(f"isolation: expected None or 'process', got {isolation!r}")
        self.plant = plant
        self.system = system
        self.certificate = certificate
        self.spec = system.safety_spec()
        self._P = np.asarray(certificate.P, dtype=np.float64)
        self._absA = np.abs(plant.A)
        self._absB = np.abs(plant.B)
        n, m = plant.state_dim, plant.input_dim
        self._gamma = tol.gamma(n + m)

    def close(self) -> None:
        """Stop the controller worker process, if any."""
        self._runner.close()

    def __enter__(self) -> ClassicalSimplex:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def contains(self, x: FloatArray, error: FloatArray | float = 0.0) -> bool:
        """True when every state within ``error`` of ``x`` is shown inside the ellipsoid."""
        return ellipsoid_margin(self._P, self.certificate.level, np.asarray(x, dtype=np.float64), error) >= 0.0

    def is_safe_command(self, x: FloatArray, z: FloatArray) -> tuple[bool, str]:
        """The switching rule: may ``z`` actuate at ``x`` (a state in the ellipsoid)?"""
        plant = self.plant
        if plant.is_engage(z):
            return True, "the AC engaged the baseline feedback"
        m = plant.input_dim
        if z[m] != 0.0:
            return False, f"the AC's mode entry is {z[m]!r}, not 0 (open loop) or 1 (engage)"
        u = z[:m]
        if not np.all(np.abs(u) <= self.system.umax):
            return False, "the AC's command exceeds the input bounds"
        with np.errstate(over="ignore", invalid="ignore"):
            x_next = plant.A @ x + plant.B @ u
            # The exact A x + B u is within gamma(n + m) (|A| |x| + |B| |u|) of the float one.
            error = self._gamma * (self._absA @ np.abs(x) + self._absB @ np.abs(u))
        if not (np.all(np.isfinite(x_next)) and self.contains(x_next, error)):
            return False, "the AC's command would leave the recoverable ellipsoid"
        return True, "the next state stays in the recoverable ellipsoid"

    def step(self, x: FloatArray, w: FloatArray | None = None) -> StepRecord:
        """Run one step from ``x`` (``w`` must be None: the plant is deterministic)."""
        plant = self.plant
        x = trusted_state(x, plant.state_dim)
        start = time.perf_counter()
        m = plant.command_dim
        z: FloatArray | None
        z, fault = call_converted(
            self._runner, "ac", (untrusted_copy(x),), self.ac_deadline,
            lambda value: read_command(value, m, "AC command"),
        )
        ac_time = time.perf_counter() - start
        decision: Decision | None = None
        start = time.perf_counter()
        if z is not None:
            ok, reason = self.is_safe_command(x, z)
            decision = Decision(ok, Verdict.SAFE if ok else Verdict.UNKNOWN, reason, time.perf_counter() - start)
        u = z if (z is not None and decision is not None and decision.accepted) else plant.engage
        source = SOURCE_ADVANCED if u is z else SOURCE_BASELINE
        x_next = plant.step(x, u, w)
        return StepRecord(x, z, None, fault, decision, untrusted_copy(u), source, x_next, ac_time, 0.0)

    def run(
        self,
        x0: FloatArray,
        steps: int,
        progress: Callable[[int, StepRecord], None] | None = None,
    ) -> Trace:
        """Run ``steps`` steps from ``x0`` (which must lie in the ellipsoid).

        Raises
        ------
        InvalidArgument
            If ``x0`` is not shown inside the recoverable ellipsoid: classical
            Simplex guarantees nothing from outside it.
        """
        steps = as_index(steps, "steps")
        x = as_finite_array(x0, "x0", shape=(self.plant.state_dim,))
        if not self.contains(x):
            raise InvalidArgument("x0: classical Simplex needs the initial state inside the recoverable ellipsoid")
        records: list[StepRecord] = []
        for i in range(steps):
            record = self.step(x)
            records.append(record)
            if progress is not None:
                progress(i, record)
            x = record.x_next
        return records_to_trace(
            x0, records, self.plant.state_dim, self.plant.command_dim,
            lambda s: self.spec.min_margin(s)[1], meta={"architecture": "classical_simplex"},
        )
