"""The FMI 3.0 variants (``build_all(fmi=3)``): valid, the same ports, the same numbers, the same
FMU state and errors as their FMI 2.0 twins, and isolated from them.

Every FMI 3.0 FMU is driven by FMPy, with our FMI 3.0 runtime as its binary (one test: pythonfmu3's
stock binary); its twin is the FMI 2.0 FMU built from the same slave script.
"""

from __future__ import annotations

import math
import zipfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave, fmi3Error
from fmpy.validation import validate_fmu

from wmr_fmu import fmubuild, fmubuild3
from wmr_fmu.commands.validate import validate_one
from wmr_fmu.fmu_adapter import STATE_MAGIC
from wmr_fmu.model.choices import CHOICES

#: The choices' companions (Integer in FMI 2.0, Enumeration in FMI 3.0).
CHOICE_CODES = {choice.code_name for choice in CHOICES.values()}

#: Start values and time-varying inputs (offset + amplitude·sin(k·t), one k per input) that make
#: every FMU move. The plant runs in dynamic mode with the built-in disturbance and sub-steps,
#: the camera with seeded noise.
START_VALUES: dict[str, dict] = {
    "WmrPlant": {"mode": "dynamic", "substeps": 3, "disturbance_amplitude": 0.5,
                 "mass": 4.0},
    "CameraSensor": {"preset": "upcc", "noise_std": 0.3, "noise_seed": 7, "quantization": 0.5},
    "ImageTrajectory": {"shape": "circle"},
    "AvskcController": {},
    "BaselineController": {},
    "AvsdcController": {"frame_period": 0.01},
}
#: Real inputs with (offset, amplitude); inputs not listed keep their start value.
INPUTS: dict[str, dict[str, tuple[float, float]]] = {
    "WmrPlant": {"force_cmd": (1.0, 2.0), "torque_cmd": (0.0, 0.5), "disturbance_force": (0.0, 0.1)},
    "CameraSensor": {"x_p": (0.5, 0.2), "y_p": (0.2, 0.1)},
    "ImageTrajectory": {},
    "AvskcController": {"u": (290.0, 5.0), "v": (330.0, 3.0), "u_d": (310.0, 1.0),
                        "v_d": (340.0, 1.0), "theta": (0.1, 0.2), "x_b": (0.1, 0.05),
                        "y_b": (0.1, 0.05)},
    "BaselineController": {"u": (290.0, 5.0), "v": (330.0, 3.0), "u_d": (310.0, 1.0),
                           "v_d": (340.0, 1.0)},
    "AvsdcController": {"u": (290.0, 5.0), "v": (330.0, 3.0), "u_d": (310.0, 1.0),
                        "v_d": (340.0, 1.0), "v_measured": (0.01, 0.01),
                        "omega_measured": (0.0, 0.05)},
}
STEP = 0.001
#: A start time other than 0: the FMI 3.0 start time reaches the slave (fmi3EnterInitializationMode).
START = 0.5
STOP = 0.7


def _signals(name: str, step: float, stop: float, start: float = 0.0) -> np.ndarray | None:
    inputs = INPUTS[name]
    if not inputs:
        return None
    time = start + np.arange(round((stop - start) / step) + 1) * step
    signals = np.zeros(len(time), dtype=[("time", np.float64)]
                       + [(n, np.float64) for n in inputs])
    signals["time"] = time
    for k, (port, (offset, amplitude)) in enumerate(inputs.items(), 1):
        signals[port] = offset + amplitude * np.sin(k * 7.0 * time)
    return signals


@pytest.mark.parametrize("name", fmubuild3.FMU_NAMES)
def test_fmpy_validate_finds_no_problems(built_fmus3: dict[str, Path], name: str) -> None:
    """``fmpy validate`` and ``wmr-fmu validate``'s rules (descriptions, units, FMU state), for
    the six co-simulation variants and the Model Exchange plant."""
    assert validate_fmu(str(built_fmus3[name])) == []
    assert validate_one(built_fmus3[name]) == []


def _base_unit(unit) -> tuple | None:
    base = unit.baseUnit
    if base is None:
        return None
    return (tuple(getattr(base, e) for e in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")),
            base.factor, base.offset)


@pytest.mark.parametrize("name", fmubuild.FMU_NAMES)
def test_same_ports_as_the_fmi2_twin(built_fmus: dict[str, Path], built_fmus3: dict[str, Path],
                                     name: str) -> None:
    """Names, value references, types, units (with base units), descriptions, causality,
    variability, initial, min/max, start and output dependencies; plus FMI 3.0's independent
    variable ``time``. The choices' Integer companions are Enumerations (same value reference,
    start, min/max; "as an Enumeration" in the description: ``test_fmus_fmi3_enumerations``)."""
    two = read_model_description(str(built_fmus[name]))
    three = read_model_description(str(built_fmus3[name]))
    assert three.fmiVersion == "3.0" and three.coSimulation is not None
    assert three.description == two.description
    assert three.instantiationToken != two.guid  # another FMU: other sources, other token
    types = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
    by_name3 = {v.name: v for v in three.modelVariables}
    time = by_name3.pop("time")
    assert (time.causality, time.variability, time.unit) == ("independent", "continuous", "s")
    assert [v.name for v in two.modelVariables] == [n for n in by_name3]
    for v2 in two.modelVariables:
        v3 = by_name3[v2.name]
        companion = v2.name in CHOICE_CODES
        assert v3.type == ("Enumeration" if companion else types[v2.type]), v2.name
        for attribute in ("valueReference", "description", "causality", "variability", "initial",
                          "unit", "min", "max", "start"):
            if not (companion and attribute == "description"):
                assert getattr(v3, attribute) == getattr(v2, attribute), (v2.name, attribute)
    units2, units3 = ({u.name: _base_unit(u) for u in md.unitDefinitions} for md in (two, three))
    assert units3 == {**units2, "s": ((0, 0, 1, 0, 0, 0, 0, 0), 1.0, 0.0)}
    deps2 = {u.variable.name: sorted(d.name for d in u.dependencies) for u in two.outputs}
    deps3 = {u.variable.name: sorted(d.name for d in u.dependencies) for u in three.outputs}
    assert deps3 == deps2
    assert [u.variable.name for u in three.initialUnknowns] == [u.variable.name
                                                                for u in two.initialUnknowns]
    assert three.defaultExperiment.stepSize == two.defaultExperiment.stepSize


@pytest.mark.parametrize("name", fmubuild.FMU_NAMES)
def test_outputs_bit_identical_to_the_fmi2_twin(built_fmus: dict[str, Path],
                                                built_fmus3: dict[str, Path], name: str) -> None:
    """FMPy runs both from t = 0.5 s on the same time-varying inputs: every output at every
    communication point is the same double (compared as bytes: -0.0 and NaN patterns
    included)."""
    results = [simulate_fmu(str(fmus[name]), start_time=START, stop_time=STOP,
                            output_interval=STEP, start_values=START_VALUES[name],
                            input=_signals(name, STEP, STOP, START), fmi_type="CoSimulation")
               for fmus in (built_fmus, built_fmus3)]
    two, three = results
    assert two.dtype.names == three.dtype.names and len(two) == len(three) == 201
    moving = 0
    for field in two.dtype.names:
        assert two[field].tobytes() == three[field].tobytes(), field
        moving += two[field].dtype.kind == "f" and bool(np.ptp(two[field]) > 0)
    assert moving >= 3, "the compared outputs should change over the run"


class Fmi3Instance:
    """One FMI 3.0 co-simulation instance in FMPy, with the messages it logged."""

    def __init__(self, fmu: Path, unzip_dir: Path, instance_name: str) -> None:
        self.md = read_model_description(str(fmu))
        self.refs = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        self.slave = FMU3Slave(guid=self.md.instantiationToken, unzipDirectory=str(unzip_dir),
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=instance_name)
        self.slave.instantiate(logMessage=self._log)

    def _log(self, _env: object, status: int, _category: bytes, message: bytes) -> None:
        self.messages.append((status, message.decode()))

    def errors(self) -> list[str]:
        return [m for s, m in self.messages if s >= fmi3Error]

    def initialize(self, **parameters: float) -> None:
        for key, value in parameters.items():
            self.slave.setFloat64([self.refs[key]], [value])
        self.slave.enterInitializationMode(startTime=0.0)
        self.slave.exitInitializationMode()

    def outputs(self) -> list[float]:
        names = [v.name for v in self.md.modelVariables
                 if v.causality == "output" and v.type == "Float64"]
        return self.slave.getFloat64([self.refs[n] for n in names])


@pytest.fixture
def plant3(built_fmus3: dict[str, Path], tmp_path: Path) -> Iterator[Fmi3Instance]:
    fmu = built_fmus3["WmrPlant"]
    instance = Fmi3Instance(fmu, Path(extract(str(fmu), str(tmp_path / "plant"))), "plant")
    yield instance
    instance.slave.freeInstance()


def test_fmu_state_get_set_and_serialise(plant3: Fmi3Instance) -> None:
    """A restored state replays bit-identically; serialised states are the adapter's pickled
    ones (with its header), not pythonfmu3's JSON of the variables."""
    plant = plant3
    vr = plant.refs
    plant.initialize(v_cmd=0.2, omega_cmd=0.3, actuator_time_constant=0.05)
    t, h = 0.0, 0.01
    for _ in range(5):
        plant.slave.doStep(t, h)
        t += h
    saved = plant.slave.getFMUState()
    serialised = bytes(plant.slave.serializeFMUState(saved))
    assert serialised.startswith(STATE_MAGIC)
    first = []
    for k in range(5):
        plant.slave.setFloat64([vr["omega_cmd"]], [0.3 + 0.1 * k])
        plant.slave.doStep(t + k * h, h)
        first.append(plant.outputs())
    for state in (saved, plant.slave.deserializeFMUState(serialised)):
        plant.slave.setFMUState(state)
        plant.slave.setFloat64([vr["omega_cmd"]], [0.3])
        again = []
        for k in range(5):
            plant.slave.setFloat64([vr["omega_cmd"]], [0.3 + 0.1 * k])
            plant.slave.doStep(t + k * h, h)
            again.append(plant.outputs())
        assert again == first
    plant.slave.freeFMUState(saved)
    assert plant.errors() == []


def _status(call, *args) -> int:
    """The FMI status of an FMPy call (FMPy raises on fmi3Error and worse)."""
    try:
        call(*args)
    except FMICallException as exc:
        return exc.status
    return 0


def test_errors_and_the_state_machine_name_fmi3(plant3: Fmi3Instance) -> None:
    """The FMI 2.0 errors and state machine, worded for FMI 3.0 and returned as fmi3Error by our
    runtime: a step before initialisation and any call in the error state are refused naming
    the call and the state, writing an output or the independent variable is an error naming
    it, a NaN input fails fmi3DoStep naming the port."""
    plant, slave = plant3, plant3.slave
    vr = plant.refs
    assert _status(slave.doStep, 0.0, 0.01) == fmi3Error
    assert plant.errors() == [
        "fmi3DoStep at t=0.0 is not allowed in the Instantiated state (call "
        "fmi3EnterInitializationMode first)"]
    cases = [
        ([vr["time"]], "fmi3SetFloat64: 'time' is the independent variable and cannot be set"),
        ([vr["x_b"]], "fmi3SetFloat64: 'x_b' is an output and cannot be set"),
    ]
    for refs, message in cases:
        slave.reset()  # a fresh slave: instantiated
        plant.messages.clear()
        plant.initialize()
        assert _status(slave.setFloat64, refs, [1.0]) == fmi3Error
        assert plant.errors() == [message]
    plant.messages.clear()
    assert _status(slave.doStep, 0.0, 0.01) == fmi3Error
    assert plant.errors() == [
        "fmi3DoStep at t=0.0 is not allowed in the error state (a call returned fmi3Error; "
        "call fmi3Reset or restore a saved FMU state)"]
    slave.reset()
    plant.messages.clear()
    plant.initialize()
    slave.setFloat64([vr["v_cmd"]], [math.nan])
    assert _status(slave.doStep, 0.0, 0.01) == fmi3Error
    assert plant.errors() == ["doStep at t=0.0: input 'v_cmd' is nan; it must be finite"]
    assert slave.getFloat64([vr["time"]]) == [0.0]


def test_stock_pythonfmu3_binary(built_fmus: dict[str, Path], tmp_path: Path) -> None:
    """Built with pythonfmu3's stock binary (as without a C compiler), an FMU still gives the FMI
    2.0 twin's numbers in FMPy, and a failed step is still fmi3Error (the adapter's
    ``Fmi3StepResult``), with the port named."""
    fmu = fmubuild3.build_fmu("WmrPlant", tmp_path / "stock", native_runtime=False)
    assert fmubuild.build_record(fmu)["native_runtime"] is False
    results = [simulate_fmu(str(path), stop_time=0.05, output_interval=STEP,
                            start_values=START_VALUES["WmrPlant"],
                            input=_signals("WmrPlant", STEP, 0.05))
               for path in (built_fmus["WmrPlant"], fmu)]
    assert all(results[0][f].tobytes() == results[1][f].tobytes() for f in results[0].dtype.names)
    plant = Fmi3Instance(fmu, Path(extract(str(fmu), str(tmp_path / "x"))), "stock")
    try:
        plant.initialize()
        plant.slave.setFloat64([plant.refs["omega_cmd"]], [math.inf])
        assert _status(plant.slave.doStep, 0.0, 0.01) == fmi3Error
        assert plant.errors() == ["doStep at t=0.0: input 'omega_cmd' is inf; it must be finite"]
    finally:
        plant.slave.freeInstance()


def test_fmi3_and_fmi2_twins_share_no_code(built_fmus: dict[str, Path],
                                           built_fmus3: dict[str, Path]) -> None:
    """Each FMI 3.0 FMU bundles its own package (``wmr_fmu_<name>_fmi3_<hash>``: adapter with the
    FMI 3.0 flavour only, model, pythonfmu3, bytecode of each); the FMI 2.0 twin has none of it."""
    for name in fmubuild.FMU_NAMES:
        with zipfile.ZipFile(built_fmus3[name]) as archive:
            members = archive.namelist()
            module = archive.read("resources/slavemodule.txt").decode()
            record = fmubuild.build_record(built_fmus3[name])
        package = f"wmr_fmu_{name.lower()}_fmi3_{record['source_hash']}"
        assert module == f"{name.lower()}_fmi3_{record['source_hash']}" and record["fmi"] == 3
        sources = [m for m in members if m.startswith("resources/") and m.endswith(".py")]
        assert f"resources/{package}/fmu_adapter/fmi3.py" in sources
        assert f"resources/{package}/pythonfmu3/fmi3slave.py" in sources
        assert not any(m.endswith("fmi2.py") or "/pythonfmu/" in m for m in members)
        assert all(m.startswith((f"resources/{package}/", f"resources/{module}.py"))
                   for m in sources)
        pycs = {m for m in members if m.endswith(".pyc")}
        assert len(pycs) == len(sources)
        with zipfile.ZipFile(built_fmus[name]) as archive:
            assert not any("fmi3" in m for m in archive.namelist())


def test_ensure_built_keeps_a_current_fmi3_fmu(built_fmus3: dict[str, Path]) -> None:
    fmu = built_fmus3["ImageTrajectory"]
    before = fmu.stat().st_mtime_ns
    assert fmubuild.ensure_built("ImageTrajectory", fmu.parent, fmi=3) == fmu
    assert fmu.stat().st_mtime_ns == before
