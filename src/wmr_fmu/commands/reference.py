"""``wmr-fmu reference NAME --out DIR [--sampled]``: the monolithic reference simulations.

Continuous (default): the paper's closed loop in continuous time (solve_ivp). ``--sampled``: the
shipped scenario NAME (or a scenario file) as a sampled-data loop at its own rates, without FMI
(``wmr_fmu.sampled``).
"""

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
                   "(.toml) of our FMUs; with --sampled any shipped scenario name or scenario file")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--stop-time", type=float, default=None, help="override the stop time [s]")
    p.add_argument("--output-interval", type=float, default=None, help="output grid step [s]")
    p.add_argument("--rtol", type=float, default=1e-9, help="solve_ivp relative tolerance")
    p.add_argument("--atol", type=float, default=1e-9, help="solve_ivp absolute tolerance")
    p.add_argument("--sampled", action="store_true",
                   help="sampled-data reference: the scenario's camera and controller sampled and "
                   "held at its rates, the plant integrated between samples, one program, no FMI")
    p.add_argument("--plant-refine", type=int, default=1, metavar="N",
                   help="with --sampled: N times the plant's RK4 sub-steps (default 1 = the "
                   "plant FMU's own integration)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..reference import get_scenario, simulate, write_result

    if args.stop_time is not None and not args.stop_time > 0:
        raise WmrFmuError(f"--stop-time must be > 0, got {args.stop_time!r}")
    if args.sampled:
        return _run_sampled(args)
    if args.plant_refine != 1:
        raise WmrFmuError("--plant-refine needs --sampled")
    result = simulate(get_scenario(args.name), stop_time=args.stop_time,
                      output_interval=args.output_interval, rtol=args.rtol, atol=args.atol)
    summary = write_result(result, args.out)
    return _report(f"reference {args.name}", summary, len(result.time), args.out)


def _run_sampled(args: argparse.Namespace) -> int:
    from ..reference import summarize_columns, write_csv_atomic, write_json_atomic
    from ..sampled import simulate_sampled
    from ..scenario import load_scenario, with_overrides
    from .run import find_scenario

    if args.plant_refine < 1:
        raise WmrFmuError(f"--plant-refine must be >= 1, got {args.plant_refine!r}")
    if args.output_interval is not None or args.rtol != 1e-9 or args.atol != 1e-9:
        raise WmrFmuError("--output-interval, --rtol and --atol are for the continuous reference; "
                          "the sampled one writes the scenario's output interval")
    scenario = load_scenario(find_scenario(args.name))
    if args.stop_time is not None:
        scenario = with_overrides(scenario, stop_time=repr(args.stop_time))
    result = simulate_sampled(scenario, plant_refine=args.plant_refine)
    out = args.out
    write_csv_atomic(out / "result.csv", result.time, result.columns)
    controller = scenario.instances["controller"].fmu
    summary = summarize_columns(scenario.name, scenario.description, controller, result.status,
                                result.message, result.time, result.columns)
    summary["kind"] = "sampled"
    summary.update(result.meta)
    write_json_atomic(out / "summary.json", summary)
    return _report(f"sampled reference {scenario.name}", summary, len(result.time), out)


def _report(label: str, summary: dict, points: int, out: Path) -> int:
    """The command's lines for a written reference; exit 1 if it did not run to the end."""
    settle = summary["settling_time_1px"]
    print(f"{label}: status {summary['status']}, {points} points, "
          f"|Δy| < 1 px from t = {settle if settle is not None else 'never'} s; "
          f"wrote {out / 'result.csv'} and {out / 'summary.json'}")
    if summary["status"] != "ok":
        print(f"{label}: {summary['message']}")
        return 1
    return 0
