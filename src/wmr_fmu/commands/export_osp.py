"""``wmr-fmu export-osp SCENARIO -o DIR``: OspSystemStructure.xml (libcosim) with the FMUs."""

from __future__ import annotations

import argparse
from pathlib import Path

from .export_ssp import add_scenario_arguments, load_with_overrides


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export-osp",
        help="write a scenario as DIR/OspSystemStructure.xml plus the FMUs (libcosim, cosim CLI)",
        description="Write DIR/OspSystemStructure.xml (Open Simulation Platform format, one "
        "stepSize per simulator, parameters as InitialValues, base step = GCD of the steps) and "
        "copies of the FMUs next to it. Our FMUs are built when missing.",
    )
    add_scenario_arguments(p)
    p.add_argument("-o", "--output", type=Path, required=True, metavar="DIR",
                   help="the folder to write")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=None,
                   help="FMI version of our FMUs by name (as for wmr-fmu run --fmi); libcosim "
                   "reads FMI 2.0 only, so an FMI 3.0 FMU is refused naming it")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..ssp import export_osp

    scenario = load_with_overrides(args)
    path = export_osp(scenario, args.output)
    print(f"export-osp {scenario.name}: wrote {path} and {len(scenario.instances)} simulators' "
          "FMUs")
    return 0
