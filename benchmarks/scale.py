"""How our master's cost grows with simulated time and with the number of robots in one system.

* **Duration**: ``upcc`` at its own rates for 10, 100 and 1000 s (``--durations``), recording
  every output (all 4 instances, 41 columns) every 10 ms. Printed: stepping wall time, µs per
  FMU step (constant = linear in time), peak RSS of the process and the size of
  ``result.csv``. Rows are collected in a fixed numpy chunk (8192 rows) and appended to the file
  when full, so the peak RSS must not grow with the duration while the file does.
* **System size**: N = 1, 4, 16 (``--robots``) independent copies of a scenario's groups
  (plant, camera, controller, trajectory; tcc also its disturbance source) in one co-simulation
  (``_systems.n_robot_scenario``), ``upcc`` for ``--upcc-stop`` s and ``tcc`` for
  ``--tcc-stop`` s. Printed: stepping wall time, µs per FMU step (constant = linear in N).

``2nd/1st half`` is the stepping time of the second half of a run's ``fmi2DoStep`` calls over
that of the first half (1.0 = the cost per step does not change during a run); ``best 1/10`` the
µs per FMU step of the fastest tenth of the doStep calls over all repetitions (the figure least
disturbed by other load on a shared machine: a long run is more exposed to it). The stepping
time of a run includes formatting the CSV chunks that fill up during it (8192 rows each, ≈ 45 µs
per row of 42 columns here): a 10 s run (1001 rows) formats its only chunk after the loop, a
1000 s run twelve inside it. The last line of each table is therefore the whole-run time per
*additional* FMU step between consecutive rows, where fixed costs cancel and every row is
formatted once: constant = linear. Every run is a
fresh subprocess (so its peak RSS, ``ru_maxrss``, is its own); the runs of one
table are interleaved over ``--repeat`` repetitions; medians.

``--before SRC`` runs every configuration also with ``PYTHONPATH=SRC`` (the ``src`` of another
checkout, e.g. ``git archive <commit> | tar -x -C /tmp/old``; its FMUs built in its own
``fmus/build``), interleaved with the current tree's runs, and prints its table after ours.

Run: ``.venv/bin/python benchmarks/scale.py [--repeat 3] [--durations 10,100,1000] [--before SRC]``
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from _systems import fmu_steps, load, n_robot_scenario

from wmr_fmu import fmubuild
from wmr_fmu.master import Master, Observer, load_system


def current_rss_mb() -> float:
    """Resident set size of this process now (Linux ``/proc/self/statm``)."""
    with open("/proc/self/statm", encoding="ascii") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


class RssSampler(threading.Thread):
    """Samples the current RSS every ``interval`` s while a run goes on (the GIL is released
    while it sleeps; one sample costs a few µs)."""

    def __init__(self, interval: float = 0.25) -> None:
        super().__init__(daemon=True)
        self.interval = interval
        self.samples: list[float] = []
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.wait(self.interval):
            self.samples.append(current_rss_mb())


class DecileTimer(Observer):
    """Wraps ``fmi2DoStep`` only and notes the wall clock at every tenth of a run's doStep calls:
    the second half of a run can be compared with the first (same cost = linear in time), and
    the fastest tenth is the figure least disturbed by other load on a shared machine (a tenth
    that was preempted only gets slower). Costs one counter increment per doStep."""

    def __init__(self, total: int) -> None:
        self.total = total
        self.count = 0
        self.marks: list[float] = []
        self.next_mark = 1

    def wrap_call(self, instance: str, function: str, fn: Any) -> Any:
        if function != "fmi2DoStep":
            return fn
        clock = time.perf_counter

        def wrapped(*args: Any) -> int:
            if self.count == 0:
                self.marks.append(clock())
            status = fn(*args)
            self.count += 1
            if self.count * 10 >= self.next_mark * self.total:
                self.marks.append(clock())
                self.next_mark += 1
            return status

        return wrapped

    def tenths(self) -> list[float]:
        return [b - a for a, b in zip(self.marks, self.marks[1:], strict=False)]


def child(spec: dict) -> dict:
    """One run in this process; returns its figures."""
    with tempfile.TemporaryDirectory(prefix="wmr_bench_scale_") as tmp:
        if spec["robots"]:
            sc = n_robot_scenario(spec["scenario"], spec["robots"], Path(tmp), spec["stop"])
        else:
            sc = load(spec["scenario"], str(spec["stop"]))
        rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        sampler = RssSampler()
        sampler.start()
        deciles = DecileTimer(fmu_steps(sc))
        result = Master(load_system(sc), Path(tmp) / "out", progress=False,
                        observers=[deciles]).run()
        sampler.stop.set()
        sampler.join()
        size = result.csv_path.stat().st_size
        meta = result.meta
    return {
        "stepping": meta["stepping_wall_time_s"], "wall": meta["wall_time_s"],
        "fmu_steps": fmu_steps(sc), "rows": meta["rows"], "csv_bytes": size,
        "instances": len(sc.instances), "status": meta["status"],
        "maxrss_kb_before_run": rss_before,
        "maxrss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
        "tenths_s": deciles.tenths(),
        # current RSS at 1/4, 1/2, 3/4 and the end of the run (flat = no growth with time)
        "rss_quarters_mb": [sampler.samples[min(len(sampler.samples) - 1,
                                                 (len(sampler.samples) * q) // 4)]
                            for q in (1, 2, 3, 4)] if sampler.samples else [],
    }


def spawn(spec: dict, src: Path | None = None) -> dict:
    env = None if src is None else {**os.environ, "PYTHONPATH": str(src)}
    done = subprocess.run([sys.executable, __file__, "--child", json.dumps(spec)],
                          capture_output=True, text=True, check=False, env=env)
    if done.returncode != 0:
        raise RuntimeError(f"run {spec} failed: {done.stderr.strip()[-800:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def table(title: str, specs: list[dict], label: str, repeat: int,
          before: Path | None = None) -> None:
    trees: list[tuple[str, Path | None]] = [("", None)]
    if before is not None:
        trees.append((f" — before: PYTHONPATH={before}", before))
    results: dict[int, list[list[dict]]] = {t: [[] for _ in specs] for t in range(len(trees))}
    for _ in range(repeat):
        for k, spec in enumerate(specs):
            for t, (_, src) in enumerate(trees):  # interleaved: now, before, now, before, ...
                results[t][k].append(spawn(spec, src))
    for t, (name, _) in enumerate(trees):
        print_table(title + name, specs, label, repeat, results[t])


def print_table(title: str, specs: list[dict], label: str, repeat: int,
                results: list[list[dict]]) -> None:
    print(f"\n{title} (median of {repeat}; every run a fresh process)")
    print(f"  {label:>10s} {'FMU steps':>10s} {'stepping s':>11s} {'µs/FMU step':>12s} "
          f"{'whole run s':>12s} {'peak RSS MB':>12s} {'RSS before MB':>14s} {'rows':>8s} "
          f"{'result.csv MB':>14s} {'2nd/1st half':>13s} {'best 1/10':>11s}"
          f"   RSS at 1/4, 1/2, 3/4, end [MB]")
    base = best_base = None
    previous: tuple[int, float] | None = None
    increments: list[str] = []
    for spec, runs in zip(specs, results, strict=True):
        s = statistics.median(r["stepping"] for r in runs)
        w = statistics.median(r["wall"] for r in runs)
        rss = statistics.median(r["maxrss_kb"] for r in runs) / 1024
        before = statistics.median(r["maxrss_kb_before_run"] for r in runs) / 1024
        r0 = runs[0]
        if previous is not None:
            # whole-run time per additional FMU step: load/instantiate/write costs cancel, and
            # CSV chunks formatted inside or after the stepping loop count alike
            increments.append(f"{previous[0]}->{r0['fmu_steps']} FMU steps: "
                              f"{(w - previous[1]) / (r0['fmu_steps'] - previous[0]) * 1e6:.1f}")
        previous = (r0["fmu_steps"], w)
        per = s / r0["fmu_steps"] * 1e6
        base = base or per
        tenths = [t for r in runs for t in r["tenths_s"]]
        best = min(tenths) / (r0["fmu_steps"] / 10) * 1e6 if tenths else float("nan")
        best_base = best_base or best
        halves = statistics.median(sum(r["tenths_s"][5:]) / max(sum(r["tenths_s"][:5]), 1e-12)
                                   for r in runs if len(r["tenths_s"]) == 10)
        key = spec["robots"] or spec["stop"]
        print(f"  {key!s:>10s} {r0['fmu_steps']:10d} {s:11.3f} {per:12.2f} {w:12.3f} "
              f"{rss:12.1f} {before:14.1f} {r0['rows']:8d} {r0['csv_bytes'] / 2**20:14.2f}"
              f" {halves:13.2f} {best:11.2f}"
              f"   {' '.join(f'{x:.1f}' for x in runs[-1]['rss_quarters_mb']) or '-'}"
              f"   (µs/FMU step {per / base:.2f}x the first, best tenth "
              f"{best / best_base:.2f}x)")
    print(f"  whole-run µs per additional FMU step: {'; '.join(increments)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--durations", default="10,100,1000")
    ap.add_argument("--robots", default="1,4,16")
    ap.add_argument("--upcc-stop", type=float, default=20.0)
    ap.add_argument("--tcc-stop", type=float, default=1.0)
    ap.add_argument("--tables", default="duration,upcc-robots,tcc-robots",
                    help="which tables to run (comma-separated)")
    ap.add_argument("--before", type=Path, default=None,
                    help="the src folder of another checkout, run interleaved with this one")
    args = ap.parse_args()
    if args.child is not None:
        print(json.dumps(child(json.loads(args.child))))
        return
    fmubuild.build_all()
    before = args.before.resolve() if args.before is not None else None
    if before is not None:  # its own FMU builds, before anything is timed
        subprocess.run([sys.executable, "-c", "from wmr_fmu.fmubuild import build_all; build_all()"],
                       check=True, env={**os.environ, "PYTHONPATH": str(before)},
                       stdout=subprocess.DEVNULL)
    durations = [float(x) for x in args.durations.split(",")]
    robots = [int(x) for x in args.robots.split(",")]
    tables = set(args.tables.split(","))
    if "duration" in tables:
        table("upcc at its own rates vs simulated duration [s]",
              [{"scenario": "upcc", "stop": d, "robots": 0} for d in durations], "duration",
              args.repeat, before)
    if "upcc-robots" in tables:
        table(f"upcc ({args.upcc_stop:g} s) vs number of robots N in one system",
              [{"scenario": "upcc", "stop": args.upcc_stop, "robots": n} for n in robots], "N",
              args.repeat, before)
    if "tcc-robots" in tables:
        table(f"tcc ({args.tcc_stop:g} s) vs number of robots N in one system",
              [{"scenario": "tcc", "stop": args.tcc_stop, "robots": n} for n in robots], "N",
              args.repeat, before)


if __name__ == "__main__":
    main()
