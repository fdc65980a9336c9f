"""A second native FMI host that nobody here wrote: libcosim, driven from a C program.

``tests/native_host/libcosim_host.c`` (compiled here with the system ``cc`` and linked against
the ``libcosimc.so`` that the libcosimpy wheel ships) is what a libcosim user writes in C: it
asks libcosimc for the system in an exported ``.ssp`` (or ``OspSystemStructure.xml``), adds a
last-value observer, calls ``cosim_execution_simulate_until`` at every output time and prints
every output. libcosim (with the FMI Library inside it) does all the FMI work — unzipping the
FMUs, the resource URI, ``fmi2Instantiate``, parameters, connections, stepping — in a process
with no Python of its own: neither the program nor libcosimc links libpython.

Compared with
- libcosim driven from Python (``python -m wmr_fmu.libcosim_run``, libcosimpy) on the same file:
  **bit for bit**, every output, every row — the same engine hands the same doubles to the same
  FMU code, only the host process differs (Python there, none here);
- our master with ``coupling = "jacobi"`` (FMPy loads the FMUs): the tolerance of
  ``test_interop_libcosim.py`` (image point 1e-9 px, other outputs 1e-9 relative + 1e-9
  absolute), because libcosim counts integer nanoseconds, so its communication points and step
  sizes are a few ulp away from ours.

The systems cover the six FMUs: upcc (kinematic plant, camera, trajectory, AVSKC; from the .ssp
and from the OSP XML), upcc-baseline (baseline controller), tlc with every instance at 0.1 ms
(dynamic plant, AVSDC; at its own rates it diverges under libcosim's Jacobi scheme, which is the
failure-path test below).

Environment: scrubbed (``HOME`` only: no PATH, no LD_PRELOAD, no PYTHONHOME), as a native tool
starts it; the FMUs' binary finds and starts its Python by itself. The host needs no
LD_LIBRARY_PATH: it carries libcosimc's directory as its run path, and libcosimc needs only the
C/C++ runtime.
"""

from __future__ import annotations

import csv
import importlib.util
import shutil
import subprocess
from dataclasses import replace
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from interop_support import (
    equal_rates,
    load,
    max_difference,
    read_csv,
    resolver,
    run_libcosim,
    run_master,
    scrubbed_environment,
    with_coupling,
)

from wmr_fmu import fmubuild, ssp
from wmr_fmu.scenario import Scenario, with_overrides

HOST_SOURCE = Path(__file__).parent / "native_host" / "libcosim_host.c"
NS_PER_S = 10**9
IMAGE_POINT = ("camera.u", "camera.v")
IMAGE_TOLERANCE_PX = 1e-9

#: system -> (scenario, None for its own steps or (common step, output interval), stop time)
SYSTEMS: dict[str, tuple[str, tuple[str, str] | None, str]] = {
    "upcc": ("upcc", None, "1"),
    "upcc-baseline": ("upcc-baseline", None, "1"),
    "tlc-0.1ms": ("tlc-phi-b-1e8", ("0.0001", "0.001"), "0.05"),
}
#: (system, how libcosim reads it)
CASES = [("upcc", "ssp"), ("upcc", "osp"), ("upcc-baseline", "ssp"), ("tlc-0.1ms", "ssp")]


def _system(name: str) -> Scenario:
    scenario, rates, stop = SYSTEMS[name]
    if rates is None:
        return load(scenario, stop)
    step, interval = rates
    return equal_rates(load(scenario, stop), step, output_interval=interval)


def _ns(seconds: Fraction) -> int:
    ns = seconds * NS_PER_S
    assert ns.denominator == 1, seconds
    return int(ns)


def _libcosimc() -> Path:
    spec = importlib.util.find_spec("libcosimpy")
    assert spec is not None and spec.submodule_search_locations, "libcosimpy is not installed"
    path = Path(next(iter(spec.submodule_search_locations))) / "libcosimc" / "libcosimc.so"
    assert path.is_file(), f"the libcosimpy wheel ships no {path}"
    return path


@pytest.fixture(scope="module")
def libcosim_host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    compiler = shutil.which("cc")
    assert compiler is not None, "the system C compiler (cc) is required for this test"
    library = _libcosimc().parent
    exe = tmp_path_factory.mktemp("native_host") / "libcosim_host"
    subprocess.run([compiler, "-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-o", str(exe),
                    str(HOST_SOURCE), f"-L{library}", "-l:libcosimc.so",
                    f"-Wl,-rpath,{library}"], check=True, capture_output=True, text=True)
    linked = subprocess.run(["ldd", str(exe)], check=True, capture_output=True, text=True).stdout
    assert "libcosimc.so" in linked and "libpython" not in linked, linked
    return exe


def _run_host(host: Path, kind: str, config: Path, system: Scenario, out: Path,
              env: dict[str, str], timeout: float = 300) -> subprocess.CompletedProcess:
    command = [str(host), kind, str(config), str(_ns(system.start_time)),
               str(_ns(system.stop_time)), str(_ns(system.output_interval)), str(out)]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=env,
                          check=False)


def _read_host_csv(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(times in ns, {column: values}) of the host's output; %.17g reads back exactly."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    assert rows, "the host printed no header"
    header, body = rows[0], rows[1:]
    assert header[0] == "time_ns" and len(set(header)) == len(header), header
    times = np.array([int(r[0]) for r in body], dtype=np.int64)
    values = np.array([[float(x) for x in r[1:]] for r in body], dtype=np.float64)
    values = values.reshape(len(body), len(header) - 1)
    return times, {c: values[:, i] for i, c in enumerate(header[1:])}


def _export(system: Scenario, kind: str, folder: Path, built: dict[str, Path]) -> Path:
    if kind == "ssp":
        return ssp.export_ssp(system, folder / f"{system.name}.ssp", resolve_fmu=resolver(built))
    return ssp.export_osp(system, folder / "osp", resolve_fmu=resolver(built))


def _assert_same_as_libcosimpy(times: np.ndarray, ours: dict[str, np.ndarray],
                               theirs: dict[str, np.ndarray]) -> None:
    """Every column and every row bit for bit equal (the libcosimpy CSV holds repr()s)."""
    assert set(ours) == set(theirs) - {"time"}, "the same outputs are observed"
    np.testing.assert_array_equal(times, np.rint(theirs["time"] * NS_PER_S).astype(np.int64))
    for column, values in ours.items():
        np.testing.assert_array_equal(values, theirs[column], err_msg=column, strict=True)


def test_the_systems_cover_every_fmu() -> None:
    used = {spec.fmu for name, _ in CASES for spec in _system(name).instances.values()}
    assert used == set(fmubuild.FMU_NAMES)


@pytest.mark.parametrize(("name", "kind"), CASES)
def test_libcosim_from_c_matches_libcosimpy_and_our_master(
        name: str, kind: str, libcosim_host: Path, built_fmus: dict[str, Path],
        tmp_path: Path) -> None:
    system = _system(name)
    config = _export(system, kind, tmp_path, built_fmus)
    completed = _run_host(libcosim_host, kind, config, system, tmp_path / "native.csv",
                          scrubbed_environment())
    assert completed.returncode == 0, completed.stderr[-3000:]
    times, ours = _read_host_csv(tmp_path / "native.csv")
    rows = int((system.stop_time - system.start_time) / system.output_interval)
    assert len(times) == rows and times[0] == _ns(system.start_time + system.output_interval)

    from_python = run_libcosim(config, tmp_path / "libcosimpy", system)
    assert from_python.returncode == 0, from_python.stderr[-3000:]
    _assert_same_as_libcosimpy(times, ours, read_csv(tmp_path / "libcosimpy" / "result.csv"))

    jacobi = run_master(with_coupling(system, "jacobi"), tmp_path / "jacobi", built_fmus)
    assert len(jacobi["time"]) == rows + 1  # ours has the row at the start time too
    with_time = {"time": times / NS_PER_S, **ours}
    image = max_difference(jacobi, with_time, IMAGE_POINT)
    assert max(image.values()) <= IMAGE_TOLERANCE_PX, image
    for column, values in ours.items():
        np.testing.assert_allclose(values, jacobi[column][1:], rtol=1e-9, atol=1e-9,
                                   err_msg=column)
    assert np.ptp(ours["camera.u"]) + np.ptp(ours["camera.v"]) > 1.0, "the image point moves"


def test_an_fmu_error_while_stepping_ends_the_c_program_with_its_message(
        libcosim_host: Path, built_fmus: dict[str, Path], tmp_path: Path) -> None:
    """tlc at its own rates diverges under libcosim's Jacobi scheme: the plant's doStep fails
    (test_interop_libcosim.py). libcosimc returns -1 from simulate_until with the FMU's message;
    the program prints it on one line and exits 1, after the rows before the failure — the same
    rows and the same message as libcosim from Python."""
    system = with_overrides(replace(load("tlc-phi-b-1e8", "0.1"), output_interval=Fraction(1, 1000)))
    config = _export(system, "ssp", tmp_path, built_fmus)
    completed = _run_host(libcosim_host, "ssp", config, system, tmp_path / "native.csv",
                          scrubbed_environment())
    assert completed.returncode == 1, (completed.returncode, completed.stderr[-3000:])
    failure = [line for line in completed.stderr.splitlines()
               if line.startswith("libcosim_host: simulating until")]
    assert len(failure) == 1, completed.stderr[-3000:]
    assert "plant: Model error: doStep at t=" in failure[0], failure
    times, ours = _read_host_csv(tmp_path / "native.csv")
    assert 0 < len(times) < int(system.stop_time / system.output_interval)

    from_python = run_libcosim(config, tmp_path / "libcosimpy", system)
    assert from_python.returncode == 2, from_python.stderr[-3000:]
    message = failure[0].split(": Simulation error: ", 1)[1].rsplit(" (libcosim error code", 1)[0]
    assert message in from_python.stderr, (message, from_python.stderr[-3000:])
    _assert_same_as_libcosimpy(times, ours, read_csv(tmp_path / "libcosimpy" / "result.csv"))
