"""What recording costs: a upcc run (20 s, default output interval 10 ms, every signal recorded:
2001 rows x 37 columns) with ``result.csv`` written and the same run without any output
(``Master(system, None)``: no recorder, no files), interleaved; recording = the difference.

Printed: median run wall (load + instantiate + initialise + step + write) of each, recording's
share of the run, and µs per row; the same from the minima (steadier on a loaded machine); and
the recorder's own time (its ``append`` per row and ``finish``: formatting, writing, the move
into place, timed around the calls inside the runs with ``result.csv``) as a share of those runs;
and the CPU time of child processes per run with ``result.csv`` (the writer process that formats
and writes the rows while the run steps, ``getrusage(RUSAGE_CHILDREN)``; 0 for a tree without it).
``WMR_FMU_CSV_WRITER=1`` in the environment forces the writer process on (by default it runs only
where a core is free), ``=0`` off; a tree without it ignores the variable.
``--before SRC`` runs the same measurement with ``PYTHONPATH=SRC`` (another checkout's ``src``)
in alternating child processes, so the before and after figures come from one invocation.

``--startup`` instead times the writer process's start: ``posix_spawn`` in the run's process, and
spawn to its first row written (20 starts, medians).

Run: ``.venv/bin/python benchmarks/recording_cost.py [--repeat 9] [--before /tmp/old/src] [--startup]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def measure(repeat: int) -> dict[str, float]:
    from wmr_fmu import fmubuild
    from wmr_fmu.master import Master, load_system
    from wmr_fmu.scenario import load_scenario

    for name in ("WmrPlant", "CameraSensor", "ImageTrajectory", "AvskcController"):
        fmubuild.ensure_built(name)
    scenario_file = HERE.parent / "scenarios" / "upcc.toml"
    walls: dict[str, list[float]] = {"csv": [], "none": []}
    rows = 0
    # the recorder's own time in the runs with result.csv (its append per row, and finish:
    # formatting, writing, the move into place), timed around its calls
    import resource

    from wmr_fmu.master import recorder as rec_module

    inside = [0.0]
    own: list[float] = []
    child_cpu: list[float] = []

    def children() -> float:
        ru = resource.getrusage(resource.RUSAGE_CHILDREN)
        return ru.ru_utime + ru.ru_stime

    timer = time.perf_counter

    def timed(fn):
        def call(*a, **k):
            t = timer()
            try:
                return fn(*a, **k)
            finally:
                inside[0] += timer() - t
        return call

    for name in ("append", "finish"):
        setattr(rec_module.CsvRecorder, name, timed(getattr(rec_module.CsvRecorder, name)))
    with tempfile.TemporaryDirectory(prefix="wmr_bench_rec_") as tmp:
        for r in range(repeat + 1):  # the first round warms up
            for kind in (("csv", "none") if r % 2 == 0 else ("none", "csv")):
                out = Path(tmp) / f"{kind}{r}" if kind == "csv" else None
                inside[0] = 0.0
                c0 = children()
                t0 = time.perf_counter()
                result = Master(load_system(load_scenario(scenario_file)), out,
                                progress=False).run()
                wall = time.perf_counter() - t0
                if r:
                    walls[kind].append(wall)
                    if kind == "csv":
                        own.append(inside[0] / wall)
                        child_cpu.append(children() - c0)
                rows = result.meta.get("rows", rows) if kind == "csv" else rows
    csv, none = statistics.median(walls["csv"]), statistics.median(walls["none"])
    return {"csv": csv, "none": none, "rows": rows, "csv_min": min(walls["csv"]),
            "none_min": min(walls["none"]), "own": statistics.median(own),
            "child_cpu": statistics.median(child_cpu),
            "writer_runs": sum(c > 0.005 for c in child_cpu) / len(child_cpu)}


def startup(n: int = 20) -> None:
    import select

    from wmr_fmu.master.recorder import _Writer

    spawn, first = [], []
    with tempfile.TemporaryDirectory(prefix="wmr_bench_rec_") as tmp:
        for i in range(n + 1):  # the first start warms up
            path = Path(tmp) / f"f{i}"
            path.touch()
            t0 = time.perf_counter()
            w = _Writer.start(38, [])
            t1 = time.perf_counter()
            assert w is not None
            w.send(b"P", os.fsencode(path) + b"\0")
            w.send(b"R", w.pack_row(*([0.5] * 38)), [(0.5,) * 38])
            while w.rows == 0:
                select.select([w._in], [], [])
                w.poll()
            t2 = time.perf_counter()
            w.end()
            if i:
                spawn.append(t1 - t0)
                first.append(t2 - t0)
    print(f"writer process, {n} starts: posix_spawn in the run's process "
          f"{statistics.median(spawn) * 1e3:.2f} ms (min {min(spawn) * 1e3:.2f}); "
          "spawn to its first row written "
          f"{statistics.median(first) * 1e3:.1f} ms (min {min(first) * 1e3:.1f})")


def report(label: str, m: dict[str, float]) -> None:
    rec = m["csv"] - m["none"]
    print(f"  {label:8s} run with result.csv {m['csv']:.3f} s, without output {m['none']:.3f} s: "
          f"recording {rec * 1e3:.1f} ms = {rec / m['csv'] * 100:.1f} % of the run, "
          f"{rec / max(m['rows'], 1) * 1e6:.1f} µs per row ({int(m['rows'])} rows)")
    if "own" in m:
        low = m["csv_min"] - m["none_min"]
        print(f"  {'':8s} minima: {m['csv_min']:.3f} s and {m['none_min']:.3f} s: recording "
              f"{low * 1e3:.1f} ms = {low / m['csv_min'] * 100:.1f} %;  the recorder's own time "
              f"(append + finish, timed inside the run): {m['own'] * 100:.1f} % of the run; "
              f"child processes' CPU {m.get('child_cpu', 0.0) * 1e3:.1f} ms per run "
              f"(runs with a writer process: {m.get('writer_runs', 0.0) * 100:.0f} %)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--before", type=Path, default=None)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--startup", action="store_true", help="time the writer process's start")
    args = ap.parse_args()
    if args.startup:
        startup()
        return
    if args.child:
        print(json.dumps(measure(args.repeat)))
        return
    if args.before is None:
        print("upcc 20 s, median of", args.repeat)
        report("now", measure(args.repeat))
        return
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    runs: dict[str, list[dict[str, float]]] = {"now": [], "before": []}
    for r in range(3):  # alternate the two trees, 3 children each
        for label in (("now", "before") if r % 2 == 0 else ("before", "now")):
            child_env = dict(env)
            if label == "before":
                child_env["PYTHONPATH"] = str(args.before.resolve())
            done = subprocess.run([sys.executable, __file__, "--child", "--repeat",
                                   str(args.repeat)], env=child_env, capture_output=True,
                                  text=True, check=True)
            runs[label].append(json.loads(done.stdout.strip().splitlines()[-1]))
    print(f"upcc 20 s, median over 3 alternating processes x {args.repeat} runs each")
    for label, ms in runs.items():
        report(label, {k: statistics.median(m[k] for m in ms)
                       for k in ("csv", "none", "rows", "own", "child_cpu")}
               | {"writer_runs": statistics.mean(m["writer_runs"] for m in ms)}
               | {k: min(m[k] for m in ms) for k in ("csv_min", "none_min")})


if __name__ == "__main__":
    main()
