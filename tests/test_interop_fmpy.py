"""FMPy, a tool nobody here wrote, runs our FMUs and gets our answer.

1. ``fmpy.simulate_fmu`` runs each FMU alone, fed with input signals: the inputs that FMU received
   in a run of our master (Jacobi, all instances at one step, so every communication point is a
   recorded row). Its outputs must reproduce the master's recorded outputs of that instance.
   Tolerance: |Δ| ≤ 1e-9 + 1e-12·|value| in the output's unit (px, m, rad, m/s, N ...);
   measured: ≤ 6e-14 px (camera, trajectory), ≤ 2e-14 m (plant), ≤ 1e-15 m/s (AVSKC, baseline),
   4.3e-10 N on AVSDC forces of ~2e5 N (2e-15 relative). The only differences are FMPy's
   communication points ``start + n·h`` and step sizes ``t₊ − t`` being a few ulp away from the
   master's exact ones. The FMI 3.0 variants (``build_all(fmi=3)``) replay the same runs of the
   FMI 2.0 FMUs to the same tolerance.
2. ``fmpy.ssp.simulation.simulate_ssp`` runs an exported system. Its limits: one step size for all
   components, parameters passed separately (the SSD's ParameterBindings are not applied, String
   parameters cannot be set at all), every connector starts at 0.0 (no initial propagation), a row
   labelled t holds the values after the step from t. So it agrees with our master only after the
   start-up transient of its zero start: measured 0.021 px at t = 1 s and 5e-4 px at 2 s on pcc.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from interop_support import equal_rates, load, resolver, run_master, with_coupling

from wmr_fmu import ssp

ABSOLUTE_TOLERANCE = 1e-9
RELATIVE_TOLERANCE = 1e-12

#: scenario -> (common step, stop time): upcc covers the kinematic plant, camera, trajectory and
#: AVSKC, upcc-baseline the baseline controller, tlc the dynamic plant and AVSDC.
REPLAYS = {"upcc": ("0.01", "1"), "upcc-baseline": ("0.01", "1"), "tlc": ("0.0001", "0.02")}


@pytest.fixture(scope="module")
def master_runs(built_fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict:
    runs = {}
    for name, (step, stop) in REPLAYS.items():
        scenario = with_coupling(equal_rates(load(name, stop), step, output_interval=step),
                                 "jacobi")
        runs[name] = (scenario, run_master(scenario, tmp_path_factory.mktemp(name), built_fmus))
    return runs


REPLAY_CASES = [(s, i) for s in REPLAYS for i in ("plant", "camera", "trajectory", "controller")
                if not (s != "upcc" and i in ("camera", "trajectory"))]


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize(("scenario_name", "instance"), REPLAY_CASES)
def test_simulate_fmu_reproduces_the_master(
    scenario_name: str, instance: str, fmi: int, master_runs: dict, built_by_version
) -> None:
    scenario, ours = master_runs[scenario_name]
    spec = scenario.instances[instance]
    fmu = built_by_version(fmi)[spec.fmu]
    md = read_model_description(str(fmu))
    variables = {v.name: v for v in md.modelVariables}
    feeds = [(c.target.variable, str(c.source)) for c in scenario.connections
             if c.target.instance == instance]
    signals = None
    if feeds:
        dtype = [("time", np.float64)] + [
            (name, np.bool_ if variables[name].type == "Boolean" else np.float64)
            for name, _ in feeds]
        signals = np.zeros(len(ours["time"]), dtype=dtype)
        signals["time"] = ours["time"]
        for name, source in feeds:
            signals[name] = ours[source]
    outputs = [v.name for v in md.modelVariables
               if v.causality == "output" and v.type in ("Real", "Float64")]
    step = float(spec.step)
    result = simulate_fmu(
        str(fmu), start_time=float(scenario.start_time), stop_time=float(scenario.stop_time),
        output_interval=step, start_values=dict(spec.parameters), input=signals,
        output=outputs, fmi_type="CoSimulation",
    )
    assert len(result) == len(ours["time"])
    np.testing.assert_allclose(result["time"], ours["time"], rtol=0, atol=1e-12)
    for name in outputs:
        np.testing.assert_allclose(result[name], ours[f"{instance}.{name}"],
                                   rtol=RELATIVE_TOLERANCE, atol=ABSOLUTE_TOLERANCE,
                                   err_msg=f"{instance}.{name}")
    moving = [n for n in outputs if np.ptp(ours[f"{instance}.{n}"]) > 0]
    assert moving, "the replayed outputs should change over the run"


def test_simulate_ssp_runs_an_exported_system(built_fmus: dict[str, Path], tmp_path: Path) -> None:
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet

    scenario = with_coupling(equal_rates(load("pcc", "2"), "0.01"), "jacobi")
    ours = run_master(scenario, tmp_path / "ours", built_fmus)
    archive = ssp.export_ssp(scenario, tmp_path / "pcc.ssp", resolve_fmu=resolver(built_fmus))
    parameters = ParameterSet(name="pcc")
    for name, spec in scenario.instances.items():
        md = read_model_description(str(built_fmus[spec.fmu]))
        variables = {v.name: v for v in md.modelVariables}
        for key, value in spec.parameters.items():
            var = variables[key]
            if var.type == "String":
                # simulate_ssp cannot set String parameters: pcc only uses their defaults
                assert value == var.start, (name, key)
                continue
            parameters.parameters.append(Parameter(name=f"{name}.{key}", type=var.type,
                                                   value=value))
    theirs = simulate_ssp(str(archive), stop_time=2.0, step_size=0.01, parameter_set=parameters)
    assert len(theirs) == 200
    for column in ("camera.u", "camera.v"):
        after_step = ours[column][1:201]  # FMPy's row t holds the values after the step from t
        difference = np.abs(theirs[column] - after_step)
        assert difference[0] > 1.0, "FMPy starts every connector at 0 (x_p = y_p = 0)"
        assert difference[100:].max() <= 0.05, column  # t >= 1 s: measured 0.021 / 0.024 px
        assert difference[-1] <= 2e-3, column  # t = 2 s: measured 4.7e-4 / 3.8e-4 px
