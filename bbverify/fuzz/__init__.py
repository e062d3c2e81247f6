"""Adversarial fuzzing of Black-Box Simplex systems, fault campaigns and sweeps.

- :mod:`bbverify.fuzz.targets`: what is fuzzed (:class:`FuzzTarget`, built-in
  ``demo``, user targets named ``module:attribute``).
- :mod:`bbverify.fuzz.episode`: one episode under attack, with the admissibility
  and stored-sequence checks, replayable counterexample files.
- :mod:`bbverify.fuzz.campaign`: hypothesis-driven tasks, sweeps, the results row.
- :mod:`bbverify.fuzz.executors`: local processes or Dask.
- :mod:`bbverify.fuzz.reporting`: results tables (CSV/Parquet) and the report.
- :mod:`bbverify.fuzz.cli`: ``bbverify fuzz`` and ``bbverify campaign``.

The adversarial controller strategies come from :mod:`bbverify.testing`; with
``faults=("hostile",)`` the attack classes of :mod:`bbverify.testing.hostile`
(:func:`hostile_tasks`: one task, and one table row, per class).
"""

from bbverify.fuzz.campaign import (
    COLUMNS,
    CampaignTask,
    TaskOutcome,
    hostile_tasks,
    run_task,
    split_task,
    sweep,
)
from bbverify.fuzz.episode import (
    CHECK_FAULTS,
    EpisodeConfig,
    EpisodeResult,
    FaultInjectingChecker,
    load_counterexample,
    replay,
    run_episode,
    save_counterexample,
)
from bbverify.fuzz.executors import DaskExecutor, LocalExecutor, make_executor
from bbverify.fuzz.reporting import (
    format_hostile_table,
    format_summary,
    results_table,
    summarize,
    write_table,
)
from bbverify.fuzz.strategies import FAULT_KINDS, HOSTILE, parse_faults
from bbverify.fuzz.targets import (
    BUILTIN_TARGETS,
    FuzzTarget,
    System,
    TruncatedRolloutChecker,
    demo_target,
    load_target,
    register_target,
    simple_target,
    target_from_module,
)

__all__ = [
    "BUILTIN_TARGETS",
    "CHECK_FAULTS",
    "COLUMNS",
    "FAULT_KINDS",
    "HOSTILE",
    "CampaignTask",
    "DaskExecutor",
    "EpisodeConfig",
    "EpisodeResult",
    "FaultInjectingChecker",
    "FuzzTarget",
    "LocalExecutor",
    "System",
    "TaskOutcome",
    "TruncatedRolloutChecker",
    "demo_target",
    "format_hostile_table",
    "format_summary",
    "hostile_tasks",
    "load_counterexample",
    "load_target",
    "make_executor",
    "parse_faults",
    "register_target",
    "replay",
    "results_table",
    "run_episode",
    "run_task",
    "save_counterexample",
    "simple_target",
    "split_task",
    "summarize",
    "sweep",
    "target_from_module",
    "write_table",
]
