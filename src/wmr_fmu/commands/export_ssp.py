"""``wmr-fmu export-ssp SCENARIO -o FILE.ssp``: a scenario as a standard SSP 1.0 archive."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..scenario import Scenario


def add_scenario_arguments(p: argparse.ArgumentParser) -> None:
    """SCENARIO plus the ``--stop-time`` / ``--set`` overrides of ``wmr-fmu run``."""
    p.add_argument("scenario", metavar="SCENARIO",
                   help="scenario file (TOML) or the name of a shipped one, e.g. upcc")
    p.add_argument("--stop-time", default=None, metavar="T", help="override the stop time [s]")
    p.add_argument("--set", dest="sets", action="append", default=[],
                   metavar="INSTANCE.PARAM=VALUE", help="override a parameter (repeatable)")


def load_with_overrides(args: argparse.Namespace) -> Scenario:
    from ..scenario import load_scenario, with_overrides
    from .run import find_scenario

    scenario = load_scenario(find_scenario(args.scenario))
    if args.sets or args.stop_time is not None:
        scenario = with_overrides(scenario, args.sets, args.stop_time)
    if getattr(args, "fmi", None) is not None:  # export-ssp --fmi 3: FMI 3.0 components
        from dataclasses import replace

        scenario = replace(scenario, fmi=args.fmi)
    return scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export-ssp",
        help="write a scenario as an SSP 1.0 archive (.ssp) for libcosim, OMSimulator, FMPy ...",
        description="Write FILE.ssp: SystemStructure.ssd (valid SSP 1.0) with the FMUs under "
        "resources/, parameter values as .ssv ParameterBindings, connections, start/stop time and "
        "the step sizes as osp:FixedStepAlgorithm / osp:StepSizeHint (libcosim), "
        "oms:SimulationInformation (OMSimulator) and wmr annotations (exact round trip). "
        "Our FMUs are built when missing.",
    )
    add_scenario_arguments(p)
    p.add_argument("-o", "--output", type=Path, required=True, metavar="FILE.ssp",
                   help="the archive to write")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=None,
                   help="FMI version of the components that are our FMUs by name (as for "
                   "wmr-fmu run --fmi; default: the scenario's fmi, else 2)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..ssp import export_ssp

    scenario = load_with_overrides(args)
    path = export_ssp(scenario, args.output)
    print(f"export-ssp {scenario.name}: wrote {path} ({len(scenario.instances)} components, "
          f"{len(scenario.connections)} connections)")
    return 0
