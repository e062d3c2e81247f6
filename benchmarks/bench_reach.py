"""Benchmark: reach sets and the DM's reachability check on the paper's robot scene.

Run on demand (never part of the test suite)::

    python benchmarks/bench_reach.py [--repeats 41] [--batch 200]

Scene (Mehmood et al., section 3.1, "Handling Uncertainty"): 7 agents, double
integrator, dt = 0.3, 12 steps.

* Case A: position and velocity each uncertain in an L2 disc of radius 0.1, bounded
  by an outer 16-gon: 8 + 8 generators per agent, 112 in all, constant.
* Case B: a tiny initial box plus a per-step disturbance in [-0.02, 0.02] on each of
  the 28 components: 28 new generators a step, 364 after 12 steps.

Printed, in one run and interleaved (so that machine noise hits all alike), the
median time per call of:

* dense baseline: box bounds of all steps the straightforward way (28 x 28 matrix
  times the full generator matrix each step, then absolute row sums);
* block box bounds: ``BlockReachPlan.propagate`` + ``box_bounds`` (all steps);
* DM check: ``ReachabilityChecker.check`` (reach sets, pairwise separation of 21 pairs
  x 13 states with the exact 2-D test wherever the cheap bound is inconclusive,
  speed and acceleration bounds, terminal certificate);
* DM check + kernel: the check followed by the kernel's independent re-check;
* exact separation, all pairs: the exact 2-D zonotope distance for all 21 x 13
  pair-steps (what the check would cost if no cheap bound were ever conclusive).

A third run puts the agents on a circle of radius 3.338 instead of 4: a close call
(radius 3.337 is UNSAFE, with a replayed counterexample); the tiers used are printed.

and each median's ratio to the dense baseline measured in the same run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bbverify.kernel import check_proposal
from bbverify.reachability_checker import robot_scene


def dense_box_bounds(A, B, c0, G0, U, W_gens=None):
    """The baseline: full-state propagation, generators appended per step."""
    c, G = c0.copy(), G0.copy()
    out = [(c - np.abs(G).sum(axis=1), c + np.abs(G).sum(axis=1))]
    for k in range(U.shape[0]):
        c = A @ c + B @ U[k]
        G = A @ G
        if W_gens is not None:
            G = np.hstack([G, W_gens])
        r = np.abs(G).sum(axis=1)
        out.append((c - r, c + r))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=41, help="interleaved rounds (median over them)")
    parser.add_argument("--batch", type=int, default=200, help="calls per round and method")
    args = parser.parse_args()

    for case, radius in (("A", 4.0), ("B", 4.0), ("A", 3.338)):
        run_case(case, args.repeats, args.batch, radius)


def run_case(case: str, repeats: int, batch: int, radius: float) -> None:
    """Measure and print one uncertainty case (agents start on a circle of ``radius``)."""
    checker, x, proposal = robot_scene(case, radius=radius)
    spec = checker.spec
    U = proposal.commands
    K = U.shape[0]
    t0 = time.perf_counter()
    plan = spec.plan(K)
    plan_ms = (time.perf_counter() - t0) * 1e3
    A, B = spec.system.dense()
    N = spec.system.n_agents
    G0a = spec.initial.generators
    G0 = np.kron(np.eye(N), G0a)  # (28, 112) for case A, (28, 28) for case B
    c0 = x + np.tile(spec.initial.center, N)
    Wg = None if spec.disturbance is None else np.kron(np.eye(N), spec.disturbance.generators)
    result = checker.check(x, proposal)
    seq = plan.propagate(x, U)
    ia, ja = spec.pairs
    ks = np.repeat(np.arange(K + 1), ia.size)
    Ip, Jp = np.tile(ia, K + 1), np.tile(ja, K + 1)

    methods = {
        "dense baseline (box bounds)": lambda: dense_box_bounds(A, B, c0, G0, U, Wg),
        "block box bounds (all steps)": lambda: plan.propagate(x, U).box_bounds(),
        "DM check (whole)": lambda: checker.check(x, proposal),
        "DM check + kernel re-check": lambda: check_proposal(
            checker.check(x, proposal).certificate, checker.problem, x, U
        ),
        "exact separation, all 273 pair-steps": lambda: seq.exact_pair_distance(ks, Ip, Jp, (0, 1)),
    }
    samples = {name: [] for name in methods}
    for fn in methods.values():  # warm-up
        for _ in range(20):
            fn()
    for _ in range(repeats):
        for name, fn in methods.items():
            t = time.perf_counter_ns()
            for _ in range(batch):
                fn()
            samples[name].append((time.perf_counter_ns() - t) / batch / 1e3)
    base = float(np.median(samples["dense baseline (box bounds)"]))
    n_gens = G0.shape[1] + (0 if Wg is None else K * Wg.shape[1])
    print(f"\nCase {case}, circle radius {radius}: 7 agents, {K} steps, {n_gens} generators at step {K} "
          f"(verdict {result.verdict.name}, tiers used {np.bincount(result.certificate.separation_method.ravel(), minlength=3).tolist() if result.certificate else '-'}; "
          f"one-off plan build {plan_ms:.2f} ms)")
    print(f"  {'method':40s} {'median us':>10s} {'IQR us':>14s} {'x baseline':>11s}")
    for name, vals in samples.items():
        med = float(np.median(vals))
        q1, q3 = np.percentile(vals, [25, 75])
        print(f"  {name:40s} {med:10.1f} {q1:6.1f}-{q3:6.1f} {med / base:11.3f}")
    # The baseline and the block path compute the same boxes (up to the sound margin).
    lo, _ = seq.box_bounds()
    ref = dense_box_bounds(A, B, c0, G0, U, Wg)
    gap = max(float(np.max(np.abs(lo.reshape(K + 1, -1)[k] - ref[k][0]))) for k in range(K + 1))
    print(f"  max |block lo - dense lo| over all steps: {gap:.3g} (sound outward margin)")


if __name__ == "__main__":
    main()
