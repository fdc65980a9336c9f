"""The whole process: ``wmr-fmu run upcc --no-plots`` against libcosim's whole process on the
exported SSP, and against the same command of another checkout (the "before").

Every candidate is a fresh process timed from spawn to exit (wall clock), run interleaved with a
rotating order, ``--repeat`` times; printed: medians and ratios.

* **ours** — ``python -m wmr_fmu.cli run upcc --no-plots --out TMP`` (the TOML scenario, 20 s,
  its own rates and derived Gauss–Seidel coupling, ``result.csv`` and ``meta.json`` written, the
  progress bar on as a user has it); also ``run system.ssp`` on the exported archive;
* **libcosim** — ``python -c`` with libcosimpy: ``CosimExecution.from_ssp_file(system.ssp)``
  and ``simulate_until(20 s)``, nothing observed or written (libcosim's cheapest whole process
  on the same archive: same FMU files, steps and parameters; its own coupling, Jacobi);
* **before** (``--before SRC``, e.g. a ``git archive`` of an older commit: its ``src`` folder) —
  the same ``run upcc`` with ``PYTHONPATH=SRC`` (its own FMU builds in its checkout).

``PYTHONDONTWRITEBYTECODE`` is removed from the children's environment and each candidate runs
once before timing, so every process finds its compiled modules as an installed package does.

Run: ``.venv/bin/python benchmarks/whole_process.py [--repeat 7] [--before /tmp/old/src]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _systems import load

from wmr_fmu import fmubuild
from wmr_fmu.ssp import export_ssp

LIBCOSIM = """
import sys
from libcosimpy.CosimExecution import CosimExecution
execution = CosimExecution.from_ssp_file(sys.argv[1])
assert execution.simulate_until(int(float(sys.argv[2]) * 1e9))
del execution
"""


def timed(cmd: list[str], env: dict[str, str], cwd: Path) -> float:
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--stop", default="20", help="simulated seconds (default 20)")
    ap.add_argument("--before", type=Path, default=None,
                    help="src folder of another checkout to time the same command with")
    args = ap.parse_args()
    fmubuild.build_all()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    root = Path(__file__).resolve().parent.parent
    with tempfile.TemporaryDirectory(prefix="wmr_bench_whole_") as tmp_text:
        tmp = Path(tmp_text)
        archive = export_ssp(load("upcc", args.stop), tmp / "upcc.ssp")
        py = sys.executable
        run = [py, "-m", "wmr_fmu.cli", "run"]
        stop = [] if args.stop == "20" else ["--stop-time", args.stop]
        candidates: dict[str, tuple[list[str], dict[str, str], Path]] = {
            "ours (run upcc)": ([*run, "upcc", "--no-plots", "--out", str(tmp / "o"), *stop],
                                env, root),
            "ours (run upcc.ssp)": ([*run, str(archive), "--no-plots", "--out", str(tmp / "s")],
                                    env, root),
            "libcosim": ([py, "-c", LIBCOSIM, str(archive), args.stop], env, root),
        }
        if args.before is not None:
            before_src = args.before.resolve()
            before_env = {**env, "PYTHONPATH": str(before_src)}
            candidates["before (run upcc)"] = (
                [*run, "upcc", "--no-plots", "--out", str(tmp / "b"), *stop], before_env,
                before_src.parent)
        names = list(candidates)
        for name in names:  # warm-up: compiled modules, built FMUs, page cache
            timed(*candidates[name])
        walls: dict[str, list[float]] = {n: [] for n in names}
        for r in range(args.repeat):
            k = r % len(names)
            for name in names[k:] + names[:k]:
                walls[name].append(timed(*candidates[name]))
    med = {n: statistics.median(w) for n, w in walls.items()}
    print(f"whole process, {args.stop} s of upcc, median of {args.repeat} (min–max):")
    for n in names:
        print(f"  {n:22s} {med[n]:6.3f} s  ({min(walls[n]):.3f}–{max(walls[n]):.3f})")
    lib = med["libcosim"]
    print(f"  ours (run upcc) / libcosim:     {med['ours (run upcc)'] / lib:.2f}  (target <= 0.5; "
          f"and <= 0.45 s)")
    print(f"  ours (run upcc.ssp) / libcosim: {med['ours (run upcc.ssp)'] / lib:.2f}")
    if "before (run upcc)" in med:
        b = med["before (run upcc)"]
        print(f"  before / libcosim:              {b / lib:.2f}")
        print(f"  ours / before:                  {med['ours (run upcc)'] / b:.2f}")


if __name__ == "__main__":
    main()
