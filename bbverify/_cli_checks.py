"""Checks every command runs before its work starts, and its progress bars (private).

A command validates its arguments, its output locations and its optional
dependencies first, and reports the first problem as one line on stderr with exit
status 2 (:class:`UsageError`, caught by :func:`bbverify.cli.main`), so a user never
waits minutes for a simulation that then dies on a typo.
"""

from __future__ import annotations

import functools
import importlib.util
import math
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

__all__ = [
    "UsageError",
    "check_float",
    "check_int",
    "check_dir_exists",
    "check_out_dir",
    "check_out_file",
    "progress_bar",
    "require",
]


class UsageError(Exception):
    """Bad command-line input: ``bbverify.cli.main`` prints ``"<prog>: <message>"``
    as one line on stderr and exits with status 2."""

    def __init__(self, prog: str, message: str) -> None:
        super().__init__(f"{prog}: {message}")


def reports_usage_errors(run: Callable[..., int]) -> Callable[..., int]:
    """Decorate a command's ``run(args)``: a :class:`UsageError` becomes its one-line
    message on stderr and exit status 2 (also when ``run`` is called directly)."""

    @functools.wraps(run)
    def wrapper(*args: Any, **kwargs: Any) -> int:
        try:
            return run(*args, **kwargs)
        except UsageError as exc:
            print(exc, file=sys.stderr)
            return 2

    return wrapper


def check_int(prog: str, flag: str, value: int | None, lo: int, hi: int | None = None,
              why: str = "") -> None:
    """Refuse ``value`` outside ``lo..hi`` (``None`` passes: the option's default)."""
    if value is None:
        return
    if value < lo or (hi is not None and value > hi):
        allowed = f">= {lo}" if hi is None else f"in {lo}..{hi}"
        raise UsageError(prog, f"{flag} must be {allowed}{why}, got {value}")


def check_float(prog: str, flag: str, value: float | None, *, positive: bool = True,
                hi: float | None = None) -> None:
    """Refuse NaN, inf, values <= 0 (``positive``) or above ``hi``."""
    if value is None:
        return
    if not math.isfinite(value) or (positive and value <= 0) or (hi is not None and value > hi):
        want = "a finite number" + (" > 0" if positive else "") + (f" <= {hi:g}" if hi is not None else "")
        raise UsageError(prog, f"{flag} must be {want}, got {value:g}")


def check_out_dir(prog: str, path: Path | None, flag: str = "--out") -> None:
    """Refuse an output folder that is a file, or that cannot be created or written.

    The folder is created here (an empty folder is the only trace a refused run
    leaves) and probed with a temporary file, which also catches read-only file
    systems and root-owned paths that permission bits alone do not show.
    """
    if path is None:
        return
    if path.exists() and not path.is_dir():
        raise UsageError(prog, f"{flag} {path} exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise UsageError(prog, f"{flag} {path} is not a writable directory ({reason})") from None


def check_out_file(prog: str, path: Path | None, flag: str, suffixes: tuple[str, ...] = ()) -> None:
    """Refuse an output file that is a directory, has a wrong suffix or an unwritable folder."""
    if path is None:
        return
    if suffixes and path.suffix not in suffixes:
        raise UsageError(prog, f"{flag} must end in {' or '.join(suffixes)}, got {path}")
    if path.is_dir():
        raise UsageError(prog, f"{flag} {path} is a directory")
    check_out_dir(prog, path.parent, flag=f"{flag}'s folder")


def require(prog: str, *modules: str, extra: str, what: str = "") -> None:
    """Refuse to start when an optional dependency is missing: one install line."""
    missing = [m for m in modules if not _importable(m)]
    if missing:
        need = f" ({what})" if what else ""
        raise UsageError(
            prog, f"needs {', '.join(missing)}{need}; install with pip install 'bbverify[{extra}]'"
        )


def _importable(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a broken install counts as missing
        return False


def check_dir_exists(prog: str, flag: str, path: Path | None) -> None:
    """Refuse an input folder that does not exist."""
    if path is not None and not path.is_dir():
        raise UsageError(prog, f"{flag} {path} is not a directory")


@contextmanager
def progress_bar(total: int | None, desc: str, *, quiet: bool = False, unit: str = "step",
                 **kwargs: Any) -> Iterator[Any]:
    """A tqdm bar on stderr: hidden with ``--quiet`` and when stderr is not a terminal.

    One library draws every bar of the command line (robots and aircraft runs,
    ``acasxu build`` and ``report``, fuzzing and the campaign). Non-interactive
    stderr (a log file, CI) gets no bar, so logs stay free of carriage returns.
    """
    from tqdm import tqdm

    disable = quiet or not _isatty(sys.stderr)
    bar = tqdm(total=total, desc=desc, unit=unit, disable=disable, file=sys.stderr,
               dynamic_ncols=True, leave=False, **kwargs)
    try:
        yield bar
    finally:
        bar.close()


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def add_isolation_argument(parser: Any) -> None:
    """``--isolation none|process``: where the case studies' AC and LBC run."""
    parser.add_argument("--isolation", choices=("none", "process"), default="none",
                        help="where the AC and the LBC run: in-process (none, default) or in "
                             "a worker process with a data-only wire (process)")


def isolation_option(args: Any) -> str | None:
    """``BlackBoxSimplex``'s ``isolation`` chosen on the command line (None: in-process)."""
    return "process" if getattr(args, "isolation", "none") == "process" else None
