"""Hosts that set only Real and Integer variables: the choices' Integer companions (issue 16).

Every String or Boolean choice of our FMUs (``preset``, ``mode``, ``shape``,
``velocity_estimator``, ``phi_d_bounded``) has an Integer companion ``<name>_code`` declared from
one table (:mod:`wmr_fmu.model.choices`): 0 = use the String/Boolean, 1..n = the items in order.

1. The companions are in every FMU's modelDescription as the table says, after every other port
   (the value references of the older ports did not move), and each code runs exactly what its
   String/Boolean runs; a code and a String that disagree are fmi2Error naming both.
2. FMPy's ``simulate_ssp`` runs the exported ``upcc.ssp`` with the SSD's own parameter values
   (our export writes the codes, so nothing has to be dropped) and gets our answer within its
   known limits (one step size for every FMU; every connector starts at 0.0):
   - against our master at that single step (0.01 s, Jacobi): from t = 2 s within 0.02 px,
     measured 0.0049 px (u) and 0.0054 px (v); at t = 20 s within 0.01 px, measured 0.0029 and
     0.0032 px. What is left is the zero start: in the first steps the camera sees
     x_p = y_p = 0 and the controllers visible = false (> 1 px); the adaptation keeps a trace of
     it (parameter drift of a non-identifiable estimate, 3e-3 px after 20 s).
   - against our master at the scenario's own rates (plant 200 Hz, Gauss-Seidel): from t = 2 s
     within 0.1 px, measured 0.023 px (u) and 0.036 px (v); at t = 20 s within 0.05 px, measured
     0.012 and 0.019 px. The tolerance is about 3× the measurement and well below what a wrong
     camera costs: with the String ``preset`` dropped (what the archives written before the
     companions forced), the PCC camera runs with UPCC estimates: 0.76 px (v) from t = 2 s,
     0.68 px at 20 s, 28 px in the first second, 0.29 m in x_b.
3. A host that sets only Real and Integer variables (FMPy's low-level ``FMU2Slave``; setString and
   setBoolean are never called, Boolean connections are left out so the controllers' ``visible``
   keeps its start value true) runs all six FMUs from exported archives (upcc, upcc-baseline, tcc:
   every choice, the dynamic plant and the AVSDC with ``phi_d_bounded``) and gets our Jacobi
   master's result bit for bit.
"""

from __future__ import annotations

import shutil
import zipfile
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from conftest import FMI_ERROR, FMI_OK, FMI_WARNING, FmuInstance
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd
from interop_support import equal_rates, load, resolver, run_master, with_coupling

from wmr_fmu import ssp
from wmr_fmu.model.choices import CHOICES, Choice

#: FMU → its choices (as the slave scripts declare them).
FMU_CHOICES = {
    "CameraSensor": ("preset",),
    "WmrPlant": ("mode",),
    "ImageTrajectory": ("shape",),
    "AvsdcController": ("velocity_estimator", "phi_d_bounded"),
    "AvskcController": (),
    "BaselineController": (),
}


# --------------------------------------------------------------------------- 1. the companions
@pytest.mark.parametrize("fmu_name", list(FMU_CHOICES))
def test_companions_are_declared_from_the_table_after_every_port(
    fmu_name: str, built_fmus: dict[str, Path]
) -> None:
    md = read_model_description(str(built_fmus[fmu_name]))
    variables = {v.name: v for v in md.modelVariables}
    companions = [v for v in md.modelVariables if v.name.endswith("_code")]
    assert [v.name for v in companions] == [CHOICES[n].code_name for n in FMU_CHOICES[fmu_name]]
    others = [v.valueReference for v in md.modelVariables if v not in companions]
    for name in FMU_CHOICES[fmu_name]:
        choice = CHOICES[name]
        var, code = variables[name], variables[choice.code_name]
        assert (var.type, var.causality, var.start) == (choice.kind, "parameter", choice.default)
        assert choice.code_name in var.description
        assert (code.type, code.causality, code.variability) == ("Integer", "parameter", "fixed")
        assert (code.start, code.min, code.max) == ("0", "0", str(len(choice.items)))
        assert code.description == choice.code_description()
        for k, item in enumerate(choice.items, 1):
            assert f"{k} = {item.name}" in code.description
        assert code.valueReference > max(others)  # appended: older references unchanged


def test_choice_table_resolution() -> None:
    preset = CHOICES["preset"]
    assert preset.names == ("pcc", "upcc", "custom") and preset.code_name == "preset_code"
    assert preset.resolve("upcc", 0) == "upcc"
    assert preset.resolve("pcc", 2) == "upcc"  # the String at its default: the code selects
    assert preset.resolve("UPCC", 2) == "upcc"  # the camera's preset ignores case
    with pytest.raises(ValueError, match=r"preset = 'custom' and preset_code = 2 \('upcc'\)"):
        preset.resolve("custom", 2)
    with pytest.raises(ValueError, match=r"preset_code must be 0 \(use preset\) or 1\.\.3"):
        preset.resolve("pcc", 4)
    bounded = CHOICES["phi_d_bounded"]
    assert bounded.resolve(False, 2) is True and bounded.resolve(True, 0) is True
    assert bounded.code_of(True) == 2 and bounded.code_of(False) == 1
    with pytest.raises(ValueError, match="phi_d_bounded = True and phi_d_bounded_code = 1"):
        bounded.resolve(True, 1)
    with pytest.raises(ValueError, match="has the items false, true"):
        Choice("x", CHOICES["mode"].items, "kinematic", "x", kind="Boolean")


def _outputs_after_steps(inst: FmuInstance, parameters: dict, h: float, n: int) -> list[tuple]:
    assert inst.initialize(**parameters) <= FMI_WARNING, inst.messages  # ignored: a warning
    reals = [v for v, var in inst.variables.items() if var.causality == "output"
             and var.type == "Real"]
    rows = [tuple(inst.get(name) for name in reals)]
    for _ in range(n):
        assert inst.step(h) == FMI_OK, inst.messages
        rows.append(tuple(inst.get(name) for name in reals))
    return rows


#: inputs that make each FMU's outputs depend on its choice (plant: both command kinds)
_INPUTS = {
    "WmrPlant": {"v_cmd": 0.2, "omega_cmd": 0.5, "force_cmd": 3.0, "torque_cmd": 1.0},
    "CameraSensor": {"x_p": 0.5, "y_p": 0.2},
    "AvsdcController": {"u": 300.0, "v": 330.0, "u_d": 310.0, "v_d": 340.0, "x_b": 0.1,
                        "y_b": 0.1, "v_measured": 0.1, "omega_measured": 0.2},
}
#: parameters that make an item differ from the default (custom: a pose a preset ignores)
_EXTRA = {("preset", "custom"): {"yaw": 0.1}}
ITEMS = [(fmu, name, k) for fmu, names in FMU_CHOICES.items() for name in names
         for k in range(1, len(CHOICES[name].items) + 1)]


@pytest.mark.parametrize(("fmu_name", "name", "code"), ITEMS)
def test_each_code_runs_what_its_value_runs(
    fmu_name: str, name: str, code: int, built_fmus: dict[str, Path], fmu_instance
) -> None:
    choice = CHOICES[name]
    value = choice.value_of(code)
    inputs = {**_INPUTS.get(fmu_name, {}), **_EXTRA.get((name, value), {})}
    if name == "phi_d_bounded" and value:  # a box of one point: bounded φ̂_d cannot move
        md = read_model_description(str(built_fmus[fmu_name]))
        starts = {v.name: float(v.start) for v in md.modelVariables
                  if v.name.startswith("phi_d_initial_")}
        for i in range(1, 6):
            inputs[f"phi_d_lower_{i}"] = inputs[f"phi_d_upper_{i}"] = starts[f"phi_d_initial_{i}"]
    by_value = _outputs_after_steps(fmu_instance(built_fmus[fmu_name]), {name: value, **inputs},
                                    0.001, 3)
    by_code = _outputs_after_steps(fmu_instance(built_fmus[fmu_name]),
                                   {choice.code_name: code, **inputs}, 0.001, 3)
    assert by_code == by_value
    both = _outputs_after_steps(fmu_instance(built_fmus[fmu_name]),
                                {name: value, choice.code_name: code, **inputs}, 0.001, 3)
    assert both == by_value  # both given and agreeing
    if value != choice.start:  # the choice matters here: the default runs something else
        default = _outputs_after_steps(fmu_instance(built_fmus[fmu_name]), dict(inputs), 0.001,
                                       3)
        assert default != by_value


@pytest.mark.parametrize("name", list(CHOICES))
def test_a_code_and_a_value_that_disagree_are_fmi2error_naming_both(
    name: str, built_fmus: dict[str, Path], fmu_instance
) -> None:
    fmu_name = next(f for f, names in FMU_CHOICES.items() if name in names)
    choice = CHOICES[name]
    other = choice.value_of(len(choice.items))  # the last item: not the default
    assert other != choice.start
    inst = fmu_instance(built_fmus[fmu_name])
    assert inst.initialize(**{name: other, choice.code_name: 1}) == FMI_ERROR
    errors = inst.errors()
    assert any(f"{name} = {other!r} and {choice.code_name} = 1" in m for m in errors), errors
    inst = fmu_instance(built_fmus[fmu_name])
    assert inst.initialize(**{choice.code_name: len(choice.items) + 1}) == FMI_ERROR
    assert any(f"{choice.code_name} must be 0 (use {name}) or 1..{len(choice.items)}" in m
               for m in inst.errors()), inst.messages


# --------------------------------------------------------------------------- 2. simulate_ssp
#: Parameter types ``fmpy.ssp.simulation.set_value`` sets correctly (it raises on a String and
#: reads the SSV text of a Boolean, "false" included, as true).
FMPY_SETTABLE = ("Real", "Integer")


def ssd_parameter_set(archive: Path) -> tuple[ParameterSet, list[str]]:
    """The SSD's parameter values as ``simulate_ssp`` takes them (``component.parameter``), as a
    user passes them: those it can set, and the names of the others (left out)."""
    parameters = ParameterSet(name="ssd")
    left_out = []
    for component in read_ssd(str(archive)).system.elements:
        for binding in component.parameterBindings:
            for values in binding.parameterValues:
                for p in values.parameters:
                    name = f"{component.name}.{p.name}"
                    if p.type in FMPY_SETTABLE:
                        parameters.parameters.append(Parameter(name=name, type=p.type,
                                                               value=p.value))
                    else:
                        left_out.append(f"{name} ({p.type})")
    return parameters, left_out


def test_simulate_ssp_runs_the_exported_upcc_with_its_own_parameters(
    built_fmus: dict[str, Path], tmp_path: Path
) -> None:
    from fmpy.ssp.simulation import simulate_ssp

    scenario = load("upcc")  # 20 s at its own rates
    archive = ssp.export_ssp(scenario, tmp_path / "upcc.ssp", resolve_fmu=resolver(built_fmus))
    own_rates = run_master(scenario, tmp_path / "own", built_fmus)
    single = run_master(with_coupling(equal_rates(scenario, "0.01"), "jacobi"),
                        tmp_path / "single", built_fmus)
    parameters, left_out = ssd_parameter_set(archive)
    theirs = simulate_ssp(str(archive), stop_time=20.0, step_size=0.01, parameter_set=parameters)
    n = 2000  # FMPy's float time may add a step at the end (0.01 · 2000 < 20)
    assert len(theirs) >= n
    theirs = theirs[:n]
    from_2s = slice(199, n)  # FMPy's row k holds the values after the step from t = k h
    for column in ("camera.u", "camera.v"):
        at_single = np.abs(theirs[column] - single[column][1:n + 1])
        at_own = np.abs(theirs[column] - own_rates[column][1:n + 1])
        assert at_single[0] > 1.0, "FMPy starts every connector at 0 (x_p = y_p = 0)"
        assert at_single[from_2s].max() <= 0.02, (column, at_single[from_2s].max())
        assert at_single[-1] <= 0.01, (column, at_single[-1])
        assert at_own[from_2s].max() <= 0.1, (column, at_own[from_2s].max())
        assert at_own[-1] <= 0.05, (column, at_own[-1])
    assert not left_out, f"SSD parameters simulate_ssp cannot set: {left_out}"


# --------------------------------------------------------------------------- 3. Real/Integer host
class RealIntegerHost:
    """A co-simulation master that sets only Real and Integer variables (FMPy's low-level API):
    the SSD's parameters, then Jacobi steps at one step size over the SSD's Real and Integer
    connections; initial values are propagated in Initialization Mode, as our master does."""

    def __init__(self, archive: Path, work: Path) -> None:
        with zipfile.ZipFile(archive) as zf:
            zf.extractall(work / "ssp")
        ssd = read_ssd(str(archive))
        self.components = {}
        self.variables = {}
        for component in ssd.system.elements:
            fmu = str(work / "ssp" / component.source)
            md = read_model_description(fmu)
            unzip = extract(fmu, str(work / component.name))
            slave = FMU2NoStringNoBoolean(guid=md.guid, unzipDirectory=unzip,
                                       modelIdentifier=md.coSimulation.modelIdentifier,
                                       instanceName=component.name)
            self.components[component.name] = slave
            self.variables[component.name] = {v.name: v for v in md.modelVariables}
        self.parameters = {c.name: [p for b in c.parameterBindings for s in b.parameterValues
                                    for p in s.parameters] for c in ssd.system.elements}
        self.connections = []
        for c in ssd.system.connections:
            source = self.variables[c.startElement][c.startConnector]
            if source.type in ("Real", "Integer"):
                self.connections.append((c.startElement, source, c.endElement,
                                         self.variables[c.endElement][c.endConnector]))
            else:
                assert source.type == "Boolean", source  # visible: left at its start (true)

    def _set(self, name: str, var, value) -> None:
        slave = self.components[name]
        if var.type == "Real":
            slave.setReal([var.valueReference], [float(value)])
        else:
            assert var.type == "Integer", f"{name}.{var.name} is {var.type}"
            slave.setInteger([var.valueReference], [int(value)])

    def _get(self, name: str, var):
        slave = self.components[name]
        if var.type == "Real":
            return slave.getReal([var.valueReference])[0]
        return slave.getInteger([var.valueReference])[0]

    def _exchange(self) -> None:
        values = [self._get(a, va) for a, va, _, _ in self.connections]
        for (_, _, b, vb), value in zip(self.connections, values, strict=True):
            self._set(b, vb, value)

    def run(self, step: Fraction, stop: Fraction, record: list[tuple[str, str]]) -> np.ndarray:
        for name, slave in self.components.items():
            slave.instantiate()
            slave.setupExperiment(startTime=0.0)
            for p in self.parameters[name]:
                self._set(name, self.variables[name][p.name], p.value)
            slave.enterInitializationMode()
        for _ in self.components:  # the feed-through chain settles (no algebraic loop)
            for a, va, b, vb in self.connections:
                self._set(b, vb, self._get(a, va))
        for slave in self.components.values():
            slave.exitInitializationMode()
        recorded = [(n, self.variables[n][v]) for n, v in record]
        rows = [[self._get(n, v) for n, v in recorded]]
        h = float(step)
        for k in range(int(stop / step)):
            self._exchange()
            t = float(k * step)
            for slave in self.components.values():
                slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            rows.append([self._get(n, v) for n, v in recorded])
        for slave in self.components.values():
            slave.terminate()
            slave.freeInstance()
        return np.array(rows)


class FMU2NoStringNoBoolean(FMU2Slave):
    """FMPy's slave without String and Boolean setters (FMPy loads the FMI functions by the
    class name, which must start with FMU2)."""

    def setString(self, vr, value):
        raise AssertionError(f"a Real/Integer host called setString({vr}, {value})")

    def setBoolean(self, vr, value):
        raise AssertionError(f"a Real/Integer host called setBoolean({vr}, {value})")


#: scenario → (common step, stop time): every FMU and every choice (tcc: dynamic plant, UPCC,
#: circle, fused estimator, phi_d_bounded = true)
HOST_RUNS = {"upcc": ("0.01", "1"), "upcc-baseline": ("0.01", "1"), "tcc": ("0.0001", "0.02")}


@pytest.mark.parametrize("scenario_name", list(HOST_RUNS))
def test_a_real_integer_host_runs_every_fmu_as_our_master(
    scenario_name: str, built_fmus: dict[str, Path], tmp_path: Path
) -> None:
    step, stop = HOST_RUNS[scenario_name]
    scenario = with_coupling(equal_rates(load(scenario_name, stop), step, output_interval=step),
                             "jacobi")
    ours = run_master(scenario, tmp_path / "ours", built_fmus)
    archive = ssp.export_ssp(scenario, tmp_path / "system.ssp", resolve_fmu=resolver(built_fmus))
    host = RealIntegerHost(archive, tmp_path / "host")
    columns = [c for c in ours if c != "time" and host.variables[c.split(".")[0]][
        c.split(".")[1]].type in ("Real", "Integer")]
    theirs = host.run(Fraction(step), Fraction(stop), [tuple(c.split(".")) for c in columns])
    assert theirs.shape == (len(ours["time"]), len(columns))
    for j, column in enumerate(columns):
        np.testing.assert_array_equal(theirs[:, j], ours[column], err_msg=column)
    moving = [c for j, c in enumerate(columns) if np.ptp(theirs[:, j]) > 0]
    assert any(c.startswith("controller.") for c in moving), moving
    shutil.rmtree(tmp_path / "host", ignore_errors=True)
