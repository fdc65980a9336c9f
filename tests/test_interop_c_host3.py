"""The plain C FMI 3.0 host (``tests/c_host/fmi3_host.c``, compiled here with the system ``cc``)
runs each of our FMI 3.0 FMUs in a scrubbed environment (``HOME`` only: no Python on ``PATH``,
no ``LD_PRELOAD``), as a non-Python FMI 3.0 tool starts it: the FMUs' binary (our FMI 3.0
runtime) finds and starts its Python by itself.

- **Co-Simulation**, the six FMUs: the C host's rows must equal FMPy driving the FMI 2.0 twin
  the same way (``test_interop_c_host._run_fmpy``) bit for bit — the same slave code over the
  same model, so FMI 3.0 through a native host changes nothing.
- **Model Exchange**, ``WmrPlantME``: the C host integrates it by explicit Euler over the FMI 3.0
  ME functions; FMPy's ``FMU3Model`` driven through the same Euler recurrence in Python must give
  the same bits.

Parameters come from the paper scenarios, the constant inputs from a run of our master at t = 0
(the fixtures of ``test_interop_c_host``).
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fmpy import read_model_description
from interop_support import load, scrubbed_environment
from test_interop_c_host import (  # noqa: F401  (fixture re-used)
    CASES,
    EXTRA_PARAMETERS,
    STATIC_UNDER_CONSTANT_INPUTS,
    STEPS,
    _assignments,
    _run_fmpy,
    initial_inputs,
)

C_SOURCE = Path(__file__).parent / "c_host" / "fmi3_host.c"
RUNTIME_DIR = Path(__file__).parents[1] / "src" / "wmr_fmu" / "fmi_runtime"
#: the C host's assignment prefix of each FMI 3.0 type
PREFIX = {"Float64": "f", "Int32": "i", "Enumeration": "I", "Boolean": "b", "String": "s"}


@pytest.fixture(scope="module")
def c_host3(tmp_path_factory: pytest.TempPathFactory) -> Path:
    compiler = shutil.which("cc")
    assert compiler is not None, "the system C compiler (cc) is required for this test"
    exe = tmp_path_factory.mktemp("c_host3") / "fmi3_host"
    subprocess.run([compiler, "-O2", "-Wall", "-Wextra", "-I", str(RUNTIME_DIR), "-o", str(exe),
                    str(C_SOURCE), "-ldl"], check=True, capture_output=True, text=True)
    return exe


def _c_argument(kind: str, vr: int, value: Any) -> str:
    if kind == "Float64":
        return f"f:{vr}={float(value)!r}"
    if kind == "Boolean":
        return f"b:{vr}={1 if value else 0}"
    if kind in ("Int32", "Enumeration"):
        return f"{PREFIX[kind]}:{vr}={int(value)}"
    return f"s:{vr}={value}"


def _unzip(fmu: Path, where: Path) -> Path:
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(where)
    return where


def _run_c(c_host3: Path, mode: str, md3: Any, unzip: Path, assignments: list[tuple],
           step: float, outputs: list[int]) -> np.ndarray:
    identifier = (md3.coSimulation or md3.modelExchange).modelIdentifier
    binary = unzip / "binaries" / "x86_64-linux" / f"{identifier}.so"
    command = [str(c_host3), mode, str(binary), f"{unzip / 'resources'}/", md3.guid, "0",
               repr(step), str(STEPS), *(_c_argument(*a) for a in assignments),
               "out=" + ",".join(f"f:{vr}" for vr in outputs)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120,
                          env=scrubbed_environment(), check=False)
    assert done.returncode == 0, done.stderr
    return np.array([[float(x) for x in line.split(",")]
                     for line in done.stdout.strip().splitlines()])


@pytest.mark.parametrize("case", sorted(CASES))
def test_fmi3_c_host_matches_the_fmi2_twin(case: str, c_host3: Path, built_fmus: dict[str, Path],
                                           built_fmus3: dict[str, Path],
                                           initial_inputs: dict[str, dict[str, float]],  # noqa: F811
                                           tmp_path: Path) -> None:
    scenario_name, instance = CASES[case]
    spec = load(scenario_name).instances[instance]
    md2 = read_model_description(str(built_fmus[spec.fmu]))
    md3 = read_model_description(str(built_fmus3[spec.fmu]))
    assert md3.fmiVersion == "3.0"
    prefix = f"{instance}."
    inputs = {k[len(prefix):]: v for k, v in initial_inputs[scenario_name].items()
              if k.startswith(prefix)}
    boolean_inputs = {v.name for v in md2.modelVariables if v.type == "Boolean"}
    inputs = {k: (bool(v) if k in boolean_inputs else v) for k, v in inputs.items()}
    parameters = {**spec.parameters, **EXTRA_PARAMETERS.get(case, {})}
    names = [v.name for v in md2.modelVariables if v.causality == "output" and v.type == "Real"]
    by_name3 = {v.name: v for v in md3.modelVariables}
    assert all(by_name3[n].type == "Float64" for n in names)
    step = float(spec.step)

    from_c = _run_c(c_host3, "cs", md3, _unzip(built_fmus3[spec.fmu], tmp_path / "fmi3"),
                    _assignments(md3, parameters, inputs), step,
                    [by_name3[n].valueReference for n in names])
    by_name2 = {v.name: v for v in md2.modelVariables}
    from_fmi2 = _run_fmpy(md2, _unzip(built_fmus[spec.fmu], tmp_path / "fmi2"),
                          _assignments(md2, parameters, inputs), step,
                          [by_name2[n].valueReference for n in names])
    assert from_c.shape == (STEPS + 1, len(names) + 1)
    assert np.all(np.isfinite(from_c))
    evolves = np.ptp(from_c[:, 1:], axis=0).max() > 0
    assert evolves != (case in STATIC_UNDER_CONSTANT_INPUTS)
    np.testing.assert_array_equal(from_c, from_fmi2)


@pytest.mark.parametrize("scenario_name", ["upcc", "tlc"])
def test_fmi3_c_host_integrates_the_model_exchange_plant(
        scenario_name: str, c_host3: Path, built_fmus3: dict[str, Path],
        initial_inputs: dict[str, dict[str, float]], tmp_path: Path) -> None:  # noqa: F811
    """Explicit Euler over ``WmrPlantME`` in the C host equals the same recurrence over FMPy's
    ``FMU3Model`` bit for bit, and the plant moves."""
    from fmpy.fmi3 import FMU3Model

    spec = load(scenario_name).instances["plant"]
    md = read_model_description(str(built_fmus3["WmrPlantME"]))
    unzip = _unzip(built_fmus3["WmrPlantME"], tmp_path / "me")
    inputs = {k[len("plant."):]: v for k, v in initial_inputs[scenario_name].items()
              if k.startswith("plant.")}
    parameters = {k: v for k, v in spec.parameters.items() if k != "substeps"}
    assignments = _assignments(md, parameters, inputs)
    names = ("x_b", "y_b", "theta", "v", "omega", "x_p", "y_p")
    variables = {v.name: v for v in md.modelVariables}
    outputs = [variables[n].valueReference for n in names]
    step = float(spec.step)
    from_c = _run_c(c_host3, "me", md, unzip, assignments, step, outputs)

    fmu = FMU3Model(guid=md.guid, unzipDirectory=str(unzip),
                    modelIdentifier=md.modelExchange.modelIdentifier, instanceName="fmpy_me")
    fmu.instantiate()
    rows = []
    try:
        for kind, vr, value in assignments:
            if kind == "Float64":
                fmu.setFloat64([vr], [float(value)])
            elif kind == "Int32":
                fmu.setInt32([vr], [int(value)])
            elif kind == "Enumeration":
                fmu.setInt64([vr], [int(value)])
            elif kind == "Boolean":
                fmu.setBoolean([vr], [bool(value)])
            else:
                fmu.setString([vr], [str(value)])
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        fmu.updateDiscreteStates()
        fmu.enterContinuousTimeMode()
        n = md.numberOfContinuousStates
        assert n == 5
        x, dx = (ctypes.c_double * n)(), (ctypes.c_double * n)()
        fmu.getContinuousStates(x, n)
        rows.append([0.0, *fmu.getFloat64(outputs)])
        for k in range(STEPS):
            fmu.getContinuousStateDerivatives(dx, n)
            for i in range(n):
                x[i] += step * dx[i]
            fmu.setTime(0.0 + float(k + 1) * step)
            fmu.setContinuousStates(x, n)
            fmu.completedIntegratorStep()
            rows.append([0.0 + float(k + 1) * step, *fmu.getFloat64(outputs)])
        fmu.terminate()
    finally:
        fmu.freeInstance()
    from_fmpy = np.array(rows)
    assert from_c.shape == from_fmpy.shape == (STEPS + 1, len(names) + 1)
    assert from_c[-1, 1] != from_c[0, 1]  # x_b moved
    np.testing.assert_array_equal(from_c, from_fmpy)
