"""Scenario files: strict parsing, one-line errors naming the file and the item."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import pytest

from wmr_fmu.errors import WmrFmuError
from wmr_fmu.scenario import load_scenario, parse_override_value, with_overrides

GOOD = """
name = "demo"
start_time = 0.0
stop_time = 1.0
output_interval = 0.01
coupling = "gauss-seidel"
connections = ["src.y -> sink.u"]
record = ["sink.y"]

[instances.src]
fmu = "src.fmu"
step = 0.01
[instances.src.parameters]
slope = 2.0
mode = "fast"
count = 3
flag = true

[instances.sink]
fmu = "sink.fmu"
step = "1/300"
"""


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def error_of(tmp_path: Path, text: str) -> str:
    p = write(tmp_path, text)
    with pytest.raises(WmrFmuError) as info:
        load_scenario(p)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(p)), msg
    return msg


def test_good_scenario_parses_to_exact_times(tmp_path: Path) -> None:
    sc = load_scenario(write(tmp_path, GOOD))
    assert sc.name == "demo"
    assert sc.instances["src"].step == Fraction(1, 100)
    assert sc.instances["sink"].step == Fraction(1, 300)
    assert sc.instances["src"].parameters == {"slope": 2.0, "mode": "fast", "count": 3,
                                              "flag": True}
    assert [str(c) for c in sc.connections] == ["src.y -> sink.u"]
    assert [str(r) for r in sc.record or ()] == ["sink.y"]
    tb = sc.time_base
    assert tb.tick == Fraction(1, 300)
    assert tb.step_ticks == {"src": 3, "sink": 1}
    assert tb.steps_of("src") == 100 and tb.steps_of("sink") == 300
    assert tb.output_points == 101
    assert sc.resolve_fmu_path(sc.instances["src"]) == (tmp_path / "src.fmu").resolve()


def test_name_defaults_to_file_stem_and_record_to_none(tmp_path: Path) -> None:
    text = GOOD.replace('name = "demo"\n', "").replace('record = ["sink.y"]\n', "")
    sc = load_scenario(write(tmp_path, text, "my-case.toml"))
    assert sc.name == "my-case" and sc.record is None


@pytest.mark.parametrize(
    ("old", "new", "item", "what"),
    [
        ('coupling = "gauss-seidel"', 'couplng = "jacobi"', "couplng", "unknown key"),
        ("step = 0.01", "step = 0.01\nstpe = 0.02", "instances.src.stpe", "unknown key"),
        ("stop_time = 1.0", 'stop_time = "soon"', "stop_time", "not a number"),
        ("stop_time = 1.0", "stop_time = true", "stop_time", "got boolean"),
        ("step = 0.01", "step = [0.01]", "instances.src.step", "got array"),
        ("slope = 2.0", "slope = [1, 2]", "instances.src.parameters.slope", "got array"),
        ('fmu = "src.fmu"', "fmu = 3", "instances.src.fmu", "expected string"),
        ("step = 0.01", "step = 0.0", "instances.src.step", "must be > 0"),
        ("step = 0.01", "step = -0.01", "instances.src.step", "must be > 0"),
        ("stop_time = 1.0", "stop_time = 0.0", "stop_time", "greater than start_time"),
        ("stop_time = 1.0", "stop_time = -1.0", "stop_time", "greater than start_time"),
        ("output_interval = 0.01", "output_interval = 0", "output_interval", "must be > 0"),
        ('coupling = "gauss-seidel"', 'coupling = "gauss"', "coupling", "must be one of"),
        ("step = 0.01", "step = 0.0100000000001", "steps", "not commensurate"),
        ("stop_time = 1.0", "stop_time = 1.005", "steps", "not a whole number of 'src' steps"),
        ('"src.y -> sink.u"', '"src.y => sink.u"', "connections[0]", "expected 'instance.output"),
        ('"src.y -> sink.u"', '"src.y -> nowhere.u"', "connections[0]", "unknown instance"),
        ('"src.y -> sink.u"', '"src.y -> sink.u", "src.z -> sink.u"', "connections[1]",
         "already connected"),
        ('"src.y -> sink.u"', "42", "connections[0]", "expected a string"),
        ('record = ["sink.y"]', 'record = ["ghost.y"]', "record[0]", "unknown instance"),
        ('record = ["sink.y"]', 'record = ["noport"]', "record[0]", "expected 'instance.variable"),
        ('coupling = "gauss-seidel"', 'order = ["src"]', "order", "every instance"),
        ('coupling = "gauss-seidel"', 'order = ["src", "bogus"]', "order[1]", "unknown instance"),
        ('coupling = "gauss-seidel"', 'coupling = "jacobi"\norder = ["sink", "src"]', "order",
         "only meaningful"),
    ],
)
def test_bad_scenarios_are_rejected_naming_the_item(
    tmp_path: Path, old: str, new: str, item: str, what: str
) -> None:
    assert old in GOOD
    msg = error_of(tmp_path, GOOD.replace(old, new, 1))
    assert f": {item}" in msg, msg
    assert what in msg, msg


def test_missing_unreadable_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(WmrFmuError, match="scenario file not found"):
        load_scenario(tmp_path / "absent.toml")
    msg = error_of(tmp_path, GOOD + "\n[[[broken")
    assert "invalid TOML" in msg
    bad = tmp_path / "bin.toml"
    bad.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(WmrFmuError, match="not UTF-8"):
        load_scenario(bad)
    msg = error_of(tmp_path, 'stop_time = 1.0\noutput_interval = 0.1\n')
    assert ": instances: missing" in msg


def test_overrides(tmp_path: Path) -> None:
    sc = load_scenario(write(tmp_path, GOOD))
    sc2 = with_overrides(sc, ["src.slope=1e8", "src.mode=slow", "sink.flag=false",
                              'src.label="a b"'], stop_time="0.5")
    assert sc2.instances["src"].parameters["slope"] == 1e8
    assert sc2.instances["src"].parameters["mode"] == "slow"
    assert sc2.instances["src"].parameters["label"] == "a b"
    assert sc2.instances["sink"].parameters == {"flag": False}
    assert sc2.stop_time == Fraction(1, 2) and sc2.time_base.steps_of("src") == 50
    assert sc.instances["src"].parameters["slope"] == 2.0  # original untouched
    assert parse_override_value("3") == 3 and parse_override_value("true") is True
    for bad, match in [("src.slope", "expected instance.parameter=value"),
                       ("nobody.x=1", "unknown instance 'nobody'"),
                       ("slope=1", "expected instance.parameter=value")]:
        with pytest.raises(WmrFmuError, match=match):
            with_overrides(sc, [bad])
    with pytest.raises(WmrFmuError, match=r"--stop-time.*greater than start_time"):
        with_overrides(sc, stop_time=0)
    with pytest.raises(WmrFmuError, match=r"--stop-time.*not a whole number"):
        with_overrides(sc, stop_time=0.123)
    with pytest.raises(WmrFmuError, match=r"--set src\.slope: .*instances\.src\.parameters\.slope: "
                       "expected a number, boolean or string, got array"):
        with_overrides(sc, ["src.slope=[1, 2]"])


def test_shipped_scenarios_parse() -> None:
    shipped = sorted((Path(__file__).parents[1] / "scenarios").glob("*.toml"))
    required = {"pcc", "upcc", "tlc", "tcc", "upcc-baseline", "avskc-on-dynamics"}
    assert required <= {p.stem for p in shipped}
    for p in shipped:
        sc = load_scenario(p)
        assert sc.description, p
        names = set(sc.instances)
        assert {"plant", "camera", "controller"} <= names, p


def test_shipped_estimates_match_the_model_settings() -> None:
    """The φ̂ settings written into the scenario files are the model's Section 5 settings."""
    from wmr_fmu.model.camera import camera_from_preset
    from wmr_fmu.model.robot import RobotParameters
    from wmr_fmu.model.settings import estimates_with_factors

    robot = RobotParameters()
    for p in sorted((Path(__file__).parents[1] / "scenarios").glob("*.toml")):
        sc = load_scenario(p)
        preset = sc.instances["camera"].parameters["preset"]
        est = estimates_with_factors(camera_from_preset(str(preset)), robot.feature_offset,
                                     robot=robot)
        params = sc.instances["controller"].parameters
        for g, init, box in (("a", est.phi_a_initial, est.box_a),
                             ("b", est.phi_b_initial, est.box_b)):
            for i, (x0, lo, hi) in enumerate(zip(init, box.lower, box.upper, strict=True), 1):
                assert params[f"phi_{g}_initial_{i}"] == pytest.approx(x0, abs=1e-12), p
                assert params[f"phi_{g}_lower_{i}"] == pytest.approx(lo, abs=1e-12), p
                assert params[f"phi_{g}_upper_{i}"] == pytest.approx(hi, abs=1e-12), p
        if "phi_d_initial_1" in params:
            for i, x0 in enumerate(est.phi_d_initial, 1):
                assert params[f"phi_d_initial_{i}"] == pytest.approx(x0, abs=1e-12), p
