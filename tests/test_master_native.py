"""Our own FMUs without FMPy (:mod:`wmr_fmu.master.native`) and the cache of extracted FMUs
(:mod:`wmr_fmu.master.fmu_cache`).

* :func:`~wmr_fmu.master.native.read_description` gives, for every FMU the tests build (ours, and
  the pythonfmu test FMUs post-processed by wmr-fmu), the same fields as FMPy's reader; anything
  else it leaves to FMPy (``None``);
* our FMUs are loaded through :class:`~wmr_fmu.master.native.NativeSlave` (their log messages
  formatted by FMPy's proxy), others through FMPy; both initialise and step (the results of
  every shipped scenario: ``tests/test_shipped_results.py``);
* the cache: an entry per file content, reused, validated (a damaged entry is extracted again;
  not used beyond the archive limits or when others may write into it), concurrent runs on an
  empty cache end with one entry per FMU, concurrent stores of one FMU end with one valid
  entry, old and surplus entries and stale
  temporary folders cleaned, never removed by a run's clean-up; ``WMR_FMU_CACHE=off`` extracts
  into a temporary folder as before.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from master_support import build_all_test_fmus

from wmr_fmu.archive_safety import open_archive, read_model_description
from wmr_fmu.errors import WmrFmuError
from wmr_fmu.master import fmu_cache, native
from wmr_fmu.master.fmu import LoadedFmu, _other_platform


@pytest.fixture(scope="module")
def test_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return build_all_test_fmus(tmp_path_factory.mktemp("master_fmus"))


def _fields(md: Any) -> dict[str, Any]:
    """What the master reads of a model description, comparable across the two readers."""
    def base(u: Any) -> tuple[Any, ...] | None:
        b = u.baseUnit
        return None if b is None else (b.kg, b.m, b.s, b.A, b.K, b.mol, b.cd, b.rad,
                                       float(b.factor), float(b.offset))

    return {
        "head": (md.fmiVersion, md.guid, md.modelName, md.generationTool,
                 md.coSimulation.modelIdentifier if md.coSimulation else None),
        "units": [(u.name, base(u)) for u in md.unitDefinitions],
        "variables": [(v.name, int(v.valueReference), v.type, v.causality, v.variability, v.unit,
                       v.start, v.declaredType.unit if v.declaredType is not None else None)
                      for v in md.modelVariables],
        "outputs": [(u.variable.name, None if u.dependencies is None
                     else [d.name for d in u.dependencies]) for u in md.outputs],
    }


def test_own_reader_gives_what_fmpy_gives(built_fmus: dict[str, Path],
                                          test_fmus: dict[str, Path]) -> None:
    for path in [*built_fmus.values(), *test_fmus.values()]:
        with open_archive(path, kind="FMU") as archive:
            xml = archive.read("modelDescription.xml")
        ours = native.read_description(xml)
        assert ours is not None, path
        assert _fields(ours) == _fields(read_model_description(path)), path


MINIMAL = ('<?xml version="1.0"?><fmiModelDescription fmiVersion="2.0" modelName="m" guid="g" '
           'generationTool="PythonFMU + wmr-fmu 0.1"><CoSimulation modelIdentifier="m"/>'
           '<ModelVariables><ScalarVariable name="x" valueReference="0" causality="output">'
           '<Real/></ScalarVariable></ModelVariables><ModelStructure><Outputs>'
           '<Unknown index="1" dependencies=""/></Outputs></ModelStructure></fmiModelDescription>')


def test_own_reader_leaves_everything_else_to_fmpy() -> None:
    md = native.read_description(MINIMAL.encode())
    assert md is not None and md.outputs[0].dependencies == [] and md.modelVariables[0].start is None
    for changed in (MINIMAL.replace("wmr-fmu", "OpenModelica"),  # another generator
                    MINIMAL.replace('fmiVersion="2.0"', 'fmiVersion="3.0"'),
                    MINIMAL.replace('<?xml version="1.0"?>',
                                    '<?xml version="1.0"?><!DOCTYPE x [<!ENTITY e "e">]>'),
                    MINIMAL.replace('causality="output"', 'causality="input" variability="fixed"'),
                    MINIMAL.replace("<Real/>", '<Real declaredType="nowhere"/>'),
                    MINIMAL.replace('index="1"', 'index="7"'),
                    MINIMAL[:-10]):  # not well-formed
        assert native.read_description(changed.encode()) is None, changed


def test_our_fmus_load_without_fmpy_and_others_with_it(built_fmus: dict[str, Path],
                                                       test_fmus: dict[str, Path],
                                                       fmu_cache_dir: Path) -> None:
    from wmr_fmu.master.fmu import FmuInstance

    ours = LoadedFmu(built_fmus["WmrPlant"], "test")
    theirs = LoadedFmu(test_fmus["wmrtest_gain"], "test")  # pythonfmu's stock binary
    assert ours.own_runtime and not theirs.own_runtime
    for fmu, kind in ((ours, native.NativeSlave), (theirs, None)):
        inst = FmuInstance(f"i_{fmu.model_identifier}", fmu)
        inst.instantiate()
        try:
            assert (type(inst.slave) is kind) if kind else not isinstance(inst.slave, native.NativeSlave)
            assert inst.raw_setup(inst.component, 0, 0.0, 0.0, 1, 1.0) == 0
            assert inst.raw_enter_init(inst.component) == 0
            assert inst.raw_exit_init(inst.component) == 0
            assert inst.raw_do_step(inst.component, 0.0, 0.01, 1) == 0
        finally:
            inst.release()
            fmu.cleanup()
    # a message of our runtime arrives formatted, through FMPy's compiled proxy (a step from
    # the wrong time is refused with an Error naming it)
    inst = FmuInstance("plant_log", ours)
    inst.instantiate()
    try:
        assert inst.raw_setup(inst.component, 0, 0.0, 0.0, 1, 1.0) == 0
        assert inst.raw_do_step(inst.component, 0.0, 0.01, 1) > 1
        assert inst.last_error_message and inst.last_error_message.startswith("fmi2DoStep at t=0.0")
    finally:
        inst.release()


@pytest.fixture
def fmu_cache_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    root = tmp_path / "cache"
    monkeypatch.setenv(fmu_cache.ENV, str(root))
    return root


def test_cache_entry_per_content_reused_and_kept(built_fmus: dict[str, Path],
                                                 fmu_cache_dir: Path, tmp_path: Path) -> None:
    first = LoadedFmu(built_fmus["CameraSensor"], "test")
    assert first.cache_entry is None  # not in the cache yet: read from the archive
    entry = first.unzip_dir
    assert entry.parent == fmu_cache_dir and entry.name == fmu_cache.file_digest(first.path)
    assert (entry / "binaries" / native.PLATFORM / "CameraSensor.so").is_file()
    assert not (entry / "binaries" / "win64").exists()  # other platforms are not extracted
    first.cleanup()
    assert entry.is_dir()  # a run's clean-up leaves the shared entry
    copy = shutil.copy(built_fmus["CameraSensor"], tmp_path / "copy.fmu")
    second = LoadedFmu(Path(copy), "test")  # same bytes, other file: the same entry
    assert second.cache_entry == entry and second.unzip_dir == entry
    assert second.variables == first.variables and second.feedthrough == first.feedthrough
    other = LoadedFmu(built_fmus["WmrPlant"], "test")
    assert other.unzip_dir != entry
    assert sorted(p.name for p in fmu_cache_dir.iterdir()) == sorted([entry.name, other.unzip_dir.name])


def test_damaged_entry_is_extracted_again(built_fmus: dict[str, Path], fmu_cache_dir: Path) -> None:
    entry = LoadedFmu(built_fmus["ImageTrajectory"], "test").unzip_dir
    (entry / "binaries" / native.PLATFORM / "ImageTrajectory.so").write_bytes(b"truncated")
    again = LoadedFmu(built_fmus["ImageTrajectory"], "test")
    assert again.cache_entry is None  # refused, removed
    assert again.unzip_dir == entry and fmu_cache.lookup(fmu_cache_dir, entry.name) == entry
    (entry / fmu_cache.MANIFEST).unlink()  # a folder without its manifest is no entry
    assert fmu_cache.lookup(fmu_cache_dir, entry.name) is None and not entry.exists()


def test_entry_not_used_beyond_the_archive_limits(built_fmus: dict[str, Path], fmu_cache_dir: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    entry = LoadedFmu(built_fmus["WmrPlant"], "test").unzip_dir
    monkeypatch.setenv("WMR_FMU_MAX_ARCHIVE", "200K")  # the archive holds ≈ 0.8 MB
    with pytest.raises(WmrFmuError, match="WMR_FMU_MAX_ARCHIVE"):
        LoadedFmu(built_fmus["WmrPlant"], "test")
    monkeypatch.setenv("WMR_FMU_MAX_ARCHIVE", "lots")
    with pytest.raises(WmrFmuError, match="WMR_FMU_MAX_ARCHIVE='lots'"):
        LoadedFmu(built_fmus["WmrPlant"], "test")
    monkeypatch.delenv("WMR_FMU_MAX_ARCHIVE")
    assert LoadedFmu(built_fmus["WmrPlant"], "test").cache_entry == entry  # kept


def test_entry_others_may_write_into_is_not_used(built_fmus: dict[str, Path],
                                                 fmu_cache_dir: Path) -> None:
    entry = LoadedFmu(built_fmus["WmrPlant"], "test").unzip_dir
    assert entry.stat().st_mode & 0o077 == 0  # created 0700
    entry.chmod(0o777)
    again = LoadedFmu(built_fmus["WmrPlant"], "test")
    d = again.unzip_dir  # not the entry (kept as it is), a temporary extraction
    assert again.cache_entry is None and d != entry and d.name.startswith("wmr_fmu_fmu_")
    again.cleanup()
    assert entry.is_dir() and not d.exists()
    entry.chmod(0o700)
    assert LoadedFmu(built_fmus["WmrPlant"], "test").cache_entry == entry


def test_concurrent_stores_end_with_one_valid_entry(built_fmus: dict[str, Path],
                                                    fmu_cache_dir: Path) -> None:
    path = built_fmus["AvskcController"]
    digest = fmu_cache.file_digest(path)
    with open_archive(path, kind="FMU") as a, open_archive(path, kind="FMU") as b:
        one = fmu_cache.store(fmu_cache_dir, digest, a, _other_platform)
        two = fmu_cache.store(fmu_cache_dir, digest, b, _other_platform)  # the rename loses
    assert one == two == fmu_cache_dir / digest
    assert [p.name for p in fmu_cache_dir.iterdir()] == [digest]  # no temporary folder left


def test_concurrent_runs_share_one_fresh_cache(built_fmus: dict[str, Path], tmp_path: Path) -> None:
    """Three processes started together on an empty cache: all run, the same bytes, one entry
    per FMU, no temporary folder left."""
    from interop_support import SCENARIOS

    scenario = tmp_path / "upcc.toml"
    text = (SCENARIOS / "upcc.toml").read_text(encoding="utf-8")
    for name in ("WmrPlant", "CameraSensor", "ImageTrajectory", "AvskcController"):
        text = text.replace(f'fmu = "{name}"', f'fmu = "{built_fmus[name]}"')
    scenario.write_text(text, encoding="utf-8")
    env = {**os.environ, fmu_cache.ENV: str(tmp_path / "cache")}
    procs = [subprocess.Popen([sys.executable, "-m", "wmr_fmu.cli", "run", str(scenario), "--out",
                               str(tmp_path / f"out{k}"), "--no-plots", "--stop-time", "0.05"],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for k in range(3)]
    for proc in procs:
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
    results = {(tmp_path / f"out{k}" / "result.csv").read_bytes() for k in range(3)}
    assert len(results) == 1
    entries = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert len(entries) == 4 and all(not e.startswith(".") for e in entries), entries


def test_cleaning_old_surplus_and_stale(built_fmus: dict[str, Path], fmu_cache_dir: Path,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    entries = [LoadedFmu(built_fmus[n], "test").unzip_dir for n in ("WmrPlant", "CameraSensor")]
    old = time.time() - (fmu_cache.MAX_AGE_DAYS + 1) * 86400
    os.utime(entries[0] / fmu_cache.MANIFEST, (old, old))
    stale = fmu_cache_dir / ".tmp-0123-1-2"
    stale.mkdir()
    os.utime(stale, (old, old))
    fresh = fmu_cache_dir / ".tmp-4567-1-2"  # a concurrent process's extraction in progress
    fresh.mkdir()
    assert fmu_cache.clean(fmu_cache_dir) == 2
    assert not entries[0].exists() and not stale.exists() and entries[1].is_dir() and fresh.is_dir()
    monkeypatch.setattr(fmu_cache, "MAX_ENTRIES", 1)
    third = LoadedFmu(built_fmus["ImageTrajectory"], "test").unzip_dir  # adding one cleans
    assert third.is_dir() and not entries[1].exists()


def test_cache_off_extracts_into_a_temporary_folder(built_fmus: dict[str, Path],
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(fmu_cache.ENV, "off")
    fmu = LoadedFmu(built_fmus["WmrPlant"], "test")
    d = fmu.unzip_dir
    assert fmu.cache_entry is None and fmu.own_runtime and d.name.startswith("wmr_fmu_fmu_")
    fmu.cleanup()
    assert not d.exists()
