"""The reproducible pipeline behind ``bbverify acasxu build``: MDP -> table -> networks -> .nnet.

Running :func:`build_networks` with the defaults writes exactly the files shipped in
``bbverify/aircraft/acasxu/data/`` (same torch build and CPU family; see
:mod:`bbverify.aircraft.acasxu.train` for what makes it deterministic).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path

from bbverify.aircraft.acasxu.advisory import OWN_NETWORK_NAMES, NetworkSet
from bbverify.aircraft.acasxu.mdp import MDPConfig, ScoreTable, solve_mdp
from bbverify.aircraft.acasxu.network import save_nnet
from bbverify.aircraft.acasxu.train import (
    TrainConfig,
    TrainResult,
    default_workers,
    train_networks,
)
from bbverify.errors import InvalidArgument

__all__ = ["BuildResult", "build_networks"]

BUILD_INFO_NAME = "build_info.json"


@dataclass(frozen=True, eq=False)
class BuildResult:
    """What a build made: the table, the networks and timings (s)."""

    table: ScoreTable
    networks: NetworkSet
    results: tuple[TrainResult, ...]
    files: tuple[Path, ...]
    seconds_mdp: float
    seconds_train: float


def build_networks(
    out_dir: str | os.PathLike[str],
    *,
    mdp_config: MDPConfig | None = None,
    train_config: TrainConfig | None = None,
    workers: int | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> BuildResult:
    """Solve the MDP, train the five networks and write them as ``.nnet`` files.

    Parameters
    ----------
    out_dir : str or PathLike
        Created if missing; receives ``bbv_hcas_prev{0..4}.nnet`` and
        ``build_info.json`` (the configurations and convergence data, no timings, so
        that the folder's bytes are reproducible).
    mdp_config, train_config : optional
        Defaults: :class:`MDPConfig` (), :class:`TrainConfig` ().
    workers : int, optional
        Worker processes (default: min(2, CPU count)); 1 runs everything in-process.
        The output does not depend on it.
    progress : callable, optional
        ``progress(stage, done, total)``, stage ``"mdp"`` (per speed pair solved) or
        ``"train"`` (per network trained).

    Returns
    -------
    BuildResult

    Raises
    ------
    InvalidArgument
        ``workers`` < 1.
    """
    mcfg = MDPConfig() if mdp_config is None else mdp_config
    tcfg = TrainConfig() if train_config is None else train_config
    w = default_workers() if workers is None else workers
    if not isinstance(w, int) or w < 1:
        raise InvalidArgument(f"build_networks: workers must be a positive int, got {workers!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    executor = ProcessPoolExecutor(w, mp_context=mp.get_context("spawn")) if w > 1 else None
    try:
        t0 = time.perf_counter()
        table = solve_mdp(mcfg, executor=executor,
                          progress=None if progress is None else partial(progress, "mdp"))
        t1 = time.perf_counter()
        results = train_networks(table, tcfg, executor=executor,
                                 progress=None if progress is None else partial(progress, "train"))
        t2 = time.perf_counter()
    finally:
        if executor is not None:
            executor.shutdown()
    files = []
    for k, res in enumerate(results):
        path = out / OWN_NETWORK_NAMES[k]
        save_nnet(
            res.network,
            path,
            comment=(
                f"bbverify HorizontalCAS-style network, previous advisory {k}, tau = 0\n"
                "inputs: rho (ft), theta (rad), psi (rad), v_own (ft/s), v_int (ft/s)\n"
                "outputs: scores of COC, WL, WR, SL, SR (lowest wins); order-preserving\n"
                "transform of the value-iteration table, see bbverify.aircraft.acasxu.train\n"
                "made by `bbverify acasxu build`"
            ),
        )
        files.append(path)
    info = {
        "mdp_config": asdict(mcfg),
        "train_config": asdict(tcfg),
        "value_iteration_sweeps": table.iterations.tolist(),
        "value_iteration_residuals": [[float(f"{v:.6e}") for v in row] for row in table.residuals.tolist()],
        "converged": table.converged,
        "train_agreement": [round(r.train_agreement, 6) for r in results],
        "files": list(OWN_NETWORK_NAMES),
    }
    (out / BUILD_INFO_NAME).write_text(json.dumps(info, indent=1) + "\n", encoding="ascii")
    nets = NetworkSet(tuple(r.network for r in results), source=str(out))
    return BuildResult(
        table=table, networks=nets, results=results, files=tuple(files),
        seconds_mdp=t1 - t0, seconds_train=t2 - t1,
    )
