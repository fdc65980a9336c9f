"""Sweep scaling: runs per second for 1 and 2 worker processes on the same 40-run sweep.

    .venv/bin/python benchmarks/sweep_scaling.py [--runs 40] [--stop-time 20] [--repeat 3]
                                                 [--before /tmp/old/src]

The sweep is the shipped UPCC loop (``scenarios/upcc.toml``) with random per-element initial
estimates. Each measurement is a fresh process running the sweep on a fresh LocalCluster; the
cluster start-up is excluded from the rate (it is paid once per sweep, not per run), the first
run of every worker (imports, FMU extraction, first instantiation) is included. Printed, as
medians over ``--repeat`` repetitions interleaved (1 worker, 2 workers; with ``--before`` the
other tree's measurement next to each, in alternating order):

* in one process, the runs one after another as a worker runs them (no Dask): the time a run
  spends outside its stepping loop (median over the runs after the first);
* runs/s for 1 and 2 workers and their ratio (target ≥ 1.8× on this 2-core machine), the
  median of the per-repetition ratios;
* the per-run overhead: (sweep wall time × workers / runs) − mean stepping time of a run, as a
  fraction of the former (target ≤ 10 %): scheduling, FMU load and instantiation, metrics and
  the ``runs.csv`` append; split into the part inside the worker's run (a run's wall time −
  its stepping: loading the system, instantiating or resetting, initialising, releasing,
  metrics) and the rest (Dask, the client, the first run's imports);
* the same runs in 1 and 2 plain processes without Dask (``multiprocessing``, warm: imports
  and extraction before the clock starts): the speed-up this machine allows at all (two
  co-simulations running at once slow each other down here, Dask or not).

``--before SRC`` measures every configuration also with ``PYTHONPATH=SRC`` (the ``src`` folder
of another checkout, e.g. ``git archive <commit> | tar -x -C /tmp/old``; its own FMU builds in
its ``fmus/build``, its own ``scenarios/upcc.toml``), so both trees' figures come from one run.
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

ROOT = Path(__file__).resolve().parents[1]
SWEEP = '''
name = "scaling"
base = "{base}"
stop_time = {stop}
samples = {runs}
seed = 99
[random]
"estimates.factors_a" = {{ distribution = "uniform", low = 0.7, high = 1.2, size = 8 }}
"estimates.factors_b" = {{ distribution = "uniform", low = 0.7, high = 1.2, size = 5 }}
'''


def measure(sweep_path: Path, workers: int, out: Path) -> dict:
    """The sweep on a warm local cluster (start-up not timed)."""
    from distributed import Client, LocalCluster

    from wmr_fmu.sweep import load_sweep, read_runs, run_sweep

    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=None, host="127.0.0.1") as cluster, Client(cluster) as c:
        c.wait_for_workers(workers)
        address = cluster.scheduler_address
        t0 = time.perf_counter()
        summary = run_sweep(load_sweep(sweep_path), out, scheduler=address, progress=False)
        wall = time.perf_counter() - t0
    _, rows = read_runs(out)
    assert summary.ran == len(rows), summary
    assert all(r["status"] == "ok" for r in rows), [r["message"] for r in rows]
    return {"wall": wall, "runs": len(rows),
            "run_wall": statistics.mean(r["wall_time_s"] for r in rows),
            "stepping": statistics.mean(r["stepping_wall_time_s"] for r in rows)}


_POOL_STATE: dict = {}


def _pool_init(bundle_bytes: dict[str, bytes]) -> None:
    from wmr_fmu.sweep.worker import FmuBundle

    bundle = FmuBundle(bundle_bytes)
    bundle.setup()
    _POOL_STATE["bundle"] = bundle
    import atexit

    atexit.register(bundle.teardown)


def _pool_run(args: tuple) -> float:
    from wmr_fmu.sweep.worker import execute_run

    run, limits = args
    bundle = _POOL_STATE["bundle"]
    out = execute_run(run, limits, bundle, False)
    return out.stepping_wall_time_s


def plain_processes(sweep_path: Path, workers: int) -> dict:
    """The same runs in plain processes (multiprocessing, no Dask): the machine's own ceiling."""
    import multiprocessing as mp
    from dataclasses import replace

    from wmr_fmu.sweep import load_sweep
    from wmr_fmu.sweep.driver import _collect_fmus, _with_bundle_names

    sweep = load_sweep(sweep_path)
    runs = [sweep.run(i) for i in range(sweep.size)]
    bundle_bytes, by_text = _collect_fmus(sweep, runs)
    tasks = [(replace(r, scenario=_with_bundle_names(r.scenario, by_text)), sweep.limits)
             for r in runs]
    ctx = mp.get_context("spawn")
    with ctx.Pool(workers, initializer=_pool_init, initargs=(bundle_bytes,)) as pool:
        pool.map(_pool_run, tasks[:workers], chunksize=1)  # warm up: imports, extraction
        t0 = time.perf_counter()
        stepping = pool.map(_pool_run, tasks, chunksize=1)
        wall = time.perf_counter() - t0
    return {"rate": len(tasks) / wall, "stepping": statistics.mean(stepping)}


def in_process(sweep_path: Path) -> dict:
    """The runs one after another in this process (``execute_run``, as a worker runs them), after
    one warm-up run: the per-run cost outside stepping without Dask or other processes."""
    from dataclasses import replace

    from wmr_fmu.sweep import load_sweep
    from wmr_fmu.sweep.driver import _collect_fmus, _with_bundle_names
    from wmr_fmu.sweep.worker import FmuBundle, execute_run

    sweep = load_sweep(sweep_path)
    runs = [sweep.run(i) for i in range(sweep.size)]
    bundle_bytes, by_text = _collect_fmus(sweep, runs)
    bundle = FmuBundle(bundle_bytes)
    bundle.setup()
    outside, share = [], []
    try:
        for k, run in enumerate(runs):
            out = execute_run(replace(run, scenario=_with_bundle_names(run.scenario, by_text)),
                              sweep.limits, bundle, False)
            if k:  # the first run imports and extracts
                outside.append(out.wall_time_s - out.stepping_wall_time_s)
                share.append(outside[-1] / out.wall_time_s)
    finally:
        bundle.teardown()
    return {"outside": statistics.median(outside), "share": statistics.median(share)}


def child(spec: dict) -> dict:
    with tempfile.TemporaryDirectory(prefix="wmr_bench_sweep_") as tmp:
        sweep_path = Path(tmp) / "scaling.toml"
        sweep_path.write_text(SWEEP.format(base=spec["base"], stop=spec["stop"],
                                           runs=spec["runs"]), encoding="utf-8")
        if spec["kind"] == "inproc":
            return in_process(sweep_path)
        if spec["kind"] == "plain":
            return plain_processes(sweep_path, spec["workers"])
        return measure(sweep_path, spec["workers"], Path(tmp) / "out")


def spawn(spec: dict, src: Path | None) -> dict:
    env = {**os.environ, **({"PYTHONPATH": str(src)} if src is not None else {})}
    done = subprocess.run([sys.executable, __file__, "--child", json.dumps(spec)], env=env,
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{spec} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--stop-time", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--before", type=Path, default=None,
                    help="the src folder of another checkout, measured interleaved with this one")
    ap.add_argument("--no-ceiling", action="store_true", help="skip the plain-process runs")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        print(json.dumps(child(json.loads(args.child))))
        return
    trees: list[tuple[str, Path | None]] = [("now", None)]
    if args.before is not None:
        before = args.before.resolve()
        trees.append((f"before ({before})", before))
        subprocess.run([sys.executable, "-c", "from wmr_fmu.fmubuild import build_all; "
                        "build_all()"], check=True, env={**os.environ, "PYTHONPATH": str(before)},
                       stdout=subprocess.DEVNULL)
    from wmr_fmu import fmubuild

    fmubuild.build_all()

    def spec(kind: str, workers: int, src: Path | None) -> dict:
        root = src.parent if src is not None else ROOT
        return {"kind": kind, "workers": workers, "runs": args.runs, "stop": args.stop_time,
                "base": str(root / "scenarios" / "upcc.toml")}

    kinds = ["inproc", "dask"] + ([] if args.no_ceiling else ["plain"])
    res: dict[tuple[str, str, int], list[dict]] = {}
    for rep in range(args.repeat):
        for kind in kinds:
            for workers in ((1,) if kind == "inproc" else (1, 2)):
                order = trees if rep % 2 == 0 else trees[::-1]  # alternate which goes first
                for name, src in order:
                    r = spawn(spec(kind, workers, src), src)
                    res.setdefault((name, kind, workers), []).append(r)
                    print(f"  [{rep + 1}/{args.repeat}] {name}, {kind}, {workers} worker(s): "
                          + ", ".join(f"{k} {v:.3f}" for k, v in r.items()), flush=True)
    med = statistics.median
    print(f"\n{args.runs} runs of upcc ({args.stop_time:g} s), medians of {args.repeat}:")
    summary: dict[str, dict[str, float]] = {}
    for name, _ in trees:
        print(f"\n{name}:")
        ip = res[(name, "inproc", 1)]
        each = ", ".join(f"{r['outside'] * 1e3:.1f}" for r in ip)
        print(f"  in one process, runs one after another: "
              f"{med(r['outside'] for r in ip) * 1e3:.1f} ms per run outside stepping = "
              f"{med(r['share'] for r in ip):.1%} of a run (per repetition {each} ms)")
        rates = {}
        for workers in (1, 2):
            rs = res[(name, "dask", workers)]
            rate = [r["runs"] / r["wall"] for r in rs]
            per_run = [r["wall"] * workers / r["runs"] for r in rs]
            over = [(p - r["stepping"]) / p for p, r in zip(per_run, rs, strict=True)]
            inside = [(r["run_wall"] - r["stepping"]) / p
                      for p, r in zip(per_run, rs, strict=True)]
            rates[workers] = rate
            print(f"  {workers} worker(s): {med(rate):.2f} runs/s; a run "
                  f"{med(r['run_wall'] for r in rs):.3f} s wall, "
                  f"{med(r['stepping'] for r in rs):.3f} s stepping; per-run overhead "
                  f"{med(p - r['stepping'] for p, r in zip(per_run, rs, strict=True)) * 1e3:.1f} ms"
                  f" = {med(over):.1%} (inside the run {med(inside):.1%}, the rest "
                  f"{med(over) - med(inside):.1%}; range {min(over):.1%}–{max(over):.1%})")
            summary.setdefault(name, {})[f"overhead{workers}"] = med(over)
        ratios = [b / a for a, b in zip(rates[1], rates[2], strict=True)]
        print(f"  speed-up 2 vs 1 worker: {med(ratios):.2f}x (per repetition "
              f"{', '.join(f'{x:.2f}' for x in ratios)}; target >= 1.8x)")
        summary[name]["rate1"], summary[name]["rate2"] = med(rates[1]), med(rates[2])
        if "plain" in kinds:
            p1, p2 = res[(name, "plain", 1)], res[(name, "plain", 2)]
            pr = [b["rate"] / a["rate"] for a, b in zip(p1, p2, strict=True)]
            print(f"  ceiling, plain processes without Dask (warm): 1: "
                  f"{med(r['rate'] for r in p1):.2f} runs/s, 2: "
                  f"{med(r['rate'] for r in p2):.2f} runs/s, speed-up {med(pr):.2f}x "
                  f"(per repetition {', '.join(f'{x:.2f}' for x in pr)})")
    if len(trees) == 2:
        now, before = summary[trees[0][0]], summary[trees[1][0]]
        print(f"\nnow / before, runs/s: 1 worker {now['rate1'] / before['rate1']:.2f}x, "
              f"2 workers {now['rate2'] / before['rate2']:.2f}x")


if __name__ == "__main__":
    main()
