"""Build the FMI 3.0 co-simulation variants of the wmr-fmu FMUs (``wmr-fmu build --fmi 3``).

The same slave scripts ``fmus/<Name>.py`` and the same pure model as the FMI 2.0 build
(:mod:`wmr_fmu.fmubuild`) become FMI 3.0 FMUs in ``fmus/build/fmi3/<Name>.fmu``. What differs:

1. **The framework.** The adapter is bundled with :mod:`wmr_fmu.fmu_adapter.fmi3` (the core on
   pythonfmu3's ``Fmi3Slave``) in place of :mod:`~wmr_fmu.fmu_adapter.fmi2`: the package's
   ``from .fmi2 import WmrSlave`` is rewritten to ``.fmi3`` and ``fmi2.py`` is left out; the
   scripts' ``from pythonfmu import DefaultExperiment`` (same class in both) is pointed at the
   bundled pythonfmu3. The scripts themselves do not change.
2. **Isolation, bytecode, lazy imports** as for FMI 2.0: module ``<name>_fmi3_<hash>`` and package
   ``wmr_fmu_<name>_fmi3_<hash>`` (``<hash>`` over every source that goes in, pythonfmu3 and its
   binary included), so an FMI 2.0 and an FMI 3.0 FMU of one slave share nothing either; checked-
   hash ``.pyc`` next to every source; pythonfmu3's builder imported only on use.
3. **modelDescription.xml** is written here from the port declarations (not by pythonfmu3, whose
   ``to_xml`` has no min/max, writes reals with 16 digits, gives
   ``canHandleVariableCommunicationStepSize`` the value of another flag and has no output
   dependencies): units with base units, descriptions, min/max, exact starts, ``initial``,
   ``Output``/``InitialUnknown`` with dependencies, the instantiation token from the content hash;
   each choice's companion ``<name>_code`` as an ``Enumeration`` of an ``EnumerationType``
   (:attr:`~wmr_fmu.model.choices.Choice.type_name`, items ``use_<name>`` = 0 and the choice's
   items 1..n, :meth:`~wmr_fmu.model.choices.Choice.enumeration_items`), same value reference.
4. **The binary** for Linux/macOS is our FMI 3.0 runtime ``fmi_runtime/wmr_fmi3_runtime.c``
   (:func:`fmubuild.compile_runtime` with ``fmi=3``, cached by source hash), with the properties
   of the FMI 2.0 one: finds and starts a Python itself, checks the archive, manifest and
   instantiation token first, returns the worst status logged during a call, passes the start
   time on. Its manifest ``resources/wmr_fmu_runtime.txt`` is the FMI 2.0 one (``guid`` = the
   instantiation token). Without a C compiler pythonfmu3's stock library is kept, with a warning:
   it runs only inside a host that has a Python (such as FMPy), does not check the archive,
   turns only ``do_step``'s status (not the other calls' logged errors) into the returned status
   and does not pass the start time on (see :mod:`wmr_fmu.fmu_adapter.fmi3`). The stock
   binaries of other platforms (Windows) are kept as they are.

The scripts need no FMI 3.0 knowledge: the slave class the stock binary looks for (a line
``class <Name>(... Fmi3Slave ...):`` in the slave module) is appended to the bundled module as a
subclass of the script's class with the same name.
"""

from __future__ import annotations

import hashlib
import importlib.util
import io
import json
import logging
import re
import shutil
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Iterable
from pathlib import Path

from . import __version__
from . import fmubuild as fb
from .atomic import write_atomic
from .errors import WmrFmuError
from .model_description import _fmt_real

log = logging.getLogger(__name__)

#: Sub-directory of an FMI 2.0 build directory holding the FMI 3.0 variants.
SUBDIR = "fmi3"
DEFAULT_BUILD_DIR: Path = fb.DEFAULT_BUILD_DIR / SUBDIR
_FLAVOUR_IMPORT = "from .fmi2 import WmrSlave\n"
_IMPORT_PYTHONFMU = re.compile(r"^(\s*(?:from|import)\s+)pythonfmu3?\b", re.MULTILINE)
_BUILD_RECORD = "resources/wmr_fmu_build.json"
#: The Model Exchange FMUs: name → the slave script they mix :mod:`wmr_fmu.plant_me` into.
ME_FMUS: dict[str, str] = {"WmrPlantME": "WmrPlant"}
#: Every FMU of an FMI 3.0 build: the six co-simulation variants and the Model Exchange plant.
FMU_NAMES: tuple[str, ...] = (*fb.FMU_NAMES, *ME_FMUS)
PLANT_ME = fb.PACKAGE_DIR / "plant_me.py"
#: FMI 3.0 type element of each port type.
_FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}


def is_enumeration(port: object) -> bool:
    """True for a port of an FMI 3.0 variant that is an Enumeration: a choice's companion (an
    Integer port with a choice; as ``fmu_adapter.fmi3.is_enumeration``, which imports
    pythonfmu3)."""
    return getattr(port, "type", None) == "Integer" and getattr(port, "choice", None) is not None


def _pythonfmu3_dir() -> Path:
    spec = importlib.util.find_spec("pythonfmu3")  # found, not imported
    if spec is None or spec.origin is None:
        raise WmrFmuError("pythonfmu3 is not installed (pip install pythonfmu3); it is needed "
                          "for the FMI 3.0 FMUs (wmr-fmu build --fmi 3)")
    return Path(spec.origin).resolve().parent


def _pythonfmu3_sources() -> list[Path]:
    """pythonfmu3's modules as its builder bundles them (the top-level ``*.py``)."""
    return sorted(_pythonfmu3_dir().glob("*.py"))


def stock_binaries() -> list[tuple[Path, str]]:
    """pythonfmu3's prebuilt binaries: (file, platform folder of FMI 3.0, e.g. x86_64-linux)."""
    root = _pythonfmu3_dir() / "resources" / "binaries"
    return sorted((f, f.parent.name) for f in root.glob("*/*")
                  if f.suffix in (".so", ".dll", ".dylib"))


def bundled_files() -> list[tuple[Path, str]]:
    """The adapter and contract files of an FMI 3.0 FMU (as :func:`fmubuild.bundled_files`,
    without the FMI 2.0 flavour module)."""
    return fb.bundled_files(fmi=3)


def platform_tuple() -> str | None:
    """The FMI 3.0 platform tuple of this machine (``x86_64-linux``), None where the native
    runtime is not built."""
    import platform

    os_name = {"linux": "linux", "darwin": "darwin"}.get(sys.platform.rstrip("0123456789"))
    arch = {"x86_64": "x86_64", "amd64": "x86_64", "aarch64": "aarch64",
            "arm64": "aarch64"}.get(platform.machine().lower())
    return f"{arch}-{os_name}" if os_name and arch else None


def slave_script(name: str) -> Path:
    """The slave script of FMI 3.0 FMU ``name`` (a Model Exchange FMU: its plant's script)."""
    if name not in FMU_NAMES:
        raise WmrFmuError(f"unknown FMU {name!r}; known: {', '.join(FMU_NAMES)}")
    return fb.slave_script(ME_FMUS.get(name, name))


def _runtime_files() -> list[Path]:
    """The C sources and headers of the FMI 3.0 runtime (``fmubuild.RUNTIME_HEADERS``: one tuple,
    or one per FMI version)."""
    headers = fb.RUNTIME_HEADERS
    return [*fb.RUNTIME_SOURCES[3], *(headers[3] if isinstance(headers, dict) else headers)]


def source_hash(script: Path, model_dir: Path = fb.MODEL_DIR, *,
                model_exchange: bool = False) -> str:
    """Digest of everything that goes into one FMI 3.0 FMU."""
    digest = hashlib.sha256()
    digest.update(f"{__version__} fmi3{' me' if model_exchange else ''}".encode())
    files = [script, *([PLANT_ME] if model_exchange else []),
             *(src for src, _ in bundled_files()), *_runtime_files(),
             Path(fb.__file__).resolve(), Path(__file__).resolve(),
             *fb._python_sources(model_dir), *_pythonfmu3_sources(),
             *(binary for binary, _ in stock_binaries())]
    for path in files:
        digest.update(path.name.encode())
        digest.update(fb._contents(path))
    return digest.hexdigest()[:12]


def _rewrite(source: str, package: str) -> str:
    source = fb._IMPORT_WMR.sub(lambda m: m.group(1) + package, source)
    return _IMPORT_PYTHONFMU.sub(lambda m: m.group(1) + package + ".pythonfmu3", source)


def _slave_module(name: str, script: Path, package: str) -> str:
    """The FMU's slave module: the script for FMI 3.0, plus the class line pythonfmu3's stock
    binary finds the slave class by (a Model Exchange FMU: the script's class with
    :class:`wmr_fmu.plant_me.PlantModelExchange` mixed in)."""
    source = _rewrite(script.read_text(encoding="utf-8"), package).rstrip()
    if name in ME_FMUS:
        base = ME_FMUS[name]
        return (
            f"{source}\n\n\n"
            "# wmr-fmu FMI 3.0 Model Exchange build: the plant above, integrated by the host.\n"
            f"from {package}.plant_me import PlantModelExchange  # noqa: E402\n"
            f"from {package}.pythonfmu3 import Fmi3Slave, ModelExchange  # noqa: E402\n\n\n"
            f"class {name}(PlantModelExchange, {base}, Fmi3Slave, ModelExchange):\n"
            f"    __doc__ = PlantModelExchange.__doc__\n"
            f"    description = {base}.description.replace(\n"
            f"        'fixed-step RK4 with sub-steps', 'FMI 3.0 Model Exchange: the host integrates "
            "the states x_b, y_b, θ, v, ω')\n"
        )
    return (
        f"{source}\n\n\n"
        "# wmr-fmu FMI 3.0 build: pythonfmu3's binary finds the slave class by a line\n"
        "# 'class <Name>(...Fmi3Slave...):' here; this is the script's class under its own name.\n"
        f"from {package}.pythonfmu3 import Fmi3Slave  # noqa: E402\n\n\n"
        f"class {name}({name}, Fmi3Slave):  # noqa: F811\n"
        f"    __doc__ = {name}.__doc__\n"
    )


def _resources(name: str, script: Path, model_dir: Path, module: str,
               package: str) -> dict[str, bytes]:
    """Every Python source of the FMU: path under ``resources/`` → contents."""
    files: dict[str, bytes] = {
        f"{module}.py": _slave_module(name, script, package).encode(),
        f"{package}/__init__.py":
            f'"""Code bundled into the {name} FMI 3.0 FMU (wmr-fmu {__version__})."""\n'.encode(),
    }
    for src in fb._python_sources(model_dir):
        files[f"{package}/model/{src.relative_to(model_dir).as_posix()}"] = src.read_bytes()
    for src, relative in bundled_files():
        text = _rewrite(src.read_text(encoding="utf-8"), package)
        if relative == "fmu_adapter/__init__.py":
            if _FLAVOUR_IMPORT not in text:
                raise WmrFmuError(f"{src}: no line {_FLAVOUR_IMPORT.strip()!r} to point at the "
                                  "FMI 3.0 flavour (.fmi3)")
            text = text.replace(_FLAVOUR_IMPORT, "from .fmi3 import WmrSlave\n")
        files[f"{package}/{relative}"] = text.encode()
    if name in ME_FMUS:
        files[f"{package}/plant_me.py"] = _rewrite(PLANT_ME.read_text(encoding="utf-8"),
                                                   package).encode()
    for src in _pythonfmu3_sources():
        data = src.read_bytes()
        if src.name == "__init__.py":
            data = fb._lazy_builder(data)
        files[f"{package}/pythonfmu3/{src.name}"] = data
    return files


def _load_slave(stage: Path, module: str, package: str, name: str) -> object:
    """An instance of the staged slave class (for its port table), modules removed afterwards."""
    sys.path.insert(0, str(stage))
    try:
        spec = importlib.util.spec_from_file_location(module, stage / f"{module}.py")
        assert spec is not None and spec.loader is not None
        loaded = importlib.util.module_from_spec(spec)
        sys.modules[module] = loaded
        spec.loader.exec_module(loaded)
        return getattr(loaded, name)(instance_name="wmr-fmu-build", resources=str(stage))
    finally:
        while str(stage) in sys.path:
            sys.path.remove(str(stage))
        for loaded_name in [m for m in sys.modules if m in (module, package)
                            or m.startswith(package + ".")]:
            del sys.modules[loaded_name]


# --------------------------------------------------------------------------- modelDescription
def _value_references(instance: object) -> dict[str, int]:
    by_vr = instance._ports_by_vr  # type: ignore[attr-defined]
    return {port.name: vr for ports in by_vr.values() for vr, port in ports.items()}


def model_description(name: str, instance: object, digest: str) -> bytes:
    """The FMI 3.0 modelDescription.xml of FMU ``name`` (slave ``instance``, content hash
    ``digest``): everything the port declarations say, as :func:`fmubuild._post_process_xml`
    writes it for FMI 2.0."""
    cls = type(instance)
    ports = instance.ports  # type: ignore[attr-defined]
    extras = {vr: instance.vars[vr] for vr in instance._extra_getters}  # type: ignore[attr-defined]
    used_units = sorted({*(p.unit for p in ports.values() if p.unit),
                         *(v.unit for v in extras.values() if v.unit)})
    unknown = [u for u in used_units if u not in fb.UNIT_DEFINITIONS]
    if unknown:
        raise WmrFmuError(f"{name}: ports use undefined units {unknown}")
    vrs = _value_references(instance)
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": name,
        "instantiationToken": fb.fmu_guid(name, digest),
        **({"description": cls.description} if getattr(cls, "description", "") else {}),
        "author": str(getattr(cls, "author", "wmr-fmu")),
        "version": f"{__version__}+{digest}",
        "license": str(getattr(cls, "license", "MIT")),
        "generationTool": f"wmr-fmu {__version__} (pythonfmu3 slave)",
        "variableNamingConvention": "structured",
    })
    model_exchange = getattr(cls, "model_exchange", False)
    interface = {"modelIdentifier": name, "needsExecutionTool": "true",
                 "canBeInstantiatedOnlyOncePerProcess": "false",
                 "canGetAndSetFMUState": "true", "canSerializeFMUState": "true"}
    if model_exchange:
        ET.SubElement(root, "ModelExchange", {**interface, "needsCompletedIntegratorStep": "false"})
    else:
        ET.SubElement(root, "CoSimulation",
                      {**interface, "canHandleVariableCommunicationStepSize": "true"})
    if used_units:
        definitions = ET.SubElement(root, "UnitDefinitions")
        for unit in used_units:
            element = ET.SubElement(definitions, "Unit", name=unit)
            if fb.UNIT_DEFINITIONS[unit]:
                ET.SubElement(element, "BaseUnit", dict(fb.UNIT_DEFINITIONS[unit]))
    choices = {p.choice.type_name: p.choice for p in ports.values() if is_enumeration(p)}
    if choices:
        types = ET.SubElement(root, "TypeDefinitions")
        for type_name, choice in choices.items():
            if not type_name or type_name in ports:
                raise WmrFmuError(f"{name}: choice {choice.name!r} needs a type name that is no "
                                  f"variable name, got {type_name!r}")
            enumeration = ET.SubElement(types, "EnumerationType", name=type_name,
                                        description=choice.description)
            for item, value, text in choice.enumeration_items():
                ET.SubElement(enumeration, "Item", name=item, value=str(value), description=text)
    categories = ET.SubElement(root, "LogCategories")
    for category, text in instance.log_categories.items():  # type: ignore[attr-defined]
        ET.SubElement(categories, "Category", name=category, description=text)
    experiment = getattr(cls, "default_experiment", None)
    if experiment is not None:
        attributes = {key: _fmt_real(value) for key, value in (
            ("startTime", experiment.start_time), ("stopTime", experiment.stop_time),
            ("stepSize", experiment.step_size), ("tolerance", experiment.tolerance))
            if value is not None}
        ET.SubElement(root, "DefaultExperiment", attributes)
    variables = ET.SubElement(root, "ModelVariables")
    for vr, variable in sorted(extras.items()):  # time (, states, derivatives): not ports
        attributes = {"name": variable.name, "valueReference": str(vr),
                      "description": variable.description, "causality": variable.causality.name,
                      "variability": "continuous"}
        if variable.causality.name == "local":
            attributes["initial"] = "calculated"
        if variable.unit:
            attributes["unit"] = variable.unit
        if variable.derivative is not None:
            attributes["derivative"] = str(variable.derivative)
        ET.SubElement(variables, "Float64", attributes)
    for port in sorted(ports.values(), key=lambda p: vrs[p.name]):
        attributes = {"name": port.name, "valueReference": str(vrs[port.name]),
                      "description": port.description, "causality": port.causality,
                      "variability": port.variability}
        if port.causality == "output":
            attributes["initial"] = "calculated"
        if port.type == "Real" and port.unit:
            attributes["unit"] = port.unit
        for key, bound in (("min", port.minimum), ("max", port.maximum)):
            if bound is not None and port.type in ("Real", "Integer"):
                attributes[key] = _fmt_real(bound) if port.type == "Real" else str(int(bound))
        start = port.start if port.causality != "output" else None
        if start is not None and port.type == "Real":
            attributes["start"] = _fmt_real(start)
        elif start is not None and port.type == "Integer":
            attributes["start"] = str(int(start))
        elif start is not None and port.type == "Boolean":
            attributes["start"] = "true" if start else "false"
        tag = _FMI3_TYPES[port.type]
        if is_enumeration(port):
            tag = "Enumeration"
            attributes["declaredType"] = port.choice.type_name
            attributes["description"] = port.choice.code_description("Enumeration")
        element = ET.SubElement(variables, tag, attributes)
        if start is not None and port.type == "String":
            ET.SubElement(element, "Start", value=str(start))
    structure = ET.SubElement(root, "ModelStructure")
    outputs = [p for p in ports.values() if p.causality == "output"]
    # Direct feed-through: every output depends on every input, or on none (state only).
    inputs = [vrs[p.name] for p in ports.values() if p.causality == "input"]
    depends = " ".join(map(str, inputs)) if getattr(cls, "direct_feedthrough", False) else ""
    derivatives = [vr for vr, v in sorted(extras.items()) if v.derivative is not None]
    states_text = " ".join(str(int(extras[vr].derivative)) for vr in derivatives)
    for port in outputs:
        if model_exchange:  # on the continuous states, and the inputs it passes through
            passed = " ".join(str(vrs[i]) for i in getattr(cls, "me_feedthrough", {}).get(port.name, ()))
            depends = " ".join(t for t in (states_text, passed) if t)
        ET.SubElement(structure, "Output", valueReference=str(vrs[port.name]), dependencies=depends)
    for vr in derivatives:
        ET.SubElement(structure, "ContinuousStateDerivative", valueReference=str(vr))
    states = [int(extras[vr].derivative) for vr in derivatives]
    for vr in [*(vrs[p.name] for p in outputs), *states, *derivatives]:
        ET.SubElement(structure, "InitialUnknown", valueReference=str(vr))
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


# --------------------------------------------------------------------------- archive
def _write_archive(target: Path, *, name: str, module: str, package: str, digest: str,
                   resources: dict[str, bytes], xml: bytes, runtime: Path | None) -> None:
    buffer = io.BytesIO()
    date_time = (2020, 1, 1, 0, 0, 0)  # reproducible archives: fixed member times

    def add(archive: zipfile.ZipFile, arcname: str, data: bytes, mode: int = 0o644) -> None:
        info = zipfile.ZipInfo(arcname, date_time=date_time)
        info.external_attr = mode << 16
        info.compress_type = zipfile.ZIP_DEFLATED
        archive.writestr(info, data)

    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        add(archive, "modelDescription.xml", xml)
        for relative, data in sorted(resources.items()):
            arcname = f"resources/{relative}"
            add(archive, arcname, data)
            pyc_name, pyc = fb._bytecode(arcname, data)
            add(archive, pyc_name, pyc)
        add(archive, "resources/slavemodule.txt", module.encode())
        add(archive, "resources/requirements.txt",
            b"# none: the bundled code needs only the Python >= 3.11 standard library\n")
        record = {"name": name, "version": __version__, "source_hash": digest, "fmi": 3,
                  "module": module, "package": package, "native_runtime": runtime is not None}
        add(archive, _BUILD_RECORD, (json.dumps(record, indent=2) + "\n").encode())
        native = platform_tuple() if runtime is not None else None
        if runtime is not None:
            required = [*resources, "slavemodule.txt"]
            add(archive, fb.RUNTIME_MANIFEST, fb.runtime_manifest(
                guid=fb.fmu_guid(name, digest), name=name, files=required).replace(
                    "fmi_runtime/wmr_fmi_runtime.c", "fmi_runtime/wmr_fmi3_runtime.c").encode())
            add(archive, f"binaries/{native}/{name}{runtime.suffix}", runtime.read_bytes(), 0o755)
        for binary, platform in stock_binaries():
            if platform != native:
                add(archive, f"binaries/{platform}/{name}{binary.suffix}", binary.read_bytes(),
                    0o755)
    write_atomic(target, buffer.getvalue())


# --------------------------------------------------------------------------- public API
def build_fmu(name: str, out: Path | None = None, *, script: Path | None = None,
              model_dir: Path = fb.MODEL_DIR, native_runtime: bool = True) -> Path:
    """Build the FMI 3.0 variant of FMU ``name`` into ``out`` (default
    :data:`DEFAULT_BUILD_DIR`) and return its path. ``script`` overrides the slave script;
    ``native_runtime=False`` keeps pythonfmu3's stock binary (as without a C compiler)."""
    out = Path(out) if out is not None else DEFAULT_BUILD_DIR
    out.mkdir(parents=True, exist_ok=True)
    script = Path(script) if script is not None else slave_script(name)
    if not stock_binaries():
        raise WmrFmuError("pythonfmu3 ships no binary for this installation")
    digest = source_hash(script, model_dir, model_exchange=name in ME_FMUS)
    module = f"{name.lower()}_fmi3_{digest}"
    package = f"wmr_fmu_{name.lower()}_fmi3_{digest}"
    runtime = (fb.compile_runtime(out / ".runtime", fmi=3)
               if native_runtime and platform_tuple() else None)
    if runtime is None and native_runtime:
        log.warning(
            "%s: no C compiler / unsupported platform: keeping pythonfmu3's stock binary; it runs "
            "only in a host with a Python (e.g. FMPy), reports only fmi3DoStep's errors as its "
            "status (the others are only logged) and starts the slave at t = 0", name)
    with tempfile.TemporaryDirectory(prefix=f"wmr_fmu_build3_{name}_") as tmpdir:
        # Imported under build-only names, so the build never meets a loaded instance's modules.
        stage = Path(tmpdir)
        stage_module, stage_package = f"wmrbuild_{module}", f"wmrbuild_{package}"
        for relative, data in _resources(name, script, model_dir, stage_module,
                                         stage_package).items():
            (stage / relative).parent.mkdir(parents=True, exist_ok=True)
            (stage / relative).write_bytes(data)
        instance = _load_slave(stage, stage_module, stage_package, name)
        xml = model_description(name, instance, digest)
        shutil.rmtree(stage, ignore_errors=True)
    target = out / f"{name}.fmu"
    _write_archive(target, name=name, module=module, package=package, digest=digest,
                   resources=_resources(name, script, model_dir, module, package), xml=xml,
                   runtime=runtime)
    log.info("built %s", target)
    return target


def ensure_built(name: str, out: Path | None = None) -> Path:
    """Path of the FMI 3.0 FMU ``name`` in ``out``, (re)built if missing or from other sources."""
    out = Path(out) if out is not None else DEFAULT_BUILD_DIR
    target = out / f"{name}.fmu"
    if not fb.SLAVE_DIR.is_dir() and target.is_file() and name in FMU_NAMES:
        return target  # installed without the sources: use the FMU that is there
    script = slave_script(name)
    record = fb.build_record(target) if target.is_file() else None
    digest = source_hash(script, model_exchange=name in ME_FMUS)
    if record is None or record.get("source_hash") != digest:
        return build_fmu(name, out)
    return target


def build_all(out: Path | None = None, names: Iterable[str] | None = None) -> dict[str, Path]:
    """Build the FMI 3.0 variants of the named FMUs (default: all of :data:`FMU_NAMES`, the
    Model Exchange plant included) into ``out``."""
    selected = list(names) if names is not None else list(FMU_NAMES)
    for name in selected:
        if name not in FMU_NAMES:
            raise WmrFmuError(f"unknown FMU {name!r}; known: {', '.join(FMU_NAMES)}")
    return {name: build_fmu(name, out) for name in selected}
