"""Command-line entry point ``wmr-fmu``.

Every sub-command lives in its own module under :mod:`wmr_fmu.commands`; each module exposes
``register(subparsers)`` which adds its parser and sets ``func`` (called with the parsed args,
returning an exit code). User mistakes raise :class:`wmr_fmu.errors.WmrFmuError` and are printed
as one line on stderr with exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from .errors import WmrFmuError
from .stop import Interrupted

#: Sub-command modules, in the order ``wmr-fmu --help`` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "wmr_fmu.commands.reference",
    "wmr_fmu.commands.run",
    "wmr_fmu.commands.plot",
    "wmr_fmu.commands.build",
    "wmr_fmu.commands.validate",
    "wmr_fmu.commands.info",
    "wmr_fmu.commands.sweep",
    "wmr_fmu.commands.sweep_report",
    "wmr_fmu.commands.export_ssp",
    "wmr_fmu.commands.export_osp",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wmr-fmu",
        description="Visually servoed wheeled mobile robot as FMI 2.0 co-simulation FMUs.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args) or 0)
    except WmrFmuError as exc:
        print(f"wmr-fmu {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except Interrupted as exc:  # SIGINT/SIGTERM in run and sweep (wmr_fmu.stop): 128 + signal
        print(f"wmr-fmu {args.command}: {exc.line()}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"wmr-fmu {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
