"""Scenario-local FMUs: a pythonfmu slave script (``.py``) named in a scenario is built on demand.

``fmu = "fmus/my_source.py"`` in a scenario builds the script with pythonfmu into
``<script dir>/build/<stem>-<hash>.fmu`` (rebuilt when the script changes) and uses that FMU.
pythonfmu 0.7 cannot declare units or output dependencies, so the script may define two literal
module-level dicts, read without executing the script (:func:`ast.literal_eval`):

* ``PORT_UNITS = {"force": "N", ...}`` — units of Real variables (added with ``UnitDefinitions``);
* ``OUTPUT_DEPENDENCIES = {"force": [], ...}`` — the inputs each output depends on directly
  (``[]`` = no direct feed-through; without an entry FMI 2.0 means "all inputs").

The script's module name must be unique in the process (pythonfmu FMUs share ``sys.modules``).
"""

from __future__ import annotations

import ast
import hashlib
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from ..archive_safety import open_archive
from ..errors import WmrFmuError


def _literal(tree: ast.Module, name: str) -> dict:
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == name for t in node.targets
        ):
            value = ast.literal_eval(node.value)
            if not isinstance(value, dict):
                raise ValueError(f"{name} must be a dict literal")
            return value
    return {}


def postprocess_model_description(fmu: Path, units: dict[str, str],
                                  dependencies: dict[str, list[str]]) -> None:
    """Add units (with ``UnitDefinitions``) and output dependencies to an FMU's XML, in place."""
    with open_archive(fmu, kind="FMU") as archive:  # the checked reader, as for any FMU
        members = {n: b"".join(archive.stream(n)) for n in archive.names()}
    root = ET.fromstring(members["modelDescription.xml"])
    variables = root.find("ModelVariables")
    if variables is None:
        raise ValueError("modelDescription.xml has no ModelVariables")
    index = {sv.get("name"): i + 1 for i, sv in enumerate(variables)}
    for sv in variables:
        unit = units.get(sv.get("name", ""))
        real = sv.find("Real")
        if unit and real is not None:
            real.set("unit", unit)
    if units and root.find("UnitDefinitions") is None:
        defs = ET.Element("UnitDefinitions")
        for u in sorted(set(units.values())):
            ET.SubElement(defs, "Unit", name=u)
        anchor = root.find("LogCategories")
        if anchor is None:
            anchor = variables
        root.insert(list(root).index(anchor), defs)
    outputs = root.find("ModelStructure/Outputs")
    if outputs is not None:
        names = {i: n for n, i in index.items()}
        for unknown in outputs:
            name = names.get(int(unknown.get("index", "0")))
            if name in dependencies:
                unknown.set("dependencies", " ".join(str(index[d]) for d in dependencies[name]))
    members["modelDescription.xml"] = ET.tostring(root, xml_declaration=True, encoding="UTF-8")
    tmp = fmu.with_name(f".{fmu.name}.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    tmp.replace(fmu)


def build_script_fmu(script: Path, where: str) -> Path:
    """The FMU built from a pythonfmu slave script (cached by content hash)."""
    if not script.is_file():
        raise WmrFmuError(f"{where}: slave script not found: {script}")
    source = script.read_bytes()
    digest = hashlib.sha256(source).hexdigest()[:12]
    out_dir = script.parent / "build"
    fmu = out_dir / f"{script.stem}-{digest}.fmu"
    if fmu.is_file():
        return fmu
    try:
        tree = ast.parse(source, filename=str(script))
        units = _literal(tree, "PORT_UNITS")
        deps = _literal(tree, "OUTPUT_DEPENDENCIES")
    except (SyntaxError, ValueError) as exc:
        raise WmrFmuError(f"{where}: {script}: {exc}") from None
    from pythonfmu.builder import FmuBuilder

    out_dir.mkdir(parents=True, exist_ok=True)
    staging = out_dir / f".staging-{digest}"
    staging.mkdir(exist_ok=True)
    try:
        built = Path(FmuBuilder.build_FMU(script, dest=staging))
        postprocess_model_description(built, units, deps)
        built.replace(fmu)
    except WmrFmuError:
        raise
    except Exception as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise WmrFmuError(f"{where}: cannot build an FMU from {script}: {first}") from None
    finally:
        for p in staging.glob("*"):
            p.unlink(missing_ok=True)
        staging.rmdir()
    return fmu
