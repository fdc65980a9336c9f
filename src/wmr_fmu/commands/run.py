"""``wmr-fmu run SCENARIO``: co-simulate a scenario file, write CSV, meta and plots."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import WmrFmuError
from ..scenario import SCENARIO_DIR  # the shipped scenarios (``wmr-fmu run upcc``)

if TYPE_CHECKING:
    from ..stop import StopRequest


def find_scenario(text: str) -> Path:
    """A scenario path, or the name of a shipped scenario."""
    p = Path(text)
    if p.is_file() or p.suffix == ".toml" or "/" in text:
        return p
    for base in (Path.cwd() / "scenarios", SCENARIO_DIR):
        candidate = base / f"{text}.toml"
        if candidate.is_file():
            return candidate
    shipped = sorted(q.stem for q in SCENARIO_DIR.glob("*.toml"))
    raise WmrFmuError(
        f"scenario '{text}': no such file and no shipped scenario of that name "
        f"(shipped: {', '.join(shipped) or 'none'})"
    )


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="co-simulate a scenario with the multi-rate master (CSV, meta.json, plots)",
        description="Load the scenario's FMUs (ours are built when missing), check every "
        "connection, initialise, step on an integer time base and write OUT/result.csv, "
        "OUT/meta.json and PNG plots.",
    )
    p.add_argument("scenario", metavar="SCENARIO",
                   help="scenario file (TOML), an SSP archive (.ssp) or the name of a shipped "
                   "scenario, e.g. upcc")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default: results/<scenario name>)")
    p.add_argument("--stop-time", default=None, metavar="T", help="override the stop time [s]")
    p.add_argument("--set", dest="sets", action="append", default=[],
                   metavar="INSTANCE.PARAM=VALUE", help="override a parameter (repeatable)")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=None,
                   help="FMI version of the instances that name one of our FMUs and have no "
                   "fmi key of their own (default: the scenario's fmi, else 2)")
    p.add_argument("--no-plots", action="store_true", help="do not write the PNG plots")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--step-timeout", type=float, default=None, metavar="S",
                   help="end the run (exit code 3, results and meta.json written) when one FMU "
                   "call does not return within S seconds of wall clock (default: no timeout)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..stop import StopRequest, handle_signals

    # Ctrl-C and SIGTERM request a stop that the master sees between communication points
    # (never raised inside an FMU call; see wmr_fmu.stop)
    stop = StopRequest()
    with handle_signals(stop):
        return _run(args, stop)


def _run(args: argparse.Namespace, stop: StopRequest) -> int:
    from ..master import run_scenario
    from ..scenario import load_scenario, with_overrides
    from ..stop import Interrupted

    # wmr_fmu.ssp.is_ssp_path, without importing the SSP code (and lxml) for a TOML scenario
    if str(args.scenario).lower().endswith(".ssp"):
        from ..ssp import load_ssp  # SSP archives (wmr_fmu.ssp, issue 5)

        scenario = load_ssp(args.scenario)
    else:
        scenario = load_scenario(find_scenario(args.scenario))
    if args.sets or args.stop_time is not None:
        scenario = with_overrides(scenario, args.sets, args.stop_time)
    if args.fmi is not None:  # the whole scenario's FMI version (docs/scenarios.md)
        from dataclasses import replace

        scenario = replace(scenario, fmi=args.fmi)
        if not any(not s.fmu_is_path and s.fmi is None for s in scenario.instances.values()):
            import logging

            logging.getLogger("wmr_fmu.run").warning(
                "--fmi %d has no effect on %s: it picks the version of our FMUs named without "
                "an fmi key of their own, and every instance here is an FMU file or has its own "
                "fmi key (an FMU file is what it is; for an SSP archive: export-ssp --fmi %d)",
                args.fmi, args.scenario, args.fmi)
    out = args.out if args.out is not None else Path("results") / scenario.name
    if args.step_timeout is not None:
        from ..watchdog import run_with_watchdog  # per-call timeout (wmr_fmu.watchdog, issue 8)

        if not args.step_timeout > 0:
            raise WmrFmuError(f"--step-timeout must be > 0 s, got {args.step_timeout!r}")
        result = run_with_watchdog(scenario, out, args.step_timeout, progress=not args.no_progress,
                                   stop=stop)
    else:
        result = run_scenario(scenario, out, progress=not args.no_progress, stop=stop)
    meta = result.meta
    if stop.requested:  # the signal came after the last communication point: nothing is missing
        raise Interrupted(stop.signum, f"after the run had completed (status {meta['status']}, "
                          f"{meta['rows']} rows in {result.csv_path}); no plots written")
    plots = []
    if not args.no_plots:
        from ..outdir import OutputError, run_folder
        from ..plots import make_plots

        try:
            with run_folder(out):  # a run started into the folder meanwhile: refused, not mixed
                plots = make_plots(out)
        except OutputError as exc:
            raise OutputError(f"{exc} (the run itself: {meta['status']}, {meta['rows']} rows in "
                              f"{result.csv_path}; plots not all written)") from None
    rtf = meta["real_time_factor"]
    print(
        f"run {scenario.name}: {meta['status']}, {meta['rows']} rows to t = "
        f"{meta['simulated_until']:g} s in {meta['wall_time_s']:.2f} s "
        f"({rtf:.0f}x real time while stepping); wrote {result.csv_path}, {result.meta_path}"
        + (f" and {len(plots)} plots" if plots else "")
    )
    return 0
