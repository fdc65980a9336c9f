"""``WmrPlantME``, the plant as an FMI 3.0 Model Exchange FMU, integrated by FMPy's own solver.

Tolerance of the comparison with the co-simulation plant: FMPy's CVode at relative tolerance
1e-10 against the CS plant's classical RK4 at h = 1e-4 s (communication step 1e-3 s, 10
sub-steps). RK4's global error, O(h⁴) ≈ 1e-16 here, is far below CVode's, so the difference is
CVode's error; it grows about linearly with CVode's tolerance (measured on the dynamic case:
1.5e-5 at 1e-6, 6.6e-7 at 1e-8, 1.1e-8 at 1e-10 — about 100 × the tolerance over the 2 s
run). Bound: 1e-7 in the states' units (m, rad, m/s, rad/s; values of order 1), ten times the
measured 1.1e-8; and the 1e-6 run must be more than 100 times worse, so the agreement is the
integration's, not a coincidence.
"""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Model, fmi3Error
from fmpy.validation import validate_fmu

from wmr_fmu.model.robot import ActuatorLimits, PlantModel, RobotParameters, SinusoidalDisturbance

STATES = ("x_b", "y_b", "theta", "v", "omega")
TOLERANCE = 1e-7
CASES = {
    "dynamic": {"mode": "dynamic", "force_cmd": 1.0, "torque_cmd": 0.2, "disturbance_force": 0.3,
                "disturbance_amplitude": 3.0, "disturbance_rate": 2.0, "max_torque": 0.15,
                "v0": 0.1, "omega0": -0.2},
    "kinematic-lag": {"mode": "kinematic", "v_cmd": 0.3, "omega_cmd": -0.4,
                      "actuator_time_constant": 0.2, "theta0": 0.5},
    "kinematic-ideal": {"mode": "kinematic", "v_cmd": 0.3, "omega_cmd": 0.8,
                        "max_angular_velocity": 0.5},
}


def _run(fmu: Path, parameters: dict, tolerance: float | None = None) -> np.ndarray:
    """The ME FMU with CVode at ``tolerance``, or (None) the CS plant with 10 RK4 sub-steps."""
    options: dict = {"start_values": {**parameters, "substeps": 10}}
    if tolerance is not None:
        options = {"start_values": parameters, "relative_tolerance": tolerance}
    return simulate_fmu(str(fmu), stop_time=2.0, output_interval=0.001,
                        output=[*STATES, "x_p", "y_p"], **options)


def test_fmpy_validate_finds_no_problems(built_fmus3: dict[str, Path]) -> None:
    assert validate_fmu(str(built_fmus3["WmrPlantME"])) == []
    md = read_model_description(str(built_fmus3["WmrPlantME"]))
    assert md.modelExchange is not None and md.coSimulation is None
    assert [d.variable.name for d in md.derivatives] == [f"der(state_{s})" for s in STATES]


@pytest.mark.parametrize("case", CASES)
def test_model_exchange_agrees_with_the_cs_plant(built_fmus3: dict[str, Path], case: str) -> None:
    parameters = CASES[case]
    me = _run(built_fmus3["WmrPlantME"], parameters, tolerance=1e-10)
    cs = _run(built_fmus3["WmrPlant"], parameters)
    assert len(me) == len(cs) == 2001
    np.testing.assert_array_equal(me["time"], cs["time"])
    # the ideal kinematic CS plant shows v0, ω0 until its first step; ME the command at once
    first = 1 if case == "kinematic-ideal" else 0
    worst = max(float(np.max(np.abs(me[n][first:] - cs[n][first:]))) for n in (*STATES, "x_p"))
    assert worst <= TOLERANCE, worst
    assert np.ptp(cs["theta"]) > 0.1 and np.ptp(cs["x_b"]) > 0.01  # it moves
    if case == "kinematic-ideal":
        assert np.all(me["omega"] == 0.5)  # the saturated command
    if case == "dynamic":
        coarse = _run(built_fmus3["WmrPlantME"], parameters, tolerance=1e-6)
        worse = max(float(np.max(np.abs(coarse[n] - cs[n]))) for n in STATES)
        assert worse > 100.0 * worst, (worse, worst)


@pytest.fixture
def plant_me(built_fmus3: dict[str, Path], tmp_path: Path):
    fmu = built_fmus3["WmrPlantME"]
    md = read_model_description(str(fmu))
    model = FMU3Model(guid=md.instantiationToken, modelIdentifier="WmrPlantME",
                      unzipDirectory=extract(str(fmu), str(tmp_path / "me")), instanceName="me")
    messages: list[str] = []
    model.instantiate(logMessage=lambda _e, status, _c, text: messages.append(text.decode())
                      if status >= fmi3Error else None)
    model.refs = {v.name: v.valueReference for v in md.modelVariables}  # type: ignore[attr-defined]
    model.messages = messages  # type: ignore[attr-defined]
    yield model
    model.freeInstance()


def test_derivatives_are_the_models(plant_me) -> None:
    """The FMU's derivatives at a state the host sets are those of
    :meth:`wmr_fmu.model.robot.PlantModel.derivative` (dynamic mode, with the disturbance (58)
    at the host's time and the torque saturated), bit for bit."""
    model, refs = plant_me, plant_me.refs
    parameters = {"disturbance_amplitude": 3.0, "max_torque": 0.15, "mass": 7.0}
    model.setString([refs["mode"]], ["dynamic"])
    model.setFloat64([refs[n] for n in parameters], list(parameters.values()))
    model.enterInitializationMode()
    model.exitInitializationMode()
    model.enterContinuousTimeMode()
    state = [0.3, -0.2, 1.1, 0.4, -0.7]
    model.setTime(0.37)
    model.setContinuousStates((len(state) * ctypes.c_double)(*state), len(state))
    model.setFloat64([refs["force_cmd"], refs["torque_cmd"]], [2.0, 1.0])
    derivatives = model.getFloat64([refs[f"der(state_{s})"] for s in STATES])
    plant = PlantModel(RobotParameters(mass=7.0), "dynamic", limits=ActuatorLimits(max_torque=0.15),
                       disturbance=SinusoidalDisturbance(3.0, 1.0, 0.0))
    f1, f2 = plant.disturbance(0.37)
    u1, u2 = plant.saturated_inputs(2.0, 1.0)
    assert derivatives == list(plant.derivative(state, u1, u2, f1, f2))
    assert model.getFloat64([refs["x_b"], refs["theta"], refs["time"]]) == [0.3, 1.1, 0.37]
    assert model.messages == []


def test_non_finite_input_is_an_error_naming_it(plant_me) -> None:
    model, refs = plant_me, plant_me.refs
    model.enterInitializationMode()
    model.exitInitializationMode()
    model.enterContinuousTimeMode()
    model.setFloat64([refs["v_cmd"]], [math.nan])
    with pytest.raises(FMICallException) as failed:
        model.getFloat64([refs["der(state_x_b)"]])
    assert failed.value.status == fmi3Error
    assert model.messages == ["fmi3GetContinuousStateDerivatives: input 'v_cmd' is nan; it must "
                              "be finite"]


def test_initialization_mode_and_fmu_state(plant_me) -> None:
    """In Initialization Mode the states and derivatives follow the parameters set so far (as
    the initial outputs do); an FMU state taken in Continuous-Time Mode restores states, time
    and derivatives exactly."""
    model, refs = plant_me, plant_me.refs
    n = len(STATES)
    model.enterInitializationMode()
    model.setFloat64([refs["theta0"], refs["v0"]], [0.7, 0.2])
    model.setFloat64([refs["actuator_time_constant"], refs["v_cmd"]], [0.5, 0.4])
    states = (n * ctypes.c_double)()
    model.getContinuousStates(states, n)
    assert list(states) == [0.1, 0.1, 0.7, 0.2, 0.0]
    plant = PlantModel(RobotParameters(), "kinematic", theta0=0.7, v0=0.2,
                       actuator_time_constant=0.5)
    expected = list(plant.derivative(plant.state, 0.4, 0.0, 0.0, 0.0))
    assert model.getFloat64([refs[f"der(state_{s})"] for s in STATES]) == expected
    model.exitInitializationMode()
    model.enterContinuousTimeMode()
    model.setTime(0.25)
    model.setContinuousStates((n * ctypes.c_double)(1.0, 2.0, 0.3, 0.5, 0.1), n)
    saved = model.getFMUState()
    before = model.getFloat64([refs[f"der(state_{s})"] for s in STATES])
    model.setTime(0.5)
    model.setContinuousStates((n * ctypes.c_double)(0.0, 0.0, 0.0, 0.0, 0.0), n)
    model.setFMUState(saved)
    model.getContinuousStates(states, n)
    assert list(states) == [1.0, 2.0, 0.3, 0.5, 0.1]
    assert model.getFloat64([refs["time"], refs["y_b"]]) == [0.25, 2.0]
    assert model.getFloat64([refs[f"der(state_{s})"] for s in STATES]) == before
    model.freeFMUState(saved)
    assert model.messages == []
