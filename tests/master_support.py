"""Helpers for the master's tests: build small real FMUs with pythonfmu (no mocks).

Each script in ``tests/master_fmus/`` has a unique module name. After building, the
``modelDescription.xml`` is post-processed to declare units and output dependencies (which
pythonfmu 0.7 cannot express) by the post-processor the project's own FMUs go through
(:mod:`wmr_fmu.model_description`).
"""

from __future__ import annotations

import shutil
from pathlib import Path

from pythonfmu.builder import FmuBuilder

from wmr_fmu.model_description import post_process_fmu, units_and_dependencies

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


def build_test_fmu(module: str, out_dir: Path) -> Path:
    """Build ``tests/master_fmus/<module>.py`` into ``out_dir`` and post-process its XML."""
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu = Path(FmuBuilder.build_FMU(FMU_SCRIPTS / f"{module}.py", dest=out_dir))
    spec = SPECS[module]
    post_process_fmu(fmu, units_and_dependencies(spec["units"], spec["deps"]))  # type: ignore[arg-type]
    return fmu


def build_all_test_fmus(out_dir: Path) -> dict[str, Path]:
    return {m: build_test_fmu(m, out_dir) for m in SPECS}


def copy_fmu(src: Path, dest: Path) -> Path:
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy2(src, dest)
    return dest


def with_our_runtime(fmu: Path, out_dir: Path) -> Path:
    """A copy of the pythonfmu-built ``fmu`` in ``out_dir`` whose binary is our C runtime
    (:func:`wmr_fmu.fmubuild.compile_runtime`, with its manifest): the master then loads it
    natively and may run its step loop in C (:mod:`wmr_fmu.master.cloop`)."""
    import re
    import zipfile

    from wmr_fmu import fmubuild

    runtime = fmubuild.compile_runtime(out_dir / ".runtime")
    assert runtime is not None, "a C compiler builds our runtime"
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / fmu.name
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as dst:
        xml = src.read("modelDescription.xml").decode()
        guid = re.search(r'guid="([^"]+)"', xml)
        name = re.search(r'modelIdentifier="([^"]+)"', xml)
        assert guid is not None and name is not None
        resources = []
        for info in src.infolist():
            data = src.read(info.filename)
            if info.filename == f"binaries/{fmubuild._platform_folder()}/{name[1]}.so":
                data = runtime.read_bytes()
            elif info.filename.startswith("resources/") and not info.filename.endswith("/"):
                resources.append(info.filename[len("resources/"):])
            dst.writestr(info, data)
        dst.writestr(fmubuild.RUNTIME_MANIFEST, fmubuild.runtime_manifest(
            guid=guid[1], name=name[1], files=resources))
    return target


#: A multi-rate chain of the test FMUs (``str.format`` with their paths: ramp, gain,
#: integrator): the 10 ms integrator samples and holds the 0.1 s chain (the gains feed through).
CHAIN = """
connections = ["ramp.y -> g1.u", "g1.y -> g2.u", "g2.y -> integ.u"]
[instances.g2]
fmu = "{gain}"
step = 0.1
parameters = {{ k = 2.0 }}
[instances.integ]
fmu = "{integrator}"
step = 0.01
parameters = {{ x0 = 1.0 }}
[instances.g1]
fmu = "{gain}"
step = 0.1
parameters = {{ k = 3.0 }}
[instances.ramp]
fmu = "{ramp}"
step = 0.1
parameters = {{ slope = 1.0, offset = 5.0 }}
"""
