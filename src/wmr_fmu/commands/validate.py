"""``wmr-fmu validate [FMU ...]``: ``fmpy validate`` plus the project's metadata rules."""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import fmubuild
from ..archive_safety import read_model_description as checked_model_description
from ..errors import WmrFmuError


def resolve_fmu(text: str, build_dir: Path | None = None) -> Path:
    """A path to an .fmu, or the name of one of ours (looked up in the build directory)."""
    if text in fmubuild.FMU_NAMES:
        path = (build_dir or fmubuild.DEFAULT_BUILD_DIR) / f"{text}.fmu"
        if not path.is_file():
            raise WmrFmuError(f"FMU {text}: {path} does not exist; run 'wmr-fmu build' first")
        return path
    from .. import fmubuild3

    if text in fmubuild3.ME_FMUS:  # WmrPlantME: FMI 3.0 only, in the build directory's fmi3/
        path = (build_dir / fmubuild3.SUBDIR if build_dir else fmubuild3.DEFAULT_BUILD_DIR) / (
            f"{text}.fmu")
        if not path.is_file():
            raise WmrFmuError(f"FMU {text}: {path} does not exist; run 'wmr-fmu build --fmi 3' "
                              "first")
        return path
    path = Path(text)
    if not path.is_file():
        raise WmrFmuError(
            f"FMU '{text}': no such file and not one of ours "
            f"({', '.join(fmubuild3.FMU_NAMES)})"
        )
    return path


def metadata_problems(path: Path) -> list[str]:
    """Project rules beyond the FMI schema: descriptions everywhere, units on every Real."""
    from fmpy import read_model_description  # (FMPy on first use: the CLI imports every command)

    md = read_model_description(str(path))
    problems = []
    for var in md.modelVariables:
        if not var.description:
            problems.append(f"variable {var.name!r} has no description")
        if var.type in ("Real", "Float64") and not (
                var.unit or (var.declaredType and var.declaredType.unit)):
            problems.append(f"{var.type} variable {var.name!r} has no unit")
    if md.fmiVersion not in ("2.0", "3.0"):  # what wmr-fmu run would refuse
        problems.append(f"fmiVersion {md.fmiVersion}: wmr-fmu runs FMI 2.0 and 3.0 FMUs only")
    interface = md.coSimulation or md.modelExchange  # FMI 3.0 WmrPlantME: model exchange
    if interface is None or (md.coSimulation is None and md.fmiVersion != "3.0"):
        problems.append("not a co-simulation FMU")
    elif not interface.canGetAndSetFMUstate:
        problems.append("canGetAndSetFMUstate is not declared")
    return problems


def validate_one(path: Path) -> list[str]:
    checked_model_description(path)  # hostile archives refused before fmpy opens it (bounded)
    from fmpy.validation import validate_fmu

    problems = list(validate_fmu(str(path)))
    if not problems:  # the metadata checks need a readable model description
        problems += metadata_problems(path)
    return problems


def run(args: argparse.Namespace) -> int:
    targets = args.fmus or list(fmubuild.FMU_NAMES)
    failed = 0
    for text in targets:
        path = resolve_fmu(text, args.dir)
        problems = validate_one(path)
        if problems:
            failed += 1
            print(f"{path}: {len(problems)} problem(s)")
            for problem in problems:
                print(f"  - {problem}")
        else:
            print(f"{path}: no problems found")
    if failed:
        raise WmrFmuError(f"{failed} of {len(targets)} FMU(s) have problems")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "validate",
        help="validate FMUs (fmpy validate + units/descriptions/state rules)",
        description="Run FMPy's validation (schema, ModelStructure, start values, "
        "causality/variability, units) and check that every variable has a description, "
        "every Real a unit and that FMU state is supported. Default: all our built FMUs.",
    )
    p.add_argument("fmus", nargs="*", metavar="FMU",
                   help="FMU file or one of our FMU names (default: all of ours)")
    p.add_argument("--dir", type=Path, default=None,
                   help=f"where our FMUs are built (default: {fmubuild.DEFAULT_BUILD_DIR})")
    p.set_defaults(func=run)
