"""The adapter's hot-path shortcuts change nothing a host sees (real FMI calls on the built FMUs).

The runtime hands a slave the same tuple of value references while a host passes the same
references, so the slave keeps the names of its last set and an ``itemgetter`` of its last get
per kind; ``fmi2DoStep`` does not sum again inputs found finite (by a feed-through slave's
output refresh or an earlier step) and not set since. Values read through the kept getter are
those read one by one, a NaN set through the kept names still fails the step naming its port,
and an output is still refused as a set target after inputs were set. A set of finite values
keeps the inputs known finite (one sum of the values set). ``fmi2DoStep`` of the AVSDC
controller and of the camera reuses what the read before it computed (the law's sample, the
frame) when no input was set since: steps with and without that read give the same outputs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from ctypes import c_double, c_uint

import pytest
from conftest import FMI_ERROR, FMI_OK, FmuInstance


def _refs(inst: FmuInstance, causality: str) -> list[str]:
    return [n for n, v in inst.variables.items() if v.causality == causality and v.type == "Real"]


def _set(inst: FmuInstance, names: list[str], values: list[float]) -> int:
    refs = (c_uint * len(names))(*(inst.vr(n) for n in names))
    return inst.status("SetReal", refs, len(names), (c_double * len(names))(*values))


def _get(inst: FmuInstance, names: list[str]) -> list[float]:
    refs = (c_uint * len(names))(*(inst.vr(n) for n in names))
    out = (c_double * len(names))()
    assert inst.status("GetReal", refs, len(names), out) == FMI_OK
    return list(out)


def test_kept_getter_reads_what_single_gets_read(built_fmus, fmu_instance) -> None:
    for fmu in ("WmrPlant", "AvskcController"):
        inst = fmu_instance(built_fmus[fmu])
        assert inst.initialize() == FMI_OK
        inputs, outputs = _refs(inst, "input"), _refs(inst, "output")
        start = [inst.get(n) for n in inputs]
        for k in range(4):  # the same references every time: the kept names and getter
            values = [x + 0.01 * (k + 1) for x in start]
            assert _set(inst, inputs, values) == FMI_OK
            assert [inst.get(n) for n in inputs] == values
            together = _get(inst, outputs)
            assert _get(inst, outputs) == together
            assert together == [inst.get(n) for n in outputs]
            assert inst.step(0.001) == FMI_OK
        assert inst.errors() == []


@pytest.mark.parametrize("fmu", ["AvskcController", "WmrPlant"])
def test_nan_through_the_kept_names_fails_the_step(built_fmus, fmu_instance, fmu: str) -> None:
    inst = fmu_instance(built_fmus[fmu])
    assert inst.initialize() == FMI_OK
    inputs, outputs = _refs(inst, "input"), _refs(inst, "output")
    values = [inst.get(n) for n in inputs]
    for _ in range(2):  # inputs found finite (by the output refresh or the step), stepped
        assert _set(inst, inputs, values) == FMI_OK
        _get(inst, outputs)
        assert inst.step(0.001) == FMI_OK
    bad = list(values)
    bad[0] = math.nan
    assert _set(inst, inputs, bad) == FMI_OK  # the same references: the kept names
    assert inst.step(0.001) == FMI_ERROR
    assert any(f"input {inputs[0]!r} is nan" in m for m in inst.errors()), inst.errors()


def test_output_still_refused_after_inputs_were_set(built_fmus, fmu_instance) -> None:
    inst = fmu_instance(built_fmus["WmrPlant"])
    assert inst.initialize() == FMI_OK
    inputs, outputs = _refs(inst, "input"), _refs(inst, "output")
    values = [inst.get(n) for n in inputs]
    assert _set(inst, inputs, values) == FMI_OK
    assert _set(inst, inputs, values) == FMI_OK
    assert _set(inst, [outputs[0]], [1.0]) == FMI_ERROR
    assert any("is an output and cannot be set" in m for m in inst.errors()), inst.errors()


def test_finite_values_whose_sum_overflows_still_step(built_fmus, fmu_instance) -> None:
    # the kept names check a set by the sum of its values: an overflowing sum of finite values
    # sends fmi2DoStep to the element-wise check, which passes
    inst = fmu_instance(built_fmus["WmrPlant"])
    assert inst.initialize(mode="kinematic") == FMI_OK
    unused = ["disturbance_force", "disturbance_torque"]  # (dynamic mode only)
    for _ in range(2):
        assert _set(inst, unused, [1.0, 2.0]) == FMI_OK
        assert inst.step(0.001) == FMI_OK
    assert _set(inst, unused, [1e308, 1e308]) == FMI_OK
    assert inst.step(0.001) == FMI_OK
    assert _set(inst, unused, [1e308, math.inf]) == FMI_OK
    assert inst.step(0.001) == FMI_ERROR
    assert any("input 'disturbance_torque' is inf" in m for m in inst.errors()), inst.errors()


def _avsdc_inputs(k: int) -> dict[str, float]:
    return {"u": 290.0 + 0.3 * k, "v": 330.0 - 0.2 * k, "u_d": 310.0, "v_d": 340.0 + 0.1 * k,
            "x_b": 0.1 + 1e-4 * k, "y_b": 0.1, "theta": 0.01 * k, "v_measured": 0.02 * k,
            "omega_measured": 0.01}


@pytest.mark.parametrize("fmu", ["AvsdcController", "CameraSensor"])
def test_steps_after_a_read_equal_steps_without(built_fmus, fmu_instance, fmu: str) -> None:
    # fmi2DoStep reuses what the read before it computed (AVSDC: the law's sample; camera: the
    # frame) only when no input was set since: reading or not, restoring a state or not, the
    # same outputs bit for bit
    inputs: Callable[[int], dict[str, float]] = (
        _avsdc_inputs if fmu == "AvsdcController"
        else lambda k: {"x_p": 0.4 + 0.01 * k, "y_p": 0.1 - 0.005 * k})
    runs = []
    for mode in ("read", "no read", "restored"):
        inst = fmu_instance(built_fmus[fmu])
        params = {"noise_std": 0.5, "latency_frames": 1} if fmu == "CameraSensor" else {}
        assert inst.initialize(**params, **inputs(0)) == FMI_OK
        rows = []
        for k in range(1, 12):
            inst.set(**inputs(k))
            if mode != "no read":
                inst.outputs()  # read before the step: the step reuses it
            if mode == "restored" and k == 5:
                state = inst.fmu.getFMUstate()
                assert inst.step(0.001) == FMI_OK
                inst.fmu.setFMUstate(state)
                inst.fmu.freeFMUstate(state)
            assert inst.step(0.001) == FMI_OK
            rows.append(inst.outputs())  # (the next set makes them stale again)
        assert inst.errors() == []
        runs.append(rows)
    assert runs[0] == runs[1] == runs[2]
    moving = "u" if fmu == "CameraSensor" else "force_cmd"
    assert len({row[moving] for row in runs[0]}) == len(runs[0])  # every step a new value
