"""SSP 1.0 and OSP export of a scenario, and SSP import into a :class:`~wmr_fmu.scenario.Scenario`.

* :mod:`.model` — the SSD/SSV XML model: namespaces, the typed, annotation, connector,
  connection and parameter-set elements both directions use, times as text, and the one
  experiment reader (:func:`~.model.experiment_of`);
* :mod:`.export` — :func:`export_ssp`: a scenario checked by the master's checks
  (:func:`wmr_fmu.master.checks.check_scenario`) as a ``.ssp`` archive valid against the SSP 1.0
  schema, with the step sizes where libcosim/OSP, OMSimulator and wmr-fmu read them;
* :mod:`.osp` — :func:`export_osp`: the same checked system as ``OspSystemStructure.xml``;
* :mod:`.load` — :func:`load_ssp`: an archive (ours or another tool's), opened through the one
  checked archive reader (:mod:`wmr_fmu.archive_safety`), as a :class:`Scenario` that then goes
  through the master's checks like any other; :func:`read_experiment` for ``libcosim_run``.
"""

from .export import ExportedSystem, base_step, checked_export, export_ssp, system_structure_xml
from .load import is_ssp_path, load_ssp, read_experiment
from .model import (
    FMU_COMPONENT_TYPE,
    OMS_ANNOTATION_TYPE,
    OMS_NS,
    OSP_ANNOTATION_NS,
    OSP_ANNOTATION_TYPE,
    OSP_FILE,
    OSP_SYSTEM_NS,
    SSB_NS,
    SSC_NS,
    SSD_FILE,
    SSD_NS,
    SSD_NSMAP,
    SSM_NS,
    SSV_NS,
    SSV_NSMAP,
    WMR_ANNOTATION_TYPE,
    WMR_NS,
    Experiment,
    experiment_of,
    format_real,
    format_seconds_decimal,
    format_seconds_exact,
    parameter_set_xml,
    ssp_schema,
)
from .osp import export_osp, osp_system_structure_xml

__all__ = [
    "FMU_COMPONENT_TYPE", "OMS_ANNOTATION_TYPE", "OMS_NS", "OSP_ANNOTATION_NS",
    "OSP_ANNOTATION_TYPE", "OSP_FILE", "OSP_SYSTEM_NS", "SSB_NS", "SSC_NS", "SSD_FILE", "SSD_NS",
    "SSD_NSMAP", "SSM_NS", "SSV_NS", "SSV_NSMAP", "WMR_ANNOTATION_TYPE", "WMR_NS", "Experiment",
    "ExportedSystem", "base_step", "checked_export", "experiment_of", "export_osp", "export_ssp",
    "format_real", "format_seconds_decimal", "format_seconds_exact", "is_ssp_path", "load_ssp",
    "osp_system_structure_xml", "parameter_set_xml", "read_experiment", "ssp_schema",
    "system_structure_xml",
]
