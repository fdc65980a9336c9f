"""Run an exported system in libcosim (Open Simulation Platform) and write ``result.csv``/``meta.json``.

libcosim is a C++ co-simulation engine (``pip install libcosimpy``); nobody here wrote it. This
module loads an ``.ssp`` archive (or an SSP folder) with libcosim's SSP reader, or an
``OspSystemStructure.xml`` with its OSP reader, observes the outputs with a last-value observer
and records them at every output interval in our CSV format, so the result can be compared with
the master's column by column. ``meta.json`` records the tool and its version beside ours.

libcosim's fixed-step algorithm steps each simulator at a multiple of the base step and transfers
outputs to inputs only at the communication points the source and target share — the Jacobi
scheme of our master (``coupling = "jacobi"``). The row at the start time is not written:
libcosimpy initialises the system inside the first step, so no observation exists before it.

Run it in a separate process (``python -m wmr_fmu.libcosim_run CONFIG --out DIR ...``): a
process that exits while still holding pythonfmu FMU instances can abort, so the execution is
destroyed (every instance freed) before :func:`run_libcosim` returns.
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import platform
import sys
import time
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import replacing
from .errors import WmrFmuError
from .master.recorder import csv_header, format_rows, write_json_atomic
from .master.timebase import exact_seconds, format_seconds

_NS_PER_S = 10**9


class _Version(ctypes.Structure):
    _fields_ = [("major", ctypes.c_int), ("minor", ctypes.c_int), ("patch", ctypes.c_int)]


def libcosim_versions() -> dict[str, str]:
    """Versions of libcosim, libcosimc (the C library libcosimpy wraps) and libcosimpy."""
    from importlib.metadata import version

    from libcosimpy._internal import libcosimc

    lib = libcosimc()
    versions = {"libcosimpy": version("libcosimpy")}
    for name in ("libcosim", "libcosimc"):
        function = getattr(lib, f"cosim_{name}_version")
        function.restype = _Version
        function.argtypes = []
        v = function()
        versions[name] = f"{v.major}.{v.minor}.{v.patch}"
    return versions


def _to_ns(seconds: Fraction, what: str) -> int:
    ns = seconds * _NS_PER_S
    if ns.denominator != 1:
        raise WmrFmuError(f"{what} {format_seconds(seconds)} s is not a whole number of nanoseconds")
    return int(ns)


def _open_execution(config: Path) -> tuple[Any, str]:
    from libcosimpy._internal import get_last_error_message
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)
    if not config.exists():
        raise WmrFmuError(f"{config}: not found")
    if config.is_dir():
        if (config / "OspSystemStructure.xml").is_file():
            config, kind = config / "OspSystemStructure.xml", "osp"
        else:
            kind = "ssp"
    else:
        kind = "osp" if config.suffix.lower() == ".xml" else "ssp"
    try:
        if kind == "osp":
            execution = CosimExecution.from_osp_config_file(str(config))
        else:
            execution = CosimExecution.from_ssp_file(str(config))
    except (AssertionError, RuntimeError) as exc:
        message = get_last_error_message() or str(exc)
        raise WmrFmuError(f"{config}: libcosim could not load it: {message}") from None
    return execution, kind


def run_libcosim(
    config: Path | str,
    out_dir: Path | str,
    *,
    stop_time: Fraction | float | str,
    output_interval: Fraction | float | str,
    record: list[str] | None = None,
    start_time: Fraction | float | str = 0,
) -> dict[str, Any]:
    """Simulate ``config`` in libcosim until ``stop_time``; write ``result.csv`` and ``meta.json``.

    ``record`` lists ``instance.variable`` outputs (default: every Real/Integer/Boolean output).
    Returns the meta data. Raises :class:`WmrFmuError` when libcosim rejects the file, or when
    it fails during the run (after writing the rows up to the last good point and meta.json).
    """
    from libcosimpy._internal import get_last_error_message
    from libcosimpy.CosimEnums import CosimVariableCausality, CosimVariableType
    from libcosimpy.CosimObserver import CosimObserver

    config = Path(config)
    out = Path(out_dir)
    start, stop = exact_seconds(start_time), exact_seconds(stop_time)
    interval = exact_seconds(output_interval)
    if interval <= 0 or stop <= start or ((stop - start) / interval).denominator != 1:
        raise WmrFmuError(
            f"stop - start ({format_seconds(stop - start)} s) must be a positive whole number of "
            f"output intervals ({format_seconds(interval)} s)"
        )
    wall0 = time.perf_counter()
    execution, kind = _open_execution(config)
    status = "error"
    failure: str | None = None
    step_wall: float | None = None
    rows: list[list[float]] = []
    columns: list[str] = []
    integer_columns: list[int] = []
    instances: dict[str, int] = {}
    try:
        observer = CosimObserver.create_last_value()
        execution.add_observer(observer)
        signals: dict[int, dict[str, list[tuple[int, str, int]]]] = {}
        wanted = set(record) if record is not None else None
        for info in execution.slave_infos():
            name = info.name.decode()
            index = int(info.index)
            instances[name] = index
            for var in execution.slave_variables(index):
                if var.causality != CosimVariableCausality.OUTPUT.value:
                    continue
                column = f"{name}.{var.name.decode()}"
                if wanted is not None and column not in wanted:
                    continue
                kind_name = {CosimVariableType.REAL.value: "real",
                             CosimVariableType.INTEGER.value: "integer",
                             CosimVariableType.BOOLEAN.value: "boolean"}.get(var.type)
                if kind_name is None:
                    continue
                signals.setdefault(index, {}).setdefault(kind_name, []).append(
                    (int(var.reference), column, 0))
        if wanted is not None:
            found = {c for by_kind in signals.values() for lst in by_kind.values()
                     for _, c, _ in lst}
            missing = sorted(wanted - found)
            if missing:
                raise WmrFmuError(f"{config}: no output '{missing[0]}' in the libcosim system")
        order: list[tuple[int, str, list[int], list[str]]] = []
        for index in sorted(signals):
            for kind_name in ("real", "integer", "boolean"):
                entries = signals[index].get(kind_name, [])
                if entries:
                    order.append((index, kind_name, [e[0] for e in entries],
                                  [e[1] for e in entries]))
        for _, kind_name, _, names in order:
            for c in names:
                if kind_name != "real":
                    integer_columns.append(len(columns))
                columns.append(c)

        readers = {"real": observer.last_real_values, "integer": observer.last_integer_values,
                   "boolean": observer.last_boolean_values}
        n_rows = int((stop - start) / interval)
        step_wall0 = time.perf_counter()
        for k in range(1, n_rows + 1):
            t = start + k * interval
            if not execution.simulate_until(_to_ns(t, "output time")):
                failure = (f"{config}: libcosim failed before t = {format_seconds(t)} s: "
                           f"{get_last_error_message().strip()}")
                break
            row = [float(t)]
            for index, kind_name, vrs, _ in order:
                row += [float(v) for v in readers[kind_name](index, vrs)]
            rows.append(row)
        step_wall = time.perf_counter() - step_wall0
        status = "ok" if failure is None else "failed"
    finally:
        # destroy the execution now: every FMU instance is freed before the process exits
        execution = None
        observer = None
        gc.collect()
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "result.csv"
    with replacing(csv_path) as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as f:
        f.write(csv_header(columns) + "\n")
        if rows:
            f.write(format_rows(np.array(rows, dtype=np.float64),
                                np.array([i + 1 for i in integer_columns], dtype=np.intp)))
    from .master.record import tool_versions

    meta = {
        "tool": "libcosim",
        "tool_versions": {**libcosim_versions(), **tool_versions()},
        "config": str(config),
        "config_kind": kind,
        "algorithm": "libcosim fixed_step_algorithm (outputs transferred at the communication "
                     "points source and target share: Jacobi)",
        "status": status,
        "failure": failure,
        "start_time": float(start),
        "stop_time": float(stop),
        "output_interval": float(interval),
        "first_row_time": float(start + interval),
        "instances": sorted(instances, key=instances.__getitem__),
        "rows": len(rows),
        "columns": len(columns) + 1,
        "wall_time_s": time.perf_counter() - wall0,
        "stepping_wall_time_s": step_wall,
        "host": {"platform": platform.platform(), "machine": platform.machine()},
    }
    write_json_atomic(out / "meta.json", meta)
    if failure is not None:
        raise WmrFmuError(f"{failure} (rows up to the last good point in {csv_path})")
    return meta


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m wmr_fmu.libcosim_run",
        description="Run an .ssp archive or OspSystemStructure.xml in libcosim and write "
        "OUT/result.csv and OUT/meta.json.",
    )
    parser.add_argument("config", type=Path, help=".ssp, SSP folder or OspSystemStructure.xml")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--stop-time", default=None,
                        help="stop time [s] (decimal or n/d; default: the file's stop time)")
    parser.add_argument("--output-interval", default=None,
                        help="recording interval [s] (default: the file's, for an .ssp)")
    parser.add_argument("--start-time", default=None, help="default: the file's start time")
    parser.add_argument("--record", action="append", default=None, metavar="INSTANCE.OUTPUT")
    args = parser.parse_args(argv)
    try:
        from .ssp import read_experiment

        start, stop, interval = read_experiment(args.config)
        stop = args.stop_time if args.stop_time is not None else stop
        interval = args.output_interval if args.output_interval is not None else interval
        if stop is None or interval is None:
            raise WmrFmuError(f"{args.config}: give --stop-time and --output-interval (the file "
                              "does not say)")
        meta = run_libcosim(args.config, args.out, stop_time=stop, output_interval=interval,
                            record=args.record,
                            start_time=args.start_time if args.start_time is not None else start)
    except (WmrFmuError, ValueError) as exc:
        print(f"libcosim_run: error: {exc}", file=sys.stderr)
        return 2
    print(f"libcosim: {meta['rows']} rows in {meta['wall_time_s']:.2f} s; wrote "
          f"{Path(args.out) / 'result.csv'}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
