"""``WmrSlave`` for FMI 3.0: :class:`~.slave.WmrSlaveCore` on pythonfmu3's ``Fmi3Slave``.

An FMI 3.0 build (``wmr-fmu build --fmi 3``, :mod:`wmr_fmu.fmubuild3`) bundles the adapter with
this module in place of :mod:`.fmi2`, so the same slave scripts become FMI 3.0 co-simulation FMUs.
The core keeps its behaviour — ports, state machine, checks, FMU state, messages — and this
layer maps it onto pythonfmu3's Python interface:

- **Types**: Real → ``Float64``, Integer → ``Int32``, Boolean, String (``get_float64`` ...);
  a choice's companion ``<name>_code`` (an Integer port with :attr:`Port.choice`) →
  ``Enumeration`` of the choice's type (``CameraPreset`` ..., written by the build), read and
  written with ``get_int64``/``set_int64`` as FMI 3.0 wants; the value is the code as in FMI 2.0
  and the core resolves it at the end of initialisation (a value that is no item is fmi3Error
  of ``fmi3ExitInitializationMode`` naming the parameter). Int32 calls on an Enumeration and
  Int64 calls on anything else, UInt64 calls (no such ports): errors naming the value reference.
- **Messages** name the FMI 3.0 calls, types and states (:func:`.state.fmi3_text`,
  :func:`.state.fmi3_refusal`): ``fmi3DoStep at t=0.5 is not allowed in the Terminated state``.
- **Status**: our runtime (``fmi_runtime/wmr_fmi3_runtime.c``) returns the worst status logged
  during a call, as for FMI 2.0. ``do_step`` also returns an ``Fmi3StepResult`` with that
  status, so with pythonfmu3's stock binary (kept only without a C compiler) a failed step is
  still fmi3Error, not the fmi3Discard a bare ``False`` gives; the stock binary returns fmi3OK
  for the other calls whatever they logged (the state machine still refuses the next call).
- **Start time**: FMI 3.0 passes it to ``fmi3EnterInitializationMode``; our runtime hands it on
  (``setup_experiment(start)``, then ``enter_initialization_mode()``), and so may a runtime
  through ``enter_initialization_mode(start_time=...)``. The stock binary does not: the slave
  then starts at 0, which only the outputs of initialisation can show (every step uses the
  host's ``currentCommunicationPoint``).
- **FMU state**: the core's pickled states (pythonfmu3 would JSON-encode the variables only).

Imports only the standard library and pythonfmu3 (bundled in every FMI 3.0 FMU).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pythonfmu3 import Fmi3Slave, Fmi3StepResult
from pythonfmu3.enums import Fmi3Causality, Fmi3Initial, Fmi3Status, Fmi3Variability
from pythonfmu3.variables import Boolean, Enumeration, Float64, Int32, ModelVariable, String

from .ports import Port
from .slave import WmrSlaveCore
from .state import FmiState, Status, fmi3_refusal, fmi3_text

VARIABLE_CLASSES: dict[str, type[ModelVariable]] = {
    "Real": Float64,
    "Integer": Int32,
    "Boolean": Boolean,
    "String": String,
}

#: Name of the independent variable (FMI 3.0 requires one).
TIME_VARIABLE = "time"

_STEP_OK = Fmi3StepResult()
_STEP_RESULTS = {int(s): Fmi3StepResult(status=s) for s in Fmi3Status}
#: pythonfmu3's Fmi3SlaveBase sets these to None on the instance, hiding the slave's class
#: attributes (the build reads them from the class; the instance shows them too).
_SHADOWED = ("description", "author", "license", "default_experiment")


def is_enumeration(port: Port) -> bool:
    """True for a port the FMI 3.0 variant declares as an Enumeration: a choice's companion."""
    return port.type == "Integer" and port.choice is not None


class WmrSlave(WmrSlaveCore, Fmi3Slave):
    """Base class of every wmr-fmu slave, FMI 3.0 co-simulation (pythonfmu3)."""

    fmi_version = "3.0"

    def __init__(self, **kwargs: Any) -> None:
        self._worst_status = 0  # the worst status logged during the current do_step
        #: Float64 variables that are not ports (time; a Model Exchange slave's states and
        #: derivatives): value reference → getter, and the message refusing to set each.
        self._extra_getters: dict[int, Callable[[], float]] = {}
        self._read_only: dict[int, str] = {}
        #: The Enumeration variables (the choices' companions): value reference → name.
        self._enumerations: dict[int, str] = {}
        super().__init__(**kwargs)
        for name in _SHADOWED:
            if self.__dict__.get(name, "") is None:
                del self.__dict__[name]
        # FMI 3.0 wants exactly one independent variable: time, after the ports (so they keep
        # the value references of the FMI 2.0 variant); read-only, the instance's time.
        self.time_value_reference: int = self.register_extra(
            TIME_VARIABLE, lambda: self.time, "is the independent variable and cannot be set",
            causality=Fmi3Causality.independent, description="simulation time", unit="s")

    def register_extra(self, name: str, getter: Callable[[], float], refusal: str, *,
                       causality: Fmi3Causality = Fmi3Causality.local, description: str = "",
                       unit: str | None = None, derivative: int | None = None) -> int:
        """Register a continuous Float64 variable that is not a port (read by ``getter``, never
        set by the host: ``refusal`` ends the error message); its value reference."""
        variable = Float64(name, causality=causality, variability=Fmi3Variability.continuous,
                           description=description, unit=unit, getter=getter,
                           derivative=derivative)
        self.register_variable(variable, nested=False)
        vr = variable.value_reference
        self._extra_getters[vr] = getter
        self._read_only[vr] = f"{name!r} {refusal}"
        return vr

    def _register_port(self, port: Port, get: Callable[[], Any],
                       set_: Callable[[Any], None]) -> int:
        common = {"causality": Fmi3Causality[port.causality],
                  "variability": Fmi3Variability[port.variability],
                  "initial": Fmi3Initial.calculated if port.causality == "output" else None,
                  "getter": get, "setter": set_}
        if is_enumeration(port):
            assert port.choice is not None
            variable: ModelVariable = Enumeration(
                port.name, start=int(port.start), declared_type=port.choice.type_name,
                description=port.choice.code_description("Enumeration"), **common)
            self.register_variable(variable, nested=False)
            self._enumerations[variable.value_reference] = port.name
            return variable.value_reference
        extra = {"unit": port.unit} if port.type == "Real" and port.unit else {}
        variable = VARIABLE_CLASSES[port.type](port.name, description=port.description,
                                               **common, **extra)
        self.register_variable(variable, nested=False)
        return variable.value_reference

    # ---------------------------------------------------------------------- logging
    def log(self, msg: str, status: Status = Status.ok, category: str | None = None,
            debug: Any = None) -> None:
        if status > self._worst_status:
            self._worst_status = int(status)
        super().log(fmi3_text(msg), status, category)

    def _refuse(self, call: str, where: str = "") -> None:
        self.log_error(fmi3_refusal(call, self.state, where))

    # ---------------------------------------------------------------------- FMI entry points
    def enter_initialization_mode(self, tolerance: float | None = None,
                                  start_time: float | None = None,
                                  stop_time: float | None = None) -> None:
        if start_time is not None and self.state is FmiState.INSTANTIATED:
            self.start_time = self.time = float(start_time)
        super().enter_initialization_mode()

    def do_step(self, current_time: float, step_size: float,  # type: ignore[override]
                *_: Any) -> Fmi3StepResult:
        self._worst_status = 0
        super().do_step(current_time, step_size)
        worst = self._worst_status
        return _STEP_RESULTS[worst] if worst else _STEP_OK

    def get_float64(self, vrs: list[int]) -> list[float]:
        extra = self._extra_getters
        if extra.keys().isdisjoint(vrs):
            return self._get("Real", vrs, 0.0)
        return [extra[vr]() if vr in extra else self._get("Real", [vr], 0.0)[0] for vr in vrs]

    def get_int32(self, vrs: list[int]) -> list[int]:
        if self._enumerations.keys().isdisjoint(vrs):
            return self._get("Integer", vrs, 0)
        return self._wrong_integer_call("fmi3GetInt32", vrs)

    def set_float64(self, vrs: list[int], values: list[float]) -> None:
        read_only = self._read_only
        if not read_only.keys().isdisjoint(vrs):
            for vr in vrs:
                if vr in read_only:
                    self.log_error(f"fmi3SetFloat64: {read_only[vr]}")
            kept = [(vr, value) for vr, value in zip(vrs, values, strict=False)
                    if vr not in read_only]
            if not kept:
                return
            vrs, values = [vr for vr, _ in kept], [value for _, value in kept]
        self._set("Real", vrs, values)

    def set_int32(self, vrs: list[int], values: list[int]) -> None:
        if self._enumerations.keys().isdisjoint(vrs):
            return self._set("Integer", vrs, values)
        self._wrong_integer_call("fmi3SetInt32", vrs)

    def _no_such_type(self, call: str, kind: str, vrs: list[int]) -> list[int]:
        for vr in vrs:
            self.log_error(f"{call}: value reference {vr} is not an {kind} variable")
        return [0] * len(vrs)

    def _wrong_integer_call(self, call: str, vrs: list[int]) -> list[int]:
        """An Int32 call naming an Enumeration, or an Int64 call naming anything else: fmi3Error
        for each such value reference, nothing read or set (zeros returned)."""
        enumerations = self._enumerations
        for vr in vrs:
            name = enumerations.get(vr)
            if call.endswith("Int32") and name is not None:
                self.log_error(f"{call}: value reference {vr} is the Enumeration {name!r}: use "
                               f"fmi3{call[4:7]}Int64")
            elif call.endswith("Int64") and name is None:
                self.log_error(f"{call}: value reference {vr} is not an Int64 or Enumeration "
                               "variable")
        return [0] * len(vrs)

    def get_int64(self, vrs: list[int]) -> list[int]:
        if self._enumerations.keys() >= set(vrs):
            return self._get("Integer", vrs, 0, "fmi3GetInt64")
        return self._wrong_integer_call("fmi3GetInt64", vrs)

    def get_uint64(self, vrs: list[int]) -> list[int]:
        return self._no_such_type("fmi3GetUInt64", "UInt64", vrs)

    def set_int64(self, vrs: list[int], values: list[int]) -> None:
        if self._enumerations.keys() >= set(vrs):
            return self._set("Integer", vrs, values, "fmi3SetInt64")
        self._wrong_integer_call("fmi3SetInt64", vrs)

    def set_uint64(self, vrs: list[int], values: list[int]) -> None:
        self._no_such_type("fmi3SetUInt64", "UInt64", vrs)
