"""The shipped scenarios end to end on the real FMUs (shortened), asserting on the physics."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from wmr_fmu.cli import main as cli_main
from wmr_fmu.master import SimulationFailedError, run_scenario
from wmr_fmu.master.recorder import read_result_csv
from wmr_fmu.scenario import load_scenario, with_overrides

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def run(name: str, stop: float, out: Path, fmus: dict[str, Path],
        sets: tuple[str, ...] = ()) -> tuple[dict[str, np.ndarray], dict]:
    sc = with_overrides(load_scenario(SCENARIOS / f"{name}.toml"), list(sets), stop_time=stop)
    result = run_scenario(sc, out, progress=False, resolve_fmu=fmus.__getitem__)
    names, data = read_result_csv(result.csv_path)
    return {n: data[:, i] for i, n in enumerate(names)}, result.meta


def settling_time(cols: dict[str, np.ndarray], threshold: float = 1.0) -> float | None:
    e, t = cols["controller.image_error_norm"], cols["time"]
    above = np.nonzero(e >= threshold)[0]
    if len(above) == 0:
        return 0.0
    return None if above[-1] + 1 >= len(t) else float(t[above[-1] + 1])


def test_pcc_converges_like_the_paper(built_fmus: dict[str, Path], tmp_path: Path) -> None:
    cols, meta = run("pcc", 3.0, tmp_path, built_fmus)
    e = cols["controller.image_error_norm"]
    assert e[0] > 30  # starts ~37 px away
    settle = settling_time(cols)
    assert settle is not None and settle <= 2.5  # paper: about 2.5 s
    assert e[-1] < 0.1
    # feed-through instances in dependency order, then the state-only ones
    assert meta["order"] == ["camera", "controller", "plant", "trajectory"]
    steps = {n: i["steps_done"] for n, i in meta["instances"].items()}
    assert steps == {"plant": 600, "camera": 300, "trajectory": 300, "controller": 300}


def test_upcc_via_cli_writes_csv_meta_and_plots(built_fmus: dict[str, Path], tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    from wmr_fmu import fmubuild

    monkeypatch.setattr(fmubuild, "ensure_built", lambda name, out=None: built_fmus[name])
    out = tmp_path / "upcc"
    assert cli_main(["run", "upcc", "--out", str(out), "--stop-time", "2", "--no-progress"]) == 0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "ok" and meta["scenario"]["name"] == "upcc"
    names, data = read_result_csv(out / "result.csv")
    cols = {n: data[:, i] for i, n in enumerate(names)}
    assert names[0] == "time" and "camera.u" in names and "controller.phi_b_5" in names
    settle = settling_time(cols)
    assert settle is not None and settle < 1.5
    # adaptation is active: the φ̂_a estimates move (φ̂_b hardly: Φ_b = 1e8 means Φ_b⁻¹ = 1e-8)
    moved = max(np.ptp(cols[f"controller.phi_a_{i}"]) for i in range(1, 9))
    assert moved > 1e-3  # small: with uniform 0.8 estimates there is little to adapt
    for png in ("image_error", "image_trajectory", "commands", "estimates", "floor_path"):
        assert (out / f"{png}.png").stat().st_size > 10_000, png
    assert not (out / "image_velocity_error.png").exists()  # AVSKC has no ẏ estimate
    from wmr_fmu.plots import RunData

    # the plotted image point is the camera's, not the plant's linear velocity "v"
    data_for_plots = RunData(out)
    assert (data_for_plots.get("v") == cols["camera.v"]).all()
    assert data_for_plots.label("v") == "camera.v"


def test_baseline_differs_only_in_the_controller_line(built_fmus: dict[str, Path],
                                                      tmp_path: Path) -> None:
    a = tomllib.loads((SCENARIOS / "upcc.toml").read_text())
    b = tomllib.loads((SCENARIOS / "upcc-baseline.toml").read_text())
    assert a["instances"]["controller"].pop("fmu") == "AvskcController"
    assert b["instances"]["controller"].pop("fmu") == "BaselineController"
    for key in ("name", "description", "reference"):
        a.pop(key, None)
        b.pop(key, None)
    assert a == b
    cols, _ = run("upcc-baseline", 2.0, tmp_path, built_fmus)
    # estimates frozen; with the paper's uniform 0.8 estimates it still tracks (degenerate)
    assert np.ptp(cols["controller.phi_b_5"]) == 0.0 and np.ptp(cols["controller.phi_a_2"]) == 0.0
    assert cols["controller.image_error_norm"][-1] < 1.0


def test_avskc_on_lagging_actuator_tracks_worse(built_fmus: dict[str, Path],
                                                tmp_path: Path) -> None:
    lag, _ = run("avskc-on-dynamics", 3.0, tmp_path / "lag", built_fmus)
    ideal, _ = run("upcc", 3.0, tmp_path / "ideal", built_fmus)
    # the robot does not follow the commands instantly: v lags v_cmd and is limited
    assert np.max(np.abs(lag["plant.v"] - lag["controller.v_cmd"])) > 0.2
    assert np.max(np.abs(lag["plant.v"])) <= 0.5 + 1e-9
    t = lag["time"]
    late = t >= 2.0
    assert (np.max(lag["controller.image_error_norm"][late])
            > 5 * np.max(ideal["controller.image_error_norm"][late]))


def test_printed_gain_fails_physically(built_fmus: dict[str, Path], tmp_path: Path) -> None:
    bad, _ = run("upcc-printed", 0.5, tmp_path / "bad", built_fmus)
    good, _ = run("upcc", 0.5, tmp_path / "good", built_fmus)
    assert np.max(np.abs(good["controller.v_cmd"])) < 10.0
    assert np.max(np.abs(bad["controller.v_cmd"])) > 100.0  # commands of order 10^3 m/s


def test_avsdc_at_a_realistic_rate(built_fmus: dict[str, Path], tmp_path: Path) -> None:
    cols, meta = run("avsdc-100hz", 2.0, tmp_path / "ok", built_fmus)
    assert meta["instances"]["controller"]["step"] == 0.01
    settle = settling_time(cols)
    assert settle is not None and settle < 1.5
    assert "controller.image_velocity_u" in cols
    from wmr_fmu.plots import make_plots

    written = {p.name for p in make_plots(tmp_path / "ok")}
    assert {"image_velocity_error.png", "commands.png", "estimates.png"} <= written
    # the paper's beta_y = 10 at 100 Hz blows up; the plant FMU reports it and the run stops
    with pytest.raises(SimulationFailedError) as info:
        run("avsdc-100hz", 2.0, tmp_path / "bad", built_fmus, ("controller.beta_y=10",))
    meta = info.value.meta
    assert meta["status"] == "failed" and meta["failure"]["time"] < 0.5
    _, data = read_result_csv(tmp_path / "bad" / "result.csv")
    assert len(data) >= 1 and data[-1, 0] <= meta["failure"]["time"] + 1e-12
