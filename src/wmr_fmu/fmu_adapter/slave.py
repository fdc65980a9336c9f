"""``WmrSlaveCore``: the FMI plumbing every wmr-fmu slave shares (entry points, checks, FMU state).

The core is framework-neutral; ``WmrSlave`` is it on top of a framework: :mod:`.fmi2`
(pythonfmu's ``Fmi2Slave``, FMI 2.0) or :mod:`.fmi3` (pythonfmu3's ``Fmi3Slave``, FMI 3.0), the
one the package exports chosen at build time (see :mod:`wmr_fmu.fmubuild3`).
A slave script subclasses :class:`WmrSlave`, declares its ports in :meth:`WmrSlave.declare`
(name, type, causality, unit, start, description, min/max; choices with their Integer companions;
see :mod:`.ports`) and implements
three hooks:

- :meth:`WmrSlave.setup` — build the model objects from the parameters (``ValueError`` from the
  model names the parameter; it becomes fmi2Error of ``fmi2ExitInitializationMode``);
- :meth:`WmrSlave.update_outputs` — compute the outputs at the current time (called at the end of
  initialisation, so every output is valid before the first step);
- :meth:`WmrSlave.advance` — advance the model over one communication step.

and optionally :meth:`WmrSlave.parameter_warnings` (warnings logged when initialisation ends).

Everything else lives here, once:

- **The FMI state machine** (:mod:`.state`): :attr:`WmrSlave.state` is the instance's FMI state;
  every entry point first checks that its call is allowed there (else fmi2Error naming the call
  and the state), and every message the slave logs moves the state as its status says (a logged
  fmi2Error enters *error*, whatever logged it).
- **Errors never escape the slave** (the FMU binary would report an escaped exception as
  fmi2Fatal and refuse the instance from then on). Every FMI entry point catches its exceptions
  and logs an ``fmi2Error`` message; the FMU binary (the wmr-fmu runtime, see
  ``fmi_runtime/wmr_fmi_runtime.c``) returns the worst status logged during a call, so the host
  gets fmi2Error with that message.
- **Input and output checks**: a NaN/inf Real input makes ``fmi2DoStep`` fail naming the port;
  a non-finite output is never published (the step fails naming the output and the previous
  outputs stay).
- **FMU state**: ``fmi2GetFMUstate``/``fmi2SetFMUstate``/serialisation capture every port value,
  the time, the FMI state and the attributes a slave lists in ``state_attributes`` (integrator
  state, estimates, noise generator, held commands, latency buffers), deep-copied so a restored
  instance replays bit-identically. Serialised states are pickled (the host owns them).

Imports only the standard library (bundled in every FMU, whichever FMI version).
"""

from __future__ import annotations

import copy
import math
import pickle
from collections.abc import Callable
from operator import itemgetter
from typing import Any, ClassVar

from .ports import PortTable, coerce
from .state import FmiState, after_status, allowed, refusal
from .state import Status as Fmi2Status

#: Header of a serialised FMU state (format version 2: the FMI state is stored by name).
STATE_MAGIC = b"WMRFMU-STATE-2\n"

_INSTANTIATED = FmiState.INSTANTIATED
_INITIALIZATION_MODE = FmiState.INITIALIZATION_MODE
_STEP_COMPLETE = FmiState.STEP_COMPLETE
_TERMINATED = FmiState.TERMINATED
#: States in which outputs made stale by new inputs (or a lazy step) are recomputed when read.
_COMPUTING = frozenset({_STEP_COMPLETE, _TERMINATED})
_KINDS = ("Real", "Integer", "Boolean", "String")
_isfinite = math.isfinite
_GET_NAMES = {kind: f"fmi2Get{kind}" for kind in _KINDS}
_SET_NAMES = {kind: f"fmi2Set{kind}" for kind in _KINDS}


class StepError(Exception):
    """A failure inside a slave hook that must be reported as fmi2Error (message is logged)."""


def _sum_finite(values: Any) -> bool:
    """True when the sum of ``values`` is finite (then every one is: see
    :meth:`WmrSlaveCore._inputs_finite`); False for anything else, a value that is not a number
    included (``fmi2DoStep`` then checks and names it)."""
    try:
        return _isfinite(sum(values))
    except TypeError:
        return False


def _reraise(exc: BaseException) -> Callable[[], Any]:
    """An action for :meth:`WmrSlave._guarded` that raises ``exc`` again (so an exception
    caught on an inlined hot path is reported exactly as ``_guarded`` reports it)."""

    def action() -> Any:
        raise exc

    return action


class WmrSlaveCore(PortTable):
    """Base class of every wmr-fmu slave: ports, FMI state machine, checks, FMU state (a mixin in
    front of the FMI framework's slave class: see :mod:`.fmi2`, :mod:`.fmi3`)."""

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
        #: The FMI state (``fmi2Reset``: the runtime creates a new slave, so *instantiated*).
        self.state = _INSTANTIATED
        self.time = 0.0
        self.start_time = 0.0
        self.outputs_stale = False  # feed-through outputs wait for a recomputation
        self.initial_outputs_stale = False  # initial unknowns in Initialization Mode (see below)
        #: the Real inputs were found finite and not set since (by fmi2DoStep or a feed-through
        #: slave's output refresh): fmi2DoStep need not sum them again
        self.inputs_known_finite = False
        self._init_ports()
        self.declare()
        self._declare_companions()  # the choices' Integer companions, after every other port
        self._build_tables(self.direct_feedthrough)
        #: per kind, (references, names or getter) of the last hot-path set / get: the runtime
        #: passes the same tuple object while the references do not change
        self._last_set: dict[str, tuple[Any, tuple[str, ...]] | None] = dict.fromkeys(_KINDS)
        self._last_get: dict[str, tuple[Any, Callable[[dict], tuple]] | None] = dict.fromkeys(
            _KINDS)

    # ---------------------------------------------------------------------- slave hooks
    def declare(self) -> None:  # pragma: no cover - every slave overrides it
        raise NotImplementedError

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

    @property
    def in_initialization(self) -> bool:
        """True in Initialization Mode, while outputs are only provisional initial unknowns."""
        return self.state is _INITIALIZATION_MODE

    # ---------------------------------------------------------------------- logging
    def log(self, msg: str, status: Fmi2Status = Fmi2Status.ok, category: str | None = None,
            debug: Any = None) -> None:
        """Queue a message for the host; a discard, error or fatal message moves the FMI state
        (:func:`.state.after_status`), so the state always matches the status the host gets."""
        super().log(msg, status, category)
        if status >= Fmi2Status.discard:
            self.state = after_status(self.state, int(status))

    def log_error(self, message: str) -> None:
        self.log(message, Fmi2Status.error, category="logStatusError")

    def log_warning(self, message: str) -> None:
        self.log(message, Fmi2Status.warning, category="logStatusWarning")

    def log_info(self, message: str) -> None:
        self.log(message, Fmi2Status.ok, category="logAll")

    def _refuse(self, call: str, where: str = "") -> None:
        """Report ``call`` as not allowed in the current state (fmi2Error, state *error*)."""
        self.log_error(refusal(call, self.state, where))

    def _guarded(self, what: str, action: Callable[[], Any], default: Any = None) -> Any:
        try:
            return action()
        except StepError as exc:
            self.log_error(f"{what}: {exc}")
        except ValueError as exc:
            self.log_error(f"{what}: invalid value: {exc}")
        except Exception as exc:  # anything else: report, never let it reach pythonfmu
            self.log_error(f"{what}: internal error {type(exc).__name__}: {exc}")
        return default

    # ---------------------------------------------------------------------- checks
    def _check_finite(self, causality: str, what: str) -> None:
        for name in self.names(causality, "Real"):
            value = self.values[name]
            if not math.isfinite(value):
                raise StepError(f"{what} {name!r} is {value!r}; it must be finite")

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

    # ---------------------------------------------------------------------- FMI entry points
    def setup_experiment(
        self, start_time: float = 0.0, stop_time: float | None = None, tolerance: float | None = None
    ) -> None:
        if self.state is not _INSTANTIATED:
            return self._refuse("fmi2SetupExperiment")
        self.start_time = float(start_time)
        self.time = float(start_time)

    def enter_initialization_mode(self) -> None:
        if self.state is not _INSTANTIATED:
            return self._refuse("fmi2EnterInitializationMode")
        self.state = _INITIALIZATION_MODE
        self.initial_outputs_stale = True

    def exit_initialization_mode(self) -> None:
        if self.state is not _INITIALIZATION_MODE:
            return self._refuse("fmi2ExitInitializationMode")

        # Initialised from here on (a slave's update_outputs sees the end of initialisation,
        # not the provisional initial unknowns); any failure below logs fmi2Error: error state.
        self.state = _STEP_COMPLETE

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

        self._guarded("initialization failed", initialize)

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.state is not _STEP_COMPLETE:
            self._refuse("fmi2DoStep", f" at t={current_time!r}")
            return False

        # The hot path: no closure, no per-step dicts; checks by C-level sums (see
        # _inputs_finite); the error handling is that of _guarded, inlined.
        previous = None
        try:
            if not (step_size > 0.0 and math.isfinite(step_size)):
                raise StepError(f"communication step size must be > 0, got {step_size!r}")
            if not self.inputs_known_finite:
                if not self._inputs_finite():
                    self._check_finite("input", "input")  # raises, naming the port
                self.inputs_known_finite = True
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
        if not allowed("fmi2Terminate", self.state):
            return self._refuse("fmi2Terminate")
        self.state = _TERMINATED

    # Getters and setters: never raise into pythonfmu.
    def _refresh_outputs(self) -> None:
        """Recompute feedthrough outputs after an input change (skipped on non-finite inputs,
        which the next doStep reports)."""
        self.outputs_stale = False
        if not self._inputs_finite():
            return
        self.inputs_known_finite = True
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
        values = dict(self.values)
        try:
            self._check_finite("parameter", "parameter")
            self._check_finite("input", "input")
            self.setup()
            self.update_outputs()
            self._check_outputs(self._output_values(values))
        except Exception:  # reported by fmi2ExitInitializationMode
            self.values.update(values)
            self.inputs_known_finite = False

    def _get(self, kind: str, vrs: list[int], fallback: Any, call: str | None = None) -> list[Any]:
        """The values of ports of type ``kind`` (``call``: the FMI call named in messages, default
        ``fmi2Get<kind>``; an FMI 3.0 Enumeration is an Integer port read by fmi3GetInt64)."""
        state = self.state
        if state is not _STEP_COMPLETE:  # off the hot path: is the call allowed, and what to do
            if not allowed(_GET_NAMES[kind], state):
                self._refuse(call or _GET_NAMES[kind])
                return [fallback] * len(vrs)
            if state is _INITIALIZATION_MODE and self.initial_outputs_stale:
                self._initial_outputs()
            if self.outputs_stale and state in _COMPUTING:
                self._refresh_outputs()
        elif self.outputs_stale:
            self._refresh_outputs()
        values = self.values
        last = self._last_get[kind]
        if last is not None and last[0] is vrs:  # the references of the previous call
            return list(last[1](values))
        try:  # the hot path: every reference valid (C-level maps, no Python loop)
            names = tuple(map(self._name_by_vr[kind].__getitem__, vrs))
        except KeyError:
            pass
        else:
            if type(vrs) is tuple and len(names) > 1:
                # the runtime hands over the same tuple while the references stay the same
                # (it holds them, and so do we): one C-level itemgetter from then on
                self._last_get[kind] = (vrs, itemgetter(*names))
            return list(map(values.__getitem__, names))
        by_vr = self._ports_by_vr[kind]
        out = []
        for vr in vrs:
            port = by_vr.get(vr)
            if port is None:
                self.log_error(f"{call or _GET_NAMES[kind]}: value reference {vr} is not a {kind} "
                               "variable")
                out.append(fallback)
            else:
                out.append(values[port.name])
        return out

    def _set(self, kind: str, vrs: list[int], values: list[Any], call: str | None = None) -> None:
        """Set ports of type ``kind`` (``call``: as for :meth:`_get`, default ``fmi2Set<kind>``)."""
        state = self.state
        if state is _STEP_COMPLETE:
            last = self._last_set[kind]
            if last is not None and last[0] is vrs:  # the inputs of the previous call
                names: tuple[str, ...] | None = last[1]
            elif self._input_vrs[kind].issuperset(vrs):  # inputs only: no further checks
                names = tuple(map(self._name_by_vr[kind].__getitem__, vrs))
                if type(vrs) is tuple:  # the runtime's tuple, the same while the set is
                    self._last_set[kind] = (vrs, names)
            else:
                names = None
            if names is not None:  # the hot path
                own = self.values
                if kind == "Real":
                    # the runtime hands over Python floats (PyFloat_FromDouble): stored as is
                    # (a loop of stores: cheaper than dict.update(zip(...)) for a few values)
                    for name, value in zip(names, values, strict=False):
                        own[name] = value
                    if self.inputs_known_finite:
                        self.inputs_known_finite = _sum_finite(values)
                else:
                    for name, value in zip(names, values, strict=False):
                        own[name] = coerce(kind, value)
                if vrs and self._feedthrough_inputs:
                    self.outputs_stale = True
                return
        if not allowed(_SET_NAMES[kind], state):
            return self._refuse(call or _SET_NAMES[kind])
        call = call or _SET_NAMES[kind]
        by_vr = self._ports_by_vr[kind]
        for vr, value in zip(vrs, values, strict=False):
            port = by_vr.get(vr)
            if port is None:
                self.log_error(f"{call}: value reference {vr} is not a {kind} variable")
                continue
            if port.causality == "output":
                self.log_error(f"{call}: {port.name!r} is an output and cannot be set")
                continue
            if port.causality == "parameter" and state is _STEP_COMPLETE:
                self.log_error(f"{call}: parameter {port.name!r} is fixed after initialization")
                continue
            self.values[port.name] = coerce(kind, value)
            self.inputs_known_finite = False
            if port.causality == "input" and self.direct_feedthrough:
                self.outputs_stale = True
            if state is _INITIALIZATION_MODE:
                self.initial_outputs_stale = True

    def get_real(self, vrs: list[int]) -> list[float]:
        # the hot path of :meth:`_get` (the references of the previous call, outputs current),
        # without its frame; everything else goes there
        if self.state is _STEP_COMPLETE and not self.outputs_stale:
            last = self._last_get["Real"]
            if last is not None and last[0] is vrs:
                return list(last[1](self.values))
        return self._get("Real", vrs, 0.0)

    def get_integer(self, vrs: list[int]) -> list[int]:
        return self._get("Integer", vrs, 0)

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        return self._get("Boolean", vrs, False)

    def get_string(self, vrs: list[int]) -> list[str]:
        return self._get("String", vrs, "")

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        # the hot path of :meth:`_set` (the inputs of the previous call), without its frame
        if self.state is _STEP_COMPLETE:
            last = self._last_set["Real"]
            if last is not None and last[0] is vrs:
                own = self.values
                for name, value in zip(last[1], values, strict=False):
                    own[name] = value
                # finite before and these finite: still finite (one C-level sum of the new
                # values instead of all inputs at the next step; see _inputs_finite)
                if self.inputs_known_finite:
                    self.inputs_known_finite = _sum_finite(values)
                if vrs and self._feedthrough_inputs:
                    self.outputs_stale = True
                return
        self._set("Real", vrs, values)

    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        self._set("Integer", vrs, values)

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        self._set("Boolean", vrs, values)

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        self._set("String", vrs, values)

    # ---------------------------------------------------------------------- FMU state
    def _get_fmu_state(self) -> dict[str, Any]:
        if not allowed("fmi2GetFMUstate", self.state):
            self._refuse("fmi2GetFMUstate")
            return {}

        def capture() -> dict[str, Any]:
            internal = {name: getattr(self, name, None) for name in self.state_attributes}
            return copy.deepcopy(
                {
                    "class": type(self).__name__,
                    "values": self.values,
                    "time": self.time,
                    "start_time": self.start_time,
                    "fmi_state": self.state.value,
                    "outputs_stale": self.outputs_stale,
                    "initial_outputs_stale": self.initial_outputs_stale,
                    "internal": internal,
                }
            )

        return self._guarded("fmi2GetFMUstate", capture, default={})

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        if not allowed("fmi2SetFMUstate", self.state):
            return self._refuse("fmi2SetFMUstate")

        def restore() -> None:
            if state.get("class") != type(self).__name__:
                raise StepError(
                    f"the state belongs to {state.get('class')!r}, not {type(self).__name__!r}"
                )
            restored = copy.deepcopy(state)
            fmi_state = FmiState(restored["fmi_state"])
            self.values.clear()
            self.values.update(restored["values"])
            self.inputs_known_finite = False
            self.time = restored["time"]
            self.start_time = restored["start_time"]
            self.outputs_stale = restored["outputs_stale"]
            self.initial_outputs_stale = restored["initial_outputs_stale"]
            for name, value in restored["internal"].items():
                setattr(self, name, value)
            self.state = fmi_state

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
