"""Command-line entry point ``wmr-fmu``.

Every sub-command lives in its own module under :mod:`wmr_fmu.commands`; each module exposes
``register(subparsers)`` which adds its parser and sets ``func`` (called with the parsed args,
returning an exit code). User mistakes raise :class:`wmr_fmu.errors.WmrFmuError` and are printed
as one line on stderr with exit code 2 (control characters in the message escaped).

A closed stdout (``wmr-fmu info X | head -1``, the reader gone) ends any command silently with
exit code 141 — what a shell reports for a tool stopped by SIGPIPE (128 + 13), so
``set -o pipefail`` sees it as usual — without a traceback and without a signal: Python ignores
SIGPIPE, the write fails with EPIPE, and stdout is pointed at /dev/null so that the interpreter's
final flush cannot fail again. Whatever the command had written to files by then is complete.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Sequence

from .errors import WmrFmuError, one_line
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


def _command_module(argv: Sequence[str]) -> str | None:
    """The module of the sub-command ``argv`` names (its first argument that is not an option),
    or ``None`` (no or an unknown command, or the top-level help asked for: every command)."""
    for arg in argv:
        if arg in ("-h", "--help"):
            return None
        if not arg.startswith("-"):
            module = "wmr_fmu.commands." + arg.replace("-", "_")
            return module if module in COMMAND_MODULES else None
    return None


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every sub-command, or (``only``: a module of :data:`COMMAND_MODULES`) of
    that one alone: a run does not import the other commands' modules (≈ 30 ms of start-up:
    listing the reference cases imports the whole model)."""
    parser = argparse.ArgumentParser(
        prog="wmr-fmu",
        description="Visually servoed wheeled mobile robot as FMI 2.0 co-simulation FMUs.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES if only is None else (only,):
        importlib.import_module(name).register(sub)
    return parser


#: Exit code when stdout is a pipe whose reader is gone (128 + SIGPIPE, as a shell reports it).
EXIT_BROKEN_PIPE = 141


def _stdout_closed() -> bool:
    """Whether stdout is a pipe with no reader left (POLLERR on its write end)."""
    try:
        import select

        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & select.POLLERR for _, ev in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # pragma: no cover - no poll() (Windows)
        return True


def main(argv: Sequence[str] | None = None) -> int:
    try:
        return _main(argv)
    except BrokenPipeError:
        if not _stdout_closed():
            print("wmr-fmu: error: broken pipe (a connection closed while writing to it)",
                  file=sys.stderr)
            return 2
        # the reader of stdout went away: stop quietly; point stdout at /dev/null so that the
        # interpreter's flush at exit does not fail again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return EXIT_BROKEN_PIPE


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser(_command_module(sys.argv[1:] if argv is None else argv))
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, or a usage error: flush here, where a pipe error is caught
        sys.stdout.flush()
        raise exc
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()
        return code
    except WmrFmuError as exc:
        print(f"wmr-fmu {args.command}: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except Interrupted as exc:  # SIGINT/SIGTERM in run and sweep (wmr_fmu.stop): 128 + signal
        print(f"wmr-fmu {args.command}: {exc.line()}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"wmr-fmu {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
