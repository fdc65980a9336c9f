"""The C runtime's ``wmrFmi2Batch`` (issue 14): a list of an instance's fmi2Set*/fmi2Get*/
fmi2DoStep calls in one foreign call gives what the separate calls give, and stops at the first
call above Warning, naming it by its index."""

from __future__ import annotations

import ctypes
from pathlib import Path

from wmr_fmu.master.checks import LoadedFmu
from wmr_fmu.master.fmu import BATCH_GET, BATCH_SET, BATCH_STEP, BatchCall, FmuInstance


def _instance(fmu: LoadedFmu, name: str) -> FmuInstance:
    inst = FmuInstance(name, fmu)
    inst.instantiate()
    assert inst.raw_batch is not None, "our runtime exports wmrFmi2Batch"
    c = inst.component
    assert inst.raw_setup(c, 0, 0.0, 0.0, 0, 0.0) == 0
    assert inst.raw_enter_init(c) == 0
    assert inst.raw_exit_init(c) == 0
    return inst


def _vrs(fmu: LoadedFmu, names: list[str]) -> ctypes.Array:
    return (ctypes.c_uint * len(names))(*[fmu.variables[n].value_reference for n in names])


def test_batch_equals_separate_calls(built_fmus: dict[str, Path]) -> None:
    fmu = LoadedFmu(built_fmus["WmrPlant"], "test")
    try:
        inputs = [v.name for v in fmu.variables.values() if v.causality == "input"
                  and v.type == "Real"]
        outputs = [v.name for v in fmu.outputs() if v.type == "Real"]
        in_vr, out_vr = _vrs(fmu, inputs), _vrs(fmu, outputs)
        separate, batched = _instance(fmu, "a"), _instance(fmu, "b")
        got_a = (ctypes.c_double * len(outputs))()
        got_b = (ctypes.c_double * len(outputs))()
        values = (ctypes.c_double * len(inputs))()
        ops = (BatchCall * 3)()
        ops[0].op, ops[0].vr, ops[0].nvr = BATCH_SET["Real"], in_vr, len(inputs)
        ops[0].values = ctypes.cast(values, ctypes.c_void_p)
        ops[1].op = BATCH_STEP
        ops[2].op, ops[2].vr, ops[2].nvr = BATCH_GET["Real"], out_vr, len(outputs)
        ops[2].values = ctypes.cast(got_b, ctypes.c_void_p)
        failed = ctypes.c_size_t(99)
        h = 0.005
        for k in range(50):
            values[:] = [0.2 + 0.01 * k, 0.3 - 0.01 * k][: len(inputs)] + [0.0] * (len(inputs) - 2)
            t = k * h
            c = separate.component
            assert separate.raw_set_real(c, in_vr, len(inputs), values) == 0
            assert separate.raw_do_step(c, t, h, 1) == 0
            assert separate.raw_get_real(c, out_vr, len(outputs), got_a) == 0
            assert batched.raw_batch(batched.component, ops, 3, t, h, ctypes.byref(failed)) == 0
            assert failed.value == 3  # every call made
            assert list(got_a) == list(got_b)  # bit for bit
        assert any(v != 0.0 for v in got_b)
        for inst in (separate, batched):
            inst.release()
    finally:
        fmu.cleanup()


def test_batch_stops_at_the_first_failing_call(built_fmus: dict[str, Path]) -> None:
    fmu = LoadedFmu(built_fmus["ImageTrajectory"], "test")
    try:
        inst = _instance(fmu, "t")
        outputs = [v.name for v in fmu.outputs() if v.type == "Real"]
        out_vr = _vrs(fmu, outputs)
        got = (ctypes.c_double * len(outputs))()
        ops = (BatchCall * 3)()
        ops[0].op, ops[0].vr, ops[0].nvr = BATCH_GET["Real"], out_vr, len(outputs)
        ops[0].values = ctypes.cast(got, ctypes.c_void_p)
        ops[1].op = BATCH_STEP  # step size 0: the slave refuses it (Discard or worse)
        ops[2].op = 99  # never reached
        failed = ctypes.c_size_t(99)
        status = inst.raw_batch(inst.component, ops, 3, 0.0, 0.0, ctypes.byref(failed))
        assert status > 1 and failed.value == 1, (status, failed.value)
        ops[1].op = 99  # an unknown call: Error, named by its index
        status = inst.raw_batch(inst.component, ops, 3, 0.0, 0.01, ctypes.byref(failed))
        assert (status, failed.value) in ((3, 1), (4, 0)), (status, failed.value)
        inst.release()
    finally:
        fmu.cleanup()


def test_python_builtin_batch_equals_the_foreign_call(built_fmus: dict[str, Path]) -> None:
    """``wmrFmi2PyBatch``: the same calls bound as a Python builtin ``(t, h) -> status`` give the
    ctypes call's values bit for bit, store the same index, and a misuse is fmi2Error naming it."""
    fmu = LoadedFmu(built_fmus["WmrPlant"], "test")
    try:
        inputs = [v.name for v in fmu.variables.values() if v.causality == "input"
                  and v.type == "Real"]
        outputs = [v.name for v in fmu.outputs() if v.type == "Real"]
        in_vr, out_vr = _vrs(fmu, inputs), _vrs(fmu, outputs)
        foreign, builtin = _instance(fmu, "a"), _instance(fmu, "b")
        assert builtin.bind_batch is not None, "our runtime exports wmrFmi2PyBatch"
        values = (ctypes.c_double * len(inputs))()
        got = {name: (ctypes.c_double * len(outputs))() for name in "ab"}
        ops = {}
        for name in "ab":
            o = (BatchCall * 3)()
            o[0].op, o[0].vr, o[0].nvr = BATCH_SET["Real"], in_vr, len(inputs)
            o[0].values = ctypes.cast(values, ctypes.c_void_p)
            o[1].op = BATCH_STEP
            o[2].op, o[2].vr, o[2].nvr = BATCH_GET["Real"], out_vr, len(outputs)
            o[2].values = ctypes.cast(got[name], ctypes.c_void_p)
            ops[name] = o
        failed_a, failed_b = ctypes.c_size_t(99), ctypes.c_size_t(99)
        call = builtin.bind_batch(ops["b"], 3, failed_b)
        assert type(call).__name__ == "builtin_function_or_method"
        h = 0.005
        for k in range(50):
            values[:] = [0.2 + 0.01 * k, 0.3 - 0.01 * k][: len(inputs)] + [0.0] * (len(inputs) - 2)
            assert foreign.raw_batch(foreign.component, ops["a"], 3, k * h, h,
                                     ctypes.byref(failed_a)) == 0
            assert call(k * h, h) == 0
            assert failed_a.value == failed_b.value == 3
            assert list(got["a"]) == list(got["b"])  # bit for bit
        assert any(v != 0.0 for v in got["b"])
        assert call(50 * h, 0.0) > 1 and failed_b.value == 1  # step size 0: refused at the step
        assert call("t", h) == 3 and "wmrFmi2PyBatch" in (builtin.last_error_message or "")
        assert call(0.0) == 3  # one argument only: fmi2Error too, no exception
        for inst in (foreign, builtin):
            inst.release()
    finally:
        fmu.cleanup()
