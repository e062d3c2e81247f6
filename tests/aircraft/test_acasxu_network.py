"""Network validation, .nnet round trip, ONNX loading and bad files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify.aircraft.acasxu import (
    ACASXU_INPUT_MAX,
    ACASXU_INPUT_MEAN,
    ACASXU_INPUT_MIN,
    ACASXU_INPUT_RANGE,
    MissingNetworkFile,
    Network,
    NetworkFileError,
    UnsupportedNetworkGraph,
    load_nnet,
    load_onnx,
    save_nnet,
)
from bbverify.errors import InvalidArgument


def random_network(rng: np.random.Generator, sizes=(5, 7, 6, 5), *, out_norm=True) -> Network:
    ws = tuple(rng.normal(size=(sizes[k + 1], sizes[k])) for k in range(len(sizes) - 1))
    bs = tuple(rng.normal(size=sizes[k + 1]) for k in range(len(sizes) - 1))
    return Network(
        ws, bs, ACASXU_INPUT_MEAN, ACASXU_INPUT_RANGE, ACASXU_INPUT_MIN, ACASXU_INPUT_MAX,
        output_mean=0.25 if out_norm else None, output_range=3.5 if out_norm else None,
    )


def reference_forward(net: Network, x: np.ndarray) -> np.ndarray:
    """Row-by-row forward pass with plain Python loops (independent of Network.evaluate)."""
    out = []
    for row in x:
        h = [float(v) for v in row]
        for k, (w, b) in enumerate(zip(net.weights, net.biases)):
            h = [sum(w[i, j] * h[j] for j in range(len(h))) + b[i] for i in range(w.shape[0])]
            if k < len(net.weights) - 1:
                h = [max(v, 0.0) for v in h]
        out.append(h)
    return np.array(out)


# ------------------------------------------------------------------ Network


def test_network_is_frozen_and_copies() -> None:
    rng = np.random.default_rng(0)
    w = rng.normal(size=(5, 5))
    net = Network((w,), (np.zeros(5),), ACASXU_INPUT_MEAN, ACASXU_INPUT_RANGE)
    w[0, 0] = 123.0
    assert net.weights[0][0, 0] != 123.0
    with pytest.raises(ValueError):
        net.weights[0][0, 0] = 1.0
    with pytest.raises(AttributeError):
        net.input_mean = np.zeros(5)  # type: ignore[misc]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"weights": (np.ones((4, 5)), np.ones((5, 3))), "biases": (np.ones(4), np.ones(5))}, "must chain"),
        ({"weights": (np.ones((5, 5)),), "biases": (np.ones(4),)}, r"biases\[0\] must have shape \(5,\)"),
        ({"weights": (np.full((5, 5), np.nan),), "biases": (np.ones(5),)}, r"weights\[0\] must be finite"),
        ({"weights": (np.ones((5, 5)),), "biases": (np.array([1, 2, np.inf, 4, 5.0]),)}, r"biases\[0\] must be finite"),
        ({"weights": (), "biases": ()}, "at least one layer"),
        ({"weights": (np.ones((5, 5)),), "biases": (np.ones(5),), "input_range": np.zeros(5)}, "input_range must be positive"),
        ({"weights": (np.ones((5, 5)),), "biases": (np.ones(5),), "input_mean": np.ones(4)}, r"input_mean must have shape \(5,\)"),
        ({"weights": (np.ones((5, 5)),), "biases": (np.ones(5),), "input_min": np.ones(5), "input_max": np.zeros(5)}, "exceeds input_max"),
        ({"weights": (np.ones((5, 5)),), "biases": (np.ones(5),), "output_range": -1.0}, "output_range must be positive"),
        ({"weights": (np.ones((5, 5)),), "biases": (np.ones(5),), "output_mean": math.nan}, "output_mean must be a finite"),
    ],
)
def test_network_rejects_bad_parameters(kwargs: dict, match: str) -> None:
    base = {"input_mean": ACASXU_INPUT_MEAN, "input_range": ACASXU_INPUT_RANGE}
    with pytest.raises(InvalidArgument, match=match):
        Network(**{**base, **kwargs})


def test_normalize_is_the_acasxu_formula() -> None:
    net = random_network(np.random.default_rng(1))
    raw = np.array([[19791.091, 0.0, 0.0, 650.0, 600.0], [60760.0, math.pi, -math.pi, 1200.0, 0.0]])
    scaled = net.normalize(raw)
    np.testing.assert_array_equal(scaled[0], np.zeros(5))
    expected = (raw[1] - np.array([19791.091, 0.0, 0.0, 650.0, 600.0])) / np.array(
        [60261.0, 6.28318530718, 6.28318530718, 1100.0, 1200.0]
    )
    np.testing.assert_array_equal(scaled[1], expected)


@settings(max_examples=25)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(1, 12))
def test_batched_forward_equals_row_by_row(seed: int, m: int) -> None:
    rng = np.random.default_rng(seed)
    net = random_network(rng)
    x = rng.normal(size=(m, 5))
    batched = net.evaluate(x)
    np.testing.assert_allclose(batched, reference_forward(net, x), rtol=1e-12, atol=1e-12)
    # BLAS may order a batched product's sums differently from a single row's.
    for i in range(m):
        np.testing.assert_allclose(net.evaluate(x[i : i + 1])[0], batched[i], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(net.evaluate_float32(x), batched, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(net.evaluate_torch(x), batched, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("method", ["evaluate", "evaluate_float32", "evaluate_torch", "normalize"])
@pytest.mark.parametrize(
    ("x", "match"),
    [(np.zeros((3, 4)), r"shape \(M, 5\)"), (np.zeros(5), r"shape \(M, 5\)"), (np.full((2, 5), np.nan), "finite")],
)
def test_evaluate_rejects_bad_batches(method: str, x: np.ndarray, match: str) -> None:
    net = random_network(np.random.default_rng(2))
    with pytest.raises(InvalidArgument, match=match):
        getattr(net, method)(x)


# ------------------------------------------------------------------- .nnet


@settings(max_examples=20)
@given(
    seed=st.integers(0, 2**32 - 1),
    hidden=st.lists(st.integers(1, 9), min_size=0, max_size=3),
    out_norm=st.booleans(),
)
def test_nnet_round_trip_is_bitwise(tmp_path_factory: pytest.TempPathFactory, seed: int, hidden: list[int], out_norm: bool) -> None:
    rng = np.random.default_rng(seed)
    sizes = (5, *hidden, 5)
    net = random_network(rng, sizes, out_norm=out_norm)
    path = tmp_path_factory.mktemp("nnet") / "net.nnet"
    save_nnet(net, path, comment="a test\nsecond line")
    back = load_nnet(path)
    assert back.same_as(net)
    assert back.layer_sizes == sizes
    # A second save gives the same bytes.
    path2 = path.with_name("again.nnet")
    save_nnet(back, path2, comment="a test\nsecond line")
    assert path.read_bytes() == path2.read_bytes()


def test_nnet_without_bounds_round_trips(tmp_path: Path) -> None:
    net = Network((np.eye(5),), (np.zeros(5),), ACASXU_INPUT_MEAN, ACASXU_INPUT_RANGE)
    save_nnet(net, tmp_path / "n.nnet")
    back = load_nnet(tmp_path / "n.nnet")
    assert back.input_min is None
    assert back.input_max is None
    assert back.output_mean is None
    assert back.same_as(net)


@pytest.fixture
def good_nnet(tmp_path: Path) -> Path:
    path = tmp_path / "good.nnet"
    save_nnet(random_network(np.random.default_rng(3)), path)
    return path


def _rewrite(path: Path, edit) -> Path:
    lines = path.read_text().splitlines()
    bad = path.with_name("bad.nnet")
    bad.write_text("\n".join(edit(lines)) + "\n")
    return bad


def _first_data_line(lines: list[str]) -> int:
    return next(i for i, s in enumerate(lines) if not s.startswith("//"))


def test_missing_nnet_file(tmp_path: Path) -> None:
    with pytest.raises(MissingNetworkFile, match="no such file"):
        load_nnet(tmp_path / "absent.nnet")
    assert issubclass(MissingNetworkFile, InvalidArgument)


@pytest.mark.parametrize("keep", [0.2, 0.6, 0.95])
def test_truncated_nnet(good_nnet: Path, keep: float) -> None:
    bad = _rewrite(good_nnet, lambda ls: ls[: int(len(ls) * keep)])
    with pytest.raises(NetworkFileError, match=r"truncated|ends early"):
        load_nnet(bad)


def test_truncated_mid_line(good_nnet: Path) -> None:
    text = good_nnet.read_text()
    bad = good_nnet.with_name("cut.nnet")
    bad.write_text(text[: int(len(text) * 0.7)])
    with pytest.raises(NetworkFileError):
        load_nnet(bad)


def test_wrong_layer_sizes_in_header(good_nnet: Path) -> None:
    def edit(ls: list[str]) -> list[str]:
        i = _first_data_line(ls) + 1
        ls[i] = "5,8,6,5,"  # the weights are for 5,7,6,5
        ls[i - 1] = "3,5,5,8,"
        return ls

    with pytest.raises(NetworkFileError, match=r"expected 5 values for row 7 of the weights of layer 0, got 1"):
        load_nnet(_rewrite(good_nnet, edit))


def test_layer_sizes_disagree_with_header(good_nnet: Path) -> None:
    def edit(ls: list[str]) -> list[str]:
        i = _first_data_line(ls) + 1
        ls[i] = "6,7,6,5,"
        return ls

    with pytest.raises(NetworkFileError, match="do not start with n_inputs=5"):
        load_nnet(_rewrite(good_nnet, edit))


def test_extra_data_after_last_layer(good_nnet: Path) -> None:
    with pytest.raises(NetworkFileError, match="unexpected data after the last layer"):
        load_nnet(_rewrite(good_nnet, lambda ls: [*ls, "1.0,"]))


@pytest.mark.parametrize("token", ["nan", "inf", "-inf", "abc"])
def test_non_finite_or_garbage_weight(good_nnet: Path, token: str) -> None:
    def edit(ls: list[str]) -> list[str]:
        i = _first_data_line(ls) + 9  # a weight row of the second layer
        fields = ls[i].split(",")
        fields[1] = token
        ls[i] = ",".join(fields)
        return ls

    with pytest.raises(NetworkFileError, match=r"finite|as numbers"):
        load_nnet(_rewrite(good_nnet, edit))


def test_binary_garbage_is_a_clear_error(tmp_path: Path) -> None:
    p = tmp_path / "x.nnet"
    p.write_bytes(bytes(range(256)))
    with pytest.raises(NetworkFileError):
        load_nnet(p)


def test_save_nnet_rejects_non_network(tmp_path: Path) -> None:
    with pytest.raises(InvalidArgument, match="must be a Network"):
        save_nnet("not a network", tmp_path / "x.nnet")  # type: ignore[arg-type]


# -------------------------------------------------------------------- ONNX


def _onnx_mlp(path: Path, net: Network, *, old_style: bool, gemm: bool = False, extra_op: str | None = None,
              avg: np.ndarray | None = None) -> Path:
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    nodes, inits = [], []
    cur = "input"
    if avg is not None:
        inits.append(numpy_helper.from_array(avg.astype(np.float32).reshape(1, 1, 1, 5), "avg"))
        nodes.append(helper.make_node("Sub", [cur, "avg"], ["sub"]))
        cur = "sub"
    nodes.append(helper.make_node("Flatten", [cur], ["flat"], axis=1))
    cur = "flat"
    last = len(net.weights) - 1
    for k, (w, b) in enumerate(zip(net.weights, net.biases)):
        if gemm:
            inits += [numpy_helper.from_array(w.astype(np.float32), f"W{k}"), numpy_helper.from_array(b.astype(np.float32), f"B{k}")]
            nodes.append(helper.make_node("Gemm", [cur, f"W{k}", f"B{k}"], [f"g{k}"], transB=1))
            cur = f"g{k}"
        else:
            inits += [numpy_helper.from_array(w.T.astype(np.float32), f"W{k}"), numpy_helper.from_array(b.astype(np.float32), f"B{k}")]
            nodes.append(helper.make_node("MatMul", [cur, f"W{k}"], [f"m{k}"]))
            nodes.append(helper.make_node("Add", [f"m{k}", f"B{k}"], [f"a{k}"]))
            cur = f"a{k}"
        if k < last:
            op = extra_op if (extra_op and k == 0) else "Relu"
            nodes.append(helper.make_node(op, [cur], [f"r{k}"]))
            cur = f"r{k}"
    inputs = [helper.make_tensor_value_info("input", TensorProto.FLOAT, [1, 1, 1, 5])]
    if old_style:
        inputs += [helper.make_tensor_value_info(t.name, TensorProto.FLOAT, list(t.dims)) for t in inits]
    outputs = [helper.make_tensor_value_info(cur, TensorProto.FLOAT, [1, 5])]
    graph = helper.make_graph(nodes, "mlp", inputs, outputs, initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 8 if old_style else 13)])
    model.ir_version = 3 if old_style else 8
    onnx.save(model, str(path))
    return path


def _float32_net(net: Network) -> Network:
    return Network(
        tuple(w.astype(np.float32).astype(np.float64) for w in net.weights),
        tuple(b.astype(np.float32).astype(np.float64) for b in net.biases),
        net.input_mean, net.input_range, net.input_min, net.input_max,
    )


@pytest.mark.parametrize(("old_style", "gemm"), [(True, False), (False, False), (False, True)])
def test_onnx_mlp_patterns_load_exactly(tmp_path: Path, old_style: bool, gemm: bool) -> None:
    net = _float32_net(random_network(np.random.default_rng(4), (5, 9, 8, 5), out_norm=False))
    path = _onnx_mlp(tmp_path / "m.onnx", net, old_style=old_style, gemm=gemm)
    back = load_onnx(path)
    assert back.same_as(net)


def test_onnx_input_offset_is_folded(tmp_path: Path) -> None:
    net = _float32_net(random_network(np.random.default_rng(5), (5, 6, 5), out_norm=False))
    avg = np.array([0.5, -0.25, 0.125, 1.0, -2.0])
    back = load_onnx(_onnx_mlp(tmp_path / "m.onnx", net, old_style=True, avg=avg))
    x = np.random.default_rng(6).normal(size=(10, 5))
    np.testing.assert_allclose(back.evaluate(x), net.evaluate(x - avg.astype(np.float32)), rtol=1e-12, atol=1e-12)


def test_onnx_unsupported_operator(tmp_path: Path) -> None:
    net = random_network(np.random.default_rng(7), (5, 6, 6, 5))
    path = _onnx_mlp(tmp_path / "m.onnx", net, old_style=True, extra_op="Sigmoid")
    with pytest.raises(UnsupportedNetworkGraph, match="operator Sigmoid is not part of the ReLU-MLP pattern"):
        load_onnx(path)
    assert issubclass(UnsupportedNetworkGraph, InvalidArgument)


def test_onnx_nan_weights(tmp_path: Path) -> None:
    net = random_network(np.random.default_rng(8), (5, 6, 5))
    ws = list(net.weights)
    ws[1] = ws[1].copy()
    ws[1][0, 0] = np.nan
    # Bypass Network validation to write a NaN into the file.
    fake = type("F", (), {"weights": tuple(ws), "biases": net.biases})
    with pytest.raises(NetworkFileError, match=r"weights\[1\] must be finite"):
        load_onnx(_onnx_mlp(tmp_path / "m.onnx", fake, old_style=False))  # type: ignore[arg-type]


def test_onnx_garbage_and_missing(tmp_path: Path) -> None:
    p = tmp_path / "bad.onnx"
    p.write_bytes(b"\x08\x03garbage" * 50)
    with pytest.raises(NetworkFileError, match="not a readable ONNX model"):
        load_onnx(p)
    with pytest.raises(MissingNetworkFile):
        load_onnx(tmp_path / "absent.onnx")


def test_onnx_truncated(tmp_path: Path) -> None:
    net = random_network(np.random.default_rng(9), (5, 20, 20, 5))
    p = _onnx_mlp(tmp_path / "m.onnx", net, old_style=True)
    data = p.read_bytes()
    cut = tmp_path / "cut.onnx"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(NetworkFileError, match="not a readable ONNX model"):
        load_onnx(cut)


def test_onnx_layer_sizes_that_do_not_chain(tmp_path: Path) -> None:
    rng = np.random.default_rng(10)
    fake = type("F", (), {
        "weights": (rng.normal(size=(6, 5)), rng.normal(size=(5, 7))),  # 6 outputs, then 7 inputs
        "biases": (rng.normal(size=6), rng.normal(size=5)),
    })
    with pytest.raises(NetworkFileError, match="layer sizes must chain"):
        load_onnx(_onnx_mlp(tmp_path / "m.onnx", fake, old_style=True))  # type: ignore[arg-type]
