"""``wmr-fmu build [--fmi 2|3] [--out DIR] [NAME ...]``: build the FMUs (all by default)."""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import fmubuild


def run(args: argparse.Namespace) -> int:
    names = args.names or None
    built = fmubuild.build_all(args.out, names, fmi=args.fmi)
    stock = "stock pythonfmu binary" if args.fmi == 2 else "stock pythonfmu3 binary"
    for name, path in built.items():
        record = fmubuild.build_record(path) or {}
        shim = "native runtime" if record.get("native_runtime") else stock
        print(f"{name:20s} {path}  ({record.get('source_hash', '?')}, {shim})")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "build",
        help="build the FMI 2.0 (or, with --fmi 3, FMI 3.0) co-simulation FMUs",
        description="Build the FMUs from fmus/*.py with pythonfmu: the model code is bundled "
        "under a unique module name, modelDescription.xml gets units, descriptions and "
        "min/max, and our native FMI runtime is compiled in as the binary. Each .fmu needs "
        "only a Python >= 3.11 (standard library) at run time, which the binary finds itself.",
    )
    p.add_argument("names", nargs="*", metavar="NAME",
                   help=f"FMUs to build (default: all of {', '.join(fmubuild.FMU_NAMES)}; "
                   "with --fmi 3 also WmrPlantME, the plant as a Model Exchange FMU)")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                   help="FMI version: 2 (default) or 3, the FMI 3.0 variants of the same slaves "
                   "(built with pythonfmu3, default directory <build dir>/fmi3)")
    p.add_argument("--out", type=Path, default=None,
                   help=f"output directory (default: {fmubuild.DEFAULT_BUILD_DIR}, "
                   "for --fmi 3 its fmi3/)")
    p.set_defaults(func=run)
