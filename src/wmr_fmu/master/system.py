"""The multi-rate co-simulation master.

Life of a run (:func:`run_scenario`):

1. **load** — each distinct FMU file is read once (model description) and every connection,
   parameter and recorded signal is checked against it: both ends exist, output → input,
   same type, compatible units, parameters exist with a value of the right type. Nothing is
   instantiated until all of this passed, so bad input runs nothing.
2. **initialise** — instantiate (logging on), set up the experiment, set parameters, enter
   initialisation mode, then propagate initial outputs through the connection graph in
   dependency order (only direct feed-through matters; an algebraic loop is an error naming
   the ports), exit initialisation mode in the same order and read the outputs again.
3. **step** — on the integer time base of :mod:`.timebase`. At each communication point t the
   instances due there are handled. Gauss–Seidel derived from the graph (default): the
   state-only instances' outputs at t are read, the direct-feed-through instances are handled in
   dependency order (inputs, outputs at t, step), then the state-only instances take their
   inputs and step: every input over [t, t + h) is its source's value at t, no look-ahead.
   With an explicit ``order``: classic Gauss–Seidel (each instance publishes right after its
   step). Jacobi: all outputs read, all inputs set, all step (one step of delay per
   feed-through edge). Inputs are sample-and-hold between an instance's points. See
   ``docs/master.md`` for the delays.
4. **record** — at every output interval the outputs each instance reported at its last
   communication point ≤ t are written to ``result.csv`` (chunked, atomic) and at the end
   ``meta.json`` gives status, timings and step counts.

On any status other than OK/Warning the run stops at once: the instance is never called again
(if Error/Fatal; after Error it is freed, after Fatal not even that), the rows recorded up to
the last good communication point are written, every healthy instance is terminated and freed,
``meta.json`` says what happened, and
:class:`SimulationFailedError` (a :class:`~wmr_fmu.errors.WmrFmuError`) is raised.

A :class:`~wmr_fmu.stop.StopRequest` (``stop=``; Ctrl-C and SIGTERM in ``wmr-fmu run``) is polled
after every communication point: once set, the run stops there the same way (rows up to that
point, every instance terminated and freed, ``meta.json`` with status ``interrupted``) and
:class:`~wmr_fmu.stop.Interrupted` is raised.
"""

from __future__ import annotations

import ctypes
import logging
import platform
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import __version__
from ..errors import WmrFmuError, one_line
from ..outdir import OutputError, run_folder
from ..parameter_use import check_parameter_use
from ..stop import Interrupted, StopRequest
from ..units import units_compatible
from .fmu import FATAL, WARNING, FmuInstance, LoadedFmu, Variable, status_name
from .graph import Edge, find_algebraic_loop, gauss_seidel_order, initialization_groups
from .recorder import CsvRecorder, write_json_atomic
from .scripts import build_script_fmu
from .timebase import build_pattern, format_seconds

if TYPE_CHECKING:
    from ..scenario import Scenario

log = logging.getLogger(__name__)

FmuResolver = Callable[[str], Path]
_NUMERIC = ("Real", "Integer", "Boolean", "Enumeration")


class SimulationFailedError(WmrFmuError):
    """An FMU reported Discard/Error/Fatal; results up to the last good point were written."""

    def __init__(self, message: str, meta: dict[str, Any]) -> None:
        super().__init__(message)
        self.meta = meta


def _a(word: str) -> str:
    """``word`` with its indefinite article."""
    return f"{'an' if word[:1] in 'aeiou' else 'a'} {word}"


def default_fmu_resolver(name: str) -> Path:
    """Path of one of our FMUs by name, building it when missing."""
    try:
        from .. import fmubuild
    except ImportError:
        raise WmrFmuError(
            f"FMU '{name}' is one of ours but wmr_fmu.fmubuild is not available"
        ) from None
    if name not in fmubuild.FMU_NAMES:
        raise WmrFmuError(
            f"unknown FMU name '{name}' (ours: {', '.join(fmubuild.FMU_NAMES)}; "
            "or give a path ending in .fmu)"
        )
    return Path(fmubuild.ensure_built(name))


# ------------------------------------------------------------------------------------------
# loading and checking


@dataclass
class _Port:
    instance: str
    var: Variable


@dataclass
class LoadedSystem:
    """A scenario whose FMUs were read and whose connections were checked."""

    scenario: Scenario
    fmus: dict[Path, LoadedFmu]
    instance_fmu: dict[str, LoadedFmu]
    edges: list[Edge]
    parameters: dict[str, list[tuple[Variable, Any]]]
    recorded: list[_Port]
    order: list[str]
    init_groups: list[list[str]]
    #: derived Gauss–Seidel: state-only instances publish their new outputs only after every
    #: instance due at the point has taken its inputs (no look-ahead)
    defer_state_outputs: bool = False
    #: one-line warnings about the scenario (e.g. a controller left on its default estimates)
    warnings: list[str] = field(default_factory=list)

    def cleanup(self) -> None:
        for f in self.fmus.values():
            f.cleanup()


def _unit_compatible(src_fmu: LoadedFmu, src: Variable, dst_fmu: LoadedFmu, dst: Variable) -> bool:
    return units_compatible(src.unit, src_fmu.base_unit(src.unit), dst.unit,
                            dst_fmu.base_unit(dst.unit))


def _check_parameter_value(where: str, var: Variable, value: Any) -> Any:
    t = var.type
    if t == "Real":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise WmrFmuError(f"{where}: Real parameter needs a number, got {value!r}")
        return float(value)
    if t in ("Integer", "Enumeration"):
        if isinstance(value, bool) or not isinstance(value, int):
            raise WmrFmuError(f"{where}: {t} parameter needs an integer, got {value!r}")
        if not -(2**31) <= value < 2**31:
            raise WmrFmuError(f"{where}: {value} does not fit a 32-bit Integer")
        return value
    if t == "Boolean":
        if not isinstance(value, bool):
            raise WmrFmuError(f"{where}: Boolean parameter needs true or false, got {value!r}")
        return value
    if t == "String":
        if not isinstance(value, str):
            raise WmrFmuError(f"{where}: String parameter needs a string, got {value!r}")
        return value
    raise WmrFmuError(f"{where}: parameters of type {t} are not supported")


def load_system(scenario: Scenario, resolve_fmu: FmuResolver | None = None,
                loaded_fmus: dict[Path, LoadedFmu] | None = None) -> LoadedSystem:
    """Read every FMU of the scenario and check everything that can be checked statically.

    ``loaded_fmus`` (path → :class:`LoadedFmu`) lets a caller that runs many scenarios over the
    same FMU files (a sweep worker) read and check each archive once: an FMU found there is
    reused, and FMUs read here are added to it. The caller then owns their clean-up.
    """
    resolver = resolve_fmu or default_fmu_resolver
    fmus: dict[Path, LoadedFmu] = {}
    instance_fmu: dict[str, LoadedFmu] = {}
    for name, spec in scenario.instances.items():
        where = scenario.where(f"instances.{name}.fmu")
        if spec.fmu.endswith(".py"):
            path = build_script_fmu(scenario.resolve_fmu_path(spec), where)
        elif spec.fmu_is_path:
            path = scenario.resolve_fmu_path(spec)
        else:
            try:
                path = resolver(spec.fmu)
            except WmrFmuError as exc:
                raise WmrFmuError(f"{where}: {exc}") from None
        path = path.resolve()
        if path not in fmus:
            if loaded_fmus is not None and path in loaded_fmus:
                fmus[path] = loaded_fmus[path]
            else:
                fmus[path] = LoadedFmu(path, where)
                if loaded_fmus is not None:
                    loaded_fmus[path] = fmus[path]
        instance_fmu[name] = fmus[path]

    def var_of(inst: str, name: str, item: str, what: str) -> Variable:
        fmu = instance_fmu[inst]
        var = fmu.variables.get(name)
        if var is None:
            raise WmrFmuError(
                f"{scenario.where(item)}: {what} '{inst}.{name}': {inst} ({fmu.model_name}) has "
                f"no variable '{name}'"
            )
        return var

    edges: list[Edge] = []
    for conn in scenario.connections:
        item = f"{conn.item} '{conn}'"
        src = var_of(conn.source.instance, conn.source.variable, item, "source")
        dst = var_of(conn.target.instance, conn.target.variable, item, "target")
        if src.causality != "output":
            raise WmrFmuError(
                f"{scenario.where(item)}: source '{conn.source}' is {_a(src.causality)}, "
                "not an output"
            )
        if dst.causality != "input":
            raise WmrFmuError(
                f"{scenario.where(item)}: target '{conn.target}' is {_a(dst.causality)}, "
                "not an input"
            )
        if src.type != dst.type:
            raise WmrFmuError(
                f"{scenario.where(item)}: type mismatch: '{conn.source}' is {src.type}, "
                f"'{conn.target}' is {dst.type}"
            )
        if src.type not in _NUMERIC:
            raise WmrFmuError(f"{scenario.where(item)}: {src.type} connections are not supported")
        if not _unit_compatible(instance_fmu[conn.source.instance], src,
                                instance_fmu[conn.target.instance], dst):
            raise WmrFmuError(
                f"{scenario.where(item)}: unit mismatch: '{conn.source}' is [{src.unit}], "
                f"'{conn.target}' is [{dst.unit}]"
            )
        edges.append(Edge(conn.source.instance, src.name, conn.target.instance, dst.name))

    parameters: dict[str, list[tuple[Variable, Any]]] = {}
    for name, spec in scenario.instances.items():
        values = []
        for pname, value in spec.parameters.items():
            item = f"instances.{name}.parameters.{pname}"
            fmu = instance_fmu[name]
            var = fmu.variables.get(pname)
            if var is None:
                raise WmrFmuError(
                    f"{scenario.where(item)}: unknown parameter: {name} ({fmu.model_name}) has "
                    f"no variable '{pname}'"
                )
            if var.causality != "parameter":
                raise WmrFmuError(
                    f"{scenario.where(item)}: '{name}.{pname}' is {_a(var.causality)}, "
                    "not a parameter"
                )
            values.append((var, _check_parameter_value(scenario.where(item), var, value)))
        parameters[name] = values
    # parameters one of our FMUs would ignore (error) or default silently (warning)
    warnings = check_parameter_use(scenario, instance_fmu)

    recorded: list[_Port] = []
    if scenario.record is None:
        for name in scenario.instances:
            recorded += [_Port(name, v) for v in instance_fmu[name].outputs()
                         if v.type in _NUMERIC]
    else:
        for i, ref in enumerate(scenario.record):
            var = var_of(ref.instance, ref.variable, f"record[{i}]", "recorded signal")
            if var.causality != "output":
                raise WmrFmuError(
                    f"{scenario.where(f'record[{i}]')}: '{ref}' is {_a(var.causality)}; only "
                    "outputs can be recorded"
                )
            if var.type not in _NUMERIC:
                raise WmrFmuError(
                    f"{scenario.where(f'record[{i}]')}: {var.type} signals cannot be recorded"
                )
            recorded.append(_Port(ref.instance, var))

    feedthrough = {n: instance_fmu[n].feedthrough for n in scenario.instances}
    loop = find_algebraic_loop(edges, feedthrough)
    if loop is not None:
        raise WmrFmuError(
            f"{scenario.where('connections')}: algebraic loop through direct feed-through: "
            + " -> ".join(loop)
        )
    names = list(scenario.instances)
    defer = False
    if scenario.coupling == "jacobi":
        order = names
    elif scenario.order is not None:
        order = list(scenario.order)
    else:
        order = gauss_seidel_order(names, edges, feedthrough)
        defer = True
    groups = initialization_groups(names, edges, feedthrough)
    return LoadedSystem(scenario, fmus, instance_fmu, edges, parameters, recorded, order, groups,
                        defer, warnings)


# ------------------------------------------------------------------------------------------
# run-time structures


class _Group:
    """Same-type ports of one instance: value references and a ctypes value array."""

    __slots__ = ("count", "np_values", "src_index", "values", "vrs")

    def __init__(self, vrs: list[int], ctype: type, values: Any = None) -> None:
        self.count = len(vrs)
        self.vrs = (ctypes.c_uint * len(vrs))(*vrs)
        self.values = values if values is not None else (ctype * len(vrs))()
        self.np_values = np.frombuffer(self.values, dtype=np.float64 if ctype is ctypes.c_double
                                       else np.int32) if len(vrs) else None
        self.src_index: np.ndarray | None = None


@dataclass
class _Slot:
    """Everything the hot loop needs for one instance."""

    name: str
    index: int
    inst: FmuInstance
    step_ticks: int
    step_seconds: float
    out_real: _Group
    out_int: _Group
    out_bool: _Group
    in_real: _Group
    in_int: _Group
    in_bool: _Group
    real_slice: slice
    int_slice: slice
    steps_done: int = 0
    held_int_slice: slice = field(default_factory=lambda: slice(0, 0))


@dataclass
class RunResult:
    """What a run produced."""

    out_dir: Path
    csv_path: Path
    meta_path: Path
    meta: dict[str, Any]
    columns: list[str]


def tool_versions() -> dict[str, str]:
    import fmpy

    versions = {"python": platform.python_version(), "wmr_fmu": __version__,
                "fmpy": getattr(fmpy, "__version__", "?"), "numpy": np.__version__}
    try:
        from importlib.metadata import version

        versions["pythonfmu"] = version("pythonfmu")
    except Exception:  # pragma: no cover
        versions["pythonfmu"] = "?"
    return versions


@contextmanager
def _progress(total_ticks: int, enabled: bool) -> Iterator[Callable[[int], None]]:
    if not enabled:
        yield lambda n: None
        return
    from tqdm import tqdm

    bar = tqdm(total=total_ticks, delay=1.0, unit="tick", unit_scale=True, leave=False,
               file=sys.stderr, bar_format="{l_bar}{bar}| {elapsed}<{remaining}")
    last = [0]

    def update(n: int) -> None:
        bar.update(n - last[0])
        last[0] = n

    try:
        yield update
    finally:
        bar.close()


class Master:
    """Runs a :class:`LoadedSystem`. Use :func:`run_scenario` unless you need the parts."""

    def __init__(self, system: LoadedSystem, out_dir: Path, progress: bool = True,
                 timer: Callable[[Callable[..., int]], Callable[..., int]] | None = None,
                 chunk_rows: int | None = None, stop: StopRequest | None = None) -> None:
        self.system = system
        #: polled after every communication point (see :mod:`wmr_fmu.stop`)
        self.stop = stop if stop is not None else StopRequest()
        self.scenario = system.scenario
        self.out_dir = out_dir
        self.progress = progress
        self.timer = timer
        self.chunk_rows = chunk_rows
        tb = self.scenario.time_base
        self.tb = tb
        self.instances: dict[str, FmuInstance] = {}
        self.slots: list[_Slot] = []
        self.failure: dict[str, Any] | None = None
        self.last_good_ticks = tb.start_ticks
        self.phase = "load"
        #: the run's recorder while it runs (a watchdog thread writes it out on a hang)
        self.recorder: CsvRecorder | None = None

    # -- building the run-time tables --------------------------------------------------------

    def _build_slots(self) -> None:
        sc = self.scenario
        names = list(sc.instances)
        real_pos: dict[tuple[str, str], int] = {}
        int_pos: dict[tuple[str, str], int] = {}
        outs: dict[str, tuple[list[Variable], list[Variable], list[Variable]]] = {}
        for name in names:
            fmu = self.system.instance_fmu[name]
            r = [v for v in fmu.outputs() if v.type == "Real"]
            i = [v for v in fmu.outputs() if v.type in ("Integer", "Enumeration")]
            b = [v for v in fmu.outputs() if v.type == "Boolean"]
            outs[name] = (r, i, b)
            for v in r:
                real_pos[(name, v.name)] = len(real_pos)
            for v in i + b:
                int_pos[(name, v.name)] = len(int_pos)
        self.n_real = len(real_pos)
        self.n_int = len(int_pos)
        self.real_signals = (ctypes.c_double * max(self.n_real, 1))()
        self.int_signals = (ctypes.c_int * max(self.n_int, 1))()
        self.real_np = np.frombuffer(self.real_signals, dtype=np.float64)
        self.int_np = np.frombuffer(self.int_signals, dtype=np.int32)
        # held values for recording: reals first, then integers/booleans (as float)
        self.held = np.zeros(self.n_real + self.n_int, dtype=np.float64)

        by_target: dict[str, list[Edge]] = {n: [] for n in names}
        for e in self.system.edges:
            by_target[e.target_instance].append(e)

        for idx, name in enumerate(names):
            fmu = self.system.instance_fmu[name]
            r, i, b = outs[name]
            r0 = real_pos[(name, r[0].name)] if r else 0
            i_names = i + b
            i0 = int_pos[(name, i_names[0].name)] if i_names else 0

            def view(arr: Any, ctype: type, start: int, n: int) -> Any:
                return (ctype * n).from_buffer(arr, start * ctypes.sizeof(ctype)) if n else None

            out_real = _Group([v.value_reference for v in r], ctypes.c_double,
                              view(self.real_signals, ctypes.c_double, r0, len(r)))
            out_int = _Group([v.value_reference for v in i], ctypes.c_int,
                             view(self.int_signals, ctypes.c_int, i0, len(i)))
            out_bool = _Group([v.value_reference for v in b], ctypes.c_int,
                              view(self.int_signals, ctypes.c_int, i0 + len(i), len(b)))
            groups: dict[str, tuple[list[int], list[int]]] = {"r": ([], []), "i": ([], []),
                                                              "b": ([], [])}
            for e in by_target[name]:
                var = fmu.variables[e.target_var]
                src = (e.source_instance, e.source_var)
                key = "r" if var.type == "Real" else ("b" if var.type == "Boolean" else "i")
                pos = real_pos[src] if key == "r" else int_pos[src]
                groups[key][0].append(var.value_reference)
                groups[key][1].append(pos)
            in_real = _Group(groups["r"][0], ctypes.c_double)
            in_int = _Group(groups["i"][0], ctypes.c_int)
            in_bool = _Group(groups["b"][0], ctypes.c_int)
            for g, key in ((in_real, "r"), (in_int, "i"), (in_bool, "b")):
                g.src_index = np.array(groups[key][1], dtype=np.intp)
            slot = _Slot(
                name=name, index=idx, inst=self.instances[name],
                step_ticks=self.tb.step_ticks[name],
                step_seconds=float(sc.instances[name].step),
                out_real=out_real, out_int=out_int, out_bool=out_bool,
                in_real=in_real, in_int=in_int, in_bool=in_bool,
                real_slice=slice(r0, r0 + len(r)),
                int_slice=slice(i0, i0 + len(i_names)),
                held_int_slice=slice(self.n_real + i0, self.n_real + i0 + len(i_names)),
            )
            self.slots.append(slot)

        self.columns: list[str] = []
        rec_index: list[int] = []
        integer_cols: list[int] = []
        for k, port in enumerate(self.system.recorded):
            key = (port.instance, port.var.name)
            self.columns.append(f"{port.instance}.{port.var.name}")
            if port.var.type == "Real":
                rec_index.append(real_pos[key])
            else:
                rec_index.append(self.n_real + int_pos[key])
                integer_cols.append(k)
        self.rec_index = np.array(rec_index, dtype=np.intp)
        self.integer_columns = integer_cols

    # -- FMU calls with status checks ---------------------------------------------------------

    def _fail(self, slot_or_inst: _Slot | FmuInstance, function: str, status: int,
              ticks: int) -> None:
        inst = slot_or_inst.inst if isinstance(slot_or_inst, _Slot) else slot_or_inst
        inst.mark_failed(status)
        self.failure = {
            "instance": inst.name,
            "function": function,
            "status": status_name(status),
            "time": self.tb.seconds(ticks),
            "message": inst.last_error_message or "",
            "phase": self.phase,
        }

    def _check(self, inst: FmuInstance, function: str, status: int) -> bool:
        if status > WARNING:
            self._fail(inst, function, status, self.tb.start_ticks)
            return False
        return True

    def _read_outputs(self, s: _Slot) -> tuple[int, str]:
        c = s.inst.component
        if s.out_real.count:
            st = s.inst.raw_get_real(c, s.out_real.vrs, s.out_real.count, s.out_real.values)
            if st > WARNING:
                return st, "fmi2GetReal"
        if s.out_int.count:
            st = s.inst.raw_get_integer(c, s.out_int.vrs, s.out_int.count, s.out_int.values)
            if st > WARNING:
                return st, "fmi2GetInteger"
        if s.out_bool.count:
            st = s.inst.raw_get_boolean(c, s.out_bool.vrs, s.out_bool.count, s.out_bool.values)
            if st > WARNING:
                return st, "fmi2GetBoolean"
        return 0, ""

    def _write_inputs(self, s: _Slot) -> tuple[int, str]:
        c = s.inst.component
        g = s.in_real
        if g.count:
            np.take(self.real_np, g.src_index, out=g.np_values)
            st = s.inst.raw_set_real(c, g.vrs, g.count, g.values)
            if st > WARNING:
                return st, "fmi2SetReal"
        g = s.in_int
        if g.count:
            np.take(self.int_np, g.src_index, out=g.np_values)
            st = s.inst.raw_set_integer(c, g.vrs, g.count, g.values)
            if st > WARNING:
                return st, "fmi2SetInteger"
        g = s.in_bool
        if g.count:
            np.take(self.int_np, g.src_index, out=g.np_values)
            st = s.inst.raw_set_boolean(c, g.vrs, g.count, g.values)
            if st > WARNING:
                return st, "fmi2SetBoolean"
        return 0, ""

    def _hold(self, s: _Slot) -> None:
        held = self.held
        held[s.real_slice] = self.real_np[s.real_slice]
        if s.int_slice.stop > s.int_slice.start:
            held[s.held_int_slice] = self.int_np[s.int_slice]

    # -- phases -------------------------------------------------------------------------------

    def _instantiate_and_initialize(self) -> bool:
        sc = self.scenario
        start = self.tb.seconds(self.tb.start_ticks)
        stop = self.tb.seconds(self.tb.stop_ticks)
        self.phase = "instantiate"
        for name in sc.instances:
            inst = FmuInstance(name, self.system.instance_fmu[name], timer=self.timer)
            self.instances[name] = inst
            inst.instantiate()
        self._build_slots()
        slot_of = {s.name: s for s in self.slots}
        self.phase = "initialize"
        for name, inst in self.instances.items():
            if not self._check(inst, "fmi2SetupExperiment",
                               inst.raw_setup(inst.component, 0, 0.0, start, 1, stop)):
                return False
            status, pname = inst.set_values(self.system.parameters[name])
            if status > WARNING:
                self._fail(inst, f"setting parameter '{pname}'", status, self.tb.start_ticks)
                return False
            if not self._check(inst, "fmi2EnterInitializationMode",
                               inst.raw_enter_init(inst.component)):
                return False
            inst.initialized = True
        # read every output once, then propagate in dependency order (in initialisation mode)
        for s in self.slots:
            st, fn = self._read_outputs(s)
            if not self._check(s.inst, fn, st):
                return False
        for group in self.system.init_groups:
            for _ in range(len(group)):
                for name in group:
                    s = slot_of[name]
                    for st, fn in (self._write_inputs(s), self._read_outputs(s)):
                        if not self._check(s.inst, fn, st):
                            return False
        # leave initialisation mode in the same order, reading the outputs again
        for group in self.system.init_groups:
            for name in group:
                s = slot_of[name]
                st, fn = self._write_inputs(s)
                if not self._check(s.inst, fn, st):
                    return False
                if not self._check(s.inst, "fmi2ExitInitializationMode",
                                   s.inst.raw_exit_init(s.inst.component)):
                    return False
                st, fn = self._read_outputs(s)
                if not self._check(s.inst, fn, st):
                    return False
        for s in self.slots:
            self._hold(s)
        return True

    def _make_stepper(self, s: _Slot, failed: list[str]) -> tuple[
        Callable[[], int], Callable[[float], int], Callable[[], int]
    ]:
        """Closures for one instance: set inputs, do one step, read outputs.

        Built once per run with every lookup bound, so the hot loop makes no attribute lookups
        and allocates nothing. Each returns the FMI status; on a status above Warning the name
        of the failing function is left in ``failed[0]``.
        """
        comp = s.inst.component
        inst = s.inst
        take = np.take
        setters = []
        for g, fn, name, src in ((s.in_real, inst.raw_set_real, "fmi2SetReal", self.real_np),
                                 (s.in_int, inst.raw_set_integer, "fmi2SetInteger", self.int_np),
                                 (s.in_bool, inst.raw_set_boolean, "fmi2SetBoolean",
                                  self.int_np)):
            if g.count:
                setters.append((src, g.src_index, g.np_values, fn, g.vrs, g.count, g.values,
                                name))
        getters = []
        for g, fn, name in ((s.out_real, inst.raw_get_real, "fmi2GetReal"),
                            (s.out_int, inst.raw_get_integer, "fmi2GetInteger"),
                            (s.out_bool, inst.raw_get_boolean, "fmi2GetBoolean")):
            if g.count:
                getters.append((fn, g.vrs, g.count, g.values, name))
        setters_t = tuple(setters)
        getters_t = tuple(getters)
        do_step = inst.raw_do_step
        h = s.step_seconds

        def write_inputs() -> int:
            for src, idx, out, fn, vrs, n, vals, name in setters_t:
                take(src, idx, out=out, mode="clip")  # indices valid; skips checks
                st = fn(comp, vrs, n, vals)
                if st > 1:
                    failed[0] = name
                    return st
            return 0

        def step(t: float) -> int:
            st = do_step(comp, t, h, 1)
            if st > 1:
                failed[0] = "fmi2DoStep"
            return st

        def read_outputs() -> int:
            for fn, vrs, n, vals, name in getters_t:
                st = fn(comp, vrs, n, vals)
                if st > 1:
                    failed[0] = name
                    return st
            return 0

        return write_inputs, step, read_outputs

    def _feeds_through(self, s: _Slot) -> bool:
        return any(s.inst.fmu.feedthrough.get(v, ()) for v in s.inst.fmu.feedthrough)

    def _plan(self) -> tuple[int, list[tuple[Any, ...]]]:
        """The repeating pattern of communication points, each as
        ``(offset, read_first, in_sequence, step_after, keep_first, record)``:

        * ``read_first`` — instances whose outputs at t are read before anything else at t
          (their state after the step that ended at t); ``keep_first`` the subset whose values
          are kept for recording;
        * ``in_sequence`` — ``(i, keep)`` handled one after the other: set inputs, read outputs,
          keep them if ``keep``, step (derived Gauss–Seidel: the direct-feed-through instances
          in dependency order; explicit order: every instance, classic Gauss–Seidel);
        * ``step_after`` — instances that then take their inputs and step.

        Values are kept when a record point falls at this point or before the instance's next
        communication point.
        """
        tb = self.tb
        rank = {name: k for k, name in enumerate(self.system.order)}
        step_ticks = [s.step_ticks for s in self.slots]
        length, pattern = build_pattern(step_ticks, tb.output_ticks)
        out = tb.output_ticks
        mode = self.mode
        feeds = [self._feeds_through(s) for s in self.slots]
        plan = []
        for p in pattern:
            due = sorted(p.due, key=lambda i: rank[self.slots[i].name])
            first_record_after = (p.offset // out + 1) * out
            keep = {i for i in due if p.record or first_record_after < p.offset + step_ticks[i]}
            if mode == "jacobi":
                first, seq, after = due, [], due
            elif mode == "classic":
                first, seq, after = [], due, []
            else:
                first = [i for i in due if not feeds[i]]
                seq = [i for i in due if feeds[i]]
                after = first
            plan.append((p.offset, tuple(first), tuple((i, i in keep) for i in seq),
                         tuple(after), tuple(i for i in first if i in keep), p.record))
        return length, plan

    @property
    def mode(self) -> str:
        if self.scenario.coupling == "jacobi":
            return "jacobi"
        return "derived" if self.system.defer_state_outputs else "classic"

    def _step_loop(self, recorder: CsvRecorder, progress: Callable[[int], None]) -> bool:
        tb = self.tb
        length, plan = self._plan()
        failed = [""]
        steppers = [self._make_stepper(s, failed) for s in self.slots]
        write_inputs = [st[0] for st in steppers]
        do_step = [st[1] for st in steppers]
        read_outputs = [st[2] for st in steppers]
        feeds = [self._feeds_through(s) for s in self.slots]
        classic = self.mode == "classic"
        holds = []
        for s in self.slots:
            rs, ints, held_ints = s.real_slice, s.int_slice, s.held_int_slice
            holds.append((rs, ints if ints.stop > ints.start else None, held_ints))
        start, stop = tb.start_ticks, tb.stop_ticks
        num, den = tb.tick_num, tb.tick_den
        held, rec_index = self.held, self.rec_index
        real_np, int_np = self.real_np, self.int_np
        slots = self.slots
        counts = [0] * len(slots)
        progress_every = max(1, (stop - start) // 200)
        next_progress = start + progress_every
        self.phase = "step"
        base = start
        stop_request = self.stop

        def keep(i: int) -> None:
            rs, ints, held_ints = holds[i]
            held[rs] = real_np[rs]
            if ints is not None:
                held[held_ints] = int_np[ints]

        def emit(t: float) -> None:
            row = recorder.row()
            row[0] = t
            np.take(held, rec_index, out=row[1:])
            recorder.commit()

        def fail(i: int, status: int, ticks: int, t: float, record: bool) -> bool:
            """Stop: remember the failure; keep the row of this point (values known here)."""
            self._fail(slots[i], failed[0], status, ticks)
            if record:
                emit(t)
            return False

        try:
            while True:
                for offset, first, in_sequence, after, keep_first, record in plan:
                    ticks = base + offset
                    if ticks > stop:
                        return True
                    t = (ticks * num) / den
                    final = ticks == stop
                    if ticks != start:
                        for i in first:
                            st = read_outputs[i]()
                            if st > 1:
                                return fail(i, st, ticks, t, record)
                    for i in keep_first:
                        keep(i)
                    if not final:
                        self.last_good_ticks = ticks
                    for i, keep_it in in_sequence:
                        st = write_inputs[i]()
                        if st > 1:
                            return fail(i, st, ticks, t, record)
                        if classic and not feeds[i]:
                            # classic Gauss–Seidel, state-only outputs: step, then publish
                            if keep_it:
                                keep(i)
                            if final:
                                continue
                            st = do_step[i](t)
                            if st > 1:
                                return fail(i, st, ticks, t, record)
                            counts[i] += 1
                            st = read_outputs[i]()
                            if st > 1:
                                return fail(i, st, ticks, t, record)
                            continue
                        st = read_outputs[i]()
                        if st > 1:
                            return fail(i, st, ticks, t, record)
                        if keep_it:
                            keep(i)
                        if final:
                            continue
                        st = do_step[i](t)
                        if st > 1:
                            return fail(i, st, ticks, t, record)
                        counts[i] += 1
                    if final:
                        if record:
                            emit(t)
                        return True
                    for i in after:
                        st = write_inputs[i]()
                        if st > 1:
                            return fail(i, st, ticks, t, record)
                    for i in after:
                        st = do_step[i](t)
                        if st > 1:
                            return fail(i, st, ticks, t, record)
                        counts[i] += 1
                    if record:
                        emit(t)
                    if ticks >= next_progress:
                        progress(ticks - start)
                        next_progress = ticks + progress_every
                    if stop_request.requested:  # point t done, its row written: stop here
                        return False
                base += length
        finally:
            for s, n in zip(slots, counts, strict=True):
                s.steps_done += n

    # -- the whole run --------------------------------------------------------------------------

    def run(self) -> RunResult:
        # the output folder is checked (a folder, writable) and locked for the whole run
        # (wmr_fmu.outdir): a second run into it is refused instead of silently overwriting
        with ExitStack() as stack:
            try:
                stack.enter_context(run_folder(self.out_dir))
            except BaseException:
                self.system.cleanup()
                raise
            return self._run()

    def _run(self) -> RunResult:
        sc = self.scenario
        tb = self.tb
        out = self.out_dir
        csv_path, meta_path = out / "result.csv", out / "meta.json"
        wall0 = time.perf_counter()
        recorder: CsvRecorder | None = None
        ok = False
        error: BaseException | None = None
        stop = self.stop
        polling = stop.polling()
        polling.__enter__()  # FMU code may run from here on: a signal only requests a stop
        try:
            if not stop.requested:  # (requested before the run started: nothing to do)
                ok = self._instantiate_and_initialize()
                recorder = CsvRecorder(csv_path, self.columns,
                                       integer_columns=self.integer_columns,
                                       **({"chunk_rows": self.chunk_rows} if self.chunk_rows else {}))
                self.recorder = recorder
            ok = ok and not stop.requested  # requested while initialising: no step is taken
            if ok:
                step_wall0 = time.perf_counter()
                with _progress(tb.stop_ticks - tb.start_ticks,
                               self.progress) as progress:
                    ok = self._step_loop(recorder, progress)
                self.step_wall = time.perf_counter() - step_wall0
                if ok:
                    self.last_good_ticks = tb.stop_ticks
        except BaseException as exc:  # KeyboardInterrupt too: still write what we have
            error = exc
            ok = False
        finally:
            with stop.shielded():  # nothing interrupts the clean-up
                polling.__exit__(None, None, None)
                self.phase = "terminate" if ok else self.phase
                release_errors = []
                for inst in self.instances.values():
                    try:
                        inst.release()
                    except Exception as exc:  # pragma: no cover - best effort
                        release_errors.append(f"{inst.name}: {exc}")
                wall = time.perf_counter() - wall0
                if recorder is not None:
                    try:
                        recorder.finish()
                    except OutputError as exc:  # temporary file removed; reported below
                        error = exc if error is None else error
                        ok = False
                self.system.cleanup()
                # a stop request ends the run as interrupted whatever it broke on the way (a
                # forced one lands inside an FMU call, which then returns Fatal or raises)
                interrupted = stop.requested and not ok
                meta = self._meta(ok, wall, recorder, error, interrupted)
                meta_error: OutputError | None = None
                try:
                    write_json_atomic(meta_path, meta)
                except OutputError as exc:  # its temporary file is removed too
                    if error is None and ok:
                        raise
                    meta_error = exc
        meta_note = f"{meta_path.name} written" if meta_error is None else f"and {meta_error}"
        if interrupted:
            raise Interrupted(stop.signum, self._interrupted_detail(meta), meta) from None
        if isinstance(error, OutputError):
            raise OutputError(
                f"{error} (the run got to t = {tb.seconds(self.last_good_ticks):g} s; no rows "
                f"kept, the temporary file removed; {meta_note})") from None
        if error is not None:
            raise error
        result = RunResult(out, csv_path, meta_path, meta, getattr(self, "columns", []))
        if not ok:
            f = self.failure or {}
            raise SimulationFailedError(
                one_line(f"{sc.path}: instance '{f.get('instance')}' returned {f.get('status')} "
                         f"from {f.get('function')} at t = {f.get('time'):g} s"
                         + (f": {_message_line(f['message'])}" if f.get("message") else "")
                         + f" (results up to t = {tb.seconds(self.last_good_ticks):g} s in {out}"
                         + ("" if meta_error is None else f"; {meta_note}")
                         + ")"),
                meta,
            )
        return result

    def _interrupted_detail(self, meta: dict[str, Any]) -> str:
        """What an interrupted run kept, for the one line the command prints."""
        interrupt = meta["interrupt"]
        text = (f"at t = {meta['simulated_until']:g} s ({self.phase}): {meta['rows']} rows kept in "
                f"{self.out_dir / 'result.csv'}, meta.json written")
        if interrupt["forced"]:
            text += f"; forced by signal {interrupt['signals']}"
        f = self.failure
        if f:  # a forced stop landed in an FMU call
            text += f" inside {f['instance']}.{f['function']}, which returned {f['status']}"
        not_freed = [n for n, i in meta["instances"].items() if not i["freed"]]
        if not_freed:
            text += f"; not freed: {', '.join(not_freed)}"
        return text

    def _meta(self, ok: bool, wall: float, recorder: CsvRecorder | None,
              error: BaseException | None, interrupted: bool = False) -> dict[str, Any]:
        sc, tb = self.scenario, self.tb
        sim_time = tb.seconds(self.last_good_ticks) - tb.seconds(tb.start_ticks)
        if interrupted:
            status = "interrupted"
        elif error is not None:
            status = "interrupted" if isinstance(error, KeyboardInterrupt) else "error"
        else:
            status = "ok" if ok else "failed"
        step_wall = getattr(self, "step_wall", None)
        meta: dict[str, Any] = {
            "scenario": {"name": sc.name, "path": str(sc.path), "description": sc.description,
                         "reference": sc.reference},
            "status": status,
            "failure": self.failure,
            "tool_versions": tool_versions(),
            "start_time": float(sc.start_time),
            "stop_time": float(sc.stop_time),
            "simulated_until": tb.seconds(self.last_good_ticks),
            "output_interval": float(sc.output_interval),
            "time_base_tick": format_seconds(tb.tick),
            "coupling": sc.coupling,
            "coupling_mode": self.mode,  # derived | classic (explicit order) | jacobi
            "order": self.system.order,
            "instances": {
                name: {
                    "fmu": str(self.system.instance_fmu[name].path),
                    "model": self.system.instance_fmu[name].model_name,
                    "step": float(spec.step),
                    "step_exact": format_seconds(spec.step),
                    "steps_done": next((s.steps_done for s in self.slots if s.name == name), 0),
                    "steps_planned": tb.steps_of(name),
                    "parameters": {k: v for k, v in spec.parameters.items()},
                    # False while the run is still going (or the instance reported Fatal:
                    # pythonfmu destroyed it and it must not be freed again)
                    "freed": name in self.instances and not self.instances[name].instantiated
                    and self.instances[name].failed_status != FATAL,
                }
                for name, spec in sc.instances.items()
            },
            "connections": [str(c) for c in sc.connections],
            "warnings": list(self.system.warnings),
            "rows": recorder.rows_kept if recorder is not None else 0,
            # the result.csv of this run (SHA-256, size), None when it wrote none: a pair of
            # files from different runs is recognised (wmr-fmu plot refuses it)
            "result_csv": recorder.identity() if recorder is not None else None,
            "columns": len(getattr(self, "columns", [])) + 1,
            "wall_time_s": wall,
            "stepping_wall_time_s": step_wall,
            "real_time_factor": (sim_time / step_wall) if step_wall else None,
            "host": {"platform": platform.platform(), "machine": platform.machine()},
        }
        if error is not None and not isinstance(error, KeyboardInterrupt):
            meta["failure"] = {"error": str(error).splitlines()[0] if str(error) else
                               type(error).__name__, "phase": self.phase}
        if interrupted:
            meta["interrupt"] = self.stop.describe()
        return meta


def _message_line(message: str) -> str:
    """An FMU's message for the one-line error: a Python traceback by its last line (the
    exception), any other text whole (newlines are escaped by the caller)."""
    text = message.strip()
    if text.startswith("Traceback (most recent call last)"):
        return text.splitlines()[-1]
    return text


def run_scenario(scenario: Scenario, out_dir: Path | str, *, resolve_fmu: FmuResolver | None = None,
                 progress: bool = True, stop: StopRequest | None = None) -> RunResult:
    """Load, check, initialise, run and record a scenario; write ``result.csv`` and ``meta.json``.

    Raises :class:`~wmr_fmu.errors.WmrFmuError` for bad input (nothing is run),
    :class:`SimulationFailedError` when an FMU fails and :class:`~wmr_fmu.stop.Interrupted` when
    ``stop`` was requested (partial results and meta are written in both cases).
    """
    system = load_system(scenario, resolve_fmu)
    try:
        master = Master(system, Path(out_dir), progress=progress, stop=stop)
    except BaseException:
        system.cleanup()
        raise
    return master.run()
