"""Compress the score table into five ACAS Xu-shaped networks with torch, reproducibly.

One network per previous advisory, ``5 -> 50 x 6 -> 5`` ReLU (the ACAS Xu shape), on
inputs scaled with the standard ACAS Xu normalisation. The regression target is a
per-row, strictly increasing transform of the table's scores,

    target(s, a) = asinh((Q(s, a) - mean_b Q(s, b)) / eps) / sigma,

which keeps the order of the five scores of every state (hence the advisory) while
spreading the small cost differences far from the intruder (1e-4 .. 1e-3) and the large
ones near it (up to ~10) over a similar scale; ``sigma`` is the target's standard
deviation, stored as the ``.nnet`` output range. So the network outputs are *scores of
the same ordering* as the table, not the table's expected costs. The loss adds a
cross-entropy term on the table's advisory (``ce_weight``), and the training set holds
every grid state plus ``extra_samples`` off-grid points with interpolated table scores
(half uniform, half on near-miss courses): on 20000 encounter-like queries this raised
the agreement of the previous-advisory-COC network with the table from 86.0 % (grid
only) to 93.5 %.

Reproducibility: fixed seeds (``torch.manual_seed`` per network, a seeded shuffling
generator), ``torch.use_deterministic_algorithms(True)`` and one thread per network. The
five trainings are independent, so running them in two worker processes gives the same
bytes as running them one after the other on the same torch build and CPU.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify.aircraft.acasxu.mdp import ScoreTable
from bbverify.aircraft.acasxu.network import (
    ACASXU_INPUT_MAX,
    ACASXU_INPUT_MEAN,
    ACASXU_INPUT_MIN,
    ACASXU_INPUT_RANGE,
    Network,
)
from bbverify.errors import InvalidArgument

__all__ = [
    "TrainConfig",
    "TrainResult",
    "default_workers",
    "score_targets",
    "train_networks",
    "training_set",
]


@dataclass(frozen=True)
class TrainConfig:
    """Training settings (immutable).

    Parameters
    ----------
    hidden : tuple of int
        Hidden layer widths; default six layers of 50 (ACAS Xu).
    epochs : int
        Passes over the training set.
    batch_size : int
    learning_rate : float
        Adam's initial rate; it decays by cosine annealing to 1 % over the epochs.
    eps : float
        Scale of the asinh target transform (cost units).
    seed : int
        Base seed; network k uses ``seed + k`` (weights), ``seed + 1000 + k``
        (shuffling) and ``seed + 2000 + k`` (extra samples).
    max_range : float
        Grid states farther than this (ft) are left out of training.
    ce_weight, ce_sharpness : float
        Weight of a cross-entropy term on ``softmax(-ce_sharpness * output)`` against
        the table's advisory, added to the mean squared error; it makes the network
        rank the table's best advisory first where scores are close.
    extra_samples : int
        Off-grid training points per network with interpolated table targets (see
        :func:`training_set`).
    """

    hidden: tuple[int, ...] = (50, 50, 50, 50, 50, 50)
    epochs: int = 30
    batch_size: int = 512
    learning_rate: float = 2e-3
    eps: float = 1e-4
    seed: int = 20260
    max_range: float = 62000.0
    ce_weight: float = 1.0
    ce_sharpness: float = 4.0
    extra_samples: int = 300_000

    def __post_init__(self) -> None:
        if not self.hidden or any((not isinstance(h, int)) or h < 1 for h in self.hidden):
            raise InvalidArgument(f"TrainConfig: hidden must be positive ints, got {self.hidden}")
        if not isinstance(self.extra_samples, int) or self.extra_samples < 0:
            raise InvalidArgument(f"TrainConfig: extra_samples must be an int >= 0, got {self.extra_samples!r}")
        for name in ("epochs", "batch_size"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise InvalidArgument(f"TrainConfig: {name} must be a positive int, got {v!r}")
        if not (math.isfinite(self.ce_weight) and self.ce_weight >= 0):
            raise InvalidArgument(f"TrainConfig: ce_weight must be >= 0, got {self.ce_weight!r}")
        for name in ("learning_rate", "eps", "max_range", "ce_sharpness"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidArgument(f"TrainConfig: {name} must be positive, got {v!r}")


@dataclass(frozen=True)
class TrainResult:
    """One trained network and its training record."""

    network: Network
    final_loss: float
    train_agreement: float  # fraction of training rows (grid and extra) whose arg-min matches the table


def score_targets(q: NDArray[Any], eps: float) -> NDArray[np.float64]:
    """The order-preserving target transform ``asinh((q - row mean) / eps)``.

    Parameters
    ----------
    q : ndarray, shape (M, 5)
    eps : float

    Returns
    -------
    ndarray, shape (M, 5)
        Row ``i`` is a strictly increasing function of ``q[i]`` in real arithmetic (same
        order, same arg-min); in floats, scores closer than the rounding of the row mean
        may tie.
    """
    q64 = np.asarray(q, dtype=np.float64)
    return np.asarray(np.arcsinh((q64 - q64.mean(axis=1, keepdims=True)) / eps), dtype=np.float64)


def training_set(
    table: ScoreTable, prev: int, max_range: float, extra_samples: int = 0, seed: int = 0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Raw inputs (n, 5) and table scores (n, 5) for network ``prev``.

    Every grid state with rho <= max_range, plus ``extra_samples`` off-grid points
    with interpolated table scores: half uniform over the table's box, half on
    courses to a near miss (:func:`bbverify.aircraft.acasxu.report.encounter_queries`),
    drawn with ``numpy.random.default_rng(seed)``.
    """
    xs, qs = [], []
    if extra_samples > 0:
        from bbverify.aircraft.acasxu.report import encounter_queries, random_queries

        c = table.config
        speeds = (min(c.own_speeds + c.intruder_speeds), max(c.own_speeds + c.intruder_speeds))
        rng = np.random.default_rng(seed)
        half = extra_samples // 2
        for raw, _ in (random_queries(half, rng, speeds), encounter_queries(extra_samples - half, rng, speeds)):
            raw = raw[raw[:, 0] <= max_range]
            xs.append(raw)
            qs.append(table.scores(raw, np.full(raw.shape[0], prev, dtype=np.int64)))
    for io in range(len(table.config.own_speeds)):
        for ii in range(len(table.config.intruder_speeds)):
            x = table.grid_inputs(io, ii)
            keep = x[:, 0] <= max_range
            xs.append(x[keep])
            qs.append(np.asarray(table.q[io, ii, prev], dtype=np.float64)[keep])
    return np.concatenate(xs), np.concatenate(qs)


def _train_one(args: tuple[NDArray[np.float64], NDArray[np.float64], TrainConfig, int]) -> TrainResult:
    raw, q, cfg, k = args
    import torch

    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    torch.manual_seed(cfg.seed + k)
    gen = torch.Generator().manual_seed(cfg.seed + 1000 + k)

    scaled = ((raw - ACASXU_INPUT_MEAN) / ACASXU_INPUT_RANGE).astype(np.float32)
    t64 = score_targets(q, cfg.eps)
    sigma = float(t64.std())
    target = (t64 / sigma).astype(np.float32)
    x = torch.from_numpy(scaled)
    y = torch.from_numpy(target)
    sizes = (5, *cfg.hidden, 5)
    layers: list[torch.nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(torch.nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(torch.nn.ReLU())
    model = torch.nn.Sequential(*layers)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate)
    n = x.shape[0]
    steps_per_epoch = math.ceil(n / cfg.batch_size)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(
        opt, T_max=cfg.epochs * steps_per_epoch, eta_min=cfg.learning_rate * 0.01
    )
    best = target.argmin(axis=1)
    labels = torch.from_numpy(best.astype(np.int64))
    last = math.nan
    for _ in range(cfg.epochs):
        perm = torch.randperm(n, generator=gen)
        total = 0.0
        for s in range(steps_per_epoch):
            idx = perm[s * cfg.batch_size:(s + 1) * cfg.batch_size]
            opt.zero_grad(set_to_none=True)
            pred = model(x[idx])
            loss = torch.nn.functional.mse_loss(pred, y[idx])
            if cfg.ce_weight > 0:
                loss = loss + cfg.ce_weight * torch.nn.functional.cross_entropy(
                    -cfg.ce_sharpness * pred, labels[idx]
                )
            loss.backward()  # type: ignore[no-untyped-call]
            opt.step()
            sched.step()
            total += float(loss.detach()) * idx.shape[0]
        last = total / n
    lin = [m for m in model if isinstance(m, torch.nn.Linear)]
    net = Network(
        weights=tuple(m.weight.detach().numpy().astype(np.float64) for m in lin),
        biases=tuple(m.bias.detach().numpy().astype(np.float64) for m in lin),
        input_mean=ACASXU_INPUT_MEAN,
        input_range=ACASXU_INPUT_RANGE,
        input_min=ACASXU_INPUT_MIN,
        input_max=ACASXU_INPUT_MAX,
        output_mean=0.0,
        output_range=sigma,
    )
    agree = float(np.mean(net.evaluate_float32(scaled).argmin(axis=1) == best))
    return TrainResult(network=net, final_loss=last, train_agreement=agree)


def train_networks(
    table: ScoreTable, cfg: TrainConfig | None = None, *, executor: Executor | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[TrainResult, ...]:
    """Train one network per previous advisory on the table (see :func:`training_set`).

    Parameters
    ----------
    table : ScoreTable
    cfg : TrainConfig, optional
    executor : concurrent.futures.Executor, optional
        Trains the five networks in parallel (results do not depend on it).
    progress : callable, optional
        ``progress(done, 5)`` after each network is trained.

    Returns
    -------
    tuple of 5 TrainResult
        Indexed by previous advisory.
    """
    cfg = TrainConfig() if cfg is None else cfg
    if not isinstance(table, ScoreTable):
        raise InvalidArgument(f"train_networks: table must be a ScoreTable, got {type(table).__name__}")
    tasks = [
        (*training_set(table, k, cfg.max_range, cfg.extra_samples, cfg.seed + 2000 + k), cfg, k)
        for k in range(5)
    ]
    results = map(_train_one, tasks) if executor is None else executor.map(_train_one, tasks)
    out = []
    for res in results:
        out.append(res)
        if progress is not None:
            progress(len(out), len(tasks))
    return tuple(out)


def default_workers() -> int:
    """Worker processes for the build: the CPU count, at most 2 (this machine's cores)."""
    return max(1, min(2, os.cpu_count() or 1))
