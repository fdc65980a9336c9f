"""Long runs: repeated load / run / free in one process, and a 1-hour simulated upcc.

The default suite runs :data:`SHORT_CYCLES` load/run/free cycles; the ``long`` marker (run by
``benchmarks/reliability_long.py``) runs 1,000 of them and the 1-hour upcc twice (peak RSS,
bit-for-bit identical ``result.csv``), each in its own process.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from .support import REPO, child_env, count

SHORT_CYCLES = 90
#: Resident-memory growth allowed per run after warm-up. Measured here: 0.5 MB per run before
#: the master's logger callbacks stopped holding their instances; 90 kB per run remain over 1,000
#: runs (150 kB per run over the first 90), inside pythonfmu: every instantiate re-creates the
#: slave class and its objects, which are never released (about 23 kB per instance).
MAX_GROWTH_KB_PER_RUN = 300


def _cycles(n: int, out: Path) -> dict:
    proc = subprocess.run([sys.executable, str(Path(__file__).with_name("cycle_runner.py")),
                           str(n), str(out)], capture_output=True, text=True, env=child_env(),
                          timeout=3600, check=False)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-3000:])
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _check_cycles(result: dict, n: int) -> str:
    samples = result["samples"]
    assert result["runs"] == n
    warm, last = samples[0], samples[-1]
    for s in samples:
        assert s["fds"] == warm["fds"], samples  # no file descriptor leaks
        assert s["fmu_binary_maps"] == warm["fmu_binary_maps"], samples  # libraries unloaded
        assert s["threads"] == 1, samples
    per_run = (last["rss_kb"] - warm["rss_kb"]) / max(1, last["runs"] - warm["runs"])
    assert per_run < MAX_GROWTH_KB_PER_RUN, samples
    return (f"{n} load/run/free cycles in one process (all six FMUs, every third run each) in "
            f"{result['wall_s']:.0f} s: exit 0, RSS {warm['rss_kb'] / 1024:.1f} MB after "
            f"{warm['runs']} runs -> {last['rss_kb'] / 1024:.1f} MB after {last['runs']} "
            f"({per_run:.0f} kB/run), open fds {last['fds']} and mapped FMU binaries "
            f"{last['fmu_binary_maps']} constant")


def test_repeated_load_run_free(tmp_path: Path) -> None:
    count(f"repeated load/run/free ({SHORT_CYCLES})",
          _check_cycles(_cycles(SHORT_CYCLES, tmp_path), SHORT_CYCLES))


@pytest.mark.long
def test_repeated_load_run_free_1000_times(tmp_path: Path) -> None:
    count("repeated load/run/free (1000)", _check_cycles(_cycles(1000, tmp_path), 1000))


def _run_with_rusage(args: list[str]) -> tuple[int, int, float]:
    """(exit status, peak RSS in kB, wall seconds) of ``python -m wmr_fmu.cli ARGS``."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "wmr_fmu.cli", *args], env=child_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=REPO)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, usage.ru_maxrss, time.perf_counter() - t0


@pytest.mark.long
def test_one_hour_upcc_flat_memory_and_bitwise_deterministic(tmp_path: Path) -> None:
    def run(label: str, stop: str) -> tuple[int, int, float]:
        return _run_with_rusage(["run", "upcc", "--out", str(tmp_path / label), "--stop-time",
                                 stop, "--no-plots", "--no-progress"])

    # the baseline writes several full 8192-row chunks too (a shorter run never formats one)
    short = run("ten-minutes", "600")
    with ThreadPoolExecutor(max_workers=2) as pool:
        first, second = pool.map(lambda label: run(label, "3600"), ["hour-a", "hour-b"])
    for rc, _, _ in (short, first, second):
        assert rc == 0
    a = (tmp_path / "hour-a" / "result.csv").read_bytes()
    b = (tmp_path / "hour-b" / "result.csv").read_bytes()
    assert a == b  # bit for bit
    rows = a.count(b"\n") - 1
    assert rows == 360_001
    meta = json.loads((tmp_path / "hour-a" / "meta.json").read_text(encoding="utf-8"))
    assert meta["status"] == "ok" and meta["simulated_until"] == 3600.0
    # flat memory: the hour needs no more than ten minutes do, up to a small allowance
    growth_mb = (max(first[1], second[1]) - short[1]) / 1024
    assert growth_mb < 5, (short, first, second)
    count("1-hour upcc", f"peak RSS {first[1] / 1024:.1f} / {second[1] / 1024:.1f} MB (a 600 s run: "
          f"{short[1] / 1024:.1f} MB), wall {first[2]:.0f} / {second[2]:.0f} s (two runs in "
          f"parallel), {rows} rows, result.csv of {len(a) / 1e6:.1f} MB identical bit for bit")
