"""Fully connected ReLU networks with their input normalisation, and their file formats.

A :class:`Network` is the ACAS Xu shape: an MLP ``5 -> hidden ... -> 5`` with ReLU on
every hidden layer, a linear output layer, and the affine input normalisation
``scaled = (raw - mean) / range``. Two file formats are read:

- ``.nnet`` (read and write): the text format of the ACAS Xu / Reluplex tool chain
  (Katz et al. 2017, Julian et al.), which also stores the normalisation;
- ONNX (read): the MATLAB-exported ACAS Xu graphs (IR 3, opset 8, weights listed both
  as initializers and as graph inputs), and the equivalent modern ``Gemm`` graphs.

Array convention, repeated in every docstring: layer ``k`` has weights ``W_k`` of shape
``(n_out, n_in)`` (one row per output neuron, the ``.nnet`` order) and biases ``(n_out,)``;
inputs are batched row-wise, ``(M, n_inputs)``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from bbverify.errors import InvalidArgument, UnsupportedOperation

if TYPE_CHECKING:
    import torch

__all__ = [
    "ACASXU_INPUT_MAX",
    "ACASXU_INPUT_MEAN",
    "ACASXU_INPUT_MIN",
    "ACASXU_INPUT_RANGE",
    "MissingNetworkFile",
    "Network",
    "NetworkFileError",
    "UnsupportedNetworkGraph",
    "load_nnet",
    "load_onnx",
    "save_nnet",
]

# The ACAS Xu input normalisation, identical in the AeroBench `acasxu` branch and in
# acasxu_closed_loop_sim, and in the headers of the published .nnet files
# (Katz et al., "Reluplex", CAV 2017, ACAS Xu benchmark). Inputs are
# (rho ft, theta rad, psi rad, v_own ft/s, v_int ft/s).
ACASXU_INPUT_MEAN: NDArray[np.float64] = np.array([19791.091, 0.0, 0.0, 650.0, 600.0])
ACASXU_INPUT_RANGE: NDArray[np.float64] = np.array(
    [60261.0, 6.28318530718, 6.28318530718, 1100.0, 1200.0]
)
# The valid input box of the networks (the reference asserts it, with 1e-6 slack).
ACASXU_INPUT_MIN: NDArray[np.float64] = np.array([0.0, -math.pi, -math.pi, 100.0, 0.0])
ACASXU_INPUT_MAX: NDArray[np.float64] = np.array(
    [60760.0, math.pi, math.pi, 1200.0, 1200.0]
)
for _a in (ACASXU_INPUT_MEAN, ACASXU_INPUT_RANGE, ACASXU_INPUT_MIN, ACASXU_INPUT_MAX):
    _a.flags.writeable = False


class NetworkFileError(InvalidArgument):
    """A network file cannot be read: truncated, inconsistent sizes, non-finite values."""


class MissingNetworkFile(NetworkFileError, FileNotFoundError):
    """A network file or directory does not exist."""


class UnsupportedNetworkGraph(NetworkFileError, UnsupportedOperation):
    """An ONNX graph is well formed but is not the ReLU-MLP pattern this loader reads."""


def _frozen(a: NDArray[Any], dtype: type = np.float64) -> NDArray[Any]:
    out: NDArray[Any] = np.array(a, dtype=dtype, copy=True)
    out.flags.writeable = False
    return out


def _check_vector(name: str, value: Any, size: int) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidArgument(f"Network: {name} must be numeric, got {value!r}") from exc
    if arr.shape != (size,):
        raise InvalidArgument(
            f"Network: {name} must have shape ({size},), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidArgument(f"Network: {name} must be finite, got {arr.tolist()}")
    return _frozen(arr)


@dataclass(frozen=True, eq=False)
class Network:
    """A ReLU multilayer perceptron with its input normalisation (immutable).

    Parameters
    ----------
    weights : tuple of ndarray
        ``weights[k]`` has shape ``(n_out_k, n_in_k)``, one row per output neuron;
        ``n_in_{k+1} == n_out_k``. ReLU follows every layer except the last.
    biases : tuple of ndarray
        ``biases[k]`` has shape ``(n_out_k,)``.
    input_mean, input_range : ndarray, shape (n_inputs,)
        ``scaled = (raw - input_mean) / input_range``; ranges must be positive.
    input_min, input_max : ndarray, shape (n_inputs,), optional
        The valid raw input box (the ``.nnet`` header's bounds). ``None``: unbounded.
    output_mean, output_range : float, optional
        ``.nnet`` output de-normalisation, ``y_raw = y * output_range + output_mean``.
        It is affine with a positive factor, so it never changes the arg-min.

    Raises
    ------
    InvalidArgument
        Layer sizes that do not chain, wrong array shapes, non-finite values,
        non-positive ranges or ``input_min > input_max``.

    Notes
    -----
    All arrays are copied to float64 and marked read-only. Float32 copies (for the
    fast path and torch) are made once, at construction.
    """

    weights: tuple[NDArray[np.float64], ...]
    biases: tuple[NDArray[np.float64], ...]
    input_mean: NDArray[np.float64]
    input_range: NDArray[np.float64]
    input_min: NDArray[np.float64] | None = None
    input_max: NDArray[np.float64] | None = None
    output_mean: float | None = None
    output_range: float | None = None
    _w32t: tuple[NDArray[np.float32], ...] = field(init=False, repr=False)
    _b32: tuple[NDArray[np.float32], ...] = field(init=False, repr=False)
    _torch: list[Any] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        ws = tuple(self.weights)
        bs = tuple(self.biases)
        if len(ws) == 0:
            raise InvalidArgument("Network: weights must hold at least one layer, got 0")
        if len(ws) != len(bs):
            raise InvalidArgument(
                f"Network: weights has {len(ws)} layers but biases has {len(bs)}"
            )
        fw: list[NDArray[np.float64]] = []
        fb: list[NDArray[np.float64]] = []
        n_in_expected: int | None = None
        for k, (w, b) in enumerate(zip(ws, bs)):
            w_arr = np.asarray(w, dtype=np.float64)
            b_arr = np.asarray(b, dtype=np.float64)
            if w_arr.ndim != 2 or w_arr.shape[0] == 0 or w_arr.shape[1] == 0:
                raise InvalidArgument(
                    f"Network: weights[{k}] must be a non-empty 2-D (n_out, n_in) "
                    f"array, got shape {w_arr.shape}"
                )
            if n_in_expected is not None and w_arr.shape[1] != n_in_expected:
                raise InvalidArgument(
                    f"Network: weights[{k}] has {w_arr.shape[1]} inputs but layer "
                    f"{k - 1} has {n_in_expected} outputs (layer sizes must chain)"
                )
            if b_arr.shape != (w_arr.shape[0],):
                raise InvalidArgument(
                    f"Network: biases[{k}] must have shape ({w_arr.shape[0]},), got "
                    f"shape {b_arr.shape}"
                )
            for what, arr in (("weights", w_arr), ("biases", b_arr)):
                if not np.all(np.isfinite(arr)):
                    bad = int(np.count_nonzero(~np.isfinite(arr)))
                    raise InvalidArgument(
                        f"Network: {what}[{k}] must be finite, got {bad} NaN/inf values"
                    )
            n_in_expected = w_arr.shape[0]
            fw.append(_frozen(w_arr))
            fb.append(_frozen(b_arr))
        n_inputs = fw[0].shape[1]
        mean = _check_vector("input_mean", self.input_mean, n_inputs)
        rng = _check_vector("input_range", self.input_range, n_inputs)
        if np.any(rng <= 0):
            raise InvalidArgument(
                f"Network: input_range must be positive, got {rng.tolist()}"
            )
        lo = None if self.input_min is None else _check_vector("input_min", self.input_min, n_inputs)
        hi = None if self.input_max is None else _check_vector("input_max", self.input_max, n_inputs)
        if lo is not None and hi is not None and np.any(lo > hi):
            raise InvalidArgument(
                f"Network: input_min {lo.tolist()} exceeds input_max {hi.tolist()}"
            )
        for name in ("output_mean", "output_range"):
            v = getattr(self, name)
            if v is not None:
                if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(float(v)):
                    raise InvalidArgument(f"Network: {name} must be a finite float, got {v!r}")
                object.__setattr__(self, name, float(v))
        if self.output_range is not None and self.output_range <= 0:
            raise InvalidArgument(
                f"Network: output_range must be positive, got {self.output_range}"
            )
        object.__setattr__(self, "weights", tuple(fw))
        object.__setattr__(self, "biases", tuple(fb))
        object.__setattr__(self, "input_mean", mean)
        object.__setattr__(self, "input_range", rng)
        object.__setattr__(self, "input_min", lo)
        object.__setattr__(self, "input_max", hi)
        object.__setattr__(
            self, "_w32t", tuple(_frozen(np.ascontiguousarray(w.T), np.float32) for w in fw)
        )
        object.__setattr__(self, "_b32", tuple(_frozen(b, np.float32) for b in fb))
        object.__setattr__(self, "_torch", [])

    # ------------------------------------------------------------------ shape
    @property
    def n_inputs(self) -> int:
        """Number of inputs (columns of the first weight matrix)."""
        return int(self.weights[0].shape[1])

    @property
    def n_outputs(self) -> int:
        """Number of outputs (rows of the last weight matrix)."""
        return int(self.weights[-1].shape[0])

    @property
    def layer_sizes(self) -> tuple[int, ...]:
        """``(n_inputs, hidden_1, ..., n_outputs)``."""
        return (self.n_inputs, *(int(w.shape[0]) for w in self.weights))

    # ---------------------------------------------------------- evaluation
    def _check_batch(self, x: Any, name: str) -> NDArray[Any]:
        arr = np.asarray(x)
        if arr.ndim != 2 or arr.shape[1] != self.n_inputs:
            raise InvalidArgument(
                f"Network: {name} must have shape (M, {self.n_inputs}), got shape "
                f"{arr.shape}"
            )
        if not np.issubdtype(arr.dtype, np.number):
            raise InvalidArgument(f"Network: {name} must be numeric, got dtype {arr.dtype}")
        if not np.all(np.isfinite(arr)):
            raise InvalidArgument(f"Network: {name} must be finite, got NaN/inf entries")
        return arr

    def normalize(self, raw_inputs: Any) -> NDArray[np.float64]:
        """Scale raw inputs, ``(raw - input_mean) / input_range``, in float64.

        Parameters
        ----------
        raw_inputs : array_like, shape (M, n_inputs)

        Returns
        -------
        ndarray, shape (M, n_inputs), float64

        Raises
        ------
        InvalidArgument
            Wrong shape or non-finite entries.
        """
        raw = self._check_batch(raw_inputs, "raw_inputs").astype(np.float64, copy=False)
        return (raw - self.input_mean) / self.input_range

    def evaluate(self, scaled_inputs: Any) -> NDArray[np.float64]:
        """Forward pass in float64 on already scaled inputs (the reference path).

        Parameters
        ----------
        scaled_inputs : array_like, shape (M, n_inputs)

        Returns
        -------
        ndarray, shape (M, n_outputs), float64
            The output layer, *not* de-normalised (as the ACAS Xu references use it).

        Raises
        ------
        InvalidArgument
            Wrong shape or non-finite entries.
        """
        h = self._check_batch(scaled_inputs, "scaled_inputs").astype(np.float64)
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ w.T + b
            if k < last:
                np.maximum(h, 0.0, out=h)
        return h

    def evaluate_float32(self, scaled_inputs: Any) -> NDArray[np.float32]:
        """Forward pass in float32 with numpy (the fast path).

        Parameters
        ----------
        scaled_inputs : array_like, shape (M, n_inputs)
            Cast to float32 first.

        Returns
        -------
        ndarray, shape (M, n_outputs), float32

        Raises
        ------
        InvalidArgument
            Wrong shape or non-finite entries.
        """
        x = self._check_batch(scaled_inputs, "scaled_inputs")
        return self._forward32(np.ascontiguousarray(x, dtype=np.float32))

    def _forward32(self, h: NDArray[np.float32]) -> NDArray[np.float32]:
        # Unchecked float32 forward pass; callers validate.
        last = len(self._w32t) - 1
        for k in range(last + 1):
            h = h @ self._w32t[k]
            h += self._b32[k]
            if k < last:
                np.maximum(h, 0.0, out=h)
        return h

    def evaluate_torch(self, scaled_inputs: Any) -> NDArray[np.float32]:
        """Forward pass in float32 with torch (CPU, no autograd).

        Parameters
        ----------
        scaled_inputs : array_like, shape (M, n_inputs)

        Returns
        -------
        ndarray, shape (M, n_outputs), float32

        Raises
        ------
        InvalidArgument
            Wrong shape or non-finite entries.
        """
        x = self._check_batch(scaled_inputs, "scaled_inputs")
        return self._forward_torch(np.ascontiguousarray(x, dtype=np.float32))

    def _forward_torch(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        import torch

        layers = self.torch_parameters()
        with torch.inference_mode():
            h = torch.from_numpy(x)
            last = len(layers) - 1
            for k, (w, b) in enumerate(layers):
                h = torch.addmm(b, h, w)
                if k < last:
                    h = torch.relu_(h)
            return h.numpy()

    def torch_parameters(self) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Float32 torch tensors ``(W_k^T, b_k)``, made once and cached.

        Returns
        -------
        list of (Tensor, Tensor)
            ``W_k^T`` of shape ``(n_in, n_out)`` and ``b_k`` of shape ``(n_out,)``.
        """
        if not self._torch:
            import torch

            self._torch.extend(
                (torch.tensor(np.array(w)), torch.tensor(np.array(b)))
                for w, b in zip(self._w32t, self._b32)
            )
        return self._torch

    def denormalize_outputs(self, outputs: Any) -> NDArray[np.float64]:
        """Apply the output de-normalisation (identity when none is stored).

        Parameters
        ----------
        outputs : array_like, shape (M, n_outputs)

        Returns
        -------
        ndarray, shape (M, n_outputs), float64
        """
        y = np.asarray(outputs, dtype=np.float64)
        mean = 0.0 if self.output_mean is None else self.output_mean
        scale = 1.0 if self.output_range is None else self.output_range
        return y * scale + mean

    def same_as(self, other: Network) -> bool:
        """Whether both networks hold exactly the same numbers (bitwise equal floats)."""
        def eq(a: NDArray[np.float64] | None, b: NDArray[np.float64] | None) -> bool:
            if a is None or b is None:
                return a is None and b is None
            return a.shape == b.shape and bool(np.array_equal(a, b))

        return (
            len(self.weights) == len(other.weights)
            and all(eq(a, b) for a, b in zip(self.weights, other.weights))
            and all(eq(a, b) for a, b in zip(self.biases, other.biases))
            and eq(self.input_mean, other.input_mean)
            and eq(self.input_range, other.input_range)
            and eq(self.input_min, other.input_min)
            and eq(self.input_max, other.input_max)
            and self.output_mean == other.output_mean
            and self.output_range == other.output_range
        )


# ====================================================================== .nnet


def _fmt(x: float) -> str:
    # repr() is the shortest string that reads back to the same float64: exact round trip.
    return repr(float(x))


def save_nnet(network: Network, path: str | os.PathLike[str], *, comment: str = "") -> None:
    """Write a network in the ``.nnet`` text format.

    Parameters
    ----------
    network : Network
    path : str or PathLike
    comment : str, optional
        Extra header lines (each written after ``//``).

    Raises
    ------
    InvalidArgument
        ``network`` is not a :class:`Network`.

    Notes
    -----
    Layout (one item per line, comma separated with a trailing comma): ``//`` header
    lines; ``n_layers, n_inputs, n_outputs, max_layer_size``; the layer sizes; a flag
    ``0``; input minimums; input maximums; means (inputs, then the output mean); ranges
    (inputs, then the output range); then for each layer the rows of ``W_k`` followed by
    one bias per line. Missing bounds are written as ``+-1.7976931348623157e308`` and a
    missing output mean/range as 0/1. Floats are written with ``repr`` so that reading
    the file back gives bitwise the same network.
    """
    if not isinstance(network, Network):
        raise InvalidArgument(f"save_nnet: network must be a Network, got {type(network).__name__}")
    sizes = network.layer_sizes
    n_in = network.n_inputs
    lo = network.input_min if network.input_min is not None else np.full(n_in, -np.finfo(float).max)
    hi = network.input_max if network.input_max is not None else np.full(n_in, np.finfo(float).max)
    out_mean = 0.0 if network.output_mean is None else network.output_mean
    out_range = 1.0 if network.output_range is None else network.output_range
    lines: list[str] = ["// Neural network file (.nnet format), written by bbverify"]
    lines += [f"// {c}" for c in comment.splitlines()]

    def row(values: Any) -> str:
        return ",".join(_fmt(v) for v in values) + ","

    lines.append(f"{len(sizes) - 1},{n_in},{network.n_outputs},{max(sizes)},")
    lines.append(",".join(str(s) for s in sizes) + ",")
    lines.append("0,")
    lines.append(row(lo))
    lines.append(row(hi))
    lines.append(row([*network.input_mean, out_mean]))
    lines.append(row([*network.input_range, out_range]))
    for w, b in zip(network.weights, network.biases):
        lines.extend(row(r) for r in w)
        lines.extend(_fmt(v) + "," for v in b)
    Path(path).write_text("\n".join(lines) + "\n", encoding="ascii")


class _Lines:
    """Numeric lines of a .nnet file, with the line number for error messages."""

    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        self.rows: list[tuple[int, str]] = []
        started = False
        for number, line in enumerate(text.splitlines(), start=1):
            s = line.strip()
            if not started and (s.startswith("//") or s == ""):
                continue
            started = True
            if s:
                self.rows.append((number, s))
        self.pos = 0

    def fail(self, what: str) -> NetworkFileError:
        return NetworkFileError(f"load_nnet: {self.path}: {what}")

    def next(self, what: str, count: int | None, *, integer: bool = False) -> list[float]:
        if self.pos >= len(self.rows):
            raise self.fail(f"file ends early (truncated): expected {what} after line "
                            f"{self.rows[-1][0] if self.rows else 0}")
        number, s = self.rows[self.pos]
        self.pos += 1
        fields = [f.strip() for f in s.split(",")]
        if fields and fields[-1] == "":
            fields = fields[:-1]
        try:
            values = [float(f) for f in fields]
        except ValueError as exc:
            raise self.fail(f"line {number}: expected {what} as numbers, got {s[:80]!r}") from exc
        if count is not None and len(values) != count:
            raise self.fail(
                f"line {number}: expected {count} values for {what}, got {len(values)}"
            )
        if integer and not all(v.is_integer() and v >= 0 for v in values):
            raise self.fail(f"line {number}: expected non-negative integers for {what}, got {s[:80]!r}")
        if not all(math.isfinite(v) for v in values):
            raise self.fail(f"line {number}: {what} must be finite, got {s[:80]!r}")
        return values


def load_nnet(path: str | os.PathLike[str]) -> Network:
    """Read a network from a ``.nnet`` text file.

    Parameters
    ----------
    path : str or PathLike

    Returns
    -------
    Network

    Raises
    ------
    MissingNetworkFile
        The file does not exist.
    NetworkFileError
        Truncated file, layer sizes that disagree with the header or with the weight
        rows, non-numeric or non-finite values, trailing data.

    Notes
    -----
    See :func:`save_nnet` for the layout. Bounds of magnitude >= 1e300 mean "none".
    """
    p = Path(path)
    if not p.is_file():
        raise MissingNetworkFile(f"load_nnet: no such file: {p}")
    try:
        text = p.read_text(encoding="ascii")
    except UnicodeDecodeError as exc:
        raise NetworkFileError(f"load_nnet: {p}: not an ASCII .nnet text file") from exc
    ln = _Lines(p, text)
    header = ln.next("the header 'n_layers, n_inputs, n_outputs, max_layer_size'", 4, integer=True)
    n_layers, n_in, n_out, max_size = (int(v) for v in header)
    if n_layers < 1 or n_in < 1 or n_out < 1:
        raise ln.fail(f"header must give positive sizes, got {header}")
    sizes = [int(v) for v in ln.next("the layer sizes", n_layers + 1, integer=True)]
    if sizes[0] != n_in or sizes[-1] != n_out:
        raise ln.fail(
            f"layer sizes {sizes} do not start with n_inputs={n_in} and end with "
            f"n_outputs={n_out} as the header says"
        )
    if max(sizes) != max_size or min(sizes) < 1:
        raise ln.fail(f"layer sizes {sizes} disagree with max_layer_size={max_size}")
    ln.next("the symmetric flag", None)
    lo = np.array(ln.next("input minimums", n_in))
    hi = np.array(ln.next("input maximums", n_in))
    means = ln.next("means (inputs and output)", n_in + 1)
    ranges = ln.next("ranges (inputs and output)", n_in + 1)
    weights: list[NDArray[np.float64]] = []
    biases: list[NDArray[np.float64]] = []
    for k in range(n_layers):
        rows = [ln.next(f"row {i} of the weights of layer {k}", sizes[k]) for i in range(sizes[k + 1])]
        bias = [ln.next(f"bias {i} of layer {k}", 1)[0] for i in range(sizes[k + 1])]
        weights.append(np.array(rows))
        biases.append(np.array(bias))
    if ln.pos != len(ln.rows):
        raise ln.fail(
            f"unexpected data after the last layer at line {ln.rows[ln.pos][0]} (layer "
            f"sizes {sizes} declare fewer weights than the file holds)"
        )
    big = 1e300
    try:
        return Network(
            weights=tuple(weights),
            biases=tuple(biases),
            input_mean=np.array(means[:n_in]),
            input_range=np.array(ranges[:n_in]),
            input_min=None if np.all(np.abs(lo) >= big) else lo,
            input_max=None if np.all(np.abs(hi) >= big) else hi,
            # 0/1 is what save_nnet writes for "no output normalisation".
            output_mean=None if (means[n_in], ranges[n_in]) == (0.0, 1.0) else means[n_in],
            output_range=None if (means[n_in], ranges[n_in]) == (0.0, 1.0) else ranges[n_in],
        )
    except InvalidArgument as exc:
        raise ln.fail(str(exc)) from exc


# ====================================================================== ONNX


def load_onnx(
    path: str | os.PathLike[str],
    *,
    input_mean: Any = ACASXU_INPUT_MEAN,
    input_range: Any = ACASXU_INPUT_RANGE,
    input_min: Any = ACASXU_INPUT_MIN,
    input_max: Any = ACASXU_INPUT_MAX,
) -> Network:
    """Read a ReLU MLP from an ONNX file.

    Parameters
    ----------
    path : str or PathLike
    input_mean, input_range, input_min, input_max : array_like, shape (n_inputs,)
        The normalisation, which ONNX files do not carry. Defaults: the ACAS Xu
        constants. ``input_min``/``input_max`` may be ``None``.

    Returns
    -------
    Network
        Weights in float64 (exact copies of the float32 values in the file).

    Raises
    ------
    MissingNetworkFile
        The file does not exist.
    NetworkFileError
        Not a parsable ONNX model, missing initializers, non-finite weights,
        inconsistent shapes.
    UnsupportedNetworkGraph
        The graph is not a chain ``[Sub/Add const] [Flatten/Reshape/Identity]``
        then ``(MatMul + Add | Gemm)`` layers separated by ``Relu``, ending in a
        linear layer; the message names the node that breaks the pattern.

    Notes
    -----
    Old-style graphs (IR < 4, as the MATLAB-exported ACAS Xu files) also list every
    initializer as a graph input; those inputs are recognised as constants. A constant
    subtracted from the input (``input_AvgImg``) is folded into the first bias
    (``W (x - c) + b = W x + (b - W c)``), exact in real arithmetic; in the ACAS Xu
    files it is all zeros.
    """
    p = Path(path)
    if not p.is_file():
        raise MissingNetworkFile(f"load_onnx: no such file: {p}")
    import onnx
    from onnx import numpy_helper

    def fail(what: str) -> NetworkFileError:
        return NetworkFileError(f"load_onnx: {p}: {what}")

    def unsupported(what: str) -> UnsupportedNetworkGraph:
        return UnsupportedNetworkGraph(f"load_onnx: {p}: unsupported graph: {what}")

    try:
        model = onnx.load(str(p))
    except Exception as exc:  # onnx raises DecodeError and others for bad bytes
        raise fail(f"not a readable ONNX model ({type(exc).__name__}: {exc})") from exc
    graph = model.graph
    consts: dict[str, NDArray[np.float64]] = {}
    for init in graph.initializer:
        try:
            consts[init.name] = np.asarray(numpy_helper.to_array(init), dtype=np.float64)
        except Exception as exc:
            raise fail(f"initializer {init.name!r} cannot be read ({exc})") from exc
    for node in graph.node:
        if node.op_type == "Constant":
            for attr in node.attribute:
                if attr.name == "value":
                    consts[node.output[0]] = np.asarray(
                        numpy_helper.to_array(attr.t), dtype=np.float64
                    )
    real_inputs = [i.name for i in graph.input if i.name not in consts]
    if len(real_inputs) != 1:
        raise unsupported(f"expected exactly one non-constant graph input, got {real_inputs}")
    if len(graph.output) != 1:
        raise unsupported(f"expected one graph output, got {[o.name for o in graph.output]}")
    output_name = graph.output[0].name
    consumers: dict[str, list[Any]] = {}
    for node in graph.node:
        if node.op_type == "Constant":
            continue
        for name in node.input:
            if name and name not in consts:
                consumers.setdefault(name, []).append(node)

    weights: list[NDArray[np.float64]] = []
    biases: list[NDArray[np.float64]] = []
    relu_after: list[bool] = []
    offset: NDArray[np.float64] | None = None  # constant subtracted from the input
    pending_w: NDArray[np.float64] | None = None
    current = real_inputs[0]
    visited = 0

    def const_operand(node: Any) -> tuple[NDArray[np.float64], int]:
        others = [(i, n) for i, n in enumerate(node.input) if n != current]
        if len(others) != 1 or others[0][1] not in consts:
            raise unsupported(
                f"node {node.name or node.op_type!r} ({node.op_type}) must combine the "
                f"running tensor with one constant, got inputs {list(node.input)}"
            )
        return consts[others[0][1]], others[0][0]

    while current != output_name:
        nodes = consumers.get(current, [])
        if len(nodes) != 1:
            raise unsupported(
                f"tensor {current!r} must feed exactly one node, feeds {len(nodes)} "
                "(only a plain chain is supported)"
            )
        node = nodes[0]
        visited += 1
        op = node.op_type
        label = f"node {node.name or op!r} ({op})"
        if op in ("Flatten", "Reshape", "Identity", "Squeeze", "Unsqueeze"):
            pass  # (1,1,1,5) -> (1,5): batching is ours
        elif op in ("Sub", "Add") and not weights and pending_w is None:
            c, idx = const_operand(node)
            if op == "Sub" and idx == 0:
                raise unsupported(f"{label}: constant minus input is not an input offset")
            c = c.reshape(-1)
            off = c if op == "Sub" else -c
            offset = off if offset is None else offset + off
        elif op == "MatMul":
            if pending_w is not None:
                raise unsupported(f"{label}: two MatMul without a bias Add between them")
            w, idx = const_operand(node)
            if idx != 1 or w.ndim != 2:
                raise unsupported(f"{label}: expected x @ W with a 2-D constant W")
            pending_w = w.T
        elif op == "Add" and pending_w is not None:
            b, _ = const_operand(node)
            weights.append(pending_w)
            biases.append(b.reshape(-1))
            relu_after.append(False)
            pending_w = None
        elif op == "Gemm":
            if pending_w is not None:
                raise unsupported(f"{label}: Gemm directly after MatMul")
            attrs = {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}
            if node.input[0] != current or len(node.input) < 2 or node.input[1] not in consts:
                raise unsupported(f"{label}: expected Gemm(x, W_const, b_const)")
            if int(attrs.get("transA", 0)) != 0:
                raise unsupported(f"{label}: transA=1")
            w = consts[node.input[1]]
            w = w if int(attrs.get("transB", 0)) else w.T
            alpha = float(attrs.get("alpha", 1.0))
            beta = float(attrs.get("beta", 1.0))
            b = consts[node.input[2]].reshape(-1) if len(node.input) > 2 and node.input[2] else np.zeros(w.shape[0])
            weights.append(alpha * w)
            biases.append(beta * b)
            relu_after.append(False)
        elif op == "Relu":
            if pending_w is not None or not weights or relu_after[-1]:
                raise unsupported(f"{label}: Relu must follow a complete linear layer")
            relu_after[-1] = True
        else:
            raise unsupported(
                f"{label}: operator {op} is not part of the ReLU-MLP pattern "
                "(supported: Sub/Add input offset, Flatten/Reshape/Identity, "
                "MatMul+Add, Gemm, Relu)"
            )
        outs = [o for o in node.output if o]
        if len(outs) != 1:
            raise unsupported(f"{label}: expected one output, got {list(node.output)}")
        current = outs[0]
        if visited > len(graph.node):
            raise unsupported("the graph has a cycle")
    if pending_w is not None:
        raise unsupported("the last MatMul has no bias Add")
    if not weights:
        raise unsupported("no linear layer found")
    if relu_after[-1] or not all(relu_after[:-1]):
        raise unsupported(
            f"expected Relu after every hidden layer and none after the output layer, "
            f"got {relu_after}"
        )
    if offset is not None:
        if offset.shape[0] != weights[0].shape[1]:
            raise fail(
                f"input offset has {offset.shape[0]} entries but the first layer has "
                f"{weights[0].shape[1]} inputs"
            )
        if np.any(offset != 0.0):
            biases[0] = biases[0] - weights[0] @ offset
    try:
        return Network(
            weights=tuple(weights),
            biases=tuple(biases),
            input_mean=input_mean,
            input_range=input_range,
            input_min=input_min,
            input_max=input_max,
        )
    except InvalidArgument as exc:
        raise fail(str(exc)) from exc
