"""Bad input and faults: the promised statuses and messages, never a crash or a NaN output."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest
from conftest import FMI_ERROR, FMI_OK, FMI_WARNING
from fmpy import extract

BAD_PARAMETERS = [
    ("WmrPlant", {"mass": -1.0}, "mass", "-1"),
    ("WmrPlant", {"substeps": 0}, "substeps", "0"),
    ("WmrPlant", {"mode": "flying"}, "mode", "flying"),
    ("WmrPlant", {"actuator_time_constant": -0.5}, "actuator_time_constant", "-0.5"),
    ("CameraSensor", {"preset": "fisheye"}, "preset", "fisheye"),
    ("CameraSensor", {"preset": "custom", "focal_length": 0.0}, "focal_length", "0"),
    ("CameraSensor", {"noise_std": -2.0}, "noise_std", "-2"),
    ("ImageTrajectory", {"shape": "spiral"}, "shape", "spiral"),
    ("ImageTrajectory", {"amplitude_u": math.inf}, "amplitude_u", "inf"),
    ("AvskcController", {"alpha": -3.0}, "alpha", "-3"),
    ("AvskcController", {"phi_a_initial_1": 500.0}, "phi_a_initial_1", "500"),
    ("BaselineController", {"phi_b_lower_5": 9.0}, "phi_b_lower_5", "9"),
    ("AvsdcController", {"velocity_estimator": "psychic"}, "velocity_estimator", "psychic"),
    ("AvsdcController", {"phi_d_initial_2": math.nan}, "phi_d_initial_2", "nan"),
]


@pytest.mark.parametrize(("name", "parameters", "port", "value"), BAD_PARAMETERS)
def test_non_physical_parameter_fails_initialization(
    built_fmus, fmu_instance, name: str, parameters: dict, port: str, value: str
) -> None:
    inst = fmu_instance(built_fmus[name])
    assert inst.initialize(**parameters) == FMI_ERROR
    errors = inst.errors()
    assert errors, inst.messages
    assert port in errors[0] and value in errors[0], errors
    # The instance is still alive: stepping is refused cleanly, reset recovers.
    assert inst.step(0.01) == FMI_ERROR
    assert "error state" in inst.errors()[-1]
    assert inst.status("Reset") == FMI_OK
    assert inst.initialize() == FMI_OK
    assert inst.step(0.01) == FMI_OK


NAN_INPUTS = [
    ("WmrPlant", "v_cmd", math.nan),
    ("WmrPlant", "disturbance_torque", -math.inf),
    ("CameraSensor", "x_p", math.inf),
    ("AvskcController", "u", math.nan),
    ("BaselineController", "theta", math.nan),
    ("AvsdcController", "omega_measured", math.inf),
]


@pytest.mark.parametrize(("name", "port", "value"), NAN_INPUTS)
def test_non_finite_input_fails_step_naming_the_port(
    built_fmus, fmu_instance, name: str, port: str, value: float
) -> None:
    inst = fmu_instance(built_fmus[name])
    assert inst.initialize() == FMI_OK
    assert inst.step(0.001) == FMI_OK
    before = inst.outputs()
    inst.set(**{port: value})
    assert inst.step(0.001) == FMI_ERROR
    assert any(repr(port) in m and repr(value) in m for m in inst.errors()), inst.messages
    after = inst.outputs()
    assert after == before
    assert all(math.isfinite(v) for v in after.values() if isinstance(v, float))


def test_model_exception_becomes_error_not_fatal(built_fmus, fmu_instance) -> None:
    """A singular estimated interaction matrix raises inside the model: fmi2Error, message."""
    zeros = {f"phi_a_{kind}_{i}": 0.0 for kind in ("initial", "lower", "upper") for i in range(1, 9)}
    inst = fmu_instance(built_fmus["AvskcController"])
    assert inst.initialize(**zeros) == FMI_ERROR
    assert "singular" in inst.errors()[0]
    assert inst.get("v_cmd") == 0.0  # still answering, no crash


def test_invalid_value_reference_is_an_error(built_fmus, fmu_instance) -> None:
    inst = fmu_instance(built_fmus["ImageTrajectory"])
    assert inst.initialize() == FMI_OK
    from ctypes import c_double, c_uint

    vr = (c_uint * 1)(9999)
    value = (c_double * 1)()
    assert inst.status("GetReal", vr, 1, value) == FMI_ERROR
    assert "value reference 9999" in inst.errors()[-1]


def test_feature_point_behind_camera_or_outside_image(built_fmus, fmu_instance) -> None:
    from ctypes import c_int, c_uint

    inst = fmu_instance(built_fmus["CameraSensor"])
    assert inst.initialize(x_p=0.4, y_p=0.1) == FMI_OK
    assert inst.get("visible") is True
    seen = (inst.get("u"), inst.get("v"))
    assert inst.step(0.01) == FMI_OK
    for x_p, y_p in ((30.0, 0.1), (0.4, 40.0)):  # far outside the 600 × 600 image
        inst.messages.clear()
        inst.set(x_p=x_p, y_p=y_p)
        # the frame after a step is taken when read (lazy outputs): the warning comes with it
        assert inst.step(0.01) == FMI_OK
        assert not [m for s, m in inst.messages if s == FMI_WARNING]
        vr, visible = (c_uint * 1)(inst.vr("visible")), (c_int * 1)()
        assert inst.status("GetBoolean", vr, 1, visible) == FMI_WARNING
        assert visible[0] == 0
        assert inst.get("visible") is False
        assert (inst.get("u"), inst.get("v")) == seen  # held, never NaN
        warnings = [m for s, m in inst.messages if s == FMI_WARNING]
        assert len(warnings) == 1 and "not visible" in warnings[0]
        inst.set(x_p=0.4, y_p=0.1)
        assert inst.step(0.01) == FMI_OK
        assert inst.get("visible") is True
    # Behind the camera: a tilted custom camera whose floor depth turns negative.
    behind = fmu_instance(built_fmus["CameraSensor"])
    assert behind.initialize(preset="custom", pitch=1.2, x_p=1.0, y_p=1.0) == FMI_OK
    behind.set(x_p=20.0, y_p=1.0)
    assert behind.step(0.01) == FMI_OK
    assert behind.get("visible") is False and behind.get("depth") <= 0.0
    assert [m for s, m in behind.messages if s == FMI_WARNING]
    assert math.isfinite(behind.get("u")) and math.isfinite(behind.get("v"))


@pytest.mark.parametrize("name", ["AvskcController", "BaselineController", "AvsdcController"])
def test_controller_holds_command_when_not_visible(built_fmus, fmu_instance, name: str) -> None:
    inst = fmu_instance(built_fmus[name])
    measurement = {"u": 290.0, "v": 330.0, "u_d": 310.0, "v_d": 340.0, "x_b": 0.1, "y_b": 0.1}
    assert inst.initialize(**measurement) == FMI_OK
    command = ("force_cmd", "torque_cmd") if name == "AvsdcController" else ("v_cmd", "omega_cmd")
    for _ in range(2):
        assert inst.step(0.001) == FMI_OK
    held = tuple(inst.get(c) for c in command)  # the command of the sample at t2 ...
    assert inst.step(0.001) == FMI_OK  # ... applied over [t2, t3]: the last visible one
    estimates = [inst.get(f"phi_a_{i}") for i in range(1, 9)]
    inst.set(visible=False, u=-1e6, v=1e9)  # garbage that must not be used
    for _ in range(3):
        assert inst.step(0.001) == FMI_OK
        assert tuple(inst.get(c) for c in command) == held
    assert [inst.get(f"phi_a_{i}") for i in range(1, 9)] == estimates
    inst.set(visible=True, **measurement)
    assert inst.step(0.001) == FMI_OK


@pytest.mark.parametrize("name", ["AvskcController", "BaselineController", "AvsdcController"])
def test_controller_refuses_to_start_without_a_measurement(built_fmus, fmu_instance,
                                                           name: str) -> None:
    """visible false when initialisation ends: fmi2Error (no command to hold, no image error to
    report), never a zero command with an unmeasured image error of 0."""
    inst = fmu_instance(built_fmus[name])
    measurement = {"u": 290.0, "v": 330.0, "u_d": 310.0, "v_d": 340.0, "x_b": 0.1, "y_b": 0.1}
    assert inst.initialize(visible=False, **measurement) == FMI_ERROR
    assert any("no measurement at the start" in m and "'visible' is false" in m
               for m in inst.errors()), inst.messages
    assert inst.step(0.001) == FMI_ERROR  # refuses to step until reset
    inst.status("Reset")
    assert inst.initialize(**measurement) == FMI_OK  # visible (start value true): it starts
    assert inst.step(0.001) == FMI_OK


def test_camera_without_a_visible_frame_from_the_start(built_fmus, fmu_instance) -> None:
    """Not visible at t = 0: Warning saying there is no frame yet (u = v = 0 are not a
    measurement, visible false), then an info message when the point is first seen."""
    inst = fmu_instance(built_fmus["CameraSensor"])
    assert inst.initialize(x_p=30.0, y_p=0.1) == FMI_WARNING
    warnings = [m for s, m in inst.messages if s == FMI_WARNING]
    assert warnings and "no visible frame yet" in warnings[-1], inst.messages
    assert "outside the 600 x 600 px image" in warnings[-1]
    assert (inst.get("u"), inst.get("v"), inst.get("visible")) == (0.0, 0.0, False)
    inst.set(x_p=0.4, y_p=0.1)
    assert inst.step(0.01) == FMI_OK
    assert inst.get("visible") is True and inst.get("u") > 0.0
    behind = fmu_instance(built_fmus["CameraSensor"])  # looking up: the floor is behind it
    assert behind.initialize(preset="custom", roll=0.0, x_p=0.4, y_p=0.1) == FMI_WARNING
    assert any("behind the camera" in m for s, m in behind.messages if s == FMI_WARNING)


@pytest.mark.parametrize(("name", "parameters", "ignored"), [
    ("CameraSensor", {"preset": "upcc", "roll": 3.0, "focal_length": 0.02}, ("roll", "focal_length")),
    ("CameraSensor", {"position_z": 5.0}, ("position_z",)),  # default preset pcc
    ("ImageTrajectory", {"shape": "line", "amplitude_u": 20.0}, ("amplitude_u",)),
    ("ImageTrajectory", {"velocity_v": -1.0}, ("velocity_v",)),  # default shape circle
])
def test_ignored_parameters_are_named_in_a_warning(built_fmus, fmu_instance, name: str,
                                                   parameters: dict, ignored: tuple) -> None:
    """A host that sets a parameter the configuration ignores gets fmi2Warning from
    fmi2ExitInitializationMode naming it (the run goes on); the same parameters used are OK."""
    inst = fmu_instance(built_fmus[name])
    assert inst.initialize(**parameters) == FMI_WARNING, inst.messages
    warnings = [m for s, m in inst.messages if s == FMI_WARNING]
    assert len(warnings) == 1 and all(f"{p} = " in warnings[0] for p in ignored), warnings
    assert "ignored" in warnings[0]
    used = fmu_instance(built_fmus[name])
    fix = {"preset": "custom"} if name == "CameraSensor" else {
        "shape": "figure_eight" if "amplitude_u" in parameters else "line"}
    assert used.initialize(**{**parameters, **fix}) == FMI_OK, used.messages


@pytest.mark.parametrize("directory", ["with space", "per%cent", "hash#tag", "plus+sign", "ünï"])
def test_unusual_unzip_paths(built_fmus, fmu_instance, tmp_path: Path, directory: str) -> None:
    unzip = Path(extract(str(built_fmus["ImageTrajectory"]), str(tmp_path / directory)))
    inst = fmu_instance(built_fmus["ImageTrajectory"], unzip_dir=unzip)
    assert inst.initialize() == FMI_OK
    assert inst.step(0.1) == FMI_OK
    assert inst.get("u_d") == pytest.approx(310.0 + 10.0 * math.sin(0.1))
    inst.free()
    shutil.rmtree(unzip, ignore_errors=True)


def test_errors_reach_the_host_with_logging_off(built_fmus, fmu_instance) -> None:
    inst = fmu_instance(built_fmus["WmrPlant"], logging_on=False)
    assert inst.initialize(inertia=-0.5) == FMI_ERROR
    assert any("inertia" in m and "-0.5" in m for m in inst.errors()), inst.messages
    assert all(status >= FMI_ERROR for status, _ in inst.messages)  # nothing below error


def test_warnings_are_filtered_by_debug_logging_categories(built_fmus, fmu_instance) -> None:
    from ctypes import c_int, c_uint

    inst = fmu_instance(built_fmus["CameraSensor"])
    inst.fmu.setDebugLogging(True, ["logStatusError"])
    assert inst.initialize(x_p=0.4, y_p=0.1) == FMI_OK
    inst.set(x_p=30.0)
    assert inst.step(0.01) == FMI_OK  # the frame is taken when read (lazy outputs)
    vr, visible = (c_uint * 1)(inst.vr("visible")), (c_int * 1)()
    assert inst.status("GetBoolean", vr, 1, visible) == FMI_WARNING  # the status is kept ...
    assert not [m for s, m in inst.messages if s == FMI_WARNING]  # ... the message filtered
