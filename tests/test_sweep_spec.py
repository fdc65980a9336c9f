"""Sweep files, run derivation, metrics and the runs.csv store — no cluster needed."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from sweep_support import upcc_scenario_text

from wmr_fmu.errors import WmrFmuError
from wmr_fmu.model.camera import camera_from_preset
from wmr_fmu.model.settings import nominal_phi
from wmr_fmu.scenario import with_overrides
from wmr_fmu.sweep import load_sweep
from wmr_fmu.sweep.metrics import run_metrics
from wmr_fmu.sweep.store import RunStore, read_runs
from wmr_fmu.sweep.worker import FmuBundle, execute_run, fmu_key


@pytest.fixture()
def base(tmp_path: Path, built_fmus: dict[str, Path]) -> Path:
    p = tmp_path / "base.toml"
    p.write_text(upcc_scenario_text(built_fmus), encoding="utf-8")
    return p


def write_sweep(tmp_path: Path, body: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text('base = "base.toml"\n' + body, encoding="utf-8")
    return p


def test_runs_follow_grid_and_seed_and_are_paired(tmp_path: Path, base: Path) -> None:
    body = '''
samples = 4
seed = 11
[grid]
"controller.alpha" = [5.0, 10.0]
[random]
"estimates.factors_a" = { distribution = "uniform", low = 0.7, high = 1.25, size = 8 }
"estimates.factors_b" = { distribution = "normal", mean = 1.0, std = 0.05, size = 5 }
"camera.noise_seed" = { distribution = "integer", low = 0, high = 1000 }
"camera.noise_std" = { distribution = "loguniform", low = 0.01, high = 1.0 }
'''
    sweep = load_sweep(write_sweep(tmp_path, body))
    assert sweep.size == 8
    runs = [sweep.run(i) for i in range(sweep.size)]
    assert [r.grid_point for r in runs] == [0] * 4 + [1] * 4
    assert [r.values["controller.alpha"] for r in runs] == [5.0] * 4 + [10.0] * 4
    # same sample at both grid points: identical draws (paired comparison)
    for k in range(4):
        a, b = runs[k].values, runs[k + 4].values
        assert {n: v for n, v in a.items() if n != "controller.alpha"} == \
            {n: v for n, v in b.items() if n != "controller.alpha"}
    # different samples differ; a new load gives the same values; another seed does not
    assert runs[0].values["estimates.factors_a_1"] != runs[1].values["estimates.factors_a_1"]
    again = load_sweep(write_sweep(tmp_path, body, "t.toml"))
    assert [again.run(i).values for i in range(8)] == [r.values for r in runs]
    other = load_sweep(write_sweep(tmp_path, body.replace("seed = 11", "seed = 12"), "u.toml"))
    assert other.run(0).values != runs[0].values
    for r in runs:
        assert 0.7 <= r.values["estimates.factors_a_3"] <= 1.25
        assert 0 <= r.values["camera.noise_seed"] <= 1000
        assert 0.01 <= r.values["camera.noise_std"] <= 1.0
    # the derived scenario carries the per-element initial estimates of the nominal camera
    pa, _ = nominal_phi(camera_from_preset("upcc"), 0.3)
    params = runs[5].scenario.instances["controller"].parameters
    for i in range(8):
        assert params[f"phi_a_initial_{i + 1}"] == pytest.approx(
            pa[i] * runs[5].values[f"estimates.factors_a_{i + 1}"], rel=1e-12)
        lo, hi = sorted((0.6 * pa[i], 1.3 * pa[i]))
        assert params[f"phi_a_lower_{i + 1}"] == pytest.approx(lo)
        assert params[f"phi_a_upper_{i + 1}"] == pytest.approx(hi)
    assert params["alpha"] == 10.0
    assert runs[5].scenario.instances["camera"].parameters["noise_seed"] == \
        runs[5].values["camera.noise_seed"]


def test_camera_tilt_derives_estimates_from_each_runs_camera(tmp_path: Path, base: Path) -> None:
    body = '''
samples = 1
seed = 3
[grid]
"camera.tilt_deg" = [0.0, 18.0, 30.0]
[random]
"camera.yaw" = { distribution = "normal", mean = 0.0, std = 0.05, perturbation = true }
[estimates]
low_factor = 0.5
'''
    sweep = load_sweep(write_sweep(tmp_path, body))
    r0, r18, r30 = (sweep.run(i) for i in range(3))
    cam = r18.scenario.instances["camera"].parameters
    assert cam["preset"] == "custom"
    assert cam["roll"] == pytest.approx(math.pi - math.radians(18.0))
    # the true camera is perturbed in yaw, the nominal one (estimates) is not
    assert cam["yaw"] == pytest.approx(r18.values["camera.yaw"])
    pa, _ = nominal_phi(camera_from_preset("upcc"), 0.3)  # tilt 18° = UPCC, yaw 0
    ctrl = r18.scenario.instances["controller"].parameters
    assert [ctrl[f"phi_a_initial_{i}"] for i in range(1, 9)] == pytest.approx(0.8 * pa)
    lo = [min(0.5 * x, 1.3 * x) for x in pa]
    assert [ctrl[f"phi_a_lower_{i}"] for i in range(1, 9)] == pytest.approx(lo)
    pcc_a, _ = nominal_phi(camera_from_preset("pcc"), 0.3)
    c0 = r0.scenario.instances["controller"].parameters
    assert [c0[f"phi_a_initial_{i}"] for i in range(1, 9)] == pytest.approx(0.8 * pcc_a)
    c30 = r30.scenario.instances["controller"].parameters
    assert c30["phi_b_initial_2"] != pytest.approx(ctrl["phi_b_initial_2"])


def test_a_camera_chosen_by_preset_code_is_the_nominal_camera(tmp_path: Path,
                                                              built_fmus: dict[str, Path]) -> None:
    """A base camera given as ``preset_code = 2`` (the UPCC, no ``preset``): before, the sweep
    read only ``preset`` (default pcc), so an ``[estimates]`` sweep derived every run's
    estimates from the PCC while the FMU ran the UPCC (ok, silently wrong), and a camera axis
    set ``preset = "custom"`` beside ``preset_code = 2``, which every run then refused."""
    text = upcc_scenario_text(built_fmus)
    assert 'preset = "upcc"' in text
    (tmp_path / "base.toml").write_text(text.replace('preset = "upcc"', "preset_code = 2"),
                                        encoding="utf-8")
    upcc_a, _ = nominal_phi(camera_from_preset("upcc"), 0.3)
    sweep = load_sweep(write_sweep(tmp_path, 'samples = 1\nseed = 1\n[grid]\n'
                                   '"controller.alpha" = [10.0]\n[estimates]\nlow_factor = 0.6\n'))
    ctrl = sweep.run(0).scenario.instances["controller"].parameters
    assert [ctrl[f"phi_a_initial_{i}"] for i in range(1, 9)] == pytest.approx(0.8 * upcc_a)
    tilt = load_sweep(write_sweep(tmp_path, 'samples = 1\nseed = 1\n[grid]\n'
                                  '"camera.tilt_deg" = [18.0]\n', "t.toml")).run(0)
    cam = tilt.scenario.instances["camera"].parameters
    assert (cam["preset"], cam["preset_code"]) == ("custom", 0)
    assert cam["roll"] == pytest.approx(math.pi - math.radians(18.0))
    # a grid code that disagrees with the base's String is refused naming both, as the FMU does
    (tmp_path / "base.toml").write_text(text, encoding="utf-8")
    with pytest.raises(WmrFmuError, match=r"camera: preset = 'upcc' and preset_code = 1 \('pcc'\) "
                                          "disagree"):
        load_sweep(write_sweep(tmp_path, 'samples = 1\nseed = 1\n[grid]\n'
                               '"camera.preset_code" = [1]\n[estimates]\n', "u.toml"))


def test_an_fmi3_camera_chosen_by_item_name_is_the_nominal_camera(tmp_path: Path) -> None:
    """``fmi = 3`` with ``preset_code = "upcc"`` (an Enumeration item name, as ``wmr-fmu run``
    takes it): the ``[estimates]`` of every run come from the UPCC (before the sweep read only
    ``preset``; with the code it refused the name: must be an integer)."""
    text = (Path(__file__).parent.parent / "scenarios" / "upcc.toml").read_text(encoding="utf-8")
    for old, new in (('preset = "upcc"', 'preset_code = "upcc"'),
                     ('reference = "upcc"', 'reference = "upcc"\nfmi = 3')):
        assert old in text
        text = text.replace(old, new, 1)
    (tmp_path / "base.toml").write_text(text, encoding="utf-8")
    upcc_a, _ = nominal_phi(camera_from_preset("upcc"), 0.3)
    run = load_sweep(write_sweep(tmp_path, 'samples = 1\nseed = 1\n[grid]\n"camera.tilt_deg" = '
                                 '[18.0]\n[estimates]\nlow_factor = 0.6\n')).run(0)
    ctrl = run.scenario.instances["controller"].parameters
    assert [ctrl[f"phi_a_initial_{i}"] for i in range(1, 9)] == pytest.approx(0.8 * upcc_a)
    cam = run.scenario.instances["camera"].parameters
    assert (cam["preset"], cam["preset_code"]) == ("custom", 0)


def test_frame_rate_latency_and_noise_axes(tmp_path: Path, base: Path) -> None:
    from fractions import Fraction

    body = ('seed = 2\nsamples = 1\n[grid]\n"camera.step" = ["1/30", 0.01]\n'
            '"camera.latency_frames" = [0, 2]\n[random]\n'
            '"camera.noise_std" = { distribution = "uniform", low = 0.1, high = 0.5 }\n')
    sweep = load_sweep(write_sweep(tmp_path, body))
    assert sweep.size == 4
    r = sweep.run(1)
    cam = r.scenario.instances["camera"]
    assert cam.step == Fraction(1, 30) and cam.parameters["latency_frames"] == 2
    assert 0.1 <= cam.parameters["noise_std"] <= 0.5
    assert sweep.run(2).scenario.instances["camera"].step == Fraction(1, 100)


@pytest.mark.parametrize(("body", "message"), [
    ('samples = 2\n', "seed: missing"),
    ('seed = 1\nsamples = 0\n', "samples: must be > 0"),
    ('seed = 1\nspeed = 3\n', "speed: unknown key"),
    ('seed = 1\n[grid]\n"nosuch.alpha" = [1.0]\n', "grid.nosuch.alpha: unknown instance"),
    ('seed = 1\n[grid]\n"controller.alpha" = []\n', "non-empty array"),
    ('seed = 1\n[random]\n"controller.alpha" = { distribution = "gamma" }\n',
     "random.controller.alpha.distribution: must be one of"),
    ('seed = 1\n[random]\n"controller.alpha" = { distribution = "uniform", low = 1.0 }\n',
     "random.controller.alpha.high: missing"),
    ('seed = 1\n[random]\n"estimates.factors_a" = { distribution = "uniform", low = 0.7, '
     'high = 1.2, size = 5 }\n', "has 8 elements"),
    ('seed = 1\n[run]\ntimeout = -1\n', "run.timeout: must be > 0"),
])
def test_bad_sweep_files_name_file_and_item(tmp_path: Path, base: Path, body: str,
                                             message: str) -> None:
    path = write_sweep(tmp_path, body)
    with pytest.raises(WmrFmuError, match=message) as info:
        load_sweep(path)
    assert str(path) in str(info.value)
    assert "\n" not in str(info.value)


def test_estimates_outside_the_bounds_make_an_invalid_run_not_a_crash(tmp_path: Path,
                                                                      base: Path) -> None:
    body = ('seed = 1\nsamples = 2\n[random]\n"estimates.factor" = { distribution = "uniform", '
            'low = 1.4, high = 1.5 }\n')
    sweep = load_sweep(write_sweep(tmp_path, body))
    run = sweep.run(1)
    assert run.scenario is None and "phi_a" in run.error


def test_metrics_of_a_synthetic_series() -> None:
    t = np.linspace(0.0, 10.0, 1001)
    err = 50.0 * np.exp(-t)
    err[600] = 1.5  # a late excursion above 1 px at t = 6 s (it first drops below at 3.92 s)
    series = {"time": t, "c.image_error_norm": err, "c.v_cmd": np.sin(t) * 2.0,
              "c.omega_cmd": -3.0 * np.ones_like(t), "c.projection_active": (t > 9.0) * 1.0,
              "cam.visible": np.ones_like(t)}
    m = run_metrics(series, "c", "cam", window=5.0, settle_threshold=1.0)
    assert m["final_error_px"] == pytest.approx(50.0 * math.exp(-10.0))
    w = err[t >= 5.0 - 1e-12]
    assert m["rms_error_window_px"] == pytest.approx(float(np.sqrt(np.mean(w ** 2))))
    assert m["metrics_window_s"] == 5.0
    assert m["settling_time_s"] == pytest.approx(t[601])
    assert m["peak_v_cmd"] == pytest.approx(2.0, rel=1e-3)
    assert m["peak_omega_cmd"] == 3.0
    assert math.isnan(m["peak_force_cmd"])
    assert m["projection_active"] is True
    assert m["visible_fraction"] == 1.0
    short = {k: v[:201] for k, v in series.items()}  # a 2 s run: window = its last second
    ms = run_metrics(short, "c", "cam", window=5.0, settle_threshold=1.0)
    assert ms["metrics_window_s"] == pytest.approx(1.0)
    assert math.isnan(ms["settling_time_s"])  # still above 1 px at t = 2 s
    assert ms["projection_active"] is False


def test_store_drops_a_torn_last_line_and_refuses_another_sweep(tmp_path: Path) -> None:
    cols = ["index", "status", "x"]
    meta = {"fingerprint": "abc", "columns": cols}
    store = RunStore(tmp_path, cols, meta, resume=False)
    store.append({"index": 0, "status": "ok", "x": 0.1})
    store.append({"index": 1, "status": "ok", "x": 0.2})
    store.close()
    with open(tmp_path / "runs.csv", "a", encoding="utf-8") as f:
        f.write("2,ok,0.3")  # killed while writing: no newline
    with pytest.raises(WmrFmuError, match="--resume"):
        RunStore(tmp_path, cols, meta, resume=False)
    with pytest.raises(WmrFmuError, match="different sweep"):
        RunStore(tmp_path, cols, {"fingerprint": "xyz", "columns": cols}, resume=True)
    again = RunStore(tmp_path, cols, meta, resume=True)
    assert sorted(again.done) == [0, 1]
    again.append({"index": 2, "status": "ok", "x": 0.3})
    again.close()
    _, rows = read_runs(tmp_path)
    assert [(r["index"], r["x"]) for r in rows] == [(0, 0.1), (1, 0.2), (2, 0.3)]



def test_execute_run_ok_diverged_and_timeout_in_process(tmp_path: Path, base: Path,
                                                         built_fmus: dict[str, Path]) -> None:
    """The run guard: a run whose image error passes the divergence bound and a run past its
    wall-clock timeout are stopped cleanly (instances freed) and recorded with their status."""
    from dataclasses import replace

    sweep = load_sweep(write_sweep(tmp_path, 'seed = 1\nsamples = 1\n[estimates]\n'))
    bundle = FmuBundle({})
    keys = {}
    for path in built_fmus.values():
        data = path.read_bytes()
        keys[str(path)] = fmu_key(path.stem, data)
        bundle.fmus[keys[str(path)]] = data
    bundle.setup()
    try:
        def named(run):
            inst = {n: replace(s, fmu=keys[s.fmu]) for n, s in run.scenario.instances.items()}
            return replace(run, scenario=replace(run.scenario, instances=inst))

        ok = execute_run(named(sweep.run(0)), sweep.limits, bundle, True)
        assert ok.status == "ok", ok.message
        assert ok.metrics["simulated_until_s"] == pytest.approx(1.0)
        assert ok.metrics["final_error_px"] < ok.metrics["max_error_px"]
        assert ok.series_csv is not None
        # the initial error is 57.7 px: a 40 px bound stops the run at its first output
        bad = execute_run(named(sweep.run(0)), replace(sweep.limits, divergence_bound=40.0),
                          bundle, False)
        assert bad.status == "diverged", bad.message
        assert "exceeds the divergence bound 40 px at t = 0 s" in bad.message
        assert bad.metrics["simulated_until_s"] == 0.0
        # a 60 s run (~15 s of wall clock) stopped by a 1 s timeout, well after initialisation
        long_run = named(sweep.run(0))
        long_run = replace(long_run, scenario=with_overrides(long_run.scenario, stop_time=60.0))
        slow = execute_run(long_run, replace(sweep.limits, timeout=1.0), bundle,
                           False)
        assert slow.status == "timeout", slow.message
        assert "wall-clock timeout: stopped after 1 s" in slow.message
        assert 0.0 < slow.metrics["simulated_until_s"] < 60.0
        assert 0.9 < slow.wall_time_s < 10.0
        assert len(bundle.loaded) == len({keys[s.fmu] for s in sweep.base.instances.values()})
    finally:
        bundle.teardown()
