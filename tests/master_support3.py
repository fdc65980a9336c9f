"""FMI 3.0 twins of the master's small test FMUs, built with pythonfmu3 (no mocks).

Each script in ``tests/master_fmus3/`` has a unique module name. pythonfmu3 writes no units and
no output dependencies (an output without ``dependencies`` depends on every input): after the
build, ``modelDescription.xml`` gets the units (``UnitDefinitions`` and ``unit`` attributes) and
the outputs' ``dependencies`` (value references, FMI 3.0 §2.4.8) the tests need.
"""

from __future__ import annotations

import shutil
import zipfile
from pathlib import Path

from lxml import etree
from pythonfmu3.builder import FmuBuilder

FMU_SCRIPTS = Path(__file__).parent / "master_fmus3"

#: units per FMU and variable, and which inputs each output depends on directly
SPECS: dict[str, dict[str, dict[str, object]]] = {
    "wmrtest3_ramp": {"units": {"y": "m", "slope": "m/s", "offset": "m"}, "deps": {"y": []}},
    "wmrtest3_gain": {"units": {"u": "m", "y": "m"}, "deps": {"y": ["u"]}},
    "wmrtest3_integrator": {"units": {"u": "m", "x": "m", "x0": "m"}, "deps": {"x": []}},
    "wmrtest3_counter": {"units": {}, "deps": {n: [] for n in (
        "steps", "odd", "seen_count", "seen_flag", "level", "y")}},
    "wmrtest3_decay": {"units": {"x": "m", "x0": "m"}, "deps": {"x": []}},
    "wmrtest3_unicycle": {"units": {}, "deps": {n: [] for n in ("x_b", "y_b", "theta", "x_p",
                                                                "y_p")}},
}

#: base units (SI exponents) of the units above
_BASE = {"m": {"m": "1"}, "m/s": {"m": "1", "s": "-1"}, "s": {"s": "1"}}


def post_process(fmu: Path, units: dict[str, str], deps: dict[str, list[str]]) -> None:
    """Write ``units`` and ``deps`` into the FMU's ``modelDescription.xml`` (in place)."""
    with zipfile.ZipFile(fmu) as zf:
        members = [(info, zf.read(info)) for info in zf.infolist()]
    xml = next(data for info, data in members if info.filename == "modelDescription.xml")
    root = etree.fromstring(xml)
    variables = {v.get("name"): v for v in root.find("ModelVariables")}
    if units:
        defs = etree.Element("UnitDefinitions")
        for name in sorted(set(units.values())):
            unit = etree.SubElement(defs, "Unit", name=name)
            etree.SubElement(unit, "BaseUnit", **_BASE[name])
        anchor = root.find("CoSimulation")
        if anchor is None:
            anchor = root.find("ModelExchange")
        anchor.addnext(defs)
        for var, unit in units.items():
            variables[var].set("unit", unit)
    for out in root.find("ModelStructure").findall("Output"):
        name = next(n for n, v in variables.items() if v.get("valueReference") == out.get("valueReference"))
        if name in deps:
            refs = [variables[d].get("valueReference") for d in deps[name]]
            out.set("dependencies", " ".join(refs))
            if refs:
                out.set("dependenciesKind", " ".join("dependent" for _ in refs))
    data = etree.tostring(root, xml_declaration=True, encoding="UTF-8")
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for info, content in members:
            zf.writestr(info, data if info.filename == "modelDescription.xml" else content)
    tmp.replace(fmu)


def build_test_fmu3(module: str, out_dir: Path) -> Path:
    """Build ``tests/master_fmus3/<module>.py`` into ``out_dir`` and post-process its XML."""
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu = Path(FmuBuilder.build_FMU(FMU_SCRIPTS / f"{module}.py", dest=out_dir))
    spec = SPECS[module]
    post_process(fmu, spec["units"], spec["deps"])  # type: ignore[arg-type]
    return fmu


def build_all_test_fmus3(out_dir: Path) -> dict[str, Path]:
    return {m: build_test_fmu3(m, out_dir) for m in SPECS}


def copy_fmu(src: Path, dest: Path) -> Path:
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy2(src, dest)
    return dest
