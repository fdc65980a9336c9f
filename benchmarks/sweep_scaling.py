"""Sweep scaling: runs per second for 1 and 2 worker processes on the same 40-run sweep.

    .venv/bin/python benchmarks/sweep_scaling.py [--runs 40] [--stop-time 20]

The sweep is the shipped UPCC loop (``scenarios/upcc.toml``) with random per-element initial
estimates. Each configuration runs on a fresh LocalCluster; the cluster start-up is excluded from
the rate (it is paid once per sweep, not per run), the first run of every worker (imports, FMU
extraction) is included. Prints runs/s for 1 and 2 workers, their ratio (target ≥ 1.8× on this
2-core machine) and the per-run overhead: (wall time × workers / runs) − mean stepping time of a
run, as a fraction of a run's wall time (target ≤ 10 %). Overhead = scheduling, FMU load and
instantiation, result CSV write/read, metrics and the runs.csv append. Then the same runs in 1 and
2 plain processes without Dask: the speed-up this machine allows at all (two co-simulations
running at once slow each other down here, Dask or not).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from wmr_fmu.sweep import load_sweep, read_runs, run_sweep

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


def measure(sweep_path: Path, workers: int, out: Path) -> tuple[float, list[dict]]:
    from distributed import Client, LocalCluster

    # warm the cluster up outside the timed region: start-up is per sweep, not per run
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=None, host="127.0.0.1") as cluster, Client(cluster) as c:
        c.wait_for_workers(workers)
        address = cluster.scheduler_address
        t0 = time.perf_counter()
        summary = run_sweep(load_sweep(sweep_path), out, scheduler=address, progress=False)
        wall = time.perf_counter() - t0
    _, rows = read_runs(out)
    assert summary.ran == len(rows), summary
    return wall, rows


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


def plain_processes(sweep_path: Path, workers: int) -> tuple[float, float]:
    """The same runs in plain processes (multiprocessing, no Dask): the machine's own ceiling."""
    import multiprocessing as mp
    from dataclasses import replace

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
    return len(tasks) / wall, statistics.mean(stepping)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--stop-time", type=float, default=20.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        sweep_path = Path(tmp) / "scaling.toml"
        sweep_path.write_text(SWEEP.format(base=ROOT / "scenarios" / "upcc.toml",
                                           stop=args.stop_time, runs=args.runs), encoding="utf-8")
        results = {}
        for workers in (1, 2):
            wall, rows = measure(sweep_path, workers, Path(tmp) / f"w{workers}")
            run_wall = statistics.mean(r["wall_time_s"] for r in rows)
            stepping = statistics.mean(r["stepping_wall_time_s"] for r in rows)
            per_run = wall * workers / len(rows)
            results[workers] = len(rows) / wall
            print(f"{workers} worker(s): {len(rows)} runs in {wall:.1f} s = {results[workers]:.2f} "
                  f"runs/s; a run: {run_wall:.3f} s wall, {stepping:.3f} s stepping; per-run "
                  f"overhead {per_run - stepping:.3f} s = {(per_run - stepping) / per_run:.1%} of "
                  f"a run's wall time")
        print(f"speed-up 2 vs 1 worker: {results[2] / results[1]:.2f}x (target >= 1.8x)")
        plain = {w: plain_processes(sweep_path, w) for w in (1, 2)}
        for w, (rate, stepping) in plain.items():
            print(f"ceiling, {w} plain process(es) without Dask (warm): {rate:.2f} runs/s, "
                  f"stepping {stepping:.3f} s per run")
        print(f"ceiling speed-up 2 vs 1 plain process: {plain[2][0] / plain[1][0]:.2f}x")


if __name__ == "__main__":
    main()
