"""Benchmark: the DM's reachability check at scale, and on the paper's robot scene.

Run on demand (the test suite runs only ``--quick``, with no timing assertion)::

    python benchmarks/bench_reach.py [--rounds 15] [--quick] [--paper] [--blas-threads 1]

Scaling table (issue 16, "Reach at scale"): :func:`bbverify.reachability_checker.grid_scene`
with 7, 14, 28 and 56 agents and 12 and 48 steps, three scenes each: SAFE (a uniformly
expanding grid), UNSAFE (one pair closing: a replayed counterexample at step 7) and
UNKNOWN (one pair separating too slowly for a divergence certificate). Per size, in
interleaved rounds: the check's median and p95 (box pruning, the default), the same
check without pruning (every pair and step through the tiers: the reference), and the
kernel's re-check of the SAFE certificate (``check_proposal``, canonicalisation
included). Times are the calling thread's CPU time (``time.thread_time``, so that
time spent descheduled on a loaded machine does not count), each sample the mean of a
batch of calls, with the wall-clock median alongside. Cost per agent-step (``N (K + 1)``) and per agent-pair-step
(``N (N - 1) / 2 (K + 1)``), and the ratio of the largest to the smallest per
agent-step cost over the sizes, overall and per horizon K (the fleet-size scaling at
that K, with its own affine fit: fixed ms + us per agent-step, and the per-call floor:
the same scene with 2 agents, measured in the same rounds, and the cost per agent-step
above it). BLAS is pinned to ``--blas-threads`` (default 1,
threadpoolctl if installed; 0 leaves the library default) so that the small matrix
products do not spin threads on a shared machine.

``--paper`` adds the original measurements on the paper's scene, below.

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
import functools
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from bbverify.kernel import check_proposal
from bbverify.reachability_checker import grid_scene, robot_scene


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


SIZES = [(7, 12), (14, 12), (28, 12), (56, 12), (7, 48), (14, 48), (28, 48), (56, 48)]
QUICK_SIZES = [(7, 12), (14, 12), (7, 48)]
#: The scene measured for the per-call floor (the smallest fleet the scenes take).
FLOOR_AGENTS = 2


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=15, help="interleaved rounds of the scaling table")
    parser.add_argument("--quick", action="store_true", help="smoke run: 3 sizes, 2 rounds, no paper scene")
    parser.add_argument("--paper", action="store_true", help="also the paper-scene measurements")
    parser.add_argument("--repeats", type=int, default=41, help="paper scene: interleaved rounds")
    parser.add_argument("--batch", type=int, default=200, help="paper scene: calls per round and method")
    parser.add_argument("--blas-threads", type=int, default=1, help="BLAS threads (0: library default)")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.repeats < 1 or args.batch < 1 or args.blas_threads < 0:
        parser.error("--rounds, --repeats and --batch must be >= 1, --blas-threads >= 0")
    limiter = _blas_limit(args.blas_threads)
    try:
        scaling_table(QUICK_SIZES if args.quick else SIZES, 2 if args.quick else args.rounds)
        if args.paper and not args.quick:
            for case, radius in (("A", 4.0), ("B", 4.0), ("A", 3.338)):
                run_case(case, args.repeats, args.batch, radius)
    finally:
        if limiter is not None:
            limiter.unregister()


def _blas_limit(threads: int) -> Any:
    """Pin BLAS to ``threads`` (threadpoolctl), or None when 0 or not installed."""
    if threads == 0:
        return None
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        print("(threadpoolctl not installed: BLAS threads left at the library default)")
        return None
    return threadpool_limits(limits=threads, user_api="blas")


def _load() -> str:
    try:
        return f"{os.getloadavg()[0]:.2f}"
    except OSError:
        return "n/a"


def scaling_table(sizes: list[tuple[int, int]], rounds: int) -> None:
    """Measure and print the reach-at-scale table (see the module docstring)."""
    kinds = ("safe", "unsafe", "unknown")
    jobs: dict[tuple[int, int, str, str], Callable[[], object]] = {}
    verdicts: dict[tuple[int, int, str], str] = {}
    for N, K in sizes:
        for kind in kinds:
            checker, x, proposal = grid_scene(N, K, kind)
            full = grid_scene(N, K, kind)[0]
            full.prune = False
            result = checker.check(x, proposal)
            reference = full.check(x, proposal)
            if (result.verdict, result.reason) != (reference.verdict, reference.reason) and not (
                result.is_safe and reference.is_safe
            ):
                raise SystemExit(f"pruned and unpruned checks disagree at {N} x {K} {kind}")
            verdicts[N, K, kind] = result.verdict.name
            jobs[N, K, kind, "check"] = functools.partial(checker.check, x, proposal)
            jobs[N, K, kind, "unpruned"] = functools.partial(full.check, x, proposal)
            if result.certificate is not None:
                jobs[N, K, kind, "kernel"] = functools.partial(
                    check_proposal, result.certificate, checker.problem, x, proposal.commands
                )
    for K in sorted({k for _, k in sizes}):  # the per-call floor: two agents, the same scenes
        for kind in kinds:
            checker, x, proposal = grid_scene(FLOOR_AGENTS, K, kind)
            jobs[FLOOR_AGENTS, K, kind, "check"] = functools.partial(checker.check, x, proposal)
    batch: dict[tuple[int, int, str, str], int] = {}
    for key, fn in jobs.items():  # warm-up (plans, caches), and calls per sample (~4 ms of CPU)
        fn()
        t = time.thread_time_ns()
        fn()
        batch[key] = int(min(max(4e6 / max(time.thread_time_ns() - t, 1), 1), 200))
    load_before = _load()
    samples: dict[tuple[int, int, str, str], list[float]] = {key: [] for key in jobs}
    walls: dict[tuple[int, int, str, str], list[float]] = {key: [] for key in jobs}
    for _ in range(rounds):
        for key, fn in jobs.items():
            n = batch[key]
            w, t = time.perf_counter_ns(), time.thread_time_ns()
            for _ in range(n):
                fn()
            samples[key].append((time.thread_time_ns() - t) / 1e6 / n)
            walls[key].append((time.perf_counter_ns() - w) / 1e6 / n)
    load_after = _load()
    med = {key: float(np.median(v)) for key, v in samples.items()}
    p95 = {key: float(np.percentile(v, 95)) for key, v in samples.items()}
    wall = {key: float(np.median(v)) for key, v in walls.items()}
    print(f"\nReach at scale: grid_scene, {rounds} interleaved rounds; CPU time of the calling thread "
          f"per call in ms (median, p95 over the rounds; each sample averages a batch of calls), wall-clock "
          f"median alongside (load {load_before} before, {load_after} after)")
    head = (f"  {'agents x steps':>14s} {'scene':>8s} {'verdict':>8s} {'check med':>9s} {'p95':>7s} {'wall':>7s} "
            f"{'unpruned':>9s} {'speed-up':>8s} {'kernel':>7s} {'kern/chk':>8s} "
            f"{'us/agent-step':>13s} {'ns/pair-step':>12s}")
    print(head)
    per_unit: dict[str, list[float]] = {kind: [] for kind in kinds}
    for N, K in sizes:
        agent_steps = N * (K + 1)
        pair_steps = N * (N - 1) // 2 * (K + 1)
        for kind in kinds:
            c = med[N, K, kind, "check"]
            u = med[N, K, kind, "unpruned"]
            k = med.get((N, K, kind, "kernel"))
            per_unit[kind].append(c / agent_steps * 1e3)
            kern = f"{k:7.2f}" if k is not None else f"{'-':>7s}"
            ratio = f"{k / c:8.2f}" if k is not None else f"{'-':>8s}"
            print(f"  {f'{N} x {K}':>14s} {kind:>8s} {verdicts[N, K, kind]:>8s} {c:9.2f} "
                  f"{p95[N, K, kind, 'check']:7.2f} {wall[N, K, kind, 'check']:7.2f} {u:9.2f} {u / c:8.1f} {kern} {ratio} "
                  f"{c / agent_steps * 1e3:13.2f} {c / pair_steps * 1e6:12.1f}")
    for kind in kinds:
        vals = per_unit[kind]
        big, small = vals[int(np.argmax([n * (k + 1) for n, k in sizes]))], vals[0]
        print(f"  {kind}: cost per agent-step, largest / smallest size {big / small:.2f} "
              f"(max / min over the sizes {max(vals) / min(vals):.2f}, {min(vals):.2f} to {max(vals):.2f} us)")
    kernel_units = [med[N, K, "safe", "kernel"] / (N * (K + 1)) for N, K in sizes if (N, K, "safe", "kernel") in med]
    if kernel_units:
        print(f"  kernel re-check (safe): cost per agent-step, max / min over the sizes "
              f"{max(kernel_units) / min(kernel_units):.2f}")
    print(f"  per horizon K, over the fleet sizes: us per agent-step (max / min), the affine fit, the "
          f"per-call floor ({FLOOR_AGENTS} agents, same scene) and the cost above it per agent-step")
    spreads: dict[str, dict[str, float]] = {"per agent-step": {}, "above the floor": {}}
    for K in sorted({k for _, k in sizes}):
        at_k = [n for n, k in sizes if k == K]
        if len(at_k) < 2:
            continue
        u_k = np.array([n * (K + 1) for n in at_k], dtype=np.float64)
        for kind in kinds:
            t_k = np.array([med[n, K, kind, "check"] for n in at_k])
            vals = t_k / u_k * 1e3
            slope, fixed = np.polyfit(u_k, t_k, 1)
            floor = med[FLOOR_AGENTS, K, kind, "check"]
            above = (t_k - floor) / (u_k - FLOOR_AGENTS * (K + 1)) * 1e3
            print(f"  K = {K:2d} {kind:>8s}  N = {', '.join(str(n) for n in at_k)}: "
                  f"{' '.join(f'{v:.2f}' for v in vals)} us (max / min {vals.max() / vals.min():.2f}); "
                  f"fit {fixed:.2f} ms + {slope * 1e3:.2f} us/agent-step; floor {floor:.2f} ms, above it "
                  f"{' '.join(f'{v:.2f}' for v in above)} us (max / min {above.max() / above.min():.2f})")
            spreads["per agent-step"][f"{kind} K = {K}"] = float(vals.max() / vals.min())
            spreads["above the floor"][f"{kind} K = {K}"] = float(above.max() / above.min())
    for label, by in spreads.items():
        if by:
            worst = max(by, key=by.__getitem__)
            print(f"  widest spread per horizon, {label}: {worst} {by[worst]:.2f}x; within 2x: "
                  f"{all(v <= 2.0 for v in by.values())}")
    print("  per size, median against median in the same run: unsafe / safe, unknown / safe, kernel / check (safe)")
    for N, K in sizes:
        safe = med[N, K, "safe", "check"]
        kern = med.get((N, K, "safe", "kernel"))
        kc = f"{kern / safe:.2f}" if kern is not None else "-"
        print(f"  {f'{N} x {K}':>14s}  unsafe/safe {med[N, K, 'unsafe', 'check'] / safe:5.2f}  "
              f"unknown/safe {med[N, K, 'unknown', 'check'] / safe:5.2f}  kernel/check {kc:>5s}")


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
