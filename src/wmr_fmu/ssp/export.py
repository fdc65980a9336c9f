"""SSP 1.0 export of a scenario (:func:`export_ssp`), checked by the master's checks first.

The archive::

    SystemStructure.ssd          the system: components, connectors, connections, experiment
    resources/<Model>.fmu        each distinct FMU once (instances of the same FMU share it)
    resources/<instance>.ssv     the instance's parameter values (ssv:ParameterSet)

A scenario is exported only if ``wmr-fmu run`` would accept it: :func:`checked_export` resolves
the FMUs and runs :func:`wmr_fmu.master.checks.check_scenario` (connections with types and
units, parameters, parameter use, recorded signals, algebraic loops); what is written comes from
its result (the checked connections and parameter values). This module adds only what the file
format cannot hold (non-finite Real values, Enumeration parameters and connectors).

A choice of our FMUs (``preset``, ``mode``, ``shape``, ``velocity_estimator``, ``phi_d_bounded``:
:mod:`wmr_fmu.model.choices`) is written as its Integer companion ``<name>_code`` instead of the
String/Boolean: every SSP tool can set an Integer (FMPy's ``simulate_ssp`` sets no String and reads
an ``ssv:Boolean`` ``false`` as true); :func:`wmr_fmu.ssp.load_ssp` reads it back as the String.
In the FMI 3.0 variants the companion is an Enumeration, which SSP cannot hold: a code given in
the scenario is written as the String/Boolean it selects (:func:`enumeration_code_as_choice`).
"""

from __future__ import annotations

import logging
import math
import re
import zipfile
from collections.abc import Iterable
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

from lxml import etree

from ..atomic import replacing
from ..errors import WmrFmuError
from ..master.checks import CheckedScenario, FmuResolver, check_scenario, resolve_fmus
from ..master.fmu import LoadedFmu, Variable
from ..master.timebase import fraction_gcd
from ..model.choices import CHOICES
from ..scenario import Scenario
from .model import (
    FMU_COMPONENT_TYPE,
    OMS_ANNOTATION_TYPE,
    OMS_NS,
    OSP_ANNOTATION_NS,
    OSP_ANNOTATION_TYPE,
    SSC_NS,
    SSD_FILE,
    SSD_NS,
    SSD_NSMAP,
    VALUE_TYPES,
    WMR_ANNOTATION_TYPE,
    WMR_NS,
    add_annotation,
    add_connection,
    add_connector,
    choice_companion,
    format_real,
    format_seconds_decimal,
    format_seconds_exact,
    parameter_set_xml,
    q,
    to_bytes,
)

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- the checked system
@dataclass
class ExportedSystem:
    """A scenario checked by the master, with what an export writes of it."""

    checked: CheckedScenario
    #: instance → file name of its FMU inside ``resources/`` (SSP) or the OSP folder
    members: dict[str, str]
    #: instance → [(parameter variable, value text)]
    bound: dict[str, list[tuple[Variable, str]]]

    @property
    def scenario(self) -> Scenario:
        return self.checked.scenario

    def fmu(self, instance: str) -> LoadedFmu:
        return self.checked.instance_fmu[instance]

    def distinct_fmus(self) -> dict[str, Path]:
        """member → FMU file, each distinct file once, in the order of first use."""
        return {self.members[n]: self.fmu(n).path for n in self.scenario.instances}

    def cleanup(self) -> None:
        for fmu in {id(f): f for f in self.checked.instance_fmu.values()}.values():
            fmu.cleanup()


def archive_members(instance_fmu: dict[str, LoadedFmu]) -> dict[str, str]:
    """Instance → a distinct ``<stem>.fmu`` name per distinct FMU file."""
    by_path: dict[Path, str] = {}
    for fmu in instance_fmu.values():
        if fmu.path not in by_path:
            stem = re.sub(r"[^A-Za-z0-9_.-]", "_", fmu.path.stem) or "model"
            member = f"{stem}.fmu"
            k = 2
            while member in by_path.values():
                member = f"{stem}_{k}.fmu"
                k += 1
            by_path[fmu.path] = member
    return {name: by_path[fmu.path] for name, fmu in instance_fmu.items()}


def parameter_text(where: str, var: Variable, value: Any) -> str:
    """The SSV/OSP text of a parameter value already checked against its variable."""
    t = var.type
    if t == "Real":
        if not math.isfinite(value):
            raise WmrFmuError(f"{where}: Real parameter must be finite, got {value!r}")
        return format_real(value)
    if t == "Integer":
        return str(value)
    if t == "Boolean":
        return "true" if value else "false"
    if t == "String":
        return value
    raise WmrFmuError(f"{where}: parameters of type {t} cannot be exported")


def as_written(fmu: LoadedFmu, var: Variable, value: Any) -> tuple[Variable, Any]:
    """The parameter and value an export writes: a choice's Integer companion and code
    (:func:`~.model.choice_companion`) for a choice's String/Boolean, else ``var``, ``value``."""
    companion = choice_companion(fmu.variables, var.name)
    if companion is None:
        return var, value
    choice, code_var = companion
    return code_var, choice.code_of(value)


def enumeration_code_as_choice(fmu: LoadedFmu, values: list[tuple[Variable, Any]]
                               ) -> list[tuple[Variable, Any]]:
    """``values`` with a choice's FMI 3.0 Enumeration companion (``preset_code``, checked: its
    item's value) as the String/Boolean it selects (SSP has no Enumeration parameter): dropped
    for 0 (``use_preset``) or beside the String/Boolean (the check found them agreeing), else
    the String/Boolean of its item."""
    given = {var.name for var, _ in values}
    out: list[tuple[Variable, Any]] = []
    for var, value in values:
        choice = CHOICES.get(var.name.removesuffix("_code")) if var.name.endswith("_code") else None
        target = fmu.variables.get(choice.name) if choice is not None else None
        if var.type != "Enumeration" or choice is None or target is None \
                or target.causality != "parameter" or target.type != choice.kind:
            out.append((var, value))
        elif value != 0 and choice.name not in given:
            out.append((target, choice.value_of(value)))
    return out


def checked_export(scenario: Scenario, resolve_fmu: FmuResolver | None = None) -> ExportedSystem:
    """The scenario's FMUs (the master's :func:`resolve_fmus`) and every check a run makes."""
    _, instance_fmu = resolve_fmus(scenario, resolve_fmu)
    checked = check_scenario(scenario, instance_fmu)  # warnings: the run gives them
    bound = {}
    for name, values in checked.parameters.items():
        values = enumeration_code_as_choice(instance_fmu[name], values)
        given = {var.name for var, _ in values}
        # a choice given both ways stays as given (the FMU checks that the two agree)
        written = [(var, value) if f"{var.name}_code" in given
                   else as_written(instance_fmu[name], var, value) for var, value in values]
        bound[name] = [
            (var, parameter_text(scenario.where(f"instances.{name}.parameters.{var.name}"), var,
                                 value))
            for var, value in written]
    return ExportedSystem(checked, archive_members(instance_fmu), bound)


def base_step(scenario: Scenario) -> Fraction:
    """The largest step of which every instance's step is a whole multiple."""
    return fraction_gcd([spec.step for spec in scenario.instances.values()])


def warn_nanoseconds(scenario: Scenario) -> None:
    """libcosim counts time in integer nanoseconds: warn when a step is not a whole number."""
    for name, spec in scenario.instances.items():
        if (spec.step * 10**9).denominator != 1:
            log.warning(
                "%s: step of '%s' (%s s) is not a whole number of nanoseconds: libcosim rounds "
                "it", scenario.path, name, format_seconds_exact(spec.step),
            )


# --------------------------------------------------------------------------- SystemStructure.ssd
def _units_element(fmus: Iterable[LoadedFmu], used: set[str]) -> etree._Element | None:
    """``ssd:Units`` for the units the connectors use (from the FMUs' unit definitions)."""
    definitions: dict[str, Any] = {}
    for fmu in fmus:
        for name, unit in fmu.unit_definitions.items():
            if name in used:
                definitions.setdefault(name, unit)
    if not definitions:
        return None
    units = etree.Element(q(SSD_NS, "Units"))
    for name in sorted(definitions):
        unit = etree.SubElement(units, q(SSC_NS, "Unit"), name=name)
        base = etree.SubElement(unit, q(SSC_NS, "BaseUnit"))
        bu = definitions[name].baseUnit
        if bu is not None:
            for attr in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
                exponent = int(getattr(bu, attr, 0) or 0)
                if exponent:
                    base.set(attr, str(exponent))
            factor = float(getattr(bu, "factor", 1.0) or 1.0)
            offset = float(getattr(bu, "offset", 0.0) or 0.0)
            if factor != 1.0:
                base.set("factor", format_real(factor))
            if offset != 0.0:
                base.set("offset", format_real(offset))
    return units


def system_structure_xml(system: ExportedSystem, parameter_sources: dict[str, str]) -> bytes:
    """``SystemStructure.ssd`` of a checked system whose FMUs are ``resources/<member>``.

    ``parameter_sources`` maps an instance to the archive path of its ``.ssv`` file.
    """
    scenario = system.scenario
    edges = system.checked.edges
    connected_inputs: dict[str, set[str]] = {n: set() for n in scenario.instances}
    for edge in edges:
        connected_inputs[edge.target_instance].add(edge.target_var)
    base = base_step(scenario)
    warn_nanoseconds(scenario)

    root = etree.Element(q(SSD_NS, "SystemStructureDescription"), nsmap=SSD_NSMAP,
                         version="1.0", name=scenario.name, generationTool="wmr-fmu")
    ssd_system = etree.SubElement(root, q(SSD_NS, "System"), name=scenario.name)
    if scenario.description:
        ssd_system.set("description", scenario.description)
    elements = etree.SubElement(ssd_system, q(SSD_NS, "Elements"))
    used_units: set[str] = set()
    for name, spec in scenario.instances.items():
        fmu = system.fmu(name)
        component = etree.SubElement(
            elements, q(SSD_NS, "Component"), name=name, type=FMU_COMPONENT_TYPE,
            source=f"resources/{system.members[name]}",
            implementation="ModelExchange" if fmu.interface == "me" else "CoSimulation",
        )
        if spec.description:
            component.set("description", spec.description)
        connectors = etree.SubElement(component, q(SSD_NS, "Connectors"))
        bound_names = {var.name for var, _ in system.bound[name]}
        for var in fmu.variables.values():
            wanted = (
                (var.causality == "input" and var.name in connected_inputs[name])
                or var.causality == "output"
                or (var.causality == "parameter" and var.name in bound_names)
            )
            if not wanted:
                continue
            if var.type not in VALUE_TYPES:
                if var.causality == "output":
                    continue  # an Enumeration output nobody reads: no connector needed
                raise WmrFmuError(
                    f"{scenario.path}: '{name}.{var.name}' is an {var.type}: only Real, Integer, "
                    "Boolean and String connectors are exported"
                )
            add_connector(connectors, var)
            if var.type == "Real" and var.unit:
                used_units.add(var.unit)
        if len(connectors) == 0:
            component.remove(connectors)
        if system.bound[name]:
            bindings = etree.SubElement(component, q(SSD_NS, "ParameterBindings"))
            etree.SubElement(bindings, q(SSD_NS, "ParameterBinding"),
                             source=parameter_sources[name])
        hint = add_annotation(component, OSP_ANNOTATION_TYPE)
        etree.SubElement(hint, q(OSP_ANNOTATION_NS, "StepSizeHint"),
                         value=format_seconds_decimal(spec.step))
        ours = add_annotation(component, WMR_ANNOTATION_TYPE)
        step = etree.SubElement(ours, q(WMR_NS, "Step"), value=format_seconds_exact(spec.step))
        if spec.solver_steps is not None:  # a model exchange instance's integration
            step.set("solverSteps", str(spec.solver_steps))

    if edges:
        conns = etree.SubElement(ssd_system, q(SSD_NS, "Connections"))
        for e in edges:
            add_connection(conns, e.source_instance, e.source_var, e.target_instance, e.target_var)
    oms = add_annotation(ssd_system, OMS_ANNOTATION_TYPE)
    oms_info = etree.SubElement(etree.SubElement(oms, q(OMS_NS, "Annotations")),
                                q(OMS_NS, "SimulationInformation"))
    etree.SubElement(oms_info, q(OMS_NS, "FixedStepMaster"), description="oms-ma",
                     stepSize=format_seconds_decimal(base))

    units = _units_element((system.fmu(n) for n in scenario.instances), used_units)
    if units is not None:
        root.append(units)

    experiment = etree.SubElement(
        root, q(SSD_NS, "DefaultExperiment"),
        startTime=format_seconds_decimal(scenario.start_time),
        stopTime=format_seconds_decimal(scenario.stop_time),
    )
    osp = add_annotation(experiment, OSP_ANNOTATION_TYPE)
    algorithm = etree.SubElement(osp, q(OSP_ANNOTATION_NS, "Algorithm"))
    etree.SubElement(algorithm, q(OSP_ANNOTATION_NS, "FixedStepAlgorithm"),
                     baseStepSize=format_seconds_decimal(base))
    oms_exp = add_annotation(experiment, OMS_ANNOTATION_TYPE)
    etree.SubElement(etree.SubElement(oms_exp, q(OMS_NS, "Annotations")),
                     q(OMS_NS, "SimulationInformation"), resultFile=f"{scenario.name}_res.mat",
                     loggingInterval=format_seconds_decimal(scenario.output_interval))
    ours = add_annotation(experiment, WMR_ANNOTATION_TYPE)
    wmr = etree.SubElement(ours, q(WMR_NS, "Experiment"),
                           outputInterval=format_seconds_exact(scenario.output_interval),
                           coupling=scenario.coupling)
    if scenario.order is not None:
        wmr.set("order", " ".join(scenario.order))
    if scenario.reference is not None:
        wmr.set("reference", scenario.reference)
    if scenario.record is not None:
        for ref in scenario.record:
            etree.SubElement(wmr, q(WMR_NS, "Record"), variable=str(ref))
    return to_bytes(root)


def export_ssp(
    scenario: Scenario, out: Path | str, *, resolve_fmu: FmuResolver | None = None
) -> Path:
    """Write ``scenario`` as an SSP 1.0 archive ``out`` (see the module docstring); its path."""
    out = Path(out)
    if out.suffix.lower() != ".ssp":
        raise WmrFmuError(f"{out}: an SSP archive must end in .ssp")
    system = checked_export(scenario, resolve_fmu)
    try:
        sources = {name: f"resources/{name}.ssv" for name, values in system.bound.items()
                   if values}
        ssd = system_structure_xml(system, sources)

        with replacing(out) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr(SSD_FILE, ssd)
            for member, path in system.distinct_fmus().items():
                zf.write(path, f"resources/{member}")
            for name, member in sources.items():
                zf.writestr(member, parameter_set_xml(name, system.bound[name]))
    finally:
        system.cleanup()
    return out
