"""The floor of an FMI call into our FMUs, for two or more FMU builds side by side.

The cheapest FMI call — ``fmi2GetReal`` of no variable, through ctypes (FMPy), the FMU's binary
and our adapter's ``get_real`` — measured on ImageTrajectory of each build, builds interleaved
(``--rounds`` rounds, each the min of 7 × 20,000 calls per build); printed: µs per call of each
build (median and min over the rounds) and the ratio to the first build. Every FMU call costs at
least this, whatever the FMU computes. Used to compare the native runtime with pythonfmu's
library (and the status shim before it): build the FMUs of another commit as in
``fmu_step_cost.py`` and pass their folder.

Run: ``.venv/bin/python benchmarks/fmi_call_floor.py --fmus /tmp/old-fmus=before [--rounds 7]``
(the first build is always the current one in ``fmus/build``).
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from fmi_cost import empty_call_us

from wmr_fmu import fmubuild


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmus", action="append", default=[],
                    help="DIR=LABEL: another build's folder (repeatable)")
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args()
    builds = [("current", fmubuild.ensure_built("ImageTrajectory"))]
    for item in args.fmus:
        folder, _, label = item.partition("=")
        builds.append((label or folder, Path(folder) / "ImageTrajectory.fmu"))
    figures: dict[str, list[float]] = {label: [] for label, _ in builds}
    for _ in range(args.rounds):
        for label, path in builds:
            figures[label].append(empty_call_us(fmu_path=path))
    first = statistics.median(figures[builds[0][0]])
    print(f"{'build':>12s} {'median µs':>10s} {'min µs':>8s} {'ratio':>6s}")
    for label, _ in builds:
        median = statistics.median(figures[label])
        print(f"{label:>12s} {median:10.2f} {min(figures[label]):8.2f} {median / first:6.2f}")


if __name__ == "__main__":
    main()
