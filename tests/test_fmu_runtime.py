"""The FMUs' native runtime (``wmr_fmu/fmi_runtime/wmr_fmi_runtime.c``) as a native host meets it.

- The resource-URI parser, called directly through ctypes, for every form FMI 2.0.4 and RFC 8089
  allow (and the Windows forms, parsed though not run here).
- The plain C host (``tests/c_host/fmi2_host.c``) in a scrubbed environment (``HOME`` only), with
  each URI form, a resources folder whose path holds a space, ``%``, ``#`` and a non-ASCII letter,
  a wrong Python first on ``PATH``, and the ``WMR_FMU_PYTHON`` override: the same values bit for
  bit as the plain ``file:///`` run.
- Damaged FMUs (no ``slavemodule.txt``, no slave script, a bundled file missing, wrong GUID,
  wrong ``modelIdentifier``, a Python that cannot be found): the C host gets NULL and one message
  naming the item; ``wmr-fmu run`` prints one line and exits 2; never a signal.
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Callable
from pathlib import Path

import pytest
from fmpy import read_model_description
from interop_support import scrubbed_environment

from wmr_fmu import fmubuild

REPO = Path(__file__).resolve().parents[1]
C_SOURCE = Path(__file__).parent / "c_host" / "fmi2_host.c"
FMU = "ImageTrajectory"  # no inputs: the host needs parameters only
STEPS = 5


# --------------------------------------------------------------------------- URI parser
@pytest.fixture(scope="module")
def runtime_library(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    path = fmubuild.compile_runtime(tmp_path_factory.mktemp("runtime"))
    assert path is not None, "a C compiler is required to build the FMUs' runtime"
    library = ctypes.CDLL(str(path))
    library.wmr_fmi_parse_resource_uri.argtypes = [
        ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_size_t, ctypes.c_char_p,
        ctypes.c_size_t,
    ]
    return library


def parse(library: ctypes.CDLL, uri: str | None, windows: bool = False) -> tuple[bool, str]:
    out = ctypes.create_string_buffer(4096)
    error = ctypes.create_string_buffer(1024)
    ok = library.wmr_fmi_parse_resource_uri(
        None if uri is None else uri.encode(), int(windows), out, len(out), error, len(error))
    return bool(ok), (out.value if ok else error.value).decode()


@pytest.mark.parametrize(("uri", "path"), [
    ("file:///a/b/resources", "/a/b/resources"),
    ("file:/a/b/resources", "/a/b/resources"),
    ("file://localhost/a/b/resources", "/a/b/resources"),
    ("FILE://LocalHost/a/b/resources/", "/a/b/resources"),
    ("file:///a/b/resources/", "/a/b/resources"),
    ("file:///a/b%20c/r%25s%23x/%C3%BC", "/a/b c/r%s#x/\u00fc"),
    ("/a/b c/r%25s/", "/a/b c/r%25s"),  # a plain path is taken as it is, not decoded
    ("relative/resources", "relative/resources"),
    ("file:///", "/"),
])
def test_uri_forms(runtime_library: ctypes.CDLL, uri: str, path: str) -> None:
    assert parse(runtime_library, uri) == (True, path)


@pytest.mark.parametrize(("uri", "path"), [
    ("file:///C:/Users/x%20y/resources/", "C:/Users/x y/resources"),
    ("file:/C:/fmu/resources", "C:/fmu/resources"),
    ("file://localhost/D:/fmu/resources", "D:/fmu/resources"),
    ("file:///C|/fmu/resources", "C:/fmu/resources"),
    ("C:\\fmu\\resources\\", "C:\\fmu\\resources"),
    ("file:///C:/", "C:/"),
])
def test_windows_uri_forms(runtime_library: ctypes.CDLL, uri: str, path: str) -> None:
    assert parse(runtime_library, uri, windows=True) == (True, path)


@pytest.mark.parametrize(("uri", "message"), [
    (None, "is NULL"),
    ("", "is empty"),
    ("file://fileserver/share/resources", "names the host 'fileserver'"),
    ("http://example.org/resources", "unsupported URI scheme"),
    ("file:relative/resources", "not an absolute file URI"),
    ("file://localhost", "has no path"),
    ("file:///a/b%00c", "contains %00"),
])
def test_uri_errors(runtime_library: ctypes.CDLL, uri: str | None, message: str) -> None:
    ok, text = parse(runtime_library, uri)
    assert not ok
    assert message in text


# --------------------------------------------------------------------------- C host
@pytest.fixture(scope="module")
def c_host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    exe = tmp_path_factory.mktemp("c_host") / "fmi2_host"
    subprocess.run(["cc", "-O2", "-Wall", "-Wextra", "-Werror", "-o", str(exe), str(C_SOURCE),
                    "-ldl"], check=True, capture_output=True, text=True)
    return exe


def unzip(fmu: Path, folder: Path) -> Path:
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(folder)
    return folder


def host_command(c_host: Path, folder: Path, resource_location: str,
                 guid: str | None = None, identifier: str = FMU) -> list[str]:
    md = read_model_description(str(folder / "modelDescription.xml"))
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    return [str(c_host), str(folder / "binaries" / "linux64" / f"{identifier}.so"),
            resource_location, guid if guid is not None else md.guid, "0", "0.01", str(STEPS),
            "out=" + ",".join(map(str, outputs))]


def run_host(command: list[str], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    completed = subprocess.run(command, capture_output=True, text=True, timeout=120, env=env,
                               check=False)
    assert completed.returncode >= 0, f"killed by signal {-completed.returncode}"
    return completed


@pytest.fixture(scope="module")
def reference_rows(c_host: Path, built_fmus: dict[str, Path],
                   tmp_path_factory: pytest.TempPathFactory) -> str:
    folder = unzip(built_fmus[FMU], tmp_path_factory.mktemp("plain"))
    completed = run_host(host_command(c_host, folder, (folder / "resources").as_uri()),
                         scrubbed_environment())
    assert completed.returncode == 0, completed.stderr
    assert len(completed.stdout.splitlines()) == STEPS + 1
    return completed.stdout


URI_FORMS: dict[str, Callable[[Path], str]] = {
    "file:/p": lambda p: "file:" + p.as_uri()[len("file://"):],
    "file:///p": lambda p: p.as_uri(),
    "file:///p/": lambda p: p.as_uri() + "/",
    "file://localhost/p": lambda p: "file://localhost" + p.as_uri()[len("file://"):],
    "plain path": str,
    "plain path/": lambda p: str(p) + "/",
}


@pytest.mark.parametrize("form", sorted(URI_FORMS))
@pytest.mark.parametrize("folder_name", ["plain", "with space%25 #\u00fc"])
def test_c_host_every_uri_form(form: str, folder_name: str, c_host: Path,
                               built_fmus: dict[str, Path], reference_rows: str,
                               tmp_path: Path) -> None:
    folder = unzip(built_fmus[FMU], tmp_path / folder_name)
    location = URI_FORMS[form](folder / "resources")
    completed = run_host(host_command(c_host, folder, location), scrubbed_environment())
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout == reference_rows


@pytest.mark.parametrize(("location", "message"), [
    ("file://fileserver/x/resources", "names the host 'fileserver'"),
    ("", "fmuResourceLocation is empty"),
    ("file:///nonexistent/resources", "wmr_fmu_runtime.txt is missing"),
])
def test_c_host_bad_location(location: str, message: str, c_host: Path,
                             built_fmus: dict[str, Path], tmp_path: Path) -> None:
    folder = unzip(built_fmus[FMU], tmp_path / "fmu")
    completed = run_host(host_command(c_host, folder, location), scrubbed_environment())
    assert completed.returncode == 2
    assert message in completed.stderr
    assert "fmi2Instantiate returned NULL" in completed.stderr


def _wrong_pythons(folder: Path) -> Path:
    """A folder with a ``python3.11``/``python3`` that is not a usable Python at all."""
    folder.mkdir()
    for name in ("python3", f"python{sys.version_info.major}.{sys.version_info.minor}"):
        script = folder / name
        script.write_text("#!/bin/sh\necho 'not python'; exit 3\n")
        script.chmod(0o755)
    return folder


def test_c_host_wrong_python_first_on_path(c_host: Path, built_fmus: dict[str, Path],
                                           reference_rows: str, tmp_path: Path) -> None:
    folder = unzip(built_fmus[FMU], tmp_path / "fmu")
    wrong = _wrong_pythons(tmp_path / "wrong")
    path = os.pathsep.join([str(wrong), "/usr/local/bin", "/usr/bin", "/bin"])
    completed = run_host(host_command(c_host, folder, (folder / "resources").as_uri()),
                         scrubbed_environment(PATH=path, PYTHONHOME="/nonexistent",
                                              PYTHONPATH="/nonexistent"))
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout == reference_rows


def _libpython() -> str:
    manifest = zipfile.Path(fmubuild.ensure_built(FMU), fmubuild.RUNTIME_MANIFEST).read_text()
    return re.search(r"^python_libpython=(.*)$", manifest, re.MULTILINE).group(1)


@pytest.mark.parametrize("override", ["executable", "venv executable", "libpython"])
def test_c_host_override(override: str, c_host: Path, built_fmus: dict[str, Path],
                         reference_rows: str, tmp_path: Path) -> None:
    folder = unzip(built_fmus[FMU], tmp_path / "fmu")
    value = {"executable": getattr(sys, "_base_executable", sys.executable),
             "venv executable": sys.executable, "libpython": _libpython()}[override]
    completed = run_host(host_command(c_host, folder, (folder / "resources").as_uri()),
                         scrubbed_environment(WMR_FMU_PYTHON=value))
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout == reference_rows


def test_c_host_override_that_fails(c_host: Path, built_fmus: dict[str, Path],
                                    tmp_path: Path) -> None:
    folder = unzip(built_fmus[FMU], tmp_path / "fmu")
    wrong = _wrong_pythons(tmp_path / "wrong")
    for value, reason in [("/nonexistent/libpython3.11.so", "no shared libpython"),
                          (str(wrong / "python3"), "did not report its configuration")]:
        completed = run_host(host_command(c_host, folder, (folder / "resources").as_uri()),
                             scrubbed_environment(WMR_FMU_PYTHON=value))
        assert completed.returncode == 2
        lines = [line for line in completed.stderr.splitlines() if "logStatusError" in line]
        assert len(lines) == 1, completed.stderr
        assert f"WMR_FMU_PYTHON={value}" in lines[0] and reason in lines[0]
        assert "Set WMR_FMU_PYTHON to a Python" in lines[0]


# --------------------------------------------------------------------------- damaged FMUs
def _repack(source: Path, target: Path, *, drop: Callable[[str], bool] = lambda n: False,
            rename: Callable[[str], str] = lambda n: n,
            edit: Callable[[str, bytes], bytes] = lambda n, d: d) -> Path:
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            if not drop(info.filename):
                dst.writestr(rename(info.filename), edit(info.filename, src.read(info.filename)))
    return target


def _module(fmu: Path) -> str:
    return zipfile.Path(fmu, "resources/slavemodule.txt").read_text().strip()


def _damage(kind: str, source: Path, target: Path) -> Path:
    module = _module(source)
    if kind == "no slavemodule.txt":
        return _repack(source, target, drop=lambda n: n == "resources/slavemodule.txt")
    if kind == "no slave script":
        return _repack(source, target, drop=lambda n: n == f"resources/{module}.py")
    if kind == "bundled package missing":
        return _repack(source, target, drop=lambda n: "/pythonfmu/" in n)
    if kind == "wrong GUID":
        return _repack(source, target, edit=lambda n, d: re.sub(
            rb'guid="[^"]*"', b'guid="{00000000-0000-0000-0000-000000000000}"', d)
            if n == "modelDescription.xml" else d)
    if kind == "wrong modelIdentifier":
        return _repack(source, target,
                       rename=lambda n: n.replace(f"linux64/{FMU}.so", "linux64/Other.so"),
                       edit=lambda n, d: d.replace(f'modelIdentifier="{FMU}"'.encode(),
                                                   b'modelIdentifier="Other"')
                       if n == "modelDescription.xml" else d)
    if kind == "no Python found":
        return _repack(source, target, edit=lambda n, d: re.sub(
            rb"python_version=[0-9.]+", b"python_version=3.99", d)
            if n == fmubuild.RUNTIME_MANIFEST else d)
    raise AssertionError(kind)


#: damage -> (what the C host's message says, what ``wmr-fmu run`` says)
DAMAGES = {
    "no slavemodule.txt": ("resources/slavemodule.txt is missing",) * 2,
    "no slave script": ("the slave script resources/",) * 2,
    "bundled package missing": ("/pythonfmu/__init__.py is missing",) * 2,
    "wrong GUID": ("wrong GUID",) * 2,
    "wrong modelIdentifier": ("wrong modelIdentifier",) * 2,
    # the C host finds no Python 3.99; the master's own Python is older than the FMU needs
    "no Python found": ("no usable Python 3.99 found; tried: the build's Python",
                        "this FMU needs 3.99 or newer"),
}


@pytest.mark.parametrize("kind", sorted(DAMAGES))
def test_damaged_fmu_in_c_host(kind: str, c_host: Path, built_fmus: dict[str, Path],
                               tmp_path: Path) -> None:
    fmu = _damage(kind, built_fmus[FMU], tmp_path / f"{FMU}.fmu")
    folder = unzip(fmu, tmp_path / "fmu")
    identifier = "Other" if kind == "wrong modelIdentifier" else FMU
    completed = run_host(host_command(c_host, folder, (folder / "resources").as_uri(),
                                      identifier=identifier), scrubbed_environment())
    assert completed.returncode == 2, completed.stderr
    messages = [line for line in completed.stderr.splitlines() if "logStatusError" in line]
    assert len(messages) == 1, completed.stderr
    assert DAMAGES[kind][0] in messages[0]
    if kind == "no Python found":  # every place searched is named
        assert "no python3.99 in /usr/local/bin:/usr/bin:/bin;" in messages[0]
        assert "no libpython3.99.so.1.0 in /usr/lib/" in messages[0]
    assert "fmi2Instantiate returned NULL" in completed.stderr


@pytest.mark.parametrize("kind", sorted(DAMAGES))
def test_damaged_fmu_in_wmr_fmu_run(kind: str, built_fmus: dict[str, Path],
                                    tmp_path: Path) -> None:
    fmu = _damage(kind, built_fmus[FMU], tmp_path / f"{FMU}.fmu")
    text = (REPO / "scenarios" / "upcc.toml").read_text()
    scenario = tmp_path / "damaged.toml"
    scenario.write_text(text.replace(f'fmu = "{FMU}"', f'fmu = "{fmu}"'))
    assert scenario.read_text() != text
    completed = subprocess.run(
        [str(Path(sys.executable).parent / "wmr-fmu"), "run", str(scenario), "--out",
         str(tmp_path / "out"), "--no-plots"],
        capture_output=True, text=True, timeout=300, check=False)
    assert completed.returncode == 2, completed.stderr
    errors = [line for line in completed.stderr.splitlines() if line.startswith("wmr-fmu run:")]
    assert len(errors) == 1, completed.stderr
    assert errors[0].startswith("wmr-fmu run: error:")
    assert DAMAGES[kind][1] in errors[0]
    assert "Traceback" not in completed.stderr


def test_runtime_links_no_libstdcxx_nor_libpython(built_fmus: dict[str, Path],
                                                  tmp_path: Path) -> None:
    """Portability: the FMU binary needs libc and libdl only (docs/interop.md, 'A non-Python host')."""
    readelf = shutil.which("readelf")
    assert readelf is not None, "binutils (readelf) is required"
    folder = unzip(built_fmus[FMU], tmp_path / "fmu")
    binary = folder / "binaries" / "linux64" / f"{FMU}.so"
    dynamic = subprocess.run([readelf, "-d", "-V", str(binary)], capture_output=True, text=True,
                             check=True).stdout
    needed = set(re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", dynamic))
    assert needed <= {"libc.so.6", "libdl.so.2"}, needed
    versions = [tuple(int(x) for x in v.split(".")) for v in re.findall(r"GLIBC_([0-9.]+)", dynamic)]
    assert max(versions) <= (2, 17), max(versions)
    assert "GLIBCXX" not in dynamic
    assert sorted(p.name for p in (folder / "binaries" / "linux64").iterdir()) == [f"{FMU}.so"]
