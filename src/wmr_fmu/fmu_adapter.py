"""The FMI plumbing shared by every wmr-fmu slave (bundled into each FMU by the build).

A slave script subclasses :class:`WmrSlave`, declares its ports in :meth:`WmrSlave.declare`
(name, type, causality, unit, start, description, min/max) and implements three hooks:

- :meth:`WmrSlave.setup` — build the model objects from the parameters (``ValueError`` from the
  model names the parameter; it becomes fmi2Error of ``fmi2ExitInitializationMode``);
- :meth:`WmrSlave.update_outputs` — compute the outputs at the current time (called at the end of
  initialisation, so every output is valid before the first step);
- :meth:`WmrSlave.advance` — advance the model over one communication step.

and optionally :meth:`WmrSlave.parameter_warnings` (warnings logged when initialisation ends).

Everything else lives here, once:

- **Errors never escape the slave** (the FMU binary would report an escaped exception as
  fmi2Fatal and refuse the instance from then on). Every FMI entry point catches its
  exceptions and logs an ``fmi2Error`` message; the FMU binary (the wmr-fmu runtime, see
  ``fmi_runtime/wmr_fmi_runtime.c``) returns the worst status logged during a call, so the host
  gets fmi2Error with that message.
- **Input and output checks**: a NaN/inf Real input makes ``fmi2DoStep`` fail naming the port;
  a non-finite output is never published (the step fails naming the output and the previous
  outputs stay).
- **State**: ``fmi2GetFMUstate``/``fmi2SetFMUstate``/serialisation capture every port value, the
  time, the error flag and the attributes a slave lists in ``state_attributes`` (integrator
  state, estimates, noise generator, held commands, latency buffers), deep-copied so a restored
  instance replays bit-identically. Serialised states are pickled (the host owns them).
- After an error the instance refuses to step until ``fmi2Reset`` or a restored state.

This module imports only the standard library and pythonfmu (bundled in every FMU), so the
build can copy it next to the model package under a unique name.
"""

from __future__ import annotations

import copy
import math
import pickle
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import lru_cache
from operator import itemgetter
from typing import Any, ClassVar

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, ScalarVariable, String

#: Header of a serialised FMU state (format version 1).
STATE_MAGIC = b"WMRFMU-STATE-1\n"

_VARIABLE_CLASSES: dict[str, type[ScalarVariable]] = {
    "Real": Real,
    "Integer": Integer,
    "Boolean": Boolean,
    "String": String,
}


@dataclass(frozen=True)
class Port:
    """One FMU variable with the metadata the build writes into modelDescription.xml."""

    name: str
    type: str  # Real | Integer | Boolean | String
    causality: str  # parameter | input | output
    start: Any
    description: str
    unit: str | None = None
    minimum: float | None = None
    maximum: float | None = None

    @property
    def variability(self) -> str:
        if self.causality == "parameter":
            return "fixed"
        if self.type == "Real":
            return "continuous"
        return "discrete"


class StepError(Exception):
    """A failure inside a slave hook that must be reported as fmi2Error (message is logged)."""


def _reraise(exc: BaseException) -> Callable[[], Any]:
    """An action for :meth:`WmrSlave._guarded` that raises ``exc`` again (so an exception
    caught on an inlined hot path is reported exactly as ``_guarded`` reports it)."""

    def action() -> Any:
        raise exc

    return action


def _coerce(kind: str, value: Any) -> Any:
    if kind == "Real":
        return float(value)
    if kind == "Integer":
        return int(value)
    if kind == "Boolean":
        return bool(value)
    return str(value)


class WmrSlave(Fmi2Slave):
    """Base class of every wmr-fmu slave: ports, checks, error handling and FMU state."""

    #: Attributes holding internal state, captured (deep-copied) by get/set FMU state.
    state_attributes: ClassVar[tuple[str, ...]] = ()
    #: Short description of the FMU (written into modelDescription.xml).
    description: ClassVar[str] = ""
    #: Outputs depend directly on inputs at the same communication point: after inputs are
    #: set, reading an output recomputes :meth:`update_outputs` (lazily, once per change).
    direct_feedthrough: ClassVar[bool] = False
    #: With direct feed-through, compute the outputs after ``fmi2DoStep`` only when they are
    #: read (the master usually sets the new inputs first, which would make them stale at
    #: once). A model failure then surfaces from that ``fmi2Get*`` call, as fmi2Error.
    lazy_outputs_after_step: ClassVar[bool] = False
    author: ClassVar[str] = "wmr-fmu"
    license: ClassVar[str] = "MIT"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.ports: dict[str, Port] = {}
        self.values: dict[str, Any] = {}
        self.time = 0.0
        self.start_time = 0.0
        self.failed = False
        self.initialized = False
        self.outputs_stale = False
        self.in_initialization = False  # initial unknowns in Initialization Mode (see below)
        self.initial_outputs_stale = False
        self._names_cache: dict[tuple, tuple[str, ...]] = {}
        self._ports_by_vr: dict[str, dict[int, Port]] = {kind: {} for kind in _VARIABLE_CLASSES}
        self.declare()
        self._build_tables()

    def _build_tables(self) -> None:
        """Lookup tables of the hot path, built once after :meth:`declare` (the ports are fixed
        from then on): names by value reference, the value references an input setter may write
        without further checks, and C-level getters of the Real inputs and of all outputs."""
        self._name_by_vr = {kind: {vr: p.name for vr, p in ports.items()}
                            for kind, ports in self._ports_by_vr.items()}
        self._input_vrs = {kind: frozenset(vr for vr, p in ports.items()
                                           if p.causality == "input")
                           for kind, ports in self._ports_by_vr.items()}
        self._feedthrough_inputs = self.direct_feedthrough
        self._real_inputs = self.names("input", "Real")
        self._real_outputs = self.names("output", "Real")
        self._outputs = self.names("output")
        self._real_input_values = _getter(self._real_inputs)
        self._real_output_values = _getter(self._real_outputs)
        self._output_values = _getter(self._outputs)

    # ----------------------------------------------------------------- declaration helpers
    def declare(self) -> None:  # pragma: no cover - every slave overrides it
        raise NotImplementedError

    def _port(self, port: Port) -> None:
        if port.name in self.ports:
            raise ValueError(f"port {port.name!r} declared twice")
        self.ports[port.name] = port
        self.values[port.name] = _coerce(port.type, port.start)
        name = port.name
        values = self.values
        kind = port.type

        def getter() -> Any:
            return values[name]

        def setter(value: Any) -> None:
            values[name] = _coerce(kind, value)

        variable_class = _VARIABLE_CLASSES[port.type]
        initial = None
        if port.causality == "output":
            initial = Fmi2Initial.calculated
        variable = variable_class(
            name,
            causality=Fmi2Causality[port.causality],
            variability=Fmi2Variability[port.variability],
            description=port.description,
            initial=initial,
            getter=getter,
            setter=setter,
        )
        self.register_variable(variable, nested=False)
        self._ports_by_vr[port.type][variable.value_reference] = port

    def parameter(
        self,
        name: str,
        start: Any,
        description: str,
        unit: str | None = None,
        *,
        kind: str | None = None,
        minimum: float | None = None,
        maximum: float | None = None,
    ) -> None:
        kind = kind or _kind_of(start)
        self._port(Port(name, kind, "parameter", start, description, unit, minimum, maximum))

    def input(
        self,
        name: str,
        start: Any,
        description: str,
        unit: str | None = None,
        *,
        kind: str | None = None,
        minimum: float | None = None,
        maximum: float | None = None,
    ) -> None:
        kind = kind or _kind_of(start)
        self._port(Port(name, kind, "input", start, description, unit, minimum, maximum))

    def output(
        self,
        name: str,
        start: Any,
        description: str,
        unit: str | None = None,
        *,
        kind: str | None = None,
        minimum: float | None = None,
        maximum: float | None = None,
    ) -> None:
        kind = kind or _kind_of(start)
        self._port(Port(name, kind, "output", start, description, unit, minimum, maximum))

    # ---------------------------------------------------------------------- slave hooks
    def setup(self) -> None:
        """Build the model objects from the parameters; raise ValueError naming bad ones."""

    def update_outputs(self) -> None:
        """Compute the outputs at ``self.time`` from the current state and inputs."""

    def parameter_warnings(self) -> list[str]:
        """Messages logged as warnings at ``fmi2ExitInitializationMode`` (after :meth:`setup`),
        e.g. parameters set by the host that this configuration ignores."""
        return []

    def advance(self, t: float, h: float) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    # ---------------------------------------------------------------------- helpers
    def log_error(self, message: str) -> None:
        self.log(message, Fmi2Status.error, category="logStatusError")

    def log_warning(self, message: str) -> None:
        self.log(message, Fmi2Status.warning, category="logStatusWarning")

    def log_info(self, message: str) -> None:
        self.log(message, Fmi2Status.ok, category="logAll")

    def names(self, causality: str, kind: str | None = None) -> tuple[str, ...]:
        """Port names of one causality (and type), in declaration order (cached)."""
        key = (causality, kind, len(self.ports))
        cached = self._names_cache.get(key)
        if cached is None:
            cached = tuple(
                p.name
                for p in self.ports.values()
                if p.causality == causality and (kind is None or p.type == kind)
            )
            self._names_cache[key] = cached
        return cached

    def _output_snapshot(self) -> tuple[Any, ...]:
        """The output values, in :attr:`_outputs` order (one tuple, built at C level)."""
        return self._output_values(self.values)

    def _restore_outputs(self, previous: tuple[Any, ...]) -> None:
        values = self.values
        for name, value in zip(self._outputs, previous, strict=True):
            values[name] = value

    def changed_parameters(self, names: Iterable[str]) -> list[str]:
        """The parameters among ``names`` whose value differs from their declared start."""
        ports, values = self.ports, self.values
        return [n for n in names if values[n] != _coerce(ports[n].type, ports[n].start)]

    def vector(self, prefix: str, count: int) -> list[float]:
        """Values of the ports ``prefix1`` … ``prefix<count>`` (e.g. ``phi_a_initial_``)."""
        return [float(self.values[f"{prefix}{i}"]) for i in range(1, count + 1)]

    def set_vector(self, prefix: str, values: Iterable[float]) -> None:
        """Set the ports ``prefix1`` … ``prefix<n>`` to ``values`` (names built once)."""
        values = tuple(values)
        self.values.update(zip(_vector_names(prefix, len(values)), map(float, values), strict=True))

    def _guarded(self, what: str, action: Callable[[], Any], default: Any = None) -> Any:
        try:
            return action()
        except StepError as exc:
            self.failed = True
            self.log_error(f"{what}: {exc}")
        except ValueError as exc:
            self.failed = True
            self.log_error(f"{what}: invalid value: {exc}")
        except Exception as exc:  # anything else: report, never let it reach pythonfmu
            self.failed = True
            self.log_error(f"{what}: internal error {type(exc).__name__}: {exc}")
        return default

    def _check_finite(self, causality: str, what: str) -> None:
        for name in self.names(causality, "Real"):
            value = self.values[name]
            if not math.isfinite(value):
                raise StepError(f"{what} {name!r} is {value!r}; it must be finite")

    # ---------------------------------------------------------------------- FMI entry points
    def setup_experiment(
        self, start_time: float = 0.0, stop_time: float | None = None, tolerance: float | None = None
    ) -> None:
        self.start_time = float(start_time)
        self.time = float(start_time)

    def enter_initialization_mode(self) -> None:
        self.failed = False
        self.in_initialization = True
        self.initial_outputs_stale = True

    def exit_initialization_mode(self) -> None:
        self.in_initialization = False

        def initialize() -> None:
            self._check_finite("parameter", "parameter")
            self.setup()
            for message in self.parameter_warnings():
                self.log_warning(message)
            self._check_finite("input", "input")
            previous = self._output_snapshot()
            try:
                self.update_outputs()
            except Exception:  # a model that fails half-way must not leave partial outputs
                self._restore_outputs(previous)
                raise
            self._check_outputs(previous)
            self.initialized = True

        self._guarded("initialization failed", initialize)

    def _inputs_finite(self) -> bool:
        """True when every Real input is finite. The sum of finite values is finite unless it
        overflows, and NaN/inf propagate through it, so one C-level sum decides the common case;
        an overflowing sum falls back to the element-wise check."""
        if math.isfinite(sum(self._real_input_values(self.values))):
            return True
        return all(math.isfinite(self.values[n]) for n in self._real_inputs)

    def _check_outputs(self, previous: tuple[Any, ...]) -> None:
        values = self.values
        if math.isfinite(sum(self._real_output_values(values))):
            return
        for name in self._real_outputs:
            value = values[name]
            if not math.isfinite(value):
                bad = {n: self.values[n] for n in self._real_outputs
                       if not math.isfinite(self.values[n])}
                self._restore_outputs(previous)
                raise StepError(
                    f"the model produced a non-finite output {name!r} = {value!r} "
                    f"(all non-finite: {bad}); outputs keep their previous values"
                )

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.failed:
            self.log_error(
                f"doStep at t={current_time!r}: the instance is in an error state; "
                "call fmi2Reset or restore a saved FMU state"
            )
            return False
        if not self.initialized:
            self.log_error("doStep called before initialization completed")
            return False

        # The hot path: no closure, no per-step dicts; checks by C-level sums (see
        # _inputs_finite); the error handling is that of _guarded, inlined.
        previous = None
        try:
            if not (step_size > 0.0 and math.isfinite(step_size)):
                raise StepError(f"communication step size must be > 0, got {step_size!r}")
            if not self._inputs_finite():
                self._check_finite("input", "input")  # raises, naming the port
            if self.direct_feedthrough and self.lazy_outputs_after_step:
                self.advance(current_time, step_size)
                self.time = current_time + step_size
                self.outputs_stale = True
                return True
            previous = self._output_values(self.values)
            self.advance(current_time, step_size)
            self.time = current_time + step_size
            self.outputs_stale = False
            self.update_outputs()
            self._check_outputs(previous)
            return True
        except Exception as exc:
            if previous is not None:  # update_outputs failed half-way: no partial outputs
                self._restore_outputs(previous)
            return bool(self._guarded(f"doStep at t={current_time!r}", _reraise(exc),
                                      default=False))

    def terminate(self) -> None:
        pass

    # Getters and setters: never raise into pythonfmu.
    def _refresh_outputs(self) -> None:
        """Recompute feedthrough outputs after an input change (skipped on non-finite inputs,
        which the next doStep reports)."""
        self.outputs_stale = False
        if self.failed or not self.initialized:
            return
        if not self._inputs_finite():
            return
        previous = self._output_values(self.values)
        try:
            self.update_outputs()
            self._check_outputs(previous)
        except Exception as exc:
            self._restore_outputs(previous)  # no partial outputs from a failed computation
            self._guarded("computing outputs", _reraise(exc))

    def _initial_outputs(self) -> None:
        """Outputs in Initialization Mode, from the parameters and inputs set so far.

        FMI 2.0 (4.2.4) lets a master read the initial unknowns in Initialization Mode; masters
        such as libcosim propagate initial values that way before leaving it. Failures are left to
        ``fmi2ExitInitializationMode`` (which recomputes everything and reports them), so here
        they only keep the outputs as they were.
        """
        self.initial_outputs_stale = False
        if self.failed:
            return
        values = dict(self.values)
        try:
            self._check_finite("parameter", "parameter")
            self._check_finite("input", "input")
            self.setup()
            self.update_outputs()
            self._check_outputs(self._output_values(values))
        except Exception:  # reported by fmi2ExitInitializationMode
            self.values.update(values)

    def _get(self, kind: str, vrs: list[int], fallback: Any) -> list[Any]:
        if self.in_initialization and self.initial_outputs_stale:
            self._initial_outputs()
        if self.outputs_stale:
            self._refresh_outputs()
        values = self.values
        try:  # the hot path: every reference valid (C-level maps, no Python loop)
            return list(map(values.__getitem__, map(self._name_by_vr[kind].__getitem__, vrs)))
        except KeyError:
            pass
        by_vr = self._ports_by_vr[kind]
        out = []
        for vr in vrs:
            port = by_vr.get(vr)
            if port is None:
                self.failed = True
                self.log_error(f"fmi2Get{kind}: value reference {vr} is not a {kind} variable")
                out.append(fallback)
            else:
                out.append(values[port.name])
        return out

    def _set(self, kind: str, vrs: list[int], values: list[Any]) -> None:
        if not self.in_initialization and self._input_vrs[kind].issuperset(vrs):
            # the hot path: inputs only, outside Initialization Mode
            name_of = self._name_by_vr[kind]
            own = self.values
            if kind == "Real":
                # pythonfmu hands over Python floats (Py_BuildValue "d"): stored as they are
                own.update(zip(map(name_of.__getitem__, vrs), values, strict=False))
            else:
                for vr, value in zip(vrs, values, strict=False):
                    own[name_of[vr]] = _coerce(kind, value)
            if vrs and self._feedthrough_inputs:
                self.outputs_stale = True
            return
        by_vr = self._ports_by_vr[kind]
        for vr, value in zip(vrs, values, strict=False):
            port = by_vr.get(vr)
            if port is None:
                self.log_error(f"fmi2Set{kind}: value reference {vr} is not a {kind} variable")
                continue
            if port.causality == "output":
                self.log_error(f"fmi2Set{kind}: {port.name!r} is an output and cannot be set")
                continue
            if port.causality == "parameter" and self.initialized:
                self.log_error(
                    f"fmi2Set{kind}: parameter {port.name!r} is fixed after initialization"
                )
                continue
            self.values[port.name] = _coerce(kind, value)
            if port.causality == "input" and self.direct_feedthrough:
                self.outputs_stale = True
            if self.in_initialization:
                self.initial_outputs_stale = True

    def get_real(self, vrs: list[int]) -> list[float]:
        return self._get("Real", vrs, 0.0)

    def get_integer(self, vrs: list[int]) -> list[int]:
        return self._get("Integer", vrs, 0)

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        return self._get("Boolean", vrs, False)

    def get_string(self, vrs: list[int]) -> list[str]:
        return self._get("String", vrs, "")

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        self._set("Real", vrs, values)

    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        self._set("Integer", vrs, values)

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        self._set("Boolean", vrs, values)

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        self._set("String", vrs, values)

    # ---------------------------------------------------------------------- FMU state
    def _get_fmu_state(self) -> dict[str, Any]:
        def capture() -> dict[str, Any]:
            internal = {name: getattr(self, name, None) for name in self.state_attributes}
            return copy.deepcopy(
                {
                    "class": type(self).__name__,
                    "values": self.values,
                    "time": self.time,
                    "start_time": self.start_time,
                    "failed": self.failed,
                    "initialized": self.initialized,
                    "outputs_stale": self.outputs_stale,
                    "internal": internal,
                }
            )

        return self._guarded("fmi2GetFMUstate", capture, default={})

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        def restore() -> None:
            if state.get("class") != type(self).__name__:
                raise StepError(
                    f"the state belongs to {state.get('class')!r}, not {type(self).__name__!r}"
                )
            restored = copy.deepcopy(state)
            self.values.clear()
            self.values.update(restored["values"])
            self.time = restored["time"]
            self.start_time = restored["start_time"]
            self.failed = restored["failed"]
            self.initialized = restored["initialized"]
            self.outputs_stale = restored["outputs_stale"]
            for name, value in restored["internal"].items():
                setattr(self, name, value)

        self._guarded("fmi2SetFMUstate", restore)

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return STATE_MAGIC + pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        if not state.startswith(STATE_MAGIC):
            return {"class": "<not a wmr-fmu FMU state>"}
        try:
            return pickle.loads(state[len(STATE_MAGIC):])
        except Exception as exc:  # a corrupt state is reported by _set_fmu_state
            return {"class": f"<corrupt wmr-fmu FMU state: {type(exc).__name__}>"}


@lru_cache(maxsize=64)
def _vector_names(prefix: str, count: int) -> tuple[str, ...]:
    return tuple(f"{prefix}{i}" for i in range(1, count + 1))


def _getter(names: tuple[str, ...]) -> Callable[[dict[str, Any]], tuple[Any, ...]]:
    """A function returning the values of ``names`` from a dict as one tuple (C-level
    :func:`operator.itemgetter`, which returns a bare value for one name and needs one)."""
    if not names:
        return lambda values: ()
    if len(names) == 1:
        name = names[0]
        return lambda values: (values[name],)
    return itemgetter(*names)


def _kind_of(start: Any) -> str:
    if isinstance(start, bool):
        return "Boolean"
    if isinstance(start, int):
        return "Integer"
    if isinstance(start, float):
        return "Real"
    return "String"
