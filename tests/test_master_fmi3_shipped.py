"""Every shipped scenario with the FMI 3.0 variants of our FMUs (``wmr-fmu build --fmi 3``, run
through FMPy's FMU3Slave) gives the FMI 2.0 ``result.csv`` bit for bit — the recorded SHA-256s
of ``tests/data/shipped_results.json`` — and so does a mixed system: each scenario with every
other instance (in file order) FMI 3.0 and the rest FMI 2.0 (the first instance FMI 3.0 in every
other scenario, FMI 2.0 in the rest)."""

from __future__ import annotations

import hashlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from interop_support import SCENARIOS
from test_shipped_results import RECORDED

from wmr_fmu.master import run_scenario
from wmr_fmu.scenario import Scenario, load_scenario, with_overrides


def shipped(name: str) -> Scenario:
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    if float(scenario.stop_time) != RECORDED[name]["stop_time"]:
        scenario = with_overrides(scenario, stop_time=repr(RECORDED[name]["stop_time"]))
    return scenario


def check(scenario: Scenario, name: str, built: dict[str, Path], built3: dict[str, Path],
          out: Path) -> dict:
    asked: list[tuple[str, int]] = []

    def resolve(fmu: str, fmi: int = 2) -> Path:
        asked.append((fmu, fmi))
        return (built3 if fmi == 3 else built)[fmu]

    result = run_scenario(scenario, out, resolve_fmu=resolve, progress=False)
    assert result.meta["status"] == "ok", result.meta
    data = result.csv_path.read_bytes()
    expected = RECORDED[name]
    assert data.count(b"\n") - 1 == expected["rows"]
    assert hashlib.sha256(data).hexdigest() == expected["sha256"]
    assert {fmi for _, fmi in asked} == {scenario.fmi_of(n) for n in scenario.instances}
    return result.meta


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_fmi3_variants_give_the_recorded_bytes(name: str, built_fmus: dict[str, Path],
                                               built_fmus3: dict[str, Path],
                                               tmp_path: Path) -> None:
    scenario = replace(shipped(name), fmi=3)  # wmr-fmu run --fmi 3
    check(scenario, name, built_fmus, built_fmus3, tmp_path)


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_mixed_fmi2_fmi3_gives_the_recorded_bytes(name: str, built_fmus: dict[str, Path],
                                                  built_fmus3: dict[str, Path],
                                                  tmp_path: Path) -> None:
    scenario = shipped(name)
    first = 3 if sorted(RECORDED).index(name) % 2 == 0 else 2  # both patterns, half each
    versions = {n: (first if k % 2 == 0 else 5 - first)
                for k, n in enumerate(scenario.instances)}
    scenario = replace(scenario, instances={n: replace(s, fmi=versions[n])
                                            for n, s in scenario.instances.items()})
    check(scenario, name, built_fmus, built_fmus3, tmp_path)


def test_export_ssp_with_fmi3_components(built_fmus: dict[str, Path],
                                         built_fmus3: dict[str, Path], tmp_path: Path) -> None:
    """``export-ssp --fmi 3``: the archive carries the FMI 3.0 variants; our SSP import runs
    them to the bytes of the FMI 2.0 run."""
    import zipfile

    from wmr_fmu.archive_safety import read_model_description
    from wmr_fmu.ssp import export_ssp, load_ssp

    def resolve(fmu: str, fmi: int = 2) -> Path:
        return (built_fmus3 if fmi == 3 else built_fmus)[fmu]

    scenario = with_overrides(load_scenario(SCENARIOS / "upcc.toml"), stop_time="1.0")
    direct = run_scenario(scenario, tmp_path / "fmi2", resolve_fmu=resolve, progress=False)
    ssp = export_ssp(replace(scenario, fmi=3), tmp_path / "upcc3.ssp", resolve_fmu=resolve)
    with zipfile.ZipFile(ssp) as zf:
        members = [n for n in zf.namelist() if n.startswith("resources/") and n.endswith(".fmu")]
        assert len(members) == 4
        for member in members:
            (tmp_path / member).parent.mkdir(parents=True, exist_ok=True)
            (tmp_path / member).write_bytes(zf.read(member))
            assert read_model_description(tmp_path / member).fmiVersion == "3.0"
    imported = load_ssp(ssp, extract_dir=tmp_path / "x")
    again = run_scenario(imported, tmp_path / "ssp", progress=False)
    assert {i["fmi"] for i in again.meta["instances"].values()} == {3}
    assert again.csv_path.read_bytes() == direct.csv_path.read_bytes()


def test_cli_fmi3(tmp_path: Path) -> None:
    """``wmr-fmu run --fmi 3`` and ``export-ssp --fmi 3`` (our FMUs by name, built when missing
    into the build folder's ``fmi3/``); the SSP runs to the same bytes."""
    import json
    import subprocess
    import sys

    def cli(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "wmr_fmu.cli", *args], capture_output=True,
                              text=True, timeout=300, check=False)

    done = cli("run", "upcc", "--fmi", "3", "--stop-time", "0.2", "--no-plots", "--no-progress",
               "--out", str(tmp_path / "run"))
    assert done.returncode == 0, done.stderr
    meta = json.loads((tmp_path / "run" / "meta.json").read_text(encoding="utf-8"))
    assert {i["fmi"] for i in meta["instances"].values()} == {3}
    done = cli("export-ssp", "upcc", "--fmi", "3", "--stop-time", "0.2", "-o",
               str(tmp_path / "upcc.ssp"))
    assert done.returncode == 0, done.stderr
    done = cli("run", str(tmp_path / "upcc.ssp"), "--no-plots", "--no-progress", "--out",
               str(tmp_path / "ssp"))
    assert done.returncode == 0, done.stderr
    assert ((tmp_path / "ssp" / "result.csv").read_bytes()
            == (tmp_path / "run" / "result.csv").read_bytes())
    done = cli("run", "upcc", "--fmi", "4")
    assert done.returncode == 2 and "--fmi: invalid choice: 4" in done.stderr


@pytest.mark.parametrize("name", ["upcc", "tlc", "avsdc-100hz"])
def test_model_exchange_plant_reproduces_the_cs_plant(name: str, built_fmus: dict[str, Path],
                                                      built_fmus3: dict[str, Path],
                                                      tmp_path: Path) -> None:
    """A shipped scenario (2 s) with the plant replaced by ``WmrPlantME`` (FMI 3.0 model
    exchange, derivatives = PlantModel.derivative), integrated by the master's RK4 with
    ``solver_steps`` = the CS plant's ``substeps``, against the FMI 2.0 CS plant: every column
    the same bit for bit — in ideal kinematic mode (upcc) except the first row of ``plant.v`` and
    ``plant.omega``, where the ME plant shows the command it is given at t = 0 and the CS plant
    v0, ω0 (it shows a command only once it has stepped with it).

    WmrPlantME declares its outputs on the states, and ``v``, ``omega`` also on ``v_cmd``,
    ``omega_cmd`` (ideal kinematic mode passes them through): as those outputs feed nothing,
    the derived Gauss–Seidel order is the CS plant's."""
    from wmr_fmu.master.recorder import MemoryRecorder

    me_fmu = built_fmus3["WmrPlantME"]
    scenario = with_overrides(load_scenario(SCENARIOS / f"{name}.toml"), stop_time="2.0")
    plant = scenario.instances["plant"]
    parameters = {k: v for k, v in plant.parameters.items() if k != "substeps"}
    me = replace(scenario, instances={**scenario.instances, "plant": replace(
        plant, fmu=str(me_fmu), parameters=parameters, given=None,
        solver_steps=int(plant.parameters.get("substeps", 1)))})
    cs_rows, me_rows = MemoryRecorder(), MemoryRecorder()
    run_scenario(scenario, None, resolve_fmu=lambda n: built_fmus[n], progress=False,
                 observers=[cs_rows])
    result = run_scenario(me, None, resolve_fmu=lambda n: built_fmus[n], progress=False,
                          observers=[me_rows])
    assert (result.meta["instances"]["plant"]["fmi"],
            result.meta["instances"]["plant"]["interface"]) == (3, "me")
    a, b = cs_rows.series(), me_rows.series()
    assert sorted(a) == sorted(b)
    ideal_kinematic = plant.parameters.get("mode", "kinematic") == "kinematic" and not float(
        plant.parameters.get("actuator_time_constant", 0.0))
    for column in a:
        if ideal_kinematic and column in ("plant.v", "plant.omega"):
            command = b["controller.v_cmd" if column == "plant.v" else "controller.omega_cmd"]
            assert b[column][0] == command[0] and a[column][0] == 0.0
            assert np.array_equal(a[column][1:], b[column][1:]), column
        else:
            assert np.array_equal(a[column], b[column]), column
    assert b["plant.x_b"][-1] != b["plant.x_b"][0]


def test_fmi3_only_fmu_by_name(tmp_path: Path) -> None:
    """``fmu = "WmrPlantME"`` (ours, FMI 3.0 only) resolves to its FMI 3.0 build without an
    ``fmi`` key; with ``fmi = 2`` it is refused in one line."""
    from wmr_fmu.errors import WmrFmuError
    from wmr_fmu.master import load_system

    text = """stop_time = 0.1
output_interval = 0.01
[instances.plant]
fmu = "WmrPlantME"
step = 0.005
solver_steps = 5
"""
    p = tmp_path / "me.toml"
    p.write_text(text, encoding="utf-8")
    system = load_system(load_scenario(p))
    try:
        fmu = system.instance_fmu["plant"]
        assert (fmu.fmi_version, fmu.interface) == (3, "me")
    finally:
        system.cleanup()
    p.write_text(text + "fmi = 2\n", encoding="utf-8")
    with pytest.raises(WmrFmuError, match=r"instances\.plant\.fmu: FMU 'WmrPlantME' exists only "
                                          r"as FMI 3\.0 \(fmi = 3\)"):
        load_system(load_scenario(p))
