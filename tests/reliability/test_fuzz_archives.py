"""Fuzzed archives (hypothesis): mutations of a real ``.fmu`` and a real ``.ssp`` — member names
(absolute, ``..``, NUL, duplicates, renamed or missing members), declared sizes and compressed
sizes that lie, bad CRCs, unknown compression methods, flipped bytes, truncated members and
archives, symbolic links, zip bombs, archives nested in archives, and mutations of
``modelDescription.xml`` and ``SystemStructure.ssd`` (identifiers, versions, GUIDs, entities,
truncation, invalid UTF-8) — through ``wmr-fmu run``. Each must run or be rejected with one line,
exit 2: never a signal, never a traceback, never a hang, bounded memory.

Two levels, so that most cases stay cheap:

1. every case is checked in this process as ``wmr-fmu run`` checks it before anything is
   instantiated (:class:`LoadedFmu` for an ``.fmu``, :func:`load_ssp` for an ``.ssp``): anything
   but a one-line :class:`WmrFmuError` fails the test (hypothesis shrinks it);
2. every rejected case and up to :data:`MAX_RUNS` accepted ones then go through the real
   command line (``wmr_fmu.cli.main``, two batch subprocesses whose peak memory is measured):
   a ``.fmu`` as the plant of a two-FMU scenario, an ``.ssp`` directly (``wmr-fmu run X.ssp``).
"""

from __future__ import annotations

import hashlib
import shutil
import zlib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wmr_fmu.errors import WmrFmuError
from wmr_fmu.master.fmu import LoadedFmu
from wmr_fmu.ssp import load_ssp

from .support import count, run_batch, run_cli, signal_name, tally
from .zipcraft import SYMLINK_ATTR, RawMember, member, raw_members, write_zip, zero_bomb

CASES = 1800
MAX_RUNS = 40
PEAK_LIMIT_KB = 600_000  # per batch process (a healthy run of this scenario: ≈ 95 MB)

SCENARIO = """name = "fuzz"
start_time = 0.0
stop_time = 0.02
output_interval = 0.01
connections = ["plant.x_p -> camera.x_p", "plant.y_p -> camera.y_p"]

[instances.plant]
fmu = "{plant}"
step = 0.01

[instances.camera]
fmu = "{camera}"
step = 0.01
[instances.camera.parameters]
preset = "upcc"
"""

ODD_NAMES = ["", "/", "../modelDescription.xml", "/tmp/wmr_fmu_fuzz_escape", "C:/x.xml",
             "resources/../../x", "modelDescription.xml", "ModelDescription.xml", "resources/",
             "binaries/linux64/WmrPlant.so", "binaries\\linux64\\WmrPlant.so", "a\x00b",
             "résumé/ünï.txt", "x" * 300, "resources/slavemodule.txt", "SystemStructure.ssd",
             "resources/WmrPlant.fmu", "./modelDescription.xml", "resources//x"]
IDENTIFIERS = ["WmrPlant", "CameraSensor", "../WmrPlant", "/tmp/WmrPlant", "", "9a", "a b",
               "WmrPlant.so", "x" * 200, "WmrPlant\x01", "__init__"]
ENTITY_BOMB = ('<!DOCTYPE fmiModelDescription [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;'
               '&a;&a;&a;&a;&a;&a;"><!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;">'
               '<!ENTITY d "&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;">]>')
XXE = '<!DOCTYPE x [<!ENTITY e SYSTEM "file:///etc/passwd">]>'


def _inflate(m: RawMember) -> bytes:
    data = b"".join(m.pieces)
    return zlib.decompress(data, -15) if m.method == 8 else data


def _text_mutation(draw: Any, text: str, kind: str) -> bytes:
    variant = draw(st.sampled_from(["identifier", "version", "guid", "drop_element", "truncate",
                                    "entities", "xxe", "bad_utf8", "nul", "duplicate_vr",
                                    "causality", "swap_tags", "huge_attribute", "empty"]))
    if kind == "ssd" and variant in ("identifier", "guid", "duplicate_vr"):
        variant = draw(st.sampled_from(["source", "component_name", "stop_time"]))
    if variant == "identifier":
        return text.replace('modelIdentifier="WmrPlant"',
                            f'modelIdentifier="{draw(st.sampled_from(IDENTIFIERS))}"').encode()
    if variant == "version":
        v = draw(st.sampled_from(["1.0", "3.0", "", "2.0.1", "two"]))
        return text.replace('fmiVersion="2.0"', f'fmiVersion="{v}"').replace(
            'version="1.0"', f'version="{v}"', 1).encode()
    if variant == "guid":
        return text.replace('guid="', f'guid="{draw(st.sampled_from(["x", "", "{}"]))}', 1).encode()
    if variant == "drop_element":
        tag = draw(st.sampled_from(["CoSimulation", "ModelVariables", "ModelStructure",
                                    "ssd:Elements", "ssd:Connections", "ScalarVariable",
                                    "ssd:DefaultExperiment", "UnitDefinitions"]))
        start = text.find(f"<{tag}")
        end = text.find(f"</{tag}>", start)
        if start < 0:
            return text.encode()
        if end < 0:
            end = text.find(">", start)
            return (text[:start] + text[end + 1:]).encode()
        return (text[:start] + text[end + len(tag) + 3:]).encode()
    if variant == "truncate":
        return text[: draw(st.integers(0, len(text)))].encode()
    if variant == "entities":
        body = text.split("?>", 1)[-1]
        return ("<?xml version='1.0'?>" + ENTITY_BOMB + body.replace(
            'description="', 'description="&d;&d;&d;&d;', 1)).encode()
    if variant == "xxe":
        body = text.split("?>", 1)[-1]
        return ("<?xml version='1.0'?>" + XXE + body.replace('description="', 'description="&e;',
                                                            1)).encode()
    if variant == "bad_utf8":
        i = draw(st.integers(0, len(text)))
        return text[:i].encode() + b"\xff\xfe" + text[i:].encode()
    if variant == "nul":
        i = draw(st.integers(0, len(text)))
        return (text[:i] + "\x00" + text[i:]).encode()
    if variant == "duplicate_vr":
        return text.replace('valueReference="1"', 'valueReference="0"').encode()
    if variant == "causality":
        return text.replace('causality="output"', f'causality="{draw(st.sampled_from(["input", "bogus", "parameter"]))}"', 1).encode()  # noqa: E501
    if variant == "swap_tags":
        return text.replace("<Real", "<Integer", 1).encode()
    if variant == "huge_attribute":
        return text.replace('description="', 'description="' + "d" * 200_000, 1).encode()
    if variant == "source":
        new = draw(st.sampled_from(["resources/missing.fmu", "../x.fmu", "http://x/y.fmu",
                                    "resources/camera.ssv", "SystemStructure.ssd", ""]))
        return text.replace('source="resources/WmrPlant.fmu"', f'source="{new}"').encode()
    if variant == "component_name":
        return text.replace('name="plant"', f'name="{draw(st.sampled_from(["", "9x", "a b", "camera"]))}"').encode()  # noqa: E501
    if variant == "stop_time":
        v = draw(st.sampled_from(["1e400", "-1", "nan", "x", "0", "1e9"]))
        return text.replace('stopTime="', f'stopTime="{v}" x="', 1).encode()
    return b""


def _mutate_members(draw: Any, ms: list[RawMember], kind: str,
                    nest: Path) -> tuple[list[RawMember], int | None]:
    """1-3 member-level mutations; returns the members and an optional truncation offset."""
    truncate_at = None
    ops = draw(st.lists(st.sampled_from(
        ["rename", "delete", "duplicate", "size_lie", "csize_lie", "crc", "method", "flip",
         "cut_data", "truncate_archive", "symlink", "bomb", "nest", "xml", "xml", "xml"]
        + (["nested_fmu", "nested_fmu", "nested_fmu"] if kind == "ssp" else [])),
        min_size=1, max_size=3))
    ms = list(ms)
    for op in ops:
        if not ms:
            break
        i = draw(st.integers(0, len(ms) - 1))
        m = ms[i]
        if op == "rename":
            ms[i] = m.with_(name=draw(st.one_of(st.sampled_from(ODD_NAMES), st.text(max_size=20))))
        elif op == "delete":
            del ms[i]
        elif op == "duplicate":
            ms.insert(draw(st.integers(0, len(ms))), m)
        elif op == "size_lie":
            fs = m.file_size
            ms[i] = m.with_(file_size=draw(st.sampled_from(
                [0, 1, max(0, fs - 1), fs + 1, fs * 2, fs * 1000, 2**32 - 1])))
        elif op == "csize_lie":
            cs = m.true_compress_size
            ms[i] = m.with_(compress_size=draw(st.sampled_from(
                [0, 1, max(0, cs - 1), cs + 1, cs * 2, 2**32 - 1])))
        elif op == "crc":
            ms[i] = m.with_(crc=m.crc ^ (1 << draw(st.integers(0, 31))))
        elif op == "method":
            ms[i] = m.with_(method=draw(st.sampled_from([0, 8, 9, 12, 14, 99])))
        elif op == "flip":
            data = bytearray(b"".join(m.pieces))
            for _ in range(draw(st.integers(1, 4))):
                if data:
                    data[draw(st.integers(0, len(data) - 1))] ^= draw(st.integers(1, 255))
            ms[i] = m.with_(data=bytes(data))
        elif op == "cut_data":
            data = b"".join(m.pieces)
            ms[i] = m.with_(data=data[: draw(st.integers(0, max(0, len(data) - 1)))])
        elif op == "truncate_archive":
            truncate_at = draw(st.integers(0, sum(x.true_compress_size + 100 for x in ms)))
        elif op == "symlink":
            ms[i] = m.with_(external_attr=SYMLINK_ATTR)
        elif op == "bomb":
            bomb = zero_bomb(draw(st.sampled_from([m.name, "resources/bomb.bin"])),
                             draw(st.sampled_from([2, 16, 64])))
            if bomb.name == m.name:
                ms[i] = bomb
            else:
                ms.append(bomb)
        elif op == "nest":  # an archive where a file should be
            ms[i] = member(m.name, nest.read_bytes(), method=draw(st.sampled_from([0, 8])))
        elif op == "xml":
            target = "modelDescription.xml" if kind == "fmu" else "SystemStructure.ssd"
            j = next((k for k, x in enumerate(ms) if x.name == target and x.method in (0, 8)), None)
            if j is None:
                continue
            try:
                text = _inflate(ms[j]).decode("utf-8")
            except (zlib.error, UnicodeDecodeError):
                continue
            ms[j] = member(target, _text_mutation(draw, text, "md" if kind == "fmu" else "ssd"))
        elif op == "nested_fmu":
            j = next((k for k, x in enumerate(ms) if x.name == "resources/WmrPlant.fmu"), None)
            if j is None:
                continue
            inner, cut = _mutate_members(draw, PLANT_MEMBERS, "fmu", nest)
            path = write_zip(nest.with_name("nested.fmu"), inner, truncate_at=cut)
            ms[j] = member("resources/WmrPlant.fmu", path.read_bytes())
    return ms, truncate_at


PLANT_MEMBERS: list[RawMember] = []


def _check_in_process(path: Path, kind: str, extract: Path) -> dict[str, Any]:
    try:
        if kind == "fmu":
            LoadedFmu(path, "fuzz").cleanup()
        else:
            try:
                load_ssp(path, extract_dir=extract)
            finally:
                shutil.rmtree(extract, ignore_errors=True)
        return {"result": "accepted"}
    except WmrFmuError as exc:
        message = str(exc)
        assert message.strip() and "\n" not in message, (path, message)
        return {"result": "rejected", "message": message}


@pytest.mark.filterwarnings("ignore")
def test_fuzzed_archives_run_or_are_rejected_in_one_line(built_fmus: dict[str, Path],
                                                         tmp_path: Path) -> None:
    base = tmp_path / "base"
    base.mkdir()
    # the plant without its Windows binary (smaller cases), and a two-FMU system around it
    plant = write_zip(base / "WmrPlant.fmu", [m for m in raw_members(built_fmus["WmrPlant"])
                                              if not m.name.startswith("binaries/win64/")])
    camera = built_fmus["CameraSensor"]
    PLANT_MEMBERS[:] = raw_members(plant)
    scenario = base / "two.toml"
    scenario.write_text(SCENARIO.format(plant=plant, camera=camera), encoding="utf-8")
    ssp = base / "two.ssp"
    export = run_cli("export-ssp", str(scenario), "-o", str(ssp))
    assert export.returncode == 0, export.stderr
    ssp_members = raw_members(ssp)
    cases = tmp_path / "cases"
    cases.mkdir()
    seen: dict[str, dict[str, Any]] = {}
    generated = [0]

    @settings(max_examples=CASES, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(data=st.data(), kind=st.sampled_from(["fmu", "fmu", "ssp"]))
    def one_case(data: st.DataObject, kind: str) -> None:
        generated[0] += 1
        ms, cut = _mutate_members(data.draw, PLANT_MEMBERS if kind == "fmu" else ssp_members,
                                  kind, plant)
        tmp = cases / f"new.{kind}"
        write_zip(tmp, ms, truncate_at=cut)
        digest = hashlib.sha256(tmp.read_bytes()).hexdigest()[:16]
        path = cases / f"{digest}.{kind}"
        tmp.replace(path)
        if digest in seen:
            return
        outcome = _check_in_process(path, kind, cases / f"x{digest}")
        outcome.update(path=path, kind=kind)
        seen[digest] = outcome

    one_case()
    assert generated[0] >= 1000 and len(seen) >= 1000, (generated[0], len(seen))
    accepted = [o for o in seen.values() if o["result"] == "accepted"]
    rejected = [o for o in seen.values() if o["result"] == "rejected"]
    through = rejected + accepted[:MAX_RUNS]
    argvs = []
    for k, o in enumerate(through):
        target = o["path"]
        if o["kind"] == "fmu":
            target = cases / f"{o['path'].stem}.toml"
            target.write_text(SCENARIO.format(plant=o["path"], camera=camera), encoding="utf-8")
        argvs.append(["run", str(target), "--out", str(tmp_path / "runs" / f"r{k % 50}"),
                      "--no-progress", "--no-plots", "--step-timeout", "30"])
    batches = [list(range(len(argvs)))[b::2] for b in range(2)]
    private = tmp_path / "tmpdir"
    private.mkdir()
    crashes: list[str] = []

    def one_batch(b: int) -> tuple[list[tuple[int, dict]], int]:
        """The batch's cases; after a process that died (a signal) the rest in a new one."""
        todo = batches[b]
        done: list[tuple[int, dict]] = []
        peak = 0
        while todo:
            records, peak_kb, batch = run_batch([argvs[k] for k in todo],
                                                tmp_path / f"batch{b}.json", timeout=600,
                                                env={"TMPDIR": str(private)})
            peak = max(peak, peak_kb)
            done += list(zip(todo, records, strict=False))
            if len(records) == len(todo) and batch.returncode == 0:
                break
            crashed = todo[len(records)] if len(records) < len(todo) else None
            tail = batch.stderr.split("Current thread", 1)[-1].splitlines()
            frames = [x.strip() for x in tail if x.strip().startswith("File")]
            crashes.append(f"{signal_name(batch.returncode)} in case "
                           f"{through[crashed]['path'].name if crashed is not None else '?'} "
                           f"({through[crashed]['result'] if crashed is not None else ''}), "
                           f"innermost frame: {frames[:1]}")
            todo = todo[len(records) + 1:]
            for line in (x for x in batch.stderr.splitlines() if x.startswith("Traceback")):
                crashes.append(line)
        return done, peak

    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(one_batch, range(2)))
    problems = list(crashes)
    peaks = []
    slowest = 0.0
    ran = 0
    for b, (done, peak_kb) in enumerate(results):
        peaks.append(peak_kb)
        if peak_kb > PEAK_LIMIT_KB:
            problems.append(f"batch {b}: peak resident memory {peak_kb / 1024:.0f} MB")
        for k, r in done:
            o = through[k]
            slowest = max(slowest, r["wall_s"])
            errors = [x for x in r["stderr"].splitlines() if x.startswith("wmr-fmu run: error:")]
            where = f"{o['path'].name} ({o['result']}): rc={r['rc']} {r['stderr'][-400:]!r}"
            if r["traceback"] is not None:
                problems.append(f"traceback: {where}\n{r['traceback'][-1500:]}")
            elif r["rc"] == 0:
                if o["result"] != "accepted":
                    problems.append(f"ran although the check rejected it: {where}")
                ran += 1
                tally("fuzzed archives through the CLI", f"{o['kind']}: ran (exit 0)")
            elif r["rc"] == 2 and len(errors) == 1 and r["stderr"].strip() == errors[0]:
                tally("fuzzed archives through the CLI",
                      f"{o['kind']}: {'accepted, then refused at load' if o['result'] == 'accepted' else 'rejected'} (exit 2, one line)")  # noqa: E501
            else:
                problems.append(f"not a clean one-line error: {where}")
            if r["wall_s"] > 60:
                problems.append(f"slow ({r['wall_s']:.0f} s): {where}")
    left = sorted(p.name for p in private.iterdir())
    if left:
        problems.append(f"left in TMPDIR: {left[:5]}")
    for o in seen.values():
        tally("fuzzed archives (checked in-process)", f"{o['kind']} {o['result']}")
    fmus = sum(1 for o in seen.values() if o["kind"] == "fmu")
    count("fuzzed archives", f"{generated[0]} generated, {len(seen)} distinct ({fmus} .fmu, "
          f"{len(seen) - fmus} .ssp): {len(rejected)} rejected with a one-line error, "
          f"{len(accepted)} accepted; {len(argvs)} through `wmr-fmu run` ({ran} ran to the end); "
          f"peak RSS per batch process {max(peaks) / 1024:.0f} MB; slowest case "
          f"{slowest * 1e3:.0f} ms; {len(crashes)} processes ended by a signal")
    assert not problems, "\n".join(problems[:20])
    assert len(rejected) >= 500 and ran >= 3
    shutil.rmtree(cases, ignore_errors=True)  # a few hundred MB of cases
