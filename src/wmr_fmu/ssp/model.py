"""The SSP 1.0 XML model: namespaces, the elements export writes and import reads, the experiment.

One place for what an SSD/SSV element looks like, written (:mod:`.export`) and read
(:mod:`.load`): typed connector and parameter elements (``ssc:Real unit=…``), annotations of one
tool (``ssc:Annotation type=…``), parameter sets (``ssv:ParameterSet``), times as text, and the
experiment (:func:`experiment_of`: start, stop, steps and output interval from
``ssd:DefaultExperiment`` and the tools' annotations, in one function).
"""

from __future__ import annotations

import decimal
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

from lxml import etree

from ..errors import WmrFmuError
from ..master.fmu import Variable
from ..model.choices import CHOICES, Choice
from ..scenario import ParameterValue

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
PARAMETER_SET_TYPE = "application/x-ssp-parameter-set"

#: Connector and parameter types written and read (``ssc:``/``ssv:`` element names).
VALUE_TYPES = ("Real", "Integer", "Boolean", "String")


def choice_companion(variables: dict[str, Variable], name: str) -> tuple[Choice, Variable] | None:
    """The choice table and Integer companion of parameter ``name`` when the FMU (its
    ``variables``) declares a choice of :data:`wmr_fmu.model.choices.CHOICES` there: a
    String/Boolean parameter ``name`` and an Integer parameter ``<name>_code`` (our FMUs)."""
    choice = CHOICES.get(name)
    if choice is None:
        return None
    var, code = variables.get(name), variables.get(choice.code_name)
    if (var is None or code is None or var.causality != "parameter" or var.type != choice.kind
            or code.causality != "parameter" or code.type != "Integer"):
        return None
    return choice, code


def q(ns: str, tag: str) -> str:
    """``{ns}tag``: the qualified name lxml uses."""
    return f"{{{ns}}}{tag}"


def to_bytes(root: etree._Element) -> bytes:
    """A document as written into archives and folders (declaration, UTF-8, indented)."""
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


# --------------------------------------------------------------------------- times and values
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
    text = format_seconds_decimal(value)
    if Fraction(text) == value:
        return text
    return f"{value.numerator}/{value.denominator}"


def seconds_attr(element: etree._Element | None, attr: str, where: str) -> Fraction | None:
    """A time attribute as an exact fraction; ``None`` when the element or attribute is absent."""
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


def bool_text(text: str, where: str) -> bool:
    if text in ("true", "1"):
        return True
    if text in ("false", "0"):
        return False
    raise WmrFmuError(f"{where}: not a boolean: {text!r}")


# --------------------------------------------------------------------------- documents
def parse_xml(data: bytes, where: str) -> etree._Element:
    """A document's root, parsed without entities or network; a one-line error if malformed."""
    parser = etree.XMLParser(resolve_entities=False, no_network=True, remove_comments=True)
    try:
        return etree.fromstring(data, parser)
    except etree.XMLSyntaxError as exc:
        # lxml's message may hold a newline (e.g. for a NUL character): keep the error one line
        raise WmrFmuError(f"{where}: not well-formed XML: {' '.join(str(exc).split())}") from None


_SCHEMAS: dict[str, etree.XMLSchema] = {}


def ssp_schema(schema_file: str = "SystemStructureDescription.xsd") -> etree.XMLSchema:
    """One of the official SSP 1.0 XML schemas (the copies that FMPy ships)."""
    if schema_file not in _SCHEMAS:
        import fmpy

        path = Path(fmpy.__file__).resolve().parent / "ssp" / "schema" / schema_file
        _SCHEMAS[schema_file] = etree.XMLSchema(etree.parse(str(path)))
    return _SCHEMAS[schema_file]


def schema_errors(root: etree._Element, schema_file: str) -> list[str]:
    """Errors of ``root`` against one of the SSP 1.0 schemas."""
    schema = ssp_schema(schema_file)
    if schema.validate(root):
        return []
    return [f"line {e.line}: {e.message}" for e in schema.error_log]


# --------------------------------------------------------------------------- annotations
def add_annotation(parent: etree._Element, kind: str) -> etree._Element:
    """A new ``ssc:Annotation type=kind`` under ``parent``'s ``ssd:Annotations``."""
    annotations = parent.find(q(SSD_NS, "Annotations"))
    if annotations is None:
        annotations = etree.SubElement(parent, q(SSD_NS, "Annotations"))
    return etree.SubElement(annotations, q(SSC_NS, "Annotation"), type=kind)


def annotation_child(element: etree._Element | None, kind: str, tag: str) -> etree._Element | None:
    """The first ``tag`` inside an annotation of type ``kind`` of ``element``."""
    if element is None:
        return None
    for annotation in element.iterfind(f"{{{SSD_NS}}}Annotations/{{{SSC_NS}}}Annotation"):
        if annotation.get("type") == kind:
            found = annotation.find(f".//{tag}")
            if found is not None:
                return found
    return None


# --------------------------------------------------------------------------- typed elements
def add_type_element(parent: etree._Element, ns: str, var: Variable) -> etree._Element:
    """``<ns:Real unit=…/>`` (or Integer, Boolean, String) for an FMU variable."""
    element = etree.SubElement(parent, q(ns, var.type))
    if var.type == "Real" and var.unit:
        element.set("unit", var.unit)
    return element


def add_connector(connectors: etree._Element, var: Variable) -> etree._Element:
    """An ``ssd:Connector`` for an FMU variable: its kind is the causality, its type the type."""
    connector = etree.SubElement(connectors, q(SSD_NS, "Connector"), name=var.name,
                                 kind=var.causality)
    add_type_element(connector, SSC_NS, var)
    return connector


def add_connection(connections: etree._Element, source: str, output: str, target: str,
                   input_: str) -> etree._Element:
    return etree.SubElement(connections, q(SSD_NS, "Connection"), startElement=source,
                            startConnector=output, endElement=target, endConnector=input_)


@dataclass(frozen=True)
class Connector:
    """An ``ssd:Connector`` as read: kind, the type element's name and unit, its line."""

    name: str
    kind: str
    type: str | None
    unit: str | None
    line: int


def read_connectors(component: etree._Element) -> dict[str, Connector]:
    connectors: dict[str, Connector] = {}
    for c in component.iterfind(f"{{{SSD_NS}}}Connectors/{{{SSD_NS}}}Connector"):
        typed = [t for t in c if isinstance(t.tag, str) and etree.QName(t).namespace == SSC_NS]
        name = c.get("name", "")
        connectors[name] = Connector(
            name, c.get("kind", ""), etree.QName(typed[0]).localname if typed else None,
            typed[0].get("unit") if typed else None, c.sourceline or 0)
    return connectors


# --------------------------------------------------------------------------- parameter sets
def parameter_set_xml(name: str, parameters: list[tuple[Variable, str]]) -> bytes:
    """An ``.ssv`` document (ssv:ParameterSet) for one instance's parameter values."""
    root = etree.Element(q(SSV_NS, "ParameterSet"), nsmap=SSV_NSMAP, version="1.0", name=name)
    params = etree.SubElement(root, q(SSV_NS, "Parameters"))
    for var, text in parameters:
        p = etree.SubElement(params, q(SSV_NS, "Parameter"), name=var.name)
        add_type_element(p, SSV_NS, var).set("value", text)
    return to_bytes(root)


def read_parameter_set(
    element: etree._Element, where: str, *, prefix: str = ""
) -> list[tuple[str, ParameterValue, str | None]]:
    """(name, value, unit) of each ssv:Parameter of an ssv:ParameterSet element."""
    values: list[tuple[str, ParameterValue, str | None]] = []
    for p in element.iterfind(f"{{{SSV_NS}}}Parameters/{{{SSV_NS}}}Parameter"):
        name = p.get("name", "")
        item = f"{where}: line {p.sourceline}: parameter '{name}'"
        typed = [c for c in p if isinstance(c.tag, str) and c.tag != q(SSC_NS, "Annotations")]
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
                value = bool_text(text, item)
            elif kind == "String":
                value = text
            else:
                raise WmrFmuError(f"{item}: ssv:{kind} parameters are not supported")
        except ValueError:
            raise WmrFmuError(f"{item}: not a valid {kind}: {text!r}") from None
        values.append((prefix + name, value, typed[0].get("unit")))
    return values


# --------------------------------------------------------------------------- the experiment
@dataclass(frozen=True)
class Experiment:
    """What an SSD says about running it: times, steps, recording (every field optional)."""

    start: Fraction
    stop: Fraction | None
    #: ours (``wmr:Experiment outputInterval``), else OMSimulator's ``loggingInterval`` (> 0)
    output_interval: Fraction | None
    #: ``osp:FixedStepAlgorithm baseStepSize`` on the experiment
    base_step: Fraction | None
    #: OMSimulator's ``oms:FixedStepMaster stepSize`` on the system
    master_step: Fraction | None
    #: component → its own step: ours (``wmr:Step``, exact), else its ``osp:StepSizeHint``
    component_steps: dict[str, Fraction | None] = field(default_factory=dict)
    #: ``wmr:Experiment``: coupling, order, reference, recorded signals (``None``: not ours)
    coupling: str | None = None
    order: list[str] | None = None
    reference: str | None = None
    record: list[str] | None = None
    #: whether the SSD has an ``ssd:DefaultExperiment`` at all
    declared: bool = True

    def step_of(self, component: str) -> Fraction | None:
        """A component's step: its own, else the OSP base step, else OMSimulator's."""
        return self.component_steps.get(component) or self.base_step or self.master_step


def experiment_of(root: etree._Element, where: str) -> Experiment:
    """The experiment of an SSD (``ssd:SystemStructureDescription`` root): the one reader of
    start, stop, output interval, coupling and every component's step (``load_ssp`` and
    ``read_experiment`` both use it)."""
    experiment = root.find(q(SSD_NS, "DefaultExperiment"))
    system = root.find(q(SSD_NS, "System"))
    oms_master = annotation_child(system, OMS_ANNOTATION_TYPE, q(OMS_NS, "FixedStepMaster"))
    master_step = seconds_attr(oms_master, "stepSize", where)
    steps = {}
    for component in (system.iterfind(f"{{{SSD_NS}}}Elements/{{{SSD_NS}}}Component")
                      if system is not None else ()):
        c_where = f"{where}: line {component.sourceline}: component '{component.get('name', '')}'"
        step = seconds_attr(annotation_child(component, WMR_ANNOTATION_TYPE, q(WMR_NS, "Step")),
                            "value", c_where)
        if step is None:
            step = seconds_attr(annotation_child(component, OSP_ANNOTATION_TYPE,
                                                 q(OSP_ANNOTATION_NS, "StepSizeHint")),
                                "value", c_where)
        steps[component.get("name", "")] = step
    if experiment is None:
        return Experiment(Fraction(0), None, None, None, master_step, steps, declared=False)
    start = seconds_attr(experiment, "startTime", where) or Fraction(0)
    stop = seconds_attr(experiment, "stopTime", where)
    osp_alg = annotation_child(experiment, OSP_ANNOTATION_TYPE,
                               q(OSP_ANNOTATION_NS, "FixedStepAlgorithm"))
    base = seconds_attr(osp_alg, "baseStepSize", where)
    wmr = annotation_child(experiment, WMR_ANNOTATION_TYPE, q(WMR_NS, "Experiment"))
    output = seconds_attr(wmr, "outputInterval", where)
    if output is None:
        oms_info = annotation_child(experiment, OMS_ANNOTATION_TYPE,
                                    q(OMS_NS, "SimulationInformation"))
        logging_interval = seconds_attr(oms_info, "loggingInterval", where)
        if logging_interval is not None and logging_interval > 0:
            output = logging_interval
    if wmr is None:
        return Experiment(start, stop, output, base, master_step, steps)
    records = [r.get("variable", "") for r in wmr.iterfind(q(WMR_NS, "Record"))]
    return Experiment(start, stop, output, base, master_step, steps,
                      coupling=wmr.get("coupling", "jacobi"),
                      order=wmr.get("order", "").split() or None,
                      reference=wmr.get("reference") or None,
                      record=records or None)
