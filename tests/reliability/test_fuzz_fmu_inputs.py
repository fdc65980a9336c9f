"""Random input vectors into every FMU (hypothesis): NaN, ±inf, ±0, denormals, the largest
doubles, wild and plausible values, Boolean flips — never a NaN/inf on an output, never a crash,
never a status other than OK, Warning or Error (Error naming what is wrong).

One instance per FMU configuration is reused: its state after initialisation and one step is
saved once (``fmi2GetFMUstate``) and restored before every vector, which also clears the error
state of a vector that was refused. Each vector: set every input, ``fmi2DoStep``, read every
output (for the feed-through FMUs also before the step). The communication point and step size of
the ``fmi2DoStep`` are drawn too (mostly the nominal ones; also NaN, inf, negative, huge, tiny):
for ``ImageTrajectory``, which has no inputs, they are the vector.
"""

from __future__ import annotations

import math
import sys

import pytest
from conftest import FMI_ERROR, FMI_OK, FMI_WARNING
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from .support import count, tally

VECTORS_PER_FMU = 1000

SPECIAL = [math.nan, -math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, -5e-324,
           2.2250738585072014e-308, 1e-300, 1e300, -1e300, sys.float_info.max, -sys.float_info.max,
           1e16, -1e16, 1e8, 2.0**53 + 1.0]

#: Plausible operating values of each input (a fuzzer that only sends garbage never reaches the
#: model's own edge cases).
NOMINAL = {"u": 300.0, "v": 330.0, "u_d": 310.0, "v_d": 340.0, "u_d_dot": 10.0, "v_d_dot": 0.0,
           "u_d_ddot": 0.0, "v_d_ddot": -10.0, "theta": 0.0, "x_b": 0.1, "y_b": 0.1,
           "x_p": 0.4, "y_p": 0.1, "v_cmd": 0.1, "omega_cmd": 0.1, "force_cmd": 1.0,
           "torque_cmd": 0.1, "disturbance_force": 0.0, "disturbance_torque": 0.0,
           "v_measured": 0.1, "omega_measured": 0.1}

CONFIGS = [
    ("WmrPlant", "kinematic", {"mode": "kinematic", "substeps": 2}, 0.005),
    ("WmrPlant", "dynamic", {"mode": "dynamic", "substeps": 2}, 0.001),
    ("CameraSensor", "upcc", {"preset": "upcc", "x_p": 0.4, "y_p": 0.1}, 0.01),
    ("ImageTrajectory", "circle", {}, 0.01),
    ("AvskcController", "default", {}, 0.01),
    ("BaselineController", "default", {}, 0.01),
    ("AvsdcController", "default", {}, 0.001),
]


def real_value(name: str) -> st.SearchStrategy[float]:
    nominal = NOMINAL.get(name, 0.0)
    return st.one_of(
        st.sampled_from(SPECIAL),
        st.floats(allow_nan=True, allow_infinity=True),
        st.floats(min_value=-1e6, max_value=1e6),
        st.floats(min_value=-3.0, max_value=3.0).map(lambda x: nominal * (1.0 + x) + x),
    )


@pytest.mark.parametrize(("name", "label", "parameters", "h"), CONFIGS,
                         ids=[f"{c[0]}-{c[1]}" for c in CONFIGS])
def test_random_input_vectors(built_fmus, fmu_instance, name: str, label: str,
                              parameters: dict, h: float) -> None:
    inst = fmu_instance(built_fmus[name])
    controller = name.endswith("Controller")
    init = dict(parameters)
    if controller:
        init.update({k: NOMINAL[k] for k in ("u", "v", "u_d", "v_d", "x_b", "y_b")})
    assert inst.initialize(**init) == FMI_OK, inst.messages
    assert inst.step(h) <= FMI_WARNING, inst.messages
    saved = inst.fmu.getFMUstate()
    t_saved = inst.time

    inputs = [v for v in inst.md.modelVariables if v.causality == "input"]
    real_inputs = [v for v in inputs if v.type == "Real"]
    bool_inputs = [v for v in inputs if v.type == "Boolean"]
    real_outputs = [v for v in inst.md.modelVariables
                    if v.causality == "output" and v.type == "Real"]
    out_vrs = [v.valueReference for v in real_outputs]
    feedthrough = name in ("CameraSensor", "AvskcController", "BaselineController",
                           "AvsdcController")
    statuses: dict[str, int] = {}
    seen = [0]

    def check_outputs(when: str, values: dict) -> None:
        try:
            outs = inst.fmu.getReal(out_vrs)
            status = FMI_OK
        except Exception as exc:  # FMPy raises for Error: outputs must still be finite after
            status = getattr(exc, "status", FMI_ERROR)
            outs = [inst.get(v.name) for v in real_outputs] if status < 4 else []
        assert status in (FMI_OK, FMI_WARNING, FMI_ERROR), (when, status, values)
        bad = {v.name: x for v, x in zip(real_outputs, outs, strict=True) if not math.isfinite(x)}
        assert not bad, (f"{name}: non-finite outputs {when}", bad, values, inst.messages[-3:])

    odd_times = [*SPECIAL, h / 1e9, h * 1e6, -h]

    @settings(max_examples=VECTORS_PER_FMU, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(reals=st.tuples(*(real_value(v.name) for v in real_inputs)),
           bools=st.tuples(*(st.booleans() for _ in bool_inputs)),
           t=st.one_of(st.just(t_saved), st.sampled_from(odd_times),
                       st.floats(allow_nan=True, allow_infinity=True)),
           step=st.one_of(st.just(h), st.just(h), st.sampled_from(odd_times),
                          st.floats(allow_nan=True, allow_infinity=True)))
    def one_vector(reals: tuple[float, ...], bools: tuple[bool, ...], t: float,
                   step: float) -> None:
        seen[0] += 1
        inst.fmu.setFMUstate(saved)
        inst.time = t_saved
        inst.messages.clear()
        values = {v.name: x for v, x in zip(real_inputs, reals, strict=True)}
        values.update({v.name: b for v, b in zip(bool_inputs, bools, strict=True)})
        if real_inputs:
            inst.fmu.setReal([v.valueReference for v in real_inputs], list(reals))
        if bool_inputs:
            inst.fmu.setBoolean([v.valueReference for v in bool_inputs], list(bools))
        if feedthrough:
            check_outputs("after setting the inputs", values)
        values["(doStep t, h)"] = (t, step)
        status = inst.status("DoStep", t, step, 1)
        assert status in (FMI_OK, FMI_WARNING, FMI_ERROR), (status, values, inst.messages)
        if status == FMI_ERROR:
            errors = inst.errors()
            assert errors and all(e.strip() for e in errors), (values, inst.messages)
            if not all(math.isfinite(x) for x in reals):
                assert any("must be finite" in e or "step size" in e for e in errors), errors
        key = {FMI_OK: "ok", FMI_WARNING: "warning", FMI_ERROR: "error (refused, named)"}[status]
        statuses[key] = statuses.get(key, 0) + 1
        check_outputs("after the step", values)

    try:
        one_vector()
    finally:
        inst.fmu.freeFMUstate(saved)
    assert seen[0] >= VECTORS_PER_FMU
    for key, n in statuses.items():
        tally("FMU input vectors by outcome", key, n)
    count(f"input vectors {name} ({label})",
          f"{seen[0]} ({', '.join(f'{k} {v}' for k, v in sorted(statuses.items()))})")
