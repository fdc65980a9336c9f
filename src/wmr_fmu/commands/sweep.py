"""``wmr-fmu sweep FILE``: run a parameter sweep / Monte Carlo study on Dask."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help="run a sweep file (grid and random parameters) on a Dask cluster",
        description="Run every co-simulation of a sweep file in Dask worker processes (a local "
        "cluster by default, or a running scheduler) and append one row per run to "
        "DIR/runs.csv as it finishes. A failed run is recorded with its status; --resume runs "
        "only the runs not yet in DIR/runs.csv.",
    )
    p.add_argument("sweep", metavar="FILE", type=Path, help="sweep file (TOML)")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default: results/sweeps/<sweep name>)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes of the local cluster (default: one per core)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="use a running Dask scheduler, e.g. tcp://10.0.0.5:8786, instead of a "
                   "local cluster")
    p.add_argument("--resume", action="store_true",
                   help="continue the sweep in DIR: run only what is missing")
    p.add_argument("--series", action="store_true",
                   help="also keep every run's time series in DIR/series/run-NNNNNN.csv")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..stop import Interrupted, StopRequest, handle_signals
    from ..sweep import load_sweep, run_sweep

    if not getattr(args, "verbose", False):
        for name in ("distributed", "bokeh", "tornado"):
            logging.getLogger(name).setLevel(logging.WARNING)
    # Ctrl-C and SIGTERM stop the sweep between runs: finished rows kept, cluster shut down
    stop = StopRequest()
    with handle_signals(stop):
        sweep = load_sweep(args.sweep)
        out = args.out if args.out is not None else Path("results") / "sweeps" / sweep.name
        summary = run_sweep(sweep, out, workers=args.workers, scheduler=args.scheduler,
                            resume=args.resume, series=True if args.series else None,
                            progress=not args.no_progress, stop=stop)
    if stop.requested:
        done = summary.already_done + summary.ran
        raise Interrupted(stop.signum, (
            f"{done} of {summary.total} runs in {out / 'runs.csv'} ({summary.ran} this time"
            + (f", {summary.cancelled} in flight cancelled" if summary.cancelled else "")
            + (f"); rerun with --resume for the other {summary.total - done}"
               if done < summary.total else "); none missing")
        ))
    statuses = ", ".join(f"{n} {s}" for s, n in sorted(summary.statuses.items())) or "nothing"
    rate = summary.ran / summary.wall_time_s if summary.wall_time_s > 0 else 0.0
    print(f"sweep {sweep.name}: {summary.total} runs, {summary.already_done} already done, ran "
          f"{summary.ran} ({statuses}) in {summary.wall_time_s:.1f} s ({rate:.2f} runs/s); "
          f"wrote {out / 'runs.csv'}")
    return 0
