"""SSP 1.0 export (schema-valid, what each tool reads), import (ours and a foreign-style file),
``wmr-fmu run FILE.ssp``, OSP export, and bad archives."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from collections.abc import Callable
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from interop_support import load, read_csv, resolver, run_master
from lxml import etree

from wmr_fmu import ssp
from wmr_fmu.cli import main
from wmr_fmu.errors import WmrFmuError
from wmr_fmu.master.timebase import fraction_gcd
from wmr_fmu.model.choices import CHOICES

NS = {"ssd": ssp.SSD_NS, "ssc": ssp.SSC_NS, "ssv": ssp.SSV_NS, "osp": ssp.OSP_ANNOTATION_NS,
      "oms": ssp.OMS_NS, "wmr": ssp.WMR_NS}


@pytest.fixture(scope="module")
def upcc_ssp(built_fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ssp") / "upcc.ssp"
    return ssp.export_ssp(load("upcc", "0.5"), out, resolve_fmu=resolver(built_fmus))


def as_written(parameters: dict) -> dict:
    """Scenario parameters as the export writes them: a choice of our FMUs (the table
    ``wmr_fmu.model.choices.CHOICES``) as its Integer companion ``<name>_code`` and code."""
    out = {}
    for name, value in parameters.items():
        choice = CHOICES.get(name)
        if choice is None:
            out[name] = value
        else:
            out[choice.code_name] = choice.codes()[choice.text(value)]
    return out


def _ssd(archive: Path) -> etree._Element:
    with zipfile.ZipFile(archive) as zf:
        return etree.fromstring(zf.read("SystemStructure.ssd"))


def test_exported_ssp_is_valid_against_the_ssp_schema(upcc_ssp: Path) -> None:
    with zipfile.ZipFile(upcc_ssp) as zf:
        names = zf.namelist()
        ssd = etree.fromstring(zf.read("SystemStructure.ssd"))
        schema = ssp.ssp_schema("SystemStructureDescription.xsd")
        assert schema.validate(ssd), schema.error_log
        ssv_schema = ssp.ssp_schema("SystemStructureParameterValues.xsd")
        ssv_files = [n for n in names if n.endswith(".ssv")]
        assert ssv_files
        for name in ssv_files:
            document = etree.fromstring(zf.read(name))
            assert ssv_schema.validate(document), (name, ssv_schema.error_log)
    assert "SystemStructure.ssd" in names
    assert sorted(n for n in names if n.endswith(".fmu")) == sorted(
        f"resources/{m}.fmu" for m in ("WmrPlant", "CameraSensor", "ImageTrajectory",
                                       "AvskcController"))


def test_a_schema_violation_is_detected(upcc_ssp: Path) -> None:
    """The validation used above can fail: a connector without its required kind is rejected."""
    ssd = _ssd(upcc_ssp)
    ssd.find(".//ssd:Connector", NS).attrib.pop("kind")
    assert not ssp.ssp_schema().validate(ssd)


def test_exported_ssd_content_matches_the_scenario_and_the_fmus(
    upcc_ssp: Path, built_fmus: dict[str, Path], tmp_path: Path
) -> None:
    scenario = load("upcc", "0.5")
    ssd = _ssd(upcc_ssp)
    with zipfile.ZipFile(upcc_ssp) as zf:
        zf.extractall(tmp_path)
    components = {c.get("name"): c for c in ssd.iterfind(".//ssd:Component", NS)}
    assert list(components) == list(scenario.instances)
    for name, spec in scenario.instances.items():
        comp = components[name]
        md = read_model_description(str(tmp_path / comp.get("source")))
        variables = {v.name: v for v in md.modelVariables}
        for connector in comp.iterfind("ssd:Connectors/ssd:Connector", NS):
            var = variables[connector.get("name")]
            assert connector.get("kind") == var.causality, (name, var.name)
            typed = connector[0]
            assert etree.QName(typed).localname == var.type
            if var.type == "Real" and var.unit:
                assert typed.get("unit") == var.unit
        hint = comp.find("ssd:Annotations/ssc:Annotation/osp:StepSizeHint", NS)
        assert Fraction(hint.get("value")) == spec.step
        binding = comp.find("ssd:ParameterBindings/ssd:ParameterBinding", NS)
        ssv = etree.parse(str(tmp_path / binding.get("source"))).getroot()
        values = {}
        for p in ssv.iterfind("ssv:Parameters/ssv:Parameter", NS):
            typed = p[0]
            kind = etree.QName(typed).localname
            text = typed.get("value")
            values[p.get("name")] = {"Real": float, "Integer": int, "String": str}[kind](text)
        assert values == as_written(spec.parameters)
        assert not {"String", "Boolean"} & {variables[n].type for n in values}, values
    connections = {
        f"{c.get('startElement')}.{c.get('startConnector')} -> "
        f"{c.get('endElement')}.{c.get('endConnector')}"
        for c in ssd.iterfind(".//ssd:Connection", NS)
    }
    assert connections == {str(c) for c in scenario.connections}
    experiment = ssd.find("ssd:DefaultExperiment", NS)
    assert float(experiment.get("startTime")) == 0.0
    assert float(experiment.get("stopTime")) == 0.5
    base = experiment.find(".//osp:FixedStepAlgorithm", NS)
    assert Fraction(base.get("baseStepSize")) == fraction_gcd(
        [s.step for s in scenario.instances.values()]) == Fraction(1, 200)
    oms = ssd.find("ssd:System/ssd:Annotations/ssc:Annotation/oms:Annotations/"
                   "oms:SimulationInformation/oms:FixedStepMaster", NS)
    assert Fraction(oms.get("stepSize")) == Fraction(1, 200)


def test_ssp_round_trip_reproduces_the_scenario(upcc_ssp: Path, tmp_path: Path) -> None:
    original = load("upcc", "0.5")
    back = ssp.load_ssp(upcc_ssp, extract_dir=tmp_path / "fmus")
    assert back.path == upcc_ssp
    assert (back.start_time, back.stop_time, back.output_interval, back.coupling) == (
        original.start_time, original.stop_time, original.output_interval, original.coupling)
    assert back.reference == original.reference
    assert list(back.instances) == list(original.instances)
    for name, spec in original.instances.items():
        assert back.instances[name].step == spec.step
        assert back.instances[name].parameters == spec.parameters
        assert Path(back.instances[name].fmu).is_file()
    assert [str(c) for c in back.connections] == [str(c) for c in original.connections]
    assert back.time_base == original.time_base


def test_run_ssp_gives_the_same_result_as_the_toml(
    upcc_ssp: Path, built_fmus: dict[str, Path], tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    from_toml = run_master(load("upcc", "0.5"), tmp_path / "toml", built_fmus)
    assert main(["run", str(upcc_ssp), "--out", str(tmp_path / "ssp"), "--no-plots",
                 "--no-progress"]) == 0
    assert "run upcc: ok" in capsys.readouterr().out
    from_ssp = read_csv(tmp_path / "ssp" / "result.csv")
    assert list(from_ssp) == list(from_toml)
    for column, values in from_toml.items():
        np.testing.assert_array_equal(from_ssp[column], values, err_msg=column)


FOREIGN_SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
    xmlns:oms="https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
    name="foreign" version="1.0">
  <ssd:System name="root">
    <ssd:ParameterBindings>
      <ssd:ParameterBinding>
        <ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="parameters">
            <ssv:Parameters>
              <ssv:Parameter name="camera.preset"><ssv:String value="upcc"/></ssv:Parameter>
              <ssv:Parameter name="plant.mode"><ssv:String value="dynamic"/></ssv:Parameter>
              <ssv:Parameter name="plant.x0"><ssv:Real value="0.2"/></ssv:Parameter>
              <ssv:Parameter name="plant.v0"><ssv:Real value="0.3"/></ssv:Parameter>
            </ssv:Parameters>
          </ssv:ParameterSet>
        </ssd:ParameterValues>
      </ssd:ParameterBinding>
    </ssd:ParameterBindings>
    <ssd:Elements>
      <ssd:Component name="plant" type="application/x-fmu-sharedlibrary"
                     source="resources/0001_plant.fmu">
        <ssd:Connectors>
          <ssd:Connector name="x_p" kind="output"><ssc:Real/>
            <ssd:ConnectorGeometry x="1.0" y="0.3"/></ssd:Connector>
          <ssd:Connector name="y_p" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="x0" kind="parameter"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ElementGeometry x1="0" y1="0" x2="10" y2="10"/>
      </ssd:Component>
      <ssd:Component name="camera" source="resources/0002_camera.fmu">
        <ssd:Connectors>
          <ssd:Connector name="x_p" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="y_p" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="u" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="v" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="plant" startConnector="x_p" endElement="camera"
                      endConnector="x_p"/>
      <ssd:Connection startElement="camera" startConnector="y_p" endElement="plant"
                      endConnector="y_p"/>
    </ssd:Connections>
    <ssd:Annotations>
      <ssc:Annotation type="org.openmodelica">
        <oms:Annotations>
          <oms:SimulationInformation>
            <oms:FixedStepMaster description="oms-ma" stepSize="0.010000"
                                 absoluteTolerance="0.000100" relativeTolerance="0.000100"/>
          </oms:SimulationInformation>
        </oms:Annotations>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0.000000" stopTime="0.500000">
    <ssd:Annotations>
      <ssc:Annotation type="org.openmodelica">
        <oms:Annotations>
          <oms:SimulationInformation resultFile="foreign_res.mat" loggingInterval="0.020000"
                                     bufferSize="10" signalFilter="resultFile"/>
        </oms:Annotations>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""

FOREIGN_TOML = """
stop_time = 0.5
output_interval = 0.02
coupling = "jacobi"
connections = ["plant.x_p -> camera.x_p", "plant.y_p -> camera.y_p"]
[instances.plant]
fmu = "{plant}"
step = 0.01
parameters = {{ mode = "dynamic", x0 = 0.2, v0 = 0.3 }}
[instances.camera]
fmu = "{camera}"
step = 0.01
parameters = {{ preset = "upcc" }}
"""


def _write_zip(path: Path, members: dict[str, bytes | Path]) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            if isinstance(data, Path):
                zf.write(data, name)
            else:
                zf.writestr(name, data)
    return path


def test_a_foreign_style_ssp_runs_like_the_equivalent_toml(
    built_fmus: dict[str, Path], tmp_path: Path
) -> None:
    """Another tool's conventions: system-level inline parameters named component.parameter,
    one OMSimulator step for all, its logging interval, geometry, a connection written
    input -> output (camera.y_p -> plant.y_p), FMU names of its own."""
    archive = _write_zip(tmp_path / "foreign.ssp", {
        "SystemStructure.ssd": FOREIGN_SSD.encode(),
        "resources/0001_plant.fmu": built_fmus["WmrPlant"],
        "resources/0002_camera.fmu": built_fmus["CameraSensor"],
    })
    scenario = ssp.load_ssp(archive, extract_dir=tmp_path / "fmus")
    assert scenario.output_interval == Fraction(1, 50)
    assert {n: s.step for n, s in scenario.instances.items()} == {
        "plant": Fraction(1, 100), "camera": Fraction(1, 100)}
    assert scenario.instances["plant"].parameters == {"mode": "dynamic", "x0": 0.2, "v0": 0.3}
    assert sorted(str(c) for c in scenario.connections) == [
        "plant.x_p -> camera.x_p", "plant.y_p -> camera.y_p"]
    from_ssp = run_master(scenario, tmp_path / "ssp", built_fmus)
    toml = tmp_path / "foreign.toml"
    toml.write_text(FOREIGN_TOML.format(plant=built_fmus["WmrPlant"],
                                        camera=built_fmus["CameraSensor"]))
    from wmr_fmu.scenario import load_scenario

    from_toml = run_master(load_scenario(toml), tmp_path / "toml", built_fmus)
    assert from_ssp["camera.u"][-1] != from_ssp["camera.u"][0]  # the robot moved: v0 applied
    for column in ("camera.u", "camera.v", "plant.x_b"):
        np.testing.assert_array_equal(from_ssp[column], from_toml[column], err_msg=column)


# ------------------------------------------------------------------------------- bad input
def _mutated(upcc_ssp: Path, target: Path, mutate: Callable[[etree._Element], None],
             drop: tuple[str, ...] = ()) -> Path:
    with zipfile.ZipFile(upcc_ssp) as src, zipfile.ZipFile(target, "w") as dst:
        for info in src.infolist():
            if info.filename in drop:
                continue
            data = src.read(info.filename)
            if info.filename == "SystemStructure.ssd":
                root = etree.fromstring(data)
                mutate(root)
                data = etree.tostring(root)
            dst.writestr(info, data)
    return target


def _connection(root: etree._Element, index: int = 0) -> etree._Element:
    return root.findall(".//ssd:Connection", NS)[index]


BAD_SSD_CASES = {
    "missing-fmu": (lambda r: None, ("resources/CameraSensor.fmu",),
                    "component 'camera': missing FMU 'resources/CameraSensor.fmu'"),
    "unknown-connector": (lambda r: _connection(r).set("endConnector", "x_q"), (),
                          "connection to unknown connector 'camera.x_q'"),
    "unknown-element": (lambda r: _connection(r).set("startElement", "robot"), (),
                        "connection to unknown element 'robot'"),
    "transformation": (
        lambda r: etree.SubElement(_connection(r), f"{{{ssp.SSC_NS}}}LinearTransformation",
                                   factor="2.0"), (),
        "unsupported element 'ssc:LinearTransformation': connection transformations"),
    "signal-dictionary": (
        lambda r: r.find("ssd:System", NS).append(
            etree.Element(f"{{{ssp.SSD_NS}}}SignalDictionaries")), (),
        "unsupported element 'ssd:SignalDictionaries'"),
    "nested-system": (
        lambda r: r.find("ssd:System/ssd:Elements", NS).append(
            etree.Element(f"{{{ssp.SSD_NS}}}System", name="sub")), (),
        "nested systems are not supported"),
    "system-connector": (lambda r: _connection(r).attrib.pop("startElement"), (),
                         "connectors of the system itself are not supported"),
    "kind-mismatch": (
        lambda r: r.find(".//ssd:Component[@name='camera']/ssd:Connectors/"
                         "ssd:Connector[@name='depth']", NS).set("kind", "input"), (),
        "connector 'camera.depth' has kind 'input' but the FMU variable's causality is 'output'"),
    "model-exchange": (
        lambda r: r.find(".//ssd:Component[@name='plant']", NS).set(
            "implementation", "ModelExchange"), (),
        "unsupported implementation 'ModelExchange'"),
}


@pytest.mark.parametrize("case", sorted(BAD_SSD_CASES))
def test_bad_ssp_gives_a_one_line_error_naming_it(
    case: str, upcc_ssp: Path, tmp_path: Path
) -> None:
    mutate, drop, expected = BAD_SSD_CASES[case]
    archive = _mutated(upcc_ssp, tmp_path / f"{case}.ssp", mutate, drop)
    with pytest.raises(WmrFmuError) as info:
        ssp.load_ssp(archive, extract_dir=tmp_path / "fmus")
    message = str(info.value)
    assert "\n" not in message
    assert expected in message, message
    assert str(archive) in message


def _connector(root: etree._Element, component: str, name: str) -> etree._Element:
    """The type element (``ssc:Real`` …) of one connector of one component."""
    return root.find(f".//ssd:Component[@name='{component}']/ssd:Connectors/"
                     f"ssd:Connector[@name='{name}']/ssc:Real", NS)


def _retyped(component: str, name: str, tag: str) -> Callable[[etree._Element], None]:
    def mutate(root: etree._Element) -> None:
        element = _connector(root, component, name)
        element.tag = f"{{{ssp.SSC_NS}}}{tag}"
        element.attrib.pop("unit", None)  # only ssc:Real has a unit (schema-valid SSD)
    return mutate


#: connectors whose declared unit or type disagrees with the FMU variable: before, the SSD's
#: declaration was ignored and ``wmr-fmu run`` ran (exit 0) as if the connector said what the FMU
#: says; now the master's type and unit rule is applied to each connector.
CONNECTOR_DISAGREES_CASES = {
    "px-declared-as-m": (
        lambda r: _connector(r, "camera", "u").set("unit", "m"),
        "connector 'camera.u' is declared in [m] but the FMU variable is in [px]: unit "
        "conversion is not supported"),
    "rad-declared-as-deg": (
        lambda r: _connector(r, "controller", "theta").set("unit", "deg"),
        "connector 'controller.theta' is declared in [deg] but the FMU variable is in [rad]"),
    "real-declared-as-integer": (
        _retyped("plant", "x_p", "Integer"),
        "connector 'plant.x_p' is declared Integer but the FMU variable is Real"),
}


@pytest.mark.parametrize("case", sorted(CONNECTOR_DISAGREES_CASES))
def test_cli_run_refuses_a_connector_that_disagrees_with_its_fmu(
    case: str, upcc_ssp: Path, tmp_path: Path
) -> None:
    mutate, expected = CONNECTOR_DISAGREES_CASES[case]
    archive = _mutated(upcc_ssp, tmp_path / f"{case}.ssp", mutate)
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "wmr_fmu.cli", "run", str(archive), "--out", str(out),
         "--no-plots", "--no-progress", "--stop-time", "0.05"],
        capture_output=True, text=True, timeout=300, check=False)
    err = proc.stderr.strip()
    assert proc.returncode == 2, (proc.returncode, err)
    assert len(err.splitlines()) == 1, err
    assert expected in err, err
    assert str(archive) in err and "SystemStructure.ssd: line " in err, err
    assert not (out / "result.csv").exists()


def test_cli_run_never_builds_a_script_component_of_an_ssp(upcc_ssp: Path, tmp_path: Path) -> None:
    """A component whose source is a ``.py`` member is read as an FMU (and refused), never built
    as a scenario-local script: building imports the script, i.e. runs code from the archive."""
    marker = tmp_path / "script-ran"
    archive = tmp_path / "script.ssp"
    with zipfile.ZipFile(upcc_ssp) as src, zipfile.ZipFile(archive, "w") as dst:
        for info in src.infolist():
            data = src.read(info.filename)
            if info.filename == "SystemStructure.ssd":
                data = data.replace(b'source="resources/CameraSensor.fmu"',
                                    b'source="resources/camera.py"')
            dst.writestr(info, data)
        dst.writestr("resources/camera.py", f"open({str(marker)!r}, 'w').write('ran')\n"
                     "from pythonfmu import Fmi2Slave\n\nclass Camera(Fmi2Slave):\n    pass\n")
    proc = subprocess.run(
        [sys.executable, "-m", "wmr_fmu.cli", "run", str(archive), "--out", str(tmp_path / "o"),
         "--no-plots", "--no-progress", "--stop-time", "0.05"],
        capture_output=True, text=True, timeout=300, check=False)
    err = proc.stderr.strip()
    assert proc.returncode == 2, (proc.returncode, err)
    assert len(err.splitlines()) == 1, err
    assert "component 'camera' (resources/camera.py)" in err and "not a zip archive" in err, err
    assert not marker.exists()


def test_cli_run_of_a_bad_ssp_exits_2_with_one_line(
    upcc_ssp: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    archive = _mutated(upcc_ssp, tmp_path / "bad.ssp",
                       lambda r: _connection(r).set("endConnector", "nope"))
    assert main(["run", str(archive), "--out", str(tmp_path / "out"), "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "unknown connector 'camera.nope'" in err
    assert not (tmp_path / "out" / "result.csv").exists()


@pytest.mark.parametrize("member", ["../escape.txt", "/tmp/absolute.txt", "resources/../../up.txt",
                                    "C:/windows.txt"])
def test_unsafe_member_names_are_rejected_before_extraction(
    member: str, upcc_ssp: Path, tmp_path: Path
) -> None:
    archive = tmp_path / "evil.ssp"
    with zipfile.ZipFile(upcc_ssp) as src, zipfile.ZipFile(archive, "w") as dst:
        for info in src.infolist():
            dst.writestr(info, src.read(info.filename))
        dst.writestr(zipfile.ZipInfo(member), b"should never be written")
    extract_dir = tmp_path / "work" / "fmus"
    with pytest.raises(WmrFmuError, match="unsafe archive member") as info:
        ssp.load_ssp(archive, extract_dir=extract_dir)
    assert member in str(info.value)
    assert not extract_dir.exists()  # nothing at all was extracted
    assert not (tmp_path / "work" / "escape.txt").exists()
    assert not (tmp_path / "escape.txt").exists()


def test_not_an_ssp(tmp_path: Path) -> None:
    plain = tmp_path / "plain.ssp"
    plain.write_text("not a zip")
    with pytest.raises(WmrFmuError, match="not a readable SSP archive"):
        ssp.load_ssp(plain)
    empty = _write_zip(tmp_path / "empty.ssp", {"README": b"x"})
    with pytest.raises(WmrFmuError, match=r"no SystemStructure\.ssd"):
        ssp.load_ssp(empty)


# ------------------------------------------------------------------------------- OSP and CLI
def test_cli_exports(built_fmus: dict[str, Path], tmp_path: Path,
                     capsys: pytest.CaptureFixture[str]) -> None:
    """``wmr-fmu export-ssp`` / ``export-osp`` write what the API writes (FMUs from the build)."""
    scenario = load("pcc")
    archive = tmp_path / "pcc.ssp"
    assert main(["export-ssp", "pcc", "--stop-time", "2", "-o", str(archive)]) == 0
    assert ssp.ssp_schema().validate(_ssd(archive))
    assert ssp.load_ssp(archive, extract_dir=tmp_path / "x").stop_time == 2
    folder = tmp_path / "pcc_osp"
    assert main(["export-osp", "pcc", "-o", str(folder)]) == 0
    assert "export-osp pcc" in capsys.readouterr().out
    xml = etree.parse(str(folder / "OspSystemStructure.xml")).getroot()
    osp = {"o": ssp.OSP_SYSTEM_NS}
    simulators = {s.get("name"): s for s in xml.iterfind("o:Simulators/o:Simulator", osp)}
    assert list(simulators) == list(scenario.instances)
    for name, spec in scenario.instances.items():
        assert Fraction(simulators[name].get("stepSize")) == spec.step
        assert (folder / simulators[name].get("source")).is_file()
        initial = {iv.get("variable"): iv[0].get("value")
                   for iv in simulators[name].iterfind("o:InitialValues/o:InitialValue", osp)}
        assert set(initial) == set(as_written(spec.parameters))
    assert len(xml.findall("o:Connections/o:VariableConnection", osp)) == len(
        scenario.connections)
    assert Fraction(xml.findtext("o:BaseStepSize", namespaces=osp)) == fraction_gcd(
        [s.step for s in scenario.instances.values()])


def test_export_rejects_a_parameter_the_fmu_does_not_have(
    built_fmus: dict[str, Path], tmp_path: Path
) -> None:
    from wmr_fmu.scenario import with_overrides

    scenario = with_overrides(load("upcc", "0.5"), ["camera.focal_lenght=0.01"])
    with pytest.raises(WmrFmuError, match="has no variable 'focal_lenght'"):
        ssp.export_ssp(scenario, tmp_path / "x.ssp", resolve_fmu=resolver(built_fmus))
    assert not (tmp_path / "x.ssp").exists()
