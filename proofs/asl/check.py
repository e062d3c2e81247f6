"""Re-check the stored THM-ASL proof data without a solver; exit 1 if anything fails.

Run from the project root: ``python proofs/asl/check.py [path/to/asl_proof.json]``.
"""

from __future__ import annotations

import json
import sys
import time
from importlib import resources
from pathlib import Path

from bbverify.aircraft.f16._asl_verify import verify_asl_proof


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args:
        text = Path(args[0]).read_text()
    else:
        text = (
            resources.files("bbverify.aircraft.f16")
            .joinpath("asl_proof.json")
            .read_text()
        )
    t0 = time.perf_counter()
    result = verify_asl_proof(json.loads(text))
    for key, value in result.numbers.items():
        print(f"{key} = {value!r}")
    print(f"re-checked in {time.perf_counter() - t0:.2f} s")
    if not result.ok:
        for f in result.failures:
            print("FAILED:", f, file=sys.stderr)
        return 1
    print("THM-ASL: every inequality closes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
