"""Loading FMUs and driving one instance through :class:`fmpy.fmi2.FMU2Slave` (our own FMUs:
through :class:`.native.NativeSlave`, without FMPy; extracted once into :mod:`.fmu_cache`).

* :class:`LoadedFmu` — one ``.fmu`` file: model description read and checked once, extracted
  once into a temporary directory whose path is safe for pythonfmu's stock binary (ASCII
  letters, digits, ``_ . / -`` only; ``%``, ``#``, ``+`` or non-ASCII characters crash its
  instantiate). Our own FMUs' runtime takes any path; scenario script FMUs and pythonfmu FMUs
  from elsewhere still carry the stock binary.
* :class:`FmuInstance` — one instance with logging on; FMU messages go to the Python logger
  ``wmr_fmu.fmu.<instance>``. The instance remembers the last message with status Error/Fatal
  (reported in ``meta.json``) and once a call returned Error or Fatal it is never called again,
  except ``fmi2FreeInstance`` after Error (after Fatal not even that: pythonfmu has already
  destroyed the instance, and freeing it again corrupts the heap).

The raw C functions of the FMU are used on the hot path (``fmi2DoStep``, ``fmi2GetReal``, …) with
value-reference and value arrays allocated once; fmpy's convenience wrappers, which allocate on
every call and raise on status, are used only during set-up.
"""

from __future__ import annotations

import ctypes
import logging
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..archive_safety import (
    _C_IDENTIFIER,
    extraction_dir,
    open_archive,
    read_model_description,
    remove_extraction,
    safe_temp_dir,  # noqa: F401 - re-exported (sweep bundles)
)
from ..errors import WmrFmuError, indented_lines
from . import fmu_cache, native

if TYPE_CHECKING:
    from fmpy.fmi2 import FMU2Slave

STATUS_NAMES = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4

#: Logger callbacks handed to FMUs stay alive for the whole process: an FMU may keep the pointer
#: and call it after its instance was freed (pythonfmu does when an instance failed), and a freed
#: ctypes thunk would then crash the interpreter.
_CALLBACKS_KEEPALIVE: list[Any] = []

#: Unload each FMU's shared library when its instance is freed (dlopen reference-counts, so a
#: library shared by several instances stays loaded until the last one is freed).
UNLOAD_LIBRARIES = True

#: Instances by name while they exist (for routing log messages).
_LIVE_INSTANCES: dict[str, FmuInstance] = {}

_LOG_LEVELS = (logging.DEBUG, logging.WARNING, logging.WARNING, logging.ERROR, logging.ERROR,
               logging.INFO)


#: Our C runtime's batched entry point (``fmi_runtime/wmr_fmi_runtime.c``): the listed
#: fmi2Set*/fmi2Get*/fmi2DoStep calls of one instance in one foreign call.
BATCH_FUNCTION = "wmrFmi2Batch"
#: the same as a Python builtin bound to one list of calls (a foreign call costs ≈ 1 µs more)
PY_BATCH_FUNCTION = "wmrFmi2PyBatch"
#: its call codes
BATCH_SET = {"Real": 0, "Integer": 1, "Boolean": 2}
BATCH_GET = {"Real": 3, "Integer": 4, "Boolean": 5}
BATCH_STEP = 6


class BatchCall(ctypes.Structure):
    """One call of a ``wmrFmi2Batch`` (``WmrFmi2Call`` in the C runtime)."""

    _fields_ = [("op", ctypes.c_int), ("vr", ctypes.POINTER(ctypes.c_uint)),
                ("nvr", ctypes.c_size_t), ("values", ctypes.c_void_p)]


def _other_platform(member: str) -> bool:
    """Whether an archive member is a binary for another platform than this one's (FMPy's)."""
    parts = member.replace("\\", "/").split("/")
    # FMI 2.0 names the folder linux64, FMI 3.0 x86_64-linux
    return (len(parts) > 2 and parts[0] == "binaries"
            and parts[1] not in (native.PLATFORM, native.PLATFORM_TUPLE))


def status_name(status: int) -> str:
    return STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else f"status {status}"


@dataclass(frozen=True)
class Variable:
    """The parts of an FMU model variable the master needs."""

    name: str
    value_reference: int
    type: str  # Real | Integer | Boolean | String | Enumeration
    causality: str
    variability: str
    unit: str | None
    start: str | None
    #: the type as the FMU's model description names it where that differs from ``type``
    #: (FMI 3.0: ``Float64`` is ``Real``, ``Int32`` is ``Integer``); see :func:`type_label`
    declared: str | None = None
    #: an Enumeration's items (name → value) from its declared type
    items: tuple[tuple[str, int], ...] = ()


#: FMI 3.0 types the master handles, by the FMI 2.0 name it uses for them (same C types: a
#: Float64 is a double like a Real, an Int32 an int like an Integer; Enumeration values are
#: Int64 in FMI 3.0 and moved with fmi3Get/SetInt64; Boolean is a C bool, not an int)
FMI3_TYPES = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String",
              "Enumeration": "Enumeration"}


def type_label(var: Variable) -> str:
    """The variable's type as its FMU names it (``Float64`` for an FMI 3.0 one)."""
    return var.declared or var.type


class LoadedFmu:
    """One FMU file: model description and extraction, shared by all its instances."""

    def __init__(self, path: Path, where: str) -> None:
        self.path = path
        self.where = where
        if not path.is_file():
            raise WmrFmuError(f"{where}: FMU file not found: {path}")
        #: the extraction in the cache of extracted FMUs (:mod:`.fmu_cache`), shared with other
        #: processes (never removed by :meth:`cleanup`), or None
        self.cache_entry: Path | None = None
        #: whether this platform's binary is our C runtime (loaded without FMPy)
        self.own_runtime = False
        self._digest = ""
        md = self._read(path, where)
        if md.fmiVersion not in ("2.0", "3.0"):
            raise WmrFmuError(f"{where}: {path} is FMI {md.fmiVersion}, only FMI 2.0 and 3.0 "
                              "are supported")
        #: 2 or 3 (FMI 3.0 instances: :mod:`.fmu3`)
        self.fmi_version = 2 if md.fmiVersion == "2.0" else 3
        #: ``"cs"`` (co-simulation) or ``"me"`` (model exchange, FMI 3.0 only: the master
        #: integrates it, :class:`.fmu3.Fmu3ModelInstance`); co-simulation when it has both
        self.interface = "cs"
        if md.coSimulation is None:
            if self.fmi_version == 2 or md.modelExchange is None:
                raise WmrFmuError(f"{where}: {path} is not a co-simulation FMU"
                                  + (" (FMI 2.0 model exchange is not supported)"
                                     if md.modelExchange is not None else ""))
            self.interface = "me"
        self.model_description = md
        self.guid: str = md.guid  # FMI 3.0: the instantiationToken
        self.model_identifier: str = (md.coSimulation or md.modelExchange).modelIdentifier
        self.model_name: str = md.modelName
        self.generation_tool: str | None = md.generationTool
        units = {u.name: u for u in md.unitDefinitions}
        self.unit_definitions = units
        self.variables: dict[str, Variable] = {}
        for v in md.modelVariables:
            unit = v.unit
            if unit is None and v.declaredType is not None:
                unit = v.declaredType.unit
            kind, declared = v.type, None
            if self.fmi_version == 3:
                kind = FMI3_TYPES.get(v.type, v.type)  # other FMI 3.0 types: unsupported
                declared = v.type if kind != v.type else None
            items: tuple[tuple[str, int], ...] = ()
            if v.type == "Enumeration" and v.declaredType is not None:
                items = tuple((i.name, int(i.value)) for i in v.declaredType.items)
            self.variables[v.name] = Variable(
                name=v.name,
                value_reference=int(v.valueReference),
                type=kind,
                causality=v.causality,
                variability=v.variability,
                unit=unit,
                start=v.start,
                declared=declared,
                items=items,
            )
        # direct feed-through: output name -> the input names it depends on
        inputs = [v.name for v in md.modelVariables if v.causality == "input"]
        self.feedthrough: dict[str, tuple[str, ...]] = {}
        for unknown in md.outputs:
            if unknown.dependencies is None:  # not declared: depends on every input (FMI 2/3)
                deps = tuple(inputs)
            else:
                deps = tuple(d.name for d in unknown.dependencies if d.causality == "input")
            self.feedthrough[unknown.variable.name] = deps
        self._unzip_dir: Path | None = None

    def _read(self, path: Path, where: str) -> Any:
        """The model description; our own FMUs' read without FMPy (:mod:`.native`), from the cache
        of extracted FMUs when it holds this file's bytes."""
        root = fmu_cache.cache_root() if native.own_runtime_platform() else None
        digest = ""
        if root is not None:
            try:
                digest = fmu_cache.file_digest(path)
            except OSError:  # (reported by the archive reader below, as without the cache)
                root = None
        if root is not None:
            entry = fmu_cache.lookup(root, digest)
            if entry is not None and (entry / native.RUNTIME_MANIFEST).is_file():
                try:
                    md = native.read_description((entry / "modelDescription.xml").read_bytes())
                except OSError:
                    md = None
                if md is not None and self._plain_identifier(md):
                    self.cache_entry, self.own_runtime, self._digest = entry, True, digest
                    return md
            self._digest = digest
        # names, declared and actual sizes, ratio and CRC of every member (bounded memory and
        # time whatever the archive), then the model description (modelIdentifier checked)
        with open_archive(path, kind="FMU", where=where) as archive:
            data = archive.read("modelDescription.xml") if "modelDescription.xml" in archive else b""
            md = native.read_description(data) if b"wmr-fmu" in data else None
            if md is not None and self._plain_identifier(md):
                archive.verify_all()
                self.own_runtime = (native.RUNTIME_MANIFEST in archive
                                    and native.own_runtime_platform())
                return md
        return read_model_description(path, where, verify=True)

    @staticmethod
    def _plain_identifier(md: Any) -> bool:
        """(else FMPy's reader is used, which refuses the FMU naming the identifier)"""
        cs = md.coSimulation
        return cs is None or bool(_C_IDENTIFIER.fullmatch(cs.modelIdentifier))

    @property
    def unzip_dir(self) -> Path:
        if self._unzip_dir is None and self.cache_entry is not None:
            self._unzip_dir = self.cache_entry
        if self._unzip_dir is None and self.own_runtime:
            root = fmu_cache.cache_root()
            if root is not None and getattr(self, "_digest", None):
                try:
                    with open_archive(self.path, kind="FMU", where=self.where) as archive:
                        self.cache_entry = fmu_cache.store(root, self._digest, archive,
                                                           _other_platform)
                except OSError as exc:
                    raise WmrFmuError(f"{self.where}: cannot extract FMU {self.path} ({exc})") from None
                self._unzip_dir = self.cache_entry
        if self._unzip_dir is None:
            d = extraction_dir("fmu")
            try:
                with open_archive(self.path, kind="FMU", where=self.where) as archive:
                    # every member was checked when the FMU was read; the binaries of other
                    # platforms are never loaded here (a pythonfmu FMU carries a 250 kB DLL)
                    archive.extract_all(d, skip=_other_platform)
            except WmrFmuError:
                remove_extraction(d)
                raise
            except OSError as exc:
                remove_extraction(d)
                raise WmrFmuError(f"{self.where}: cannot extract FMU {self.path} ({exc})") from None
            self._unzip_dir = d
        return self._unzip_dir

    def cleanup(self) -> None:
        if self._unzip_dir is not None:
            if self._unzip_dir != self.cache_entry:
                remove_extraction(self._unzip_dir)
            self._unzip_dir = None

    def outputs(self) -> list[Variable]:
        return [v for v in self.variables.values() if v.causality == "output"]

    def base_unit(self, unit: str | None) -> tuple[Any, ...] | None:
        """Base-unit signature (exponents, factor, offset) of a declared unit, if defined."""
        if unit is None or unit not in self.unit_definitions:
            return None
        b = self.unit_definitions[unit].baseUnit
        if b is None:
            return None
        return (b.kg, b.m, b.s, b.A, b.K, b.mol, b.cd, b.rad, float(b.factor), float(b.offset))


#: ``wrap(instance, function, call) -> call``: observers' wrappers of the hot-path functions
#: (see :meth:`wmr_fmu.master.observers.Observer.wrap_call`)
CallWrapper = Callable[[str, str, Callable[..., int]], Callable[..., int]]


class FmuInstance:
    """One FMU instance with its raw FMI functions and failure bookkeeping."""

    #: the FMI functions' prefix (names in failures): ``fmi2``; ``fmi3`` in :mod:`.fmu3`
    prefix = "fmi2"

    def __init__(self, name: str, fmu: LoadedFmu, wrap: CallWrapper | None = None) -> None:
        self.name = name
        self.fmu = fmu
        self.logger = logging.getLogger(f"wmr_fmu.fmu.{name}")
        self.instantiated = False
        self.initialized = False
        self.dead = False  # an Error/Fatal was returned: never call again (except free)
        self.failed_status: int | None = None
        self.last_error_message: str | None = None
        self.slave: FMU2Slave | Any = None
        self._callbacks: Any = None
        self._logger_ref: Any = None
        self.component: Any = None
        self._wrapper = wrap

    # -- logging -----------------------------------------------------------------------------

    def _log(self, env: Any, instance: bytes | None, status: int, category: bytes | None,
             message: bytes | None) -> None:
        # Route by the instance name the FMU passes, not by which callback was called: FMUs
        # sharing one native library (pythonfmu's) may call the latest-registered callback.
        name = instance.decode("utf-8", "replace") if instance else self.name
        target = _LIVE_INSTANCES.get(name, self)
        text = message.decode("utf-8", "replace") if message else ""
        cat = category.decode("utf-8", "replace") if category else ""
        level = _LOG_LEVELS[status] if 0 <= status < len(_LOG_LEVELS) else logging.ERROR
        if status >= DISCARD:  # Discard too: meta.json reports why an FMU discarded a step
            target.last_error_message = text
        # continuation lines indented, control characters escaped: no line of an FMU's message
        # can pass for (or overwrite) the one-line error
        target.logger.log(level, "[%s%s] %s", status_name(status), f" {cat}" if cat else "",
                          indented_lines(text))

    # -- life cycle --------------------------------------------------------------------------

    def instantiate(self, batching: bool = True, retry_damaged_cache: bool = True) -> None:
        """``batching``: use the runtime's ``wmrFmi2Batch`` when the binary has it."""
        unzip = self.fmu.unzip_dir
        if self.fmu.own_runtime:  # our C runtime: no FMPy (see .native)
            from .native import NativeSlave as FMU2Slave
            from .native import (
                add_logger_proxy as addLoggerProxy,  # noqa: N812 - FMPy's name
            )
            from .native import (
                calloc,
                fmi2CallbackAllocateMemoryTYPE,
                fmi2CallbackFreeMemoryTYPE,
                fmi2CallbackFunctions,
                fmi2CallbackLoggerTYPE,
                free,
            )
        else:
            from fmpy import calloc, free
            from fmpy.fmi2 import (
                FMU2Slave,
                fmi2CallbackAllocateMemoryTYPE,
                fmi2CallbackFreeMemoryTYPE,
                fmi2CallbackFunctions,
                fmi2CallbackLoggerTYPE,
            )
            from fmpy.logging import addLoggerProxy
        try:
            self.slave = FMU2Slave(
                guid=self.fmu.guid,
                modelIdentifier=self.fmu.model_identifier,
                unzipDirectory=str(unzip),
                instanceName=self.name,
            )
        except Exception as exc:
            entry = self.fmu.cache_entry
            if (entry is not None and unzip == entry and retry_damaged_cache
                    and fmu_cache.differs_from(entry, self.fmu.path)):
                # a cache entry whose binary was replaced by one of the same size passes the
                # manifest check: drop it and extract the FMU again, once
                fmu_cache.discard(entry)
                self.fmu.cache_entry = self.fmu._unzip_dir = None
                return self.instantiate(batching, retry_damaged_cache=False)
            raise WmrFmuError(
                f"{self.fmu.where}: cannot load the binary of {self.fmu.path}: {exc}"
            ) from None
        cb = fmi2CallbackFunctions()
        # The callback kept alive for the process must not keep this instance (and its FMU's
        # model description) alive: it holds only a weak reference (1,000 runs leaked 0.5 GB).
        self_ref = weakref.ref(self)
        own_name = self.name

        def log(env: Any, instance: bytes | None, status: int, category: bytes | None,
                message: bytes | None) -> None:
            me = self_ref()
            if me is None:  # called after this instance was released and collected
                name = instance.decode("utf-8", "replace") if instance else own_name
                me = _LIVE_INSTANCES.get(name)
                if me is None:
                    text = message.decode("utf-8", "replace") if message else ""
                    level = _LOG_LEVELS[status] if 0 <= status < len(_LOG_LEVELS) else logging.ERROR
                    logging.getLogger(f"wmr_fmu.fmu.{name}").log(level, "[%s] %s",
                                                                 status_name(status),
                                                                 indented_lines(text))
                    return
            me._log(env, instance, status, category, message)

        self._logger_ref = fmi2CallbackLoggerTYPE(log)
        cb.logger = self._logger_ref
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(cb))
        self._callbacks = cb
        _LIVE_INSTANCES[self.name] = self
        _CALLBACKS_KEEPALIVE.append((cb, self._logger_ref, log))
        try:
            self.slave.instantiate(callbacks=cb, loggingOn=True)
        except Exception:
            # one line: a damaged FMU's message may carry a whole Python traceback
            msg = " ".join((self.last_error_message or "fmi2Instantiate returned NULL").split())
            self.dead = True
            raise WmrFmuError(f"{self.fmu.where}: cannot instantiate '{self.name}': {msg}") from None
        self.component = self.slave.component
        self.instantiated = True
        f = self.slave._functions
        self.raw_do_step = self._wrap(f, "fmi2DoStep")
        self.raw_get_real = self._wrap(f, "fmi2GetReal")
        self.raw_set_real = self._wrap(f, "fmi2SetReal")
        self.raw_get_integer = self._wrap(f, "fmi2GetInteger")
        self.raw_set_integer = self._wrap(f, "fmi2SetInteger")
        self.raw_get_boolean = self._wrap(f, "fmi2GetBoolean")
        self.raw_set_boolean = self._wrap(f, "fmi2SetBoolean")
        self.raw_set_string = f["fmi2SetString"]
        #: our runtime's ``wmrFmi2Batch`` (several calls in one; see :mod:`.signals`), or None
        self.raw_batch: Callable[..., int] | None = None
        #: ``bind_batch(ops, n, failed)``: ``raw_batch`` of those calls as a Python builtin
        #: ``(t, h) -> status`` (our runtime's ``wmrFmi2PyBatch``), or None
        self.bind_batch: Callable[[Any, int, Any], Callable[[float, float], int]] | None = None
        batch = getattr(self.slave.dll, BATCH_FUNCTION, None) if batching else None
        if batch is not None:
            batch.argtypes = [ctypes.c_void_p, ctypes.POINTER(BatchCall), ctypes.c_size_t,
                              ctypes.c_double, ctypes.c_double, ctypes.POINTER(ctypes.c_size_t)]
            batch.restype = ctypes.c_int
            self.raw_batch = self._wrap({BATCH_FUNCTION: batch}, BATCH_FUNCTION)
            bind = getattr(self.slave.dll, PY_BATCH_FUNCTION, None)
            if bind is not None and self._wrapper is None:  # (a wrapped batch stays a ctypes call)
                bind.argtypes = [ctypes.c_void_p, ctypes.POINTER(BatchCall), ctypes.c_size_t,
                                 ctypes.POINTER(ctypes.c_size_t)]
                bind.restype = ctypes.py_object
                self.bind_batch = self._bind_batch(bind)
        self.raw_setup = f["fmi2SetupExperiment"]
        self.raw_enter_init = f["fmi2EnterInitializationMode"]
        self.raw_exit_init = f["fmi2ExitInitializationMode"]
        self.raw_terminate = f["fmi2Terminate"]

    def _bind_batch(self, bind: Any) -> Callable[[Any, int, Any], Callable[[float, float], int]]:
        comp, raw = self.component, self.raw_batch

        def bound(ops: Any, n: int, failed: Any) -> Callable[[float, float], int]:
            """``raw_batch(comp, ops, n, t, h, failed)`` as ``call(t, h)`` (``ops``, ``failed``:
            ctypes objects the caller keeps alive)."""
            try:
                call = bind(comp, ops, n, failed)
            except ValueError:  # NULL: this Python lacks the C API for it
                call = None
            if call is None:
                ref = ctypes.byref(failed)
                return lambda t, h: raw(comp, ops, n, t, h, ref)
            return call

        return bound

    def _wrap(self, functions: dict[str, Callable[..., int]], name: str) -> Callable[..., int]:
        fn = functions[name]
        return fn if self._wrapper is None else self._wrapper(self.name, name, fn)

    def mark_failed(self, status: int) -> None:
        self.failed_status = status
        if status >= ERROR:
            self.dead = True

    def release(self) -> None:
        """Terminate (if the instance is healthy and initialised) and free it. Never raises."""
        if not self.instantiated or self.slave is None:
            return
        try:
            if self.initialized and not self.dead:
                status = self.raw_terminate(self.component)
                if status > WARNING:
                    self.logger.warning("%sTerminate returned %s", self.prefix,
                                        status_name(status))
        finally:
            self.instantiated = False
            if _LIVE_INSTANCES.get(self.name) is self:
                del _LIVE_INSTANCES[self.name]
            if self.failed_status is not None and self.failed_status >= FATAL:
                # FMI 2.0: after fmi2Fatal the instance is gone (pythonfmu destroys it itself):
                # freeing it again corrupts the heap and crashes the process later; FMI 3.0: after
                # fmi3Fatal no function of the FMU may be called, not even free
                self.logger.debug("not freed: the instance reported Fatal")
            else:
                self._free_instance()
                if UNLOAD_LIBRARIES:
                    # unload while the interpreter is alive: a pythonfmu library left loaded
                    # runs its static clean-up at process exit, after Python is gone
                    self.slave.freeLibrary()

    def _free_instance(self) -> None:
        """``fmi2FreeInstance`` (``fmi3FreeInstance`` in :mod:`.fmu3`)."""
        self.slave.fmi2FreeInstance(self.component)

    # -- set-up helpers (not on the hot path) ------------------------------------------------

    def set_values(self, variables: Sequence[tuple[Variable, Any]]) -> tuple[int, str]:
        """Set parameter values by type; returns (worst status, name of the failing one)."""
        for var, value in variables:
            vr = (ctypes.c_uint * 1)(var.value_reference)
            if var.type == "Real":
                status = self.raw_set_real(self.component, vr, 1, (ctypes.c_double * 1)(value))
            elif var.type in ("Integer", "Enumeration"):
                status = self.raw_set_integer(self.component, vr, 1, (ctypes.c_int * 1)(value))
            elif var.type == "Boolean":
                status = self.raw_set_boolean(self.component, vr, 1,
                                              (ctypes.c_int * 1)(1 if value else 0))
            else:
                arr = (ctypes.c_char_p * 1)(str(value).encode("utf-8"))
                status = self.raw_set_string(self.component, vr, 1, arr)
            if status > WARNING:
                return int(status), var.name
        return OK, ""
