"""FMU state: get/set and (de)serialise replay bit-identically; fmi2Reset restores start values."""

from __future__ import annotations

from ctypes import byref, create_string_buffer

import pytest
from conftest import FMI_ERROR, FMI_OK, FmuInstance
from fmpy.fmi2 import fmi2FMUstate

# Per FMU: parameters that exercise every piece of internal state, and an input sequence.
SETUPS = {
    "WmrPlant": ({"mode": "dynamic", "substeps": 3},
                 lambda k: {"force_cmd": 2.0 + 0.1 * k, "torque_cmd": 0.3,
                            "disturbance_force": 0.5}),
    "CameraSensor": ({"noise_std": 0.7, "noise_seed": 3, "latency_frames": 2,
                      "quantization": 0.25},
                     lambda k: {"x_p": 0.4 + 0.01 * k, "y_p": 0.1 + 0.02 * k}),
    "ImageTrajectory": ({"shape": "figure_eight"}, lambda k: {}),
    "AvskcController": ({"adaptation_gain_b": 1e7},
                        lambda k: {"u": 284.0 + k, "v": 324.0 - k, "u_d": 310.0, "v_d": 340.0,
                                   "x_b": 0.1, "y_b": 0.1, "theta": 0.01 * k,
                                   "visible": k % 5 != 3}),
    "BaselineController": ({}, lambda k: {"u": 284.0 + k, "v": 324.0, "u_d": 310.0,
                                          "v_d": 340.0, "x_b": 0.1, "y_b": 0.1}),
    "AvsdcController": ({"velocity_estimator": "finite_difference", "frame_period": 0.003,
                         "beta_y": 1.0, "adaptation_gain_b": 1e7},
                        lambda k: {"u": 284.0 + (k // 3), "v": 324.0, "u_d": 310.0,
                                   "v_d": 340.0, "x_b": 0.1, "y_b": 0.1,
                                   "v_measured": 0.01 * k, "omega_measured": 0.02}),
}
H = 0.001


def _run(inst: FmuInstance, inputs, start: int, n: int) -> list[dict]:
    rows = []
    for k in range(start, start + n):
        inst.set(**inputs(k))
        rows.append(inst.outputs())
        assert inst.step(H) == FMI_OK, inst.messages
    rows.append(inst.outputs())
    return rows


@pytest.mark.parametrize("name", list(SETUPS))
def test_get_set_state_replays_bit_identically(built_fmus, fmu_instance, name: str) -> None:
    parameters, inputs = SETUPS[name]
    inst = fmu_instance(built_fmus[name])
    assert inst.initialize(**parameters, **inputs(0)) == FMI_OK
    _run(inst, inputs, 0, 7)
    time = inst.time
    state = inst.fmu.getFMUstate()
    first = _run(inst, inputs, 7, 9)
    inst.fmu.setFMUstate(state)
    inst.time = time
    assert _run(inst, inputs, 7, 9) == first
    inst.fmu.setFMUstate(state)  # a state can be restored more than once
    inst.time = time
    assert _run(inst, inputs, 7, 9) == first
    inst.fmu.freeFMUstate(state)


@pytest.mark.parametrize("name", list(SETUPS))
def test_serialized_state_restores_into_another_instance(
    built_fmus, fmu_instance, name: str
) -> None:
    parameters, inputs = SETUPS[name]
    source = fmu_instance(built_fmus[name])
    assert source.initialize(**parameters, **inputs(0)) == FMI_OK
    _run(source, inputs, 0, 6)
    time = source.time
    state = source.fmu.getFMUstate()
    blob = source.fmu.serializeFMUstate(state)
    source.fmu.freeFMUstate(state)
    expected = _run(source, inputs, 6, 8)

    target = fmu_instance(built_fmus[name])
    assert target.initialize() == FMI_OK  # default parameters: the state brings its own
    restored = target.fmu.deSerializeFMUstate(blob)
    target.fmu.setFMUstate(restored)
    target.fmu.freeFMUstate(restored)
    target.time = time
    assert _run(target, inputs, 6, 8) == expected


def test_corrupt_serialized_state_is_an_error(built_fmus, fmu_instance) -> None:
    inst = fmu_instance(built_fmus["WmrPlant"])
    assert inst.initialize() == FMI_OK
    state = fmi2FMUstate()
    blob = create_string_buffer(b"not a state", 11)
    assert inst.status("DeSerializeFMUstate", blob, 11, byref(state)) == FMI_OK
    assert inst.status("SetFMUstate", state) == FMI_ERROR
    assert "not a wmr-fmu FMU state" in inst.errors()[-1]
    inst.status("FreeFMUstate", byref(state))


@pytest.mark.parametrize("name", list(SETUPS))
def test_reset_returns_to_start_values(built_fmus, fmu_instance, name: str) -> None:
    parameters, inputs = SETUPS[name]
    fresh = fmu_instance(built_fmus[name])
    assert fresh.initialize(**parameters, **inputs(0)) == FMI_OK
    reference = _run(fresh, inputs, 0, 5)

    inst = fmu_instance(built_fmus[name])
    start_values = {n: inst.get(n) for n, v in inst.variables.items()
                    if v.causality in ("parameter", "input")}
    assert inst.initialize(**parameters, **inputs(0)) == FMI_OK
    _run(inst, inputs, 0, 12)
    assert inst.status("Reset") == FMI_OK
    assert {n: inst.get(n) for n in start_values} == start_values
    assert inst.initialize(**parameters, **inputs(0)) == FMI_OK
    assert _run(inst, inputs, 0, 5) == reference


def test_state_of_another_fmu_is_refused(built_fmus, fmu_instance) -> None:
    plant = fmu_instance(built_fmus["WmrPlant"])
    camera = fmu_instance(built_fmus["CameraSensor"])
    assert plant.initialize() == FMI_OK and camera.initialize() == FMI_OK
    state = plant.fmu.getFMUstate()
    assert camera.status("SetFMUstate", state) == FMI_ERROR
    assert "belongs to 'WmrPlant'" in camera.errors()[-1]
    plant.fmu.freeFMUstate(state)
    assert camera.status("Reset") == FMI_OK and camera.initialize() == FMI_OK


def _state_blob(inst: FmuInstance) -> bytes:
    """The whole serialised FMU state: every port value, time, FMI state and every state
    attribute (integrator state, estimates, noise generator, latency buffer, held values)."""
    state = inst.fmu.getFMUstate()
    blob = inst.fmu.serializeFMUstate(state)
    inst.fmu.freeFMUstate(state)
    return bytes(blob)


def _replay(inst: FmuInstance, parameters: dict, inputs) -> tuple[list[dict], list[bytes]]:
    assert inst.initialize(**parameters, **inputs(0)) == FMI_OK
    states = [_state_blob(inst)]
    rows = []
    for start in (0, 4, 8):
        rows += _run(inst, inputs, start, 4)
        states.append(_state_blob(inst))
    return rows, states


@pytest.mark.parametrize("name", list(SETUPS))
def test_reset_instance_replays_a_fresh_one_bit_for_bit(built_fmus, fmu_instance,
                                                        name: str) -> None:
    """What the sweep's instance reuse relies on (wmr_fmu.master.pool): after a run with other
    parameters, terminate + fmi2Reset + the same calls as on a fresh instance give the same
    outputs and the same whole FMU state (pickled, byte for byte) at every point."""
    parameters, inputs = SETUPS[name]
    fresh = fmu_instance(built_fmus[name], name="same")
    expected = _replay(fresh, parameters, inputs)
    fresh.free()

    inst = fmu_instance(built_fmus[name], name="same")
    # a first run with every parameter left at its default, and one that stops half-way
    assert inst.initialize(**inputs(0)) == FMI_OK
    _run(inst, lambda k: inputs(k + 3), 0, 6)
    assert inst.status("Terminate") == FMI_OK and inst.status("Reset") == FMI_OK
    assert inst.initialize(**parameters, **inputs(0)) == FMI_OK
    _run(inst, inputs, 0, 2)
    assert inst.status("Terminate") == FMI_OK and inst.status("Reset") == FMI_OK
    assert _replay(inst, parameters, inputs) == expected
    # and once more after a failed call (Error: the instance is reset, not reused as it was)
    assert inst.status("DoStep", 0.0, -1.0, 1) == FMI_ERROR
    assert inst.status("Reset") == FMI_OK
    assert _replay(inst, parameters, inputs) == expected
