"""Archives and files: ``.fmu`` and ``.ssp`` members with absolute or ``..`` paths, NUL characters
or symbolic links are refused before anything is extracted; result files are written atomically,
so a run killed half-way never leaves a half-written file under the final name."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from wmr_fmu.errors import WmrFmuError
from wmr_fmu.master.fmu import LoadedFmu

from .support import REPO, child_env, count, run_cli, scenario_on

SYMLINK = (0o120777 << 16)

EVIL_MEMBERS = [
    ("../escaped.txt", 0, "'..' in its path"),
    ("resources/../../escaped.txt", 0, "'..' in its path"),
    ("/tmp/wmr_fmu_absolute_escape.txt", 0, "absolute path"),
    ("C:/escaped.txt", 0, "absolute path"),
    ("resources/link", SYMLINK, "symbolic link"),
    ("binaries/linux64/WmrPlant.so", SYMLINK, "symbolic link"),
]


def _with_member(src: Path, dst: Path, name: str, attr: int, payload: bytes = b"/etc/passwd",
                 replace: bool = False) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            if replace and info.filename == name:
                continue
            zout.writestr(info, zin.read(info.filename))
        info = zipfile.ZipInfo(name)
        info.external_attr = attr
        zout.writestr(info, payload)
    return dst


@pytest.mark.parametrize(("member", "attr", "reason"), EVIL_MEMBERS,
                         ids=[m[0] for m in EVIL_MEMBERS])
def test_fmu_with_unsafe_member_is_refused_before_extraction(
        built_fmus: dict[str, Path], tmp_path: Path, member: str, attr: int, reason: str) -> None:
    evil = _with_member(built_fmus["WmrPlant"], tmp_path / "WmrPlant.fmu", member, attr,
                        replace=member.startswith("binaries/"))
    with pytest.raises(WmrFmuError) as info:
        LoadedFmu(evil, "test")
    message = str(info.value)
    assert reason in message and repr(member) in message and "nothing was extracted" in message
    # and through the command line: one line, exit 2, nothing written outside
    fmus = {**built_fmus, "WmrPlant": evil}
    scenario = scenario_on("upcc", fmus, tmp_path / "sc")
    run = run_cli("run", str(scenario), "--out", str(tmp_path / "out"), "--stop-time", "0.02",
                  "--no-plots", "--no-progress", cwd=tmp_path)
    assert run.returncode == 2 and len(run.error_lines()) == 1, run.stderr
    assert "unsafe archive member" in run.error_lines()[0]
    assert not (tmp_path / "escaped.txt").exists()
    assert not Path("/tmp/wmr_fmu_absolute_escape.txt").exists()
    assert not (tmp_path / "out" / "result.csv").exists()  # nothing ran
    count("unsafe archive members refused (.fmu)", len(EVIL_MEMBERS))


@pytest.mark.parametrize(("member", "attr", "reason"), EVIL_MEMBERS[:5],
                         ids=[m[0] for m in EVIL_MEMBERS[:5]])
def test_ssp_with_unsafe_member_is_refused_before_extraction(
        tmp_path: Path, member: str, attr: int, reason: str) -> None:
    from wmr_fmu.ssp import load_ssp

    ssp = tmp_path / "upcc.ssp"
    run = run_cli("export-ssp", str(REPO / "scenarios" / "upcc.toml"), "-o", str(ssp))
    assert run.returncode == 0, run.stderr
    evil = _with_member(ssp, tmp_path / "evil.ssp", member, attr)
    extract = tmp_path / "extract"
    with pytest.raises(WmrFmuError) as info:
        load_ssp(evil, extract_dir=extract)
    assert "unsafe archive member" in str(info.value) and "nothing was extracted" in str(info.value)
    assert not extract.exists() or not any(extract.iterdir())
    count("unsafe archive members refused (.ssp)", len(EVIL_MEMBERS[:5]))


def test_killed_run_never_leaves_a_half_written_result(fault_fmus: dict[str, Path],
                                                       tmp_path: Path) -> None:
    """A complete run, then a second run into the same folder killed (SIGKILL) while it hangs in
    an FMU after writing a full chunk of rows: the first run's files are still there, intact;
    the half-written rows exist only under the temporary name."""
    scenario = scenario_on("upcc", fault_fmus, tmp_path / "sc")
    out = tmp_path / "out"
    first = run_cli("run", str(scenario), "--out", str(out), "--stop-time", "1", "--no-plots",
                    "--no-progress")
    assert first.returncode == 0, first.stderr
    before = {name: (out / name).read_bytes() for name in ("result.csv", "meta.json")}
    # 0.1 ms output interval: the first 8192-row chunk reaches the temporary file at t = 0.82 s
    text = scenario.read_text(encoding="utf-8").replace("output_interval = 0.01",
                                                        "output_interval = 0.0001")
    assert "output_interval = 0.0001" in text
    scenario.write_text(text, encoding="utf-8")
    proc = subprocess.Popen(
        [sys.executable, "-m", "wmr_fmu.cli", "run", str(scenario), "--out", str(out),
         "--stop-time", "2", "--no-plots", "--no-progress",
         "--set", 'plant.fault_kind="hang"', "--set", "plant.fault_time=1.5"],
        env=child_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=tmp_path)
    tmp_csv = out / f".result.csv.{proc.pid}.tmp"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        if tmp_csv.is_file() and tmp_csv.stat().st_size > 100_000:
            break
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        time.sleep(0.05)
    else:
        proc.kill()
        pytest.fail("the run never wrote its first chunk")
    time.sleep(0.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    after = {name: (out / name).read_bytes() for name in ("result.csv", "meta.json")}
    assert after == before  # the final names hold the complete first run, untouched
    partial = tmp_csv.read_text(encoding="utf-8")
    assert partial.count("\n") >= 8192  # the killed run's rows were only ever in the temp file
    count("atomic result files", "a SIGKILLed run left the previous result.csv and meta.json "
          f"intact ({len(partial.splitlines())} rows only under the temporary name)")
