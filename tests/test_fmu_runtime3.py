"""Our FMI 3.0 runtime (``wmr_fmu/fmi_runtime/wmr_fmi3_runtime.c``) in place of pythonfmu3's own.

Two small pythonfmu3 slaves (``tests/fmi3_slaves/``: Counter3, Co-Simulation; Decay3, Model
Exchange) are built with pythonfmu3's own builder; their binary is replaced by ours and the runtime
manifest added (what a wmr-fmu FMI 3 build does). Then:

- FMPy simulates both (Co-Simulation and Model Exchange, in a subprocess): the same values bit for
  bit as with pythonfmu3's stock binary.
- The plain C host ``tests/c_host/fmi3_host.c`` in a scrubbed environment (``HOME`` only) with
  every resourcePath form (plain path as FMI 3 passes it, with or without the trailing slash, and
  the file URI forms), in a folder whose path holds a space, ``%``, ``#`` and a non-ASCII letter;
  Model Exchange (explicit Euler over the ME functions); the FMU state functions (get, set,
  serialize, deserialize); every value type; unsupported and wrong-interface calls.
- Statuses as in the FMI 2 runtime: an escaped exception is fmi3Fatal (and the instance refuses
  further calls), a KeyboardInterrupt fmi3Error, a logged error fmi3Error.
- Damaged archives (no slavemodule.txt, no slave script, a bundled file missing, wrong
  instantiationToken, wrong modelIdentifier, no Python found): NULL and one message.
- The binary needs libc and libdl only, glibc symbols of 2.15 at most (x86_64), and both runtimes
  export nothing of the shared core but the URI parser.
"""

from __future__ import annotations

import itertools
import json
import math
import platform
import re
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Callable
from pathlib import Path

import pytest
from interop_support import scrubbed_environment

from wmr_fmu import fmubuild

HERE = Path(__file__).parent
SLAVES = HERE / "fmi3_slaves"
C_SOURCE = HERE / "c_host" / "fmi3_host.c"
PLATFORM = f"{platform.machine()}-{'darwin' if sys.platform == 'darwin' else 'linux'}"
EXT = ".dylib" if sys.platform == "darwin" else ".so"


# --------------------------------------------------------------------------- building
def _build_with_pythonfmu3(script: Path, out: Path) -> Path:
    """pythonfmu3's own builder, in a subprocess (it imports the slave script)."""
    code = ("import sys; from pythonfmu3 import FmuBuilder; "
            "print(FmuBuilder.build_FMU(sys.argv[1], dest=sys.argv[2], canGetAndSetFMUState=True, "
            "canSerializeFMUState=True))")
    completed = subprocess.run([sys.executable, "-c", code, str(script), str(out)],
                               capture_output=True, text=True, timeout=120, check=False)
    assert completed.returncode == 0, completed.stderr
    return Path(completed.stdout.strip().splitlines()[-1])


def _with_our_runtime(stock: Path, runtime: Path, target: Path,
                      manifest_edit: Callable[[str], str] = lambda m: m) -> Path:
    """``stock`` with our FMI 3 binary and the runtime manifest (as a wmr-fmu build makes it)."""
    with zipfile.ZipFile(stock) as src, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as dst:
        xml = src.read("modelDescription.xml").decode()
        token = re.search(r'instantiationToken="([^"]*)"', xml).group(1)
        identifier = re.search(r'modelIdentifier="([^"]*)"', xml).group(1)
        binary = f"binaries/{PLATFORM}/{identifier}{EXT}"
        files = [n[len("resources/"):] for n in src.namelist() if n.startswith("resources/")]
        for info in src.infolist():
            dst.writestr(info, runtime.read_bytes() if info.filename == binary
                         else src.read(info.filename))
        if binary not in src.namelist():
            dst.writestr(binary, runtime.read_bytes())
        dst.writestr(fmubuild.RUNTIME_MANIFEST, manifest_edit(fmubuild.runtime_manifest(
            guid=token, name=identifier, files=files, fmi=3)))
    return target


@pytest.fixture(scope="module")
def runtime3(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = fmubuild.compile_runtime(tmp_path_factory.mktemp("runtime3"), fmi=3)
    assert path is not None, "a C compiler is required to build the FMUs' runtime"
    return path


@pytest.fixture(scope="module")
def fmus(runtime3: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Path]]:
    """{name: (pythonfmu3's FMU, the same FMU with our runtime)}"""
    out = tmp_path_factory.mktemp("fmi3_fmus")
    built = {}
    for name in ("Counter3", "Decay3"):
        stock = _build_with_pythonfmu3(SLAVES / f"{name}.py", out / "stock")
        built[name] = (stock, _with_our_runtime(stock, runtime3, out / f"{name}.fmu"))
    return built


@pytest.fixture(scope="module")
def c_host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    exe = tmp_path_factory.mktemp("c_host3") / "fmi3_host"
    subprocess.run(["cc", "-O2", "-Wall", "-Wextra", "-Werror", "-I", str(fmubuild.RUNTIME_DIR),
                    "-o", str(exe), str(C_SOURCE), "-ldl"], check=True, capture_output=True,
                   text=True)
    return exe


# --------------------------------------------------------------------------- helpers
def unzip(fmu: Path, folder: Path) -> Path:
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(folder)
    return folder


def description(folder: Path) -> tuple[str, str, dict[str, int]]:
    """instantiationToken, modelIdentifier and {variable: value reference} of an unzipped FMU."""
    xml = (folder / "modelDescription.xml").read_text()
    token = re.search(r'instantiationToken="([^"]*)"', xml).group(1)
    identifier = re.search(r'modelIdentifier="([^"]*)"', xml).group(1)
    refs = {m.group(1): int(m.group(2))
            for m in re.finditer(r'name="([^"]*)" valueReference="(\d+)"', xml)}
    return token, identifier, refs


def run_host(c_host: Path, mode: str, folder: Path, location: str, *args: str, steps: int = 6,
             token: str | None = None, identifier: str | None = None,
             env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    md_token, md_identifier, _ = description(folder)
    binary = folder / "binaries" / PLATFORM / f"{identifier or md_identifier}{EXT}"
    command = [str(c_host), mode, str(binary), location, md_token if token is None else token,
               "0", "0.1", str(steps), *args]
    completed = subprocess.run(command, capture_output=True, text=True, timeout=120,
                               env=env or scrubbed_environment(), check=False)
    assert completed.returncode >= 0, f"killed by signal {-completed.returncode}"
    return completed


def counter_args(folder: Path, **assignments: str) -> list[str]:
    """u = 1.5 and the given Counter3 assignments (typed), reading y, steps and label."""
    _, _, refs = description(folder)
    kinds = {"fail_at": "i", "interrupt_at": "i", "error_at": "i", "stop_at": "i", "event_at": "i",
             "discard_at": "i", "big": "I",
             "ubig": "U", "active": "b", "gain": "f"}
    args = [f"f:{refs['u']}=1.5"]
    args += [f"{kinds[name]}:{refs[name]}={value}" for name, value in assignments.items()]
    return [*args, f"out=f:{refs['y']},i:{refs['steps']},s:{refs['label']}"]


def errors(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if "logStatusError" in line]


# --------------------------------------------------------------------------- binary
def test_runtime3_links_libc_and_libdl_only(runtime3: Path) -> None:
    """Portability as the FMI 2 runtime: libc/libdl, old glibc symbol versions, no libstdc++."""
    readelf = shutil.which("readelf")
    assert readelf is not None, "binutils (readelf) is required"
    dynamic = subprocess.run([readelf, "-d", "-V", str(runtime3)], capture_output=True, text=True,
                             check=True).stdout
    needed = set(re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", dynamic))
    assert needed <= {"libc.so.6", "libdl.so.2"}, needed
    versions = [tuple(int(x) for x in v.split(".")) for v in re.findall(r"GLIBC_([0-9.]+)", dynamic)]
    assert max(versions) <= ((2, 15) if platform.machine() == "x86_64" else (2, 17)), max(versions)
    assert "GLIBCXX" not in dynamic


def _exported(binary: Path) -> set[str]:
    nm = shutil.which("nm")
    assert nm is not None, "binutils (nm) is required"
    listing = subprocess.run([nm, "-D", "--defined-only", str(binary)], capture_output=True,
                             text=True, check=True).stdout
    return {line.split()[-1] for line in listing.splitlines() if line.strip()}


def _standard_functions(header: Path, prefix: str) -> set[str]:
    return set(re.findall(rf"\b({prefix}[A-Za-z0-9]+)TYPE\s+{prefix}", header.read_text()))


def test_both_runtimes_export_their_fmi_functions_only(runtime3: Path, tmp_path: Path) -> None:
    """The shared core (wmr_fmi_common.c) stays hidden: each binary exports its FMI version's
    functions, the URI parser, the kernels module (wmr_kernels_module, for the tests) and (FMI 2)
    wmrFmi2Batch, wmrFmi2PyBatch and the master's step loop wmrFmi2StepLoop, nothing else."""
    fmi3 = _standard_functions(fmubuild.RUNTIME_DIR / "fmi3Functions.h", "fmi3")
    assert len(fmi3) > 70 and "fmi3DoStep" in fmi3 and "fmi3GetFloat64" in fmi3
    assert _exported(runtime3) == fmi3 | {"wmr_fmi_parse_resource_uri",
                                          "wmr_kernels_module"}  # all of FMI 3
    import fmpy

    fmi2 = _standard_functions(Path(fmpy.__file__).parent / "c-code" / "fmi2Functions.h", "fmi2")
    assert "fmi2DoStep" in fmi2
    runtime2 = fmubuild.compile_runtime(tmp_path, fmi=2)
    assert runtime2 is not None
    exported = _exported(runtime2)  # the Co-Simulation functions of FMI 2
    assert exported - fmi2 == {"wmr_fmi_parse_resource_uri", "wmrFmi2Batch", "wmrFmi2PyBatch",
                               "wmrFmi2StepLoop", "wmr_kernels_module"}
    assert {"fmi2DoStep", "fmi2Instantiate", "fmi2GetReal"} <= exported


def test_compile_runtime_rejects_unknown_version(tmp_path: Path) -> None:
    with pytest.raises(fmubuild.WmrFmuError, match="no native runtime for FMI 4"):
        fmubuild.compile_runtime(tmp_path, fmi=4)


# --------------------------------------------------------------------------- FMPy
_FMPY_SCRIPT = """
import json, sys
import fmpy
out = {}
for label, cs, me in zip(("stock", "ours"), sys.argv[1:3], sys.argv[3:5]):
    r = fmpy.simulate_fmu(cs, fmi_type="CoSimulation", stop_time=1.0, output_interval=0.1,
                          start_values={"u": 1.5, "gain": 3.0}, output=["y", "steps"])
    out[label + " cs"] = [list(map(float, row)) for row in r]
    r = fmpy.simulate_fmu(me, fmi_type="ModelExchange", stop_time=1.0, start_values={"k": 2.0},
                          output=["x", "updates"])
    out[label + " me"] = [list(map(float, row)) for row in r]
print(json.dumps(out))
"""


def test_fmpy_co_simulation_and_model_exchange(fmus: dict[str, tuple[Path, Path]]) -> None:
    """FMPy's FMI 3 CS and ME drivers: the same values as with pythonfmu3's own binary."""
    (counter_stock, counter), (decay_stock, decay) = fmus["Counter3"], fmus["Decay3"]
    completed = subprocess.run(
        [sys.executable, "-c", _FMPY_SCRIPT, str(counter_stock), str(counter), str(decay_stock),
         str(decay)], capture_output=True, text=True, timeout=300, check=False)
    assert completed.returncode == 0, completed.stderr
    results = json.loads(completed.stdout.strip().splitlines()[-1])
    assert results["ours cs"] == results["stock cs"]
    assert results["ours me"] == results["stock me"]
    t, y, steps = results["ours cs"][-1]
    assert (t, steps) == (1.0, 10.0)
    assert y == pytest.approx(4.5, rel=1e-12)  # y = gain * u * t
    t, x, updates = results["ours me"][-1]
    assert t == 1.0
    assert x == pytest.approx(math.exp(-2.0), rel=1e-2)  # exp(-k t)
    # the state event z = x - 1/2 = 0 at ln 2 / k (located by FMPy through
    # fmi3GetEventIndicators), then fmi3UpdateDiscreteStates: after initialisation and there
    assert updates == 2
    times = [row[0] for row in results["ours me"]]
    event = [a for a, b in itertools.pairwise(times) if a == b]
    assert len(event) == 1 and event[0] == pytest.approx(math.log(2) / 2, abs=1e-3)


# --------------------------------------------------------------------------- C host
LOCATIONS: dict[str, Callable[[Path], str]] = {
    "plain path": str,
    "plain path/": lambda p: str(p) + "/",
    "file:/p": lambda p: "file:" + p.as_uri()[len("file://"):],
    "file:///p": lambda p: p.as_uri(),
    "file:///p/": lambda p: p.as_uri() + "/",
    "file://localhost/p": lambda p: "file://localhost" + p.as_uri()[len("file://"):],
}


@pytest.fixture(scope="module")
def reference_rows(c_host: Path, fmus: dict[str, tuple[Path, Path]],
                   tmp_path_factory: pytest.TempPathFactory) -> str:
    folder = unzip(fmus["Counter3"][1], tmp_path_factory.mktemp("plain3"))
    completed = run_host(c_host, "cs", folder, str(folder / "resources") + "/",
                         *counter_args(folder))
    assert completed.returncode == 0, completed.stderr
    rows = completed.stdout.splitlines()
    assert len(rows) == 7
    assert rows[0] == "0,0,0,start"
    assert rows[-1].split(",")[2:] == ["6", "step 6"]
    assert float(rows[-1].split(",")[1]) == pytest.approx(1.8, rel=1e-12)  # gain * u * t = 2 * 1.5 * 0.6
    return completed.stdout


@pytest.mark.parametrize("form", sorted(LOCATIONS))
@pytest.mark.parametrize("folder_name", ["plain", "with space%25 #\u00fc"])
def test_c_host_every_resource_path_form(form: str, folder_name: str, c_host: Path,
                                         fmus: dict[str, tuple[Path, Path]], reference_rows: str,
                                         tmp_path: Path) -> None:
    folder = unzip(fmus["Counter3"][1], tmp_path / folder_name)
    completed = run_host(c_host, "cs", folder, LOCATIONS[form](folder / "resources"),
                         *counter_args(folder))
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout == reference_rows
    assert errors(completed.stderr) == []


@pytest.mark.parametrize("override", ["executable", "venv executable"])
def test_c_host_python_override(override: str, c_host: Path, fmus: dict[str, tuple[Path, Path]],
                                reference_rows: str, tmp_path: Path) -> None:
    """WMR_FMU_PYTHON, as for FMI 2 (the shared discovery)."""
    folder = unzip(fmus["Counter3"][1], tmp_path / "fmu")
    value = {"executable": getattr(sys, "_base_executable", sys.executable),
             "venv executable": sys.executable}[override]
    completed = run_host(c_host, "cs", folder, str(folder / "resources"), *counter_args(folder),
                         env=scrubbed_environment(WMR_FMU_PYTHON=value))
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout == reference_rows


def _steps(stderr: str) -> list[tuple[int, int, int, int, float]]:
    """(step, status, eventHandlingNeeded, earlyReturn, lastSuccessfulTime) of each fmi3DoStep"""
    return [(int(k), int(st), int(e), int(r), float(t)) for k, st, e, r, t in re.findall(
        r"step (\d+): status (\d) event (\d) early (\d) lastSuccessfulTime (\S+)", stderr)]


def test_c_host_do_step_outputs(c_host: Path, fmus: dict[str, tuple[Path, Path]],
                                tmp_path: Path) -> None:
    """fmi3DoStep's outputs: lastSuccessfulTime = t + h; the slave's eventHandlingNeeded (its
    earlyReturn only where the host allowed early returns: not here); its terminateSimulation
    (with a warning: the call's status stays below Error)."""
    folder = unzip(fmus["Counter3"][1], tmp_path / "fmu")
    completed = run_host(c_host, "cs", folder, str(folder / "resources"),
                         *counter_args(folder, stop_at="3", event_at="1"))
    assert completed.returncode == 0, completed.stderr
    assert len(completed.stdout.splitlines()) == 4  # the initial row and three steps
    assert "terminateSimulation at 0.30000000000000004" in completed.stderr
    assert _steps(completed.stderr) == [(0, 0, 0, 0, 0.1), (1, 0, 1, 0, 0.2),
                                        (2, 1, 0, 0, 0.2 + 0.1)]


def test_c_host_do_step_discard(c_host: Path, fmus: dict[str, tuple[Path, Path]],
                                tmp_path: Path) -> None:
    """do_step returning False is fmi3Discard (as pythonfmu3), lastSuccessfulTime the step's start."""
    folder = unzip(fmus["Counter3"][1], tmp_path / "fmu")
    completed = run_host(c_host, "cs", folder, str(folder / "resources"),
                         *counter_args(folder, discard_at="2"))
    assert completed.returncode == 2
    assert _steps(completed.stderr)[-1] == (2, 2, 0, 0, 0.1 + 0.1)
    assert "fmi3DoStep returned 2" in completed.stderr
    assert errors(completed.stderr) == []


def test_c_host_every_value_type(c_host: Path, fmus: dict[str, tuple[Path, Path]],
                                 tmp_path: Path) -> None:
    """Float64, Int32, Int64, UInt64 (the full range), Boolean and String through the C API."""
    folder = unzip(fmus["Counter3"][1], tmp_path / "fmu")
    _, _, refs = description(folder)
    completed = run_host(
        c_host, "cs", folder, str(folder / "resources"), f"I:{refs['big']}=-9223372036854775807",
        f"U:{refs['ubig']}=18446744073709551615", f"b:{refs['active']}=0", f"f:{refs['u']}=1.5",
        f"out=f:{refs['y']},I:{refs['big']},U:{refs['ubig']},b:{refs['active']},s:{refs['label']}",
        steps=2)
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout.splitlines()[-1] == \
        "0.20000000000000001,0,-9223372036854775807,18446744073709551615,0,step 2"


def test_c_host_model_exchange(c_host: Path, fmus: dict[str, tuple[Path, Path]],
                               tmp_path: Path) -> None:
    """Explicit Euler over fmi3GetContinuousStateDerivatives / fmi3SetContinuousStates: exactly
    x_{k+1} = x_k + h (-k x_k); one state, one event indicator x - 1/2."""
    folder = unzip(fmus["Decay3"][1], tmp_path / "fmu")
    _, _, refs = description(folder)
    completed = run_host(c_host, "me", folder, (folder / "resources").as_uri(),
                         f"f:{refs['k']}=2.0", f"out=f:{refs['x']},f:{refs['time']}")
    assert completed.returncode == 0, completed.stderr
    assert "states 1 event indicators 1" in completed.stderr
    x, expected = 1.0, []
    for k in range(7):
        t = 0.0 + k * 0.1  # the host's start + k * step
        expected.append([t, x, t])
        x = x + 0.1 * (-2.0 * x)
    assert [[float(v) for v in row.split(",")] for row in completed.stdout.splitlines()] == expected
    indicators = re.findall(r"event indicators at (\S+): (\S+)", completed.stderr)
    assert [(float(t), float(z)) for t, z in indicators] == [(t, x - 0.5) for t, x, _ in expected[1:]]
    assert "unexpected" not in completed.stderr


def test_c_host_fmu_state(c_host: Path, fmus: dict[str, tuple[Path, Path]],
                          tmp_path: Path) -> None:
    """fmi3GetFMUState after 3 of 6 steps; the serialized and deserialized state and the
    in-memory one each bring the slave back: the last 3 rows three times, identical."""
    folder = unzip(fmus["Counter3"][1], tmp_path / "fmu")
    completed = run_host(c_host, "state", folder, str(folder / "resources"), *counter_args(folder))
    assert completed.returncode == 0, completed.stderr
    rows = completed.stdout.splitlines()
    assert len(rows) == 1 + 3 + 3 * 3
    assert rows[4:7] == rows[7:10] == rows[10:13]
    assert rows[6].endswith(",6,step 6") and rows[3].endswith(",3,step 3")
    assert re.search(r"state \d+ bytes", completed.stderr)


def test_c_host_unsupported_and_wrong_interface_calls(c_host: Path,
                                                      fmus: dict[str, tuple[Path, Path]],
                                                      tmp_path: Path) -> None:
    folder = unzip(fmus["Counter3"][1], tmp_path / "fmu")
    completed = run_host(c_host, "probe", folder, str(folder / "resources"))
    assert completed.returncode == 0, completed.stderr
    statuses = dict(line.rsplit(" ", 1) for line in completed.stdout.splitlines())
    assert statuses.pop("fmi3InstantiateScheduledExecution") == "NULL"
    assert set(statuses.values()) == {"3"}, statuses  # fmi3Error each
    messages = errors(completed.stderr)
    assert len(messages) == len(statuses) + 1  # one message per call
    expected = ["fmi3GetNumberOfContinuousStates: not available, the instance was created for "
                "Co-Simulation", "fmi3GetClock (clocks) is not supported by this FMU",
                "fmi3GetDirectionalDerivative is not supported",
                "fmi3GetFloat32: the slave has no get_float32",
                "the slave returned 1 values for 1 references, the host asked for nValues = 2",
                "Co-Simulation and Model Exchange only"]
    for text in expected:
        assert any(text in m for m in messages), (text, messages)


def test_c_host_model_exchange_of_a_co_simulation_slave(c_host: Path,
                                                        fmus: dict[str, tuple[Path, Path]],
                                                        tmp_path: Path) -> None:
    folder = unzip(fmus["Counter3"][1], tmp_path / "fmu")
    completed = run_host(c_host, "me", folder, str(folder / "resources"))
    assert completed.returncode == 2
    assert "fmi3InstantiateModelExchange returned NULL" in completed.stderr
    messages = errors(completed.stderr)
    assert len(messages) == 1 and "does not implement Model Exchange" in messages[0]


# --------------------------------------------------------------------------- statuses
def test_escaped_exception_is_fatal(c_host: Path, fmus: dict[str, tuple[Path, Path]],
                                    tmp_path: Path) -> None:
    folder = unzip(fmus["Counter3"][1], tmp_path / "fmu")
    completed = run_host(c_host, "cs", folder, str(folder / "resources"),
                         *counter_args(folder, fail_at="2"))
    assert completed.returncode == 2
    assert len(completed.stdout.splitlines()) == 3  # initial row, steps 0 and 1
    assert "fmi3DoStep returned 4" in completed.stderr
    assert ("fmi3DoStep: unhandled Python exception in the slave: RuntimeError: boom at step 2"
            in completed.stderr)
    # the instance refuses further calls (fmi3Terminate), fmi3FreeInstance still frees it
    assert "fmi3Terminate returned 4" in completed.stderr
    assert "instance is unusable after a fatal error" in completed.stderr


def test_keyboard_interrupt_is_error(c_host: Path, fmus: dict[str, tuple[Path, Path]],
                                     tmp_path: Path) -> None:
    folder = unzip(fmus["Counter3"][1], tmp_path / "fmu")
    completed = run_host(c_host, "cs", folder, str(folder / "resources"),
                         *counter_args(folder, interrupt_at="1"))
    assert completed.returncode == 2
    assert "fmi3DoStep returned 3" in completed.stderr
    assert "fmi3DoStep interrupted (KeyboardInterrupt)" in completed.stderr
    assert "fmi3Terminate returned" not in completed.stderr  # still usable


def test_logged_error_is_the_calls_status(c_host: Path, fmus: dict[str, tuple[Path, Path]],
                                          tmp_path: Path) -> None:
    folder = unzip(fmus["Counter3"][1], tmp_path / "fmu")
    completed = run_host(c_host, "cs", folder, str(folder / "resources"),
                         *counter_args(folder, error_at="1"))
    assert completed.returncode == 2
    assert "fmi3DoStep returned 3" in completed.stderr
    assert errors(completed.stderr) == ["[3 logStatusError] bad input at step 1"]


# --------------------------------------------------------------------------- damaged FMUs
def _repack(source: Path, target: Path, *, drop: Callable[[str], bool] = lambda n: False,
            rename: Callable[[str], str] = lambda n: n,
            edit: Callable[[str, bytes], bytes] = lambda n, d: d) -> Path:
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            if not drop(info.filename):
                dst.writestr(rename(info.filename), edit(info.filename, src.read(info.filename)))
    return target


def _damage(kind: str, source: Path, target: Path) -> Path:
    if kind == "no slavemodule.txt":
        return _repack(source, target, drop=lambda n: n == "resources/slavemodule.txt")
    if kind == "no slave script":
        return _repack(source, target, drop=lambda n: n == "resources/Counter3.py")
    if kind == "bundled package missing":
        return _repack(source, target, drop=lambda n: n == "resources/pythonfmu3/__init__.py")
    if kind == "no runtime manifest":
        return _repack(source, target, drop=lambda n: n == fmubuild.RUNTIME_MANIFEST)
    if kind == "token mismatch in modelDescription.xml":
        return _repack(source, target, edit=lambda n, d: re.sub(
            rb'instantiationToken="[^"]*"', b'instantiationToken="{0000}"', d)
            if n == "modelDescription.xml" else d)
    if kind == "wrong modelIdentifier":
        return _repack(source, target, rename=lambda n: n.replace(f"/Counter3{EXT}", f"/Other{EXT}"))
    if kind == "no Python found":
        return _repack(source, target, edit=lambda n, d: re.sub(
            rb"python_version=[0-9.]+", b"python_version=3.99", d)
            if n == fmubuild.RUNTIME_MANIFEST else d)
    raise AssertionError(kind)


DAMAGES = {
    "no slavemodule.txt": "resources/slavemodule.txt is missing",
    "no slave script": "the slave script resources/Counter3.py is missing",
    "bundled package missing": "bundled file resources/pythonfmu3/__init__.py is missing",
    "no runtime manifest": "resources/wmr_fmu_runtime.txt is missing",
    "token mismatch in modelDescription.xml": "modelDescription.xml has instantiationToken {0000}",
    "wrong modelIdentifier": "wrong modelIdentifier: this binary was built as 'Counter3' but is "
                             "loaded as 'Other'",
    "no Python found": "no usable Python 3.99 found; tried: the build's Python",
}


@pytest.mark.parametrize("kind", sorted(DAMAGES))
def test_damaged_fmu(kind: str, c_host: Path, fmus: dict[str, tuple[Path, Path]],
                     tmp_path: Path) -> None:
    fmu = _damage(kind, fmus["Counter3"][1], tmp_path / "Counter3.fmu")
    folder = unzip(fmu, tmp_path / "fmu")
    identifier = "Other" if kind == "wrong modelIdentifier" else None
    # the host passes the build's token (the damaged modelDescription.xml may not have it)
    token = re.search(r"^guid=(.*)$", zipfile.Path(fmus["Counter3"][1], fmubuild.RUNTIME_MANIFEST)
                      .read_text(), re.MULTILINE).group(1)
    completed = run_host(c_host, "cs", folder, str(folder / "resources"), identifier=identifier,
                         token=token)
    assert completed.returncode == 2, completed.stderr
    messages = errors(completed.stderr)
    assert len(messages) == 1, completed.stderr
    assert DAMAGES[kind] in messages[0]
    assert "fmi3InstantiateCoSimulation returned NULL" in completed.stderr


@pytest.mark.parametrize(("case", "message"), [
    ("wrong token", "wrong instantiationToken: the host passed {1234}, this binary belongs to the "
                    "FMU with instantiationToken "),
    ("remote URI", "resourcePath 'file://fileserver/share/resources' names the host 'fileserver'"),
    ("empty path", "resourcePath is empty"),
])
def test_bad_instantiation_arguments(case: str, message: str, c_host: Path,
                                     fmus: dict[str, tuple[Path, Path]], tmp_path: Path) -> None:
    folder = unzip(fmus["Decay3"][1], tmp_path / "fmu")
    location = {"remote URI": "file://fileserver/share/resources", "empty path": ""}.get(
        case, str(folder / "resources"))
    completed = run_host(c_host, "me", folder, location,
                         token="{1234}" if case == "wrong token" else None)
    assert completed.returncode == 2
    messages = errors(completed.stderr)
    assert len(messages) == 1 and message in messages[0], completed.stderr
    assert "fmi3InstantiateModelExchange returned NULL" in completed.stderr
