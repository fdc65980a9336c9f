"""``wmr-fmu sweep-report DIR``: plots and tables of a finished (or partial) sweep."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep-report",
        help="plots and worst-run table of a sweep's runs.csv",
        description="Write DIR/report/: distributions of the settling time and final error, "
        "error vs each swept parameter, summary.md per grid variant and worst_runs.md.",
    )
    p.add_argument("directory", metavar="DIR", type=Path, help="output folder of `wmr-fmu sweep`")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..sweep.report import make_report

    written = make_report(args.directory)
    print(f"sweep-report: wrote {len(written)} files to {args.directory / 'report'}")
    return 0
