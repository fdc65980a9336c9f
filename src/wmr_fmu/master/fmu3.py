"""FMI 3.0 instances: co-simulation through :class:`fmpy.fmi3.FMU3Slave`, model exchange through
:class:`fmpy.fmi3.FMU3Model` integrated by the master.

The runner and the signal table see an FMI 3.0 instance exactly as an FMI 2.0 one (the same
``raw_setup`` / ``raw_enter_init`` / ``raw_exit_init`` / ``raw_terminate`` hooks,
:meth:`set_values`, :meth:`release`, and :class:`Fmu3Calls` in place of
:class:`~.signals.InstanceCalls`); only this module knows the FMI 3.0 calls:

* types (:data:`~.fmu.FMI3_TYPES`): a ``Float64`` is moved with ``fmi3Get/SetFloat64`` as a
  Real, an ``Int32`` with ``fmi3Get/SetInt32`` as an Integer, an ``Enumeration`` with
  ``fmi3Get/SetInt64`` (its values are 64-bit; the signal table holds 32-bit integers: an
  Enumeration with an item outside that range is refused), a ``Boolean`` as a C ``bool``
  (the table holds 0/1 ints);
* initialisation: ``fmi3EnterInitializationMode`` takes the start and stop time FMI 2.0 gave
  to ``fmi2SetupExperiment`` (``raw_setup`` only keeps them);
* ``fmi3DoStep`` with ``noSetFMUStatePriorToCurrentPoint = true``, no event mode, no early
  return; an FMU that asks to terminate the simulation (``terminateSimulation``) stops the run
  like a Discard of ``fmi3DoStep``;
* log messages (``fmi3LogMessageCallback`` carries no instance name): each instance passes its
  own instance environment, and messages are routed by it to ``wmr_fmu.fmu.<instance>``;
* the runtime's batched entry ``wmrFmi2Batch`` is FMI 2.0 only: an FMI 3.0 instance makes one
  foreign call per FMI function, and a system with one makes no batched calls at all (the
  results are the same bit for bit, see docs/master.md).

Model exchange (:class:`Fmu3ModelInstance`): the master integrates the FMU's continuous states
with the classical fourth-order Runge–Kutta method, ``solver_steps`` equal steps per
communication step (the instance's ``solver_steps`` in the scenario, default 1), inputs held
over the communication step — the very sequence of floating-point operations of
:meth:`wmr_fmu.model.robot.UnicycleDynamics.step`, so a model exchange plant whose derivatives
are the co-simulation plant's functions reproduces its states bit for bit. Time events
(``nextEventTime``) and state events (event indicators) are not handled: an FMU that declares
event indicators is refused, one that asks for event mode after a step gets its discrete states
updated there (``fmi3EnterEventMode``, ``fmi3UpdateDiscreteStates`` until settled,
``fmi3EnterContinuousTimeMode``).
"""

from __future__ import annotations

import ctypes
import logging
import weakref
from collections.abc import Callable, Sequence
from operator import itemgetter
from typing import Any

from ..errors import WmrFmuError, indented_lines
from .fmu import (
    _CALLBACKS_KEEPALIVE,
    _LIVE_INSTANCES,
    _LOG_LEVELS,
    OK,
    WARNING,
    CallWrapper,
    FmuInstance,
    LoadedFmu,
    Variable,
    status_name,
)
from .graph import Edge
from .signals import Call, InstanceCalls, SignalTable

#: the FMI 3.0 get/set function and C type of each of the master's types
_FUNCTIONS = {"Real": ("Float64", ctypes.c_double), "Integer": ("Int32", ctypes.c_int32),
              "Enumeration": ("Int64", ctypes.c_int64), "Boolean": ("Boolean", ctypes.c_bool),
              "String": ("String", ctypes.c_char_p)}

#: instance environment (an integer handed to the FMU) → instance name, for log routing
_ENVIRONMENTS: dict[int, str] = {}
_NEXT_ENVIRONMENT = [1]


class Fmu3Instance(FmuInstance):
    """One FMI 3.0 co-simulation instance (see the module)."""

    prefix = "fmi3"

    def __init__(self, name: str, fmu: LoadedFmu, wrap: CallWrapper | None = None) -> None:
        super().__init__(name, fmu, wrap)
        self._times = (0.0, 0.0, False)  # start, stop, stop defined (from raw_setup)

    # -- life cycle --------------------------------------------------------------------------

    def _slave_class(self) -> Any:
        from fmpy.fmi3 import FMU3Slave

        return FMU3Slave

    def _instantiate_raw(self, f: dict[str, Any], env: int, callback: Any) -> Any:
        from fmpy.fmi3 import fmi3IntermediateUpdateCallback

        resources = (str(self.fmu.unzip_dir / "resources") + "/").encode("utf-8")
        self._intermediate = fmi3IntermediateUpdateCallback()  # NULL: not used
        return f["fmi3InstantiateCoSimulation"](
            self.name.encode("utf-8"), self.fmu.guid.encode("utf-8"), resources, False, True,
            False, False, None, 0, ctypes.c_void_p(env), callback, self._intermediate)

    def _no_binary(self, unzip: Any) -> str | None:
        """``"PATH has no binary for this platform …"`` when the extracted FMU lacks
        ``binaries/<platform>/<modelIdentifier>.<ext>`` (FMI 3.0 platform tuple), naming the
        platforms the archive has; else None (the loader's own message is then the one)."""
        import zipfile

        from fmpy import platform_tuple, sharedLibraryExtension

        member = f"binaries/{platform_tuple}/{self.fmu.model_identifier}{sharedLibraryExtension}"
        if (unzip / member).is_file():
            return None
        try:
            with zipfile.ZipFile(self.fmu.path) as zf:
                names = zf.namelist()
        except (OSError, zipfile.BadZipFile):
            names = []
        others = sorted({n.split("/")[1] for n in names
                         if n.startswith("binaries/") and n.count("/") >= 2 and n.split("/")[1]})
        return (f"{self.fmu.path} has no binary for this platform ({member}; it has "
                f"{'binaries for ' + ', '.join(others) if others else 'no binaries'})")

    def instantiate(self, batching: bool = True) -> None:
        """``batching`` is ignored: FMI 3.0 has no batched entry (see the module)."""
        from fmpy.fmi3 import fmi3LogMessageCallback

        unzip = self.fmu.unzip_dir
        try:
            self.slave = self._slave_class()(
                guid=self.fmu.guid, modelIdentifier=self.fmu.model_identifier,
                unzipDirectory=str(unzip), instanceName=self.name)
        except Exception as exc:
            missing = self._no_binary(unzip)
            raise WmrFmuError(f"{self.fmu.where}: " + (missing or f"cannot load the binary of "
                                                       f"{self.fmu.path}: {exc}")) from None
        env = _NEXT_ENVIRONMENT[0]
        _NEXT_ENVIRONMENT[0] += 1
        _ENVIRONMENTS[env] = self.name
        self_ref = weakref.ref(self)
        own_name = self.name

        def log(environment: Any, status: int, category: bytes | None,
                message: bytes | None) -> None:
            name = _ENVIRONMENTS.get(int(environment or 0), own_name)
            me = _LIVE_INSTANCES.get(name) or self_ref()
            if me is None:  # called after this instance was released and collected
                text = message.decode("utf-8", "replace") if message else ""
                level = _LOG_LEVELS[status] if 0 <= status < len(_LOG_LEVELS) else logging.ERROR
                logging.getLogger(f"wmr_fmu.fmu.{name}").log(level, "[%s] %s",
                                                             status_name(status),
                                                             indented_lines(text))
                return
            me._log(environment, name.encode("utf-8"), status, category, message)

        self._logger_ref = fmi3LogMessageCallback(log)
        _LIVE_INSTANCES[self.name] = self
        _CALLBACKS_KEEPALIVE.append((self._logger_ref, log))
        f = self.slave._functions
        component = self._instantiate_raw(f, env, self._logger_ref)
        if not component:
            msg = " ".join((self.last_error_message or
                            f"fmi3Instantiate{self._kind_name} returned NULL").split())
            self.dead = True
            raise WmrFmuError(f"{self.fmu.where}: cannot instantiate '{self.name}': {msg}")
        self.slave.component = component
        self.component = component
        self.instantiated = True
        self._bind(f)

    _kind_name = "CoSimulation"

    def _bind(self, f: dict[str, Any]) -> None:
        self.raw_get: dict[str, Callable[..., int]] = {}
        self.raw_set: dict[str, Callable[..., int]] = {}
        for kind, (name, _) in _FUNCTIONS.items():
            wrapped = kind != "String"
            self.raw_get[kind] = (self._wrap(f, f"fmi3Get{name}") if wrapped
                                  else f[f"fmi3Get{name}"])
            self.raw_set[kind] = (self._wrap(f, f"fmi3Set{name}") if wrapped
                                  else f[f"fmi3Set{name}"])
        if self.fmu.interface == "cs":
            self.raw_do_step = self._wrap(f, "fmi3DoStep")
        self.raw_batch = None
        enter, exit_init = f["fmi3EnterInitializationMode"], f["fmi3ExitInitializationMode"]

        def setup(component: Any, tolerance_defined: int, tolerance: float, start: float,
                  stop_defined: int, stop: float) -> int:
            self._times = (start, stop, bool(stop_defined))
            return OK

        def enter_init(component: Any) -> int:
            start, stop, stop_defined = self._times
            return int(enter(component, False, 0.0, start, stop_defined, stop))

        self.raw_setup = setup
        self.raw_enter_init = enter_init
        self.raw_exit_init = lambda component: int(exit_init(component))
        self.raw_terminate = f["fmi3Terminate"]

    def _free_instance(self) -> None:
        self.slave._functions["fmi3FreeInstance"](self.component)

    def set_values(self, variables: Sequence[tuple[Variable, Any]]) -> tuple[int, str]:
        """Set parameter values by type; returns (worst status, name of the failing one)."""
        for var, value in variables:
            vr = (ctypes.c_uint * 1)(var.value_reference)
            kind = var.type if var.type in _FUNCTIONS else "String"
            ctype = _FUNCTIONS[kind][1]
            arr = (ctype * 1)(str(value).encode("utf-8") if kind == "String" else value)
            status = self.raw_set[kind](self.component, vr, 1, arr, 1)
            if status > WARNING:
                return int(status), var.name
        return OK, ""


class Fmu3ModelInstance(Fmu3Instance):
    """One FMI 3.0 model exchange instance, integrated by the master (see the module)."""

    _kind_name = "ModelExchange"

    def __init__(self, name: str, fmu: LoadedFmu, wrap: CallWrapper | None = None,
                 solver_steps: int = 1) -> None:
        super().__init__(name, fmu, wrap)
        self.solver_steps = solver_steps

    def _slave_class(self) -> Any:
        from fmpy.fmi3 import FMU3Model

        return FMU3Model

    def _instantiate_raw(self, f: dict[str, Any], env: int, callback: Any) -> Any:
        resources = (str(self.fmu.unzip_dir / "resources") + "/").encode("utf-8")
        return f["fmi3InstantiateModelExchange"](
            self.name.encode("utf-8"), self.fmu.guid.encode("utf-8"), resources, False, True,
            ctypes.c_void_p(env), callback)

    def _bind(self, f: dict[str, Any]) -> None:
        super()._bind(f)
        comp = self.component
        count = ctypes.c_size_t()
        f["fmi3GetNumberOfEventIndicators"](comp, ctypes.byref(count))
        if count.value:
            raise WmrFmuError(f"{self.fmu.where}: '{self.name}' ({self.fmu.model_name}) declares "
                              f"event indicators ({count.value}); the master's model exchange "
                              "integrator handles no state events")
        f["fmi3GetNumberOfContinuousStates"](comp, ctypes.byref(count))
        self.n_states = n = count.value
        md = self.fmu.model_description
        for what, declared, reported in (
                ("event indicators", md.numberOfEventIndicators, 0),
                ("continuous states", md.numberOfContinuousStates, n)):
            if declared != reported:  # modelDescription.xml and binary from different builds
                raise WmrFmuError(
                    f"{self.fmu.where}: '{self.name}' ({self.fmu.model_name}): modelDescription.xml "
                    f"of {self.fmu.path} declares {declared} {what}, its binary reports {reported}")
        exit_init = f["fmi3ExitInitializationMode"]
        update = f["fmi3UpdateDiscreteStates"]
        continuous = f["fmi3EnterContinuousTimeMode"]
        enter_event = f["fmi3EnterEventMode"]
        flags = [ctypes.c_bool() for _ in range(5)]
        next_time = ctypes.c_double()
        refs = [ctypes.byref(x) for x in flags]

        def settle(component: Any) -> int:
            """Event mode → discrete states updated until settled → continuous-time mode."""
            for _ in range(100):
                st = int(update(component, *refs, ctypes.byref(next_time)))
                if st > WARNING:
                    self.failed_call = "fmi3UpdateDiscreteStates"
                    return st
                if flags[1].value:  # terminateSimulation
                    self.failed_call = "fmi3UpdateDiscreteStates (terminateSimulation)"
                    return 2
                if not flags[0].value:
                    break
            else:
                self.failed_call = "fmi3UpdateDiscreteStates (did not settle in 100 iterations)"
                return 2
            st = int(continuous(component))
            if st > WARNING:
                self.failed_call = "fmi3EnterContinuousTimeMode"
            return st

        def exit_and_settle(component: Any) -> int:
            st = int(exit_init(component))  # → event mode
            return st if st > WARNING else settle(component)

        self.raw_exit_init = exit_and_settle
        self.failed_call = ""
        set_time = self._wrap(f, "fmi3SetTime")
        set_states = self._wrap(f, "fmi3SetContinuousStates")
        get_states = f["fmi3GetContinuousStates"]
        get_derivatives = self._wrap(f, "fmi3GetContinuousStateDerivatives")
        completed = self._wrap(f, "fmi3CompletedIntegratorStep")
        x_c = (ctypes.c_double * max(n, 1))()
        d_c = (ctypes.c_double * max(n, 1))()
        enter_event_flag, terminate_flag = ctypes.c_bool(), ctypes.c_bool()
        idx = range(n)
        failed = [OK]  # the status of the call that failed in derivative()

        def derivative(t: float, x: list[float]) -> list[float] | None:
            """The derivatives at (t, x), or None (failed_call and failed[0] say why)."""
            st = int(set_time(comp, t))
            if st > WARNING:
                self.failed_call, failed[0] = "fmi3SetTime", st
                return None
            x_c[:n] = x
            st = int(set_states(comp, x_c, n))
            if st > WARNING:
                self.failed_call, failed[0] = "fmi3SetContinuousStates", st
                return None
            st = int(get_derivatives(comp, d_c, n))
            if st > WARNING:
                self.failed_call, failed[0] = "fmi3GetContinuousStateDerivatives", st
                return None
            return d_c[:n]

        def do_step(component: Any, t0: float, h: float, _no_set_prior: int) -> int:
            """RK4, ``solver_steps`` steps over [t0, t0 + h] with the inputs held (the formula
            of :meth:`wmr_fmu.model.robot.UnicycleDynamics.step`)."""
            self.failed_call = ""
            st = int(get_states(comp, x_c, n))
            if st > WARNING:
                self.failed_call = "fmi3GetContinuousStates"
                return st
            x = x_c[:n]
            substeps = self.solver_steps
            dt = h / substeps
            half = 0.5 * dt
            for k in range(substeps):
                ts = t0 + k * dt
                k1 = derivative(ts, x)
                if k1 is None:
                    return failed[0]
                k2 = derivative(ts + half, [x[i] + half * k1[i] for i in idx])
                if k2 is None:
                    return failed[0]
                k3 = derivative(ts + half, [x[i] + half * k2[i] for i in idx])
                if k3 is None:
                    return failed[0]
                k4 = derivative(ts + dt, [x[i] + dt * k3[i] for i in idx])
                if k4 is None:
                    return failed[0]
                x = [x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in idx]
            t1 = t0 + h
            st = set_time(comp, t1)
            if st > WARNING:
                self.failed_call = "fmi3SetTime"
                return st
            x_c[:n] = x
            st = set_states(comp, x_c, n)
            if st > WARNING:
                self.failed_call = "fmi3SetContinuousStates"
                return st
            st = completed(comp, True, ctypes.byref(enter_event_flag),
                           ctypes.byref(terminate_flag))
            if st > WARNING:
                self.failed_call = "fmi3CompletedIntegratorStep"
                return st
            if terminate_flag.value:
                self.failed_call = "fmi3CompletedIntegratorStep (terminateSimulation)"
                return 2
            if enter_event_flag.value:
                st = int(enter_event(comp))
                if st > WARNING:
                    self.failed_call = "fmi3EnterEventMode"
                    return st
                return settle(comp)
            return OK

        self.raw_do_step = do_step


def instance_for(name: str, fmu: LoadedFmu, wrap: CallWrapper | None = None,
                 solver_steps: int = 1) -> FmuInstance:
    """The instance class the FMU needs: FMI 2.0, FMI 3.0 co-simulation or model exchange."""
    if fmu.fmi_version == 2:
        return FmuInstance(name, fmu, wrap=wrap)
    if fmu.interface == "me":
        return Fmu3ModelInstance(name, fmu, wrap=wrap, solver_steps=solver_steps)
    return Fmu3Instance(name, fmu, wrap=wrap)


class Fmu3Calls:
    """:class:`~.signals.InstanceCalls` of an FMI 3.0 instance: the same ``read``, ``write``,
    ``step``, ``keep`` (and ``commit``, ``steps_done``, ``run``), no ``batch``."""

    def __init__(self, inst: Fmu3Instance, table: SignalTable, incoming: Sequence[Edge],
                 step_seconds: float, every_write: bool = False) -> None:
        self.inst = inst
        self.failed = ""
        comp = inst.component
        fn_names = {k: n for k, (n, _) in _FUNCTIONS.items()}

        # reads: (function, vrs, n, buffer, copy into the table or None, name)
        getters: list[tuple[Any, Any, int, Any, Callable[[], None] | None, str]] = []
        for kind, variables, view in table.output_views(inst.name):
            if not variables:
                continue
            for v in variables:
                if any(not -(2**31) <= value < 2**31 for _, value in v.items):
                    raise WmrFmuError(f"{inst.fmu.where}: '{inst.name}.{v.name}': an item of its "
                                      "Enumeration does not fit a 32-bit integer")
            # the table's view holds this group; FMI 3.0 may need one call per type in it
            by_type: dict[str, list[int]] = {}
            for k, v in enumerate(variables):
                by_type.setdefault(v.type if kind == "Integer" else kind, []).append(k)
            for vtype, positions in by_type.items():
                vrs = (ctypes.c_uint * len(positions))(
                    *[variables[k].value_reference for k in positions])
                name = f"fmi3Get{fn_names[vtype]}"
                direct = vtype in ("Real", "Integer") and len(positions) == len(variables)
                if direct:
                    getters.append((inst.raw_get[vtype], vrs, len(positions), view, None, name))
                    continue
                buf = (_FUNCTIONS[vtype][1] * len(positions))()

                def copy(buf: Any = buf, view: Any = view, positions: list[int] = positions,
                         ) -> None:
                    for j, k in enumerate(positions):
                        view[k] = int(buf[j])

                getters.append((inst.raw_get[vtype], vrs, len(positions), buf, copy, name))

        groups: dict[str, tuple[list[int], list[int]]] = {k: ([], []) for k in
                                                          ("Real", "Integer", "Enumeration",
                                                           "Boolean")}
        for e in incoming:
            var = inst.fmu.variables[e.target_var]
            src = (e.source_instance, e.source_var)
            groups[var.type][0].append(var.value_reference)
            groups[var.type][1].append(table.real_pos[src] if var.type == "Real"
                                       else table.int_pos[src])
        setters = []
        for kind, (vrs_list, sources) in groups.items():
            if not vrs_list:
                continue
            source = table.real_c if kind == "Real" else table.int_c
            values = (_FUNCTIONS[kind][1] * len(vrs_list))()
            gather: Callable[[Any], Any] = (
                (lambda t, k=sources[0]: (t[k],)) if len(sources) == 1 else itemgetter(*sources))
            setters.append((gather, source, inst.raw_set[kind],
                            (ctypes.c_uint * len(vrs_list))(*vrs_list), len(vrs_list), values,
                            f"fmi3Set{fn_names[kind]}"))
        getters_t, setters_t = tuple(getters), tuple(setters)
        h = step_seconds
        held = table.held
        real_c, int_c = table.real_c, table.int_c
        rs, ints, held_ints = table.held_slices(inst.name)
        has_ints = ints.stop > ints.start
        stamps = table.stamps
        me, count = table.names.index(inst.name), len(table.names)
        source_index = sorted({table.names.index(e.source_instance) for e in incoming})
        written = -1

        def newest() -> int:
            return max((stamps[k] for k in source_index), default=0)

        def read(t: float = 0.0) -> int:
            for fn, vrs, n, vals, copy, name in getters_t:
                st = fn(comp, vrs, n, vals, n)
                if st > 1:
                    self.failed = name
                    return st
                if copy is not None:
                    copy()
            stamps[count] += 1
            stamps[me] = stamps[count]
            return 0

        def write(t: float = 0.0) -> int:
            nonlocal written
            if newest() <= written and not every_write:
                return 0  # no source read since the last write: the FMU holds these values
            written = stamps[count]
            for gather, src, fn, vrs, n, vals, name in setters_t:
                vals[:] = gather(src)
                st = fn(comp, vrs, n, vals, n)
                if st > 1:
                    self.failed = name
                    written = -1
                    return st
            return 0

        steps = 0
        me_model = isinstance(inst, Fmu3ModelInstance)
        do_step = inst.raw_do_step
        flags = [ctypes.c_bool() for _ in range(3)]
        last_time = ctypes.c_double()
        refs = (*[ctypes.byref(x) for x in flags], ctypes.byref(last_time))
        terminate = flags[1]

        def step(t: float) -> int:
            nonlocal steps
            if me_model:
                st = do_step(comp, t, h, True)
                if st > 1:
                    self.failed = inst.failed_call or "the model exchange step"
                    return st
            else:
                st = do_step(comp, t, h, True, *refs)
                if st > 1:
                    self.failed = "fmi3DoStep"
                    return st
                if terminate.value:
                    self.failed = "fmi3DoStep (terminateSimulation)"
                    return 2
            steps += 1
            return st

        def steps_done() -> int:
            return steps

        def keep(t: float = 0.0) -> int:
            held[rs] = real_c[rs]
            if has_ints:
                held[held_ints] = int_c[ints]
            return 0

        def commit(t: float = 0.0) -> int:  # never staged (no batch): a plain read
            return read(t)

        self.commit: Call = commit
        self.batch: Callable[[Sequence[str]], Call] | None = None
        self.read: Call | None = read if getters_t else None
        self.write: Call | None = write if setters_t else None
        self.step: Call = step
        self.keep: Call | None = keep if table.recorded_from(inst.name) else None
        self.steps_done: Callable[[], int] = steps_done

    run = InstanceCalls.run


def calls_for(inst: FmuInstance, table: SignalTable, incoming: Sequence[Edge],
              step_seconds: float, every_write: bool = False) -> Any:
    """:class:`~.signals.InstanceCalls` or, for an FMI 3.0 instance, :class:`Fmu3Calls`."""
    if isinstance(inst, Fmu3Instance):
        return Fmu3Calls(inst, table, incoming, step_seconds, every_write)
    return InstanceCalls(inst, table, incoming, step_seconds, every_write=every_write)
