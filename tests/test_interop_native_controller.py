"""A controller from another tool: the native C FMU of ``tests/native_fmus/`` swaps in by one line.

``NativeIbvsController`` is plain C against the standard FMI 2.0 headers with a hand-written
``modelDescription.xml`` (no Python, nothing of wmr-fmu inside), implementing the published
kinematic controller contract with the calibrated IBVS law (24) of ``BaselineController``
(estimates frozen at ``phi_*_initial``). The tests check that it *is* the contract (ports equal
BaselineController's, defaults equal, sample by sample equal including the visibility hold), that
it is a sane FMU (fmpy validate, NULL/invalid calls, FMU state, every allocation freed), and that
``upcc-baseline`` with only the controller's ``fmu =`` line pointing at it gives BaselineController's
result through our master, through the exported SSP in our master and in libcosim.

Measured (upcc-baseline, 20 s, 2001 rows): camera.u, camera.v bit-identical (max |Δ| = 0 px) in
all three hosts; every output column identical except ``controller.image_error_norm`` (C's libm
``hypot`` vs Python's ``math.hypot``: ≤ 3.5e-18 px in our master, ≤ 3.6e-15 px in libcosim).
"""

from __future__ import annotations

import ctypes
import json
import math
import zipfile
from ctypes import byref, c_size_t, c_void_p
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import FMI_ERROR, FMI_OK, FmuInstance
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2FMUstate,
)
from fmpy.logging import addLoggerProxy
from fmpy.validation import validate_fmu
from interop_support import SCENARIOS, max_difference, read_csv, run_libcosim
from reliability.support import run_cli, scenario_on

from wmr_fmu.scenario import load_scenario

#: The agreement the issue asks for on the image point (camera u, v) [px].
IMAGE_TOLERANCE_PX = 1e-9
IMAGE_POINT = ("camera.u", "camera.v")
CONTROLLER_LINE = 'fmu = "BaselineController"'


def _controller_parameters() -> dict[str, float]:
    """The controller parameters of upcc-baseline (its estimates rule expanded)."""
    scenario = load_scenario(SCENARIOS / "upcc-baseline.toml")
    return dict(scenario.instances["controller"].parameters)


# ------------------------------------------------------------------------- the contract
_BASE_UNIT = ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset")


def _ports(fmu: Path) -> list[tuple[Any, ...]]:
    md = read_model_description(str(fmu))
    units = {u.name: tuple(getattr(u.baseUnit, k) for k in _BASE_UNIT) if u.baseUnit else ()
             for u in md.unitDefinitions}
    ports = []
    for v in md.modelVariables:
        start = None
        if v.causality == "input":
            start = float(v.start) if v.type == "Real" else v.start
        ports.append((v.name, v.type, v.causality, v.variability, v.initial, v.unit,
                      units.get(v.unit) if v.unit else None, start))
    return ports


def test_ports_equal_baseline_controller(built_fmus: dict[str, Path],
                                         native_controller_fmu: Path) -> None:
    """Names, order, types, causalities, variabilities, initial, units (and their base units),
    input starts and the declared direct feed-through of the hand-written modelDescription.xml
    are BaselineController's; parameter starts agree (ours are written with 16 digits)."""
    theirs, ours = _ports(native_controller_fmu), _ports(built_fmus["BaselineController"])
    assert [p[0] for p in theirs] == [p[0] for p in ours]
    assert theirs == ours
    md_native = read_model_description(str(native_controller_fmu))
    md_ours = read_model_description(str(built_fmus["BaselineController"]))

    def feedthrough(md: Any) -> dict[str, list[str]]:
        return {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}

    assert feedthrough(md_native) == feedthrough(md_ours)
    assert len(feedthrough(md_native)) == 20 and len(feedthrough(md_native)["v_cmd"]) == 12
    starts = {v.name: float(v.start) for v in md_ours.modelVariables if v.causality == "parameter"}
    for v in md_native.modelVariables:
        if v.causality == "parameter":
            assert float(v.start) == pytest.approx(starts[v.name], rel=1e-15, abs=0.0), v.name
    assert md_native.generationTool == "hand-written C (cc)"  # not a pythonfmu build
    assert md_native.coSimulation.canGetAndSetFMUstate


def test_fmpy_and_wmr_fmu_validate_are_clean(native_controller_fmu: Path) -> None:
    assert validate_fmu(str(native_controller_fmu)) == []
    run = run_cli("validate", str(native_controller_fmu))
    assert run.returncode == 0, run.stderr
    assert "no problems found" in run.stdout


# ------------------------------------------------------------------------- sample by sample
def _inputs(rng: np.random.Generator) -> dict[str, float]:
    return {
        "u": 310.0 + 30.0 * rng.standard_normal(), "v": 340.0 + 30.0 * rng.standard_normal(),
        "u_d": 310.0 + 10.0 * rng.standard_normal(), "v_d": 340.0 + 10.0 * rng.standard_normal(),
        "u_d_dot": 10.0 * rng.standard_normal(), "v_d_dot": 10.0 * rng.standard_normal(),
        "u_d_ddot": 10.0 * rng.standard_normal(), "v_d_ddot": 10.0 * rng.standard_normal(),
        "theta": rng.uniform(-math.pi, math.pi), "x_b": rng.uniform(-1, 1),
        "y_b": rng.uniform(-1, 1),
    }


def _assert_same_outputs(native: FmuInstance, baseline: FmuInstance, where: str) -> float:
    a, b = native.outputs(), baseline.outputs()
    assert a.keys() == b.keys()
    worst = 0.0
    for name, value in b.items():
        if name == "projection_active":
            assert a[name] is value is False, where
            continue
        assert a[name] == pytest.approx(value, rel=1e-12, abs=1e-12), f"{where}: {name}"
        worst = max(worst, abs(a[name] - value))
    return worst


def test_defaults_and_every_sample_equal_baseline(built_fmus: dict[str, Path],
                                                  native_controller_fmu: Path,
                                                  fmu_instance: Any) -> None:
    """Default parameter values (read back through fmi2GetReal), then 300 samples of random
    inputs with the upcc controller parameters: every output equal at every communication point,
    including samples without a measurement (``visible`` false: command, image error and depth
    held from the last visible sample) and inputs set twice before one step (the output follows
    the latest inputs, the step holds the command of the latest)."""
    defaults_native = fmu_instance(native_controller_fmu)
    defaults_ours = fmu_instance(built_fmus["BaselineController"])
    for name, v in defaults_ours.variables.items():
        if v.causality == "parameter":
            assert defaults_native.get(name) == defaults_ours.get(name), name

    rng = np.random.default_rng(16)
    native = fmu_instance(native_controller_fmu)
    baseline = fmu_instance(built_fmus["BaselineController"])
    first = {**_controller_parameters(), **_inputs(rng), "visible": True}
    assert native.initialize(**first) == FMI_OK, native.messages
    assert baseline.initialize(**first) == FMI_OK, baseline.messages
    worst = _assert_same_outputs(native, baseline, "after initialisation")
    hidden = set(range(60, 90)) | {150, 151, 200}
    h = 0.01
    for k in range(1, 300):
        sample = {**_inputs(rng), "visible": k not in hidden}
        for inst in (native, baseline):
            inst.set(**sample)
        worst = max(worst, _assert_same_outputs(native, baseline, f"sample {k}"))
        if k % 7 == 0:  # the master may set the inputs again before stepping
            again = {**_inputs(rng), "visible": sample["visible"]}
            for inst in (native, baseline):
                inst.set(**again)
            worst = max(worst, _assert_same_outputs(native, baseline, f"sample {k} again"))
        assert native.step(h) == FMI_OK, native.messages
        assert baseline.step(h) == FMI_OK, baseline.messages
        if k in hidden:  # held from the last visible sample: the step changed nothing visible
            worst = max(worst, _assert_same_outputs(native, baseline, f"after step {k}"))
    assert worst < 1e-12
    assert native.errors(at_least=1) == []


@pytest.mark.parametrize("case", ["no_measurement", "singular", "bad_bound", "nan_parameter"])
def test_initialisation_errors_are_baselines(case: str, built_fmus: dict[str, Path],
                                             native_controller_fmu: Path,
                                             fmu_instance: Any) -> None:
    """The same parameter sets and inputs are refused by both, with fmi2Error and a message
    naming the fault; afterwards fmi2DoStep is refused (the instance is in an error state)."""
    rng = np.random.default_rng(3)
    values: dict[str, Any] = {**_controller_parameters(), **_inputs(rng), "visible": True}
    expected = {
        "no_measurement": "no measurement at the start",
        "singular": "is singular",
        "bad_bound": "phi_a_initial_1",
        "nan_parameter": "'alpha'",
    }[case]
    if case == "no_measurement":
        values["visible"] = False
    elif case == "singular":  # N̂_a = 0 and N̂_b = 0: no command exists
        for i in range(1, 9):
            values.update({f"phi_a_initial_{i}": 0.0, f"phi_a_lower_{i}": 0.0,
                           f"phi_a_upper_{i}": 0.0})
    elif case == "bad_bound":
        values["phi_a_initial_1"] = values["phi_a_upper_1"] + 1.0
    else:
        values["alpha"] = float("nan")
    for fmu in (native_controller_fmu, built_fmus["BaselineController"]):
        inst = fmu_instance(fmu)
        assert inst.initialize(**values) == FMI_ERROR, (fmu.name, inst.messages)
        assert any(expected in m for m in inst.errors()), (fmu.name, inst.messages)
        assert inst.step(0.01) == FMI_ERROR
        assert any("error state" in m or "before initialization" in m
                   for m in inst.errors()[-1:]), (fmu.name, inst.messages)


# ------------------------------------------------------------------------- a sane FMU
class _CountingCallbacks:
    """Host callbacks that record every allocation the FMU makes and every message it logs."""

    def __init__(self) -> None:
        libc = ctypes.CDLL(None)
        libc.calloc.restype = c_void_p
        libc.calloc.argtypes = [c_size_t, c_size_t]
        libc.free.argtypes = [c_void_p]
        self.live: set[int] = set()
        self.allocations = 0
        self.messages: list[tuple[int, str]] = []

        def allocate(n: int, size: int) -> int:
            pointer = libc.calloc(n, size)
            self.live.add(pointer)
            self.allocations += 1
            return pointer

        def release(pointer: int | None) -> None:
            if pointer:
                assert pointer in self.live, "freeMemory of a pointer the FMU never allocated"
                self.live.discard(pointer)
                libc.free(pointer)

        def logger(_env: c_void_p, _name: bytes, status: int, _cat: bytes, message: bytes) -> None:
            self.messages.append((status, message.decode("utf-8", "replace")))

        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(allocate)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(release)
        addLoggerProxy(byref(self.callbacks))  # formats the FMU's printf-style message

    def last(self) -> str:
        return self.messages[-1][1] if self.messages else ""


def _raw(fmu: FMU2Slave, function: str, component: Any, *args: Any) -> int:
    """``fmi2<function>`` with an explicit component pointer; its status (FMPy raises on
    Error)."""
    try:
        return int(getattr(fmu, f"fmi2{function}")(component, *args))
    except FMICallException as exc:
        return exc.status


@pytest.fixture
def native_slave(native_controller_fmu: Path, tmp_path: Path):
    md = read_model_description(str(native_controller_fmu))
    unzipped = extract(str(native_controller_fmu), str(tmp_path / "native"))
    host = _CountingCallbacks()
    slaves: list[FMU2Slave] = []

    def make(guid: str = md.guid) -> FMU2Slave:
        slave = FMU2Slave(guid=guid, unzipDirectory=unzipped,
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName="native")
        slaves.append(slave)
        return slave

    yield make, host, {v.name: v.valueReference for v in md.modelVariables}
    for slave in slaves:
        if slave.component:
            slave.freeInstance()
    assert host.live == set(), f"{len(host.live)} allocations never freed"


def test_null_and_invalid_calls_are_errors_with_a_message(native_slave: Any) -> None:
    make, host, vr = native_slave
    # instantiation refused, with one message naming the fault
    wrong = make(guid="{00000000-0000-0000-0000-000000000000}")
    with pytest.raises(Exception, match="instantiate"):
        wrong.instantiate(callbacks=host.callbacks, loggingOn=True)
    assert "GUID" in host.last() and host.messages[-1][0] == FMI_ERROR
    wrong.component = None

    slave = make()
    slave.instantiate(callbacks=host.callbacks, loggingOn=False)
    c = slave.component
    real = (ctypes.c_uint * 1)(vr["v_cmd"])
    value = (ctypes.c_double * 1)()
    # a NULL instance: fmi2Error, nothing to log to
    for function, args in (("DoStep", (0.0, 0.01, 1)), ("GetReal", (real, 1, value)),
                           ("ExitInitializationMode", ()), ("Reset", ())):
        assert _raw(slave, function, None, *args) == FMI_ERROR, function
    slave.fmi2FreeInstance(None)  # no crash
    # calls out of order or with bad arguments: fmi2Error and a message naming the fault
    cases = [
        ("DoStep", (0.0, 0.01, 1), "fmi2DoStep: not allowed when instantiated"),
        ("GetReal", ((ctypes.c_uint * 1)(999), 1, value), "value reference 999"),
        ("GetReal", (None, 1, value), "NULL value reference"),
        ("SetReal", (real, 1, value), "'v_cmd' is an output"),
        ("GetString", ((ctypes.c_uint * 1)(0), 1, (ctypes.c_char_p * 1)()),
         "value reference 0 is not a variable of this type"),
        ("SetDebugLogging", (1, 1, (ctypes.c_char_p * 1)(b"logNothing")),
         "unknown log category 'logNothing'"),
        ("GetDirectionalDerivative", (real, 1, real, 1, value, value), "not provided"),
        ("CancelStep", (), "never runs asynchronously"),
        ("ExitInitializationMode", (), "not in Initialization Mode"),
    ]
    for function, args, message in cases:
        before = len(host.messages)
        assert _raw(slave, function, c, *args) == FMI_ERROR, function
        assert len(host.messages) == before + 1 and message in host.last(), (function,
                                                                              host.messages)
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()  # defaults, visible true, inputs 0: a command exists
    alpha = (ctypes.c_uint * 1)(vr["alpha"])
    assert _raw(slave, "SetReal", c, alpha, 1, (ctypes.c_double * 1)(5.0)) == FMI_ERROR
    assert "parameter 'alpha' is fixed after initialization" in host.last()
    assert _raw(slave, "DoStep", c, 0.0, -0.01, 1) == FMI_ERROR
    assert "step size must be > 0" in host.last()
    assert _raw(slave, "DoStep", c, 0.0, 0.01, 1) == FMI_ERROR  # refused after an error
    assert "error state" in host.last()
    assert _raw(slave, "Reset", c) == FMI_OK  # and usable again after fmi2Reset
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.doStep(0.0, 0.01)
    u = (ctypes.c_uint * 1)(vr["u"])
    assert _raw(slave, "SetReal", c, u, 1, (ctypes.c_double * 1)(math.nan)) == FMI_OK
    assert _raw(slave, "DoStep", c, 0.01, 0.01, 1) == FMI_ERROR
    assert "input 'u' is nan" in host.last()
    slave.terminate()
    slave.freeInstance()
    slave.component = None


def test_fmu_state_replays_and_every_allocation_is_freed(native_slave: Any) -> None:
    """fmi2Get/SetFMUstate and (de)serialisation restore the instance exactly (the replay after
    a restore gives the same outputs); a foreign byte string is refused; the counting host sees
    every allocation freed by fmi2FreeFMUstate / fmi2FreeInstance."""
    make, host, vr = native_slave
    slave = make()
    slave.instantiate(callbacks=host.callbacks, loggingOn=True)
    names = ("u", "v", "u_d", "v_d", "u_d_dot", "v_d_dot", "theta", "x_b", "y_b")
    outputs = [vr[n] for n in ("v_cmd", "omega_cmd", "image_error_u", "depth_estimate")]
    rng = np.random.default_rng(5)

    def sample() -> list[float]:
        return list(_inputs(rng)[n] for n in names)

    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setReal([vr[n] for n in names], sample())
    slave.exitInitializationMode()
    samples = [sample() for _ in range(20)]
    visible = [i not in (5, 6, 13) for i in range(20)]

    def replay(t0: float, rows: range) -> list[list[float]]:
        out = []
        for k in rows:
            slave.setReal([vr[n] for n in names], samples[k])
            slave.setBoolean([vr["visible"]], [visible[k]])
            active = bool(slave.getBoolean([vr["projection_active"]])[0])
            out.append([*slave.getReal(outputs), active])
            slave.doStep(t0 + 0.01 * (k - rows.start), 0.01)
        return out

    replay(0.0, range(0, 4))
    state = slave.getFMUstate()
    serialized = slave.serializeFMUstate(state)
    first = replay(0.04, range(4, 20))
    slave.setFMUstate(state)
    assert replay(0.04, range(4, 20)) == first
    restored = slave.deSerializeFMUstate(serialized)
    slave.setFMUstate(restored)
    assert replay(0.04, range(4, 20)) == first
    assert _raw(slave, "GetRealStatus", slave.component, 2, byref(ctypes.c_double())) == FMI_OK
    foreign = fmi2FMUstate()
    garbage = ctypes.create_string_buffer(b"WMRFMU-STATE-1\n" + bytes(64))
    assert _raw(slave, "DeSerializeFMUstate", slave.component, garbage, len(garbage),
                byref(foreign)) == FMI_ERROR
    assert "not a serialised NativeIbvsController state" in host.last()
    slave.freeFMUstate(state)
    slave.freeFMUstate(restored)
    assert host.allocations >= 4 and len(host.live) == 2  # the instance and its name
    slave.terminate()
    slave.freeInstance()
    slave.component = None
    assert host.live == set()


# ------------------------------------------------------------------------- swapped into upcc
@pytest.fixture(scope="module")
def swapped(built_fmus: dict[str, Path], native_controller_fmu: Path,
            tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """upcc-baseline on the session's FMUs, and the same file with the controller's ``fmu =``
    line pointing at the native FMU (the only line that differs)."""
    folder = tmp_path_factory.mktemp("swap")
    baseline = scenario_on("upcc-baseline", built_fmus, folder / "baseline")
    text = baseline.read_text(encoding="utf-8")
    ours = f'fmu = "{built_fmus["BaselineController"]}"'
    assert text.count(ours) == 1 and CONTROLLER_LINE in (SCENARIOS / "upcc-baseline.toml").read_text()
    native = folder / "native" / "upcc-native.toml"
    native.parent.mkdir()
    native.write_text(text.replace(ours, f'fmu = "{native_controller_fmu}"'), encoding="utf-8")
    changed = [(a, b) for a, b in zip(text.splitlines(), native.read_text().splitlines(),
                                      strict=True) if a != b]
    assert len(changed) == 1, changed
    return {"baseline": baseline, "native": native, "folder": folder}


def _run(scenario: Path, out: Path) -> dict[str, np.ndarray]:
    run = run_cli("run", str(scenario), "--out", str(out), "--no-plots", "--no-progress")
    assert run.returncode == 0, run.stderr
    assert json.loads((out / "meta.json").read_text())["status"] == "ok"
    return read_csv(out / "result.csv")


def _agreement(ours: dict[str, np.ndarray], theirs: dict[str, np.ndarray]) -> dict[str, float]:
    assert set(ours) == set(theirs)
    assert len(theirs["time"]) >= 2000
    image = max_difference(ours, theirs, IMAGE_POINT)
    assert max(image.values()) <= IMAGE_TOLERANCE_PX, image
    for column in ours:
        if column != "time":
            np.testing.assert_allclose(theirs[column], ours[column], rtol=1e-12, atol=1e-12,
                                       err_msg=column)
    moved = np.ptp(theirs["camera.u"]) + np.ptp(theirs["camera.v"])
    assert moved > 1.0, "the image point moves during the run"
    return image


def test_swapped_in_by_one_line_matches_baseline_in_our_master(swapped: dict[str, Path]) -> None:
    """(a) the whole 20 s run: camera.u/v within 1e-9 px of BaselineController's (measured 0)."""
    folder = swapped["folder"]
    baseline = _run(swapped["baseline"], folder / "run-baseline")
    native = _run(swapped["native"], folder / "run-native")
    image = _agreement(baseline, native)
    print(f"native controller in our master: max |Δu|, |Δv| = {image} px")
    meta = json.loads((folder / "run-native" / "meta.json").read_text())
    assert meta["instances"]["controller"]["model"] == "NativeIbvsController"
    assert meta["order"] == ["camera", "controller", "plant", "trajectory"]  # feed-through seen


@pytest.fixture(scope="module")
def exported(swapped: dict[str, Path]) -> dict[str, Path]:
    folder = swapped["folder"]
    out = {}
    for name in ("baseline", "native"):
        archive = folder / f"{name}.ssp"
        run = run_cli("export-ssp", str(swapped[name]), "-o", str(archive))
        assert run.returncode == 0, run.stderr
        out[name] = archive
    with zipfile.ZipFile(out["native"]) as archive:  # the C FMU travels inside the archive
        assert "resources/NativeIbvsController.fmu" in archive.namelist()
    return out


def test_exported_ssp_through_our_master_matches_baseline(swapped: dict[str, Path],
                                                           exported: dict[str, Path]) -> None:
    """(c) ``wmr-fmu run native.ssp`` (the native FMU inside the archive) against the baseline
    scenario run from its TOML."""
    folder = swapped["folder"]
    baseline = _run(swapped["baseline"], folder / "ssp-baseline")
    native = _run(exported["native"], folder / "ssp-native")
    image = _agreement(baseline, native)
    print(f"native controller, exported SSP in our master: max |Δu|, |Δv| = {image} px")


def test_exported_ssp_through_libcosim_matches_baseline(swapped: dict[str, Path],
                                                        exported: dict[str, Path]) -> None:
    """(b) libcosim runs both exported archives (its own sample-and-hold Jacobi scheme): the
    native controller's image point equals BaselineController's."""
    folder = swapped["folder"]
    results = {}
    for name, archive in exported.items():
        completed = run_libcosim(archive, folder / f"libcosim-{name}", None)
        assert completed.returncode == 0, completed.stderr[-2000:]
        meta = json.loads((folder / f"libcosim-{name}" / "meta.json").read_text())
        assert meta["tool"] == "libcosim" and meta["status"] == "ok"
        results[name] = read_csv(folder / f"libcosim-{name}" / "result.csv")
    image = _agreement(results["baseline"], results["native"])
    print(f"native controller in libcosim: max |Δu|, |Δv| = {image} px")


def test_a_native_controller_error_stops_our_master_with_its_message(
        swapped: dict[str, Path]) -> None:
    """fmi2Error from the native FMU (not a pythonfmu status) ends the run like ours: exit 2,
    one error line naming the instance, the call and the FMU's message; meta.json failed."""
    out = swapped["folder"] / "fail"
    run = run_cli("run", str(swapped["native"]), "--out", str(out), "--no-plots", "--no-progress",
                  "--set", "controller.alpha=0", "--stop-time", "1")
    assert run.returncode == 2, run.stderr
    errors = run.error_lines()
    assert len(errors) == 1, run.stderr
    assert "instance 'controller' returned Error from fmi2ExitInitializationMode" in errors[0]
    assert "alpha must be > 0" in errors[0]
    assert "Traceback" not in run.stderr
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "failed"


def test_a_controller_without_fmu_state_runs_in_our_master(swapped: dict[str, Path],
                                                           tmp_path: Path) -> None:
    """The master needs no FMU state: the same C controller declaring
    ``canGetAndSetFMUstate="false"`` runs the swapped scenario (1 s) with the same result."""
    from native_fmu_support import build_native_controller

    stateless = build_native_controller(tmp_path / "stateless", fmu_state=False)
    assert not read_model_description(str(stateless)).coSimulation.canGetAndSetFMUstate
    native_text = swapped["native"].read_text(encoding="utf-8")
    scenario = tmp_path / "upcc-stateless.toml"
    line = next(x for x in native_text.splitlines() if "NativeIbvsController.fmu" in x)
    scenario.write_text(native_text.replace(line, f'fmu = "{stateless}"'), encoding="utf-8")
    short = tmp_path / "upcc-native-1s.toml"
    short.write_text(native_text, encoding="utf-8")
    results = []
    for path in (short, scenario):
        run = run_cli("run", str(path), "--out", str(tmp_path / path.stem), "--no-plots",
                      "--no-progress", "--stop-time", "1")
        assert run.returncode == 0, run.stderr
        results.append(read_csv(tmp_path / path.stem / "result.csv"))
    assert max(max_difference(*results, IMAGE_POINT).values()) == 0.0
