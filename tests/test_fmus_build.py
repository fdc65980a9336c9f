"""Build, metadata and command-line tools of the FMUs."""

from __future__ import annotations

import json
import os
import re
import shutil
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from wmr_fmu import fmubuild
from wmr_fmu.cli import main
from wmr_fmu.commands.validate import validate_one


def test_all_fmus_are_built(built_fmus: dict[str, Path]) -> None:
    assert tuple(built_fmus) == fmubuild.FMU_NAMES
    for name, path in built_fmus.items():
        assert path.name == f"{name}.fmu" and path.is_file()
        record = fmubuild.build_record(path)
        assert record is not None and record["name"] == name
        assert record["source_hash"] == fmubuild.source_hash(fmubuild.slave_script(name))
        assert record["native_runtime"] is True


@pytest.mark.parametrize("name", fmubuild.FMU_NAMES)
def test_fmu_validates_without_problems(built_fmus: dict[str, Path], name: str) -> None:
    assert validate_one(built_fmus[name]) == []


@pytest.mark.parametrize("name", fmubuild.FMU_NAMES)
def test_metadata_units_descriptions_and_structure(built_fmus: dict[str, Path], name: str) -> None:
    md = read_model_description(str(built_fmus[name]))
    assert md.description and md.coSimulation.canGetAndSetFMUstate
    assert md.coSimulation.canSerializeFMUstate
    assert md.guid.startswith("{")
    unit_names = {u.name for u in md.unitDefinitions}
    for var in md.modelVariables:
        assert var.description, var.name
        if var.type == "Real":
            assert var.unit in unit_names, var.name
        if var.type == "Integer":
            assert var.variability != "continuous", var.name
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert [u.variable for u in md.initialUnknowns] == outputs
    assert all(v.initial == "calculated" for v in outputs)


def test_physical_bounds_and_dependencies(built_fmus: dict[str, Path]) -> None:
    plant = read_model_description(str(built_fmus["WmrPlant"]))
    by_name = {v.name: v for v in plant.modelVariables}
    assert by_name["mass"].unit == "kg" and float(by_name["mass"].min) == 0.0
    assert by_name["torque_cmd"].unit == "N.m"
    assert by_name["substeps"].min == "1"
    # The plant's outputs are state only; the camera's depend on its inputs.
    assert all(u.dependencies == [] for u in plant.outputs)
    camera = read_model_description(str(built_fmus["CameraSensor"]))
    inputs = [v for v in camera.modelVariables if v.causality == "input"]
    assert all(u.dependencies == inputs for u in camera.outputs)


def test_bundle_is_self_contained_and_uniquely_named(built_fmus: dict[str, Path]) -> None:
    with zipfile.ZipFile(built_fmus["AvskcController"]) as archive:
        names = archive.namelist()
        record = json.loads(archive.read("resources/wmr_fmu_build.json"))
        module = archive.read("resources/slavemodule.txt").decode().strip()
        source = archive.read(f"resources/{module}.py").decode()
        assert archive.read("resources/requirements.txt").decode().startswith("# none")
    package = record["package"]
    assert module == record["module"] and module.endswith(record["source_hash"])
    adapter = [f"fmu_adapter/{m}.py" for m in ("__init__", "ports", "slave", "state")]
    for part in ("model/avskc.py", *adapter, "fmu_contract.py", "pythonfmu/fmi2slave.py"):
        assert f"resources/{package}/{part}" in names
    assert "resources/pythonfmu/__init__.py" not in names
    assert "from wmr_fmu." not in source and "from pythonfmu " not in source
    assert f"from {package}.fmu_contract import KinematicController" in source
    with zipfile.ZipFile(built_fmus["AvskcController"]) as archive:
        for part in (*adapter, "fmu_contract.py"):  # the bundle imports its own pythonfmu
            bundled = archive.read(f"resources/{package}/{part}").decode()
            assert not re.search(r"^\s*(from|import) (pythonfmu|wmr_fmu)\b", bundled, re.M), part
    assert "binaries/linux64/pythonfmu-export.so" not in names  # our runtime replaces it
    assert fmubuild.RUNTIME_MANIFEST in names


def test_ensure_built_reuses_and_rebuilds(built_fmus: dict[str, Path], tmp_path: Path) -> None:
    target = tmp_path / "ImageTrajectory.fmu"
    shutil.copy2(built_fmus["ImageTrajectory"], target)
    os.utime(target, (1_000_000, 1_000_000))
    assert fmubuild.ensure_built("ImageTrajectory", tmp_path) == target
    assert target.stat().st_mtime == 1_000_000  # up to date: not rebuilt
    # An FMU built from other sources (its record's hash differs) is rebuilt.
    stale = tmp_path / "stale.fmu"
    with zipfile.ZipFile(target) as src, zipfile.ZipFile(stale, "w") as dst:
        for info in src.infolist():
            data = src.read(info.filename)
            if info.filename == "resources/wmr_fmu_build.json":
                data = data.replace(fmubuild.build_record(target)["source_hash"].encode(), b"old")
            dst.writestr(info, data)
    stale.replace(target)
    assert fmubuild.build_record(target)["source_hash"] == "old"
    fmubuild.ensure_built("ImageTrajectory", tmp_path)
    assert fmubuild.build_record(target)["source_hash"] == fmubuild.source_hash(
        fmubuild.slave_script("ImageTrajectory")
    )


def test_cli_validate_and_info(built_fmus: dict[str, Path], capsys: pytest.CaptureFixture) -> None:
    build_dir = built_fmus["WmrPlant"].parent
    assert main(["validate", "--dir", str(build_dir)]) == 0
    out = capsys.readouterr().out
    assert out.count("no problems found") == len(fmubuild.FMU_NAMES)
    assert main(["info", str(built_fmus["WmrPlant"])]) == 0
    out = capsys.readouterr().out
    header = out.splitlines()[6].split()
    assert header == ["name", "type", "causality", "variability", "unit", "start", "description"]
    md = read_model_description(str(built_fmus["WmrPlant"]))
    table = {line.split()[0]: line.split() for line in out.splitlines()[8:]}
    assert set(table) == {v.name for v in md.modelVariables}
    assert table["mass"][:6] == ["mass", "Real", "parameter", "fixed", "kg", "10.0"]
    assert table["x_b"][:5] == ["x_b", "Real", "output", "continuous", "m"]


def test_cli_rejects_unknown_fmu(capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    assert main(["build", "--out", str(tmp_path), "NoSuchFmu"]) == 2
    assert "unknown FMU 'NoSuchFmu'" in capsys.readouterr().err
    assert main(["info", str(tmp_path / "missing.fmu")]) == 2


def test_model_description_is_well_formed_xml(built_fmus: dict[str, Path]) -> None:
    with zipfile.ZipFile(built_fmus["CameraSensor"]) as archive:
        root = ET.fromstring(archive.read("modelDescription.xml"))
    tags = [child.tag for child in root]
    assert tags.index("CoSimulation") < tags.index("UnitDefinitions") < tags.index("ModelVariables")


NUMPY_FREE_RUN = """
import importlib
import inspect
import sys
from importlib.abc import MetaPathFinder


class NoNumpy(MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name in ("numpy", "wmr_fmu") or name.startswith(("numpy.", "wmr_fmu.")):
            raise ImportError(f"{name} is blocked: the FMU must run on the standard library")
        return None


sys.meta_path.insert(0, NoNumpy())
resources = sys.argv[1]
sys.path.insert(0, resources)
module = importlib.import_module(open(resources + "/slavemodule.txt").read().strip())
slave_classes = [c for _, c in inspect.getmembers(module, inspect.isclass)
                 if c.__module__ == module.__name__]
slave = slave_classes[0](instance_name="numpy_free", resources=resources)
slave.setup_experiment(0.0, None, None)
slave.enter_initialization_mode()
slave.exit_initialization_mode()
for k in range(3):
    assert slave.do_step(0.01 * k, 0.01) is not False
assert "numpy" not in sys.modules
print("ran", module.__name__)
"""


def test_fmus_run_on_the_standard_library_alone(built_fmus: dict[str, Path], tmp_path: Path) -> None:
    """The bundled code never imports numpy: a non-Python host needs only a Python, and no numpy
    finaliser (libgfortran's, seen to corrupt the heap at a C host's exit) is ever loaded."""
    import subprocess
    import sys

    script = tmp_path / "numpy_free.py"
    script.write_text(NUMPY_FREE_RUN)
    for name, path in built_fmus.items():
        unzip = tmp_path / name
        with zipfile.ZipFile(path) as archive:
            archive.extractall(unzip)
        done = subprocess.run([sys.executable, str(script), str(unzip / "resources")],
                              capture_output=True, text=True, timeout=60, check=False)
        assert done.returncode == 0, f"{name}: {done.stderr[-2000:]}"
        assert done.stdout.startswith("ran "), name


def test_real_start_values_are_exact(built_fmus: dict[str, Path]) -> None:
    """modelDescription.xml holds each Real start as the very double the FMU starts from
    (pythonfmu writes 16 significant digits: 19.2 for 19.200000000000003, one ulp off)."""
    md = read_model_description(str(built_fmus["BaselineController"]))
    starts = {v.name: v.start for v in md.modelVariables if v.type == "Real" and v.start}
    assert starts["phi_a_initial_3"] == repr(0.8 * 24.000000000000004) == "19.200000000000003"
