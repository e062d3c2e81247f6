"""Where campaign tasks run: processes on this machine (default) or a Dask cluster.

Both executors take a list of :class:`~bbverify.fuzz.campaign.CampaignTask` and
return their :class:`~bbverify.fuzz.campaign.TaskOutcome` in the same order, so the
results table has the same rows and columns whichever ran it.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from bbverify.errors import InvalidArgument, UnsupportedOperation
from bbverify.fuzz.campaign import CampaignTask, TaskOutcome, run_task

__all__ = ["DaskExecutor", "LocalExecutor", "Progress", "make_executor"]

#: ``progress(done, total, outcome)``: called as each task finishes (any order).
Progress = Callable[[int, int, TaskOutcome], None]


class LocalExecutor:
    """Run tasks in this process (``workers=1``) or in a pool of worker processes.

    Parameters
    ----------
    workers
        Number of processes (>= 1). With 1, tasks run in the calling process.

    Notes
    -----
    Worker processes are started with ``forkserver`` (``spawn`` where it is
    missing), not ``fork``: the calling process may hold threads (abandoned
    controller calls, the DM's timed-out checks) that a fork would copy in an
    undefined state. As with every non-fork start method, a script that uses
    ``workers > 1`` must guard its entry point with ``if __name__ == "__main__":``.
    """

    def __init__(self, workers: int = 1) -> None:
        if int(workers) != workers or workers < 1:
            raise InvalidArgument(f"workers: expected an integer >= 1, got {workers!r}")
        self.workers = int(workers)

    def run(self, tasks: Sequence[CampaignTask], progress: Progress | None = None) -> list[TaskOutcome]:
        """Run every task; outcomes in task order. ``progress(done, total, outcome)``
        is called as each task finishes."""
        if self.workers == 1 or len(tasks) <= 1:
            out = []
            for t in tasks:
                out.append(run_task(t))
                if progress is not None:
                    progress(len(out), len(tasks), out[-1])
            return out
        methods = mp.get_all_start_methods()
        # "forkserver" keeps the workers free of this process's threads (the DM's
        # abandoned check threads, hypothesis state); spawn where it is missing.
        ctx = mp.get_context("forkserver" if "forkserver" in methods else "spawn")
        with ProcessPoolExecutor(max_workers=min(self.workers, len(tasks)), mp_context=ctx) as pool:
            futures = [pool.submit(run_task, t) for t in tasks]
            if progress is not None:
                for done, fut in enumerate(as_completed(futures), 1):
                    progress(done, len(tasks), fut.result())
            return [f.result() for f in futures]

    def close(self) -> None:
        """Nothing to release (the pool lives for one :meth:`run`)."""


class DaskExecutor:
    """Run tasks on a ``dask.distributed`` cluster.

    Parameters
    ----------
    address
        The scheduler's address (``"tcp://host:8786"``); ignored when ``client`` is
        given. Without either, a ``distributed.LocalCluster`` of ``workers``
        single-threaded worker processes is started on this machine and shut down
        by :meth:`close`.
    client
        An existing ``distributed.Client`` (e.g. on a ``LocalCluster``); it is not
        closed by :meth:`close`.
    workers
        Worker processes of the local cluster (>= 1; only without ``address`` and
        ``client``).

    Raises
    ------
    UnsupportedOperation
        If dask.distributed is not installed.
    InvalidArgument
        If ``workers`` is not an integer >= 1.
    """

    def __init__(self, address: str | None = None, *, client: Any = None, workers: int = 1) -> None:
        try:
            import distributed
        except ImportError as exc:
            raise UnsupportedOperation(
                f"executor 'dask': dask.distributed is not installed ({exc}); "
                "pip install 'bbverify[dask]'"
            ) from None
        if int(workers) != workers or workers < 1:
            raise InvalidArgument(f"workers: expected an integer >= 1, got {workers!r}")
        self._own = client is None
        self._cluster: Any = None
        if client is None and not address:
            # One thread per worker: a task's controllers and checks run under their
            # own deadlines, and two tasks sharing a process would share its GIL.
            self._cluster = distributed.LocalCluster(
                n_workers=int(workers), threads_per_worker=1, processes=True,
                dashboard_address=None,
            )
            client = distributed.Client(self._cluster)
        self.client = client if client is not None else distributed.Client(address)

    def run(self, tasks: Sequence[CampaignTask], progress: Progress | None = None) -> list[TaskOutcome]:
        """Submit every task to the cluster and gather outcomes in task order."""
        futures = self.client.map(run_task, list(tasks), pure=False)
        if progress is not None:
            from distributed import as_completed as dask_completed

            for done, fut in enumerate(dask_completed(futures), 1):
                progress(done, len(futures), fut.result())
        return list(self.client.gather(futures))

    def close(self) -> None:
        """Close the client (and the local cluster) if this executor opened it."""
        if self._own:
            self.client.close()
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None


def make_executor(kind: str, *, workers: int = 1, scheduler: str | None = None) -> LocalExecutor | DaskExecutor:
    """``"local"`` -> :class:`LocalExecutor`, ``"dask"`` -> :class:`DaskExecutor`
    (on ``scheduler``, or a ``LocalCluster`` of ``workers`` processes without one)."""
    if kind == "local":
        return LocalExecutor(workers)
    if kind == "dask":
        return DaskExecutor(scheduler, workers=workers)
    raise InvalidArgument(f"executor: expected 'local' or 'dask', got {kind!r}")
