"""Hostile archives through the real command line: zip bombs, huge members, headers that lie,
corrupt compressed data, a modelIdentifier that points outside the extraction folder, and the
extraction folders left in the temporary directory after failed or killed runs.

Bombs are written with :mod:`.zipcraft` (a compressed piece repeated: a 2 GiB member costs 2 MB
of disk and milliseconds); each test runs ``wmr-fmu`` in a subprocess with a private ``TMPDIR``
and measures the child's peak resident memory (``wait4``).
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
import zlib
from pathlib import Path

import pytest

from .support import REPO, child_env, count, run_batch, run_cli, run_cli_measured, scenario_on
from .zipcraft import RawMember, member, raw_members, repeated, write_zip, zero_bomb

RUN = ("--stop-time", "0.02", "--no-plots", "--no-progress")
#: Peak resident memory a refused archive may cost the process (a run of upcc: ≈ 95 MB).
BOUNDED_KB = 250_000


def _swap(members: list[RawMember], name: str, new: RawMember) -> list[RawMember]:
    assert any(m.name == name for m in members), name
    return [new if m.name == name else m for m in members]


def _tmpdir(tmp_path: Path) -> tuple[Path, dict[str, str]]:
    private = tmp_path / "tmpdir"
    private.mkdir(exist_ok=True)
    return private, {"TMPDIR": str(private)}


def _leftovers(private: Path) -> list[str]:
    return sorted(p.name for p in private.iterdir() if p.name.startswith("wmr_fmu_"))


def _one_line(run, command: str = "run") -> str:
    lines = run.error_lines(command)
    assert run.returncode == 2 and len(lines) == 1, (run.returncode, run.stderr[-3000:])
    assert "Traceback" not in run.stderr, run.stderr[-3000:]
    return lines[0]


@pytest.fixture(scope="module")
def upcc_ssp(tmp_path_factory: pytest.TempPathFactory) -> Path:
    ssp = tmp_path_factory.mktemp("ssp") / "upcc.ssp"
    run = run_cli("export-ssp", str(REPO / "scenarios" / "upcc.toml"), "-o", str(ssp))
    assert run.returncode == 0, run.stderr
    return ssp


# ------------------------------------------------------------------------------------ bombs


@pytest.mark.parametrize("target", ["SystemStructure.ssd", "resources/plant.ssv"])
def test_ssp_xml_member_bomb_is_refused_in_bounded_memory(upcc_ssp: Path, tmp_path: Path,
                                                          target: str) -> None:
    """A 3 MB .ssp whose .ssd / .ssv inflates to 2 GiB (before: 4.3 GB peak memory)."""
    bomb = write_zip(tmp_path / "bomb.ssp", _swap(raw_members(upcc_ssp), target,
                                                  zero_bomb(target, 2048)))
    assert bomb.stat().st_size < 4_000_000
    private, env = _tmpdir(tmp_path)
    run, peak_kb = run_cli_measured("run", str(bomb), "--out", str(tmp_path / "out"), *RUN,
                                    env=env)
    line = _one_line(run)
    assert str(bomb) in line and repr(target) in line and "WMR_FMU_MAX_ARCHIVE" in line, line
    assert peak_kb < BOUNDED_KB, peak_kb
    assert _leftovers(private) == []
    count(f"archive bomb: 3 MB .ssp, {target} inflating to 2 GiB",
          f"refused, peak RSS {peak_kb / 1024:.0f} MB (before the fix: 4.3 GB)")


def test_ssp_member_whose_header_lies_is_stopped_while_streaming(upcc_ssp: Path,
                                                                 tmp_path: Path) -> None:
    """The .ssd declares 20 kB but inflates to 512 MiB: stopped at the declared size."""
    lying = zero_bomb("SystemStructure.ssd", 512).with_(file_size=20_282)
    bomb = write_zip(tmp_path / "lying.ssp", _swap(raw_members(upcc_ssp), "SystemStructure.ssd",
                                                   lying))
    run, peak_kb = run_cli_measured("run", str(bomb), "--out", str(tmp_path / "out"), *RUN)
    line = _one_line(run)
    assert "'SystemStructure.ssd'" in line and "more than the 20,282 bytes it declares" in line
    assert peak_kb < BOUNDED_KB, peak_kb


def test_fmu_member_bomb_is_refused_before_anything_is_extracted(built_fmus: dict[str, Path],
                                                                 tmp_path: Path) -> None:
    """A 2 MB FMU with a member inflating to 2 GiB (before: 2.1 GB written to the temp folder
    and the run accepted); with a raised size limit the ratio limit still refuses it."""
    fmu = write_zip(tmp_path / "WmrPlant.fmu",
                    [*raw_members(built_fmus["WmrPlant"]), zero_bomb("resources/bomb.bin", 2048)])
    scenario = scenario_on("upcc", {**built_fmus, "WmrPlant": fmu}, tmp_path / "sc")
    private, env = _tmpdir(tmp_path)
    for extra, expect in (({}, "WMR_FMU_MAX_ARCHIVE"),
                          ({"WMR_FMU_MAX_ARCHIVE": "4G"}, "WMR_FMU_MAX_RATIO")):
        run, peak_kb = run_cli_measured("run", str(scenario), "--out", str(tmp_path / "out"),
                                        *RUN, env={**env, **extra})
        line = _one_line(run)
        assert "'resources/bomb.bin'" in line and expect in line and str(fmu) in line, line
        assert "nothing was extracted" in line, line
        assert peak_kb < BOUNDED_KB, peak_kb
        assert _leftovers(private) == [] and not any(private.iterdir())
    count("archive bomb: 2 MB .fmu, one member inflating to 2 GiB",
          f"refused before extraction, 0 bytes written to the temp folder, peak RSS "
          f"{peak_kb / 1024:.0f} MB (before: 2.1 GB written, run accepted)")


def test_fmu_member_lying_about_its_compressed_size_is_stopped_by_the_ratio(
        built_fmus: dict[str, Path], tmp_path: Path) -> None:
    """Declared 256 MiB from 256 MiB compressed (ratio 1), really from 256 kB: the ratio is
    checked against the compressed bytes actually read, while inflating."""
    bomb = zero_bomb("resources/bomb.bin", 256)
    liar = bomb.with_(compress_size=bomb.file_size)  # the stream ends long before that
    fmu = write_zip(tmp_path / "WmrPlant.fmu", [*raw_members(built_fmus["WmrPlant"]), liar])
    scenario = scenario_on("upcc", {**built_fmus, "WmrPlant": fmu}, tmp_path / "sc")
    private, env = _tmpdir(tmp_path)
    run, peak_kb = run_cli_measured("run", str(scenario), "--out", str(tmp_path / "out"), *RUN,
                                    env=env)
    line = _one_line(run)
    assert "'resources/bomb.bin'" in line and "WMR_FMU_MAX_RATIO" in line and "stopped" in line
    assert peak_kb < BOUNDED_KB, peak_kb
    assert _leftovers(private) == []


def test_fmu_carrying_too_much_data_is_refused_and_the_limit_can_be_raised(
        built_fmus: dict[str, Path], tmp_path: Path) -> None:
    """40 MiB of barely compressible data against WMR_FMU_MAX_ARCHIVE=32M (the 1 GiB default
    works the same for a 2 GB FMU, which before was accepted and extracted); 64M lets it run."""
    acgt = bytes(b"ACGT"[b & 3] for b in range(256))
    chunk = random.Random(1).randbytes(1 << 20).translate(acgt)  # deflates only ≈ 3.5:1
    fmu = write_zip(tmp_path / "WmrPlant.fmu", [*raw_members(built_fmus["WmrPlant"]),
                                                repeated("resources/data.bin", chunk, 40)])
    scenario = scenario_on("upcc", {**built_fmus, "WmrPlant": fmu}, tmp_path / "sc")
    private, env = _tmpdir(tmp_path)
    run = run_cli("run", str(scenario), "--out", str(tmp_path / "out"), *RUN,
                  env={**env, "WMR_FMU_MAX_ARCHIVE": "32M"})
    line = _one_line(run)
    assert "40 MiB" in line and "32 MiB" in line and "WMR_FMU_MAX_ARCHIVE" in line, line
    assert not any(private.iterdir())
    ok = run_cli("run", str(scenario), "--out", str(tmp_path / "out"), *RUN,
                 env={**env, "WMR_FMU_MAX_ARCHIVE": "64M"})
    assert ok.returncode == 0, ok.stderr[-2000:]
    assert _leftovers(private) == []  # extracted for the run, removed after it
    bad = run_cli("run", str(scenario), "--out", str(tmp_path / "out"), *RUN,
                  env={**env, "WMR_FMU_MAX_ARCHIVE": "lots"})
    assert "WMR_FMU_MAX_ARCHIVE='lots'" in _one_line(bad)


# ------------------------------------------------------------------------------- corruption


def _corrupt(m: RawMember, how: str) -> RawMember:
    data = b"".join(m.pieces)
    if how == "invalid block type":  # BTYPE 11: zlib.error at the first byte
        return m.with_(data=bytes([0x07]) + data[1:])
    if how == "bad CRC":
        return m.with_(crc=m.crc ^ 0x5A5A5A5A)
    if how == "garbage in the stream":
        i = len(data) // 2
        return m.with_(data=data[:i] + b"\xff" * 16 + data[i + 16:])
    raise AssertionError(how)


CORRUPTIONS = ["invalid block type", "bad CRC", "garbage in the stream"]
FMU_TARGETS = ["modelDescription.xml", "binaries/linux64/WmrPlant.so", "resources/slavemodule.txt"]
SSP_TARGETS = ["SystemStructure.ssd", "resources/plant.ssv", "resources/WmrPlant.fmu"]
IDENTIFIERS = ["../WmrPlant", "../../../../tmp/WmrPlant", "linux64/WmrPlant", "/tmp/WmrPlant",
               "9WmrPlant", "Wmr Plant", "WmrPlant.so", ""]


def _check_batch(argvs: list[list[str]], expected: list[list[str]], tmp_path: Path) -> None:
    """Every command line ends with exit 2 and one error line holding the expected texts."""
    records, _, batch = run_batch(argvs, tmp_path / "batch.json")
    assert batch.returncode == 0 and len(records) == len(argvs), batch.stderr[-3000:]
    for argv, want, r in zip(argvs, expected, records, strict=True):
        lines = [x for x in r["stderr"].splitlines() if x.startswith("wmr-fmu run: error:")]
        assert r["traceback"] is None and r["rc"] == 2 and len(lines) == 1, (argv, r)
        assert all(w in lines[0] for w in want), (want, lines[0])


def test_corrupt_members_are_one_line_naming_archive_and_member(
        built_fmus: dict[str, Path], upcc_ssp: Path, tmp_path: Path) -> None:
    """Invalid deflate data (before: zlib.error traceback, exit 1), a bad CRC (before: BadZipFile
    traceback for .ssp members), garbage mid-stream — in FMU and SSP members."""
    argvs, expected = [], []
    fmu_members = raw_members(built_fmus["WmrPlant"])
    ssp_members = raw_members(upcc_ssp)
    for how in CORRUPTIONS:
        for target in FMU_TARGETS:
            original = next(m for m in fmu_members if m.name == target)
            k = len(argvs)
            fmu = write_zip(tmp_path / f"c{k}.fmu", _swap(fmu_members, target,
                                                         _corrupt(original, how)))
            scenario = scenario_on("upcc", {**built_fmus, "WmrPlant": fmu}, tmp_path / f"sc{k}")
            argvs.append(["run", str(scenario), "--out", str(tmp_path / "out"), *RUN])
            expected.append([str(fmu), repr(target)])
        for target in SSP_TARGETS:
            original = next(m for m in ssp_members if m.name == target)
            ssp = write_zip(tmp_path / f"c{len(argvs)}.ssp",
                            _swap(ssp_members, target, _corrupt(original, how)))
            argvs.append(["run", str(ssp), "--out", str(tmp_path / "out"), *RUN])
            expected.append([str(ssp), repr(target)])
    _check_batch(argvs, expected, tmp_path)
    count("corrupt archive members (invalid deflate data, bad CRC, garbage), .fmu and .ssp",
          f"{len(argvs)} cases, each one line naming archive and member, exit 2")


def test_model_identifier_must_be_a_c_identifier(built_fmus: dict[str, Path],
                                                 tmp_path: Path) -> None:
    """``../`` or ``/`` in the modelIdentifier would load the binary from outside the
    extraction folder (before: passed to the loader as it is)."""
    members = raw_members(built_fmus["WmrPlant"])
    md = next(m for m in members if m.name == "modelDescription.xml")
    xml = zlib.decompress(b"".join(md.pieces), -15).decode("utf-8")
    assert xml.count('modelIdentifier="WmrPlant"') == 1
    argvs, expected = [], []
    for k, identifier in enumerate(IDENTIFIERS):
        text = xml.replace('modelIdentifier="WmrPlant"', f'modelIdentifier="{identifier}"')
        fmu = write_zip(tmp_path / f"m{k}.fmu", _swap(members, "modelDescription.xml",
                                                      member("modelDescription.xml",
                                                             text.encode("utf-8"))))
        scenario = scenario_on("upcc", {**built_fmus, "WmrPlant": fmu}, tmp_path / f"sc{k}")
        argvs.append(["run", str(scenario), "--out", str(tmp_path / f"out{k}"), *RUN])
        expected.append([str(fmu), f"modelIdentifier {identifier!r} is not a plain C identifier"])
    _check_batch(argvs, expected, tmp_path)
    assert not any((tmp_path / f"out{k}" / "result.csv").exists() for k in range(len(argvs)))
    count("modelIdentifier not a C identifier ('../', '/', ...)",
          f"{len(IDENTIFIERS)} cases refused in one line, nothing loaded")


# ------------------------------------------------------------------------ extraction folders


def test_no_extraction_folder_is_left_in_the_temp_directory(fault_fmus: dict[str, Path],
                                                            tmp_path: Path) -> None:
    """Failed, timed-out and killed runs, of .toml and .ssp: the private TMPDIR ends empty.
    Before: the step-timeout exit (os._exit) left every FMU's folder and the SSP's. (Without
    the cache of extracted FMUs, which would hold our FMUs outside TMPDIR: every FMU here is
    extracted into a temporary folder, as foreign FMUs always are.)"""
    private, env = _tmpdir(tmp_path)
    env["WMR_FMU_CACHE"] = "off"
    scenario = scenario_on("upcc", fault_fmus, tmp_path / "sc")
    ssp = tmp_path / "faults.ssp"
    assert run_cli("export-ssp", str(scenario), "-o", str(ssp)).returncode == 0
    hang = ("--set", 'plant.fault_kind="hang"', "--set", "plant.fault_time=0.01")
    error = ("--set", 'plant.fault_kind="error"', "--set", "plant.fault_time=0.01")
    # killed (SIGKILL) while an FMU hangs: its folders stay, and the next run removes them
    proc = subprocess.Popen(
        [sys.executable, "-m", "wmr_fmu.cli", "run", str(ssp), "--out", str(tmp_path / "k"),
         *RUN, *hang], env={**child_env(), **env}, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while len(_leftovers(private)) < 5 and time.monotonic() < deadline:
        assert proc.poll() is None
        time.sleep(0.05)
    time.sleep(1.0)  # inside the hanging step by now
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    stale = _leftovers(private)
    assert len(stale) == 5, stale  # four FMUs and the SSP's folder
    cases = {
        "FMU error (.ssp), after the SIGKILLed run": (str(ssp), *error),
        "step timeout (.ssp)": (str(ssp), "--step-timeout", "1", *hang),
        "step timeout": (str(scenario), "--step-timeout", "1", *hang),
        "bad parameter (.ssp)": (str(ssp), "--set", "plant.nothing=1"),
    }
    for name, args in cases.items():
        run = run_cli("run", args[0], "--out", str(tmp_path / "out"), *RUN, *args[1:], env=env)
        assert run.returncode in (2, 3), (name, run.stderr[-2000:])
        assert _leftovers(private) == [], name
    count("extraction folders after failed / timed-out / SIGKILLed runs",
          f"SIGKILL + {len(cases)} kinds of failed exit, 0 folders left (before: 5 per timed-out "
          "or killed run)")
