"""SSP 1.0 import (:func:`load_ssp`): an ``.ssp`` archive → a :class:`~wmr_fmu.scenario.Scenario`.

An archive — ours or another tool's — is read as far as the features the master supports go:
FMI 2.0 co-simulation FMU components inside the archive, output → input connections without
transformations, parameter values inline or in ``.ssv`` files (at component or system level).
Anything else (nested systems, system connectors, signal dictionaries, parameter mappings,
connection transformations, unit conversions, Enumeration or Binary parameters) is a
:class:`~wmr_fmu.errors.WmrFmuError` naming the element. The archive is opened through the one
checked reader (:mod:`wmr_fmu.archive_safety`: member names, sizes, ratio, CRC, before anything
is extracted). The experiment comes from :func:`wmr_fmu.ssp.model.read_experiment`: a
component's step is, in this order, our ``wmr:Step``, its ``osp:StepSizeHint``, the
``osp:FixedStepAlgorithm`` base step or OMSimulator's ``FixedStepMaster`` step; without our
``wmr:Experiment`` the system runs with Jacobi coupling (the scheme of libcosim and OMSimulator's
fixed-step master) and records at OMSimulator's ``loggingInterval`` or else at the smallest step.
Connections written input → output are turned around.

What only the SSD says is checked here against the FMUs (found by the master's
:func:`~wmr_fmu.master.checks.resolve_fmus`): every declared connector names a variable of the
FMU with the causality of its kind, and a parameter's unit is the FMU's (no conversion). The
scenario then goes through the master's checks like any other (``wmr-fmu run``:
:func:`~wmr_fmu.master.checks.load_system`).
"""

from __future__ import annotations

import dataclasses
import logging
import posixpath
import re
import urllib.parse
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path, PurePosixPath
from typing import Any

from lxml import etree

from ..archive_safety import CheckedArchive, extraction_dir, open_archive
from ..errors import WmrFmuError
from ..master.checks import resolve_fmus, units_compatible
from ..master.fmu import LoadedFmu, Variable
from ..scenario import ParameterValue, Scenario, parse_scenario
from .model import (
    FMU_COMPONENT_TYPE,
    OSP_FILE,
    PARAMETER_SET_TYPE,
    SSB_NS,
    SSC_NS,
    SSD_FILE,
    SSD_NS,
    SSM_NS,
    SSV_NS,
    WMR_ANNOTATION_TYPE,
    WMR_NS,
    Connector,
    Experiment,
    annotation_child,
    choice_companion,
    experiment_of,
    format_seconds_exact,
    parse_xml,
    q,
    read_connectors,
    read_parameter_set,
    schema_errors,
)
from .osp import read_osp_experiment

log = logging.getLogger(__name__)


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
    q(SSD_NS, "SystemStructureDescription"), q(SSD_NS, "System"), q(SSD_NS, "Elements"),
    q(SSD_NS, "Component"), q(SSD_NS, "Connectors"), q(SSD_NS, "Connector"),
    q(SSD_NS, "Connections"), q(SSD_NS, "Connection"), q(SSD_NS, "ParameterBindings"),
    q(SSD_NS, "ParameterBinding"), q(SSD_NS, "ParameterValues"),
    q(SSD_NS, "DefaultExperiment"), q(SSD_NS, "Annotations"), q(SSD_NS, "Units"),
    q(SSD_NS, "Enumerations"), q(SSD_NS, "ElementGeometry"), q(SSD_NS, "ConnectorGeometry"),
    q(SSD_NS, "ConnectionGeometry"), q(SSD_NS, "SystemGeometry"),
    q(SSD_NS, "GraphicalElements"), q(SSD_NS, "Note"),
    q(SSC_NS, "Annotation"), q(SSC_NS, "Real"), q(SSC_NS, "Integer"),
    q(SSC_NS, "Boolean"), q(SSC_NS, "String"), q(SSC_NS, "Unit"), q(SSC_NS, "BaseUnit"),
    q(SSC_NS, "Enumeration"), q(SSC_NS, "Item"),
    q(SSV_NS, "ParameterSet"), q(SSV_NS, "Parameters"), q(SSV_NS, "Parameter"),
    q(SSV_NS, "Real"), q(SSV_NS, "Integer"), q(SSV_NS, "Boolean"), q(SSV_NS, "String"),
    q(SSV_NS, "Units"), q(SSV_NS, "Enumerations"),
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
        if element.tag == q(SSC_NS, "Annotation"):
            continue  # vendor content: read where we know it, ignored otherwise
        stack.extend(reversed(list(element)))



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



def _read_bindings(
    element: etree._Element, zf: CheckedArchive, ssp: Path, where: str
) -> list[tuple[str, ParameterValue, str | None]]:
    """All parameter values bound to an element (component or system)."""
    values: list[tuple[str, ParameterValue, str | None]] = []
    for binding in element.iterfind(f"{{{SSD_NS}}}ParameterBindings/{{{SSD_NS}}}ParameterBinding"):
        b_where = f"{where}: line {binding.sourceline}: ssd:ParameterBinding"
        kind = binding.get("type", PARAMETER_SET_TYPE)
        if kind != PARAMETER_SET_TYPE:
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
            ssv = parse_xml(data, ssv_where)
            if ssv.tag != q(SSV_NS, "ParameterSet"):
                raise WmrFmuError(f"{ssv_where}: not an SSP 1.0 parameter set (ssv:ParameterSet)")
            _check_supported(ssv, ssv_where)
            values += read_parameter_set(ssv, ssv_where, prefix=prefix)
        elif inline is not None:
            values += read_parameter_set(inline, where, prefix=prefix)
    return values


@dataclass(frozen=True)
class _Component:
    name: str
    fmu_member: str
    connectors: dict[str, Connector]
    parameters: list[tuple[str, ParameterValue, str | None]]
    description: str
    #: ``wmr:Step solverSteps``: a model exchange instance's RK4 steps per communication step
    solver_steps: int | None = None
    #: the component's ``implementation`` (ModelExchange: checked against the FMU)
    implementation: str = "any"
    line: int | None = None


def _read_ssd(zf: CheckedArchive, ssp: Path) -> tuple[etree._Element, str]:
    """The root of the archive's ``SystemStructure.ssd`` (an SSP 1.0 SSD) and its ``where``."""
    try:
        ssd_data = zf.read(SSD_FILE)
    except KeyError:
        raise WmrFmuError(f"{ssp}: no {SSD_FILE} at the root of the archive") from None
    where = f"{ssp}: {SSD_FILE}"
    return parse_xml(ssd_data, where), where


def load_ssp(path: Path | str, *, extract_dir: Path | None = None) -> Scenario:
    """Read an SSP 1.0 archive as a :class:`Scenario` the master can run.

    The FMUs are extracted into ``extract_dir`` (default: a fresh temporary folder with a plain
    ASCII path, removed at interpreter exit); the returned scenario's ``path`` is the ``.ssp``
    file, so messages name it. Errors are one-line :class:`WmrFmuError` naming the element.
    """
    ssp = Path(path)
    with _open_archive(ssp) as zf:
        root, where = _read_ssd(zf, ssp)
        if root.tag != q(SSD_NS, "SystemStructureDescription"):
            qn = etree.QName(root)
            raise WmrFmuError(
                f"{where}: root element '{qn.localname}' in namespace '{qn.namespace}' is not "
                f"an SSP 1.0 SystemStructureDescription ({SSD_NS})"
            )
        if root.get("version") != "1.0":
            raise WmrFmuError(f"{where}: unsupported SSP version {root.get('version')!r} (1.0 only)")
        _check_supported(root, where)
        problems = schema_errors(root, "SystemStructureDescription.xsd")
        if problems:
            log.warning("%s: not valid against the SSP 1.0 schema (%s); reading it anyway",
                        where, problems[0])
        system = root.find(q(SSD_NS, "System"))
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

        experiment = experiment_of(root, where)
        if experiment.stop is None:
            raise WmrFmuError(f"{where}: ssd:DefaultExperiment has no stopTime")
        steps: dict[str, Fraction] = {}
        for name in components:
            step = experiment.step_of(name)
            if step is None:
                raise WmrFmuError(
                    f"{where}: no step size for component '{name}' (give osp:StepSizeHint, "
                    "osp:FixedStepAlgorithm baseStepSize or oms:FixedStepMaster stepSize)"
                )
            steps[name] = step
        fmu_paths = _extract_fmus(zf, ssp, components, extract_dir)

    data = _scenario_data(root, system, ssp, experiment, components, steps, connections, fmu_paths)
    try:
        scenario = parse_scenario(data, ssp)
    except WmrFmuError as exc:
        raise WmrFmuError(f"{exc} (read from {SSD_FILE})") from None
    try:  # the master's lookup and checks of each FMU file, each file read once
        fmus, instance_fmu = resolve_fmus(scenario)
    except WmrFmuError as exc:
        raise _as_component_error(exc, scenario, components, where) from None
    try:
        _check_declarations(components, instance_fmu, where)
        choices = {name: _choices_as_written(spec.parameters, instance_fmu[name])
                   for name, spec in scenario.instances.items()}
    finally:
        for fmu in fmus.values():
            fmu.cleanup()
    if any(choices[name] != spec.parameters for name, spec in scenario.instances.items()):
        for name, parameters in choices.items():
            data["instances"][name]["parameters"] = parameters
        scenario = parse_scenario(data, ssp)  # the same scenario, with its choices as Strings
    return scenario


def _choices_as_written(parameters: dict[str, Any], fmu: LoadedFmu) -> dict[str, Any]:
    """``parameters`` with a choice's Integer companion ``<name>_code`` = k ≥ 1 (what our export
    writes, :func:`wmr_fmu.ssp.export.as_written`) as the String/Boolean ``<name>`` it selects,
    where the FMU declares that choice and ``<name>`` is not given too; the rest as it is."""
    out: dict[str, Any] = {}
    for key, value in parameters.items():
        name = key.removesuffix("_code")
        companion = choice_companion(fmu.variables, name) if name != key else None
        if (companion is not None and isinstance(value, int) and not isinstance(value, bool)
                and 1 <= value <= len(companion[0].items) and name not in parameters):
            out[name] = companion[0].value_of(value)
        else:
            out[key] = value
    return out


def _as_component_error(exc: WmrFmuError, scenario: Scenario,
                        components: dict[str, _Component], where: str) -> WmrFmuError:
    """An FMU error of the master's lookup, naming the SSD component and archive member."""
    text = str(exc)
    for name, comp in components.items():
        prefix = scenario.where(f"instances.{name}.fmu")
        if text.startswith(prefix):
            return WmrFmuError(f"{where}: component '{name}' ({comp.fmu_member})"
                               f"{text[len(prefix):]}")
    return exc


def _extract_fmus(zf: CheckedArchive, ssp: Path, components: dict[str, _Component],
                  extract_dir: Path | None) -> dict[str, Path]:
    """Archive member → the extracted FMU file, each distinct member once."""
    fmu_dir = extract_dir if extract_dir is not None else _session_extract_dir()
    fmu_dir.mkdir(parents=True, exist_ok=True)
    fmu_paths: dict[str, Path] = {}
    for comp in components.values():
        if comp.fmu_member in fmu_paths:
            continue
        name = PurePosixPath(comp.fmu_member).name
        # always a .fmu file: a member named e.g. camera.py must be read as an FMU (and fail),
        # never built as a scenario-local script (which would run code from the archive)
        target = fmu_dir / f"{len(fmu_paths):02d}_{name}{'' if name.endswith('.fmu') else '.fmu'}"
        try:
            zf.copy_to(comp.fmu_member, target)  # streamed, bounded (archive_safety)
        except OSError as exc:
            raise WmrFmuError(f"{ssp}: cannot extract {comp.fmu_member} into {fmu_dir} "
                              f"({exc.strerror or exc})") from None
        fmu_paths[comp.fmu_member] = target.resolve()
    return fmu_paths


def _scenario_data(root: etree._Element, system: etree._Element, ssp: Path,
                   experiment: Experiment, components: dict[str, _Component],
                   steps: dict[str, Fraction], connections: list[tuple[str, str, str, str]],
                   fmu_paths: dict[str, Path]) -> dict[str, Any]:
    """The scenario as the data :func:`~wmr_fmu.scenario.parse_scenario` reads."""
    assert experiment.stop is not None
    output = experiment.output_interval or min(steps.values())
    data: dict[str, Any] = {
        "name": _identifier_or(root.get("name", ""), ssp.stem),
        "description": system.get("description") or root.get("description") or "",
        "start_time": format_seconds_exact(experiment.start),
        "stop_time": format_seconds_exact(experiment.stop),
        "output_interval": format_seconds_exact(output),
        "coupling": experiment.coupling if experiment.coupling is not None else "jacobi",
        "instances": {
            name: {
                "fmu": str(fmu_paths[comp.fmu_member]),
                "step": format_seconds_exact(steps[name]),
                "parameters": {p: v for p, v, _ in comp.parameters},
                **({"description": comp.description} if comp.description else {}),
                **({"solver_steps": comp.solver_steps} if comp.solver_steps is not None else {}),
            }
            for name, comp in components.items()
        },
        "connections": [f"{a}.{b} -> {c}.{d}" for a, b, c, d in connections],
    }
    if experiment.order:
        data["order"] = experiment.order
    if experiment.reference:
        data["reference"] = experiment.reference
    if experiment.record:
        data["record"] = experiment.record
    return data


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
    elements = system.find(q(SSD_NS, "Elements"))
    if elements is None or len(elements) == 0:
        raise WmrFmuError(f"{where}: the system has no components")
    for element in elements:
        if not isinstance(element.tag, str):
            continue
        line = element.sourceline
        if element.tag == q(SSD_NS, "System"):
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
        if implementation not in ("any", "CoSimulation", "ModelExchange"):
            raise WmrFmuError(
                f"{c_where}: unsupported implementation '{implementation}' (CoSimulation, or "
                "ModelExchange for an FMI 3.0 model exchange FMU, which the master integrates)"
            )
        source = element.get("source", "")
        member = _archive_member(source, "", c_where, "FMU")
        if member not in members:
            raise WmrFmuError(f"{c_where}: missing FMU '{source}' (not in {ssp})")
        connectors = read_connectors(element)
        components[name] = _Component(
            name=name, fmu_member=member, connectors=connectors,
            parameters=_read_bindings(element, zf, ssp, c_where),
            description=element.get("description", ""),
            solver_steps=_solver_steps(element, c_where),
            implementation=implementation, line=line,
        )
    return components


def _solver_steps(element: etree._Element, where: str) -> int | None:
    """The ``solverSteps`` of a component's ``wmr:Step`` annotation (``None``: absent)."""
    node = annotation_child(element, WMR_ANNOTATION_TYPE, q(WMR_NS, "Step"))
    text = node.get("solverSteps") if node is not None else None
    if text is None:
        return None
    if not text.isdigit() or int(text) < 1:
        raise WmrFmuError(f"{where}: wmr:Step solverSteps must be an integer >= 1, got {text!r}")
    return int(text)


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
            ends.append((element, connector, components[element].connectors[connector].kind))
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


def _check_declarations(
    components: dict[str, _Component], instance_fmu: dict[str, LoadedFmu], where: str
) -> None:
    """What only the SSD declares: connectors name FMU variables of their kind's causality, type
    and a unit the master's rule accepts (:func:`wmr_fmu.master.checks.units_compatible`);
    parameter units are the FMU's. Connections, parameter values and the rest: the master."""
    for name, comp in components.items():
        fmu = instance_fmu[name]
        if comp.implementation == "ModelExchange" and fmu.interface != "me":
            raise WmrFmuError(
                f"{where}: line {comp.line}: component '{name}': unsupported implementation "
                f"'ModelExchange': {fmu.path} is run as a co-simulation FMU (the master integrates "
                "FMI 3.0 model exchange FMUs only)")
        for connector in comp.connectors.values():
            var = fmu.variables.get(connector.name)
            if var is None:
                raise WmrFmuError(
                    f"{where}: line {connector.line}: unknown connector '{name}.{connector.name}'"
                    f": {comp.fmu_member} has no variable '{connector.name}'"
                )
            if connector.kind != var.causality:
                raise WmrFmuError(
                    f"{where}: line {connector.line}: connector '{name}.{connector.name}' has "
                    f"kind '{connector.kind}' but the FMU variable's causality is "
                    f"'{var.causality}'"
                )
            _check_connector_type(connector, var, fmu, f"{where}: line {connector.line}: "
                                  f"connector '{name}.{connector.name}'")
        for pname, _value, unit in comp.parameters:
            var = fmu.variables.get(pname)
            if var is not None and unit is not None and var.unit is not None and unit != var.unit:
                raise WmrFmuError(
                    f"{where}: component '{name}': parameter '{pname}' is given in [{unit}] but "
                    f"the FMU uses [{var.unit}]: unit conversion is not supported"
                )


def _check_connector_type(connector: Connector, var: Variable, fmu: LoadedFmu, where: str) -> None:
    """A connector's declared type and unit against its FMU variable, as the master compares the
    two ends of a connection: the same type, compatible units (the values are passed unconverted,
    so a connector in [deg] on a variable in [rad] would be a silent wrong result)."""
    if connector.type is None:
        return  # no type element: the FMU's type is used
    if connector.type != var.type:
        raise WmrFmuError(f"{where} is declared {connector.type} but the FMU variable is "
                          f"{var.type}")
    declared = dataclasses.replace(var, unit=connector.unit)
    if not units_compatible(fmu, declared, fmu, var):
        raise WmrFmuError(f"{where} is declared in [{connector.unit}] but the FMU variable is in "
                          f"[{var.unit}]: unit conversion is not supported")


_EXTRACT_DIRS: list[Path] = []


def _session_extract_dir() -> Path:
    """A temporary folder for FMUs taken out of SSP archives, removed at interpreter exit."""
    if not _EXTRACT_DIRS:
        _EXTRACT_DIRS.append(extraction_dir("ssp"))  # removed at exit (archive_safety)
    d = _EXTRACT_DIRS[0] / f"ssp{len(list(_EXTRACT_DIRS[0].iterdir()))}"
    return d


def read_experiment(path: Path | str) -> tuple[Fraction, Fraction | None, Fraction | None]:
    """(start, stop, output interval) an ``.ssp`` or ``OspSystemStructure.xml`` asks for.

    SSP: :func:`~wmr_fmu.ssp.model.experiment_of` (the reader :func:`load_ssp` uses); OSP:
    ``StartTime``/``EndTime``, no output interval. Nothing is extracted.
    """
    p = Path(path)
    if p.is_dir():
        p = p / OSP_FILE
    if p.suffix.lower() == ".xml":
        return read_osp_experiment(p)
    with _open_archive(p) as zf:
        root, where = _read_ssd(zf, p)
    experiment = experiment_of(root, where)
    return experiment.start, experiment.stop, experiment.output_interval


def is_ssp_path(text: str | Path) -> bool:
    """Whether a ``wmr-fmu run`` argument names an SSP archive."""
    return str(text).lower().endswith(".ssp")
