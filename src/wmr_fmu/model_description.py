"""The modelDescription.xml post-processor: what pythonfmu cannot declare, added after its build.

pythonfmu 0.7 writes no units, no min/max, no output dependencies and no ``InitialUnknowns``.
Every FMU wmr-fmu builds gets them here, in one place: the project's own FMUs
(:mod:`wmr_fmu.fmubuild`, from the slaves' port declarations), scenario-local slave scripts
(:mod:`wmr_fmu.master.scripts`, from their ``PORT_UNITS``/``OUTPUT_DEPENDENCIES``) and the
test FMUs of the master's tests. :class:`XmlEdits` says what to change;
:func:`post_process` applies it to the XML, :func:`post_process_fmu` to an FMU file in place.
"""

from __future__ import annotations

import io
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from . import __version__
from .atomic import write_atomic

#: Children of ``fmiModelDescription`` that come after ``UnitDefinitions`` (FMI 2.0 schema order).
_AFTER_UNIT_DEFINITIONS = ("TypeDefinitions", "LogCategories", "DefaultExperiment",
                           "VendorAnnotations", "ModelVariables")


@dataclass(frozen=True)
class VariableEdit:
    """What to set on one ScalarVariable (``None``: leave as it is)."""

    unit: str | None = None  # Real only
    description: str | None = None
    minimum: float | None = None  # Real and Integer
    maximum: float | None = None
    #: Real only: the exact start value (pythonfmu writes 16 significant digits, which can be one
    #: ulp off, e.g. 19.2 for 19.200000000000003); written back in full where a start is written
    start: float | None = None


@dataclass(frozen=True)
class XmlEdits:
    """The changes :func:`post_process` makes to a modelDescription.xml."""

    #: Attributes of ``fmiModelDescription`` (guid, version, description, ...).
    attributes: Mapping[str, str] = field(default_factory=dict)
    #: Attributes of ``CoSimulation`` (capability flags).
    cosimulation: Mapping[str, str] = field(default_factory=dict)
    #: Per variable name; a name the FMU does not have is an error.
    variables: Mapping[str, VariableEdit] = field(default_factory=dict)
    #: Base-unit exponents of the units used (``{"N": {"kg": "1", "m": "1", "s": "-2"}}``); a
    #: unit not listed gets a ``<Unit>`` without ``<BaseUnit>``.
    base_units: Mapping[str, Mapping[str, str]] = field(default_factory=dict)
    #: Output name → the inputs it depends on directly (``[]``: none); outputs not listed keep
    #: what the XML says (FMI 2.0: no ``dependencies`` attribute means all inputs).
    dependencies: Mapping[str, Sequence[str]] = field(default_factory=dict)
    #: Declare every output ``initial="calculated"`` (no start value) and list them all as
    #: ``InitialUnknowns``.
    calculated_outputs: bool = False


def _fmt_real(value: float) -> str:
    return repr(float(value))  # the shortest text that reads back as the same double


def _unit_definitions(root: ET.Element, units: Sequence[str],
                      base_units: Mapping[str, Mapping[str, str]]) -> None:
    if not units:
        return
    definitions = root.find("UnitDefinitions")
    if definitions is None:
        definitions = ET.Element("UnitDefinitions")
        children = list(root)
        position = next((i for i, c in enumerate(children) if c.tag in _AFTER_UNIT_DEFINITIONS),
                        len(children))
        root.insert(position, definitions)
    declared = {u.get("name") for u in definitions.findall("Unit")}
    for unit in units:
        if unit in declared:
            continue
        element = ET.SubElement(definitions, "Unit", name=unit)
        if base_units.get(unit):
            ET.SubElement(element, "BaseUnit", dict(base_units[unit]))


def post_process(xml: bytes, edits: XmlEdits) -> bytes:
    """``xml`` (a modelDescription.xml) with ``edits`` applied; ``ValueError`` naming a variable
    that the XML does not have."""
    root = ET.fromstring(xml)
    for key, value in edits.attributes.items():
        root.set(key, value)
    root.set("generationTool", f"{root.get('generationTool', 'PythonFMU')} + wmr-fmu {__version__}")
    cs = root.find("CoSimulation")
    if cs is not None:
        for key, value in edits.cosimulation.items():
            cs.set(key, value)
    variables = root.find("ModelVariables")
    if variables is None:
        raise ValueError("modelDescription.xml has no ModelVariables")
    scalars = variables.findall("ScalarVariable")
    index = {sv.get("name"): i for i, sv in enumerate(scalars, start=1)}
    unknown = sorted(set(edits.variables) - set(index))
    if unknown:
        raise ValueError(f"no variable {unknown[0]!r} in the FMU")

    units: list[str] = []
    output_indices: list[int] = []
    for i, sv in enumerate(scalars, start=1):
        edit = edits.variables.get(sv.get("name", ""))
        typed = sv[0] if len(sv) else None
        if edit is not None:
            if edit.description is not None:
                sv.set("description", edit.description)
            if typed is not None and typed.tag == "Real":
                if edit.unit:
                    typed.set("unit", edit.unit)
                    units.append(edit.unit)
                if edit.minimum is not None:
                    typed.set("min", _fmt_real(edit.minimum))
                if edit.maximum is not None:
                    typed.set("max", _fmt_real(edit.maximum))
                if edit.start is not None and "start" in typed.attrib:
                    typed.set("start", _fmt_real(edit.start))
            elif typed is not None and typed.tag == "Integer":
                if edit.minimum is not None:
                    typed.set("min", str(int(edit.minimum)))
                if edit.maximum is not None:
                    typed.set("max", str(int(edit.maximum)))
        if sv.get("causality") == "output":
            output_indices.append(i)
            if edits.calculated_outputs:
                sv.set("initial", "calculated")
                if typed is not None:
                    typed.attrib.pop("start", None)
    _unit_definitions(root, sorted(set(units)), edits.base_units)

    structure = root.find("ModelStructure")
    if structure is None:
        structure = ET.SubElement(root, "ModelStructure")
    outputs = structure.find("Outputs")
    names = {i: n for n, i in index.items()}
    for output, inputs in edits.dependencies.items():
        for name in (output, *inputs):
            if name not in index:
                raise ValueError(f"output dependencies: no variable {name!r} in the FMU")
    if outputs is not None:
        for unknown_element in outputs.findall("Unknown"):
            name = names.get(int(unknown_element.get("index", "0")))
            if name in edits.dependencies:
                unknown_element.set("dependencies",
                                    " ".join(str(index[d]) for d in edits.dependencies[name]))
    if edits.calculated_outputs:
        for child in structure.findall("InitialUnknowns"):
            structure.remove(child)
        if output_indices:
            initial = ET.SubElement(structure, "InitialUnknowns")
            for i in output_indices:
                ET.SubElement(initial, "Unknown", index=str(i))
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def post_process_fmu(fmu: Path, edits: XmlEdits) -> None:
    """Apply ``edits`` to the modelDescription.xml of the FMU file ``fmu``, in place (atomically;
    read through the checked archive reader, as any FMU)."""
    from .archive_safety import open_archive

    with open_archive(fmu, kind="FMU") as archive:
        members = {n: b"".join(archive.stream(n)) for n in archive.names()}
    members["modelDescription.xml"] = post_process(members["modelDescription.xml"], edits)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    write_atomic(fmu, buffer.getvalue(), mkdir=False)


def units_and_dependencies(units: Mapping[str, str],
                           dependencies: Mapping[str, Sequence[str]]) -> XmlEdits:
    """The edits of a pythonfmu script FMU that declares only units and output dependencies."""
    return XmlEdits(variables={name: VariableEdit(unit=unit) for name, unit in units.items()},
                    dependencies=dict(dependencies))
