"""``wmr-fmu reference NAME --out DIR``: the monolithic ground-truth simulation."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import WmrFmuError


def register(sub: argparse._SubParsersAction) -> None:
    from ..reference_cases import REFERENCE_CASES

    p = sub.add_parser(
        "reference",
        help="run the monolithic reference simulation (solve_ivp) of a paper scenario",
        description="Monolithic closed loop with scipy solve_ivp, its experiment read from the "
        "scenario file (scenarios/NAME.toml, as wmr-fmu run NAME); writes DIR/result.csv and "
        "DIR/summary.json. Scenarios: "
        + ", ".join(f"{k} ({v.description})" for k, v in REFERENCE_CASES.items()),
    )
    p.add_argument("name", metavar="NAME",
                   help="scenario: " + ", ".join(REFERENCE_CASES) + ", or a scenario file "
                   "(.toml) of our FMUs")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--stop-time", type=float, default=None, help="override the stop time [s]")
    p.add_argument("--output-interval", type=float, default=None, help="output grid step [s]")
    p.add_argument("--rtol", type=float, default=1e-9, help="solve_ivp relative tolerance")
    p.add_argument("--atol", type=float, default=1e-9, help="solve_ivp absolute tolerance")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..reference import get_scenario, simulate, write_result

    if args.stop_time is not None and not args.stop_time > 0:
        raise WmrFmuError(f"--stop-time must be > 0, got {args.stop_time!r}")
    result = simulate(get_scenario(args.name), stop_time=args.stop_time,
                      output_interval=args.output_interval, rtol=args.rtol, atol=args.atol)
    summary = write_result(result, args.out)
    settle = summary["settling_time_1px"]
    print(f"reference {args.name}: status {result.status}, {len(result.time)} points, "
          f"|Δy| < 1 px from t = {settle if settle is not None else 'never'} s; "
          f"wrote {args.out / 'result.csv'} and {args.out / 'summary.json'}")
    if result.status != "ok":
        print(f"reference {args.name}: {result.message}")
        return 1
    return 0
