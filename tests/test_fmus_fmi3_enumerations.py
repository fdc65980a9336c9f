"""The choices' companions as FMI 3.0 Enumerations (issue 16, "Enumeration (FMI 3)").

In the FMI 3.0 variants every choice's companion ``<name>_code`` is an ``Enumeration`` of an
``EnumerationType`` named by :attr:`wmr_fmu.model.choices.Choice.type_name` (``CameraPreset`` ...)
with the items ``use_<name>`` = 0 and the choice's items 1..n; same value reference, start 0 and
min/max as the FMI 2.0 Integer. Set and read through ``fmi3SetInt64``/``fmi3GetInt64`` (FMPy and
our FMI 3.0 runtime, which is the binary FMPy loads here):

1. the modelDescription says so (checked against the table and, for the camera, spelt out);
2. FMPy's ``simulate_fmu`` with ``start_values={"<name>_code": k}`` runs exactly (bit for bit)
   what the FMI 2.0 twin runs with the Integer code k and what the FMI 3.0 FMU runs with the
   String/Boolean of item k, for every item of every choice;
3. a value that is no item is fmi3Error of ``fmi3ExitInitializationMode`` naming the parameter (as
   in FMI 2.0), and Int32 calls on an Enumeration / Int64 calls on an Int32 are fmi3Error naming
   the value reference.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave, fmi3Error

from wmr_fmu.model.choices import CHOICES

#: FMU → its choices (as the slave scripts declare them).
FMU_CHOICES: dict[str, tuple[str, ...]] = {
    "CameraSensor": ("preset",),
    "WmrPlant": ("mode",),
    "ImageTrajectory": ("shape",),
    "AvsdcController": ("velocity_estimator", "phi_d_bounded"),
    "AvskcController": (),
    "BaselineController": (),
}
FMU_OF = {name: fmu for fmu, names in FMU_CHOICES.items() for name in names}
#: Constant inputs (set as start values) that make each FMU's outputs depend on its choice.
INPUTS: dict[str, dict[str, float]] = {
    "WmrPlant": {"v_cmd": 0.2, "omega_cmd": 0.5, "force_cmd": 3.0, "torque_cmd": 1.0},
    "CameraSensor": {"x_p": 0.5, "y_p": 0.2},
    "ImageTrajectory": {},
    "AvsdcController": {"u": 300.0, "v": 330.0, "u_d": 310.0, "v_d": 340.0, "x_b": 0.1,
                        "y_b": 0.1, "v_measured": 0.1, "omega_measured": 0.2},
}


@pytest.mark.parametrize("fmu_name", list(FMU_CHOICES))
def test_companions_are_enumerations_of_the_choice_types(
    fmu_name: str, built_fmus: dict[str, Path], built_fmus3: dict[str, Path]
) -> None:
    two = {v.name: v for v in read_model_description(str(built_fmus[fmu_name])).modelVariables}
    md3 = read_model_description(str(built_fmus3[fmu_name]))
    three = {v.name: v for v in md3.modelVariables}
    choices = [CHOICES[name] for name in FMU_CHOICES[fmu_name]]
    assert [t.name for t in md3.typeDefinitions] == [c.type_name for c in choices]
    assert [v.name for v in three.values() if v.type == "Enumeration"] == [c.code_name
                                                                           for c in choices]
    for choice in choices:
        var, integer = three[choice.code_name], two[choice.code_name]
        assert (var.causality, var.variability, var.start, var.min, var.max) == (
            "parameter", "fixed", "0", "0", str(len(choice.items)))
        assert var.valueReference == integer.valueReference  # the FMI 2.0 Integer's
        assert (var.start, var.min, var.max) == (integer.start, integer.min, integer.max)
        assert var.description == choice.code_description("Enumeration")
        assert var.description.replace("an Enumeration", "an Integer") == integer.description
        declared = var.declaredType
        assert declared.name == choice.type_name and declared.description == choice.description
        items = [(item.name, int(item.value), item.description) for item in declared.items]
        assert items == list(choice.enumeration_items())
        assert items[0][:2] == (f"use_{choice.name}", 0)
        assert [name for name, _, _ in items[1:]] == list(choice.names)
        assert three[choice.name].type == choice.kind  # the String/Boolean stays as it was
    if fmu_name == "CameraSensor":  # spelt out: what docs/interop.md promises host authors
        declared = three["preset_code"].declaredType
        assert declared.name == "CameraPreset"
        assert [(i.name, i.value) for i in declared.items] == [
            ("use_preset", "0"), ("pcc", "1"), ("upcc", "2"), ("custom", "3")]


def _simulate(fmu: Path, start_values: dict) -> np.ndarray:
    return simulate_fmu(str(fmu), stop_time=0.003, output_interval=0.001,
                        start_values=start_values, fmi_type="CoSimulation")


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Every recorded column the same bytes (doubles bit for bit)."""
    return a.dtype.names == b.dtype.names and all(a[f].tobytes() == b[f].tobytes()
                                                  for f in a.dtype.names)


@pytest.mark.parametrize("name", list(CHOICES))
def test_each_item_runs_what_the_fmi2_code_and_the_value_run(
    name: str, built_fmus: dict[str, Path], built_fmus3: dict[str, Path]
) -> None:
    """FMPy sets the Enumeration by its value (``start_values={"preset_code": 2}``; FMPy takes no
    item names): the same outputs as the FMI 2.0 Integer code and as the String/Boolean."""
    fmu_name, choice = FMU_OF[name], CHOICES[name]
    runs = {}
    for code, item in enumerate(choice.names, 1):
        extra = dict(INPUTS[fmu_name])
        if item == "custom":  # a pose that the presets ignore
            extra["yaw"] = 0.1
        if name == "phi_d_bounded" and item == "true":  # a box of one point: φ̂_d cannot move
            starts = {v.name: float(v.start) for v in
                      read_model_description(str(built_fmus3[fmu_name])).modelVariables
                      if v.name.startswith("phi_d_initial_")}
            for i in range(1, 6):
                extra[f"phi_d_lower_{i}"] = extra[f"phi_d_upper_{i}"] = starts[f"phi_d_initial_{i}"]
        by_enumeration = _simulate(built_fmus3[fmu_name], {choice.code_name: code, **extra})
        by_integer = _simulate(built_fmus[fmu_name], {choice.code_name: code, **extra})
        by_value = _simulate(built_fmus3[fmu_name], {name: choice.value_of(code), **extra})
        assert _same(by_enumeration, by_integer), (name, item)
        assert _same(by_enumeration, by_value), (name, item)
        if item != choice.default:  # the item matters: the default runs something else
            default = _simulate(built_fmus3[fmu_name], extra)
            assert not _same(by_enumeration, default), (name, item)
        runs[item] = by_enumeration
    assert len(runs) == len(choice.items)


class Instance:
    """One FMI 3.0 co-simulation instance in FMPy with the messages it logged."""

    def __init__(self, fmu: Path, unzip_dir: Path) -> None:
        self.md = read_model_description(str(fmu))
        self.refs = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        self.slave = FMU3Slave(guid=self.md.instantiationToken, unzipDirectory=str(unzip_dir),
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName="enumerations")
        self.slave.instantiate(logMessage=self._log)

    def _log(self, _env: object, status: int, _category: bytes, message: bytes) -> None:
        self.messages.append((status, message.decode()))

    def errors(self) -> list[str]:
        return [m for s, m in self.messages if s >= fmi3Error]

    def fresh(self) -> None:
        """fmi3Reset: an instantiated slave, no messages."""
        self.slave.reset()
        self.messages.clear()


def _status(call, *args) -> int:
    """The FMI status of an FMPy call (FMPy raises on fmi3Error and worse)."""
    try:
        call(*args)
    except FMICallException as exc:
        return exc.status
    return 0


@pytest.fixture
def camera3(built_fmus3: dict[str, Path], tmp_path: Path) -> Iterator[Instance]:
    fmu = built_fmus3["CameraSensor"]
    instance = Instance(fmu, Path(extract(str(fmu), str(tmp_path / "camera"))))
    yield instance
    instance.slave.freeInstance()


def test_int64_sets_and_reads_the_code_and_errors_name_the_parameter(camera3: Instance) -> None:
    camera, slave = camera3, camera3.slave
    code, seed = camera.refs["preset_code"], camera.refs["noise_seed"]
    u = camera.refs["u"]
    assert slave.getInt64([code]) == [0]
    slave.setInt64([code], [2])
    slave.enterInitializationMode(startTime=0.0)
    assert slave.getInt64([code]) == [2]
    slave.exitInitializationMode()
    assert camera.errors() == []
    upcc_u = slave.getFloat64([u])
    assert _status(slave.setInt64, [code], [1]) == fmi3Error  # a fixed parameter
    assert camera.errors() == ["fmi3SetInt64: parameter 'preset_code' is fixed after "
                               "initialization"]

    camera.fresh()  # the String gives the same camera
    slave.setString([camera.refs["preset"]], ["upcc"])
    slave.enterInitializationMode(startTime=0.0)
    slave.exitInitializationMode()
    assert slave.getFloat64([u]) == upcc_u and slave.getInt64([code]) == [0]

    camera.fresh()  # a value that is no item: fmi3Error at the end of initialisation
    slave.setInt64([code], [4])
    slave.enterInitializationMode(startTime=0.0)
    assert _status(slave.exitInitializationMode) == fmi3Error
    assert camera.errors() == [
        "initialization failed: invalid value: preset_code must be 0 (use preset) or 1..3 "
        "(1 = pcc, 2 = upcc, 3 = custom), got 4"]

    camera.fresh()  # the Enumeration and the String disagree
    slave.setString([camera.refs["preset"]], ["custom"])
    slave.setInt64([code], [2])
    slave.enterInitializationMode(startTime=0.0)
    assert _status(slave.exitInitializationMode) == fmi3Error
    assert camera.errors() == [
        "initialization failed: invalid value: preset = 'custom' and preset_code = 2 ('upcc') "
        "disagree: set one of them (or both to the same value)"]

    wrong_calls = [
        (slave.setInt32, [code], [2],
         f"fmi3SetInt32: value reference {code} is the Enumeration 'preset_code': use "
         "fmi3SetInt64"),
        (slave.getInt32, [code], None,
         f"fmi3GetInt32: value reference {code} is the Enumeration 'preset_code': use "
         "fmi3GetInt64"),
        (slave.setInt64, [seed], [7],
         f"fmi3SetInt64: value reference {seed} is not an Int64 or Enumeration variable"),
        (slave.getInt64, [seed, code], None,
         f"fmi3GetInt64: value reference {seed} is not an Int64 or Enumeration variable"),
    ]
    for call, refs, values, message in wrong_calls:
        camera.fresh()
        assert _status(call, refs, *([values] if values is not None else [])) == fmi3Error
        assert camera.errors() == [message]
    camera.fresh()
    slave.setInt32([seed], [7])  # the Int32 next to it is still an Int32
    assert slave.getInt32([seed]) == [7] and camera.errors() == []

    camera.fresh()  # a refused Int64 call names fmi3SetInt64, not the Int32 call
    slave.enterInitializationMode(startTime=0.0)
    slave.exitInitializationMode()
    slave.terminate()
    assert _status(slave.setInt64, [code], [2]) == fmi3Error
    assert camera.errors() == ["fmi3SetInt64 is not allowed in the Terminated state (call "
                               "fmi3Reset to simulate again)"]


def test_cli_info_and_validate_show_the_enumerations(built_fmus3: dict[str, Path],
                                                     capsys: pytest.CaptureFixture) -> None:
    """``wmr-fmu info`` names an Enumeration's type (and reads the Model Exchange plant, which has
    no co-simulation interface); ``wmr-fmu validate`` finds no problems in the FMI 3.0 FMUs."""
    from wmr_fmu.cli import main

    for fmu_name, type_names in (("CameraSensor", ["CameraPreset"]), ("WmrPlantME", ["PlantMode"]),
                                 ("AvsdcController", ["VelocityEstimator", "PhiDBounded"])):
        assert main(["info", str(built_fmus3[fmu_name])]) == 0
        lines = capsys.readouterr().out.splitlines()
        kind = "model exchange" if fmu_name == "WmrPlantME" else "co-simulation"
        assert lines[2].startswith(f"FMI 3.0 {kind}, modelIdentifier {fmu_name}")
        rows = {line.split()[0]: line.split() for line in lines[8:]}
        for type_name, choice in zip(type_names, FMU_CHOICES[fmu_name.removesuffix("ME")],
                                     strict=True):
            assert rows[f"{choice}_code"][:6] == [f"{choice}_code", "Enumeration", type_name,
                                                 "parameter", "fixed", "0"]
    assert main(["validate", *map(str, built_fmus3.values())]) == 0
    assert capsys.readouterr().out.count("no problems found") == len(built_fmus3)
