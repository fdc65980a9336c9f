"""Output and values: where results cannot be written (``--out`` a file, a read-only folder,
``result.csv`` a folder, a full disk), a failed run beside an older result, two runs into one
folder, a closed stdout, FMU messages with newlines, times beyond a double and TOML nested
thousands of levels deep — each through the real command line, each one line and exit 2 (a closed
stdout: exit 141, silent).

The full disk is a real 200 kB tmpfs (``mount -t tmpfs``, which needs root); where mounting is not
allowed the child gets ``RLIMIT_FSIZE`` = 1 MB instead (Python ignores ``SIGXFSZ``, so a write
beyond it fails with ``EFBIG``; 1 MB because the FMUs' own binaries are extracted too). A read-only
folder is a read-only tmpfs as root (root ignores permission bits) and ``chmod 555`` otherwise.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import shutil
import subprocess
import sys
import time
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from .support import REPO, CliRun, child_env, count, run_cli, scenario_on

UPCC = REPO / "scenarios" / "upcc.toml"
FULL_DISK = 200 * 1024
FSIZE_FALLBACK = 1024 * 1024


def _mount(*args: str) -> bool:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    proc = subprocess.run(["mount", *args], capture_output=True, check=False)
    return proc.returncode == 0


def _umount(path: Path) -> None:
    subprocess.run(["umount", "-l", str(path)], capture_output=True, check=False)


@contextlib.contextmanager
def small_disk(path: Path) -> Iterator[Callable[[], None] | None]:
    """``path`` on a 200 kB tmpfs (yields None), or, where mounting is not allowed, a
    pre-exec function limiting the child's file size (the documented fallback)."""
    path.mkdir(parents=True, exist_ok=True)
    if _mount("-t", "tmpfs", "-o", f"size={FULL_DISK}", "tmpfs", str(path)):
        count("full disk", f"a real tmpfs of {FULL_DISK // 1024} kB")
        try:
            yield None
        finally:
            _umount(path)
        return

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (FSIZE_FALLBACK, FSIZE_FALLBACK))

    count("full disk", f"fallback: RLIMIT_FSIZE = {FSIZE_FALLBACK // 1024} kB (tmpfs not mountable)")
    yield limit


@contextlib.contextmanager
def read_only_dir(path: Path) -> Iterator[None]:
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        path.chmod(0o555)
        try:
            yield
        finally:
            path.chmod(0o755)
        return
    if not _mount("-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(path)):
        pytest.skip("running as root and cannot mount a read-only tmpfs")
    try:
        yield
    finally:
        _umount(path)


def run_with(preexec: Callable[[], None] | None, *args: str, timeout: float = 120.0) -> CliRun:
    if preexec is None:
        return run_cli(*args, timeout=timeout)
    proc = subprocess.run([sys.executable, "-m", "wmr_fmu.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env=child_env(), preexec_fn=preexec,
                          check=False)
    return CliRun(proc.returncode, proc.stdout, proc.stderr)


def assert_one_line(run: CliRun, command: str = "run", *, exit_code: int = 2) -> str:
    """Exit ``exit_code``, no traceback, exactly one error line (returned)."""
    assert run.returncode == exit_code, run.stderr
    assert "Traceback" not in run.stderr, run.stderr
    lines = run.error_lines(command)
    assert len(lines) == 1, run.stderr
    return lines[0]


def temp_files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*") if p.name.endswith(".tmp")
                  or ".tmp." in p.name or p.name.startswith(".wmr-fmu-probe"))


def _run_upcc(out: Path, *extra: str, stop: str = "0.1") -> CliRun:
    return run_cli("run", str(UPCC), "--out", str(out), "--stop-time", stop, "--no-plots",
                   "--no-progress", *extra)


# ------------------------------------------------------------------------------------------
# where results cannot be written


def test_out_that_is_a_file_is_one_line(tmp_path: Path) -> None:
    out = tmp_path / "taken"
    out.write_text("not a folder\n", encoding="utf-8")
    line = assert_one_line(_run_upcc(out))
    assert str(out) in line and "not a folder" in line
    assert out.read_text(encoding="utf-8") == "not a folder\n"


def test_result_csv_that_is_a_folder_is_one_line(tmp_path: Path) -> None:
    out = tmp_path / "out"
    (out / "result.csv").mkdir(parents=True)
    line = assert_one_line(_run_upcc(out))
    assert str(out / "result.csv") in line and "folder" in line
    assert temp_files(out) == [] and not (out / "meta.json").exists()


def test_read_only_out_folder_is_one_line(tmp_path: Path) -> None:
    out = tmp_path / "ro"
    with read_only_dir(out):
        line = assert_one_line(_run_upcc(out))
        assert str(out) in line and "not writable" in line
        assert list(out.iterdir()) == []
    count("read-only --out", line.split("error: ", 1)[1][:120])


@pytest.mark.parametrize(("interval", "stop"), [("0.01", "20"), ("0.001", "9")],
                         ids=["last-write", "mid-run-chunk"])
def test_full_disk_removes_temp_files_and_keeps_meta(tmp_path: Path, interval: str,
                                                     stop: str) -> None:
    """20 s of upcc (1.2 MB, written at the end) and 9 s at 1 ms output (the first 8192-row chunk,
    5 MB, is written at t = 8.19 s, during the run) onto a 200 kB disk: one line naming
    result.csv, no temporary file left, meta.json written with status error and no rows."""
    text = UPCC.read_text(encoding="utf-8").replace("output_interval = 0.01",
                                                    f"output_interval = {interval}")
    scenario = tmp_path / "upcc.toml"
    scenario.write_text(text, encoding="utf-8")
    out = tmp_path / "disk"
    with small_disk(out) as preexec:
        run = run_with(preexec, "run", str(scenario), "--out", str(out), "--stop-time", stop,
                       "--no-plots", "--no-progress")
        line = assert_one_line(run)
        assert str(out / "result.csv") in line and "cannot write" in line
        assert temp_files(out) == [], temp_files(out)
        assert not (out / "result.csv").exists()
        meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
        free = shutil.disk_usage(out).free if preexec is None else None
    assert meta["status"] == "error" and meta["rows"] == 0 and meta["result_csv"] is None
    assert "result.csv" in meta["failure"]["error"]
    count(f"full disk ({interval} s output)", f"exit 2, no temp file left, meta.json written, "
          f"phase {meta['failure']['phase']}" + (f", {free // 1024} kB free after" if free else ""))


def test_full_disk_without_room_for_meta_json(tmp_path: Path) -> None:
    """A disk full before the run starts: neither result.csv nor meta.json fits; the line says
    so for both and no temporary file is left."""
    disk = tmp_path / "disk"
    with small_disk(disk) as fallback:
        if fallback is not None:
            pytest.skip("needs a real small file system (RLIMIT_FSIZE would stop the FMUs' "
                        "extraction first)")
        with open(disk / "filler", "wb") as f, contextlib.suppress(OSError):
            f.write(b"\0" * (FULL_DISK * 2))
        out = disk / "out"
        out.mkdir()
        line = assert_one_line(_run_upcc(out, stop="1"))
        assert str(out / "result.csv") in line and str(out / "meta.json") in line
        assert list(out.iterdir()) == []


def _tiny_sweep(tmp_path: Path) -> Path:
    sweep = tmp_path / "tiny-sweep.toml"
    sweep.write_text(f'name = "tiny"\nbase = "{UPCC.as_posix()}"\nstop_time = 0.1\nseed = 1\n'
                     '[grid]\n"camera.tilt_deg" = [18.0]\n', encoding="utf-8")
    return sweep


def test_sweep_store_read_only_file_and_full_disk(tmp_path: Path) -> None:
    """The sweep's store: --out a file, a read-only folder, a disk with no space left (each
    fails before any run: one line, exit 2, no temporary file)."""
    sweep = _tiny_sweep(tmp_path)
    taken = tmp_path / "taken"
    taken.write_text("x", encoding="utf-8")
    line = assert_one_line(run_cli("sweep", str(sweep), "--out", str(taken), "--no-progress"),
                           "sweep")
    assert str(taken) in line
    ro = tmp_path / "ro"
    with read_only_dir(ro):
        line = assert_one_line(run_cli("sweep", str(sweep), "--out", str(ro), "--no-progress"),
                               "sweep")
        assert str(ro) in line
    disk = tmp_path / "disk"
    with small_disk(disk) as fallback:
        out = disk / "sweep"
        preexec = None
        if fallback is None:  # fill the tmpfs: not even sweep.json can be written
            with open(disk / "filler", "wb") as f, contextlib.suppress(OSError):
                f.write(b"\0" * (FULL_DISK * 2))
            out.mkdir()
        else:  # the fallback: no file may grow at all

            def preexec() -> None:
                resource.setrlimit(resource.RLIMIT_FSIZE, (0, 0))

        run = run_with(preexec, "sweep", str(sweep), "--out", str(out), "--no-progress")
        line = assert_one_line(run, "sweep")
        assert "sweep.json" in line and "cannot write" in line
        assert temp_files(disk) == [], temp_files(disk)


# ------------------------------------------------------------------------------------------
# one folder, one run


def _without_binary(fmu: Path, dst: Path) -> Path:
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            if not info.filename.startswith("binaries/"):
                zout.writestr(info, zin.read(info.filename))
    return dst


def test_failed_run_beside_an_older_result_cannot_be_plotted(built_fmus: dict[str, Path],
                                                             tmp_path: Path) -> None:
    """A good run, then a run into the same folder that fails at instantiation (an FMU without
    its binary): meta.json says error and 0 rows, the older result.csv is still there — and
    ``wmr-fmu plot`` refuses the pair instead of drawing the old data."""
    out = tmp_path / "out"
    first = _run_upcc(out, stop="2")
    assert first.returncode == 0, first.stderr
    broken = {**built_fmus, "CameraSensor": _without_binary(built_fmus["CameraSensor"],
                                                            tmp_path / "CameraSensor.fmu")}
    scenario = scenario_on("upcc", broken, tmp_path / "sc")
    second = run_cli("run", str(scenario), "--out", str(out), "--stop-time", "2", "--no-plots",
                     "--no-progress")
    assert_one_line(second)
    meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
    assert meta["status"] == "error" and meta["rows"] == 0
    assert (out / "result.csv").read_text(encoding="utf-8").count("\n") == 202  # the old one
    line = assert_one_line(run_cli("plot", str(out), "--out", str(tmp_path / "png")), "plot")
    assert str(out / "result.csv") in line and "meta.json" in line
    assert not (tmp_path / "png").exists() or not any((tmp_path / "png").iterdir())
    count("stale result.csv beside a failed run", "plot refused (exit 2)")


def test_result_csv_of_another_run_is_refused_by_plot(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    for out, stop in ((a, "0.1"), (b, "0.2")):
        run = _run_upcc(out, stop=stop)
        assert run.returncode == 0, run.stderr
    plot = run_cli("plot", str(a))
    assert plot.returncode == 0, plot.stderr  # a consistent pair plots
    shutil.copy(a / "result.csv", b / "result.csv")
    line = assert_one_line(run_cli("plot", str(b)), "plot")
    assert "does not belong" in line


def test_second_run_into_the_same_folder_is_refused(fault_fmus: dict[str, Path],
                                                    tmp_path: Path) -> None:
    """Run A hangs inside an FMU (so it is certainly still running); run B into the same --out
    gets one line and exit 2 and touches nothing; once A is killed the folder is free again."""
    scenario = scenario_on("upcc", fault_fmus, tmp_path / "sc")
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "wmr_fmu.cli", "run", str(scenario), "--out", str(out),
         "--stop-time", "2", "--no-plots", "--no-progress",
         "--set", 'plant.fault_kind="hang"', "--set", "plant.fault_time=0.5"],
        env=child_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        tmp_csv = out / f".result.csv.{proc.pid}.tmp"
        deadline = time.monotonic() + 90
        while not tmp_csv.exists():  # created after the folder was locked
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            assert time.monotonic() < deadline, "run A never started stepping"
            time.sleep(0.05)
        second = run_cli("run", str(scenario), "--out", str(out), "--stop-time", "0.1",
                         "--no-plots", "--no-progress")
        line = assert_one_line(second)
        assert str(out) in line and "another wmr-fmu" in line
        assert not (out / "result.csv").exists() and not (out / "meta.json").exists()
    finally:
        proc.kill()
        proc.wait()
        if proc.stderr is not None:
            proc.stderr.close()
    third = run_cli("run", str(scenario), "--out", str(out), "--stop-time", "0.1", "--no-plots",
                    "--no-progress")
    assert third.returncode == 0, third.stderr  # the lock died with its process
    count("concurrent runs into one --out", "the second refused (exit 2); free after a kill -9")


# ------------------------------------------------------------------------------------------
# stdout closed, FMU messages with newlines


@pytest.mark.parametrize("args", [("info", "WmrPlant"),
                                  ("run", "upcc", "--stop-time", "0.05", "--no-plots",
                                   "--no-progress")],
                         ids=["info", "run"])
def test_closed_stdout_exits_141_silently(tmp_path: Path, args: tuple[str, ...]) -> None:
    """``wmr-fmu … | head -1`` with head gone: the read end of the pipe is closed before the
    child starts, so every write fails (deterministic)."""
    if args[0] == "run":
        args = (*args, "--out", str(tmp_path / "out"))
    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run([sys.executable, "-m", "wmr_fmu.cli", *args], stdout=write,
                              stderr=subprocess.PIPE, text=True, env=child_env(), timeout=120,
                              check=False)
    finally:
        os.close(write)
    assert proc.returncode == 141, proc.stderr
    assert proc.stderr.strip() == "", proc.stderr
    if args[0] == "run":
        meta = json.loads((tmp_path / "out" / "meta.json").read_text(encoding="utf-8"))
        assert meta["status"] == "ok"  # the run itself completed
    count("closed stdout", "exit 141, nothing on stderr (info, run)")


NEWLINE_FMU = '''\
from pythonfmu import Fmi2Causality, Fmi2Slave, Real
from pythonfmu.enums import Fmi2Status


class WmrNewlineMessage(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = 0.0
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        if current_time >= 0.05:
            self.log("first line\\nwmr-fmu run: error: second line\\r\\x1b[2K", status=Fmi2Status.error)
            return False
        return True
'''


def test_fmu_message_with_newlines_stays_one_line(tmp_path: Path) -> None:
    (tmp_path / "wmr_newline_message.py").write_text(NEWLINE_FMU, encoding="utf-8")
    scenario = tmp_path / "nl.toml"
    scenario.write_text('stop_time = 0.2\noutput_interval = 0.01\n[instances.src]\n'
                        'fmu = "wmr_newline_message.py"\nstep = 0.01\n', encoding="utf-8")
    run = run_cli("run", str(scenario), "--out", str(tmp_path / "out"), "--no-plots",
                  "--no-progress")
    line = assert_one_line(run)
    assert "first line\\nwmr-fmu run: error: second line\\r\\x1b[2K" in line
    assert "\x1b" not in run.stderr and "\r" not in run.stderr
    meta = json.loads((tmp_path / "out" / "meta.json").read_text(encoding="utf-8"))
    assert meta["failure"]["message"].startswith("first line\nwmr-fmu run: error:")  # raw


# ------------------------------------------------------------------------------------------
# values


@pytest.mark.parametrize(("edit", "item", "what"), [
    (("--stop-time", "1e400"), "--stop-time", "out of range"),
    ('stop_time = "1e400"', "stop_time", "out of range"),
    ('start_time = "-1e400"', "start_time", "out of range"),
    ("stop_time = 1" + "0" * 400, "stop_time", "out of range"),
    ('output_interval = "1e400"', "output_interval", "out of range"),
    ("stop_time = 1" + "0" * 5000, "invalid TOML", "more than 4300 digits"),
], ids=["cli-stop", "stop-string", "start-string", "stop-integer", "interval", "5000-digits"])
def test_times_beyond_a_double_are_one_line(tmp_path: Path, edit: str | tuple[str, str],
                                            item: str, what: str) -> None:
    extra: tuple[str, ...] = ()
    if isinstance(edit, tuple):
        path, extra = UPCC, edit
    else:
        key = edit.split(" = ")[0]
        lines = [edit if line.startswith(f"{key} = ") else line
                 for line in UPCC.read_text(encoding="utf-8").splitlines()]
        path = tmp_path / "big.toml"
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    run = run_cli("run", str(path), "--out", str(tmp_path / "out"), "--no-plots",
                  "--no-progress", *extra)
    line = assert_one_line(run)
    assert item in line and what in line
    count("times beyond a double", "one line naming the item (6 cases)")


DEPTH = 3000


@pytest.mark.parametrize("kind", ["array", "inline-table"])
def test_deeply_nested_toml_is_one_line(tmp_path: Path, kind: str) -> None:
    value = ("[" * DEPTH + "]" * DEPTH) if kind == "array" else ("{a=" * DEPTH + "1" + "}" * DEPTH)
    scenario = tmp_path / "deep.toml"
    scenario.write_text(f"deep = {value}\n" + UPCC.read_text(encoding="utf-8"), encoding="utf-8")
    run = run_cli("run", str(scenario), "--out", str(tmp_path / "out"), "--no-plots",
                  "--no-progress")
    line = assert_one_line(run)
    assert str(scenario) in line and "nested too deeply" in line
    assert len(run.stderr.splitlines()) == 1, run.stderr[:2000]
    sweep = tmp_path / "deep-sweep.toml"
    sweep.write_text(f"deep = {value}\n" + _tiny_sweep(tmp_path).read_text(encoding="utf-8"),
                     encoding="utf-8")
    run = run_cli("sweep", str(sweep), "--out", str(tmp_path / "sw"), "--no-progress")
    line = assert_one_line(run, "sweep")
    assert str(sweep) in line and "nested too deeply" in line
    run = run_cli("run", str(UPCC), "--out", str(tmp_path / "out"), "--no-plots",
                  "--set", f"plant.x0={value}")
    line = assert_one_line(run)
    assert "--set" in line and "nested too deeply" in line
    count("TOML nested 3,000 levels deep", "one line naming the file (scenario, sweep, --set)")

