"""Build the wmr-fmu FMUs: bundle the model under a unique name, post-process the XML, add the native runtime.

Each FMU is built from its slave script ``fmus/<Name>.py`` with pythonfmu's ``FmuBuilder``, then
the archive is rewritten:

1. **Isolation.** All pythonfmu FMUs in a process share one interpreter and ``sys.modules``. The
   slave module is renamed ``<name>_<hash>`` and gets its own copy of the code it imports — the
   model package, the adapter and pythonfmu itself — inside the package ``wmr_fmu_<name>_<hash>``
   (``<hash>`` is a digest of every source that goes into the FMU). Imports are rewritten; the
   model package uses only relative imports, so it works under any name. Two builds from
   different sources, or a user's FMU with a clashing module name, never share code.
2. **Metadata.** Units (with ``UnitDefinitions``), min/max, descriptions, ``initial`` and
   ``InitialUnknowns`` come from the slave's port declarations; the GUID is derived from the
   content hash; ``canGetAndSetFMUstate``/``canSerializeFMUstate`` are declared (and honoured by
   the adapter); :mod:`wmr_fmu.model_description` applies them (the one post-processor).
3. **Native runtime.** The binary for Linux/macOS is our C runtime ``fmi_runtime/wmr_fmi_runtime.c``
   compiled here (cached by source hash) in place of pythonfmu's C++ library: it drives the
   pythonfmu slave through Python's C API, finds and starts a Python itself when the host runs
   none, checks the archive before touching Python, and turns logged errors into fmi2Error (see
   the C file). ``resources/wmr_fmu_runtime.txt`` is its manifest: GUID, modelIdentifier, slave
   class, the building interpreter (version, executable, home, libpython) and every bundled file.
   Without a C compiler the stock pythonfmu binary is kept and a warning explains what degrades.
4. ``resources/requirements.txt`` lists the run-time needs (none beyond the standard library:
   the bundled model is numpy-free; ``pythonfmu deploy`` reads it)
   and ``resources/wmr_fmu_build.json`` records name, version and content hash, which
   :func:`ensure_built` compares to decide whether a rebuild is needed.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import types
import uuid
import zipfile
from collections.abc import Iterable
from pathlib import Path

from . import __version__
from .atomic import replacing, write_atomic
from .errors import WmrFmuError
from .model_description import VariableEdit, XmlEdits, post_process

log = logging.getLogger(__name__)

#: The FMUs this project builds, in dependency-free order.
FMU_NAMES: tuple[str, ...] = (
    "WmrPlant",
    "CameraSensor",
    "ImageTrajectory",
    "AvskcController",
    "AvsdcController",
    "BaselineController",
)

PACKAGE_DIR = Path(__file__).resolve().parent
REPO_ROOT = PACKAGE_DIR.parent.parent
MODEL_DIR = PACKAGE_DIR / "model"
ADAPTER_DIR = PACKAGE_DIR / "fmu_adapter"
#: Modules (files) and packages (folders) of ``wmr_fmu`` bundled into every FMU besides the
#: model package: the FMI adapter (state machine, ports, slave base class) and the controller
#: contract. All of them import only the standard library, pythonfmu and each other.
BUNDLED_MODULES: tuple[Path, ...] = (ADAPTER_DIR, PACKAGE_DIR / "fmu_contract.py")
RUNTIME_DIR = PACKAGE_DIR / "fmi_runtime"
RUNTIME_SOURCE = RUNTIME_DIR / "wmr_fmi_runtime.c"
#: The C sources of each FMI version's runtime binary: its own file and the shared core.
#: ``wmr_kernels.c``: the compiled model kernels (module ``_wmr_kernels``), in both;
#: ``wmr_master_loop.c``: the master's step loop in C (``wmrFmi2StepLoop``), FMI 2.0.
RUNTIME_SOURCES: dict[int, tuple[Path, ...]] = {
    2: (RUNTIME_SOURCE, RUNTIME_DIR / "wmr_fmi_common.c", RUNTIME_DIR / "wmr_kernels.c",
        RUNTIME_DIR / "wmr_master_loop.c"),
    3: (RUNTIME_DIR / "wmr_fmi3_runtime.c", RUNTIME_DIR / "wmr_fmi_common.c",
        RUNTIME_DIR / "wmr_kernels.c"),
}
#: The headers of ours they include: the shared core's and (FMI 3) the vendored FMI 3.0 standard
#: headers; the FMI 2 standard headers come from FMPy. Sources and headers together are what a
#: build's content hash covers of the runtime.
RUNTIME_HEADERS: dict[int, tuple[Path, ...]] = {
    2: (RUNTIME_DIR / "wmr_fmi_common.h", RUNTIME_DIR / "wmr_kernels.h"),
    3: (RUNTIME_DIR / "wmr_fmi_common.h", RUNTIME_DIR / "wmr_kernels.h",
        RUNTIME_DIR / "fmi3Functions.h",
        RUNTIME_DIR / "fmi3FunctionTypes.h", RUNTIME_DIR / "fmi3PlatformTypes.h"),
}
#: The runtime's manifest inside the FMU (read by the C runtime at fmi2Instantiate).
RUNTIME_MANIFEST = "resources/wmr_fmu_runtime.txt"
#: Where the slave scripts live: ``fmus/`` of a checkout (editable install), else the copy that
#: a regular install ships inside the package (``wmr_fmu._fmu_scripts``, see pyproject.toml).
SLAVE_DIR = (REPO_ROOT / "fmus" if (REPO_ROOT / "fmus").is_dir()
             and (REPO_ROOT / "pyproject.toml").is_file() else PACKAGE_DIR / "_fmu_scripts")

_BUILD_RECORD = "resources/wmr_fmu_build.json"
_GUID_NAMESPACE = uuid.UUID("6f1f6a52-8d0e-4f5e-9a57-2f0c4b8e0a11")

#: Units used by the ports, with their SI base-unit exponents. The px units have none (no
#: ``BaseUnit``): px is not SI, and ``px/s`` given the base unit of ``1/s`` would connect to it
#: (see :mod:`wmr_fmu.units`).
UNIT_DEFINITIONS: dict[str, dict[str, str]] = {
    "1": {},
    "m": {"m": "1"},
    "m/s": {"m": "1", "s": "-1"},
    "m/s2": {"m": "1", "s": "-2"},
    "rad": {"rad": "1"},
    "rad/s": {"rad": "1", "s": "-1"},
    "rad/s2": {"rad": "1", "s": "-2"},
    "s": {"s": "1"},
    "1/s": {"s": "-1"},
    "kg": {"kg": "1"},
    "kg.m": {"kg": "1", "m": "1"},
    "kg.m2": {"kg": "1", "m": "2"},
    "N": {"kg": "1", "m": "1", "s": "-2"},
    "N.m": {"kg": "1", "m": "2", "s": "-2"},
    "N.s/m": {"kg": "1", "s": "-1"},
    "N.m.s": {"kg": "1", "m": "2", "s": "-1"},
    "px": {},
    "px/s": {},
    "px/s2": {},
    "px.m": {},
    "px/m": {},
    "1/m": {"m": "-1"},
}


def _is_checkout() -> bool:
    return SLAVE_DIR == REPO_ROOT / "fmus"


def _user_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME")
    root = Path(base) if base else Path.home() / ".cache"
    return root / "wmr-fmu" / __version__ / "fmus"


#: Default output directory: ``fmus/build/`` in a checkout (git-ignored), else a user cache dir.
DEFAULT_BUILD_DIR: Path = SLAVE_DIR / "build" if _is_checkout() else _user_cache_dir()


# --------------------------------------------------------------------------- hashing
def _python_sources(directory: Path) -> list[Path]:
    return sorted(p for p in directory.rglob("*.py") if "__pycache__" not in p.parts)


#: The adapter's framework flavour of each FMI version (an FMU bundles only its own).
_FLAVOURS = {2: "fmu_adapter/fmi2.py", 3: "fmu_adapter/fmi3.py"}


def bundled_files(fmi: int = 2) -> list[tuple[Path, str]]:
    """Every file of :data:`BUNDLED_MODULES` an FMI ``fmi`` FMU bundles: (source, path inside
    the bundle package); the adapter's flavour module of the other FMI version is left out."""
    others = {path for version, path in _FLAVOURS.items() if version != fmi}
    files = []
    for module in BUNDLED_MODULES:
        if module.is_dir():
            files += [(src, f"{module.name}/{src.relative_to(module).as_posix()}")
                      for src in _python_sources(module)]
        else:
            files.append((module, module.name))
    return [(src, relative) for src, relative in files if relative not in others]


def _pythonfmu_dir() -> Path:
    import importlib.util

    spec = importlib.util.find_spec("pythonfmu")  # (found, not imported: start-up of a run)
    if spec is None or spec.origin is None:
        raise WmrFmuError("pythonfmu is not installed (pip install pythonfmu)")
    return Path(spec.origin).resolve().parent


def slave_script(name: str) -> Path:
    """The slave script of FMU ``name``."""
    if name not in FMU_NAMES:
        raise WmrFmuError(f"unknown FMU {name!r}; known: {', '.join(FMU_NAMES)}")
    script = SLAVE_DIR / f"{name}.py"
    if not script.is_file():
        raise WmrFmuError(
            f"slave script {script} not found (the FMUs are built from a source checkout)"
        )
    return script


def source_hash(script: Path, model_dir: Path = MODEL_DIR) -> str:
    """Digest of everything that goes into one FMU (script, model, adapter, runtime, builder)."""
    digest = hashlib.sha256()
    digest.update(__version__.encode())
    files = [script, *(src for src, _ in bundled_files()), *RUNTIME_SOURCES[2], *RUNTIME_HEADERS[2],
             Path(__file__).resolve()]
    files += _python_sources(model_dir)
    files += _python_sources(_pythonfmu_dir())
    for path in files:
        digest.update(path.name.encode())
        digest.update(_contents(path))
    return digest.hexdigest()[:12]


_CONTENTS: dict[Path, tuple[int, int, bytes]] = {}


def _contents(path: Path) -> bytes:
    """A file's bytes, read again only when its size or mtime changed (a run checks 4–5 FMUs,
    each hashing the same ≈ 40 sources)."""
    st = path.stat()
    cached = _CONTENTS.get(path)
    if cached is not None and cached[0] == st.st_mtime_ns and cached[1] == st.st_size:
        return cached[2]
    data = path.read_bytes()
    _CONTENTS[path] = (st.st_mtime_ns, st.st_size, data)
    return data


# --------------------------------------------------------------------------- runtime
def _shim_extension() -> str | None:
    if sys.platform.startswith("linux"):
        return ".so"
    if sys.platform == "darwin":
        return ".dylib"
    return None


def _platform_folder() -> str | None:
    if sys.platform.startswith("linux"):
        return "linux64"
    if sys.platform == "darwin":
        return "darwin64"
    return None


def _compiler() -> list[str] | None:
    compiler = os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc"
    command = compiler.split()
    if shutil.which(command[0]) is not None:
        return command
    return ["cc"] if shutil.which("cc") is not None else None


def _run_compiler(cmd: list[str], what: str) -> None:
    result = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise WmrFmuError(f"compiling {what} failed: {' '.join(cmd)}\n{result.stderr}")


#: glibc's base symbol version per architecture (what the runtime's dl* calls are bound to).
_GLIBC_BASE_VERSION = {"x86_64": "GLIBC_2.2.5", "aarch64": "GLIBC_2.17"}


def _libdl_stub(compiler: list[str], cache_dir: Path) -> Path | None:
    """A link-time stand-in for libdl.so.2 that defines the dl* functions at glibc's base version.

    Since glibc 2.34 the dl* functions live in libc.so.6 (new versions, old ones kept for old
    binaries) and libdl.so.2 is an empty compatibility library. Linking against this stub makes the
    runtime ask for dlopen@GLIBC_2.2.5 *from libdl.so.2*, exactly like a binary built on an older
    system, so it loads on older glibc (where only libdl has them) and on newer (where libc has).
    None where not needed (not glibc >= 2.34 on a known architecture).
    """
    import platform

    libc, version = platform.libc_ver()
    base = _GLIBC_BASE_VERSION.get(platform.machine())
    if libc != "glibc" or base is None:
        return None
    try:
        major, minor = (int(part) for part in version.split(".")[:2])
    except ValueError:
        return None
    if (major, minor) < (2, 34):
        return None
    stub_dir = cache_dir / f"libdl_stub_{base}"
    stub = stub_dir / "libdl.so"
    if stub.is_file():
        return stub_dir
    stub_dir.mkdir(parents=True, exist_ok=True)
    functions = ("dlopen", "dlsym", "dlerror", "dladdr", "dlclose")
    source = stub_dir / "stub.c"
    source.write_text("".join(f"void {name}(void) {{}}\n" for name in functions))
    script = stub_dir / "stub.map"
    script.write_text(f"{base} {{ global: {'; '.join(functions)}; local: *; }};\n")
    with replacing(stub) as tmp:
        _run_compiler([*compiler, "-shared", "-fPIC", "-nostdlib", "-Wl,-soname,libdl.so.2",
                       f"-Wl,--version-script={script}", "-o", str(tmp), str(source)],
                      "the libdl link stub")
    return stub_dir


def compile_runtime(cache_dir: Path, fmi: int = 2) -> Path | None:
    """Compile the native runtime of FMI version ``fmi`` (2 or 3; cached by source hash); None
    without a C compiler.

    FMI 2: ``wmr_fmi_runtime.c`` (co-simulation, ``wmrFmi2Batch``); FMI 3: ``wmr_fmi3_runtime.c``
    (co-simulation and model exchange); both with the shared core ``wmr_fmi_common.c``. An FMI 3
    FMU carries the binary as ``binaries/<arch>-<os>/<modelIdentifier>.so`` (``x86_64-linux``)
    and :func:`runtime_manifest` with ``guid=<instantiationToken>, fmi=3`` as
    :data:`RUNTIME_MANIFEST`; its content hash covers ``RUNTIME_SOURCES[3]`` and
    ``RUNTIME_HEADERS[3]``.
    """
    if fmi not in RUNTIME_SOURCES:
        raise WmrFmuError(f"no native runtime for FMI {fmi} (known: 2, 3)")
    ext = _shim_extension()
    if ext is None:
        return None
    import fmpy

    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    sources = RUNTIME_SOURCES[fmi]
    digest = hashlib.sha256()
    for path in (*sources, *RUNTIME_HEADERS[fmi]):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    stem = "wmr_fmi_runtime" if fmi == 2 else "wmr_fmi3_runtime"
    target = cache_dir / f"{stem}_{digest.hexdigest()[:12]}{ext}"
    if target.is_file():
        return target
    compiler = _compiler()
    if compiler is None:
        return None
    cache_dir.mkdir(parents=True, exist_ok=True)
    link: list[str] = []
    if sys.platform.startswith("linux"):
        stub_dir = _libdl_stub(compiler, cache_dir)
        if stub_dir is not None:
            link += [f"-L{stub_dir}", "-Wl,--no-as-needed"]
        link += ["-ldl"]
    with replacing(target) as tmp:
        # the runtime's own folder first: the vendored FMI 3 headers, then FMPy's FMI 2 ones;
        # -ffp-contract=off: every a*b+c of the kernels two roundings, as in Python (no FMA)
        _run_compiler([*compiler, "-shared", "-fPIC", "-O2", "-ffp-contract=off", "-Wall", "-I",
                       str(RUNTIME_DIR), "-I", str(headers), "-o", str(tmp), *map(str, sources), *link],
                      f"the FMI {fmi} runtime")
    return target


def _libpython() -> str:
    """The shared libpython of this interpreter ("" if it has none)."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    for name in (sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")):
        if name and libdir and (".so" in name or name.endswith(".dylib")):
            path = Path(libdir) / name
            if path.is_file():
                return str(path)
    return ""


def runtime_manifest(*, guid: str, name: str, files: Iterable[str], fmi: int = 2) -> str:
    """The runtime manifest (``resources/wmr_fmu_runtime.txt``) of FMU ``name``; ``guid`` is the
    FMI 2 guid or the FMI 3 instantiationToken (``fmi`` names the runtime in the comment line)."""
    source = "wmr_fmi_runtime.c" if fmi == 2 else "wmr_fmi3_runtime.c"
    lines = [
        f"# wmr-fmu {__version__}: read by the FMU's binary (fmi_runtime/{source})",
        f"guid={guid}",
        f"model_identifier={name}",
        f"slave_class={name}",
        f"python_version={sys.version_info.major}.{sys.version_info.minor}",
        f"python_executable={getattr(sys, '_base_executable', '') or sys.executable}",
        f"python_home={sys.base_prefix}",
        f"python_libpython={_libpython()}",
    ]
    lines += [f"require={path}" for path in sorted(files)]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- rewriting
_IMPORT_WMR = re.compile(r"^(\s*(?:from|import)\s+)wmr_fmu\b", re.MULTILINE)
_IMPORT_PYTHONFMU = re.compile(r"^(\s*(?:from|import)\s+)pythonfmu\b", re.MULTILINE)


def _rewrite_imports(source: str, package: str, *, pythonfmu: bool) -> str:
    source = _IMPORT_WMR.sub(lambda m: m.group(1) + package, source)
    if pythonfmu:
        source = _IMPORT_PYTHONFMU.sub(lambda m: m.group(1) + package + ".pythonfmu", source)
    return source


def _stage(name: str, script: Path, model_dir: Path, stage: Path, module: str, package: str) -> Path:
    """Write the renamed slave module and its bundle package into ``stage``."""
    pkg = stage / package
    (pkg / "model").mkdir(parents=True)
    (pkg / "__init__.py").write_text(
        f'"""Code bundled into the {name} FMU (wmr-fmu {__version__})."""\n'
    )
    for src in _python_sources(model_dir):
        dest = pkg / "model" / src.relative_to(model_dir)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dest)
    for src, relative in bundled_files():
        dest = pkg / relative
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dest)
    module_file = stage / f"{module}.py"
    module_file.write_text(_rewrite_imports(script.read_text(), package, pythonfmu=False))
    return module_file


def _port_table(module: str, class_name: str) -> tuple[dict, type]:
    """Port metadata from the slave class (already imported by the builder)."""
    cls = getattr(sys.modules[module], class_name)
    instance = cls(instance_name="wmr-fmu-build", resources="")
    return instance.ports, cls


def fmu_guid(name: str, digest: str) -> str:
    """The GUID of FMU ``name`` built from sources with content hash ``digest``."""
    return "{" + str(uuid.uuid5(_GUID_NAMESPACE, f"{name}-{digest}")) + "}"


def _post_process_xml(xml: bytes, name: str, ports: dict, cls: type, digest: str) -> bytes:
    """The FMU's modelDescription.xml with everything its port declarations say (units with base
    units, descriptions, min/max, calculated outputs, dependencies, InitialUnknowns)."""
    used_units = sorted({p.unit for p in ports.values() if p.unit})
    unknown = [u for u in used_units if u not in UNIT_DEFINITIONS]
    if unknown:
        raise WmrFmuError(f"{name}: ports use undefined units {unknown}")
    inputs = [p.name for p in ports.values() if p.causality == "input"]
    # Direct feed-through: every output depends on every input, or on none (state only).
    depends = inputs if getattr(cls, "direct_feedthrough", False) else []
    attributes = {"guid": fmu_guid(name, digest), "version": f"{__version__}+{digest}"}
    if getattr(cls, "description", ""):
        attributes["description"] = cls.description
    edits = XmlEdits(
        attributes=attributes,
        cosimulation={"canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
                      "canHandleVariableCommunicationStepSize": "true",
                      "canBeInstantiatedOnlyOncePerProcess": "false"},
        variables={p.name: VariableEdit(
            unit=p.unit, description=p.description, minimum=p.minimum, maximum=p.maximum,
            start=float(p.start) if p.type == "Real" and p.start is not None else None)
            for p in ports.values()},
        base_units=UNIT_DEFINITIONS,
        dependencies={p.name: depends for p in ports.values() if p.causality == "output"},
        calculated_outputs=True,
    )
    try:
        return post_process(xml, edits)
    except ValueError as exc:
        raise WmrFmuError(f"{name}: modelDescription.xml: {exc}") from None


_BUILDER_IMPORT = b"from .builder import FmuBuilder\n"
_LAZY_BUILDER = b"""

def __getattr__(name):  # wmr-fmu: the builder is imported on first use, not by every FMU
    if name == "FmuBuilder":
        from .builder import FmuBuilder

        return FmuBuilder
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
"""


def _lazy_builder(init: bytes) -> bytes:
    """The bundled pythonfmu's ``__init__`` without its eager import of the builder (argparse,
    xml.dom, the CSV builder: ≈ 2–3 ms of every FMU's instantiation, never used by a slave)."""
    if _BUILDER_IMPORT not in init:
        return init
    return init.replace(_BUILDER_IMPORT, b"") + _LAZY_BUILDER


def _bytecode(arcname: str, source: bytes) -> tuple[str, bytes]:
    """``(member name, contents)`` of the checked-hash ``.pyc`` of one bundled source.

    An FMU is extracted afresh for every run, so without these its Python would be compiled
    from source every time (≈ 0.1 s of a upcc run). Checked-hash pycs stay valid whatever the
    extracted files' mtimes, and Python ignores them (compiling the source) if they do not match
    it or were made by another Python version (``__pycache__/<name>.<cache tag>.pyc``).
    """
    import importlib.util
    from importlib._bootstrap_external import _code_to_hash_pyc  # type: ignore[attr-defined]

    code = compile(source, arcname, "exec", dont_inherit=True)
    data = _code_to_hash_pyc(code, importlib.util.source_hash(source), checked=True)
    return importlib.util.cache_from_source(arcname), bytes(data)


def _rewrite_archive(
    built: Path, target: Path, *, name: str, module: str, package: str, digest: str,
    ports: dict, cls: type, runtime: Path | None, staged: tuple[str, str],
) -> None:
    stage_module, stage_package = staged
    platform_folder = _platform_folder()
    ext = _shim_extension()
    stock_binary = f"binaries/{platform_folder}/{name}{ext}" if platform_folder else None
    bundled = {f"resources/{package}/{relative}" for _, relative in bundled_files()}
    buffer = io.BytesIO()
    resources: list[str] = []
    with zipfile.ZipFile(built) as src, zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = src.read(info.filename)
            arcname = info.filename
            if arcname == f"resources/{stage_module}.py":
                arcname = f"resources/{module}.py"
                data = data.replace(stage_package.encode(), package.encode())
            elif arcname.startswith(f"resources/{stage_package}/"):
                arcname = f"resources/{package}/" + arcname[len(f"resources/{stage_package}/"):]
            elif arcname == "resources/slavemodule.txt":
                data = module.encode()
            if arcname == "modelDescription.xml":
                data = _post_process_xml(data, name, ports, cls, digest)
            elif arcname.startswith("resources/pythonfmu/"):
                arcname = f"resources/{package}/pythonfmu/" + arcname[len("resources/pythonfmu/"):]
                if arcname.endswith("/pythonfmu/__init__.py"):
                    data = _lazy_builder(data)
            elif arcname == f"resources/{module}.py" or arcname in bundled:
                data = _rewrite_imports(data.decode(), package, pythonfmu=True).encode()
            elif runtime is not None and arcname == stock_binary:
                data = runtime.read_bytes()
            if arcname.endswith("/") or "__pycache__" in arcname:
                continue
            if arcname.startswith("resources/"):
                resources.append(arcname[len("resources/"):])
            out_info = zipfile.ZipInfo(arcname, date_time=info.date_time)
            out_info.external_attr = info.external_attr
            out_info.compress_type = zipfile.ZIP_DEFLATED
            dst.writestr(out_info, data)
            if arcname.startswith("resources/") and arcname.endswith(".py"):
                pyc = _bytecode(arcname, data)
                pyc_info = zipfile.ZipInfo(pyc[0], date_time=info.date_time)
                pyc_info.external_attr = info.external_attr
                pyc_info.compress_type = zipfile.ZIP_DEFLATED
                dst.writestr(pyc_info, pyc[1])
        dst.writestr("resources/requirements.txt",
                     "# none: the bundled code needs only the Python >= 3.11 standard library\n")
        if runtime is not None:
            dst.writestr(RUNTIME_MANIFEST, runtime_manifest(
                guid=fmu_guid(name, digest), name=name, files=resources))
        record = {
            "name": name, "version": __version__, "source_hash": digest,
            "module": module, "package": package, "native_runtime": runtime is not None,
        }
        dst.writestr(_BUILD_RECORD, json.dumps(record, indent=2) + "\n")
    write_atomic(target, buffer.getvalue())


# --------------------------------------------------------------------------- public API
def build_fmu(
    name: str,
    out: Path | None = None,
    *,
    script: Path | None = None,
    model_dir: Path = MODEL_DIR,
) -> Path:
    """Build one FMU into ``out`` and return its path. ``script`` overrides the slave script."""
    from pythonfmu.builder import FmuBuilder

    out = Path(out) if out is not None else DEFAULT_BUILD_DIR
    out.mkdir(parents=True, exist_ok=True)
    script = Path(script) if script is not None else slave_script(name)
    digest = source_hash(script, model_dir)
    module = f"{name.lower()}_{digest}"
    package = f"wmr_fmu_{name.lower()}_{digest}"
    runtime = compile_runtime(out / ".runtime")
    if runtime is None:
        log.warning(
            "%s: no C compiler / unsupported platform: keeping pythonfmu's stock binary; a native "
            "host then needs libpython preloaded, and errors are reported as fmi2Discard (doStep) "
            "or only logged (initialization)", name,
        )
    with tempfile.TemporaryDirectory(prefix=f"wmr_fmu_build_{name}_") as tmpdir:
        stage = Path(tmpdir) / "stage"
        stage.mkdir()
        # Staged under build-only names, so the build never meets a loaded instance's modules
        # in sys.modules (and vice versa); the archive rewrite gives the run-time names.
        stage_module, stage_package = f"wmrbuild_{module}", f"wmrbuild_{package}"
        module_file = _stage(name, script, model_dir, stage, stage_module, stage_package)
        built_dir = Path(tmpdir) / "built"
        built = FmuBuilder.build_FMU(
            module_file,
            dest=built_dir / f"{name}.fmu",
            project_files=[stage / stage_package],
            canGetAndSetFMUstate=True,
            canSerializeFMUstate=True,
        )
        try:
            ports, cls = _port_table(stage_module, name)
        finally:
            # The builder imported the staged copy; an FMU of the same build loaded later in
            # this process must import its own resources, not these build-time modules.
            while str(stage) in sys.path:
                sys.path.remove(str(stage))
            for loaded in [m for m in sys.modules if m in (stage_module, stage_package)
                           or m.startswith(stage_package + ".")]:
                del sys.modules[loaded]
        target = out / f"{name}.fmu"
        _rewrite_archive(
            Path(built), target, name=name, module=module, package=package, digest=digest,
            ports=ports, cls=cls, runtime=runtime, staged=(stage_module, stage_package),
        )
    log.info("built %s", target)
    return target


def build_record(fmu: Path) -> dict | None:
    """The build record stored in an FMU, or None if absent/unreadable."""
    try:
        with zipfile.ZipFile(fmu) as archive:
            return json.loads(archive.read(_BUILD_RECORD))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


def ensure_built(name: str, out: Path | None = None, *, fmi: int = 2) -> Path:
    """Path of FMU ``name`` in ``out``, (re)built if missing or built from other sources.
    ``fmi=3``: the FMI 3.0 variant (:func:`wmr_fmu.fmubuild3.ensure_built`, default directory
    ``<build dir>/fmi3``)."""
    if fmi != 2:
        return _fmi3_module(fmi).ensure_built(name, out)
    out = Path(out) if out is not None else DEFAULT_BUILD_DIR
    target = out / f"{name}.fmu"
    if not SLAVE_DIR.is_dir() and target.is_file() and name in FMU_NAMES:
        return target  # installed without the sources: use the FMU that is there
    script = slave_script(name)
    record = build_record(target) if target.is_file() else None
    if record is None or record.get("source_hash") != source_hash(script):
        return build_fmu(name, out)
    return target


def _fmi3_module(fmi: int) -> types.ModuleType:
    if fmi != 3:
        raise WmrFmuError(f"FMI version {fmi!r} is not supported (2 or 3)")
    from . import fmubuild3

    return fmubuild3


def build_all(out: Path | None = None, names: Iterable[str] | None = None, *,
              fmi: int = 2) -> dict[str, Path]:
    """Build the named FMUs (default: all of :data:`FMU_NAMES`) into ``out``; ``fmi=3``: their
    FMI 3.0 variants (:func:`wmr_fmu.fmubuild3.build_all`, default directory ``<build dir>/fmi3``)."""
    if fmi != 2:
        return _fmi3_module(fmi).build_all(out, names)
    selected = list(names) if names is not None else list(FMU_NAMES)
    for name in selected:
        if name not in FMU_NAMES:
            raise WmrFmuError(f"unknown FMU {name!r}; known: {', '.join(FMU_NAMES)}")
    return {name: build_fmu(name, out) for name in selected}
