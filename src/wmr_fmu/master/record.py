"""The run record: ``meta.json`` (status, failure or stop, timings, step counts, versions) and the
one-line messages a run ends with.

``status`` is ``ok``; ``failed`` (an FMU returned Discard/Error/Fatal: ``failure`` names the
instance, the function, the status, the time and the FMU's message); ``error`` (the master
itself, e.g. a full disk: ``failure.error``); ``interrupted`` (a signal or a plain stop request:
``interrupt``); ``stopped`` (an observer asked, with a reason: ``stop``); ``timeout`` (written by
the watchdog, :mod:`wmr_fmu.watchdog`).
"""

from __future__ import annotations

import importlib.util
import platform
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .. import __version__
from .fmu import FATAL
from .recorder import CsvRecorder
from .timebase import format_seconds

if TYPE_CHECKING:
    from .runner import Master


@dataclass
class RunResult:
    """What a run produced (the paths are ``None`` for a run without an output folder)."""

    out_dir: Path | None
    csv_path: Path | None
    meta_path: Path | None
    meta: dict[str, Any]
    columns: list[str]


def _version_of(package: str, version_file: str) -> str:
    """A package's version without importing it (a run does not use numpy or pythonfmu here;
    importing them, or importlib.metadata, costs start-up): its ``__version__`` if imported,
    else read from its version module."""
    module = sys.modules.get(package)
    if module is not None and hasattr(module, "__version__"):
        return str(module.__version__)
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        return "?"
    try:
        text = (Path(spec.submodule_search_locations[0]) / version_file).read_text(encoding="utf-8")
    except OSError:
        return "?"
    found = re.search(r"^(?:__version__|version)\s*(?::\s*str)?\s*=\s*['\"]([^'\"]+)['\"]", text,
                      re.M)
    return found.group(1) if found else "?"


def tool_versions() -> dict[str, str]:
    versions = {"python": platform.python_version(), "wmr_fmu": __version__,
                "fmpy": _version_of("fmpy", "__init__.py"), "numpy": _version_of("numpy", "version.py"),
                "pythonfmu": _version_of("pythonfmu", "_version.py")}
    return versions


def run_meta(run: Master, ok: bool, wall: float, recorder: CsvRecorder | None,
             error: BaseException | None, interrupted: bool = False) -> dict[str, Any]:
    """The ``meta.json`` of ``run`` as it stands (see the module for ``status``)."""
    sc, tb, system = run.scenario, run.tb, run.system
    stop = run.stop
    stopped = interrupted and stop.with_reason
    sim_time = tb.seconds(run.last_good_ticks) - tb.seconds(tb.start_ticks)
    if stopped:
        status = "stopped"
    elif interrupted:
        status = "interrupted"
    elif error is not None:
        status = "interrupted" if isinstance(error, KeyboardInterrupt) else "error"
    else:
        status = "ok" if ok else "failed"
    step_wall = run.step_wall
    steps = {name: calls.steps_done() for name, calls in run.calls.items()}
    meta: dict[str, Any] = {
        "scenario": {"name": sc.name, "path": str(sc.path), "description": sc.description,
                     "reference": sc.reference},
        "status": status,
        "failure": run.failure,
        "tool_versions": tool_versions(),
        "start_time": float(sc.start_time),
        "stop_time": float(sc.stop_time),
        "simulated_until": tb.seconds(run.last_good_ticks),
        "output_interval": float(sc.output_interval),
        "time_base_tick": format_seconds(tb.tick),
        "coupling": sc.coupling,
        "coupling_mode": run.scheme.mode,  # derived | classic (explicit order) | jacobi
        "step_loop": run.step_loop,  # c (wmrFmi2StepLoop, docs/master.md) | python
        "order": system.order,
        "instances": {
            name: {
                "fmu": str(system.instance_fmu[name].path),
                "model": system.instance_fmu[name].model_name,
                # FMI version and interface: cs, or me (integrated by the master, docs/master.md)
                "fmi": system.instance_fmu[name].fmi_version,
                "interface": system.instance_fmu[name].interface,
                "step": float(spec.step),
                "step_exact": format_seconds(spec.step),
                "steps_done": steps.get(name, 0),
                "steps_planned": tb.steps_of(name),
                "parameters": dict(spec.parameters),
                # False while the run is still going (or the instance reported Fatal:
                # pythonfmu destroyed it and it must not be freed again); True also when the
                # run gave it back to its instance pool, reset (sweep workers, .pool)
                "freed": name in run.instances and (
                    not run.instances[name].instantiated
                    or (run.instance_pool is not None
                        and run.instance_pool.holds(run.instances[name])))
                and run.instances[name].failed_status != FATAL,
            }
            for name, spec in sc.instances.items()
        },
        "connections": [str(c) for c in sc.connections],
        "warnings": list(system.warnings) + (recorder.warnings if recorder is not None else []),
        "rows": recorder.rows_kept if recorder is not None else 0,
        # the result.csv of this run (SHA-256, size), None when it wrote none: a pair of
        # files from different runs is recognised (wmr-fmu plot refuses it)
        "result_csv": recorder.identity() if recorder is not None else None,
        "columns": len(run.columns) + 1,
        "wall_time_s": wall,
        "stepping_wall_time_s": step_wall,
        "real_time_factor": (sim_time / step_wall) if step_wall else None,
        "host": {"platform": platform.platform(), "machine": platform.machine()},
    }
    if error is not None and not isinstance(error, KeyboardInterrupt):
        meta["failure"] = {"error": str(error).splitlines()[0] if str(error) else
                           type(error).__name__, "phase": run.phase}
    if stopped:
        meta["stop"] = {"by": stop.by, "reason": stop.reason, "time": meta["simulated_until"],
                        "phase": run.phase}
    elif interrupted:
        meta["interrupt"] = stop.describe()
    return meta


def message_line(message: str) -> str:
    """An FMU's message for the one-line error: a Python traceback by its last line (the
    exception), any other text whole (newlines are escaped by the caller)."""
    text = message.strip()
    if text.startswith("Traceback (most recent call last)"):
        return text.splitlines()[-1]
    return text


def kept_text(run: Master, meta: dict[str, Any]) -> str:
    """What a stopped or interrupted run kept, for the one line it ends with."""
    where = run.out_dir / "result.csv" if run.out_dir is not None else "memory"
    text = (f"at t = {meta['simulated_until']:g} s ({run.phase}): {meta['rows']} rows kept in "
            f"{where}" + (", meta.json written" if run.out_dir is not None else ""))
    interrupt = meta.get("interrupt")
    if interrupt is not None and interrupt["forced"]:
        text += f"; forced by signal {interrupt['signals']}"
    f = run.failure
    if f:  # a forced stop landed in an FMU call
        text += f" inside {f['instance']}.{f['function']}, which returned {f['status']}"
    not_freed = [n for n, i in meta["instances"].items() if not i["freed"]]
    if not_freed:
        text += f"; not freed: {', '.join(not_freed)}"
    return text
