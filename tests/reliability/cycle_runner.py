"""Repeated load / run / free in one process: ``python cycle_runner.py N OUT``.

Runs the master N times on short (0.05 s) versions of upcc, upcc-baseline and avsdc-100hz in
turn, so every one of the six FMUs is extracted, loaded, instantiated, run, freed and unloaded
in each group of three runs. Prints one JSON line: resident memory (VmRSS), open file
descriptors, mapped pythonfmu libraries and threads after the first runs and at the end.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from pathlib import Path

from wmr_fmu.master import run_scenario
from wmr_fmu.scenario import load_scenario, with_overrides

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
NAMES = ("upcc", "upcc-baseline", "avsdc-100hz")


def probe() -> dict[str, int]:
    status = Path("/proc/self/status").read_text()
    rss_kb = int(next(line.split()[1] for line in status.splitlines() if line.startswith("VmRSS")))
    maps = Path("/proc/self/maps").read_text()
    return {"rss_kb": rss_kb, "fds": len(os.listdir("/proc/self/fd")),
            "fmu_binary_maps": sum("/binaries/linux64/" in line for line in maps.splitlines()),
            "threads": threading.active_count()}


def main() -> int:
    n, out = int(sys.argv[1]), Path(sys.argv[2])
    scenarios = [with_overrides(load_scenario(SCENARIOS / f"{name}.toml"), [], "0.05")
                 for name in NAMES]
    warm = max(30, n // 20)
    samples = []
    t0 = time.perf_counter()
    for i in range(n):
        result = run_scenario(scenarios[i % 3], out / NAMES[i % 3], progress=False)
        if result.meta["status"] != "ok":
            print(json.dumps({"error": f"run {i}: {result.meta['status']}"}), flush=True)
            return 1
        if i + 1 in (warm, n) or (i + 1) % max(1, n // 10) == 0:
            samples.append({"runs": i + 1, **probe()})
    print(json.dumps({"runs": n, "wall_s": time.perf_counter() - t0, "samples": samples}),
          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
