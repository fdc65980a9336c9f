"""``wmr-fmu plot DIR``: PNG figures of a run (image error, trajectories, commands, estimates)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import WmrFmuError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plot",
        help="plot a run directory (result.csv) like the paper's Figures 2 and 3",
        description="Writes image_error.png, image_trajectory.png, commands.png, "
        "image_velocity_error.png (AVSDC), estimates.png and floor_path.png.",
    )
    p.add_argument("run_dir", type=Path, metavar="DIR", help="folder with result.csv")
    p.add_argument("--out", type=Path, default=None, help="where to write PNGs (default: DIR)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..plots import make_plots

    written = make_plots(args.run_dir, args.out)
    if not written:
        raise WmrFmuError(f"{args.run_dir / 'result.csv'}: none of the plotted signals is recorded")
    print(f"plot: wrote {len(written)} figures: " + ", ".join(str(p) for p in written))
    return 0
