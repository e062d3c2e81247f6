"""Trusted checks of Lyapunov invariant-ellipsoid certificates for linear plants.

The plant is ``x+ = A x + B v`` with admissible states ``H x <= h`` and inputs
``|v_j| <= umax_j`` (a :class:`ConstrainedLinearSystem`, declared in the problem's
``extra[EXTRA_KEY]``). A :class:`LyapunovCertificate` claims that the ellipsoid
``E = {x : x^T P x <= level}`` is forward invariant under the state feedback
``v = K x``, lies inside the admissible polytope and keeps the feedback inputs within
their bounds: the recoverable region of classical Simplex (Seto and Sha). The kernel
re-derives every claim with numpy alone (no solver), with explicit floating-point
allowances, and compares the re-derived lower bounds with the margins the certificate
claims: a certificate that claims more than is true is rejected.

A :class:`LyapunovRolloutCertificate` uses such an ellipsoid as the terminal set of a
Black-Box Simplex command sequence on a :class:`~bbverify.plant.FeedbackModePlant`:
the sequence's last command "engages the trusted feedback K" (and repeats forever),
every state of the rollout is admissible, every input it applies is within bounds,
and the final state lies in ``E``.

Claims, and what the kernel computes for each (``u = 2**-53``, the unit roundoff;
``gamma(k) = k u / (1 - k u)``; norms are Frobenius norms, which bound the spectral
norm from above):

``P`` symmetric positive definite
    ``P == P.T`` bit for bit (a non-symmetric ``P`` is malformed), and
    ``lambda_min(P) >= eigvalsh(P).min() - EIG_FACTOR (n + 1)^2 u |P|_F > 0``.
invariance (``invariance_margin``)
    ``M = P - (A + B K)^T P (A + B K)`` is positive semidefinite: then
    ``x^T P x <= level`` implies ``(Acl x)^T P (Acl x) <= x^T P x <= level``.
    The kernel forms ``M`` in floats; the computed matrix differs from the exact one
    by at most ``2 gamma(2n + m + 4) (|P| + |Acl|^T |P| |Acl|)`` elementwise
    (``|Acl| <= |A| + |B| |K|``), and ``eigvalsh`` by at most
    ``EIG_FACTOR (n + 1)^2 u |M|_F``. The re-derived bound is the smallest computed
    eigenvalue minus both allowances; it must be ``>= invariance_margin >= 0``.
admissible (``state_margin``)
    For every row ``a^T x <= b``: ``b - sqrt(level a^T P^{-1} a) >= state_margin``.
    ``a^T P^{-1} a`` is bounded from above a posteriori, whatever solved
    ``P y = a``: with the residual ``r = P y - a``,
    ``a^T P^{-1} a = y^T P y - 2 y^T r + r^T P^{-1} r <= y^T P y + 2 |y|^T |r|
    + |r|^2 / lambda_low(P)``, each term evaluated with its rounding allowance.
inputs (``input_margin``)
    For every row ``k_j`` of ``K``: ``umax_j - sqrt(level k_j P^{-1} k_j^T) >=
    input_margin`` (the same bound with ``a = k_j``).

Forever in floating point: the plant the kernel trusts iterates
``x+ = fl(A x + B fl(K x))``, not the exact map. The kernel also proves that the
*float* iteration never leaves ``E`` (:func:`float_step_factor`): each computed step
is ``Acl x + e`` with ``|e|_2 <= delta |x|_2 + tau``, ``delta = 2 gamma(n + m + 4)
(|A|_F + 2 |B|_F |K|_F)`` and ``tau = sqrt(n) (n + m + 2) TINY`` (underflow), so
with ``lambda_max(P) <= |P|_F = L`` and ``lambda_min(P) >= p_min``,
``sqrt(V(x+)) <= rho sqrt(V(x)) + sqrt(L) tau`` where ``rho = sqrt(1 - mu / L) +
delta sqrt(L / p_min)`` and ``mu`` is the re-derived invariance bound. The kernel
requires ``rho < 1`` and ``(1 - rho) sqrt(level) >= sqrt(L) tau``: then
``V(x) <= level`` implies ``V(x+) <= level`` for the float plant too, for every step.

Soundness: the claims are about the model ``x+ = (A + B K) x`` with the float
matrices of the problem and the certificate read as exact numbers, iterated in
binary64 as above; rounding in the
kernel's own arithmetic is covered by the allowances above (first-order bounds,
inflated by a factor of at least 2, and ``EIG_FACTOR`` covering LAPACK's symmetric
eigenvalue error ``p(n) u |M|_2`` for the modest ``p(n)`` of its algorithms). The
plant must be deterministic.

This module imports only the standard library, numpy and bbverify's plain-data
modules and the kernel (a test enforces it).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from bbverify.certificates import Certificate, register_certificate
from bbverify.errors import DimensionMismatch, InvalidArgument, MalformedCertificate
from bbverify.kernel import Problem, register
from bbverify.kernel._guard import guarded
from bbverify.plant import FeedbackModePlant, LinearPlant, SafetySpec
from bbverify.verdict import CheckResult, Counterexample, Verdict
from reach import _tolerance as tol

__all__ = [
    "EIG_FACTOR",
    "EXTRA_KEY",
    "ConstrainedLinearSystem",
    "LyapunovBounds",
    "LyapunovCertificate",
    "LyapunovRolloutCertificate",
    "check_lyapunov",
    "float_step_factor",
    "check_lyapunov_rollout",
    "ellipsoid_margin",
    "linear_problem",
    "lyapunov_bounds",
    "rollout_margins",
]

FloatArray = NDArray[np.float64]

EXTRA_KEY = "linear_system"

#: Factor of the allowance ``EIG_FACTOR (n + 1)^2 u |S|_F`` for the error of a
#: computed eigenvalue of a symmetric matrix ``S``. LAPACK's symmetric eigensolvers
#: are backward stable with an error of ``p(n) u |S|_2``, ``p(n)`` a modest low-degree
#: polynomial; 16 (n + 1)^2 dominates it by a wide margin for every size we meet.
EIG_FACTOR = 16.0

_U = tol.UNIT_ROUNDOFF


def _matrix(value: Any, name: str, shape: tuple[int, int], error: type[InvalidArgument]) -> FloatArray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise error(f"{name}: expected a numeric array of shape {shape}, got {type(value).__name__}") from None
    if arr.shape != shape:
        raise error(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise error(f"{name}: holds NaN or inf")
    arr.flags.writeable = False
    return arr


def _vector(value: Any, name: str, length: int, error: type[InvalidArgument]) -> FloatArray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise error(f"{name}: expected a numeric array of shape ({length},), got {type(value).__name__}") from None
    if arr.shape != (length,):
        raise error(f"{name}: expected shape ({length},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise error(f"{name}: holds NaN or inf")
    arr.flags.writeable = False
    return arr


def _real(value: Any, name: str, error: type[InvalidArgument]) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise error(f"{name}: expected a real number, got {type(value).__name__}")
    out = float(value)
    if not math.isfinite(out):
        raise error(f"{name}: expected a finite number, got {value!r}")
    return out


@dataclass(frozen=True)
class ConstrainedLinearSystem:
    """A linear plant with a polytope of admissible states and box input bounds.

    Attributes
    ----------
    A
        (n, n) state matrix of ``x+ = A x + B v``.
    B
        (n, m) input matrix.
    H, h
        (p, n) and (p,): the admissible states ``H x <= h``.
    umax
        (m,) input bounds ``|v_j| <= umax_j``, each > 0.
    names
        One name per row of ``H`` (default ``"row0"``, ``"row1"``, ...): the names
        of the safety specification's constraints.

    Raises
    ------
    InvalidArgument
        On NaN or inf, a bound ``umax_j <= 0``, or duplicate names.
    DimensionMismatch
        If the shapes do not chain.

    Examples
    --------
    >>> sys = ConstrainedLinearSystem(A=[[1.0]], B=[[1.0]], H=[[1.0], [-1.0]],
    ...                               h=[1.0, 1.0], umax=[0.5])
    >>> sys.state_margins(np.array([0.25]))
    array([0.75, 1.25])
    """

    A: FloatArray
    B: FloatArray
    H: FloatArray
    h: FloatArray
    umax: FloatArray
    names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        A = np.array(self.A, dtype=np.float64)
        if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] == 0:
            raise DimensionMismatch(f"A: expected a square (n, n) matrix with n >= 1, got shape {A.shape}")
        n = A.shape[0]
        B = np.array(self.B, dtype=np.float64)
        if B.ndim != 2 or B.shape[0] != n or B.shape[1] == 0:
            raise DimensionMismatch(f"B: expected shape ({n}, m) with m >= 1, got {B.shape}")
        m = B.shape[1]
        H = np.array(self.H, dtype=np.float64)
        if H.ndim != 2 or H.shape[1] != n or H.shape[0] == 0:
            raise DimensionMismatch(f"H: expected shape (p, {n}) with p >= 1, got {H.shape}")
        p = H.shape[0]
        for name, value, shape in (("A", A, (n, n)), ("B", B, (n, m)), ("H", H, (p, n))):
            object.__setattr__(self, name, _matrix(value, name, shape, DimensionMismatch))
        object.__setattr__(self, "h", _vector(self.h, "h", p, DimensionMismatch))
        umax = _vector(self.umax, "umax", m, DimensionMismatch)
        if not np.all(umax > 0.0):
            raise InvalidArgument(f"umax: expected every input bound > 0, got {umax.tolist()}")
        object.__setattr__(self, "umax", umax)
        names = tuple(self.names) if self.names else tuple(f"row{i}" for i in range(p))
        if len(names) != p or len(set(names)) != p or not all(isinstance(s, str) for s in names):
            raise InvalidArgument(f"names: expected {p} distinct strings (one per row of H), got {self.names!r}")
        object.__setattr__(self, "names", names)

    @property
    def state_dim(self) -> int:
        """n."""
        return int(self.A.shape[0])

    @property
    def input_dim(self) -> int:
        """m."""
        return int(self.B.shape[1])

    def state_margins(self, x: FloatArray) -> FloatArray:
        """``h - H x``, shape (p,): every entry ``>= 0`` iff ``x`` is admissible."""
        out: FloatArray = self.h - self.H @ np.asarray(x, dtype=np.float64)
        return out

    def safety_spec(self) -> SafetySpec:
        """The admissible polytope as a :class:`~bbverify.plant.SafetySpec` (one named row each)."""

        def row(i: int) -> Callable[[FloatArray], float]:
            a, b = self.H[i], float(self.h[i])
            return lambda x: b - float(a @ x)

        return SafetySpec({name: row(i) for i, name in enumerate(self.names)})


@register_certificate
@dataclass(frozen=True)
class LyapunovCertificate(Certificate):
    """An invariant ellipsoid ``E = {x : x^T P x <= level}`` under ``v = K x``.

    Attributes
    ----------
    P
        (n, n) symmetric positive definite.
    K
        (m, n) the state feedback.
    level
        > 0, the ellipsoid's level.
    invariance_margin
        Claimed lower bound (>= 0) of ``lambda_min(P - Acl^T P Acl)``,
        ``Acl = A + B K``.
    state_margin
        Claimed lower bound (>= 0) of ``min_i h_i - sup_{x in E} H_i x``.
    input_margin
        Claimed lower bound (>= 0) of ``min_j umax_j - sup_{x in E} |K_j x|``.

    Notes
    -----
    Claim: ``E`` is forward invariant under ``x+ = (A + B K) x``, inside
    ``{H x <= h}``, and ``|K x| <= umax`` on ``E``; hence the feedback ``K`` applied
    forever from any state of ``E`` keeps every state admissible and every input
    within bounds. See the module docstring for how the kernel re-derives it, also
    for the iterated float plant.

    Claims (re-derived): ``P``, ``K``, ``level`` and the three margins. Parameters
    (the problem's ``extra["linear_system"]``): ``A``, ``B``, ``H``, ``h``, ``umax``,
    and ``problem.tolerance``.
    """

    kind: ClassVar[str] = "lyapunov"
    P: FloatArray = field(repr=False)
    K: FloatArray = field(repr=False)
    level: float = 1.0
    invariance_margin: float = 0.0
    state_margin: float = 0.0
    input_margin: float = 0.0


@register_certificate
@dataclass(frozen=True)
class LyapunovRolloutCertificate(Certificate):
    """A sequence on a :class:`~bbverify.plant.FeedbackModePlant` that ends in ``E``, then ``K``.

    Attributes
    ----------
    x0
        The state the sequence starts from, shape ``(n,)``.
    commands
        The sequence, shape ``(k, m + 1)`` (``[u, mode]`` per command); the last one
        must be the engage command ``[0 .. 0, 1]`` (it repeats forever).
    margins
        The producer's smallest margin (states and inputs) per step, shape
        ``(k + 1,)``; informative only, the kernel recomputes it.
    lyapunov
        The invariant ellipsoid of the trusted feedback (its ``K`` must be the
        plant's).
    tolerance
        The margin every state and input had to clear (>= the problem's).

    Notes
    -----
    Claim: applying the sequence from ``x0`` (its commands in order, then the
    engage command forever) keeps every state admissible and every input within
    bounds. Proof: the kernel re-simulates ``x_0 .. x_k`` and checks every state and
    every applied input (``u``, or ``K x_i`` for an engage command); ``x_k`` lies in
    ``E``, which is invariant under ``K``, admissible, and keeps ``K x`` within
    bounds (the :class:`LyapunovCertificate`, re-checked).
    """

    kind: ClassVar[str] = "lyapunov_rollout"
    x0: FloatArray = field(repr=False)
    commands: FloatArray = field(repr=False)
    margins: FloatArray = field(repr=False)
    lyapunov: LyapunovCertificate
    tolerance: float = 0.0

    @property
    def horizon(self) -> int:
        """k, the number of commands."""
        return int(np.shape(self.commands)[0])


@dataclass(frozen=True)
class LyapunovBounds:
    """Sound lower bounds re-derived for ``(P, K, level)`` (see :func:`lyapunov_bounds`).

    Attributes
    ----------
    p_min
        Lower bound of ``lambda_min(P)`` (P is positive definite iff > 0 proves it).
    invariance
        Lower bound of ``lambda_min(P - Acl^T P Acl)``.
    state
        (p,) lower bounds of ``h_i - sup_E H_i x`` (``-inf`` when ``P`` is not shown
        positive definite).
    inputs
        (m,) lower bounds of ``umax_j - sup_E |K_j x|``.
    """

    p_min: float
    invariance: float
    state: FloatArray
    inputs: FloatArray


#: The smallest positive normal binary64 number.
_SMALLEST_NORMAL = 2.0**-1022
#: Below this a computed Euclidean norm may have lost its squares to underflow.
_NORM_FLOOR = 2.0**-500


def _norm_up(x: FloatArray) -> float:
    """The Euclidean (Frobenius) norm of ``x``, with every use of it an upper bound.

    ``np.linalg.norm`` squares the entries: below ``2**-537`` the squares underflow and
    the norm of a tiny nonzero matrix comes out 0 (red team 2). There the norm is
    taken of ``x / max |x|`` (each entry that underflows in the division loses at most
    ``2**-1074``, added back) and scaled up. Above ``_NORM_FLOOR`` the bits are numpy's:
    the entries lost to underflow there weigh at most ``2**-574`` of the norm, inside
    every caller's rounding slack.
    """
    a = np.abs(np.asarray(x, dtype=np.float64))
    nrm = float(np.linalg.norm(a))
    if not nrm < _NORM_FLOOR or a.size == 0:
        return nrm
    top = float(a.max())
    if top == 0.0:
        return 0.0
    scaled = float(np.linalg.norm(a / top)) + a.size * 2.0**-1074
    return top * scaled * (1.0 + 8.0 * _U)


def _eig_lower(S: FloatArray) -> float:
    """A lower bound of the smallest eigenvalue of the exact symmetric part of ``S``."""
    n = int(S.shape[0])
    sym = 0.5 * (S + S.T)
    # The relative bounds fail in gradual underflow: a subnormal product carries an
    # absolute error (up to 2**-1075), and the Frobenius norm of a subnormal matrix
    # squares its entries to 0. Red team 2: P with entries ~1e-321 and an unstable
    # Acl (spectral radius 1.0009) got lambda_min(P - Acl^T P Acl) >= 5e-324 > 0. The
    # absolute term (n + 1)^2 TINY dominates every such error (each entry of S is a sum
    # of at most 2 n + m + 4 rounded products here) and vanishes below the rounding
    # of the relative term for any P of normal size.
    allowance = (EIG_FACTOR * (n + 1) * (n + 1) * _U * float(_norm_up(sym)) + _U * float(np.abs(S).max())
                 + (n + 1) * (n + 1) * tol.TINY)
    return float(np.linalg.eigvalsh(sym)[0]) - 1.01 * allowance


def _inverse_form_upper(P: FloatArray, p_low: float, a: FloatArray) -> float:
    """An upper bound of ``a^T P^{-1} a`` for symmetric ``P`` with ``lambda_min(P) >= p_low > 0``.

    Any approximate solution ``y`` of ``P y = a`` gives, with ``r = P y - a``
    (exactly), ``a^T P^{-1} a = y^T P y - 2 y^T r + r^T P^{-1} r``; the three terms
    are bounded from above by their float values plus rounding allowances
    (``|r_exact - r_float| <= gamma(n + 1) (|P| |y| + |a|) + TINY`` elementwise).

    Notes
    -----
    Gradual underflow (red team 3): a rounded product or quotient is
    ``x (1 + delta) + eta`` with ``|eta| <= 2**-1075``, an *absolute* error that no
    relative allowance covers. With ``a = (1e-200, 0)`` and ``P = I`` every term
    underflowed to 0 and the bound was 0 < 1e-400 = the exact value, so a
    constraint row ``1e-200 x_1 <= 1e-250`` was accepted on the unit ball. The
    absolute errors are: ``n eta`` per entry of ``P y`` (so of ``r``), which one
    ``TINY = 2**75 eta`` per entry of ``e_r`` covers (added as scalars: ``2 TINY |y|_1``
    in ``cross``, ``n TINY`` in the norm); ``n eta (1 + |y|_1)`` in ``y^T P y``
    (its own dot product, and ``|y|`` times the error of ``P y``), covered by
    ``TINY (1 + |y|_1)``; ``n eta`` in the dot product of ``cross``, one ``TINY``;
    and in ``rest`` the square of a tiny norm, which is why ``rest`` is formed as
    ``x (x / p_low)`` where ``x x`` is not a normal float (a quotient by a small
    ``p_low`` would otherwise amplify the underflow of ``x x``), plus one ``TINY``.
    For operands of normal size the added ``TINY`` terms do not change a bit.
    """
    n = P.shape[0]
    try:
        y = np.linalg.solve(P, a)
    except np.linalg.LinAlgError:
        return math.inf
    if not np.all(np.isfinite(y)):
        return math.inf
    absy = np.abs(y)
    Pa = np.abs(P) @ absy
    Py = P @ y
    r = Py - a
    # |r_exact - r| <= e_r + TINY elementwise; the TINY parts are added as scalars below
    # (2 TINY |y|_1 in cross, sqrt(n) TINY <= n TINY in the norm).
    e_r = tol.gamma(n + 1) * (Pa + np.abs(a))
    y1 = float(absy.sum())
    quad = float(y @ Py) + tol.gamma(2 * n + 2) * float(absy @ Pa) + tol.TINY * (1.0 + y1)
    cross = 2.0 * float(absy @ (np.abs(r) + e_r)) + tol.TINY * (1.0 + 2.0 * y1)
    x = float(_norm_up(r)) + float(_norm_up(e_r)) + n * tol.TINY
    rest = (x ** 2 / p_low if x * x >= _SMALLEST_NORMAL else x * (x / p_low)) + tol.TINY
    total = (quad + cross + rest) * (1.0 + tol.gamma(4 * n + 8))
    return total if math.isfinite(total) else math.inf


def lyapunov_bounds(system: ConstrainedLinearSystem, P: FloatArray, K: FloatArray, level: float) -> LyapunovBounds:
    """Re-derive sound lower bounds of the margins of the ellipsoid ``(P, level)`` under ``K``.

    Parameters
    ----------
    system
        The trusted plant and constraints.
    P
        (n, n) symmetric (bit for bit) matrix.
    K
        (m, n) feedback.
    level
        > 0.

    Returns
    -------
    LyapunovBounds
        Lower bounds, valid for the exact quantities (see the module docstring).

    Notes
    -----
    Uses only numpy's ``eigvalsh``, ``solve`` and products; never a solver's output.
    """
    n, m = system.state_dim, system.input_dim
    with np.errstate(over="ignore", invalid="ignore"):
        p_min = _eig_lower(P)
        A, B = system.A, system.B
        Acl = A + B @ K
        abs_acl = np.abs(A) + np.abs(B) @ np.abs(K)
        absP = np.abs(P)
        M = P - Acl.T @ (P @ Acl)
        form_err = 2.0 * tol.gamma(2 * n + m + 4) * (absP + abs_acl.T @ (absP @ abs_acl))
        invariance = _eig_lower(M) - 1.01 * float(_norm_up(form_err))
        if not math.isfinite(invariance):
            invariance = -math.inf
        p = system.H.shape[0]
        state = np.full(p, -math.inf)
        inputs = np.full(m, -math.inf)
        if p_min > 0.0 and math.isfinite(p_min):
            for i in range(p):
                state[i] = _support_margin(P, p_min, level, system.H[i], float(system.h[i]))
            for j in range(m):
                inputs[j] = _support_margin(P, p_min, level, K[j], float(system.umax[j]))
    return LyapunovBounds(float(p_min) if math.isfinite(p_min) else -math.inf, float(invariance), state, inputs)


def float_step_factor(system: ConstrainedLinearSystem, P: FloatArray, K: FloatArray, level: float,
                      bounds: LyapunovBounds) -> float:
    """``rho`` of the module docstring's float-iteration argument, or ``inf``.

    The ellipsoid is invariant under the iterated float plant when the result is
    ``< 1`` and ``(1 - rho) sqrt(level) >= sqrt(|P|_F) tau`` (checked here: a
    failure returns ``inf``).
    """
    n, m = system.state_dim, system.input_dim
    mu, p_min = bounds.invariance, bounds.p_min
    if not (mu >= 0.0 and p_min > 0.0):
        return math.inf
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        L = float(_norm_up(P)) * (1.0 + tol.gamma(n * n + 2))
        delta = 2.0 * tol.gamma(n + m + 4) * (
            float(_norm_up(system.A)) + 2.0 * float(_norm_up(system.B)) * float(_norm_up(K))
        ) * (1.0 + tol.gamma(2 * n * n + 8))
        tau = math.sqrt(n) * (n + m + 2) * tol.TINY
        rho = (math.sqrt(max(0.0, 1.0 - mu / L)) + delta * math.sqrt(L / p_min)) * (1.0 + 1e-12)
        ok = rho < 1.0 and (1.0 - rho) * math.sqrt(level) >= math.sqrt(L) * tau * (1.0 + 1e-12)
    return rho if (ok and math.isfinite(rho)) else math.inf


def _support_margin(P: FloatArray, p_low: float, level: float, a: FloatArray, b: float) -> float:
    """Lower bound of ``b - sqrt(level a^T P^{-1} a)`` (the support of E along ``a``)."""
    q = _inverse_form_upper(P, p_low, a)
    if not math.isfinite(q):
        support = math.inf
    elif level * q >= _SMALLEST_NORMAL:
        support = math.sqrt(level * q) * (1.0 + 4.0 * _U)
    else:
        # Red team 3: level * q can underflow (level 1e-300, q 1e-40 gave 0 for the
        # exact 1e-170). The two square roots are normal (q >= TINY); their product
        # may be subnormal, whose absolute rounding (a few 2**-1075) TINY covers.
        support = math.sqrt(level) * math.sqrt(q) * (1.0 + 4.0 * _U) + tol.TINY
    margin = b - support
    return margin - 2.0 * _U * (abs(b) + support) if math.isfinite(margin) else -math.inf


def ellipsoid_margin(P: FloatArray, level: float, x: FloatArray, error: FloatArray | float = 0.0) -> float:
    """A lower bound of ``level - x_true^T P x_true`` for every ``|x_true - x| <= error``.

    Parameters
    ----------
    P
        (n, n) symmetric positive semidefinite.
    level
        The ellipsoid's level.
    x
        (n,) the computed state.
    error
        Elementwise bound on the error of ``x`` (scalar or (n,)); 0 when ``x`` is exact.

    Returns
    -------
    float
        ``>= 0`` proves ``x_true`` in ``E``. Uses
        ``sqrt(x_true^T P x_true) <= sqrt(x^T P x) + sqrt(|P|_F) |error|_2``.
    """
    n = x.shape[0]
    with np.errstate(over="ignore", invalid="ignore"):
        # TINY (1 + |x|_1): the absolute rounding of products in gradual underflow (n eta
        # per entry of P x, times |x|, plus n eta in the dot product; red team 3).
        quad = (float(x @ (P @ x)) + tol.gamma(2 * n + 2) * float(np.abs(x) @ (np.abs(P) @ np.abs(x)))
                + tol.TINY * (1.0 + float(np.abs(x).sum())))
        quad = max(quad, 0.0) * (1.0 + 4.0 * _U)
        e = float(_norm_up(np.broadcast_to(np.asarray(error, dtype=np.float64), (n,))))
        if e > 0.0:
            root = (math.sqrt(quad) + math.sqrt(float(_norm_up(P))) * e) * (1.0 + 4.0 * _U)
            quad = root * root * (1.0 + 4.0 * _U)
        out = level - quad - 2.0 * _U * (abs(level) + quad)
    return out if math.isfinite(out) else -math.inf


def linear_problem(
    system: ConstrainedLinearSystem, feedback: Any | None = None, tolerance: float = 0.0
) -> Problem:
    """The kernel :class:`~bbverify.kernel.Problem` of a constrained linear system.

    Parameters
    ----------
    system
        The plant and constraints, stored under ``extra[EXTRA_KEY]``.
    feedback
        ``None``: the plant is ``LinearPlant(A, B)`` (enough to check a
        :class:`LyapunovCertificate`). A gain ``K`` (m, n): the plant is
        ``FeedbackModePlant(A, B, K)``, for :class:`LyapunovRolloutCertificate`.
    tolerance
        The margin every state and input must clear (>= 0).

    Returns
    -------
    Problem
        With the admissible polytope as its safety specification and, with a
        feedback, the input bounds as its command specification (open-loop
        commands).
    """
    if not isinstance(system, ConstrainedLinearSystem):
        raise InvalidArgument(f"system: expected a ConstrainedLinearSystem, got {type(system).__name__}")
    plant: LinearPlant | FeedbackModePlant
    if feedback is None:
        plant = LinearPlant(system.A, system.B)
    else:
        plant = FeedbackModePlant(system.A, system.B, feedback)
    return Problem(plant, system.safety_spec(), tolerance=tolerance, extra={EXTRA_KEY: system})


def _system(problem: Problem) -> tuple[ConstrainedLinearSystem | None, str]:
    system = problem.extra.get(EXTRA_KEY)
    if not isinstance(system, ConstrainedLinearSystem):
        return None, f"kernel: the problem declares no ConstrainedLinearSystem under extra[{EXTRA_KEY!r}]"
    plant = problem.plant
    if not isinstance(plant, LinearPlant | FeedbackModePlant):
        return None, f"kernel: the plant ({type(plant).__name__}) is not a LinearPlant or FeedbackModePlant"
    if plant.disturbance_dim != 0 or (isinstance(plant, LinearPlant) and plant.E is not None):
        return None, "kernel: a Lyapunov certificate is sound only for a deterministic plant"
    if not (np.array_equal(plant.A, system.A) and np.array_equal(plant.B, system.B)):
        return None, "kernel: the plant's (A, B) differ from the declared system's"
    if set(problem.spec.constraints) != set(system.names):
        return None, (
            "kernel: the safety specification's constraints "
            f"{sorted(problem.spec.constraints)} are not the declared polytope's rows "
            f"{sorted(system.names)} (build the problem with linear_problem)"
        )
    return system, ""


def _read_lyapunov(cert: LyapunovCertificate, n: int, m: int) -> tuple[FloatArray, FloatArray, float, tuple[float, float, float]]:
    if not isinstance(cert, LyapunovCertificate):
        raise MalformedCertificate(f"certificate: expected a LyapunovCertificate, got {type(cert).__name__}")
    P = _matrix(cert.P, "certificate: P", (n, n), MalformedCertificate)
    K = _matrix(cert.K, "certificate: K", (m, n), MalformedCertificate)
    if not np.array_equal(P, P.T):
        raise MalformedCertificate("certificate: P must be symmetric (P == P.T bit for bit)")
    level = _real(cert.level, "certificate: level", MalformedCertificate)
    if not level > 0.0:
        raise MalformedCertificate(f"certificate: level must be > 0, got {cert.level!r}")
    margins = []
    for name in ("invariance_margin", "state_margin", "input_margin"):
        value = _real(getattr(cert, name), f"certificate: {name}", MalformedCertificate)
        if not value >= 0.0:
            raise MalformedCertificate(f"certificate: {name} must be >= 0, got {value!r}")
        margins.append(value)
    return P, K, level, (margins[0], margins[1], margins[2])


@register(LyapunovCertificate)
@guarded
def check_lyapunov(cert: LyapunovCertificate, problem: Problem) -> CheckResult:
    """Re-check a :class:`LyapunovCertificate` against the problem's declared system.

    Returns
    -------
    CheckResult
        SAFE (minimum margin: the smaller of the state and input margins) when
        ``P`` is positive definite and every re-derived bound is at least the claimed
        margin (and the state and input bounds at least ``problem.tolerance``);
        UNKNOWN naming the first claim that fails.

    Raises
    ------
    MalformedCertificate
        Wrong shapes, NaN or inf, a non-symmetric ``P``, ``level <= 0`` or a negative
        claimed margin.
    """
    system, why = _system(problem)
    if system is None:
        return CheckResult.unknown(why)
    P, K, level, (inv_claim, state_claim, input_claim) = _read_lyapunov(cert, system.state_dim, system.input_dim)
    b = lyapunov_bounds(system, P, K, level)
    if not b.p_min > 0.0:
        return CheckResult.unknown(f"kernel: P is not shown positive definite (lambda_min >= {b.p_min:.6g})")
    if not b.invariance >= inv_claim:
        return CheckResult.unknown(
            f"kernel: invariance fails: lambda_min(P - Acl^T P Acl) >= {b.invariance:.6g} re-derived, "
            f"{inv_claim:.6g} claimed"
        )
    rho = float_step_factor(system, P, K, level, b)
    if not rho < 1.0:
        return CheckResult.unknown(
            "kernel: the invariance margin does not cover the rounding of the iterated float "
            "plant (fl(A x + B fl(K x)) may leave the ellipsoid)"
        )
    need = max(state_claim, problem.tolerance)
    if not np.all(b.state >= need):
        i = int(np.argmin(b.state))
        return CheckResult.unknown(
            f"kernel: the ellipsoid leaves constraint {system.names[i]!r}: margin >= {b.state[i]:.6g} "
            f"re-derived, {need:.6g} required"
        )
    need = max(input_claim, problem.tolerance)
    if not np.all(b.inputs >= need):
        j = int(np.argmin(b.inputs))
        return CheckResult.unknown(
            f"kernel: the feedback exceeds input bound {j} on the ellipsoid: margin >= "
            f"{b.inputs[j]:.6g} re-derived, {need:.6g} required"
        )
    margin = float(min(b.state.min(), b.inputs.min()))
    return CheckResult.safe(
        cert, margin,
        f"kernel: ellipsoid re-checked without a solver (invariance >= {b.invariance:.3g}, "
        f"state margin >= {b.state.min():.3g}, input margin >= {b.inputs.min():.3g}; invariant "
        f"for the iterated float plant, contraction {rho:.12g} per step)",
    )


def rollout_margins(
    plant: FeedbackModePlant,
    system: ConstrainedLinearSystem,
    spec: SafetySpec,
    x: FloatArray,
    commands: FloatArray,
    tolerance: float,
    prefix: str = "",
) -> tuple[FloatArray, FloatArray] | CheckResult:
    """Roll ``commands`` out from ``x`` on ``plant``: per-step margins and the final state.

    Every state ``x_0 .. x_k`` must have margin ``>= tolerance`` in ``spec`` and in the
    polytope of ``system``, and every input the plant applies (``u``, or ``K x_i`` for
    the engage command) must be within ``tolerance`` of its bound. Returns
    ``(margins, x_k)`` with ``margins[i]`` the smallest state and input margin of step
    ``i`` (``k + 1`` entries), or the first violation as an UNSAFE result (UNKNOWN for
    a command the plant rejects). ``prefix`` starts every message (e.g. "kernel: ").
    Shared by the kernel's re-check and the producing checker, so that both roll out
    the same way.
    """
    k = commands.shape[0]
    margins = np.empty(k + 1)
    for i in range(k + 1):
        name, margin = spec.min_margin(x)
        rows = system.state_margins(x)
        if not (margin >= tolerance and np.all(rows >= tolerance)):
            worst = name if margin < rows.min() else system.names[int(np.argmin(rows))]
            return CheckResult.unsafe(Counterexample(i, worst, float(min(margin, rows.min())), x.copy()))
        if i == k:
            margins[i] = float(min(margin, rows.min()))
            break
        try:
            v = plant.applied_input(x, commands[i])
        except InvalidArgument as exc:
            return CheckResult.unknown(f"{prefix}command {i}: {exc}")
        slack = system.umax - np.abs(v)
        if not np.all(slack >= tolerance):
            j = int(np.argmin(slack))
            return CheckResult.unsafe(
                Counterexample(i, f"input[{j}]", float(slack[j]), x.copy()),
                f"{prefix}the input applied at step {i} exceeds bound {j} (margin {slack[j]:.6g})",
            )
        margins[i] = float(min(margin, rows.min(), slack.min()))
        x = plant.step(x, commands[i])
    return margins, x


@register(LyapunovRolloutCertificate)
@guarded
def check_lyapunov_rollout(cert: LyapunovRolloutCertificate, problem: Problem) -> CheckResult:
    """Re-simulate the sequence, check every state and input, and the terminal ellipsoid.

    Returns
    -------
    CheckResult
        SAFE when every claim re-derives; UNSAFE with the first inadmissible state
        or out-of-bounds input on replay; UNKNOWN when the plant is not the declared
        feedback-mode plant, the last command is not "engage K", the final state is
        not shown inside ``E``, or the ellipsoid's certificate fails.

    Raises
    ------
    MalformedCertificate
        Wrong shapes, NaN or inf (also in the embedded ellipsoid certificate).
    """
    system, why = _system(problem)
    if system is None:
        return CheckResult.unknown(why)
    plant = problem.plant
    if not isinstance(plant, FeedbackModePlant):
        return CheckResult.unknown("kernel: a Lyapunov rollout needs a FeedbackModePlant (commands [u, mode])")
    n, m = system.state_dim, system.input_dim
    x = _vector(cert.x0, "certificate: x0", n, MalformedCertificate)
    try:
        commands = np.array(cert.commands, dtype=np.float64)
    except (TypeError, ValueError):
        raise MalformedCertificate("certificate: commands must be a numeric array (k, m + 1)") from None
    if commands.ndim != 2 or commands.shape[0] < 1 or commands.shape[1] != m + 1:
        raise MalformedCertificate(f"certificate: commands must have shape (k >= 1, {m + 1}), got {commands.shape}")
    if not np.all(np.isfinite(commands)):
        raise MalformedCertificate("certificate: commands hold NaN or inf")
    tolerance = _real(cert.tolerance, "certificate: tolerance", MalformedCertificate)
    if not tolerance >= problem.tolerance:
        return CheckResult.unknown(
            f"kernel: certificate tolerance {tolerance} is below the problem's {problem.tolerance}"
        )
    lyap = cert.lyapunov
    if not isinstance(lyap, LyapunovCertificate):
        raise MalformedCertificate("certificate: lyapunov must be a LyapunovCertificate")
    P, K, level, _ = _read_lyapunov(lyap, n, m)
    if not np.array_equal(K, plant.K):
        return CheckResult.unknown("kernel: the ellipsoid's K is not the plant's trusted feedback")
    modes = commands[:, m]
    bad = ~((modes == 0.0) | ((modes == 1.0) & np.all(commands[:, :m] == 0.0, axis=1)))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        return CheckResult.unknown(
            f"kernel: command {i} is neither open loop [u, 0] nor the engage command [0, 1]"
        )
    if not plant.is_engage(commands[-1]):
        return CheckResult.unknown(
            "kernel: the last command (repeated forever) must engage the trusted feedback K"
        )
    terminal = check_lyapunov(lyap, problem)
    if terminal.verdict is not Verdict.SAFE:
        return terminal
    rolled = rollout_margins(plant, system, problem.spec, x, commands, tolerance, "kernel: ")
    if isinstance(rolled, CheckResult):
        return rolled
    margins, x = rolled
    inside = ellipsoid_margin(P, level, x)
    if not inside >= 0.0:
        return CheckResult.unknown(
            f"kernel: the final state is not shown inside the ellipsoid (level - x^T P x >= {inside:.6g})"
        )
    return CheckResult.safe(
        cert, float(min(margins.min(), terminal.min_margin)),
        "kernel: rollout re-simulated, states and inputs re-checked, final state inside the "
        f"re-checked invariant ellipsoid of K ({terminal.reason})",
    )
