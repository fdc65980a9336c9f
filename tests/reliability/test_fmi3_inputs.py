"""Hostile input to the FMI 3.0 surface, through the real command line (a subprocess each, or one
batch process for many): scenario keys (``fmi``, ``solver_steps``), Enumeration parameters and
choice companions, damaged FMI 3.0 archives, OSP export of FMI 3.0 systems and Ctrl-C during an
FMI 3.0 run. Every case must end with one line naming the thing at fault and exit 2 (or 130 for
Ctrl-C, with every row computed so far) — never a traceback, a signal or a silently ignored
setting.
"""

from __future__ import annotations

import json
import re
import shutil
import signal
import zipfile
from collections.abc import Callable
from pathlib import Path

import pytest

from .support import SCENARIOS, count, run_batch, run_cli, scenario_on
from .test_signals import _check_run_try, _interrupt_run

RUN = ("--stop-time", "0.05", "--no-plots", "--no-progress")
TOP = 'reference = "upcc"'
_SUBSTEPS = "substeps = 5  # RK4 steps per communication step\n"


@pytest.fixture(scope="module", autouse=True)
def _default_builds() -> None:
    """The FMUs the CLI resolves by name, current in the default build folders before any test
    here runs the CLI: a first run of a fresh checkout would otherwise build them and log
    ``built …`` lines before the one error line the tests count."""
    from wmr_fmu import fmubuild, fmubuild3

    for name in fmubuild.FMU_NAMES:
        fmubuild.ensure_built(name)
    for name in fmubuild3.FMU_NAMES:
        fmubuild.ensure_built(name, fmi=3)


def _rewrite(src: Path, dst: Path, edit_md: Callable[[str], str]) -> Path:
    """A copy of FMU ``src`` whose modelDescription.xml is ``edit_md(text)``."""
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zo:
        for info in zi.infolist():
            data = zi.read(info)
            if info.filename == "modelDescription.xml":
                data = edit_md(data.decode("utf-8")).encode("utf-8")
            zo.writestr(info.filename, data)
    return dst


def _with_plant(scenario: Path, plant: Path, out: Path) -> Path:
    """``scenario`` with the plant instance on the FMU file ``plant`` (a model exchange one: no
    ``substeps``)."""
    text = re.sub(r'(\[instances\.plant\]\nfmu = )"[^"]*"', rf'\1"{plant}"',
                  scenario.read_text(encoding="utf-8"))
    if "ME" in plant.stem or "_me" in plant.stem:
        text = text.replace(_SUBSTEPS, "")
    out.write_text(text, encoding="utf-8")
    return out


def _one_error(run, command: str = "run") -> str:  # type: ignore[no-untyped-def]
    assert run.returncode == 2, (run.returncode, run.stderr[-2000:])
    assert "Traceback" not in run.stderr, run.stderr[-3000:]
    lines = [line for line in run.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"wmr-fmu {command}: error: "), run.stderr
    return lines[0]


# ------------------------------------------------------------------- choices given both ways
@pytest.mark.parametrize(("fmi", "sets"), [
    ("3", ["camera.preset=pcc", "camera.preset_code=upcc"]),  # Enumeration by item name
    ("3", ["camera.preset=pcc", "camera.preset_code=2"]),  # ... by value
    ("2", ["camera.preset=pcc", "camera.preset_code=2"]),  # FMI 2.0 Integer
    ("3", ["plant.mode=kinematic", "plant.mode_code=dynamic"]),
])
def test_a_choice_and_its_code_that_disagree_are_one_line_naming_both(
        tmp_path: Path, fmi: str, sets: list[str]) -> None:
    """``preset = "pcc"`` (the String's default) and ``preset_code = 2`` (upcc): the FMU takes
    the code and cannot tell a String set to its default from one left there, so before the
    scenario check this ran the UPCC camera with ``preset = "pcc"`` silently ignored."""
    args = [a for s in sets for a in ("--set", s)]
    run = run_cli("run", "upcc", "--fmi", fmi, "--out", str(tmp_path / "out"), *args, *RUN)
    line = _one_error(run)
    name, code = (s.split("=")[0].split(".")[1] for s in sets)
    assert f"parameters.{code}" in line and f"parameters.{name}" in line, line
    assert "disagree" in line, line
    assert not (tmp_path / "out" / "result.csv").exists()
    ssp = run_cli("export-ssp", "upcc", "--fmi", fmi, "-o", str(tmp_path / "u.ssp"), *args)
    assert "disagree" in _one_error(ssp, "export-ssp")
    assert not (tmp_path / "u.ssp").exists()


def test_a_choice_and_its_code_that_agree_run(tmp_path: Path) -> None:
    run = run_cli("run", "upcc", "--fmi", "3", "--out", str(tmp_path / "out"), "--set",
                  "camera.preset=upcc", "--set", "camera.preset_code=upcc", *RUN)
    assert run.returncode == 0, run.stderr


@pytest.mark.parametrize("fmi", ["2", "3"])
def test_a_code_that_selects_no_item_is_one_line_before_anything_runs(tmp_path: Path,
                                                                      fmi: str) -> None:
    """``preset_code = 7`` (or -1, ``mode_code = 3`` ...). FMI 3.0 checks the Enumeration's
    items up front; before, the FMI 2.0 Integer (no declared range) reached the FMU, whose
    fmi2ExitInitializationMode refused it: FMU log lines, an error naming the FMI call, and a
    result.csv and meta.json written for a run that never started (``export-ssp`` wrote the
    archive)."""
    cases = [("run", "pcc", "camera.preset_code", "7"), ("run", "pcc", "camera.preset_code", "-1"),
             ("export-ssp", "pcc", "camera.preset_code", "7"),
             ("run", "upcc", "plant.mode_code", "3"), ("run", "tlc", "trajectory.shape_code", "4"),
             ("run", "tlc", "controller.velocity_estimator_code", "-2"),
             ("run", "tcc", "controller.phi_d_bounded_code", "3")]
    argvs = []
    for k, (command, scenario, name, value) in enumerate(cases):
        out = ["-o", str(tmp_path / f"o{k}.ssp")] if command == "export-ssp" else \
            ["--out", str(tmp_path / f"out{k}"), *RUN]
        argvs.append([command, scenario, "--fmi", fmi, "--set", f"{name}={value}", *out])
    records, _, batch = run_batch(argvs, tmp_path / "cases.json")
    assert len(records) == len(argvs), batch.stderr[-3000:]
    for k, ((command, _, name, value), rec) in enumerate(zip(cases, records, strict=True)):
        lines = [line for line in rec["stderr"].splitlines() if line.strip()]
        assert rec["traceback"] is None and rec["rc"] == 2 and len(lines) == 1, rec
        instance, code = name.split(".")
        assert lines[0].startswith(f"wmr-fmu {command}: error: "), lines
        assert f"instances.{instance}.parameters.{code}: " in lines[0], lines
        assert value in lines[0] and "fmi2ExitInitializationMode" not in lines[0], lines
        assert not (tmp_path / f"out{k}").exists() and not (tmp_path / f"o{k}.ssp").exists()


def test_fmi3_export_ssp_of_choices_given_by_code_round_trips(tmp_path: Path) -> None:
    """SSP has no Enumeration parameter: before, ``export-ssp --fmi 3`` of a scenario that
    chooses by code (``preset_code = 2``, ``mode_code = "kinematic"``) was refused
    (``parameters of type Enumeration cannot be exported``) although ``run --fmi 3`` runs it and
    the same choices given as Strings export. Now the code is written as the String it selects
    (``use_<name>`` = 0: not written), and the archive runs to the scenario's bytes."""
    text = (SCENARIOS / "upcc.toml").read_text(encoding="utf-8")
    for old, new in (('preset = "upcc"', "preset_code = 2"), ('mode = "kinematic"',
                     'mode_code = "kinematic"'), ('shape = "circle"', 'shape_code = "use_shape"')):
        assert old in text
        text = text.replace(old, new, 1)
    scenario = tmp_path / "coded.toml"
    scenario.write_text(text, encoding="utf-8")
    ssp = tmp_path / "coded.ssp"
    export = run_cli("export-ssp", str(scenario), "--fmi", "3", "-o", str(ssp))
    assert export.returncode == 0, export.stderr
    with zipfile.ZipFile(ssp) as z:
        camera, plant, trajectory = (z.read(f"resources/{n}.ssv").decode() for n in
                                     ("camera", "plant", "trajectory"))
    assert '<ssv:Parameter name="preset">\n      <ssv:String value="upcc"/>' in camera, camera
    assert '<ssv:String value="kinematic"/>' in plant and "_code" not in plant + camera, plant
    assert "shape" not in trajectory, trajectory
    runs = [run_cli("run", str(source), "--fmi", "3", "--out", str(tmp_path / f"out{k}"), *RUN)
            for k, source in enumerate((scenario, ssp))]
    assert all(r.returncode == 0 for r in runs), [r.stderr for r in runs]
    assert (tmp_path / "out0" / "result.csv").read_bytes() == \
        (tmp_path / "out1" / "result.csv").read_bytes()


def test_a_choice_by_enumeration_item_name_is_what_the_parameter_use_check_sees(
        tmp_path: Path) -> None:
    """``preset_code = "custom"`` (FMI 3.0, by item name) with a pose parameter: the FMU uses
    the pose; before, the check took only integer codes, saw the default ``preset = 'pcc'`` and
    refused ``roll`` as ignored. ``preset_code = "upcc"`` does ignore it: refused, naming the
    code the scenario gave."""
    text = (SCENARIOS / "upcc.toml").read_text(encoding="utf-8")
    assert 'preset = "upcc"' in text
    for k, item in enumerate(("custom", "upcc")):
        path = tmp_path / f"{item}.toml"
        path.write_text(text.replace('preset = "upcc"', f'preset_code = "{item}"\nroll = 2.8', 1),
                        encoding="utf-8")
        run = run_cli("run", str(path), "--fmi", "3", "--out", str(tmp_path / f"out{k}"), *RUN)
        if item == "custom":
            assert run.returncode == 0, run.stderr
        else:
            line = _one_error(run)
            assert "instances.camera.parameters.roll: ignored by CameraSensor with " \
                "preset_code = 'upcc':" in line, line


# ------------------------------------------------------------------- OSP export of FMI 3.0
def test_export_osp_refuses_fmi3_fmus_naming_them(tmp_path: Path,
                                                  built_fmus3: dict[str, Path]) -> None:
    """libcosim reads FMI 2.0 only: before, ``export-osp`` wrote an OspSystemStructure.xml over
    FMI 3.0 FMUs (a top-level ``fmi = 3``, an FMU by path) that libcosim cannot load."""
    scenario = scenario_on("upcc", built_fmus3, tmp_path / "sc")
    top = tmp_path / "top3.toml"
    top.write_text((tmp_path / "sc" / "upcc.toml").read_text(encoding="utf-8").replace(
        'reference = "upcc"', 'reference = "upcc"\nfmi = 3'), encoding="utf-8")
    me = _with_plant(scenario, built_fmus3["WmrPlantME"], tmp_path / "upcc_me.toml")
    for k, args in enumerate((["--fmi", "3", "upcc"], [str(scenario)], [str(me)])):
        out = tmp_path / f"osp{k}"
        line = _one_error(run_cli("export-osp", "-o", str(out), *args), "export-osp")
        assert "instances.plant.fmu" in line and "is FMI 3.0" in line and "libcosim" in line, line
        assert not out.exists(), list(out.iterdir())
    ok = run_cli("export-osp", "--fmi", "2", "-o", str(tmp_path / "osp2"), "upcc")
    assert ok.returncode == 0 and (tmp_path / "osp2" / "OspSystemStructure.xml").is_file(), ok.stderr


# ------------------------------------------------------------------- damaged FMI 3.0 FMUs
def _array_output(text: str) -> str:
    return re.sub(r'(<Float64 name="x_b"[^>]*?)\s*/>', r'\1><Dimension start="3"/></Float64>',
                  text, count=1)


def _array_parameter(text: str) -> str:
    return re.sub(r'(<Float64 name="x0"[^>]*?)\s*/>', r'\1><Dimension start="2"/></Float64>',
                  text, count=1)


def _event_indicator(text: str) -> str:
    vr = re.search(r'<Float64 name="x_b" valueReference="(\d+)"', text).group(1)  # type: ignore[union-attr]
    return text.replace("</ModelStructure>", f'<EventIndicator valueReference="{vr}"/>\n'
                        "</ModelStructure>")


def _no_states(text: str) -> str:
    return re.sub(r"\s*<ContinuousStateDerivative[^>]*/>", "", text)


@pytest.mark.parametrize(("fmu", "edit", "message"), [
    ("WmrPlant", _array_output, r"output 'x_b' is an array \(Float64 with 1 dimension"),
    ("WmrPlant", _array_parameter, r"parameters\.x0: 'plant\.x0' is an array parameter"),
    ("WmrPlantME", _event_indicator, r"declares 1 event indicators, its binary reports 0"),
    ("WmrPlantME", _no_states, r"declares 0 continuous states, its binary reports 5"),
])
def test_damaged_fmi3_model_description_is_one_line(
        tmp_path: Path, built_fmus3: dict[str, Path], fmu: str, edit: Callable[[str], str],
        message: str) -> None:
    """Before: an array output ran as its first element (connected and recorded as a scalar),
    an array parameter was set as a scalar, and a model exchange FMU whose modelDescription.xml
    and binary disagree on event indicators or states ran on the binary's word."""
    scenario = scenario_on("upcc", built_fmus3, tmp_path / "sc")
    damaged = _rewrite(built_fmus3[fmu], tmp_path / f"{fmu}_{edit.__name__.strip('_')}.fmu", edit)
    case = _with_plant(scenario, damaged, tmp_path / "case.toml")
    out = tmp_path / "out"
    line = _one_error(run_cli("run", str(case), "--out", str(out), *RUN))
    assert re.search(message, line) and "plant" in line, line
    assert not (out / "result.csv").exists()


# ------------------------------------------------------------------- what was already clean
def test_fmi3_scenario_keys_and_damaged_archives_are_one_line_each(
        tmp_path: Path, built_fmus: dict[str, Path], built_fmus3: dict[str, Path]) -> None:
    """The probe's cases that were right on arrival, kept so that they stay right: one batch
    process, each case one ``error:`` line naming the key / file at fault, exit 2."""
    text = (SCENARIOS / "upcc.toml").read_text(encoding="utf-8")  # our FMUs by name
    plant = built_fmus3["WmrPlant"]
    me_text = text.replace('fmu = "WmrPlant"', 'fmu = "WmrPlantME"').replace(_SUBSTEPS, "")
    cases: dict[str, tuple[str, str]] = {  # name → (scenario text, expected text in the line)
        "fmi = 4": (text.replace(TOP, TOP + "\nfmi = 4"), "fmi: must be 2 or 3"),
        'fmi = "3"': (text.replace(TOP, TOP + '\nfmi = "3"'),
                      "fmi: expected integer, got string"),
        "fmi = true": (text.replace(TOP, TOP + "\nfmi = true"),
                       "fmi: expected integer, got boolean"),
        "instance fmi = 4": (text.replace('fmu = "WmrPlant"', 'fmu = "WmrPlant"\nfmi = 4'),
                             "instances.plant.fmi: must be 2 or 3"),
        "fmi 3 on an FMI 2 file": (
            text.replace('fmu = "WmrPlant"', f'fmu = "{built_fmus["WmrPlant"]}"\nfmi = 3'),
            "asks for FMI 3.0 but"),
        "fmi 2 on an FMI 3 file": (
            text.replace('fmu = "WmrPlant"', f'fmu = "{plant}"\nfmi = 2'), "asks for FMI 2.0 but"),
        "WmrPlantME with fmi = 2": (me_text.replace('fmu = "WmrPlantME"',
                                                    'fmu = "WmrPlantME"\nfmi = 2'),
                                    "exists only as FMI 3.0"),
        "solver_steps = 0": (me_text.replace('fmu = "WmrPlantME"',
                                             'fmu = "WmrPlantME"\nsolver_steps = 0'),
                             "solver_steps: must be >= 1"),
        "solver_steps = 1.5": (me_text.replace('fmu = "WmrPlantME"',
                                               'fmu = "WmrPlantME"\nsolver_steps = 1.5'),
                               "solver_steps: expected integer"),
        'solver_steps = "x"': (me_text.replace('fmu = "WmrPlantME"',
                                               'fmu = "WmrPlantME"\nsolver_steps = "x"'),
                               "solver_steps: expected integer"),
        "solver_steps on CS": (text.replace('fmu = "WmrPlant"', 'fmu = "WmrPlant"\nfmi = 3\n'
                                            "solver_steps = 2"), "only for a model exchange FMU"),
        "unknown item": (text.replace('preset = "upcc"', 'preset_code = "nosuch"')
                         .replace(TOP, TOP + "\nfmi = 3"),
                         "'nosuch' is not an item of the Enumeration"),
        "float item": (text.replace('preset = "upcc"', "preset_code = 1.5")
                       .replace(TOP, TOP + "\nfmi = 3"),
                       "Enumeration parameter needs an integer or an item name"),
        "negative item": (text.replace('preset = "upcc"', "preset_code = -1")
                          .replace(TOP, TOP + "\nfmi = 3"),
                          "-1 is not the value of an item"),
        "bool item": (text.replace('preset = "upcc"', "preset_code = true")
                      .replace(TOP, TOP + "\nfmi = 3"),
                      "needs an integer or an item name, got True"),
    }
    truncated = tmp_path / "truncated.fmu"
    truncated.write_bytes(plant.read_bytes()[: plant.stat().st_size // 2])
    token = _rewrite(plant, tmp_path / "token.fmu", lambda t: re.sub(
        r'instantiationToken="[^"]*"', 'instantiationToken="{00000000-0000-0000-0000-0000}"', t))
    no_cs = _rewrite(plant, tmp_path / "nocs.fmu",
                     lambda t: re.sub(r"<CoSimulation.*?(/>|</CoSimulation>)", "", t, flags=re.S))
    cases["truncated FMI 3"] = (text.replace('fmu = "WmrPlant"', f'fmu = "{truncated}"'),
                                "not a zip archive")
    cases["wrong instantiationToken"] = (text.replace('fmu = "WmrPlant"', f'fmu = "{token}"'),
                                         "wrong instantiationToken")
    cases["no CoSimulation element"] = (text.replace('fmu = "WmrPlant"', f'fmu = "{no_cs}"'),
                                        "is not a co-simulation FMU")
    argvs, expected = [], []
    for k, (name, (body, want)) in enumerate(cases.items()):
        path = tmp_path / f"case{k}.toml"
        path.write_text(body, encoding="utf-8")
        argvs.append(["run", str(path), "--out", str(tmp_path / f"out{k}"), *RUN])
        expected.append((name, want))
    for fmu in (truncated, no_cs):
        argvs.append(["info", str(fmu)])
        expected.append((f"info {fmu.name}", fmu.name))
    records, _, batch = run_batch(argvs, tmp_path / "cases.json")
    assert len(records) == len(argvs), batch.stderr[-3000:]
    problems = []
    for (name, want), rec in zip(expected, records, strict=True):
        lines = [line for line in rec["stderr"].splitlines() if line.strip()]
        ok = (rec["traceback"] is None and rec["rc"] == 2 and len(lines) == 1
              and want in lines[0] and ": error: " in lines[0])
        if not ok:
            problems.append(f"{name}: rc {rec['rc']}, {rec['stderr'][-500:]}{rec['traceback']}")
    count("fmi3 inputs: clean cases", len(argvs))
    assert not problems, "\n".join(problems)


# ------------------------------------------------------------------- Ctrl-C on FMI 3.0
def test_sigint_during_an_fmi3_and_model_exchange_run_keeps_every_row(
        tmp_path: Path, built_fmus3: dict[str, Path]) -> None:
    """Ctrl-C during an FMI 3.0 co-simulation run and a run with the model exchange plant: exit
    130, meta.json interrupted with every instance freed, the rows a prefix of an uninterrupted
    run's (byte for byte)."""
    cs = scenario_on("upcc", built_fmus3, tmp_path / "sc")
    me = _with_plant(cs, built_fmus3["WmrPlantME"], tmp_path / "upcc_me.toml")
    for k, (scenario, delay) in enumerate(((cs, 0.2), (me, 0.3))):
        t = _interrupt_run(scenario, tmp_path / f"try{k}", signal.SIGINT, delay)
        until = json.loads((t.out / "meta.json").read_text(encoding="utf-8"))["simulated_until"]
        ref = run_cli("run", str(scenario), "--out", str(tmp_path / f"ref{k}"), "--stop-time",
                      f"{int(until) + 1}", "--no-plots", "--no-progress")
        assert ref.returncode == 0, ref.stderr
        rows = (tmp_path / f"ref{k}" / "result.csv").read_text(encoding="utf-8").splitlines()
        _check_run_try(t, rows)


# ------------------------------------------------------------------- the model exchange plant
def _me_scenario(tmp_path: Path) -> Path:
    """upcc with the plant ``WmrPlantME`` by name (FMI 3.0 only), solver_steps for substeps."""
    text = (SCENARIOS / "upcc.toml").read_text(encoding="utf-8").replace(
        'fmu = "WmrPlant"', 'fmu = "WmrPlantME"\nsolver_steps = 5').replace(_SUBSTEPS, "")
    path = tmp_path / "upcc_me.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_substeps_on_the_model_exchange_plant_is_refused(tmp_path: Path) -> None:
    """WmrPlantME declares the CS plant's ``substeps`` but never steps itself: before, a
    scenario setting it (as the CS plant's did) ran with it silently ignored."""
    scenario = _me_scenario(tmp_path)
    line = _one_error(run_cli("run", str(scenario), "--out", str(tmp_path / "out"), "--set",
                              "plant.substeps=5", *RUN))
    assert "instances.plant.parameters.substeps: ignored by WmrPlantME" in line, line
    assert "solver_steps" in line, line
    ok = run_cli("run", str(scenario), "--out", str(tmp_path / "ok"), *RUN)
    assert ok.returncode == 0, ok.stderr


def test_sweep_on_the_model_exchange_plant_by_name_keeps_its_failed_run(tmp_path: Path) -> None:
    """A sweep whose base names ``WmrPlantME``: before, the sweep driver refused the whole sweep
    ("unknown FMU name 'WmrPlantME'") although ``wmr-fmu run`` takes it; now each run runs,
    and a run with a bad Enumeration value is recorded invalid naming it, the others kept."""
    base = _me_scenario(tmp_path)
    base.write_text(base.read_text(encoding="utf-8").replace(TOP, TOP + "\nfmi = 3"),
                    encoding="utf-8")
    (tmp_path / "sweep.toml").write_text(
        'name = "me-sweep"\nbase = "upcc_me.toml"\nstop_time = 0.1\nseed = 1\n'
        '[run]\ntimeout = 60.0\n[grid]\n"camera.preset_code" = ["upcc", "nosuch"]\n',
        encoding="utf-8")
    out = tmp_path / "sweep"
    run = run_cli("sweep", str(tmp_path / "sweep.toml"), "--out", str(out), "--workers", "1",
                  "--no-progress", timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    import csv

    with (out / "runs.csv").open(encoding="utf-8", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["status"] for r in rows] == ["ok", "invalid"], rows
    assert "'nosuch' is not an item of the Enumeration" in rows[1]["message"], rows[1]
    assert rows[0]["final_error_px"] not in ("", "nan"), rows[0]


def _extra_output(kind: str) -> Callable[[str], str]:
    def edit(text: str) -> str:
        start = "0.5" if kind == "Float32" else "3"
        return text.replace("</ModelVariables>", (
            f'<{kind} name="extra" valueReference="9100" causality="output" variability="discrete"'
            f' initial="exact" start="{start}"/>\n</ModelVariables>')).replace(
            "<ModelStructure>", '<ModelStructure>\n<Output valueReference="9100"/>')
    return edit


@pytest.mark.parametrize("kind", ["Float32", "Int64"])
def test_an_output_the_default_record_leaves_out_is_a_warning(
        tmp_path: Path, built_fmus3: dict[str, Path], kind: str) -> None:
    """The default ``record`` is every output; one of an FMI 3.0 type the master does not record
    (Float32, Int64, ...) was left out of result.csv without a word before."""
    scenario = scenario_on("upcc", built_fmus3, tmp_path / "sc")
    fmu = _rewrite(built_fmus3["WmrPlant"], tmp_path / f"plant_{kind}.fmu", _extra_output(kind))
    case = _with_plant(scenario, fmu, tmp_path / "case.toml")
    out = tmp_path / "out"
    run = run_cli("run", str(case), "--out", str(out), *RUN)
    assert run.returncode == 0, run.stderr
    warnings = [line for line in run.stderr.splitlines() if "not recorded" in line]
    assert len(warnings) == 1 and f"plant.extra ({kind})" in warnings[0], run.stderr
    meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
    assert any(f"plant.extra ({kind})" in w for w in meta["warnings"]), meta["warnings"]
    header = (out / "result.csv").read_text(encoding="utf-8").splitlines()[0]
    assert "plant.extra" not in header and "plant.x_b" in header


# ------------------------------------------------------------------- info / validate
def test_info_and_validate_take_the_model_exchange_plant_by_name(tmp_path: Path,
                                                                  built_fmus3: dict[str, Path]) -> None:
    """``wmr-fmu run`` takes ``fmu = "WmrPlantME"`` by name; before, ``info WmrPlantME`` and
    ``validate WmrPlantME`` said it was "not one of ours"."""
    info = run_cli("info", "WmrPlantME")
    assert info.returncode == 0 and "FMI 3.0 model exchange" in info.stdout, info.stderr
    (tmp_path / "build" / "fmi3").mkdir(parents=True)
    shutil.copy2(built_fmus3["WmrPlantME"], tmp_path / "build" / "fmi3" / "WmrPlantME.fmu")
    valid = run_cli("validate", "--dir", str(tmp_path / "build"), "WmrPlantME")
    assert valid.returncode == 0 and "no problems found" in valid.stdout, valid.stderr


def test_validate_reports_an_fmi_version_run_refuses(tmp_path: Path,
                                                     built_fmus3: dict[str, Path]) -> None:
    """fmiVersion="3.1": ``run`` refuses it, ``validate`` said "no problems found" before."""
    fmu = _rewrite(built_fmus3["WmrPlant"], tmp_path / "v31.fmu",
                   lambda t: t.replace('fmiVersion="3.0"', 'fmiVersion="3.1"'))
    valid = run_cli("validate", str(fmu))
    assert _one_error(valid, "validate") and "fmiVersion 3.1" in valid.stdout, valid.stdout


# ------------------------------------------------------------------- SSP of FMI 3.0 components
def test_an_fmi3_ssp_runs_as_exported_and_says_when_fmi_does_not_apply(tmp_path: Path) -> None:
    """``export-ssp --fmi 3`` then ``run`` of the archive gives the rows of ``run --fmi 3``; with
    ``--fmi 2`` the archive's FMI 3.0 files still run (a file is what it is) — before, without a
    word that ``--fmi 2`` had no effect; now one WARNING line says so."""
    ssp = tmp_path / "upcc3.ssp"
    assert run_cli("export-ssp", "upcc", "--fmi", "3", "-o", str(ssp)).returncode == 0
    direct = run_cli("run", "upcc", "--fmi", "3", "--out", str(tmp_path / "direct"), *RUN)
    assert direct.returncode == 0, direct.stderr
    rows = (tmp_path / "direct" / "result.csv").read_text(encoding="utf-8")
    for fmi in ("3", "2"):
        out = tmp_path / f"ssp{fmi}"
        run = run_cli("run", str(ssp), "--fmi", fmi, "--out", str(out), *RUN)
        assert run.returncode == 0, run.stderr
        assert (out / "result.csv").read_text(encoding="utf-8") == rows
        meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
        assert {i["fmi"] for i in meta["instances"].values()} == {3}
        warnings = [line for line in run.stderr.splitlines() if "has no effect" in line]
        assert len(warnings) == 1 and f"--fmi {fmi} has no effect" in warnings[0], run.stderr


def test_an_fmi3_fmu_without_a_binary_for_this_platform_names_what_it_has(
        tmp_path: Path, built_fmus3: dict[str, Path]) -> None:
    """Before: FMPy's ``Cannot find shared library /tmp/wmr_fmu_fmu_…/binaries/…`` (a temporary
    folder the user never saw, and not what the archive does have)."""
    src = built_fmus3["WmrPlant"]
    moved = tmp_path / "elsewhere.fmu"
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(moved, "w", zipfile.ZIP_DEFLATED) as zo:
        for info in zi.infolist():
            name = re.sub(r"^binaries/[^/]+/", "binaries/aarch64-darwin/", info.filename)
            zo.writestr(name, zi.read(info))
    case = _with_plant(scenario_on("upcc", built_fmus3, tmp_path / "sc"), moved,
                       tmp_path / "case.toml")
    line = _one_error(run_cli("run", str(case), "--out", str(tmp_path / "out"), *RUN))
    assert f"{moved} has no binary for this platform (binaries/" in line, line
    assert "it has binaries for aarch64-darwin)" in line and "/tmp/wmr_fmu_fmu_" not in line, line


def test_solver_steps_survive_the_ssp_round_trip(tmp_path: Path) -> None:
    """``solver_steps = 5`` on the model exchange plant: before, ``export-ssp`` dropped it, so
    ``run`` of the archive integrated with one RK4 step per communication step — other rows,
    without a word; and the SSD declared the plant ``implementation="CoSimulation"``, which an
    SSP host cannot instantiate (WmrPlantME has only a ModelExchange interface)."""
    scenario = _me_scenario(tmp_path)
    ssp = tmp_path / "me.ssp"
    assert run_cli("export-ssp", str(scenario), "-o", str(ssp)).returncode == 0
    with zipfile.ZipFile(ssp) as zf:
        ssd = zf.read("SystemStructure.ssd").decode("utf-8")
    plant = re.search(r'<ssd:Component name="plant"[^>]*>', ssd)
    assert plant and 'implementation="ModelExchange"' in plant.group(0), plant
    assert ssd.count('implementation="CoSimulation"') == 3
    for source, out in ((scenario, "direct"), (ssp, "ssp")):
        run = run_cli("run", str(source), "--out", str(tmp_path / out), "--stop-time", "0.2",
                      "--no-plots", "--no-progress")
        assert run.returncode == 0 and "WARNING" not in run.stderr, run.stderr
    assert ((tmp_path / "ssp" / "result.csv").read_bytes()
            == (tmp_path / "direct" / "result.csv").read_bytes())


@pytest.mark.parametrize("axis", ['"plant.fmi" = [2, 3]', '"plant.solver_steps" = [1, 5]'])
def test_sweeping_an_instance_key_is_refused_before_any_run(tmp_path: Path, axis: str) -> None:
    """``fmi`` and ``solver_steps`` are instance keys: before, the sweep started its cluster and
    every run came back ``invalid`` (``unknown parameter: plant (WmrPlant) has no variable
    'fmi'``); now the sweep file is refused in one line naming the axis."""
    _me_scenario(tmp_path)
    (tmp_path / "sweep.toml").write_text(
        f'name = "keys"\nbase = "upcc_me.toml"\nstop_time = 0.1\nseed = 1\n[grid]\n{axis}\n',
        encoding="utf-8")
    out = tmp_path / "sweep"
    line = _one_error(run_cli("sweep", str(tmp_path / "sweep.toml"), "--out", str(out),
                              "--workers", "1", "--no-progress", timeout=300), "sweep")
    key = axis.split('"')[1]
    assert f"grid.{key}: '{key.split('.')[1]}' is a key of the instance" in line, line
    assert not (out / "runs.csv").exists()


# ------------------------------------------------------------------- the FMU cache
def test_a_cache_entry_whose_binary_was_replaced_by_same_size_bytes_is_extracted_again(
        tmp_path: Path) -> None:
    """The manifest checks each cached file's size: a binary overwritten with as many bytes
    passed it, and every later run failed (``cannot load the binary … wrong ELF class``) until
    the user found and removed the entry. Now the entry is dropped and the FMU extracted again
    (one WARNING line), and the run gives the rows of a run without the cache."""
    env = {"WMR_FMU_CACHE": str(tmp_path / "cache")}
    first = run_cli("run", "upcc", "--out", str(tmp_path / "first"), *RUN, env=env)
    assert first.returncode == 0, first.stderr
    binaries = sorted((tmp_path / "cache").glob("*/binaries/*/*.so"))
    assert binaries, list((tmp_path / "cache").iterdir())
    for so in binaries:
        so.write_bytes(b"\x7fELF" + bytes(so.stat().st_size - 4))
    again = run_cli("run", "upcc", "--out", str(tmp_path / "again"), *RUN, env=env)
    assert again.returncode == 0, again.stderr
    assert again.stderr.count("removing the damaged cache entry") == len(binaries), again.stderr
    assert ((tmp_path / "again" / "result.csv").read_bytes()
            == (tmp_path / "first" / "result.csv").read_bytes())
    clean = run_cli("run", "upcc", "--out", str(tmp_path / "clean"), *RUN, env=env)
    assert clean.returncode == 0 and "damaged" not in clean.stderr, clean.stderr


def test_a_boolean_choice_code_takes_true_and_false_as_its_items(tmp_path: Path) -> None:
    """``phi_d_bounded_code`` (FMI 3.0 Enumeration PhiDBounded: use_phi_d_bounded, false, true):
    ``--set controller.phi_d_bounded_code=true`` reads as a Boolean, which the Enumeration
    refused before (``needs an integer or an item name, got True``) although ``true`` is the
    name of its item; against ``phi_d_bounded`` it is checked like any code."""
    args = ("avsdc-100hz", "--fmi", "3", *RUN)
    ok = run_cli("run", *args, "--out", str(tmp_path / "ok"), "--set",
                 "controller.phi_d_bounded_code=true")
    assert ok.returncode == 0, ok.stderr
    same = run_cli("run", *args, "--out", str(tmp_path / "same"), "--set",
                   "controller.phi_d_bounded_code=2")
    assert same.returncode == 0, same.stderr
    assert ((tmp_path / "ok" / "result.csv").read_bytes()
            == (tmp_path / "same" / "result.csv").read_bytes())
    line = _one_error(run_cli("run", *args, "--out", str(tmp_path / "bad"), "--set",
                              "controller.phi_d_bounded=true", "--set",
                              "controller.phi_d_bounded_code=false"))
    assert "phi_d_bounded_code = False selects 'false'" in line and "disagree" in line, line


def test_an_fmu_whose_own_binary_does_not_load_is_not_blamed_on_the_cache(
        tmp_path: Path, built_fmus: dict[str, Path]) -> None:
    """The cache's repair (above) is for a cached binary that is not the archive's: an archive
    whose binary itself does not load is still one error line, without a cache warning."""
    broken = tmp_path / "WmrPlant.fmu"
    with zipfile.ZipFile(built_fmus["WmrPlant"]) as zi, \
            zipfile.ZipFile(broken, "w", zipfile.ZIP_DEFLATED) as zo:
        for info in zi.infolist():
            data = zi.read(info)
            if info.filename.startswith("binaries/") and info.filename.endswith(".so"):
                data = b"\x7fELF" + bytes(len(data) - 4)
            zo.writestr(info.filename, data)
    case = _with_plant(scenario_on("upcc", built_fmus, tmp_path / "sc"), broken,
                       tmp_path / "case.toml")
    run = run_cli("run", str(case), "--out", str(tmp_path / "out"), *RUN,
                  env={"WMR_FMU_CACHE": str(tmp_path / "cache")})
    assert "cannot load the binary of" in _one_error(run)
