"""Per-call time of the fleet ACAS Xu advisories (run on demand, not a test).

    /work/venv/bin/python benchmarks/bench_acasxu.py [--networks DIR] [--repeats 200]

For 3, 7 and 15 aircraft on a circle small enough that every pair is inside the 60760
ft cut-off (the worst case: N(N-1) network queries per call), it times:

- ``loop``: the reference's way, one network call per ordered pair (numpy float32),
  the baseline;
- ``numpy``: :func:`fleet_advisories`, batched, numpy float32 (the default);
- ``torch``: the same with ``backend="torch"``;
- ``float64``: the same with ``precision="float64"``;
- ``numpy, unchecked``: numpy float32 with ``check_ranges=False``.

It prints the median per call (microseconds), timed round-robin over the variants, and
the ratio to the baseline and to torch (above 1 = faster than that).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable
from functools import partial

import numpy as np

from bbverify.aircraft.acasxu import (
    RANGE_CUTOFF_FT,
    NetworkSet,
    encounter_inputs,
    fleet_advisories,
    load_networks,
)


def circle_fleet(n: int, diameter: float, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    ang = -math.pi / 2 + 2 * math.pi * np.arange(n) / n
    pe = diameter / 2 * np.cos(ang)
    pn = diameter / 2 * np.sin(ang)
    psi = np.mod(np.arctan2(-pe, -pn), 2 * math.pi) + rng.normal(0, 0.2, n)  # roughly toward the centre
    vt = np.full(n, 807.0) + rng.normal(0, 5, n)
    return pn, pe, psi, vt


def loop_baseline(pn, pe, psi, vt, prev_pair, ns: NetworkSet) -> np.ndarray:
    n = len(pn)
    pair = np.zeros((n, n), dtype=np.int64)
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            raw = encounter_inputs(np.array([[pn[i], pe[i], psi[i], vt[i]]]), np.array([[pn[j], pe[j], psi[j], vt[j]]]))
            if raw[0, 0] > RANGE_CUTOFF_FT:
                continue
            net = ns.networks[prev_pair[i, j]]
            pair[i, j] = int(np.argmin(net.evaluate_float32(net.normalize(raw).astype(np.float32))[0]))
    return pair


def interleaved_medians_us(variants: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Median per-call time of each variant, timed round-robin so that machine noise
    (2 shared cores) falls on all variants alike."""
    for f in variants.values():
        for _ in range(3):
            f()
    samples: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(repeats):
        for k, f in variants.items():
            t0 = time.perf_counter()
            f()
            samples[k].append(time.perf_counter() - t0)
    return {k: 1e6 * statistics.median(v) for k, v in samples.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--networks", default=None, help="network folder (default: the shipped ones)")
    parser.add_argument("--repeats", type=int, default=200)
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    ns = load_networks(args.networks)
    rng = np.random.default_rng(0)
    print(f"networks: {ns.source}; torch threads: {torch.get_num_threads()}; median of {args.repeats} calls")
    print(f"{'N':>3} {'pairs':>6} {'variant':<18} {'median us':>10} {'x loop':>8} {'x torch':>8}")
    for n in (3, 7, 15):
        pn, pe, psi, vt = circle_fleet(n, 50000.0, rng)
        prev = rng.integers(0, 5, (n, n))
        ref = fleet_advisories(pn, pe, psi, vt, prev, ns)
        np.testing.assert_array_equal(loop_baseline(pn, pe, psi, vt, prev, ns), ref.pair_advisory)
        state = (pn, pe, psi, vt, prev, ns)
        variants: dict[str, Callable[[], object]] = {
            "loop (baseline)": partial(loop_baseline, *state),
            "numpy": partial(fleet_advisories, *state),
            "torch": partial(fleet_advisories, *state, backend="torch"),
            "float64": partial(fleet_advisories, *state, precision="float64"),
            "numpy, unchecked": partial(fleet_advisories, *state, check_ranges=False),
        }
        times = interleaved_medians_us(variants, args.repeats)
        for k, t in times.items():
            print(f"{n:>3} {n * (n - 1):>6} {k:<18} {t:>10.1f} {times['loop (baseline)'] / t:>7.1f}x {times['torch'] / t:>7.2f}x")


if __name__ == "__main__":
    main()
