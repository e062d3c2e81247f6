"""Kernel check of reachability certificates for uncertain linear multi-agent plants.

The problem (trusted) is a :class:`ReachSpec` stored in ``Problem.extra["reach"]``: the
per-agent linear dynamics, the initial uncertainty around the measured state, the
per-step disturbance set, and the limits (``d_min``, ``v_max``, ``a_max``). The
certificate (:class:`ReachCertificate`, plain data) names its subject (``x0``,
``commands``) and, for every step and pair, which sound bound proves the separation
(and the direction it uses), plus one terminal direction per pair.

:func:`check_reach_certificate` recomputes the reach sets itself from the problem and
the subject (``reach.BlockReachPlan``), re-evaluates every claim with its own support
functions and exact 2-D distances, and never reads a producer's number other than
the directions and tier choices it is asked to check. A claim that does not
re-derive gives UNKNOWN (the kernel has no replayed violation to call UNSAFE, except
for a command over the acceleration bound, which is a concrete violation).

Soundness (what is proved, under the stated assumptions)
--------------------------------------------------------
Assumptions: the plant is the model (``x+ = A x + B u + w`` per agent, agents
independent), the true initial state lies in ``x0 + initial`` (per agent), every
disturbance lies in ``disturbance`` during the checked horizon, and, for the terminal
certificate, no disturbance acts after the horizon unless the spec says it persists
(then no terminal certificate is accepted). Floating point: every bound is rounded
outward by :mod:`reach._tolerance`.

Claims: for every state reachable at steps ``0..K`` and every pair ``i < j``,
``|p_i - p_j| > d_min``; ``|v_i| <= v_max``; every command has ``|a_i| <= a_max``; and
for all real ``t >= 0`` after step K (zero command repeated, constant velocity),
``|dp + t dv| > d_min`` because ``min w . dp > d_min`` and ``min w . dv >= 0`` over
the difference set (minima are support-function values).

With ``separation="continuous"`` (the default) the separation also holds between
samples: one execution's positions move on the segment from their step-k to their
step-(k+1) values (the model holds the velocity over a step; the step's disturbance
is part of the step-(k+1) value), so every relative position on that segment lies in
``conv(D_k ∪ D_{k+1})`` (``D_k`` the pair's difference set at step k), and the kernel
proves ``dist(0, conv(D_k ∪ D_{k+1})) > d_min`` by the radius bound about the centre
segment or by a direction ``w`` with ``min(min_{D_k} w.z, min_{D_{k+1}} w.z) > d_min |w|``.
After the horizon the terminal rays cover every real time. ``separation="samples"``
is the paper's check: the sampled states (and the straight-line motion after the
horizon) only.

Parameters versus claims: every parameter (the sets, ``d_min``, ``v_max``,
``a_max``, the separation semantics, ``persistent_disturbance``, ``max_horizon``)
comes from the problem's :class:`ReachSpec`; the certificate's fields are the
subject (``x0``, ``commands``) and claims to re-derive (tier choices and
directions; ``margins`` is informative and only validated).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from bbverify.certificates import Certificate, register_certificate
from bbverify.errors import InvalidArgument, MalformedCertificate
from bbverify.kernel import Problem, register
from bbverify.verdict import CheckResult, Counterexample
from reach import _tolerance as tol
from reach.reachability import (
    BlockLinearSystem,
    BlockReachPlan,
    BlockReachSequence,
    direction_distance_bound,
)
from reach.sets import Box, Zonotope

__all__ = [
    "SEPARATIONS",
    "ReachCertificate",
    "ReachSpec",
    "acceleration_margins",
    "check_reach_certificate",
    "is_constant_velocity",
    "terminal_lower_bounds",
]

FloatArray = NDArray[np.float64]

#: Tier codes of ``ReachCertificate.separation_method``.
RADIUS, DIRECTION, EXACT = 0, 1, 2
#: How many reach plans (one per horizon) a :class:`ReachSpec` keeps.
PLAN_CACHE = 4
#: Separation semantics of a :class:`ReachSpec`.
SEPARATIONS = ("continuous", "samples")


@dataclass(frozen=True, eq=False)
class ReachSpec:
    """The trusted reachability problem (goes in ``Problem.extra["reach"]``).

    Attributes
    ----------
    system
        N identical independent agents (:class:`reach.BlockLinearSystem`).
    initial
        Per-agent initial uncertainty around the measured state (dim s).
    disturbance
        Per-agent, per-step disturbance set (dim s), or None.
    d_min, v_max, a_max
        Pairwise separation (strict: distance > d_min), speed bound (``|v| <= v_max``)
        and acceleration bound (``|a| <= a_max``, on the commands).
    position_dims, velocity_dims
        The agent-state coordinates of the position and velocity.
    persistent_disturbance
        True (default): the disturbance keeps acting after the horizon, so no
        terminal certificate exists (the velocity uncertainty of a double integrator
        then grows without bound) and proposals get UNKNOWN. False: an explicit
        modelling assumption that the disturbance acts only during the checked
        horizon.
    separation
        ``"continuous"`` (default): the separation must also hold between samples,
        on the segment each execution's positions travel from step k to step k+1
        (the double integrator holds the velocity over a step); ``"samples"``: at
        the sampling instants only (the paper's check).
    max_horizon
        The longest sequence the kernel re-checks (default 64; the robot scenes
        propose 12 commands); longer ones get UNKNOWN (a reach plan's memory and
        build time grow with the square of the horizon). At most
        :data:`PLAN_CACHE` plans are kept.
    prune_above
        Box pruning of the pairwise stage applies when the steps times the pairs,
        ``(K + 1) P``, exceed this (default 8192, about the break-even measured by
        ``benchmarks/bench_reach.py``; 0: always). Below it every (step, pair) goes
        through the tiers, which is cheaper for small scenes (the paper's 7 agents
        x 12 steps: 273). The checker and the kernel read the same
        value, so that a certificate carries a claim wherever the kernel looks.
    """

    system: BlockLinearSystem
    initial: Zonotope
    disturbance: Zonotope | None
    d_min: float
    v_max: float
    a_max: float
    position_dims: tuple[int, int] = (0, 1)
    velocity_dims: tuple[int, int] = (2, 3)
    persistent_disturbance: bool = True
    separation: str = "continuous"
    max_horizon: int = 64
    prune_above: int = 8192
    _plans: dict[int, BlockReachPlan] = field(default_factory=dict, repr=False, compare=False)
    constant_velocity: bool = field(default=False, init=False)
    _pairs: tuple[NDArray[np.intp], NDArray[np.intp]] = field(default=None, init=False, repr=False, compare=False)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if not isinstance(self.system, BlockLinearSystem):
            raise InvalidArgument(f"system: expected a reach.BlockLinearSystem, got {type(self.system).__name__}")
        s = self.system.agent_states
        init = self.initial.to_zonotope() if isinstance(self.initial, Box) else self.initial
        if not isinstance(init, Zonotope) or init.dim != s:
            raise InvalidArgument(f"initial: expected a Zonotope or Box of dim {s}, got {self.initial!r}")
        object.__setattr__(self, "initial", init)
        dist = self.disturbance.to_zonotope() if isinstance(self.disturbance, Box) else self.disturbance
        if dist is not None and (not isinstance(dist, Zonotope) or dist.dim != s):
            raise InvalidArgument(f"disturbance: expected None or a Zonotope/Box of dim {s}, got {self.disturbance!r}")
        object.__setattr__(self, "disturbance", dist)
        for name in ("d_min", "v_max", "a_max"):
            raw = getattr(self, name)
            if isinstance(raw, bool) or not isinstance(raw, (int, float, np.integer, np.floating)):
                raise InvalidArgument(f"{name}: expected a finite number > 0, got {raw!r}")
            value = float(raw)
            if not np.isfinite(value) or value <= 0.0:
                raise InvalidArgument(f"{name}: expected a finite number > 0, got {raw!r}")
            object.__setattr__(self, name, value)
        if self.separation not in SEPARATIONS:
            raise InvalidArgument(f"separation: expected one of {SEPARATIONS}, got {self.separation!r}")
        if not isinstance(self.persistent_disturbance, (bool, np.bool_)):
            raise InvalidArgument(
                f"persistent_disturbance: expected a bool, got {self.persistent_disturbance!r}"
            )
        object.__setattr__(self, "persistent_disturbance", bool(self.persistent_disturbance))
        mh = self.max_horizon
        if isinstance(mh, bool) or not isinstance(mh, (int, np.integer)) or mh < 1:
            raise InvalidArgument(f"max_horizon: expected an int >= 1, got {mh!r}")
        object.__setattr__(self, "max_horizon", int(mh))
        pa = self.prune_above
        if isinstance(pa, bool) or not isinstance(pa, (int, np.integer)) or pa < 0:
            raise InvalidArgument(f"prune_above: expected an int >= 0, got {pa!r}")
        object.__setattr__(self, "prune_above", int(pa))
        for name in ("position_dims", "velocity_dims"):
            dims = tuple(int(d) for d in getattr(self, name))
            if len(dims) != 2 or not all(0 <= d < s for d in dims) or dims[0] == dims[1]:
                raise InvalidArgument(f"{name}: expected two distinct coordinates in [0, {s}), got {getattr(self, name)!r}")
            object.__setattr__(self, name, dims)
        object.__setattr__(self, "constant_velocity", is_constant_velocity(self))
        ia, ja = np.triu_indices(self.system.n_agents, 1)
        ia, ja = ia.astype(np.intp), ja.astype(np.intp)
        ia.flags.writeable = False
        ja.flags.writeable = False
        object.__setattr__(self, "_pairs", (ia, ja))
        if self.system.agent_inputs != 2:
            raise InvalidArgument(
                f"system: the acceleration bound needs 2 commands per agent, got {self.system.agent_inputs}"
            )

    def plan(self, horizon: int) -> BlockReachPlan:
        """The propagation plan for ``horizon`` steps (built once per horizon).

        The plan depends only on this (trusted) spec, never on a proposal.
        """
        plan = self._plans.get(horizon)
        if plan is None:
            plan = BlockReachPlan(self.system, horizon, self.initial, self.disturbance)
            while len(self._plans) >= PLAN_CACHE:  # bounded: horizons come from proposals
                self._plans.pop(next(iter(self._plans)))
            self._plans[horizon] = plan
        return plan

    def prunes(self, horizon: int) -> bool:
        """Whether box pruning applies to a ``horizon``-step sequence (see ``prune_above``)."""
        return (int(horizon) + 1) * int(self._pairs[0].shape[0]) > self.prune_above

    @property
    def pairs(self) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """All pairs ``i < j`` in ``numpy.triu_indices`` order (read-only arrays)."""
        return self._pairs


@register_certificate
@dataclass(frozen=True)
class ReachCertificate(Certificate):
    """Evidence that a sequence is permanently safe for every state in the uncertainty set.

    Attributes
    ----------
    x0
        The measured state the sequence starts from, shape ``(N s,)``.
    commands
        The sequence, shape ``(K, N m)``; its last command repeats forever.
    separation_method
        ``(K+1, P)`` int8 tier per step and pair (``numpy.triu_indices`` order):
        0 radius bound, 1 separating direction, 2 exact 2-D distance.
    separation_directions
        ``(K+1, P, 2)`` the tier-1 directions (ignored elsewhere).
    terminal_directions
        ``(P, 2)`` a direction ``w`` per pair with ``min w . dp > d_min`` and
        ``min w . dv >= 0`` over the final difference set.
    margins
        ``(K+1,)`` the producer's smallest separation margin per step (informative
        only: the kernel recomputes it; must still be finite).
    segment_directions
        ``(K, P, 2)`` per segment (step k to k+1) and pair, a direction ``w`` with
        ``min w . z / |w| > d_min`` over ``conv(D_k ∪ D_{k+1})``, or zero where the
        radius bound suffices; required when the problem checks continuous
        separation, None (or absent) for the sampled check.
    """

    kind: ClassVar[str] = "reach"
    x0: FloatArray = field(repr=False)
    commands: FloatArray = field(repr=False)
    separation_method: NDArray[np.int8] = field(repr=False)
    separation_directions: FloatArray = field(repr=False)
    terminal_directions: FloatArray = field(repr=False)
    margins: FloatArray = field(repr=False)
    segment_directions: FloatArray | None = field(default=None, repr=False)

    @property
    def horizon(self) -> int:
        """K, the number of commands."""
        return int(np.shape(self.commands)[0])


def acceleration_margins(spec: ReachSpec, commands: FloatArray) -> FloatArray:
    """Return ``a_max - |a_{k,i}|`` rounded down, shape (K, N).

    ``hypot`` is correctly rounded to within one ulp, so subtracting one ulp-scale
    margin of ``|a|`` makes each entry a sound lower bound of the exact margin.
    """
    U = np.asarray(commands, dtype=np.float64)
    if U.ndim != 2 or U.shape[1] != 2 * spec.system.n_agents:
        raise InvalidArgument(
            f"commands: expected shape (K, {2 * spec.system.n_agents}) (ax, ay per agent), got {U.shape}"
        )
    norm = np.hypot(U[:, 0::2], U[:, 1::2])  # agent i's command is U[:, 2i : 2i + 2]
    return spec.a_max - norm - tol.margin(norm, 2)


def is_constant_velocity(spec: ReachSpec) -> bool:
    """Return whether zero command moves each agent as ``p+ = p + dt v``, ``v+ = v``.

    Exact comparison of the model's matrices (the terminal certificate's dynamics).
    """
    A = spec.system.A
    s = A.shape[0]
    pd, vd = list(spec.position_dims), list(spec.velocity_dims)
    if s != 4:
        return False
    dt = A[pd[0], vd[0]]
    want = np.zeros((4, 4))
    want[pd, pd] = 1.0
    want[vd, vd] = 1.0
    want[pd[0], vd[0]] = dt
    want[pd[1], vd[1]] = dt
    return bool(dt > 0.0 and np.array_equal(A, want))


def terminal_lower_bounds(
    seq: BlockReachSequence, spec: ReachSpec, W: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Return sound lower bounds of ``min w . dp`` and ``min w . dv`` per pair at step K.

    ``W`` has shape (P, 2) (unit length is not required: the position bound is
    divided by a rounded-up ``|w|``, the velocity bound only needs its sign).
    """
    ia, ja = spec.pairs
    m = seq.min_projection_at(seq.horizon, ia, ja, W, (spec.position_dims, spec.velocity_dims))
    return direction_distance_bound(m[0], W), m[1]


def _numeric(value: Any, name: str, shape: tuple[int, ...] | None = None, *, keep_int: bool = False) -> NDArray[Any]:
    """A fresh finite array from a certificate field, or MalformedCertificate.

    Only real numeric data is accepted: integers and floats (no bools, strings,
    complex numbers or objects, which numpy would otherwise coerce or truncate).
    The result is float64, or with ``keep_int`` an integer input keeps its dtype
    (integers have no NaN or inf). ``shape``, when given, is checked before any
    pass over the data.
    """
    if (
        type(value) is np.ndarray and value.base is None and not value.flags.writeable
        and value.flags.c_contiguous
    ):
        # The boundary's canonical copy (kernel.check and check_proposal pass only
        # certificates read once into fresh, read-only, owning arrays by
        # bbverify.boundary): data already copied by trusted code, not copied again.
        arr = value
    else:
        try:
            arr = np.array(value)
        except (TypeError, ValueError, OverflowError):
            raise MalformedCertificate(f"certificate: {name} must be a numeric array") from None
    if arr.dtype.kind not in "iuf":
        raise MalformedCertificate(
            f"certificate: {name} must hold real numbers, got dtype {arr.dtype} ({type(value).__name__})"
        )
    if shape is not None and arr.shape != shape:
        raise MalformedCertificate(f"certificate: {name} must have shape {shape}, got {arr.shape}")
    if arr.dtype.kind in "iu" and keep_int:
        return arr  # a fresh or canonical copy; integers are finite
    if arr.dtype == np.float64:
        out = arr  # fresh (np.array) or canonical: the kernel never writes to it
    else:
        with np.errstate(over="ignore", invalid="ignore"):
            out = arr.astype(np.float64)
    # One pass without a temporary: a sum of finite numbers is finite unless it
    # overflows, and any NaN or inf makes it NaN or inf; only then look closer.
    with np.errstate(over="ignore", invalid="ignore"):
        total = np.add.reduce(out, axis=None) if out.size else 0.0
    if not np.isfinite(total) and not np.isfinite(out).all():
        raise MalformedCertificate(f"certificate: {name} holds NaN or inf")
    return out


def _array(value: Any, name: str, shape: tuple[int, ...], *, integral: bool = False) -> NDArray[Any]:
    arr = _numeric(value, name, shape, keep_int=integral)
    if integral:
        if arr.dtype.kind in "iu":
            if arr.size and not (int(arr.min()) > -(2**31) and int(arr.max()) < 2**31):
                raise MalformedCertificate(f"certificate: {name} must hold integers")
            return arr
        if not (arr == np.floor(arr)).all() or not (np.abs(arr) < 2.0**31).all():
            raise MalformedCertificate(f"certificate: {name} must hold integers")
        return arr.astype(np.int64)
    return arr


@register(ReachCertificate)
def check_reach_certificate(cert: ReachCertificate, problem: Problem, *, prefix_only: bool = False) -> CheckResult:
    """Re-derive every claim of a reachability certificate (see the module docstring).

    Parameters come from the problem's :class:`ReachSpec` only (``d_min``,
    ``v_max``, ``a_max``, the sets, the separation semantics, the horizon cap); the
    certificate supplies the subject (``x0``, ``commands``) and the tier choices and
    directions to evaluate. Every field is validated (real, finite, exact shape;
    anything else is :class:`~bbverify.errors.MalformedCertificate`) and every
    acceptance test is written so that NaN fails it.

    ``prefix_only=True`` (RPI hold terminal, issue 15): re-derive the claims of steps
    ``0..K`` only (separation, between samples too, speed and acceleration); the
    caller (:mod:`bbverify.kernel.rpi`) checks the terminal itself.
    """
    spec = problem.extra.get("reach")
    if not isinstance(spec, ReachSpec):
        return CheckResult.unknown("kernel: the problem has no ReachSpec under extra['reach']")
    sysm = spec.system
    N, s = sysm.n_agents, sysm.agent_states
    U = _numeric(cert.commands, "commands")
    if U.ndim != 2 or U.shape[0] < 1 or U.shape[1] != sysm.command_dim:
        raise MalformedCertificate(f"certificate: commands must have shape (K >= 1, {sysm.command_dim}), got {U.shape}")
    K = U.shape[0]
    if not K <= spec.max_horizon:
        return CheckResult.unknown(f"kernel: horizon {K} exceeds the problem's max_horizon {spec.max_horizon}")
    ia, ja = spec.pairs
    P = ia.shape[0]
    x0 = _array(cert.x0, "x0", (N * s,))
    method = _array(cert.separation_method, "separation_method", (K + 1, P), integral=True)
    dirs = _array(cert.separation_directions, "separation_directions", (K + 1, P, 2))
    tdirs = _array(cert.terminal_directions, "terminal_directions", (P, 2))
    _array(cert.margins, "margins", (K + 1,))  # informative only, but well-formed
    if method.size and not (int(method.min()) >= RADIUS and int(method.max()) <= EXACT):  # tier codes 0, 1, 2
        raise MalformedCertificate("certificate: separation_method entries must be 0, 1 or 2")
    seg_dirs: FloatArray | None = None
    if spec.separation == "continuous":
        if cert.segment_directions is None:
            raise MalformedCertificate(
                "certificate: segment_directions (K, P, 2) is required: the problem checks "
                "separation between samples"
            )
        seg_dirs = _array(cert.segment_directions, "segment_directions", (K, P, 2))
    elif cert.segment_directions is not None:
        _array(cert.segment_directions, "segment_directions", (K, P, 2))

    acc = acceleration_margins(spec, U)
    if not (acc >= 0.0).all():
        k, i = np.argwhere(~(acc >= 0.0))[0]
        return CheckResult.unsafe(
            Counterexample(int(k), f"acceleration[{int(i)}]", float(acc[k, i]), x0.copy()),
            f"kernel: command {int(k)} exceeds a_max for agent {int(i)}",
        )

    # The kernel's own reach sets. x0 and U were validated above (float64, finite,
    # exact shapes), so the propagation's own input checks are not repeated.
    seq = spec.plan(K)._propagate(x0.reshape(N, s), U)
    pos, vel = spec.position_dims, spec.velocity_dims
    # Box pruning (larger scenes, ReachSpec.prune_above), re-derived from the kernel's
    # own reach sets: a pair whose boxes are separated by more than d_min (rounded
    # down) is proved at that step; only the remaining (step, pair) entries are
    # checked, with the certificate's claims for them (claims on pruned entries are
    # not needed and not read). Small scenes: every entry.
    prune = spec.prunes(K)
    cand = seq.prune_pairs(pos, spec.d_min) if prune else seq.all_pairs(K + 1)
    ks, ps, ci, cj = cand.rows, cand.pairs, cand.ia, cand.ja
    lower = seq.radius_separation_at(ks, ci, cj, pos)
    # Every (step, pair) in (step, pair) order when not pruned: the claims as they lie.
    claim = method[ks, ps] if prune else method.ravel()
    # A tier claim can only add a bound: every tier is sound, the largest counts
    # (fmax: a NaN bound never replaces a number).
    e1 = np.nonzero(claim == DIRECTION)[0]
    if e1.size:
        w = dirs[ks[e1], ps[e1]]
        b1 = direction_distance_bound(seq.pair_min_projection(ks[e1], ci[e1], cj[e1], w, pos), w)
        lower[e1] = np.fmax(lower[e1], b1)
    e2 = np.nonzero(claim == EXACT)[0]
    if e2.size:
        lower[e2] = np.fmax(lower[e2], seq.exact_pair_distance(ks[e2], ci[e2], cj[e2], pos))
    sep_margin = lower - spec.d_min
    if not (sep_margin > 0.0).all():
        e = int(np.argmax(~(sep_margin > 0.0)))
        k, p = int(ks[e]), int(ps[e])
        return CheckResult.unknown(
            f"kernel: separation claim fails at step {k} for agents ({int(ia[p])}, {int(ja[p])}): "
            f"re-derived lower bound {lower[e]:.6g} <= d_min {spec.d_min:.6g} (tier {int(method[k, p])})"
        )
    margin_all = float(min(cand.floor.min(), lower.min() if lower.size else np.inf)) - spec.d_min

    if seg_dirs is not None:
        sc = seq.prune_pairs(pos, spec.d_min, segments=True) if prune else seq.all_pairs(K)
        ks, ps, ci, cj = sc.rows, sc.pairs, sc.ia, sc.ja
        seg = seq.segment_radius_separation_at(ks, ci, cj, pos)
        sw = seg_dirs[ks, ps] if prune else seg_dirs.reshape(-1, 2)
        e1 = np.nonzero((sw[:, 0] != 0.0) | (sw[:, 1] != 0.0))[0]
        if e1.size:
            b = seq.segment_direction_bound(ks[e1], ci[e1], cj[e1], sw[e1], pos)
            seg[e1] = np.fmax(seg[e1], b)
        seg_margin = seg - spec.d_min
        if not (seg_margin > 0.0).all():
            e = int(np.argmax(~(seg_margin > 0.0)))
            k, p = int(ks[e]), int(ps[e])
            return CheckResult.unknown(
                f"kernel: separation between steps {k} and {k + 1} fails for agents "
                f"({int(ia[p])}, {int(ja[p])}): re-derived lower bound {seg[e]:.6g} <= d_min {spec.d_min:.6g}"
            )
        margin_all = min(margin_all, float(min(sc.floor.min(), seg.min() if seg.size else np.inf)) - spec.d_min)
    if not margin_all > 0.0:  # the pruned pairs' floors exceed d_min by construction
        return CheckResult.unknown(f"kernel: separation not proved (margin {margin_all:.6g})")

    vmax = seq.max_norm_upper(vel, spec.v_max)
    if not (vmax <= spec.v_max).all():
        k, i = np.argwhere(~(vmax <= spec.v_max))[0]
        return CheckResult.unknown(
            f"kernel: speed claim fails at step {int(k)} for agent {int(i)}: upper bound {vmax[k, i]:.6g} > v_max"
        )

    # RPI hold terminal (issue 15): the hold certificate's check re-derives the terminal.
    if prefix_only:
        prefix_margin = float(min(margin_all, (spec.v_max - vmax).min(), acc.min()))
        return CheckResult.safe(cert, prefix_margin, "kernel: reach sets recomputed, separation and limits re-derived")
    # end RPI hold terminal (issue 15)
    why = terminal_unsupported(spec, U)
    if why:
        return CheckResult.unknown(f"kernel: {why}")
    dp_min, dv_min = terminal_lower_bounds(seq, spec, tdirs)
    bad = ~((dp_min > spec.d_min) & (dv_min >= 0.0))
    if bad.any():
        p = int(np.argmax(bad))
        return CheckResult.unknown(
            f"kernel: terminal claim fails for agents ({int(ia[p])}, {int(ja[p])}): min w.dp = {dp_min[p]:.6g} "
            f"(needs > {spec.d_min:.6g}), min w.dv = {dv_min[p]:.6g} (needs >= 0)"
        )
    margin = float(min(margin_all, (dp_min - spec.d_min).min(), (spec.v_max - vmax).min(), acc.min()))
    what = "at and between samples" if seg_dirs is not None else "at the samples"
    return CheckResult.safe(
        cert, margin, f"kernel: reach sets recomputed, separation ({what}), limits and terminal re-derived"
    )


def terminal_unsupported(spec: ReachSpec, commands: FloatArray) -> str:
    """Return why the terminal divergence certificate cannot apply ('' when it can)."""
    if spec.disturbance is not None and spec.persistent_disturbance:
        return (
            "no terminal certificate under a persistent disturbance: with zero command "
            "the velocity uncertainty grows without bound (set persistent_disturbance=False "
            "only if the disturbance stops acting after the horizon)"
        )
    if commands[-1].any():  # NaN counts as non-zero
        return "the terminal divergence certificate needs the last command (repeated forever) to be zero"
    if not spec.constant_velocity:
        return "the terminal divergence certificate needs constant-velocity dynamics under zero command"
    return ""
