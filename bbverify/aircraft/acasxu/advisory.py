"""ACAS Xu advisory logic: the five networks, encounter inputs and fleet advisories.

Conventions (the F-16 state convention of the aircraft case study):

- an aircraft row is ``(pn, pe, psi, vt)``: north and east position (ft), heading psi
  (rad, 0 = north, clockwise positive, *not* wrapped) and true airspeed vt (ft/s);
- the ACAS Xu raw inputs are ``(rho, theta, psi_rel, v_own, v_int)`` (ft, rad, rad,
  ft/s, ft/s); theta and psi_rel are counterclockwise positive, in ``[-pi, pi)``;
- advisories are ``0 COC, 1 WL, 2 WR, 3 SL, 4 SR``; the minimum score wins, ties go to
  the lowest index (numpy ``argmin``); the advisory also indexes the network of the
  next query (the *previous advisory*).

References: Julian, Kochenderfer, Owen, "Deep neural network compression for aircraft
collision avoidance systems", JGCD 42(3), 2019 (the networks and their inputs); the
AeroBench F-16 ``acasxu`` branch and acasxu_closed_loop_sim (conversion from aircraft
states, cut-off, multi-aircraft logic), as documented in ``../shared/acasxu/README.md``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from bbverify.aircraft.acasxu.network import (
    MissingNetworkFile,
    Network,
    load_nnet,
    load_onnx,
)
from bbverify.errors import DimensionMismatch, InvalidArgument

__all__ = [
    "ADVISORIES",
    "BANK_ANGLES_DEG",
    "COC",
    "FleetAdvice",
    "NetworkSet",
    "RANGE_CUTOFF_FT",
    "REAL_NETWORK_NAMES",
    "SL",
    "SR",
    "TURN_RATES_DEG",
    "WL",
    "WR",
    "encounter_inputs",
    "fleet_advisories",
    "load_networks",
    "pair_advisories",
    "pairs_in_range",
    "shipped_network_dir",
]

#: Advisory names, in score order.
ADVISORIES: tuple[str, ...] = (
    "clear-of-conflict",
    "weak-left",
    "weak-right",
    "strong-left",
    "strong-right",
)
COC, WL, WR, SL, SR = 0, 1, 2, 3, 4
#: Intended turn rates, deg/s, counterclockwise (left) positive (Julian et al. 2019).
TURN_RATES_DEG: tuple[float, ...] = (0.0, 1.5, -1.5, 3.0, -3.0)
#: Bank-angle set points of the F-16 reference's ACAS Xu autopilot, deg (negative =
#: left wing down); AeroBench ``acasxu`` branch.
BANK_ANGLES_DEG: tuple[float, ...] = (0.0, -34.0, 34.0, -54.0, 54.0)
#: Beyond this horizontal range (ft) no network is queried: the pair is COC.
RANGE_CUTOFF_FT: float = 60760.0
#: File names of the public ACAS Xu networks (tau = 0), by previous advisory.
REAL_NETWORK_NAMES: tuple[str, ...] = tuple(
    f"ACASXU_run2a_{k + 1}_1_batch_2000.onnx" for k in range(5)
)
#: File names of the project's own networks, by previous advisory.
OWN_NETWORK_NAMES: tuple[str, ...] = tuple(f"bbv_hcas_prev{k}.nnet" for k in range(5))

_SLACK = 1e-6  # the reference asserts input ranges with this slack
_TWO_PI = 2.0 * math.pi

Backend = Literal["numpy", "torch"]
Precision = Literal["float32", "float64"]


def _int_array(name: str, value: Any, shape: tuple[int, ...], who: str) -> NDArray[np.int64]:
    arr = np.asarray(value)
    if arr.shape != shape:
        raise DimensionMismatch(f"{who}: {name} must have shape {shape}, got shape {arr.shape}")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        if not np.issubdtype(arr.dtype, np.floating) or not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
            raise InvalidArgument(f"{who}: {name} must hold integer advisories 0..4, got dtype {arr.dtype}")
    out = arr.astype(np.int64)
    if out.size and (out.min() < 0 or out.max() > 4):
        raise InvalidArgument(
            f"{who}: {name} must hold advisories 0..4, got values in "
            f"[{int(out.min())}, {int(out.max())}]"
        )
    return out


def _float_array(name: str, value: Any, shape: tuple[int, ...] | None, who: str) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidArgument(f"{who}: {name} must be numeric, got {type(value).__name__}") from exc
    if shape is not None and arr.shape != shape:
        raise DimensionMismatch(f"{who}: {name} must have shape {shape}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidArgument(f"{who}: {name} must be finite, got NaN/inf entries")
    return arr


def wrap_angle(angle: NDArray[np.float64]) -> NDArray[np.float64]:
    """Wrap to ``[-pi, pi)`` exactly as the reference: ``a mod 2pi``, minus 2pi if >= pi.

    Parameters
    ----------
    angle : ndarray

    Returns
    -------
    ndarray
        Same shape, float64.
    """
    a = np.mod(angle, _TWO_PI)
    return np.where(a >= math.pi, a - _TWO_PI, a)


@dataclass(frozen=True, eq=False)
class NetworkSet:
    """The five ACAS Xu networks, indexed by previous advisory (tau = 0).

    Parameters
    ----------
    networks : tuple of 5 Network
        ``networks[k]`` is queried when the previous advisory is ``k``.
    source : str
        Where they came from (a directory or ``"bbverify (shipped)"``).

    Raises
    ------
    InvalidArgument
        Not five networks, or a network that is not 5 inputs -> 5 outputs.
    """

    networks: tuple[Network, ...]
    source: str = ""
    _same_norm: bool = field(init=False, repr=False)
    _lo: NDArray[np.float64] = field(init=False, repr=False)  # (5, 5) valid box per network
    _hi: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        nets = tuple(self.networks)
        if len(nets) != 5:
            raise InvalidArgument(f"NetworkSet: networks must hold 5 networks, got {len(nets)}")
        for k, n in enumerate(nets):
            if not isinstance(n, Network):
                raise InvalidArgument(f"NetworkSet: networks[{k}] must be a Network, got {type(n).__name__}")
            if n.n_inputs != 5 or n.n_outputs != 5:
                raise InvalidArgument(
                    f"NetworkSet: networks[{k}] must map 5 inputs to 5 scores, got "
                    f"layer sizes {n.layer_sizes}"
                )
        object.__setattr__(self, "networks", nets)
        same = all(
            np.array_equal(n.input_mean, nets[0].input_mean)
            and np.array_equal(n.input_range, nets[0].input_range)
            for n in nets
        )
        object.__setattr__(self, "_same_norm", same)
        object.__setattr__(self, "_lo", np.array(
            [n.input_min if n.input_min is not None else np.full(5, -np.inf) for n in nets]
        ))
        object.__setattr__(self, "_hi", np.array(
            [n.input_max if n.input_max is not None else np.full(5, np.inf) for n in nets]
        ))

    def check_inputs(self, raw_inputs: Any, prev: Any) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Validate a batch of raw inputs and previous advisories.

        Parameters
        ----------
        raw_inputs : array_like, shape (M, 5)
        prev : array_like of int, shape (M,)

        Returns
        -------
        (ndarray (M, 5) float64, ndarray (M,) int64)

        Raises
        ------
        DimensionMismatch
            Wrong shapes.
        InvalidArgument
            NaN/inf, advisories outside 0..4, or inputs outside the chosen network's
            valid box (with the reference's 1e-6 slack); the message names the row and
            the input.
        """
        raw = _float_array("raw_inputs", raw_inputs, None, "NetworkSet.scores")
        if raw.ndim != 2 or raw.shape[1] != 5:
            raise DimensionMismatch(f"NetworkSet.scores: raw_inputs must have shape (M, 5), got shape {raw.shape}")
        p = _int_array("prev", prev, (raw.shape[0],), "NetworkSet.scores")
        # Each row is checked against the box of the network it selects.
        lo, hi = self._lo[p], self._hi[p]
        bad = (raw < lo - _SLACK) | (raw > hi + _SLACK)
        if bad.any():
            row, c = (int(v) for v in np.argwhere(bad)[0])
            names = ("rho", "theta", "psi", "v_own", "v_int")
            raise InvalidArgument(
                f"NetworkSet.scores: raw_inputs[{row}] {names[c]}={float(raw[row, c])!r} "
                f"is outside network {int(p[row])}'s valid range "
                f"[{float(lo[row, c])}, {float(hi[row, c])}]"
            )
        return raw, p

    def scores(
        self,
        raw_inputs: Any,
        prev: Any,
        *,
        precision: Precision = "float32",
        backend: Backend = "numpy",
    ) -> NDArray[np.float64]:
        """Scores of the network chosen per row by its previous advisory, batched.

        Parameters
        ----------
        raw_inputs : array_like, shape (M, 5)
            ``(rho, theta, psi, v_own, v_int)``, not normalised.
        prev : array_like of int, shape (M,)
            Previous advisory of each row: the index of its network.
        precision : {"float32", "float64"}
            ``"float32"`` (default): the reference's semantics, normalise in float64,
            cast to float32, float32 forward pass. ``"float64"``: everything in float64.
        backend : {"numpy", "torch"}
            Float32 forward pass with numpy (default, faster at fleet batch sizes,
            see ``benchmarks/bench_acasxu.py``) or torch. Ignored for float64.

        Returns
        -------
        ndarray, shape (M, 5), float64
            Raw network outputs (not de-normalised); the arg-min is the advisory.

        Raises
        ------
        DimensionMismatch, InvalidArgument
            See :meth:`check_inputs`; also an unknown precision or backend.

        Notes
        -----
        Rows are grouped by network: one forward call per network that occurs.
        """
        raw, p = self.check_inputs(raw_inputs, prev)
        return self._scores(raw, p, precision, backend)

    def _scores(
        self,
        raw: NDArray[np.float64],
        p: NDArray[np.int64],
        precision: Precision,
        backend: Backend,
    ) -> NDArray[np.float64]:
        out = np.empty((raw.shape[0], 5), dtype=np.float64)
        for rows, s in self._grouped(raw, p, precision, backend):
            out[rows] = s
        return out

    def _argmin(
        self,
        raw: NDArray[np.float64],
        p: NDArray[np.int64],
        precision: Precision,
        backend: Backend,
    ) -> NDArray[np.int64]:
        """``argmin(_scores(...), axis=1)`` without the float64 score array.

        The arg-min of the float32 outputs is the arg-min of their float64 copies
        (the cast is exact and keeps order and ties), so this is the same advisory.
        """
        adv = np.empty(raw.shape[0], dtype=np.int64)
        for rows, s in self._grouped(raw, p, precision, backend):
            adv[rows] = np.argmin(s, axis=1)
        return adv

    def _grouped(
        self,
        raw: NDArray[np.float64],
        p: NDArray[np.int64],
        precision: Precision,
        backend: Backend,
    ) -> Iterator[tuple[NDArray[np.intp], NDArray[Any]]]:
        """``(rows, scores of rows)`` per network that occurs, in network order.

        Rows are grouped by network, each group in ascending row order: the same
        forward calls on the same float32 arrays as one ``p == k`` mask per network
        (so the same bits), found with one stable sort instead of five masks.
        """
        if precision not in ("float32", "float64"):
            raise InvalidArgument(f"NetworkSet.scores: precision must be 'float32' or 'float64', got {precision!r}")
        if backend not in ("numpy", "torch"):
            raise InvalidArgument(f"NetworkSet.scores: backend must be 'numpy' or 'torch', got {backend!r}")
        m = raw.shape[0]
        if m == 0:
            return
        scaled_all: NDArray[Any] | None = None
        if self._same_norm:
            net0 = self.networks[0]
            # Elementwise, so scaling all rows at once gives each row the same bits
            # as scaling its group; the float32 cast is elementwise too.
            scaled_all = (raw - net0.input_mean) / net0.input_range
            if precision == "float32":
                scaled_all = scaled_all.astype(np.float32)
        order = np.argsort(p, kind="stable")
        if p.min() < 0 or p.max() > 4:
            # A caller of the unchecked core passed bad memory: never skip its rows.
            raise InvalidArgument(f"NetworkSet.scores: prev must hold advisories 0..4, got values in "
                                  f"[{int(p.min())}, {int(p.max())}]")
        counts = np.bincount(p, minlength=5)
        start = 0
        for k in range(5):
            c = int(counts[k])
            if c == 0:
                continue
            rows = order[start:start + c]
            start += c
            net = self.networks[k]
            if scaled_all is not None:
                scaled = scaled_all[rows] if c < m else scaled_all
            else:
                scaled = (raw[rows] - net.input_mean) / net.input_range
                if precision == "float32":
                    scaled = scaled.astype(np.float32)
            if precision == "float64":
                yield rows, net.evaluate(scaled)
            elif backend == "numpy":
                yield rows, net._forward32(np.ascontiguousarray(scaled, dtype=np.float32))
            else:
                yield rows, net._forward_torch(np.ascontiguousarray(scaled, dtype=np.float32))

    def advisories(self, raw_inputs: Any, prev: Any, **options: Any) -> NDArray[np.int64]:
        """Arg-min of :meth:`scores` (ties to the lowest index); no range cut-off.

        Returns
        -------
        ndarray of int64, shape (M,)
        """
        return np.asarray(np.argmin(self.scores(raw_inputs, prev, **options), axis=1), dtype=np.int64)


def shipped_network_dir() -> Path:
    """Folder of the project's own networks (package data, made by ``bbverify acasxu build``)."""
    return Path(str(resources.files("bbverify.aircraft.acasxu") / "data"))


def load_networks(directory: str | os.PathLike[str] | None = None) -> NetworkSet:
    """Load the five networks, indexed by previous advisory.

    Parameters
    ----------
    directory : str or PathLike, optional
        ``None``: the project's own shipped networks (``bbv_hcas_prev{k}.nnet`` in the
        package data). Otherwise a folder holding either the five real ACAS Xu ONNX
        files (``ACASXU_run2a_{k}_1_batch_2000.onnx``, k = 1..5), or five ``.nnet``
        files: ``bbv_hcas_prev{0..4}.nnet``, or ``ACASXU_run2a_{k}_1_batch_2000.nnet``,
        or exactly five ``*.nnet`` files taken in sorted name order.

    Returns
    -------
    NetworkSet

    Raises
    ------
    MissingNetworkFile
        No such folder, or it holds none of the layouts above.
    NetworkFileError
        A file that cannot be read (see :func:`load_nnet`, :func:`load_onnx`).
    """
    if directory is None:
        d = shipped_network_dir()
        paths = [d / n for n in OWN_NETWORK_NAMES]
        missing = [str(p) for p in paths if not p.is_file()]
        if missing:
            raise MissingNetworkFile(
                f"load_networks: the shipped networks are missing ({missing}); run "
                "`bbverify acasxu build` to make them"
            )
        return NetworkSet(tuple(load_nnet(p) for p in paths), source="bbverify (shipped)")
    d = Path(directory)
    if not d.is_dir():
        raise MissingNetworkFile(f"load_networks: directory does not exist: {d}")
    onnx_paths = [d / n for n in REAL_NETWORK_NAMES]
    if all(p.is_file() for p in onnx_paths):
        return NetworkSet(tuple(load_onnx(p) for p in onnx_paths), source=str(d))
    for names in (OWN_NETWORK_NAMES, tuple(n.replace(".onnx", ".nnet") for n in REAL_NETWORK_NAMES)):
        paths = [d / n for n in names]
        if all(p.is_file() for p in paths):
            return NetworkSet(tuple(load_nnet(p) for p in paths), source=str(d))
    nnets = sorted(d.glob("*.nnet"))
    if len(nnets) == 5:
        return NetworkSet(tuple(load_nnet(p) for p in nnets), source=str(d))
    raise MissingNetworkFile(
        f"load_networks: {d} holds neither the five ACAS Xu ONNX files "
        f"({REAL_NETWORK_NAMES[0]}, ...) nor five .nnet files (found "
        f"{len(nnets)} .nnet files)"
    )


def encounter_inputs(own: Any, intr: Any) -> NDArray[np.float64]:
    """ACAS Xu raw inputs of ownship/intruder pairs, as the F-16 reference builds them.

    Parameters
    ----------
    own, intr : array_like, shape (M, 4)
        Rows ``(pn, pe, psi, vt)``: north, east (ft), heading (rad, 0 = north,
        clockwise positive, not wrapped), true airspeed (ft/s).

    Returns
    -------
    ndarray, shape (M, 5), float64
        ``(rho, theta, psi_rel, v_own, v_int)``.

    Raises
    ------
    DimensionMismatch
        Shapes other than (M, 4) or different M.
    InvalidArgument
        NaN/inf entries.

    Notes
    -----
    With x = east, y = north and the math heading ``h = pi/2 - psi`` (0 = east,
    counterclockwise positive): ``rho = |p2 - p1|``,
    ``theta = wrap(atan2(y2 - y1, x2 - x1) - h1)``, ``psi_rel = wrap(h2 - h1)``, where
    ``wrap(a) = a mod 2pi``, then minus 2pi if the result is >= pi (range [-pi, pi)).
    The range cut-off is not applied here; see :data:`RANGE_CUTOFF_FT`.
    """
    o = _float_array("own", own, None, "encounter_inputs")
    i = _float_array("intr", intr, None, "encounter_inputs")
    if o.ndim != 2 or o.shape[1] != 4:
        raise DimensionMismatch(f"encounter_inputs: own must have shape (M, 4), got shape {o.shape}")
    if i.shape != o.shape:
        raise DimensionMismatch(f"encounter_inputs: intr must have shape {o.shape} like own, got shape {i.shape}")
    return _encounter_inputs(o[:, 0], o[:, 1], o[:, 2], o[:, 3], i[:, 0], i[:, 1], i[:, 2], i[:, 3])


def _encounter_inputs(
    n1: NDArray[np.float64], e1: NDArray[np.float64], psi1: NDArray[np.float64], v1: NDArray[np.float64],
    n2: NDArray[np.float64], e2: NDArray[np.float64], psi2: NDArray[np.float64], v2: NDArray[np.float64],
) -> NDArray[np.float64]:
    dx = e2 - e1
    dy = n2 - n1
    h1 = math.pi / 2 - psi1
    h2 = math.pi / 2 - psi2
    out = np.empty((dx.shape[0], 5))
    out[:, 0] = np.sqrt(dx * dx + dy * dy)
    out[:, 1] = wrap_angle(np.arctan2(dy, dx) - h1)
    out[:, 2] = wrap_angle(h2 - h1)
    out[:, 3] = v1
    out[:, 4] = v2
    return out


def pair_advisories(
    networks: NetworkSet, raw_inputs: Any, prev: Any, **options: Any
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Advisories of encounter queries with the range cut-off applied.

    Parameters
    ----------
    networks : NetworkSet
    raw_inputs : array_like, shape (M, 5)
    prev : array_like of int, shape (M,)
    **options
        ``precision`` and ``backend`` of :meth:`NetworkSet.scores`.

    Returns
    -------
    advisory : ndarray of int64, shape (M,)
        COC where ``rho > RANGE_CUTOFF_FT`` (no network runs), else the arg-min.
    scores : ndarray, shape (M, 5)
        NaN in the cut-off rows.

    Raises
    ------
    DimensionMismatch, InvalidArgument
        As :meth:`NetworkSet.scores` (the cut-off rows are not range-checked).
    """
    try:
        raw = np.asarray(raw_inputs, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidArgument(f"pair_advisories: raw_inputs must be numeric, got {type(raw_inputs).__name__}") from exc
    if raw.ndim != 2 or raw.shape[1] != 5:
        raise DimensionMismatch(f"pair_advisories: raw_inputs must have shape (M, 5), got shape {raw.shape}")
    p = _int_array("prev", prev, (raw.shape[0],), "pair_advisories")
    if np.any(np.isnan(raw[:, 0])):
        raise InvalidArgument("pair_advisories: raw_inputs rho must not be NaN")
    # Rows beyond the cut-off are never queried, so their other inputs are not checked.
    near = raw[:, 0] <= RANGE_CUTOFF_FT
    scores = np.full((raw.shape[0], 5), np.nan)
    adv = np.zeros(raw.shape[0], dtype=np.int64)
    if near.any():
        s = networks.scores(raw[near], p[near], **options)
        scores[near] = s
        adv[near] = np.argmin(s, axis=1)
    return adv, scores


#: Fleets at least this large find their in-range pairs with a k-d tree; smaller ones
#: enumerate all N (N - 1) ordered pairs (cheaper below ~30 aircraft, same result).
PRUNE_MIN_AIRCRAFT = 32
# The tree's radius is padded so that no pair the exact test ``rho <= RANGE_CUTOFF_FT``
# keeps can be lost to the tree's own rounding; the exact test then runs on the
# candidates as before. 1e-9 relative is ~6e-5 ft, far above the rounding of either
# distance computation (~1e-11 ft at this range) and far below any spacing that matters.
_PRUNE_PAD = 1e-9


def pairs_in_range(
    pn: Any, pe: Any, radius: float = RANGE_CUTOFF_FT, *, prune: bool | None = None
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Ordered pairs ``(i, j)``, ``i != j``, that may lie within ``radius`` ft, row-major.

    Parameters
    ----------
    pn, pe : array_like, shape (N,)
        North and east positions, ft (finite).
    radius : float
        Horizontal range, ft.
    prune : bool, optional
        ``True``: a ``scipy.spatial.cKDTree`` finds the candidates (work grows with
        the pairs in range); ``False``: all ``N (N - 1)`` ordered pairs; ``None``
        (default): prune from :data:`PRUNE_MIN_AIRCRAFT` aircraft on.

    Returns
    -------
    ii, jj : ndarray of int64, shape (M,)
        Sorted by ``(i, j)``. With pruning, a superset of the pairs at distance
        ``<= radius`` (by a relative pad of 1e-9) and a subset of all pairs, in the
        same order as the unpruned list: filtering both by the exact range test
        gives the same rows in the same order.
    """
    pn_a = np.asarray(pn, dtype=np.float64).reshape(-1)
    pe_a = np.asarray(pe, dtype=np.float64).reshape(-1)
    n = pn_a.shape[0]
    if prune is None:
        prune = n >= PRUNE_MIN_AIRCRAFT
    if not prune or n < 2:
        ii, jj = np.nonzero(~np.eye(n, dtype=bool))
        return ii.astype(np.int64), jj.astype(np.int64)
    from scipy.spatial import cKDTree

    tree = cKDTree(np.column_stack([pn_a, pe_a]))
    half = tree.query_pairs(float(radius) * (1 + _PRUNE_PAD) + _PRUNE_PAD, output_type="ndarray")
    if half.shape[0] == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty.copy()
    ii = np.concatenate([half[:, 0], half[:, 1]]).astype(np.int64)
    jj = np.concatenate([half[:, 1], half[:, 0]]).astype(np.int64)
    order = np.argsort(ii * n + jj, kind="stable")
    return ii[order], jj[order]


@dataclass(frozen=True, eq=False)
class FleetAdvice:
    """Advisories of a fleet at one decision (immutable).

    Attributes
    ----------
    command : ndarray of int64, shape (N,)
        The advisory each aircraft flies.
    pair_advisory : ndarray of int64, shape (N, N)
        ``pair_advisory[i, j]``: ownship i's advisory against intruder j; the
        diagonal is 0; COC beyond the range cut-off. It is the next decision's
        ``prev_pair``.
    closest : ndarray of int64, shape (N,)
        The intruder whose advisory won, -1 if every pair is COC.
    """

    command: NDArray[np.int64]
    pair_advisory: NDArray[np.int64]
    closest: NDArray[np.int64]

    def __post_init__(self) -> None:
        for name in ("command", "pair_advisory", "closest"):
            arr = np.array(getattr(self, name), dtype=np.int64, copy=True)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)


def fleet_advisories(
    pn: Any,
    pe: Any,
    psi: Any,
    vt: Any,
    prev_pair: Any,
    networks: NetworkSet,
    index_by: Literal["pair", "ownship"] = "pair",
    prev_own: Any = None,
    *,
    precision: Precision = "float32",
    backend: Backend = "numpy",
    check_ranges: bool = True,
    prune: bool | None = None,
) -> FleetAdvice:
    """Every aircraft against every other in one batched call; the closest non-COC wins.

    Parameters
    ----------
    pn, pe, psi, vt : array_like, shape (N,)
        North, east (ft), heading (rad, 0 = north, clockwise positive), airspeed (ft/s).
    prev_pair : array_like of int, shape (N, N)
        Previous advisory of each ordered pair (ownship i, intruder j); the diagonal is
        ignored. Start with zeros.
    networks : NetworkSet
    index_by : {"pair", "ownship"}
        Which previous advisory picks the network of pair (i, j): ``"pair"`` (default,
        the F-16 reference's choice) uses ``prev_pair[i, j]``; ``"ownship"`` uses
        ``prev_own[i]``, the advisory ownship i flew (the single-intruder Dubins
        reference's choice). The reference README reports that ``"ownship"`` changes
        the circle scenarios a lot (4 and 7 aircraft come within 9 ft and 8 ft).
    prev_own : array_like of int, shape (N,), optional
        Required when ``index_by="ownship"``, ignored otherwise.
    precision, backend
        As :meth:`NetworkSet.scores`.
    check_ranges : bool
        Check every query against its network's valid input box (default True). False
        skips only that check (shapes, finiteness and advisory codes are always
        checked), for a caller that keeps speeds in [100, 1200] ft/s itself.
    prune : bool, optional
        Find the pairs within range with a k-d tree (see :func:`pairs_in_range`);
        the advisories are the same either way (the networks see the same rows in
        the same order). Default: from :data:`PRUNE_MIN_AIRCRAFT` aircraft on.

    Returns
    -------
    FleetAdvice

    Raises
    ------
    DimensionMismatch, InvalidArgument
        Shapes that disagree, NaN/inf, bad advisory codes, unknown ``index_by``,
        missing ``prev_own``, speeds outside the networks' range.

    Notes
    -----
    For each ordered pair with horizontal range rho <= 60760 ft the chosen network
    scores the pair and the arg-min is its advisory; beyond the cut-off the pair is COC.
    Ownship i then flies the advisory of the intruder with the smallest squared range
    ``de**2 + dn**2`` among those whose advisory is not COC (exact ties: lowest index),
    or COC if there is none. Squared ranges, not rho, because exact rho ties occur in
    the symmetric circle scenarios and the reference resolves them this way.
    """
    who = "fleet_advisories"
    pn_a = _float_array("pn", pn, None, who)
    if pn_a.ndim != 1:
        raise DimensionMismatch(f"{who}: pn must have shape (N,), got shape {pn_a.shape}")
    n = pn_a.shape[0]
    pe_a = _float_array("pe", pe, (n,), who)
    psi_a = _float_array("psi", psi, (n,), who)
    vt_a = _float_array("vt", vt, (n,), who)
    prev = _int_array("prev_pair", prev_pair, (n, n), who)
    if not isinstance(networks, NetworkSet):
        raise InvalidArgument(f"{who}: networks must be a NetworkSet, got {type(networks).__name__}")
    po: NDArray[np.int64] | None = None
    if index_by == "ownship":
        if prev_own is None:
            raise InvalidArgument(f"{who}: index_by='ownship' needs prev_own (N,), got None")
        po = _int_array("prev_own", prev_own, (n,), who)
    elif index_by != "pair":
        raise InvalidArgument(f"{who}: index_by must be 'pair' or 'ownship', got {index_by!r}")
    return _fleet_advice(pn_a, pe_a, psi_a, vt_a, prev, po, networks, precision, backend, check_ranges, prune)[0]


def _fleet_advice(
    pn: NDArray[np.float64],
    pe: NDArray[np.float64],
    psi: NDArray[np.float64],
    vt: NDArray[np.float64],
    prev_pair: NDArray[np.int64],
    prev_own: NDArray[np.int64] | None,
    networks: NetworkSet,
    precision: Precision = "float32",
    backend: Backend = "numpy",
    check_ranges: bool = False,
    prune: bool | None = None,
) -> tuple[FleetAdvice, int]:
    """:func:`fleet_advisories` on validated arrays (float64 ``(N,)``, int64 advisories),
    and the number of pair queries the networks answered.

    ``prev_own`` not None selects ``index_by="ownship"``. The work after the pair
    selection grows with the pairs in range, not with N**2 (only the returned
    ``pair_advisory`` matrix is N x N).
    """
    n = pn.shape[0]
    if n == 0:
        empty = np.zeros(0, dtype=np.int64)
        return FleetAdvice(command=empty, pair_advisory=np.zeros((0, 0), dtype=np.int64), closest=empty), 0
    ii, jj = pairs_in_range(pn, pe, RANGE_CUTOFF_FT, prune=prune)
    raw = _encounter_inputs(pn[ii], pe[ii], psi[ii], vt[ii], pn[jj], pe[jj], psi[jj], vt[jj])
    near = raw[:, 0] <= RANGE_CUTOFF_FT
    if not near.all():
        ii, jj, raw = ii[near], jj[near], raw[near]
    pair_adv = np.zeros((n, n), dtype=np.int64)
    command = np.zeros(n, dtype=np.int64)
    closest = np.full(n, -1, dtype=np.int64)
    if ii.shape[0] == 0:
        return FleetAdvice(command=command, pair_advisory=pair_adv, closest=closest), 0
    q_prev = prev_pair[ii, jj] if prev_own is None else prev_own[ii]
    if check_ranges:
        raw, q_prev = networks.check_inputs(raw, q_prev)
    adv = networks._argmin(raw, q_prev, precision, backend)
    pair_adv[ii, jj] = adv
    # Ownship i flies the advisory of its nearest alerting intruder. "Nearest"
    # compares squared ranges, not rho: the symmetric circle starts have pairs at the
    # same rho to the last bit, and the reference's choice between them follows the
    # squared distances (checked on its 15-aircraft decisions). Exact ties go to the
    # lowest intruder index, as a row-wise argmin over an N x N matrix would.
    alert = adv != COC
    if alert.any():
        ia, ja, aa = ii[alert], jj[alert], adv[alert]
        dn = pn[ja] - pn[ia]
        de = pe[ja] - pe[ia]
        d2 = de * de + dn * dn
        order = np.lexsort((ja, d2, ia))
        first = np.ones(order.shape[0], dtype=bool)
        first[1:] = ia[order[1:]] != ia[order[:-1]]
        win = order[first]
        closest[ia[win]] = ja[win]
        command[ia[win]] = aa[win]
    return FleetAdvice(command=command, pair_advisory=pair_adv, closest=closest), int(ii.shape[0])
