"""The long reliability runs (pytest marker ``long``, deselected by default).

    .venv/bin/python benchmarks/reliability_long.py

runs ``tests/reliability -m long``: 1,000 load/run/free cycles of all six FMUs in one process
(resident memory, file descriptors, mapped libraries) and a 1-hour simulated upcc twice (peak
RSS against a 1-minute run, bit-for-bit identical result.csv). The figures are printed in the
"wmr-fmu reliability figures" section at the end. About 5 minutes on 2 cores.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    cmd = [sys.executable, "-m", "pytest", "-q", "-m", "long", "-p", "no:cacheprovider",
           str(REPO / "tests" / "reliability"), *sys.argv[1:]]
    return subprocess.call(cmd, cwd=REPO)


if __name__ == "__main__":
    sys.exit(main())
