"""The ``bbverify`` command."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``bbverify`` console script."""
    print("bbverify: no commands yet", file=sys.stderr)
    return 2
