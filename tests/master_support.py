"""Helpers for the master's tests: build small real FMUs with pythonfmu (no mocks).

Each script in ``tests/master_fmus/`` has a unique module name. After building, the
``modelDescription.xml`` is post-processed to declare units and output dependencies (which
pythonfmu 0.7 cannot express), the same way the project's own FMUs are post-processed.
"""

from __future__ import annotations

import shutil
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from pythonfmu.builder import FmuBuilder

FMU_SCRIPTS = Path(__file__).parent / "master_fmus"

#: Units per FMU and variable, and which inputs each output depends on directly
#: ([] = no direct feed-through).
SPECS: dict[str, dict[str, dict[str, object]]] = {
    "wmrtest_ramp": {"units": {"y": "m", "slope": "m/s", "offset": "m"}, "deps": {"y": []}},
    "wmrtest_gain": {"units": {"u": "m", "y": "m"}, "deps": {"y": ["u"]}},
    "wmrtest_integrator": {"units": {"u": "m", "x": "m", "x0": "m"}, "deps": {"x": []}},
    "wmrtest_counter": {
        "units": {"u": "m", "last_time": "s", "last_step": "s", "end_time": "s", "seen": "m"},
        "deps": {n: [] for n in (
            "steps", "last_time", "last_step", "end_time", "seen", "seen_flag", "seen_count",
            "odd")},
    },
    "wmrtest_failing": {"units": {"y": "m", "fail_at": "s"}, "deps": {"y": []}},
}


def _postprocess(fmu: Path, units: dict[str, str], deps: dict[str, list[str]]) -> None:
    with zipfile.ZipFile(fmu) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    root = ET.fromstring(members["modelDescription.xml"])
    variables = root.find("ModelVariables")
    assert variables is not None
    index = {sv.get("name"): i + 1 for i, sv in enumerate(variables)}
    for sv in variables:
        unit = units.get(sv.get("name", ""))
        real = sv.find("Real")
        if unit and real is not None:
            real.set("unit", unit)
    if units:
        defs = ET.Element("UnitDefinitions")
        for u in sorted(set(units.values())):
            ET.SubElement(defs, "Unit", name=u)
        pos = list(root).index(root.find("ModelVariables"))
        # UnitDefinitions come before LogCategories / ModelVariables in the schema
        cats = root.find("LogCategories")
        pos = list(root).index(cats) if cats is not None else pos
        root.insert(pos, defs)
    outputs = root.find("ModelStructure/Outputs")
    if outputs is not None:
        names = {i: n for n, i in index.items()}
        for unknown in outputs:
            name = names[int(unknown.get("index", "0"))]
            if name in deps:
                unknown.set("dependencies", " ".join(str(index[d]) for d in deps[name]))
    members["modelDescription.xml"] = ET.tostring(root, xml_declaration=True, encoding="UTF-8")
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    tmp.replace(fmu)


def build_test_fmu(module: str, out_dir: Path) -> Path:
    """Build ``tests/master_fmus/<module>.py`` into ``out_dir`` and post-process its XML."""
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu = Path(FmuBuilder.build_FMU(FMU_SCRIPTS / f"{module}.py", dest=out_dir))
    spec = SPECS[module]
    _postprocess(fmu, dict(spec["units"]), dict(spec["deps"]))  # type: ignore[arg-type]
    return fmu


def build_all_test_fmus(out_dir: Path) -> dict[str, Path]:
    return {m: build_test_fmu(m, out_dir) for m in SPECS}


def copy_fmu(src: Path, dest: Path) -> Path:
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy2(src, dest)
    return dest
