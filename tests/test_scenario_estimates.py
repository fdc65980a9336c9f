"""One scenario model (issue 13, item 4): estimates and boxes as a rule, typed overrides, a camera
rotation matrix. The shipped scenarios use the rule and give exactly the doubles they held as
literals (``tests/data/shipped_estimate_literals.json``: the 39/44 literals of each file before the
rule), and runs of a scenario with the rule and with those literals are bit for bit the same."""

from __future__ import annotations

import json
import math
import re
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from wmr_fmu.errors import WmrFmuError
from wmr_fmu.model.camera import CameraPose, angles_from_rotation, camera_from_preset
from wmr_fmu.model.robot import RobotParameters
from wmr_fmu.model.settings import EstimateRule, estimate_parameter_names, estimates_with_factors
from wmr_fmu.scenario import Override, apply_overrides, load_scenario, with_overrides
from wmr_fmu.sweep.spec import load_sweep

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
LITERALS = json.loads((Path(__file__).parent / "data" / "shipped_estimate_literals.json").read_text())


def bits(x: object) -> object:
    return struct.pack(">d", x).hex() if isinstance(x, float) else x


@pytest.mark.parametrize("name", sorted(LITERALS))
def test_shipped_rule_expands_to_the_old_literals(name: str) -> None:
    path = SCENARIOS / f"{name}.toml"
    # the rule sets φ̂_a, φ̂_b with their boxes and φ̂_d(0); the φ̂_d box of tlc/tcc (beyond the
    # paper, with phi_d_bounded) stays explicit
    assert not re.search(r"^phi_(a|b|d_initial)_", path.read_text(encoding="utf-8"), re.MULTILINE), \
        f"{name}: estimate literals pasted instead of the rule"
    controller = load_scenario(path).instances["controller"]
    assert controller.estimates is not None
    expanded = {k: v for k, v in controller.parameters.items()
                if k.startswith(("phi_a_", "phi_b_", "phi_d_initial_"))}
    assert list(expanded) == list(LITERALS[name])  # same names, same order
    assert {k: bits(v) for k, v in expanded.items()} == \
        {k: bits(float(v)) for k, v in LITERALS[name].items()}


def _with_literals(name: str, directory: Path) -> Path:
    """The shipped scenario with its rule replaced by the old literals."""
    text = (SCENARIOS / f"{name}.toml").read_text(encoding="utf-8")
    text = re.sub(r"\n\[instances\.controller\.estimates\].*", "\n", text, flags=re.DOTALL)
    literals = "".join(f"{k} = {v!r}\n" for k, v in LITERALS[name].items())
    text = text.replace("[instances.controller.parameters]\n",
                        "[instances.controller.parameters]\n" + literals)
    path = directory / f"{name}-literals.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "wmr_fmu.cli", *args], capture_output=True,
                          text=True, timeout=600, cwd=ROOT)


@pytest.mark.parametrize("name", ["upcc", "tlc"])
def test_rule_and_literals_run_bit_identically(name: str, tmp_path: Path,
                                               built_fmus: dict[str, Path]) -> None:
    literal = _with_literals(name, tmp_path)
    assert load_scenario(literal).instances["controller"].estimates is None
    outs = []
    for i, scenario in enumerate((SCENARIOS / f"{name}.toml", literal)):
        out = tmp_path / f"out{i}"
        proc = _cli("run", str(scenario), "--out", str(out), "--no-plots", "--no-progress",
                    "--stop-time", "0.2")
        assert proc.returncode == 0, proc.stderr
        outs.append((out / "result.csv").read_bytes())
    assert outs[0] == outs[1]


def _scenario(tmp_path: Path, estimates: str, parameters: str = "", camera: str = "",
              fmu: str = "AvskcController") -> Path:
    text = f"""stop_time = 1.0
output_interval = 0.01
[instances.plant]
fmu = "WmrPlant"
step = 0.01
parameters = {{ feature_offset = 0.25 }}
[instances.camera]
fmu = "CameraSensor"
step = 0.01
[instances.camera.parameters]
{camera or 'preset = "upcc"'}
[instances.controller]
fmu = "{fmu}"
step = 0.01
[instances.controller.parameters]
{parameters}
[instances.controller.estimates]
{estimates}
"""
    path = tmp_path / "s.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_rule_defaults_and_explicit_literals(tmp_path: Path) -> None:
    sc = load_scenario(_scenario(tmp_path, "", "phi_a_initial_2 = -80.0\nalpha = 5.0"))
    params = sc.instances["controller"].parameters
    # camera omitted: the one CameraSensor instance (upcc); d omitted: the plant's 0.25
    est = estimates_with_factors(camera_from_preset("upcc"), 0.25)
    assert params["phi_a_initial_1"] == est.phi_a_initial[0]
    assert params["phi_a_initial_2"] == -80.0  # the literal wins for its element
    assert params["phi_a_lower_2"] == est.box_a.lower[1]
    assert params["alpha"] == 5.0
    assert set(estimate_parameter_names(False)) <= set(params)
    assert "phi_d_initial_1" not in params
    assert sc.instances["controller"].given == {"phi_a_initial_2": -80.0, "alpha": 5.0}


def test_rule_factors_boxes_and_dynamic(tmp_path: Path) -> None:
    factors = [0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 0.75, 0.85]
    sc = load_scenario(_scenario(
        tmp_path, f'camera = "pcc"\nfeature_offset = 0.3\nfactors_a = {factors}\nfactor = 0.9\n'
        "low_factor = 0.5\nhigh_factor = 1.5\nmargin = 0.01\n"
        "robot = { mass = 12.0 }", fmu="AvsdcController"))
    params = sc.instances["controller"].parameters
    robot = RobotParameters(mass=12.0)
    est = EstimateRule(camera_from_preset("pcc"), 0.3, tuple(factors), 0.9, 0.9, 0.5, 1.5, 0.01,
                       robot).settings()
    assert [params[f"phi_a_initial_{i}"] for i in range(1, 9)] == list(est.phi_a_initial)
    assert [params[f"phi_b_initial_{i}"] for i in range(1, 6)] == list(est.phi_b_initial)
    assert [params[f"phi_b_upper_{i}"] for i in range(1, 6)] == list(est.box_b.upper)
    assert [params[f"phi_d_initial_{i}"] for i in range(1, 6)] == \
        [0.9 * x for x in robot.phi_d_values()]


@pytest.mark.parametrize(("estimates", "parameters", "item", "what"), [
    ("nope = 1", "", "instances.controller.estimates.nope", "unknown key"),
    ("factors_a = [0.8, 0.9]", "", "instances.controller.estimates.factors_a",
     "an array of 8, got 2 elements"),
    ("factor = -1", "", "instances.controller.estimates.factor", "must be > 0"),
    ("low_factor = 1.2\nhigh_factor = 1.1", "", "instances.controller.estimates.high_factor",
     "must be >= low_factor"),
    ("factor = 1.5", "", "instances.controller.estimates", "outside its bounds"),
    ('camera = "nowhere"', "", "instances.controller.estimates.camera",
     "neither a camera preset"),
    ("camera = { focal_lenght = 0.01 }", "", "instances.controller.estimates.camera.focal_lenght",
     "unknown key"),
    ("", "phi_a_initial_1 = 1000.0", "instances.controller.parameters.phi_a_initial_1",
     "outside its box"),
    ("robot = { mass = -1.0 }", "", "instances.controller.estimates.robot", "mass"),
    ('camera = { preset = "upcc", roll = 2.9 }', "", "instances.controller.estimates.camera.roll",
     "ignored with preset = 'upcc'"),
])
def test_rule_errors_name_file_and_item(tmp_path: Path, estimates: str, parameters: str,
                                        item: str, what: str) -> None:
    path = _scenario(tmp_path, estimates, parameters)
    with pytest.raises(WmrFmuError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: {item}"), msg
    assert what in msg and "\n" not in msg, msg


def test_rule_follows_a_camera_instance_through_overrides(tmp_path: Path) -> None:
    sc = load_scenario(_scenario(tmp_path, 'camera = "camera"'))
    upcc = estimates_with_factors(camera_from_preset("upcc"), 0.25)
    assert sc.instances["controller"].parameters["phi_a_initial_2"] == upcc.phi_a_initial[1]
    pcc = estimates_with_factors(camera_from_preset("pcc"), 0.25)
    moved = with_overrides(sc, ['camera.preset="pcc"'])
    assert moved.instances["controller"].parameters["phi_a_initial_2"] == pcc.phi_a_initial[1]
    # a typed override of the rule itself, as a sweep gives it (no TOML text in between)
    typed = apply_overrides(sc, [Override("controller", "factors_b", [1.0] * 5, "estimates"),
                                 Override("plant", "feature_offset", 0.3)])
    est = estimates_with_factors(camera_from_preset("upcc"), 0.25, 0.8, 1.0)
    assert typed.instances["controller"].parameters["phi_b_initial_5"] == est.phi_b_initial[4]
    assert sc.instances["controller"].parameters["phi_b_initial_5"] != est.phi_b_initial[4]


@pytest.mark.parametrize("camera", ["preset_code = 2", 'preset_code = "upcc"'])
def test_rule_follows_a_camera_instance_chosen_by_code(tmp_path: Path, camera: str) -> None:
    """The camera instance's preset given by its companion: an FMI 2.0 Integer, or an FMI 3.0
    Enumeration item name (before: ``preset_code must be an integer, got 'upcc'``, although
    ``run --fmi 3`` takes it); a given ``preset`` that disagrees is refused naming both."""
    sc = load_scenario(_scenario(tmp_path, 'camera = "camera"', camera=camera))
    upcc = estimates_with_factors(camera_from_preset("upcc"), 0.25)
    assert sc.instances["controller"].parameters["phi_a_initial_2"] == upcc.phi_a_initial[1]
    with pytest.raises(WmrFmuError, match=r"estimates\.camera: preset = 'pcc' and preset_code = 2 "
                                          r"\('upcc'\) disagree"):
        load_scenario(_scenario(tmp_path, 'camera = "camera"', camera=f'preset = "pcc"\n{camera}'))


def test_sweep_and_set_share_the_rule() -> None:
    """A sweep run's estimates are what ``--set controller.estimates.*`` gives for its factors."""
    sweep = load_sweep(SCENARIOS / "sweeps" / "initial-estimates.toml")
    run = sweep.run(3)
    assert run.scenario is not None
    fa = [run.values[f"estimates.factors_a_{i}"] for i in range(1, 9)]
    fb = [run.values[f"estimates.factors_b_{i}"] for i in range(1, 6)]
    by_set = with_overrides(load_scenario(SCENARIOS / "upcc.toml"), [
        f"controller.estimates.factors_a={fa!r}", f"controller.estimates.factors_b={fb!r}"])
    got = {k: bits(v) for k, v in run.scenario.instances["controller"].parameters.items()
           if k.startswith("phi_")}
    want = {k: bits(v) for k, v in by_set.instances["controller"].parameters.items()
            if k.startswith("phi_")}
    assert got == want


def test_set_estimates_through_the_cli(tmp_path: Path, built_fmus: dict[str, Path]) -> None:
    out = tmp_path / "o"
    proc = _cli("run", "upcc", "--out", str(out), "--no-plots", "--no-progress",
                "--stop-time", "0.05", "--set", "controller.estimates.factor=0.9")
    assert proc.returncode == 0, proc.stderr
    meta = json.loads((out / "meta.json").read_text())
    params = meta["instances"]["controller"]["parameters"]
    assert params["phi_a_initial_1"] == 0.9 * 80.0  # D11 = f u_k = 0.04 · 2000
    bad = _cli("run", "upcc", "--out", str(tmp_path / "bad"), "--no-plots", "--stop-time",
               "0.05", "--set", "controller.estimates.factor=2")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1, bad.stderr
    assert "--set controller.estimates.factor" in bad.stderr
    assert "instances.controller.estimates" in bad.stderr and "outside its bounds" in bad.stderr
    assert not (tmp_path / "bad").exists()


# ----------------------------------------------------------------------- rotation matrix


@pytest.mark.parametrize("angles", [
    (0.1, 0.2, 0.3), (math.pi - math.pi / 10, 0.0, 0.0), (math.pi, 0.0, 0.0),
    (-2.0, 0.4, -3.0), (1.0, math.pi / 2, 0.0), (1.0, -math.pi / 2, 0.0), (0.3, -1.2, 2.5),
])
def test_rotation_round_trip(angles: tuple[float, float, float]) -> None:
    r = CameraPose((1.0, 1.0, 3.0), *angles).rotation_rows()
    back = angles_from_rotation(r)
    r2 = CameraPose((1.0, 1.0, 3.0), *back).rotation_rows()
    assert max(abs(a - b) for ra, rb in zip(r, r2, strict=True)
               for a, b in zip(ra, rb, strict=True)) < 1e-14
    if abs(abs(angles[1]) - math.pi / 2) > 1e-9:  # away from gimbal lock: the same angles
        assert back == pytest.approx(angles, abs=1e-14)


@pytest.mark.parametrize(("matrix", "what"), [
    ([[1, 0, 0], [0, 1, 0]], "3 x 3"),
    ([[2, 0, 0], [0, 1, 0], [0, 0, 1]], "not orthonormal"),
    ([[1, 0, 0], [0, 1, 0], [0, 0, -1]], "determinant"),
    ([[1, 0, 0], [0, 1, 0], [0, 0, math.nan]], "finite"),
])
def test_rotation_rejects_non_rotations(matrix: list, what: str) -> None:
    with pytest.raises(ValueError, match=what):
        angles_from_rotation(matrix)


def test_camera_rotation_in_a_scenario(tmp_path: Path, built_fmus: dict[str, Path]) -> None:
    """A camera given as position + rotation matrix: the FMU gets roll/pitch/yaw, the run sees
    the UPCC image (to round-off) and the rule's camera table takes the same matrix."""
    tilt = math.pi - math.pi / 10
    rot = [[1.0, 0.0, 0.0], [0.0, math.cos(tilt), -math.sin(tilt)],
           [0.0, math.sin(tilt), math.cos(tilt)]]
    upcc = SCENARIOS / "upcc.toml"
    text = upcc.read_text(encoding="utf-8").replace(
        'preset = "upcc"', f'preset = "custom"\nposition = [1.0, 1.0, 3.0]\nrotation = {rot}')
    text = text.replace('camera = "upcc"', f'camera = {{ rotation = {rot} }}')
    path = tmp_path / "rot.toml"
    path.write_text(text, encoding="utf-8")
    sc = load_scenario(path)
    cam = sc.instances["camera"].parameters
    assert (cam["roll"], cam["pitch"], cam["yaw"]) == pytest.approx((tilt, 0.0, 0.0), abs=1e-15)
    assert cam["position_z"] == 3.0 and "rotation" not in cam
    ref = load_scenario(upcc).instances["controller"].parameters
    for k, v in sc.instances["controller"].parameters.items():
        assert v == pytest.approx(ref[k], rel=1e-12, abs=1e-12), k
    outs = []
    for i, scenario in enumerate((path, upcc)):
        proc = _cli("run", str(scenario), "--out", str(tmp_path / f"o{i}"), "--no-plots",
                    "--no-progress", "--stop-time", "0.1")
        assert proc.returncode == 0, proc.stderr
        lines = (tmp_path / f"o{i}" / "result.csv").read_text().splitlines()
        outs.append([[float(x) for x in line.split(",")] for line in lines[1:]])
    assert max(abs(a - b) for ra, rb in zip(*outs, strict=True)
               for a, b in zip(ra, rb, strict=True)) < 1e-6
    both = text.replace("rotation = ", "roll = 1.0\nrotation = ", 1)
    path.write_text(both, encoding="utf-8")
    with pytest.raises(WmrFmuError, match=r"instances\.camera\.parameters\.rotation: give "
                       "rotation or roll, pitch, yaw, not both"):
        load_scenario(path)
