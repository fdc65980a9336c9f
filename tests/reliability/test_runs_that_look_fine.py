"""Runs that look fine but are not (issue 12), each through the real command line:

* the camera does not see the feature point at t = 0 (outside the image, behind the camera): the
  controller has no measurement to start from, so the run must not end ``status: ok`` with
  ``image_error_norm`` = 0 all along (it did: it plotted as perfect tracking) — our controllers
  refuse at initialisation, exit 2, one line, ``meta.json`` says so, no row;
* camera pose / intrinsics given while ``preset`` is not ``custom``, trajectory parameters of
  another shape: silently ignored by the FMUs, so ``run`` and ``export-ssp`` refuse them naming the
  parameter (nothing runs, nothing is written);
* a controller given no estimates starts from the paper's PCC settings whatever the camera:
  ``run`` and ``export-ssp`` warn, naming the instance, and ``meta.json`` keeps the warning.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from .support import SCENARIOS, count, run_cli, scenario_on, tally

NOT_VISIBLE = [
    # (shipped scenario, overrides, what the camera logs)
    ("upcc", ["plant.x0=30.0"], "outside the 600 x 600 px image"),
    ("upcc-baseline", ["camera.preset=custom", "camera.roll=0.0"], "behind the camera"),
    ("avsdc-100hz", ["plant.y0=30.0"], "behind the camera"),  # the tilted camera: depth < 0
]


@pytest.mark.parametrize(("name", "sets", "reason"), NOT_VISIBLE, ids=[c[0] for c in NOT_VISIBLE])
def test_no_measurement_at_the_start_is_an_error(built_fmus: dict[str, Path], tmp_path: Path,
                                                 name: str, sets: list[str], reason: str) -> None:
    scenario = scenario_on(name, built_fmus, tmp_path)
    out = tmp_path / "out"
    args = [a for s in sets for a in ("--set", s)]
    run = run_cli("run", str(scenario), "--out", str(out), "--stop-time", "0.1", "--no-plots",
                  "--no-progress", *args)
    assert not run.signalled and "Traceback" not in run.stderr, run.stderr
    assert run.returncode == 2, (run.returncode, run.stdout, run.stderr)
    errors = run.error_lines()
    assert len(errors) == 1, run.stderr
    assert "instance 'controller'" in errors[0] and "fmi2ExitInitializationMode" in errors[0]
    assert "no measurement at the start" in errors[0] and "'visible' is false" in errors[0]
    assert reason in run.stderr and "no visible frame yet" in run.stderr  # the camera's warning
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "failed" and meta["rows"] == 0
    assert meta["failure"]["instance"] == "controller"
    assert meta["failure"]["function"] == "fmi2ExitInitializationMode"
    assert "no measurement at the start" in meta["failure"]["message"]
    csv = out / "result.csv"
    assert not csv.exists() or len(csv.read_text().splitlines()) <= 1  # no row of fake zeros
    tally("runs that look fine: refused", "no measurement at t = 0")


IGNORED = [
    # (overrides, the parameter named, what the message says)
    (["camera.roll=0.5"], "instances.camera.parameters.roll", "preset = 'upcc'"),
    (["camera.position_z=4.0", "camera.focal_length=0.02"],
     "instances.camera.parameters.position_z", "so are focal_length"),
    (["trajectory.velocity_u=5.0"], "instances.trajectory.parameters.velocity_u",
     "not used by shape = 'circle'"),
    (["trajectory.shape=line"], "instances.trajectory.parameters.amplitude_u",
     "not used by shape = 'line'"),
]


@pytest.mark.parametrize(("sets", "item", "what"), IGNORED, ids=[c[1].split(".")[-1] + "-" + c[0][0]
                                                                   for c in IGNORED])
@pytest.mark.parametrize("command", ["run", "export-ssp"])
def test_parameters_the_fmu_would_ignore_are_refused(built_fmus: dict[str, Path], tmp_path: Path,
                                                     command: str, sets: list[str], item: str,
                                                     what: str) -> None:
    scenario = scenario_on("upcc", built_fmus, tmp_path)
    target = tmp_path / ("out" if command == "run" else "upcc.ssp")
    where = ["--out", str(target), "--no-plots", "--stop-time", "0.1"] if command == "run" else [
        "-o", str(target)]
    run = run_cli(command, str(scenario), *where, *(a for s in sets for a in ("--set", s)))
    assert not run.signalled and "Traceback" not in run.stderr, run.stderr
    assert run.returncode == 2, (run.returncode, run.stdout, run.stderr)
    errors = run.error_lines(command)
    assert len(errors) == 1 and len(run.stderr.splitlines()) == 1, run.stderr
    assert f"{scenario}: {item}: " in errors[0] and what in errors[0], errors[0]
    assert not target.exists()  # nothing ran, nothing written
    tally("runs that look fine: refused", f"ignored parameter ({command})")


def _without_estimates(tmp_path: Path, built_fmus: dict[str, Path]) -> Path:
    path = scenario_on("upcc", built_fmus, tmp_path)
    text = re.sub(r"^phi_[ab]_(initial|lower|upper)_\d+ = .*\n", "", path.read_text(),
                  flags=re.MULTILINE)
    text = re.sub(r"\n\[instances\.controller\.estimates\].*?(?=\n\[|\Z)", "\n", text,
                  flags=re.DOTALL)  # the rule
    assert "phi_a_initial_1" not in text and "estimates]" not in text
    path.write_text(text)
    return path


@pytest.mark.parametrize("command", ["run", "export-ssp"])
def test_controller_on_default_estimates_warns(built_fmus: dict[str, Path], tmp_path: Path,
                                               command: str) -> None:
    scenario = _without_estimates(tmp_path, built_fmus)
    target = tmp_path / ("out" if command == "run" else "upcc.ssp")
    where = ["--out", str(target), "--no-plots", "--no-progress", "--stop-time", "0.1"] \
        if command == "run" else ["-o", str(target)]
    run = run_cli(command, str(scenario), *where)
    assert run.returncode == 0, (run.returncode, run.stdout, run.stderr)
    warnings = [line for line in run.stderr.splitlines() if line.startswith("WARNING")]
    assert len(warnings) == 1, run.stderr
    assert f"{scenario}: instances.controller.parameters: no estimate parameters given" \
        in warnings[0]
    assert "PCC camera" in warnings[0]
    if command == "run":
        meta = json.loads((target / "meta.json").read_text())
        assert meta["status"] == "ok"
        assert len(meta["warnings"]) == 1 and "no estimate parameters given" in meta["warnings"][0]
    else:
        assert target.is_file()
    # some estimates given, the others defaulted: the warning says how many
    partial = run_cli(command, str(scenario), *where, "--set", "controller.phi_a_initial_1=64.0")
    assert partial.returncode == 0, partial.stderr
    assert "38 of its 39 estimate parameters not given (phi_a_initial_2" in partial.stderr
    tally("runs that look fine: warned", f"default estimates ({command})")


def test_shipped_scenarios_have_no_parameter_warning() -> None:
    from wmr_fmu.master import load_system
    from wmr_fmu.scenario import load_scenario

    names = sorted(p.stem for p in SCENARIOS.glob("*.toml"))
    for name in names:
        system = load_system(load_scenario(SCENARIOS / f"{name}.toml"))
        try:
            assert system.warnings == [], (name, system.warnings)
        finally:
            system.cleanup()
    count("runs that look fine: shipped scenarios without a parameter warning", len(names))
