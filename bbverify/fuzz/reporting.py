"""Results tables and the printed campaign report."""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bbverify.errors import InvalidArgument, UnsupportedOperation
from bbverify.fuzz.campaign import (
    COLUMNS,
    FAULT_COLUMNS,
    REJECTION_COLUMNS,
    TaskOutcome,
)

__all__ = [
    "format_hostile_table", "format_summary", "results_table", "summarize", "write_table"]


def results_table(outcomes: Sequence[TaskOutcome]) -> Any:
    """One row per task, with the fixed :data:`~bbverify.fuzz.campaign.COLUMNS`, as a
    ``pandas.DataFrame``.

    Raises
    ------
    UnsupportedOperation
        If pandas is not installed (use :func:`write_table` with ``.csv`` instead).
    """
    try:
        import pandas as pd
    except ImportError as exc:  # pragma: no cover - pandas is in the test extra
        raise UnsupportedOperation(f"results_table needs pandas ({exc})") from None
    return pd.DataFrame([o.row for o in outcomes], columns=list(COLUMNS))


def write_table(outcomes: Sequence[TaskOutcome], path: str | Path) -> Path:
    """Write the results table to ``.csv`` (always available) or ``.parquet`` (pyarrow).

    Raises
    ------
    InvalidArgument
        If the suffix is neither.
    UnsupportedOperation
        For ``.parquet`` without pandas and pyarrow.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".csv":
        with path.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(COLUMNS))
            writer.writeheader()
            for o in outcomes:
                writer.writerow(o.row)
        return path
    if path.suffix == ".parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError as exc:
            raise UnsupportedOperation(f"path: writing .parquet needs pyarrow ({exc}); use .csv") from None
        results_table(outcomes).to_parquet(path, index=False)
        return path
    raise InvalidArgument(f"path: expected a .csv or .parquet file name, got {path.name!r}")


def summarize(outcomes: Sequence[TaskOutcome]) -> dict[str, Any]:
    """Pool the tasks: totals, faults and rejections by kind, step-time percentiles."""
    rows = [o.row for o in outcomes]
    times = np.concatenate([o.step_times for o in outcomes]) if outcomes else np.zeros(0)
    out: dict[str, Any] = {
        key: int(sum(r[key] for r in rows))
        for key in ("examples", "episodes", "steps", "accepted", "violations",
                    "violating_episodes", "stored_losses", "escaped_exceptions",
                    "hung_steps", "tampered", "leaked_fds")
    }
    out["faults"] = {c: int(sum(r[f"fault:{c}"] for r in rows)) for c in FAULT_COLUMNS}
    out["rejections"] = {c: int(sum(r[f"rejected:{c}"] for r in rows)) for c in REJECTION_COLUMNS}
    out["median_step_ms"] = float(np.median(times) * 1e3) if times.size else math.nan
    out["p99_step_ms"] = float(np.percentile(times, 99) * 1e3) if times.size else math.nan
    out["counterexamples"] = [r["counterexample"] for r in rows if r["counterexample"]]
    out["targets"] = sorted({f"{r['target']} ({r['dm']})" for r in rows})
    out["deadline_clocks"] = sorted({str(r.get("deadline_clock", "wall")) for r in rows})
    return out


def format_hostile_table(outcomes: Sequence[TaskOutcome]) -> str:
    """The hostile campaign's table: one row per attack class (and isolation mode)."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for o in outcomes:
        r = o.row
        if r.get("hostile"):
            groups.setdefault((r["target"], r["hostile"], r["isolation"] or "in-process"), []).append(r)
    head = (f"{'target':<10} {'attack class':<20} {'isolation':<10} {'steps':>7} {'violations':>10} "
            f"{'losses':>7} {'escaped':>8} {'hung':>5} {'tampered':>8} {'leaked fds':>10}")
    lines = [head, "-" * len(head)]
    for (target, cls, iso), rows in groups.items():
        total = {k: sum(int(r[k]) for r in rows) for k in
                 ("steps", "violations", "stored_losses", "escaped_exceptions", "hung_steps", "tampered",
                  "leaked_fds")}
        lines.append(f"{target:<10} {cls:<20} {iso:<10} {total['steps']:>7} {total['violations']:>10} "
                     f"{total['stored_losses']:>7} {total['escaped_exceptions']:>8} "
                     f"{total['hung_steps']:>5} {total['tampered']:>8} {total['leaked_fds']:>10}")
    return "\n".join(lines)


_CLOCK_TEXT = {"cpu": "CPU time per call (load-independent)", "wall": "wall-clock time (real time)"}


def format_summary(summary: dict[str, Any], wall_s: float | None = None) -> str:
    """The printed report of a campaign."""
    lines = [
        f"targets                  {', '.join(summary['targets'])}",
        f"deadlines measure        {', '.join(_CLOCK_TEXT.get(c, c) for c in summary.get('deadline_clocks', ()))}",
        f"examples / episodes      {summary['examples']} / {summary['episodes']}",
        f"steps fuzzed             {summary['steps']}",
        f"proposals accepted       {summary['accepted']}",
        f"violations               {summary['violations']}"
        + (f" ({summary['violating_episodes']} violating episodes incl. shrinking)"
           if summary["violating_episodes"] else ""),
        f"stored-sequence losses   {summary['stored_losses']}",
        f"escaped exceptions       {summary['escaped_exceptions']}",
        f"hung steps               {summary['hung_steps']}",
        f"leaked descriptors       {summary['leaked_fds']}",
        f"time per step            median {summary['median_step_ms']:.3f} ms, "
        f"p99 {summary['p99_step_ms']:.3f} ms",
    ]
    if wall_s is not None:
        rate = summary["steps"] / wall_s if wall_s > 0 else math.nan
        lines.append(f"wall clock               {wall_s:.1f} s ({rate:.0f} steps/s)")
    faults = {k: v for k, v in summary["faults"].items() if v}
    lines.append("faults by kind           " + (", ".join(f"{k} {v}" for k, v in faults.items()) or "none"))
    rejected = {k: v for k, v in summary["rejections"].items() if v}
    lines.append("rejections by reason     " + (", ".join(f"{k} {v}" for k, v in rejected.items()) or "none"))
    if summary["tampered"]:
        lines.append(f"tampered steps           {summary['tampered']} (a controller rewrote the loop's x or z)")
    for path in summary["counterexamples"]:
        lines.append(f"counterexample           {path}")
    return "\n".join(lines)
