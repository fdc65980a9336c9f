"""The FMI 2.0 state machine of our FMUs: calls out of order are fmi2Error naming the call and the
state, the instance is then in the error state, and fmi2Reset recovers it (real FMPy calls on
the built FMUs)."""

from __future__ import annotations

from ctypes import byref, c_double, c_int, c_uint

import pytest
from conftest import FMI_DISCARD, FMI_ERROR, FMI_OK, FmuInstance
from fmpy.fmi2 import fmi2FMUstate

from wmr_fmu.fmu_adapter import ALLOWED, FmiState


def _enter(inst: FmuInstance) -> None:
    inst.fmu.setupExperiment(startTime=0.0)
    assert inst.status("EnterInitializationMode") == FMI_OK


def _initialized(inst: FmuInstance) -> None:
    assert inst.initialize() == FMI_OK


def _terminated(inst: FmuInstance) -> None:
    assert inst.initialize() == FMI_OK
    assert inst.step(0.001) == FMI_OK
    assert inst.status("Terminate") == FMI_OK


def _set_real(inst: FmuInstance, name: str, value: float) -> int:
    return inst.status("SetReal", (c_uint * 1)(inst.vr(name)), 1, (c_double * 1)(value))


# (how to reach the state, FMI call and its arguments, the state named in the message)
ILLEGAL = [
    ("instantiated", None, ("DoStep", 0.0, 0.001, 1), "instantiated"),
    ("instantiated", None, ("ExitInitializationMode",), "instantiated"),
    ("instantiated", None, ("Terminate",), "instantiated"),
    ("initializationMode", _enter, ("DoStep", 0.0, 0.001, 1), "initializationMode"),
    ("initializationMode", _enter, ("SetupExperiment", 0, 0.0, 0.0, 0, 0.0), "initializationMode"),
    ("initializationMode", _enter, ("EnterInitializationMode",), "initializationMode"),
    ("initializationMode", _enter, ("Terminate",), "initializationMode"),
    ("stepComplete", _initialized, ("SetupExperiment", 0, 0.0, 0.0, 0, 0.0), "stepComplete"),
    ("stepComplete", _initialized, ("EnterInitializationMode",), "stepComplete"),
    ("stepComplete", _initialized, ("ExitInitializationMode",), "stepComplete"),
    ("terminated", _terminated, ("DoStep", 0.001, 0.001, 1), "terminated"),
    ("terminated", _terminated, ("Terminate",), "terminated"),
    ("terminated", _terminated, ("EnterInitializationMode",), "terminated"),
]


@pytest.mark.parametrize("name", ["WmrPlant", "AvskcController"])
@pytest.mark.parametrize(("label", "reach", "call", "state"), ILLEGAL,
                         ids=[f"{c[0]}-{c[2][0]}" for c in ILLEGAL])
def test_call_out_of_order_is_an_error_naming_call_and_state(
        built_fmus, fmu_instance, name: str, label: str, reach, call: tuple, state: str) -> None:
    inst = fmu_instance(built_fmus[name])
    if reach is not None:
        reach(inst)
    function, *args = call
    assert inst.status(function, *args) == FMI_ERROR, inst.messages
    message = inst.errors()[-1]
    assert f"fmi2{function}" in message and f"not allowed in the {state} state" in message, message
    # fmi2Error puts the instance in the error state: it refuses to go on...
    assert inst.step(0.001) == FMI_ERROR
    assert "not allowed in the error state" in inst.errors()[-1]
    # ...and fmi2Reset brings it back to instantiated, from where a whole run works again
    assert inst.status("Reset") == FMI_OK
    assert inst.initialize() == FMI_OK
    assert inst.step(0.001) == FMI_OK
    assert inst.status("Terminate") == FMI_OK


def test_setting_in_terminated_and_error_states_is_refused(built_fmus, fmu_instance) -> None:
    inst = fmu_instance(built_fmus["WmrPlant"])
    _terminated(inst)
    assert _set_real(inst, "v_cmd", 0.2) == FMI_ERROR
    assert "fmi2SetReal is not allowed in the terminated state" in inst.errors()[-1]
    assert _set_real(inst, "v_cmd", 0.3) == FMI_ERROR  # now in the error state
    assert "fmi2SetReal is not allowed in the error state" in inst.errors()[-1]
    value = (c_double * 1)()
    # reading stays allowed after an error (the standard: for debugging)
    assert inst.status("GetReal", (c_uint * 1)(inst.vr("x_b")), 1, value) == FMI_OK
    assert inst.status("Reset") == FMI_OK
    assert _set_real(inst, "v_cmd", 0.2) == FMI_OK  # instantiated: inputs may be set


def test_fixed_parameter_after_initialization_enters_error_state(built_fmus, fmu_instance) -> None:
    inst = fmu_instance(built_fmus["WmrPlant"])
    _initialized(inst)
    assert _set_real(inst, "mass", 9.0) == FMI_ERROR
    assert "parameter 'mass' is fixed after initialization" in inst.errors()[-1]
    assert inst.step(0.001) == FMI_ERROR
    assert "fmi2DoStep at t=0.0 is not allowed in the error state" in inst.errors()[-1]
    assert inst.status("Reset") == FMI_OK
    assert inst.initialize(mass=9.0) == FMI_OK and inst.step(0.001) == FMI_OK


def test_start_values_readable_before_initialization(built_fmus, fmu_instance) -> None:
    """The one deliberate extension of the standard's table: fmi2Get* in instantiated."""
    inst = fmu_instance(built_fmus["ImageTrajectory"])
    value = (c_int * 1)()
    shape = inst.variables["shape"]
    assert shape.type == "String"
    assert inst.get("shape") == shape.start
    assert not inst.errors()
    assert inst.status("GetInteger", (c_uint * 1)(0), 0, value) == FMI_OK


def test_restoring_a_saved_state_leaves_the_error_state(built_fmus, fmu_instance) -> None:
    inst = fmu_instance(built_fmus["AvskcController"])
    _initialized(inst)
    inst.set(u=290.0, v=330.0, u_d=300.0, v_d=335.0)
    assert inst.step(0.001) == FMI_OK
    saved = fmi2FMUstate()
    assert inst.status("GetFMUstate", byref(saved)) == FMI_OK
    expected = inst.outputs()
    assert inst.status("EnterInitializationMode") == FMI_ERROR  # illegal: error state
    assert inst.step(0.001) == FMI_ERROR
    assert inst.status("SetFMUstate", saved) == FMI_OK  # the standard's way out of error
    assert inst.outputs() == expected
    assert inst.step(0.001) == FMI_OK  # stepComplete again
    inst.status("FreeFMUstate", byref(saved))


def test_discarded_step_is_step_failed(tmp_path, fmu_instance) -> None:
    """A step the slave discards (fault build) leaves the instance in stepFailed: it may be
    terminated, not stepped."""
    from wmr_fmu.fmu_faults import build_fault_fmu

    fmu = build_fault_fmu("ImageTrajectory", tmp_path / "faults")
    inst = fmu_instance(fmu)
    assert inst.initialize(fault_kind="discard", fault_time=0.002) == FMI_OK
    assert inst.step(0.001) == FMI_OK and inst.step(0.001) == FMI_OK
    assert inst.step(0.001) == FMI_DISCARD
    assert inst.step(0.001) == FMI_ERROR
    assert "fmi2DoStep at t=0.002 is not allowed in the stepFailed state" in inst.errors()[-1]
    assert inst.status("Reset") == FMI_OK
    assert inst.initialize(fault_kind="discard", fault_time=0.002) == FMI_OK
    assert inst.step(0.001) == FMI_OK and inst.step(0.001) == FMI_OK
    assert inst.step(0.001) == FMI_DISCARD
    assert inst.status("Terminate") == FMI_OK  # allowed in stepFailed


def test_state_table_names_every_entry_point_and_state() -> None:
    """Every FMI function that reaches the slave has a mask, and fatal allows nothing."""
    assert set(ALLOWED) == {
        "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode",
        "fmi2DoStep", "fmi2Terminate", "fmi2GetFMUstate", "fmi2SetFMUstate",
        *(f"fmi2{d}{t}" for d in ("Get", "Set") for t in ("Real", "Integer", "Boolean", "String")),
    }
    assert all(FmiState.FATAL not in states for states in ALLOWED.values())
    assert ALLOWED["fmi2DoStep"] == {FmiState.STEP_COMPLETE}
