"""Our own FMUs without FMPy: their model description and their binary, read and loaded directly.

Importing FMPy costs a run ≈ 0.1 s of start-up (its ``__init__`` imports numpy, attrs, lxml and
``ctypes.util``, which starts a subprocess), though the master uses only two small parts of it for
an FMU wmr-fmu built: the model-description reader and the ctypes binding of the FMI 2.0
functions. For those FMUs this module does both:

* :func:`read_description` parses a ``modelDescription.xml`` written by wmr-fmu
  (``generationTool`` names it) with expat into the few fields the master uses (the same names and
  values as FMPy's reader gives them: ``tests/test_master_native.py`` compares the two on every
  FMU the tests build). Anything it does not expect — another generator, a DOCTYPE, another FMI
  version, a ``declaredType`` it cannot resolve, an illegal causality/variability pair, malformed
  XML — makes it return ``None``, and the caller reads the file with FMPy as before (with FMPy's
  messages for broken files).
* :class:`NativeSlave` loads the binary of an FMU whose binary is our C runtime
  (``fmi_runtime/wmr_fmi_runtime.c``; its archive carries ``resources/wmr_fmu_runtime.txt``) with
  ctypes and binds the FMI 2.0 functions the master calls, with the same C signatures as FMPy's
  ``FMU2Slave``. FMI's logger is variadic, which ctypes cannot receive: the callback structure is
  handed to FMPy's compiled logger proxy (``fmpy/logging/<platform>/logging.so``, which formats
  the message), loaded from FMPy's folder without importing the FMPy package.

FMUs from elsewhere (and scenario script FMUs, which carry pythonfmu's stock binary) still go
through FMPy (:mod:`.fmu`).
"""

from __future__ import annotations

import ctypes
import importlib.util
import os
import sys
from pathlib import Path
from typing import Any
from xml.parsers import expat

# -------------------------------------------------------------------------- platform, libc


def _platform_name() -> str:
    """FMI 2.0's platform folder of this interpreter (FMPy's ``fmpy.platform``)."""
    system = ("win" if sys.platform.startswith("win") else "linux" if sys.platform.startswith("linux")
              else "darwin" if sys.platform.startswith("darwin") else sys.platform)
    return system + ("64" if sys.maxsize > 2 ** 32 else "32")  # (x86_64 and aarch64: "64")


PLATFORM = _platform_name()


def _platform_tuple() -> str:
    """FMI 3.0's platform folder of this interpreter (``x86_64-linux``; FMPy's ``platform_tuple``)."""
    if hasattr(os, "uname"):
        machine = os.uname().machine.lower()
    else:  # Windows
        import platform

        machine = platform.machine().lower()
    machine = {"amd64": "x86_64", "arm64": "aarch64"}.get(machine, machine)
    system = ("windows" if sys.platform.startswith("win") else "darwin"
              if sys.platform.startswith("darwin") else "linux")
    return f"{machine}-{system}"


PLATFORM_TUPLE = _platform_tuple()
SHARED_LIBRARY_EXTENSION = (".dll" if PLATFORM.startswith("win") else
                            ".dylib" if PLATFORM.startswith("darwin") else ".so")

#: the marker of an FMU whose binary (for Linux and macOS) is our C runtime
RUNTIME_MANIFEST = "resources/wmr_fmu_runtime.txt"


def own_runtime_platform() -> bool:
    """Whether this platform's binary of our FMUs is our C runtime (Windows: pythonfmu's DLL)."""
    return not PLATFORM.startswith("win")


_process = ctypes.CDLL(None) if own_runtime_platform() else None  # libc and libdl are loaded


def _libc_function(name: str, restype: Any, argtypes: list[Any]) -> Any:
    fn = getattr(_process, name)
    fn.restype, fn.argtypes = restype, argtypes
    return fn


# -------------------------------------------------------------------------- model description


class BaseUnit:
    """FMI's ``BaseUnit``: SI exponents, factor and offset."""

    __slots__ = ("A", "K", "cd", "factor", "kg", "m", "mol", "offset", "rad", "s")

    def __init__(self) -> None:
        self.kg = self.m = self.s = self.A = self.K = self.mol = self.cd = self.rad = 0
        self.factor, self.offset = 1.0, 0.0


class Unit:
    __slots__ = ("baseUnit", "name")

    def __init__(self, name: str) -> None:
        self.name = name
        self.baseUnit: BaseUnit | None = None


class SimpleType:
    __slots__ = ("name", "type", "unit")

    def __init__(self, name: str) -> None:
        self.name, self.type = name, ""
        self.unit: str | None = None


class ScalarVariable:
    """(plain classes rather than dataclasses here: a run creates these classes at start-up)"""

    __slots__ = (
        "causality",
        "declaredType",
        "description",
        "initial",
        "name",
        "start",
        "type",
        "unit",
        "valueReference",
        "variability",
    )

    def __init__(self, name: str, valueReference: int, causality: str, variability: str,
                 initial: str | None, description: str | None) -> None:
        self.name, self.valueReference, self.type = name, valueReference, ""
        self.causality, self.variability, self.initial = causality, variability, initial
        self.description = description
        self.unit: str | None = None
        self.start: str | None = None
        self.declaredType: SimpleType | None = None


class Unknown:
    __slots__ = ("dependencies", "variable")

    def __init__(self, variable: ScalarVariable, dependencies: list[ScalarVariable] | None) -> None:
        self.variable, self.dependencies = variable, dependencies


class CoSimulation:
    __slots__ = ("modelIdentifier",)

    def __init__(self, modelIdentifier: str) -> None:
        self.modelIdentifier = modelIdentifier


class Description:
    """The fields of a model description the master uses (FMPy's ``ModelDescription`` names)."""

    __slots__ = (
        "coSimulation",
        "fmiVersion",
        "generationTool",
        "guid",
        "modelExchange",
        "modelName",
        "modelVariables",
        "outputs",
        "typeDefinitions",
        "unitDefinitions",
    )

    def __init__(self, guid: str, modelName: str, generationTool: str) -> None:
        self.fmiVersion, self.guid, self.modelName = "2.0", guid, modelName
        self.generationTool = generationTool
        self.coSimulation: CoSimulation | None = None
        self.modelExchange = None
        self.unitDefinitions: list[Unit] = []
        self.typeDefinitions: list[SimpleType] = []
        self.modelVariables: list[ScalarVariable] = []
        self.outputs: list[Unknown] = []


class _NotOursError(Exception):
    """The description is not one :func:`read_description` reads (FMPy reads it)."""


_VALUE_TAGS = frozenset({"Real", "Integer", "Boolean", "String", "Enumeration"})
_BASE_INT = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
#: FMI 2.0's legal (variability, causality) pairs (its table of combinations, FMPy's check)
_LEGAL = {
    "constant": {"output", "local"},
    "fixed": {"parameter", "calculatedParameter", "local"},
    "tunable": {"parameter", "calculatedParameter", "local"},
    "discrete": {"input", "output", "local"},
    "continuous": {"input", "output", "local", "independent"},
}


def read_description(xml: bytes) -> Description | None:
    """The model description of an FMI 2.0 co-simulation FMU that wmr-fmu generated, or ``None``
    when it is anything else (see the module: the caller then uses FMPy's reader)."""
    try:
        return _parse(xml)
    except (_NotOursError, expat.ExpatError, ValueError, KeyError, IndexError):
        return None


def _parse(xml: bytes) -> Description:
    parser = expat.ParserCreate()
    path: list[str] = []
    state: dict[str, Any] = {"md": None, "unit": None, "type": None, "var": None}
    variables: list[ScalarVariable] = []
    types: dict[str, SimpleType] = {}
    units: list[Unit] = []
    outputs: list[tuple[int, str | None]] = []
    pending_types: list[tuple[ScalarVariable, str]] = []

    def doctype(*_: Any) -> None:
        raise _NotOursError("DOCTYPE")

    def start(tag: str, attrs: dict[str, str]) -> None:
        depth = len(path)
        parent = path[-1] if path else ""
        path.append(tag)
        if depth == 0:
            if tag != "fmiModelDescription" or attrs.get("fmiVersion") != "2.0":
                raise _NotOursError(tag)
            tool = attrs.get("generationTool")
            if tool is None or "wmr-fmu" not in tool:
                raise _NotOursError("generationTool")
            state["md"] = Description(attrs["guid"], attrs["modelName"], tool)
        elif depth == 1:
            if tag == "CoSimulation":
                state["md"].coSimulation = CoSimulation(attrs["modelIdentifier"])
            elif tag == "ModelExchange":
                raise _NotOursError(tag)
        elif parent == "UnitDefinitions" and tag == "Unit":
            state["unit"] = Unit(attrs["name"])
            units.append(state["unit"])
        elif parent == "Unit" and tag == "BaseUnit" and depth == 3:
            base = BaseUnit()
            for key in _BASE_INT:
                if key in attrs:
                    setattr(base, key, int(attrs[key]))
            for key in ("factor", "offset"):
                if key in attrs:
                    setattr(base, key, float(attrs[key]))
            state["unit"].baseUnit = base
        elif parent == "TypeDefinitions" and tag == "SimpleType":
            state["type"] = SimpleType(attrs["name"])
            types[attrs["name"]] = state["type"]
        elif parent == "SimpleType" and tag in _VALUE_TAGS:
            state["type"].type = tag
            state["type"].unit = attrs.get("unit")
        elif parent == "ModelVariables" and tag == "ScalarVariable":
            var = ScalarVariable(attrs["name"], int(attrs["valueReference"]),
                                 attrs.get("causality", "local"), attrs.get("variability", "continuous"),
                                 attrs.get("initial"), attrs.get("description"))
            if var.causality not in _LEGAL.get(var.variability, ()):
                raise _NotOursError("causality/variability")
            variables.append(var)
            state["var"] = var
        elif parent == "ScalarVariable" and tag in _VALUE_TAGS and depth == 3:
            var = state["var"]
            if var.type:
                raise _NotOursError("two value elements")
            var.type = tag
            var.start = attrs.get("start")
            if tag == "Real":
                var.unit = attrs.get("unit")
            if "declaredType" in attrs:
                pending_types.append((var, attrs["declaredType"]))
        elif parent == "Outputs" and tag == "Unknown" and path[1] == "ModelStructure":
            outputs.append((int(attrs["index"]), attrs.get("dependencies")))

    def end(tag: str) -> None:
        path.pop()

    parser.StartDoctypeDeclHandler = doctype
    parser.EntityDeclHandler = doctype
    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.Parse(xml, True)
    md: Description | None = state["md"]
    if md is None:
        raise _NotOursError("empty")
    if any(not v.type for v in variables):
        raise _NotOursError("variable without a value element")
    for var, name in pending_types:
        var.declaredType = types[name]
    md.unitDefinitions, md.typeDefinitions, md.modelVariables = units, list(types.values()), variables
    for index, dependencies in outputs:
        if index < 1:
            raise _NotOursError("index")
        deps = None
        if dependencies is not None:
            if any(int(k) < 1 for k in dependencies.split()):
                raise _NotOursError("index")
            deps = [variables[int(k) - 1] for k in dependencies.split()]
        md.outputs.append(Unknown(variables[index - 1], deps))
    return md


# -------------------------------------------------------------------------- the binary

fmi2CallbackLoggerTYPE = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int,
                                          ctypes.c_char_p, ctypes.c_char_p)
fmi2CallbackAllocateMemoryTYPE = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_size_t,
                                                  ctypes.c_size_t)
fmi2CallbackFreeMemoryTYPE = ctypes.CFUNCTYPE(None, ctypes.c_void_p)
fmi2StepFinishedTYPE = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int)


class fmi2CallbackFunctions(ctypes.Structure):  # noqa: N801 - FMI's name
    """FMI 2.0's ``fmi2CallbackFunctions`` (the layout of ``fmi2FunctionTypes.h``)."""

    _fields_ = [("logger", fmi2CallbackLoggerTYPE),
                ("allocateMemory", fmi2CallbackAllocateMemoryTYPE),
                ("freeMemory", fmi2CallbackFreeMemoryTYPE),
                ("stepFinished", fmi2StepFinishedTYPE),
                ("componentEnvironment", ctypes.c_void_p)]


_c_uint_p = ctypes.POINTER(ctypes.c_uint)
_c_double_p = ctypes.POINTER(ctypes.c_double)
_c_int_p = ctypes.POINTER(ctypes.c_int)
_c_char_p_p = ctypes.POINTER(ctypes.c_char_p)
_C, _I, _D, _S = ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_size_t

#: name → (restype, argtypes): FMI 2.0's signatures of the functions the master calls
SIGNATURES: dict[str, tuple[Any, list[Any]]] = {
    "fmi2Instantiate": (ctypes.c_void_p, [ctypes.c_char_p, _I, ctypes.c_char_p, ctypes.c_char_p,
                                          ctypes.POINTER(fmi2CallbackFunctions), _I, _I]),
    "fmi2FreeInstance": (None, [_C]),
    "fmi2SetupExperiment": (_I, [_C, _I, _D, _D, _I, _D]),
    "fmi2EnterInitializationMode": (_I, [_C]),
    "fmi2ExitInitializationMode": (_I, [_C]),
    "fmi2Terminate": (_I, [_C]),
    "fmi2Reset": (_I, [_C]),
    "fmi2DoStep": (_I, [_C, _D, _D, _I]),
    "fmi2GetReal": (_I, [_C, _c_uint_p, _S, _c_double_p]),
    "fmi2GetInteger": (_I, [_C, _c_uint_p, _S, _c_int_p]),
    "fmi2GetBoolean": (_I, [_C, _c_uint_p, _S, _c_int_p]),
    "fmi2GetString": (_I, [_C, _c_uint_p, _S, _c_char_p_p]),
    "fmi2SetReal": (_I, [_C, _c_uint_p, _S, _c_double_p]),
    "fmi2SetInteger": (_I, [_C, _c_uint_p, _S, _c_int_p]),
    "fmi2SetBoolean": (_I, [_C, _c_uint_p, _S, _c_int_p]),
    "fmi2SetString": (_I, [_C, _c_uint_p, _S, _c_char_p_p]),
}

calloc = _libc_function("calloc", ctypes.c_void_p, [ctypes.c_size_t, ctypes.c_size_t]) \
    if _process is not None else None
free = _libc_function("free", None, [ctypes.c_void_p]) if _process is not None else None
_dlclose = _libc_function("dlclose", ctypes.c_int, [ctypes.c_void_p]) if _process is not None else None

_PROXY: list[Any] = []


def add_logger_proxy(callbacks: Any) -> None:
    """FMPy's native logger proxy into ``callbacks`` (a pointer to ``fmi2CallbackFunctions``):
    it formats the variadic message and calls the Python logger with the text. Loaded from FMPy's
    folder without importing FMPy (whose ``__init__`` imports numpy); FMPy's own loader if the
    library is not where FMPy 0.3 keeps it."""
    if not _PROXY:
        proxy = None
        spec = importlib.util.find_spec("fmpy")
        if spec is not None and spec.submodule_search_locations:
            library = Path(next(iter(spec.submodule_search_locations)), "logging", PLATFORM,
                           "logging" + SHARED_LIBRARY_EXTENSION)
            if library.is_file():
                proxy = ctypes.CDLL(str(library)).addLoggerProxy
                proxy.argtypes, proxy.restype = [ctypes.c_void_p], None
        if proxy is None:
            from fmpy.logging import addLoggerProxy as proxy  # noqa: N813
        _PROXY.append(proxy)
    _PROXY[0](callbacks)


class NativeSlave:
    """The binary of one of our FMUs (FMPy's ``FMU2Slave`` interface as far as :mod:`.fmu` uses
    it: ``dll``, ``_functions``, ``component``, ``instantiate``, ``fmi2FreeInstance``,
    ``freeLibrary``)."""

    def __init__(self, guid: str, modelIdentifier: str, unzipDirectory: str,
                 instanceName: str) -> None:
        self.guid = guid
        self.instance_name = instanceName
        self.unzip_directory = unzipDirectory
        library = os.path.join(unzipDirectory, "binaries", PLATFORM,
                               modelIdentifier + SHARED_LIBRARY_EXTENSION)
        if not os.path.isfile(library):
            raise OSError(f"Cannot find shared library {library}.")
        self.dll = ctypes.CDLL(library)
        self._functions: dict[str, Any] = {}
        for name, (restype, argtypes) in SIGNATURES.items():
            fn = getattr(self.dll, name, None)
            if fn is None:
                if name in ("fmi2Reset", "fmi2GetString"):
                    continue
                raise OSError(f"{library} has no function {name}")
            fn.restype, fn.argtypes = restype, argtypes
            self._functions[name] = fn
        self.component: Any = None
        self.callbacks: Any = None

    def instantiate(self, callbacks: Any, loggingOn: bool = False) -> None:
        self.callbacks = callbacks
        uri = Path(self.unzip_directory, "resources").as_uri()
        component = self._functions["fmi2Instantiate"](
            self.instance_name.encode("utf-8"), 1, self.guid.encode("utf-8"), uri.encode("utf-8"),
            ctypes.byref(callbacks), 0, 1 if loggingOn else 0)
        if not component:
            raise RuntimeError("Failed to instantiate model")
        self.component = component

    def fmi2FreeInstance(self, component: Any) -> None:
        self._functions["fmi2FreeInstance"](component)

    def freeLibrary(self) -> None:
        if _dlclose is not None:
            _dlclose(self.dll._handle)
