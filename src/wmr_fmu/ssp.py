"""SSP 1.0 and OSP export of a scenario, and SSP import into a :class:`~wmr_fmu.scenario.Scenario`.

**Export** (:func:`export_ssp`) writes a standard ``.ssp`` archive (a zip file)::

    SystemStructure.ssd          the system: components, connectors, connections, experiment
    resources/<Model>.fmu        each distinct FMU once (instances of the same FMU share it)
    resources/<instance>.ssv     the instance's parameter values (ssv:ParameterSet)

``SystemStructure.ssd`` is valid against the SSP 1.0 schema. Each instance is an
``ssd:Component`` whose connectors are its connected inputs, all its outputs and its bound
parameters, with kinds that match the FMU causalities and types/units from its model description
(the units are declared in ``ssd:Units``). Step sizes go where the tools read them:

- libcosim / OSP: ``osp:FixedStepAlgorithm baseStepSize`` (the GCD of all steps) in the
  ``ssd:DefaultExperiment`` annotations and ``osp:StepSizeHint`` per component;
- OMSimulator: ``oms:SimulationInformation/oms:FixedStepMaster stepSize`` (the base step: it
  steps every FMU at that size) on the system and ``loggingInterval`` on the experiment;
- wmr-fmu: ``wmr:Experiment`` (exact output interval, coupling, order, recorded signals) and
  ``wmr:Step`` per component (the exact step, e.g. ``1/300``), so a round trip loses nothing.

:func:`export_osp` writes a folder with ``OspSystemStructure.xml`` (libcosim's own format, with
a ``stepSize`` per simulator and the parameters as ``InitialValues``) next to copies of the FMUs.

**Import** (:func:`load_ssp`) reads an ``.ssp`` archive — ours or another tool's — as far as the
features the master supports go: FMI 2.0 co-simulation FMU components inside the archive,
output → input connections without transformations, parameter values inline or in ``.ssv`` files
(at component or system level). Anything else (nested systems, system connectors, signal
dictionaries, parameter mappings, connection transformations, unit conversions, Enumeration or
Binary parameters) is a :class:`~wmr_fmu.errors.WmrFmuError` naming the element. Every member
name of the archive is checked before anything is extracted (absolute paths, ``..`` components
and drive letters are rejected). A component's step is, in this order, our ``wmr:Step``, its
``osp:StepSizeHint``, the ``osp:FixedStepAlgorithm`` base step or OMSimulator's
``FixedStepMaster`` step; without our ``wmr:Experiment`` the system runs with Jacobi coupling (the
scheme of libcosim and OMSimulator's fixed-step master) and records at OMSimulator's
``loggingInterval`` or else at the smallest step. Connections written input → output are turned
around; connectors must match the FMU variables' causalities.
"""

from __future__ import annotations

import decimal
import logging
import math
import posixpath
import re
import shutil
import urllib.parse
import zipfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path, PurePosixPath
from typing import Any

from lxml import etree

from .archive_safety import CheckedArchive, extraction_dir, open_archive
from .atomic import replacing
from .errors import WmrFmuError
from .master.checks import check_scenario
from .master.fmu import LoadedFmu, Variable
from .master.timebase import fraction_gcd
from .scenario import ParameterValue, Scenario, parse_scenario

log = logging.getLogger(__name__)

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
SSM_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterMapping"
SSB_NS = "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary"
OSP_ANNOTATION_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
OSP_ANNOTATION_TYPE = "com.opensimulationplatform"
OMS_NS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
OMS_ANNOTATION_TYPE = "org.openmodelica"
WMR_NS = "urn:wmr-fmu:ssp-annotations:1"
WMR_ANNOTATION_TYPE = "org.wmr-fmu"
OSP_SYSTEM_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"

#: Prefixes are part of the contract: libcosim's SSP parser matches ``ssd:``/``osp:`` literally.
SSD_NSMAP = {"ssd": SSD_NS, "ssc": SSC_NS, "ssv": SSV_NS, "osp": OSP_ANNOTATION_NS,
             "oms": OMS_NS, "wmr": WMR_NS}
SSV_NSMAP = {"ssv": SSV_NS, "ssc": SSC_NS}

SSD_FILE = "SystemStructure.ssd"
OSP_FILE = "OspSystemStructure.xml"
FMU_COMPONENT_TYPE = "application/x-fmu-sharedlibrary"

FmuResolver = Callable[[str], Path]


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


# --------------------------------------------------------------------------- formatting
def format_real(value: float) -> str:
    """Shortest text that reads back as the same double (``repr``), for XML attributes."""
    return repr(float(value))


def format_seconds_decimal(value: Fraction) -> str:
    """A time as a decimal for tools that read doubles (exact when the fraction is decimal)."""
    den = value.denominator
    for factor in (2, 5):
        while den % factor == 0:
            den //= factor
    if den != 1:
        return format_real(float(value))
    with decimal.localcontext() as ctx:
        ctx.prec = 60
        text = format(decimal.Decimal(value.numerator) / decimal.Decimal(value.denominator), "f")
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return text


def format_seconds_exact(value: Fraction) -> str:
    """A time as exact text that :func:`wmr_fmu.master.exact_seconds` reads back (``1/300``)."""
    decimal = format_seconds_decimal(value)
    if Fraction(decimal) == value:
        return decimal
    return f"{value.numerator}/{value.denominator}"


# --------------------------------------------------------------------------- FMUs of a scenario
@dataclass
class ResolvedFmu:
    """One distinct FMU file of a scenario, with the name it gets inside the export."""

    path: Path
    loaded: LoadedFmu
    member: str  # file name inside resources/ (SSP) or the OSP folder


def _default_resolver() -> FmuResolver:
    from .master import default_fmu_resolver

    return default_fmu_resolver


def resolve_fmus(
    scenario: Scenario, resolve_fmu: FmuResolver | None = None
) -> dict[str, ResolvedFmu]:
    """Instance name → its FMU (built if it is one of ours), each distinct file read once."""
    resolver = resolve_fmu or _default_resolver()
    by_path: dict[Path, ResolvedFmu] = {}
    used_members: set[str] = set()
    result: dict[str, ResolvedFmu] = {}
    for name, spec in scenario.instances.items():
        where = scenario.where(f"instances.{name}.fmu")
        if spec.fmu.endswith(".py"):  # a scenario-local pythonfmu script, built like the master
            from .master.scripts import build_script_fmu

            path = build_script_fmu(scenario.resolve_fmu_path(spec), where)
        elif spec.fmu_is_path:
            path = scenario.resolve_fmu_path(spec)
        else:
            try:
                path = resolver(spec.fmu)
            except WmrFmuError as exc:
                raise WmrFmuError(f"{where}: {exc}") from None
        path = Path(path).resolve()
        if path not in by_path:
            loaded = LoadedFmu(path, where)
            stem = re.sub(r"[^A-Za-z0-9_.-]", "_", path.stem) or "model"
            member = f"{stem}.fmu"
            k = 2
            while member in used_members:
                member = f"{stem}_{k}.fmu"
                k += 1
            used_members.add(member)
            by_path[path] = ResolvedFmu(path, loaded, member)
        result[name] = by_path[path]
    return result


def _parameter_text(where: str, var: Variable, value: ParameterValue) -> str:
    """The SSV/OSP text of a parameter value for a variable of the FMU (type-checked)."""
    t = var.type
    if t == "Real":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise WmrFmuError(f"{where}: Real parameter needs a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise WmrFmuError(f"{where}: Real parameter must be finite, got {value!r}")
        return format_real(float(value))
    if t == "Integer":
        if isinstance(value, bool) or not isinstance(value, int):
            raise WmrFmuError(f"{where}: Integer parameter needs an integer, got {value!r}")
        return str(value)
    if t == "Boolean":
        if not isinstance(value, bool):
            raise WmrFmuError(f"{where}: Boolean parameter needs true or false, got {value!r}")
        return "true" if value else "false"
    if t == "String":
        if not isinstance(value, str):
            raise WmrFmuError(f"{where}: String parameter needs a string, got {value!r}")
        return value
    raise WmrFmuError(f"{where}: parameters of type {t} cannot be exported")


def _bound_parameters(
    scenario: Scenario, fmus: dict[str, ResolvedFmu]
) -> dict[str, list[tuple[Variable, str]]]:
    """Instance → [(parameter variable, value text)], every value checked against its FMU."""
    bound: dict[str, list[tuple[Variable, str]]] = {}
    for name, spec in scenario.instances.items():
        loaded = fmus[name].loaded
        values = []
        for pname, value in spec.parameters.items():
            where = scenario.where(f"instances.{name}.parameters.{pname}")
            var = loaded.variables.get(pname)
            if var is None:
                raise WmrFmuError(
                    f"{where}: unknown parameter: {name} ({loaded.model_name}) has no variable "
                    f"'{pname}'"
                )
            if var.causality != "parameter":
                raise WmrFmuError(f"{where}: '{name}.{pname}' is a {var.causality}, not a parameter")
            values.append((var, _parameter_text(where, var, value)))
        bound[name] = values
    return bound


def _checked_connections(
    scenario: Scenario, fmus: dict[str, ResolvedFmu]
) -> list[tuple[str, Variable, str, Variable]]:
    """(source instance, output, target instance, input) of every connection, checked."""
    checked = []
    for conn in scenario.connections:
        where = scenario.where(f"{conn.item} '{conn}'")
        ends = []
        for ref, kind in ((conn.source, "output"), (conn.target, "input")):
            loaded = fmus[ref.instance].loaded
            var = loaded.variables.get(ref.variable)
            if var is None:
                raise WmrFmuError(
                    f"{where}: {ref.instance} ({loaded.model_name}) has no variable "
                    f"'{ref.variable}'"
                )
            if var.causality != kind:
                raise WmrFmuError(f"{where}: '{ref}' is a {var.causality}, not an {kind}")
            ends.append(var)
        if ends[0].type != ends[1].type:
            raise WmrFmuError(
                f"{where}: type mismatch: '{conn.source}' is {ends[0].type}, '{conn.target}' is "
                f"{ends[1].type}"
            )
        checked.append((conn.source.instance, ends[0], conn.target.instance, ends[1]))
    return checked


def _check(scenario: Scenario, fmus: dict[str, ResolvedFmu]) -> None:
    """Every check ``wmr-fmu run`` makes (:func:`wmr_fmu.master.checks.check_scenario`:
    connections with types and units, parameters, parameter use, recorded signals, algebraic
    loops): an export accepts exactly what a run accepts."""
    check_scenario(scenario, {n: f.loaded for n, f in fmus.items()})  # warnings logged


def base_step(scenario: Scenario) -> Fraction:
    """The largest step of which every instance's step is a whole multiple."""
    return fraction_gcd([spec.step for spec in scenario.instances.values()])


def _check_nanoseconds(scenario: Scenario) -> None:
    """libcosim counts time in integer nanoseconds: warn when a step is not a whole number."""
    for name, spec in scenario.instances.items():
        if (spec.step * 10**9).denominator != 1:
            log.warning(
                "%s: step of '%s' (%s s) is not a whole number of nanoseconds: libcosim rounds "
                "it", scenario.path, name, format_seconds_exact(spec.step),
            )


# --------------------------------------------------------------------------- SSD writing
def _annotation(parent: etree._Element, kind: str) -> etree._Element:
    annotations = parent.find(_q(SSD_NS, "Annotations"))
    if annotations is None:
        annotations = etree.SubElement(parent, _q(SSD_NS, "Annotations"))
    return etree.SubElement(annotations, _q(SSC_NS, "Annotation"), type=kind)


def _type_element(parent: etree._Element, ns: str, var: Variable) -> etree._Element:
    element = etree.SubElement(parent, _q(ns, var.type))
    if var.type == "Real" and var.unit:
        element.set("unit", var.unit)
    return element


def _units_element(fmus: Iterable[ResolvedFmu], used: set[str]) -> etree._Element | None:
    """``ssd:Units`` for the units the connectors use (from the FMUs' unit definitions)."""
    definitions: dict[str, Any] = {}
    for fmu in fmus:
        for name, unit in fmu.loaded.unit_definitions.items():
            if name in used:
                definitions.setdefault(name, unit)
    if not definitions:
        return None
    units = etree.Element(_q(SSD_NS, "Units"))
    for name in sorted(definitions):
        unit = etree.SubElement(units, _q(SSC_NS, "Unit"), name=name)
        base = etree.SubElement(unit, _q(SSC_NS, "BaseUnit"))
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


def parameter_set_xml(name: str, parameters: list[tuple[Variable, str]]) -> bytes:
    """An ``.ssv`` document (ssv:ParameterSet) for one instance's parameter values."""
    root = etree.Element(_q(SSV_NS, "ParameterSet"), nsmap=SSV_NSMAP, version="1.0", name=name)
    params = etree.SubElement(root, _q(SSV_NS, "Parameters"))
    for var, text in parameters:
        p = etree.SubElement(params, _q(SSV_NS, "Parameter"), name=var.name)
        _type_element(p, SSV_NS, var).set("value", text)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def system_structure_xml(
    scenario: Scenario, fmus: dict[str, ResolvedFmu], *, parameter_sources: dict[str, str]
) -> bytes:
    """``SystemStructure.ssd`` of a scenario whose FMUs are ``resources/<member>``.

    ``parameter_sources`` maps an instance to the archive path of its ``.ssv`` file.
    """
    connections = _checked_connections(scenario, fmus)
    connected_inputs: dict[str, set[str]] = {n: set() for n in scenario.instances}
    for _, _, target, dst in connections:
        connected_inputs[target].add(dst.name)
    bound = _bound_parameters(scenario, fmus)
    base = base_step(scenario)
    _check_nanoseconds(scenario)

    root = etree.Element(_q(SSD_NS, "SystemStructureDescription"), nsmap=SSD_NSMAP,
                         version="1.0", name=scenario.name, generationTool="wmr-fmu")
    system = etree.SubElement(root, _q(SSD_NS, "System"), name=scenario.name)
    if scenario.description:
        system.set("description", scenario.description)
    elements = etree.SubElement(system, _q(SSD_NS, "Elements"))
    used_units: set[str] = set()
    for name, spec in scenario.instances.items():
        fmu = fmus[name]
        component = etree.SubElement(
            elements, _q(SSD_NS, "Component"), name=name, type=FMU_COMPONENT_TYPE,
            source=f"resources/{fmu.member}", implementation="CoSimulation",
        )
        if spec.description:
            component.set("description", spec.description)
        connectors = etree.SubElement(component, _q(SSD_NS, "Connectors"))
        bound_names = {var.name for var, _ in bound[name]}
        for var in fmu.loaded.variables.values():
            wanted = (
                (var.causality == "input" and var.name in connected_inputs[name])
                or var.causality == "output"
                or (var.causality == "parameter" and var.name in bound_names)
            )
            if not wanted:
                continue
            if var.type not in ("Real", "Integer", "Boolean", "String"):
                if var.causality == "output":
                    continue  # an Enumeration output nobody reads: no connector needed
                raise WmrFmuError(
                    f"{scenario.path}: '{name}.{var.name}' is an {var.type}: only Real, Integer, "
                    "Boolean and String connectors are exported"
                )
            connector = etree.SubElement(connectors, _q(SSD_NS, "Connector"), name=var.name,
                                         kind=var.causality)
            _type_element(connector, SSC_NS, var)
            if var.type == "Real" and var.unit:
                used_units.add(var.unit)
        if len(connectors) == 0:
            component.remove(connectors)
        if bound[name]:
            bindings = etree.SubElement(component, _q(SSD_NS, "ParameterBindings"))
            etree.SubElement(bindings, _q(SSD_NS, "ParameterBinding"),
                             source=parameter_sources[name])
        hint = _annotation(component, OSP_ANNOTATION_TYPE)
        etree.SubElement(hint, _q(OSP_ANNOTATION_NS, "StepSizeHint"),
                         value=format_seconds_decimal(spec.step))
        ours = _annotation(component, WMR_ANNOTATION_TYPE)
        etree.SubElement(ours, _q(WMR_NS, "Step"), value=format_seconds_exact(spec.step))

    if connections:
        conns = etree.SubElement(system, _q(SSD_NS, "Connections"))
        for source, src, target, dst in connections:
            etree.SubElement(conns, _q(SSD_NS, "Connection"), startElement=source,
                             startConnector=src.name, endElement=target, endConnector=dst.name)
    oms = _annotation(system, OMS_ANNOTATION_TYPE)
    oms_info = etree.SubElement(etree.SubElement(oms, _q(OMS_NS, "Annotations")),
                                _q(OMS_NS, "SimulationInformation"))
    etree.SubElement(oms_info, _q(OMS_NS, "FixedStepMaster"), description="oms-ma",
                     stepSize=format_seconds_decimal(base))

    units = _units_element(fmus.values(), used_units)
    if units is not None:
        root.append(units)

    experiment = etree.SubElement(
        root, _q(SSD_NS, "DefaultExperiment"),
        startTime=format_seconds_decimal(scenario.start_time),
        stopTime=format_seconds_decimal(scenario.stop_time),
    )
    osp = _annotation(experiment, OSP_ANNOTATION_TYPE)
    algorithm = etree.SubElement(osp, _q(OSP_ANNOTATION_NS, "Algorithm"))
    etree.SubElement(algorithm, _q(OSP_ANNOTATION_NS, "FixedStepAlgorithm"),
                     baseStepSize=format_seconds_decimal(base))
    oms_exp = _annotation(experiment, OMS_ANNOTATION_TYPE)
    etree.SubElement(etree.SubElement(oms_exp, _q(OMS_NS, "Annotations")),
                     _q(OMS_NS, "SimulationInformation"), resultFile=f"{scenario.name}_res.mat",
                     loggingInterval=format_seconds_decimal(scenario.output_interval))
    ours = _annotation(experiment, WMR_ANNOTATION_TYPE)
    wmr = etree.SubElement(ours, _q(WMR_NS, "Experiment"),
                           outputInterval=format_seconds_exact(scenario.output_interval),
                           coupling=scenario.coupling)
    if scenario.order is not None:
        wmr.set("order", " ".join(scenario.order))
    if scenario.reference is not None:
        wmr.set("reference", scenario.reference)
    if scenario.record is not None:
        for ref in scenario.record:
            etree.SubElement(wmr, _q(WMR_NS, "Record"), variable=str(ref))
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def _write_atomic(target: Path, write: Callable[[Path], None]) -> None:
    with replacing(target) as tmp:
        write(tmp)


def export_ssp(
    scenario: Scenario, out: Path | str, *, resolve_fmu: FmuResolver | None = None
) -> Path:
    """Write ``scenario`` as an SSP 1.0 archive ``out`` (see the module docstring); its path."""
    out = Path(out)
    if out.suffix.lower() != ".ssp":
        raise WmrFmuError(f"{out}: an SSP archive must end in .ssp")
    fmus = resolve_fmus(scenario, resolve_fmu)
    _check(scenario, fmus)
    bound = _bound_parameters(scenario, fmus)
    sources = {name: f"resources/{name}.ssv" for name, values in bound.items() if values}
    ssd = system_structure_xml(scenario, fmus, parameter_sources=sources)

    def write(tmp: Path) -> None:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr(SSD_FILE, ssd)
            written: set[str] = set()
            for fmu in fmus.values():
                if fmu.member not in written:
                    zf.write(fmu.path, f"resources/{fmu.member}")
                    written.add(fmu.member)
            for name, member in sources.items():
                zf.writestr(member, parameter_set_xml(name, bound[name]))

    _write_atomic(out, write)
    return out


def osp_system_structure_xml(scenario: Scenario, fmus: dict[str, ResolvedFmu]) -> bytes:
    """``OspSystemStructure.xml`` (libcosim's format) for FMUs placed next to it."""
    connections = _checked_connections(scenario, fmus)
    bound = _bound_parameters(scenario, fmus)
    _check_nanoseconds(scenario)
    root = etree.Element(_q(OSP_SYSTEM_NS, "OspSystemStructure"), nsmap={None: OSP_SYSTEM_NS},
                         version="0.1")

    def child(parent: etree._Element, tag: str, **attrs: str) -> etree._Element:
        return etree.SubElement(parent, _q(OSP_SYSTEM_NS, tag), **attrs)

    child(root, "StartTime").text = format_seconds_decimal(scenario.start_time)
    child(root, "EndTime").text = format_seconds_decimal(scenario.stop_time)
    child(root, "BaseStepSize").text = format_seconds_decimal(base_step(scenario))
    child(root, "Algorithm").text = "fixedStep"
    simulators = child(root, "Simulators")
    for name, spec in scenario.instances.items():
        sim = child(simulators, "Simulator", name=name, source=fmus[name].member,
                    stepSize=format_seconds_decimal(spec.step))
        if bound[name]:
            initial = child(sim, "InitialValues")
            for var, text in bound[name]:
                iv = child(initial, "InitialValue", variable=var.name)
                child(iv, var.type, value=text)
    if connections:
        conns = child(root, "Connections")
        for source, src, target, dst in connections:
            vc = child(conns, "VariableConnection")
            child(vc, "Variable", simulator=source, name=src.name)
            child(vc, "Variable", simulator=target, name=dst.name)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def export_osp(
    scenario: Scenario, out_dir: Path | str, *, resolve_fmu: FmuResolver | None = None
) -> Path:
    """Write ``out_dir/OspSystemStructure.xml`` and copies of the FMUs; the XML's path."""
    out_dir = Path(out_dir)
    fmus = resolve_fmus(scenario, resolve_fmu)
    _check(scenario, fmus)
    xml = osp_system_structure_xml(scenario, fmus)
    out_dir.mkdir(parents=True, exist_ok=True)
    copied: set[str] = set()
    for fmu in fmus.values():
        if fmu.member not in copied:
            target = out_dir / fmu.member
            if target.resolve() != fmu.path:
                _write_atomic(target, lambda tmp, src=fmu.path: shutil.copyfile(src, tmp))
            copied.add(fmu.member)
    target = out_dir / OSP_FILE
    _write_atomic(target, lambda tmp: tmp.write_bytes(xml))
    return target


# --------------------------------------------------------------------------- archive safety
def _open_archive(path: Path) -> CheckedArchive:
    """The archive, opened through the checked reader (member names, sizes, ratio: see
    :mod:`wmr_fmu.archive_safety`)."""
    if not path.is_file():
        raise WmrFmuError(f"{path}: SSP file not found")
    return open_archive(path, kind="SSP archive")


# --------------------------------------------------------------------------- SSD reading
_SSP_NAMESPACES = (SSD_NS, SSC_NS, SSV_NS, SSM_NS, SSB_NS)

#: SSD/SSC/SSV elements the importer understands (or may safely ignore: geometry, units).
_SUPPORTED = {
    _q(SSD_NS, "SystemStructureDescription"), _q(SSD_NS, "System"), _q(SSD_NS, "Elements"),
    _q(SSD_NS, "Component"), _q(SSD_NS, "Connectors"), _q(SSD_NS, "Connector"),
    _q(SSD_NS, "Connections"), _q(SSD_NS, "Connection"), _q(SSD_NS, "ParameterBindings"),
    _q(SSD_NS, "ParameterBinding"), _q(SSD_NS, "ParameterValues"),
    _q(SSD_NS, "DefaultExperiment"), _q(SSD_NS, "Annotations"), _q(SSD_NS, "Units"),
    _q(SSD_NS, "Enumerations"), _q(SSD_NS, "ElementGeometry"), _q(SSD_NS, "ConnectorGeometry"),
    _q(SSD_NS, "ConnectionGeometry"), _q(SSD_NS, "SystemGeometry"),
    _q(SSD_NS, "GraphicalElements"), _q(SSD_NS, "Note"),
    _q(SSC_NS, "Annotation"), _q(SSC_NS, "Real"), _q(SSC_NS, "Integer"),
    _q(SSC_NS, "Boolean"), _q(SSC_NS, "String"), _q(SSC_NS, "Unit"), _q(SSC_NS, "BaseUnit"),
    _q(SSC_NS, "Enumeration"), _q(SSC_NS, "Item"),
    _q(SSV_NS, "ParameterSet"), _q(SSV_NS, "Parameters"), _q(SSV_NS, "Parameter"),
    _q(SSV_NS, "Real"), _q(SSV_NS, "Integer"), _q(SSV_NS, "Boolean"), _q(SSV_NS, "String"),
    _q(SSV_NS, "Units"), _q(SSV_NS, "Enumerations"),
}
#: What to tell the user about elements we know but do not support.
_UNSUPPORTED_WHY = {
    "SignalDictionaries": "signal dictionaries are not supported",
    "SignalDictionary": "signal dictionaries are not supported",
    "SignalDictionaryReference": "signal dictionary references are not supported",
    "ParameterMapping": "parameter mappings are not supported",
    "LinearTransformation": "connection transformations are not supported",
    "BooleanMappingTransformation": "connection transformations are not supported",
    "IntegerMappingTransformation": "connection transformations are not supported",
    "EnumerationMappingTransformation": "connection transformations are not supported",
    "Binary": "Binary connectors and parameters are not supported",
}


def _tag_name(element: etree._Element) -> str:
    qname = etree.QName(element)
    prefix = {SSD_NS: "ssd", SSC_NS: "ssc", SSV_NS: "ssv", SSM_NS: "ssm", SSB_NS: "ssb"}.get(
        qname.namespace or "", qname.namespace or "")
    return f"{prefix}:{qname.localname}" if prefix else qname.localname


def _check_supported(root: etree._Element, where: str) -> None:
    """Raise naming the first SSP element the importer does not support."""
    stack = [root]
    while stack:
        element = stack.pop()
        if not isinstance(element.tag, str):
            continue  # comments, processing instructions
        qname = etree.QName(element)
        if qname.namespace not in _SSP_NAMESPACES:
            raise WmrFmuError(
                f"{where}: line {element.sourceline}: unsupported element '{element.tag}' "
                "(not an SSP 1.0 element)"
            )
        if element.tag not in _SUPPORTED:
            why = _UNSUPPORTED_WHY.get(qname.localname, "not supported by wmr-fmu")
            raise WmrFmuError(
                f"{where}: line {element.sourceline}: unsupported element "
                f"'{_tag_name(element)}': {why}"
            )
        if element.tag == _q(SSC_NS, "Annotation"):
            continue  # vendor content: read where we know it, ignored otherwise
        stack.extend(reversed(list(element)))


def _schema_errors(root: etree._Element, schema_file: str) -> list[str]:
    """Errors of ``root`` against one of the SSP 1.0 schemas shipped with FMPy."""
    schema = ssp_schema(schema_file)
    if schema.validate(root):
        return []
    return [f"line {e.line}: {e.message}" for e in schema.error_log]


_SCHEMAS: dict[str, etree.XMLSchema] = {}


def ssp_schema(schema_file: str = "SystemStructureDescription.xsd") -> etree.XMLSchema:
    """One of the official SSP 1.0 XML schemas (the copies that FMPy ships)."""
    if schema_file not in _SCHEMAS:
        import fmpy

        path = Path(fmpy.__file__).resolve().parent / "ssp" / "schema" / schema_file
        _SCHEMAS[schema_file] = etree.XMLSchema(etree.parse(str(path)))
    return _SCHEMAS[schema_file]


def _parse_xml(data: bytes, where: str) -> etree._Element:
    parser = etree.XMLParser(resolve_entities=False, no_network=True, remove_comments=True)
    try:
        return etree.fromstring(data, parser)
    except etree.XMLSyntaxError as exc:
        # lxml's message may hold a newline (e.g. for a NUL character): keep the error one line
        raise WmrFmuError(f"{where}: not well-formed XML: {' '.join(str(exc).split())}") from None


def _archive_member(path: str, base: str, where: str, what: str) -> str:
    """An SSP-relative URI reference → the archive member name it designates."""
    parsed = urllib.parse.urlsplit(path)
    if parsed.scheme or parsed.netloc:
        raise WmrFmuError(
            f"{where}: {what} '{path}': only files inside the archive are supported (relative "
            "references)"
        )
    member = posixpath.normpath(posixpath.join(base, urllib.parse.unquote(parsed.path)))
    if member.startswith("../") or member == ".." or member.startswith("/"):
        raise WmrFmuError(f"{where}: {what} '{path}' points outside the archive")
    return member


def _bool_text(text: str, where: str) -> bool:
    if text in ("true", "1"):
        return True
    if text in ("false", "0"):
        return False
    raise WmrFmuError(f"{where}: not a boolean: {text!r}")


def _read_parameter_set(
    element: etree._Element, where: str, *, prefix: str = ""
) -> list[tuple[str, ParameterValue, str | None]]:
    """(name, value, unit) of each ssv:Parameter of an ssv:ParameterSet element."""
    values: list[tuple[str, ParameterValue, str | None]] = []
    for p in element.iterfind(f"{{{SSV_NS}}}Parameters/{{{SSV_NS}}}Parameter"):
        name = p.get("name", "")
        item = f"{where}: line {p.sourceline}: parameter '{name}'"
        typed = [c for c in p if isinstance(c.tag, str) and c.tag != _q(SSC_NS, "Annotations")]
        typed = [c for c in typed if etree.QName(c).namespace == SSV_NS]
        if len(typed) != 1:
            raise WmrFmuError(f"{item}: expected one value element")
        kind = etree.QName(typed[0]).localname
        text = typed[0].get("value")
        if text is None:
            raise WmrFmuError(f"{item}: no value")
        value: ParameterValue
        try:
            if kind == "Real":
                value = float(text)
            elif kind == "Integer":
                value = int(text)
            elif kind == "Boolean":
                value = _bool_text(text, item)
            elif kind == "String":
                value = text
            else:
                raise WmrFmuError(f"{item}: ssv:{kind} parameters are not supported")
        except ValueError:
            raise WmrFmuError(f"{item}: not a valid {kind}: {text!r}") from None
        values.append((prefix + name, value, typed[0].get("unit")))
    return values


def _read_bindings(
    element: etree._Element, zf: CheckedArchive, ssp: Path, where: str
) -> list[tuple[str, ParameterValue, str | None]]:
    """All parameter values bound to an element (component or system)."""
    values: list[tuple[str, ParameterValue, str | None]] = []
    for binding in element.iterfind(f"{{{SSD_NS}}}ParameterBindings/{{{SSD_NS}}}ParameterBinding"):
        b_where = f"{where}: line {binding.sourceline}: ssd:ParameterBinding"
        kind = binding.get("type", "application/x-ssp-parameter-set")
        if kind != "application/x-ssp-parameter-set":
            raise WmrFmuError(f"{b_where}: unsupported parameter source type '{kind}'")
        if binding.get("sourceBase", "SSD") != "SSD":
            raise WmrFmuError(f"{b_where}: sourceBase='component' is not supported")
        prefix = binding.get("prefix", "")
        source = binding.get("source")
        inline = binding.find(f"{{{SSD_NS}}}ParameterValues/{{{SSV_NS}}}ParameterSet")
        if source is not None:
            member = _archive_member(source, "", b_where, "parameter file")
            try:
                data = zf.read(member)
            except KeyError:
                raise WmrFmuError(f"{b_where}: parameter file '{source}' is not in {ssp}") from None
            ssv_where = f"{ssp}: {member}"
            ssv = _parse_xml(data, ssv_where)
            if ssv.tag != _q(SSV_NS, "ParameterSet"):
                raise WmrFmuError(f"{ssv_where}: not an SSP 1.0 parameter set (ssv:ParameterSet)")
            _check_supported(ssv, ssv_where)
            values += _read_parameter_set(ssv, ssv_where, prefix=prefix)
        elif inline is not None:
            values += _read_parameter_set(inline, where, prefix=prefix)
    return values


def _annotation_child(element: etree._Element, kind: str, tag: str) -> etree._Element | None:
    for annotation in element.iterfind(f"{{{SSD_NS}}}Annotations/{{{SSC_NS}}}Annotation"):
        if annotation.get("type") == kind:
            found = annotation.find(f".//{tag}")
            if found is not None:
                return found
    return None


def _seconds_attr(element: etree._Element | None, attr: str, where: str) -> Fraction | None:
    if element is None or element.get(attr) is None:
        return None
    text = element.get(attr, "")
    try:
        value = Fraction(text.strip())
    except (ValueError, ZeroDivisionError):
        raise WmrFmuError(
            f"{where}: line {element.sourceline}: {attr}={text!r} is not a number of seconds"
        ) from None
    return value


@dataclass(frozen=True)
class _Component:
    name: str
    fmu_member: str
    connectors: dict[str, tuple[str, int]]  # name -> (kind, line)
    step: Fraction | None
    parameters: list[tuple[str, ParameterValue, str | None]]
    description: str


def load_ssp(path: Path | str, *, extract_dir: Path | None = None) -> Scenario:
    """Read an SSP 1.0 archive as a :class:`Scenario` the master can run.

    The FMUs are extracted into ``extract_dir`` (default: a fresh temporary folder with a plain
    ASCII path, removed at interpreter exit); the returned scenario's ``path`` is the ``.ssp``
    file, so messages name it. Errors are one-line :class:`WmrFmuError` naming the element.
    """
    ssp = Path(path)
    zf = _open_archive(ssp)
    with zf:
        try:
            ssd_data = zf.read(SSD_FILE)
        except KeyError:
            raise WmrFmuError(f"{ssp}: no {SSD_FILE} at the root of the archive") from None
        where = f"{ssp}: {SSD_FILE}"
        root = _parse_xml(ssd_data, where)
        if root.tag != _q(SSD_NS, "SystemStructureDescription"):
            qn = etree.QName(root)
            raise WmrFmuError(
                f"{where}: root element '{qn.localname}' in namespace '{qn.namespace}' is not "
                f"an SSP 1.0 SystemStructureDescription ({SSD_NS})"
            )
        if root.get("version") != "1.0":
            raise WmrFmuError(f"{where}: unsupported SSP version {root.get('version')!r} (1.0 only)")
        _check_supported(root, where)
        problems = _schema_errors(root, "SystemStructureDescription.xsd")
        if problems:
            log.warning("%s: not valid against the SSP 1.0 schema (%s); reading it anyway",
                        where, problems[0])
        system = root.find(_q(SSD_NS, "System"))
        assert system is not None  # the schema and _check_supported guarantee it
        components = _read_components(system, zf, ssp, where)
        system_params = _read_bindings(system, zf, ssp, where)
        for name, value, unit in system_params:
            owner, _, pname = name.partition(".")
            if owner not in components or not pname:
                raise WmrFmuError(
                    f"{where}: system parameter '{name}' does not name a component's parameter "
                    "(expected 'component.parameter')"
                )
            components[owner].parameters.append((pname, value, unit))
        system_connectors = {c.get("name") for c in
                             system.iterfind(f"{{{SSD_NS}}}Connectors/{{{SSD_NS}}}Connector")}
        connections = _read_connections(system, components, system_connectors, where)

        experiment = root.find(_q(SSD_NS, "DefaultExperiment"))
        wmr = (_annotation_child(experiment, WMR_ANNOTATION_TYPE, _q(WMR_NS, "Experiment"))
               if experiment is not None else None)
        start = _seconds_attr(experiment, "startTime", where) or Fraction(0)
        stop = _seconds_attr(experiment, "stopTime", where)
        if stop is None:
            raise WmrFmuError(f"{where}: ssd:DefaultExperiment has no stopTime")
        base = None
        if experiment is not None:
            osp_alg = _annotation_child(experiment, OSP_ANNOTATION_TYPE,
                                        _q(OSP_ANNOTATION_NS, "FixedStepAlgorithm"))
            base = _seconds_attr(osp_alg, "baseStepSize", where)
        oms_master = _annotation_child(system, OMS_ANNOTATION_TYPE, _q(OMS_NS, "FixedStepMaster"))
        oms_step = _seconds_attr(oms_master, "stepSize", where)
        steps: dict[str, Fraction] = {}
        for name, comp in components.items():
            step = comp.step or base or oms_step
            if step is None:
                raise WmrFmuError(
                    f"{where}: no step size for component '{name}' (give osp:StepSizeHint, "
                    "osp:FixedStepAlgorithm baseStepSize or oms:FixedStepMaster stepSize)"
                )
            steps[name] = step
        output = _seconds_attr(wmr, "outputInterval", where)
        if output is None and experiment is not None:
            oms_info = _annotation_child(experiment, OMS_ANNOTATION_TYPE,
                                         _q(OMS_NS, "SimulationInformation"))
            logging_interval = _seconds_attr(oms_info, "loggingInterval", where)
            if logging_interval is not None and logging_interval > 0:
                output = logging_interval
        if output is None:
            output = min(steps.values())

        fmu_dir = extract_dir if extract_dir is not None else _session_extract_dir()
        fmu_dir.mkdir(parents=True, exist_ok=True)
        fmu_paths: dict[str, Path] = {}
        for comp in components.values():
            if comp.fmu_member in fmu_paths:
                continue
            target = fmu_dir / f"{len(fmu_paths):02d}_{PurePosixPath(comp.fmu_member).name}"
            try:
                zf.copy_to(comp.fmu_member, target)  # streamed, bounded (archive_safety)
            except OSError as exc:
                raise WmrFmuError(f"{ssp}: cannot extract {comp.fmu_member} into {fmu_dir} "
                                  f"({exc.strerror or exc})") from None
            fmu_paths[comp.fmu_member] = target.resolve()

    _check_against_fmus(components, fmu_paths, where)

    data: dict[str, Any] = {
        "name": _identifier_or(root.get("name", ""), ssp.stem),
        "description": system.get("description") or root.get("description") or "",
        "start_time": format_seconds_exact(start),
        "stop_time": format_seconds_exact(stop),
        "output_interval": format_seconds_exact(output),
        "coupling": "jacobi",
        "instances": {
            name: {
                "fmu": str(fmu_paths[comp.fmu_member]),
                "step": format_seconds_exact(steps[name]),
                "parameters": {p: v for p, v, _ in comp.parameters},
                **({"description": comp.description} if comp.description else {}),
            }
            for name, comp in components.items()
        },
        "connections": [f"{a}.{b} -> {c}.{d}" for a, b, c, d in connections],
    }
    if wmr is not None:
        data["coupling"] = wmr.get("coupling", "jacobi")
        if wmr.get("order"):
            data["order"] = wmr.get("order", "").split()
        if wmr.get("reference"):
            data["reference"] = wmr.get("reference")
        records = [r.get("variable", "") for r in wmr.iterfind(_q(WMR_NS, "Record"))]
        if records:
            data["record"] = records
    try:
        return parse_scenario(data, ssp)
    except WmrFmuError as exc:
        raise WmrFmuError(f"{exc} (read from {SSD_FILE})") from None


def _identifier_or(text: str, fallback: str) -> str:
    return text if re.match(r"^[A-Za-z0-9_.-]+$", text) else re.sub(r"[^A-Za-z0-9_.-]", "_",
                                                                     text or fallback)


_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_VARIABLE = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\[\]]*$")


def _read_components(
    system: etree._Element, zf: CheckedArchive, ssp: Path, where: str
) -> dict[str, _Component]:
    components: dict[str, _Component] = {}
    members = set(zf.names())
    elements = system.find(_q(SSD_NS, "Elements"))
    if elements is None or len(elements) == 0:
        raise WmrFmuError(f"{where}: the system has no components")
    for element in elements:
        if not isinstance(element.tag, str):
            continue
        line = element.sourceline
        if element.tag == _q(SSD_NS, "System"):
            raise WmrFmuError(
                f"{where}: line {line}: unsupported element 'ssd:System' inside ssd:Elements: "
                "nested systems are not supported"
            )
        name = element.get("name", "")
        c_where = f"{where}: line {line}: component '{name}'"
        if not _NAME.match(name):
            raise WmrFmuError(
                f"{c_where}: unsupported component name (letters, digits and _ only, not starting "
                "with a digit)"
            )
        if name in components:
            raise WmrFmuError(f"{c_where}: duplicate component name")
        kind = element.get("type", FMU_COMPONENT_TYPE)
        if kind != FMU_COMPONENT_TYPE:
            raise WmrFmuError(f"{c_where}: unsupported component type '{kind}' (FMUs only)")
        implementation = element.get("implementation", "any")
        if implementation not in ("any", "CoSimulation"):
            raise WmrFmuError(
                f"{c_where}: unsupported implementation '{implementation}' (co-simulation only)"
            )
        source = element.get("source", "")
        member = _archive_member(source, "", c_where, "FMU")
        if member not in members:
            raise WmrFmuError(f"{c_where}: missing FMU '{source}' (not in {ssp})")
        connectors: dict[str, tuple[str, int]] = {}
        for c in element.iterfind(f"{{{SSD_NS}}}Connectors/{{{SSD_NS}}}Connector"):
            connectors[c.get("name", "")] = (c.get("kind", ""), c.sourceline or 0)
        step = _seconds_attr(
            _annotation_child(element, WMR_ANNOTATION_TYPE, _q(WMR_NS, "Step")), "value", c_where)
        if step is None:
            step = _seconds_attr(
                _annotation_child(element, OSP_ANNOTATION_TYPE,
                                  _q(OSP_ANNOTATION_NS, "StepSizeHint")), "value", c_where)
        components[name] = _Component(
            name=name, fmu_member=member, connectors=connectors, step=step,
            parameters=_read_bindings(element, zf, ssp, c_where),
            description=element.get("description", ""),
        )
    return components


def _read_connections(
    system: etree._Element, components: dict[str, _Component], system_connectors: set[str | None],
    where: str,
) -> list[tuple[str, str, str, str]]:
    result = []
    for conn in system.iterfind(f"{{{SSD_NS}}}Connections/{{{SSD_NS}}}Connection"):
        line = conn.sourceline
        ends = []
        for side in ("start", "end"):
            element = conn.get(f"{side}Element")
            connector = conn.get(f"{side}Connector", "")
            if element is None:
                what = ("a system connector" if connector in system_connectors
                        else "an unknown system connector")
                raise WmrFmuError(
                    f"{where}: line {line}: connection to {what} '{connector}': connectors of "
                    "the system itself are not supported"
                )
            if element not in components:
                raise WmrFmuError(
                    f"{where}: line {line}: connection to unknown element '{element}' "
                    f"(connector '{connector}')"
                )
            if connector not in components[element].connectors:
                raise WmrFmuError(
                    f"{where}: line {line}: connection to unknown connector '{element}.{connector}'"
                    f" (component '{element}' declares no such connector)"
                )
            ends.append((element, connector, components[element].connectors[connector][0]))
        (a, ac, ak), (b, bc, bk) = ends
        if ak == "input" and bk == "output":
            (a, ac, ak), (b, bc, bk) = (b, bc, bk), (a, ac, ak)
        if ak != "output" or bk != "input":
            raise WmrFmuError(
                f"{where}: line {line}: unsupported connection '{a}.{ac}' ({ak}) -> '{b}.{bc}' "
                f"({bk}): only output -> input connections are supported"
            )
        for comp, connector in ((a, ac), (b, bc)):
            if not _VARIABLE.match(connector):
                raise WmrFmuError(
                    f"{where}: line {line}: unsupported connector name '{comp}.{connector}'"
                )
        result.append((a, ac, b, bc))
    return result


def _check_against_fmus(
    components: dict[str, _Component], fmu_paths: dict[str, Path], where: str
) -> None:
    """Connector kinds and parameter units must match the FMUs' model descriptions."""
    loaded: dict[Path, LoadedFmu] = {}
    for name, comp in components.items():
        path = fmu_paths[comp.fmu_member]
        c_where = f"{where}: component '{name}'"
        if path not in loaded:
            loaded[path] = LoadedFmu(path, f"{c_where} ({comp.fmu_member})")
        fmu = loaded[path]
        for connector, (kind, line) in comp.connectors.items():
            var = fmu.variables.get(connector)
            if var is None:
                raise WmrFmuError(
                    f"{where}: line {line}: unknown connector '{name}.{connector}': "
                    f"{comp.fmu_member} has no variable '{connector}'"
                )
            if kind != var.causality:
                raise WmrFmuError(
                    f"{where}: line {line}: connector '{name}.{connector}' has kind '{kind}' but "
                    f"the FMU variable's causality is '{var.causality}'"
                )
        for pname, _value, unit in comp.parameters:
            var = fmu.variables.get(pname)
            if var is not None and unit is not None and var.unit is not None and unit != var.unit:
                raise WmrFmuError(
                    f"{c_where}: parameter '{pname}' is given in [{unit}] but the FMU uses "
                    f"[{var.unit}]: unit conversion is not supported"
                )


_EXTRACT_DIRS: list[Path] = []


def _session_extract_dir() -> Path:
    """A temporary folder for FMUs taken out of SSP archives, removed at interpreter exit."""
    if not _EXTRACT_DIRS:
        _EXTRACT_DIRS.append(extraction_dir("ssp"))  # removed at exit (archive_safety)
    d = _EXTRACT_DIRS[0] / f"ssp{len(list(_EXTRACT_DIRS[0].iterdir()))}"
    return d


def read_experiment(path: Path | str) -> tuple[Fraction, Fraction | None, Fraction | None]:
    """(start, stop, output interval) an ``.ssp`` or ``OspSystemStructure.xml`` asks for.

    SSP: ``ssd:DefaultExperiment`` start/stop and the output interval of our annotation (or
    OMSimulator's ``loggingInterval``); OSP: ``StartTime``/``EndTime``, no output interval.
    Nothing is extracted.
    """
    p = Path(path)
    if p.is_dir():
        p = p / OSP_FILE
    if p.suffix.lower() == ".xml":
        try:
            root = etree.parse(str(p)).getroot()
        except (OSError, etree.XMLSyntaxError) as exc:
            raise WmrFmuError(f"{p}: cannot read it: {exc}") from None

        def time_of(tag: str) -> Fraction | None:
            text = root.findtext(_q(OSP_SYSTEM_NS, tag))
            return Fraction(text.strip()) if text else None

        return time_of("StartTime") or Fraction(0), time_of("EndTime"), None
    with _open_archive(p) as zf:
        try:
            root = _parse_xml(zf.read(SSD_FILE), f"{p}: {SSD_FILE}")
        except KeyError:
            raise WmrFmuError(f"{p}: no {SSD_FILE} at the root of the archive") from None
    where = f"{p}: {SSD_FILE}"
    experiment = root.find(_q(SSD_NS, "DefaultExperiment"))
    if experiment is None:
        return Fraction(0), None, None
    start = _seconds_attr(experiment, "startTime", where) or Fraction(0)
    stop = _seconds_attr(experiment, "stopTime", where)
    wmr = _annotation_child(experiment, WMR_ANNOTATION_TYPE, _q(WMR_NS, "Experiment"))
    output = _seconds_attr(wmr, "outputInterval", where)
    if output is None:
        oms = _annotation_child(experiment, OMS_ANNOTATION_TYPE,
                                _q(OMS_NS, "SimulationInformation"))
        output = _seconds_attr(oms, "loggingInterval", where)
        output = output if output else None
    return start, stop, output


def is_ssp_path(text: str | Path) -> bool:
    """Whether a ``wmr-fmu run`` argument names an SSP archive."""
    return str(text).lower().endswith(".ssp")
