"""Execution traces of a Black-Box Simplex run: arrays, decisions, summary, files."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify.errors import InvalidArgument

__all__ = ["SOURCE_ADVANCED", "SOURCE_STORED", "WITHHELD", "Trace"]

SOURCE_ADVANCED = "advanced"
SOURCE_STORED = "stored"
#: Prefix of the "no proposal" text of a step on which the run withheld the
#: controllers on purpose (a scenario option, not a fault): such steps are neither
#: rejections nor controller faults.
WITHHELD = "withheld:"

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Trace:
    """What happened in ``steps`` steps of the execution loop.

    Attributes
    ----------
    states
        ``(steps + 1, n)``: ``x_0 .. x_steps``.
    commands
        ``(steps, m)``: the command that actuated each step.
    ac_commands
        ``(steps, m)``: the AC's command ``z_i`` (NaN where the AC faulted).
    sources
        ``(steps,)``: ``"advanced"`` where the AC's command actuated through an
        accepted proposal, ``"stored"`` where the stored sequence continued.
    accepted
        ``(steps,)`` bool: the DM accepted a proposal at that step.
    reasons
        Per step: the decision's reason, or the controller fault that meant no proposal.
    faults
        Per step: the controller fault text, or "" when a proposal reached the DM.
    ac_time, lbc_time, check_time
        ``(steps,)`` seconds spent in the AC, the LBC and the DM's check.
    margins
        ``(steps + 1,)``: the minimum safety margin of each state (NaN when the run
        had no safety specification).
    """

    states: FloatArray
    commands: FloatArray
    ac_commands: FloatArray
    sources: tuple[str, ...]
    accepted: NDArray[np.bool_]
    reasons: tuple[str, ...]
    faults: tuple[str, ...]
    ac_time: FloatArray
    lbc_time: FloatArray
    check_time: FloatArray
    margins: FloatArray
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        """Number of executed steps."""
        return int(self.commands.shape[0])

    @property
    def transparency(self) -> float:
        """Fraction of steps where the AC's command actuated (1.0 for an empty trace)."""
        if self.steps == 0:
            return 1.0
        return sum(s == SOURCE_ADVANCED for s in self.sources) / self.steps

    @property
    def rejections(self) -> tuple[int, ...]:
        """Steps where a proposal reached the DM and was rejected."""
        return tuple(i for i in range(self.steps) if not self.accepted[i] and not self.faults[i])

    @property
    def fault_steps(self) -> tuple[int, ...]:
        """Steps where the controllers produced no proposal (withheld steps excluded)."""
        return tuple(i for i in range(self.steps)
                     if self.faults[i] and not self.faults[i].startswith(WITHHELD))

    @property
    def withheld_steps(self) -> tuple[int, ...]:
        """Steps where the run withheld the controllers on purpose (not faults)."""
        return tuple(i for i in range(self.steps) if self.faults[i].startswith(WITHHELD))

    @property
    def min_margin(self) -> float:
        """Smallest safety margin over all states (NaN without a specification)."""
        finite = self.margins[~np.isnan(self.margins)]
        return float(finite.min()) if finite.size else float("nan")

    def deadline_misses(self, budget_errors: tuple[str, ...] = ()) -> dict[str, int]:
        """Steps whose LBC missed its deadline (no proposal) and whose check did (rejection).

        Read from the loop's fault texts and the DM's rejection reasons: a call past its
        deadline, a call refused by the cap on abandoned calls still running (a miss
        too), and an LBC that stopped itself by raising one of ``budget_errors`` (the
        names of a controller's own budget exceptions).
        """
        lbc = sum(
            ("lbc exceeded its deadline" in f) or f.startswith("lbc treated as absent")
            or any(name in f for name in budget_errors)
            for f in self.faults
        )
        check = sum(
            ("check exceeded its deadline" in r) or ("kernel re-check timed out" in r)
            or ("abandoned checks still running past their deadline" in r)
            for r, acc, f in zip(self.reasons, self.accepted, self.faults, strict=True)
            if not acc and not f
        )
        return {"lbc": int(lbc), "check": int(check)}

    def summary(self) -> str:
        """A readable multi-line summary of the run."""
        adv = sum(s == SOURCE_ADVANCED for s in self.sources)
        rej = self.rejections
        faults = self.fault_steps
        lines = [
            f"steps                 {self.steps}",
            f"AC actuated           {adv} ({100 * self.transparency:.1f}% transparency)",
            f"stored sequence used  {self.steps - adv}",
            f"rejections            {len(rej)}" + (f" at steps {_ranges(rej)}" if rej else ""),
            f"controller faults     {len(faults)}" + (f" at steps {_ranges(faults)}" if faults else ""),
            *([f"controllers withheld  {len(withheld)} at steps {_ranges(withheld)} (by design)"]
              if (withheld := self.withheld_steps) else []),
            f"minimum margin        {self.min_margin:.6g}",
            f"median check time     {1e3 * _median(self.check_time):.3f} ms",
            f"median AC / LBC time  {1e3 * _median(self.ac_time):.3f} / {1e3 * _median(self.lbc_time):.3f} ms",
        ]
        return "\n".join(lines)

    def _arrays(self) -> dict[str, Any]:
        return {
            "states": self.states, "commands": self.commands, "ac_commands": self.ac_commands,
            "accepted": self.accepted, "ac_time": self.ac_time, "lbc_time": self.lbc_time,
            "check_time": self.check_time, "margins": self.margins,
        }

    def save(self, path: str | Path) -> None:
        """Save to ``.npz`` (arrays plus a JSON entry for texts) or ``.json``."""
        path = Path(path)
        texts = {"sources": list(self.sources), "reasons": list(self.reasons),
                 "faults": list(self.faults), "meta": self.meta}
        if path.suffix == ".json":
            data = {k: np.asarray(v).tolist() for k, v in self._arrays().items()}
            data.update(texts)
            path.write_text(json.dumps(data, default=str))
        elif path.suffix == ".npz":
            np.savez_compressed(path, **self._arrays(), texts=np.array(json.dumps(texts, default=str)))
        else:
            raise InvalidArgument(f"path: expected a .npz or .json file name, got {path.name!r}")

    @classmethod
    def load(cls, path: str | Path) -> Trace:
        """Load a trace written by :meth:`save`.

        Raises
        ------
        InvalidArgument
            If the suffix is not ``.npz`` or ``.json``, the file cannot be read, or
            it does not hold a trace.
        """
        path = Path(path)
        if path.suffix not in (".json", ".npz"):
            raise InvalidArgument(f"path: expected a .npz or .json file name, got {path.name!r}")
        try:
            return cls._load(path)
        except OSError as exc:
            raise InvalidArgument(f"path: cannot read a trace from {path}: {exc}") from None
        except (KeyError, ValueError, TypeError, AttributeError) as exc:
            raise InvalidArgument(
                f"path: {path} does not hold a bbverify trace ({type(exc).__name__}: {exc})"
            ) from None

    @classmethod
    def _load(cls, path: Path) -> Trace:
        if path.suffix == ".json":
            data = json.loads(path.read_text())
            texts = data
            arrays = {k: np.asarray(data[k], dtype=bool if k == "accepted" else np.float64)
                      for k in ("states", "commands", "ac_commands", "accepted", "ac_time",
                                "lbc_time", "check_time", "margins")}
        elif path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in npz.files if k != "texts"}
                texts = json.loads(str(npz["texts"]))
        else:
            raise InvalidArgument(f"path: expected a .npz or .json file name, got {path.name!r}")
        m = arrays["commands"].shape[1] if arrays["commands"].ndim == 2 else 0
        for key in ("commands", "ac_commands"):
            arrays[key] = np.asarray(arrays[key], dtype=np.float64).reshape(-1, m)
        return cls(sources=tuple(texts["sources"]), reasons=tuple(texts["reasons"]),
                   faults=tuple(texts["faults"]), meta=dict(texts.get("meta", {})), **arrays)


def _median(a: FloatArray) -> float:
    return float(np.median(a)) if a.size else float("nan")


def _ranges(steps: tuple[int, ...]) -> str:
    """'3-5, 9' for (3, 4, 5, 9); long lists are cut."""
    out: list[str] = []
    start = prev = steps[0]
    for s in (*steps[1:], None):
        if s is not None and s == prev + 1:
            prev = s
            continue
        out.append(f"{start}" if start == prev else f"{start}-{prev}")
        if s is not None:
            start = prev = s
    text = ", ".join(out[:12])
    return text + (", ..." if len(out) > 12 else "")
