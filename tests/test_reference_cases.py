"""``wmr-fmu reference`` takes its experiment from the scenario files (issue 13, item 4)."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wmr_fmu.errors import WmrFmuError
from wmr_fmu.model.camera import camera_from_preset
from wmr_fmu.reference import REFERENCE_SCENARIOS, get_scenario, simulate
from wmr_fmu.reference_cases import REFERENCE_CASES, reference_from_scenario
from wmr_fmu.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


@pytest.mark.parametrize("name", sorted(REFERENCE_CASES))
def test_shipped_case_is_its_scenario_file(name: str) -> None:
    ref = REFERENCE_SCENARIOS[name]
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    assert sc.reference == name == ref.name
    ctrl = sc.instances["controller"].parameters
    cam = sc.instances["camera"].parameters["preset"]
    assert ref.camera.projection_rows == camera_from_preset(cam).projection_rows
    est = ref.resolved_estimates()
    assert list(est.phi_a_initial) == [ctrl[f"phi_a_initial_{i}"] for i in range(1, 9)]
    assert list(est.box_b.upper) == [ctrl[f"phi_b_upper_{i}"] for i in range(1, 6)]
    gains = ref.avskc_gains if ref.controller == "avskc" else ref.avsdc_gains
    assert gains.adaptation_gain_b == ctrl["adaptation_gain_b"]
    if ref.controller == "avsdc":
        assert list(est.phi_d_initial) == [ctrl[f"phi_d_initial_{i}"] for i in range(1, 6)]
    plant = sc.instances["plant"].parameters
    assert ref.disturbance_amplitude == plant.get("disturbance_amplitude", 0.0)
    assert ref.y0 == plant["y0"] and ref.robot.feature_offset == plant["feature_offset"]
    expected_stop = 0.1 if name == "upcc-printed" else float(sc.stop_time)
    assert ref.stop_time == expected_stop


def _edited(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = (SCENARIOS / f"{name}.toml").read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / f"{name}-edited.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "wmr_fmu.cli", "reference", *args],
                          capture_output=True, text=True, timeout=600, cwd=ROOT)


def _column(path: Path, name: str) -> np.ndarray:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    i = rows[0].index(name)
    return np.array([float(r[i]) for r in rows[1:]])


def test_cli_reads_a_scenario_file(tmp_path: Path) -> None:
    """An edited scenario file changes the reference (here α of the controller and d of the
    estimates rule): the experiment is the file, not a second definition."""
    path = _edited(tmp_path, "upcc", "alpha = 10.0", "alpha = 4.0")
    proc = _cli(str(path), "--out", str(tmp_path / "edited"), "--stop-time", "0.5")
    assert proc.returncode == 0, proc.stderr
    proc = _cli("upcc", "--out", str(tmp_path / "upcc"), "--stop-time", "0.5")
    assert proc.returncode == 0, proc.stderr
    edited = _column(tmp_path / "edited" / "result.csv", "controller.image_error_norm")
    shipped = _column(tmp_path / "upcc" / "result.csv", "controller.image_error_norm")
    assert edited[0] == shipped[0] and edited[-1] > 2 * shipped[-1]  # slower with α = 4
    same = simulate(get_scenario(str(path)), stop_time=0.5)
    assert np.array_equal(same.image_error_norm(), edited)


def test_reference_follows_the_rule_and_the_plant(tmp_path: Path) -> None:
    path = _edited(tmp_path, "tcc", "disturbance_amplitude = 3.0", "disturbance_amplitude = 1.5")
    text = path.read_text(encoding="utf-8").replace("factor = 0.8", "factor = 0.9")
    path.write_text(text, encoding="utf-8")
    ref = reference_from_scenario(load_scenario(path))
    assert ref.disturbance_amplitude == 1.5 and ref.controller == "avsdc"
    shipped = REFERENCE_SCENARIOS["tcc"].resolved_estimates()
    assert ref.resolved_estimates().phi_a_initial[0] == shipped.phi_a_initial[0] / 0.8 * 0.9


@pytest.mark.parametrize(("name", "old", "new", "item"), [
    ("avskc-on-dynamics", None, None, "instances.plant.parameters.actuator_time_constant"),
    ("upcc-baseline", None, None, "instances.controller.fmu"),
    ("upcc", 'preset = "upcc"', 'preset = "upcc"\nnoise_std = 0.5',
     "instances.camera.parameters.noise_std"),
    ("tlc", 'mode = "dynamic"', 'mode = "kinematic"', "instances.plant.parameters.mode"),
])
def test_cli_refuses_what_the_reference_cannot_represent(
    tmp_path: Path, name: str, old: str | None, new: str | None, item: str
) -> None:
    path = SCENARIOS / f"{name}.toml" if old is None else _edited(tmp_path, name, old, new or "")
    out = tmp_path / "out"
    proc = _cli(str(path), "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert f"{path}: {item}: " in proc.stderr, proc.stderr
    assert not out.exists()


def test_unknown_name_is_one_line() -> None:
    with pytest.raises(WmrFmuError, match="unknown reference scenario 'nope'"):
        get_scenario("nope")


@pytest.mark.parametrize("name", ["tcc", "tlc", "upcc"])
def test_integer_companions_give_the_same_reference(tmp_path: Path, name: str) -> None:
    """A scenario that selects its choices by their Integer companions (``mode_code``,
    ``preset_code``, ``shape_code``, ``phi_d_bounded_code``, as a host without Strings sets
    them) has the same reference and the same sampled loop as with the Strings."""
    from wmr_fmu.model.choices import CHOICES
    from wmr_fmu.sampled import simulate_sampled

    text = (SCENARIOS / f"{name}.toml").read_text(encoding="utf-8")
    lines = []
    for line in text.splitlines():
        key, _, rest = line.partition("=")
        choice = CHOICES.get(key.strip())
        if choice is not None and rest.strip():
            value = rest.split("#")[0].strip()
            value = value.strip('"') if choice.kind == "String" else value == "true"
            line = f"{choice.code_name} = {choice.code_of(value)}"
        lines.append(line)
    coded = tmp_path / f"{name}.toml"
    coded.write_text("\n".join(lines) + "\n", encoding="utf-8")
    assert "mode_code = 2" in coded.read_text() or name == "upcc"
    strings, codes = load_scenario(SCENARIOS / f"{name}.toml"), load_scenario(coded)
    assert reference_from_scenario(codes) == reference_from_scenario(strings)
    short = {"stop_time": 0.05}
    from wmr_fmu.scenario import with_overrides

    a = simulate_sampled(with_overrides(strings, **short))
    b = simulate_sampled(with_overrides(codes, **short))
    assert a.columns.keys() == b.columns.keys()
    assert all(np.array_equal(a.columns[k], b.columns[k]) for k in a.columns)


@pytest.mark.parametrize(("old", "new", "item", "what"), [
    # the String given at its default beside a code for another item: the FMU cannot tell it
    # from one left at its default and takes the code, `wmr-fmu run` refuses it (parameter_use);
    # before, both references took the code and ran the UPCC
    ('preset = "upcc"', 'preset = "pcc"\npreset_code = 2', "camera.parameters",
     r"preset = 'pcc' and preset_code = 2 \('upcc'\) disagree"),
    ('preset = "upcc"', "preset_code = 7", "camera.parameters",
     r"preset_code must be 0 \(use preset\) or 1\.\.3 .*got 7"),
    ('mode = "kinematic"', 'mode = "kinematic"\nmode_code = 2', "plant.parameters.mode",
     r"mode = 'kinematic' and mode_code = 2 \('dynamic'\) disagree"),
])
def test_a_given_parameter_and_a_code_that_disagree_are_refused_like_run(
        tmp_path: Path, old: str, new: str, item: str, what: str) -> None:
    from wmr_fmu.sampled import simulate_sampled

    scenario = load_scenario(_edited(tmp_path, "upcc", old, new))
    with pytest.raises(WmrFmuError, match=rf"instances\.{item}: {what}"):
        reference_from_scenario(scenario)
    with pytest.raises(WmrFmuError, match=rf"instances\.{item}: {what}.*\(sampled reference\)"):
        simulate_sampled(scenario)


def test_fmi3_codes_by_item_name_are_the_values_the_master_sets(tmp_path: Path) -> None:
    """``fmi = 3`` with ``preset_code = "upcc"``, ``mode_code = "kinematic"`` (Enumeration item
    names, which ``wmr-fmu run`` sets as their values): before, both references refused them
    (``preset_code must be an integer, got 'upcc'``). Without ``fmi = 3`` the Integer companion
    takes no name (the run refuses it too)."""
    from wmr_fmu.sampled import simulate_sampled
    from wmr_fmu.scenario import with_overrides

    text = (SCENARIOS / "upcc.toml").read_text(encoding="utf-8")
    for old, new in (('preset = "upcc"', 'preset_code = "upcc"'),
                     ('mode = "kinematic"', 'mode_code = "kinematic"'),
                     ('shape = "circle"', 'shape_code = "use_shape"')):
        assert old in text
        text = text.replace(old, new, 1)
    fmi2 = tmp_path / "named2.toml"
    fmi2.write_text(text, encoding="utf-8")
    fmi3 = tmp_path / "named3.toml"
    fmi3.write_text(text.replace('reference = "upcc"', 'reference = "upcc"\nfmi = 3', 1),
                    encoding="utf-8")
    strings, named = load_scenario(SCENARIOS / "upcc.toml"), load_scenario(fmi3)
    assert reference_from_scenario(named) == reference_from_scenario(strings)
    short = {"stop_time": 0.05}
    a = simulate_sampled(with_overrides(strings, **short))
    b = simulate_sampled(with_overrides(named, **short))
    assert all(np.array_equal(a.columns[k], b.columns[k]) for k in a.columns)
    with pytest.raises(WmrFmuError, match=r"instances\.plant\.parameters\.mode: mode_code must "
                                          "be an integer, got 'kinematic'"):
        reference_from_scenario(load_scenario(fmi2))


def test_a_companion_that_disagrees_names_both(tmp_path: Path) -> None:
    path = _edited(tmp_path, "tlc", 'shape = "line"', 'shape = "line"\nshape_code = 1')
    with pytest.raises(WmrFmuError, match=r"instances\.trajectory\.parameters\.shape: .*"
                                          r"shape = 'line' and shape_code = 1 \('circle'\)"):
        reference_from_scenario(load_scenario(path))
