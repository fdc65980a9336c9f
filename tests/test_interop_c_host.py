"""A plain C FMI 2.0 host (``tests/c_host/fmi2_host.c``, compiled here with the system ``cc``) loads
each FMU with ``dlopen`` and steps it; its values must equal FMPy driving the same FMU the same way.

The host runs in a subprocess with a scrubbed environment (``HOME`` only: no ``LD_PRELOAD``, no
Python on ``PATH``, no ``PYTHONHOME``), as a non-Python tool (Simulink, OMSimulator, a test bench)
starts it: the FMUs' binary finds and starts its Python by itself. Parameters come from the
paper scenarios, the constant inputs from the inputs each
instance receives at t = 0 in a run of our master.

Tolerance: none — both hosts pass the same doubles to the same FMU code, so the outputs must be
bit-identical (the host prints ``%.17g``, which reads back exactly).
"""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from interop_support import load, run_master, scrubbed_environment

C_SOURCE = Path(__file__).parent / "c_host" / "fmi2_host.c"
STEPS = 40

#: (scenario, instance) covering each of the six FMUs.
CASES = {
    "WmrPlant-kinematic": ("upcc", "plant"),
    "WmrPlant-dynamic": ("tlc", "plant"),
    "CameraSensor": ("upcc", "camera"),
    "ImageTrajectory": ("upcc", "trajectory"),
    "AvskcController": ("upcc", "controller"),
    "BaselineController": ("upcc-baseline", "controller"),
    "AvsdcController": ("tlc", "controller"),
}
#: Extra parameters: seeded pixel noise makes the camera's frames differ under a constant input.
EXTRA_PARAMETERS = {"CameraSensor": {"noise_std": 0.4, "noise_seed": 11}}
#: Constant inputs leave the baseline's (non-adaptive) command constant.
STATIC_UNDER_CONSTANT_INPUTS = {"BaselineController"}


@pytest.fixture(scope="module")
def c_host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    compiler = shutil.which("cc")
    assert compiler is not None, "the system C compiler (cc) is required for this test"
    exe = tmp_path_factory.mktemp("c_host") / "fmi2_host"
    subprocess.run([compiler, "-O2", "-Wall", "-Wextra", "-Werror", "-o", str(exe),
                    str(C_SOURCE), "-ldl"], check=True, capture_output=True, text=True)
    return exe


@pytest.fixture(scope="module")
def initial_inputs(built_fmus: dict[str, Path],
                   tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, float]]:
    """scenario -> {instance.input: value at t = 0} from a short run of our master."""
    result = {}
    for name in sorted({scenario for scenario, _ in CASES.values()}):
        scenario = load(name, "0.02")
        rows = run_master(scenario, tmp_path_factory.mktemp(name), built_fmus)
        result[name] = {str(c.target): float(rows[str(c.source)][0])
                        for c in scenario.connections}
    return result


def _assignments(md: Any, parameters: dict[str, Any], inputs: dict[str, float]) -> list[tuple]:
    """(type, value reference, value) to set before initialisation, in a fixed order."""
    variables = {v.name: v for v in md.modelVariables}
    out = []
    for name, value in [*parameters.items(), *inputs.items()]:
        var = variables[name]
        out.append((var.type, var.valueReference, value))
    return out


def _run_fmpy(md: Any, unzip: Path, assignments: list[tuple], step: float,
              outputs: list[int]) -> np.ndarray:
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="fmpy_host")
    fmu.instantiate()
    rows = []
    try:
        fmu.setupExperiment(startTime=0.0)
        for kind, vr, value in assignments:
            if kind == "Real":
                fmu.setReal([vr], [float(value)])
            elif kind == "Integer":
                fmu.setInteger([vr], [int(value)])
            elif kind == "Boolean":
                fmu.setBoolean([vr], [bool(value)])
            else:
                fmu.setString([vr], [str(value)])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        for k in range(STEPS + 1):
            if k > 0:
                fmu.doStep(currentCommunicationPoint=0.0 + (k - 1) * step,
                           communicationStepSize=step)
            rows.append([0.0 + k * step, *fmu.getReal(outputs)])
        fmu.terminate()
    finally:
        fmu.freeInstance()
    return np.array(rows)


def _c_argument(kind: str, vr: int, value: Any) -> str:
    if kind == "Real":
        return f"r:{vr}={float(value)!r}"
    if kind == "Integer":
        return f"i:{vr}={int(value)}"
    if kind == "Boolean":
        return f"b:{vr}={1 if value else 0}"
    return f"s:{vr}={value}"


@pytest.mark.parametrize("case", sorted(CASES))
def test_c_host_matches_fmpy(case: str, c_host: Path, built_fmus: dict[str, Path],
                             initial_inputs: dict[str, dict[str, float]], tmp_path: Path) -> None:
    scenario_name, instance = CASES[case]
    scenario = load(scenario_name)
    spec = scenario.instances[instance]
    fmu_path = built_fmus[spec.fmu]
    md = read_model_description(str(fmu_path))
    unzip = tmp_path / "unzipped"
    with zipfile.ZipFile(fmu_path) as zf:
        zf.extractall(unzip)
    prefix = f"{instance}."
    inputs = {k[len(prefix):]: v for k, v in initial_inputs[scenario_name].items()
              if k.startswith(prefix)}
    has_inputs = any(v.causality == "input" for v in md.modelVariables)
    assert bool(inputs) == has_inputs, "every instance with inputs gets them from the run"
    boolean_inputs = {v.name for v in md.modelVariables if v.type == "Boolean"}
    inputs = {k: (bool(v) if k in boolean_inputs else v) for k, v in inputs.items()}
    parameters = {**spec.parameters, **EXTRA_PARAMETERS.get(case, {})}
    assignments = _assignments(md, parameters, inputs)
    outputs = [v.valueReference for v in md.modelVariables
               if v.causality == "output" and v.type == "Real"]
    step = float(spec.step)

    binary = unzip / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    command = [str(c_host), str(binary), (unzip / "resources").as_uri(), md.guid, "0",
               repr(step), str(STEPS), *(_c_argument(*a) for a in assignments),
               "out=" + ",".join(map(str, outputs))]
    completed = subprocess.run(command, capture_output=True, text=True, timeout=120,
                               env=scrubbed_environment(), check=False)
    assert completed.returncode == 0, completed.stderr
    from_c = np.array([[float(x) for x in line.split(",")]
                       for line in completed.stdout.strip().splitlines()])
    from_fmpy = _run_fmpy(md, unzip, assignments, step, outputs)
    assert from_c.shape == (STEPS + 1, len(outputs) + 1)
    assert np.all(np.isfinite(from_c))
    evolves = np.ptp(from_c[:, 1:], axis=0).max() > 0
    assert evolves != (case in STATIC_UNDER_CONSTANT_INPUTS)
    np.testing.assert_array_equal(from_c, from_fmpy)
