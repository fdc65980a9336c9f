"""OSP export (:func:`export_osp`): ``OspSystemStructure.xml``, libcosim's own format.

A folder with ``OspSystemStructure.xml`` (a ``stepSize`` per simulator, the parameters as
``InitialValues``) next to copies of the FMUs; the same checked system as the SSP export
(:func:`wmr_fmu.ssp.export.checked_export`). :func:`read_osp_experiment` reads its times back.
libcosim reads FMI 2.0 only: a system with an FMI 3.0 FMU is refused before anything is written.
"""

from __future__ import annotations

import shutil
from fractions import Fraction
from pathlib import Path

from lxml import etree

from ..atomic import replacing, write_atomic
from ..errors import WmrFmuError
from ..master.checks import FmuResolver
from ..scenario import Scenario
from .export import ExportedSystem, base_step, checked_export, warn_nanoseconds
from .model import OSP_FILE, OSP_SYSTEM_NS, format_seconds_decimal, parse_xml, q, to_bytes


def osp_system_structure_xml(system: ExportedSystem) -> bytes:
    """``OspSystemStructure.xml`` (libcosim's format) for FMUs placed next to it."""
    scenario = system.scenario
    warn_nanoseconds(scenario)
    root = etree.Element(q(OSP_SYSTEM_NS, "OspSystemStructure"), nsmap={None: OSP_SYSTEM_NS},
                         version="0.1")

    def child(parent: etree._Element, tag: str, **attrs: str) -> etree._Element:
        return etree.SubElement(parent, q(OSP_SYSTEM_NS, tag), **attrs)

    child(root, "StartTime").text = format_seconds_decimal(scenario.start_time)
    child(root, "EndTime").text = format_seconds_decimal(scenario.stop_time)
    child(root, "BaseStepSize").text = format_seconds_decimal(base_step(scenario))
    child(root, "Algorithm").text = "fixedStep"
    simulators = child(root, "Simulators")
    for name, spec in scenario.instances.items():
        sim = child(simulators, "Simulator", name=name, source=system.members[name],
                    stepSize=format_seconds_decimal(spec.step))
        if system.bound[name]:
            initial = child(sim, "InitialValues")
            for var, text in system.bound[name]:
                iv = child(initial, "InitialValue", variable=var.name)
                child(iv, var.type, value=text)
    if system.checked.edges:
        conns = child(root, "Connections")
        for e in system.checked.edges:
            vc = child(conns, "VariableConnection")
            child(vc, "Variable", simulator=e.source_instance, name=e.source_var)
            child(vc, "Variable", simulator=e.target_instance, name=e.target_var)
    return to_bytes(root)


def export_osp(
    scenario: Scenario, out_dir: Path | str, *, resolve_fmu: FmuResolver | None = None
) -> Path:
    """Write ``out_dir/OspSystemStructure.xml`` and copies of the FMUs; the XML's path."""
    out_dir = Path(out_dir)
    system = checked_export(scenario, resolve_fmu)
    try:
        for name in scenario.instances:
            fmu = system.fmu(name)
            if fmu.fmi_version != 2:
                raise WmrFmuError(
                    f"{scenario.where(f'instances.{name}.fmu')}: {fmu.path} is FMI "
                    f"{fmu.fmi_version}.0; libcosim (OSP) reads FMI 2.0 FMUs only: export FMI 2.0 "
                    "variants (fmi = 2), or an SSP archive (wmr-fmu export-ssp --fmi 3)"
                )
        xml = osp_system_structure_xml(system)
        out_dir.mkdir(parents=True, exist_ok=True)
        for member, path in system.distinct_fmus().items():
            target = out_dir / member
            if target.resolve() != path:
                with replacing(target) as tmp:
                    shutil.copyfile(path, tmp)
    finally:
        system.cleanup()
    target = out_dir / OSP_FILE
    write_atomic(target, xml)
    return target


def read_osp_experiment(path: Path) -> tuple[Fraction, Fraction | None, None]:
    """(start, stop, no output interval) of an ``OspSystemStructure.xml``."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise WmrFmuError(f"{path}: cannot read it: {exc.strerror or exc}") from None
    root = parse_xml(data, str(path))

    def time_of(tag: str) -> Fraction | None:
        text = root.findtext(q(OSP_SYSTEM_NS, tag))
        if not text:
            return None
        try:
            return Fraction(text.strip())
        except (ValueError, ZeroDivisionError):
            raise WmrFmuError(f"{path}: {tag} {text.strip()!r} is not a number of seconds") from None

    return time_of("StartTime") or Fraction(0), time_of("EndTime"), None
