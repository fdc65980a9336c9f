"""The monolithic reference: every paper scenario converges as the paper claims."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wmr_fmu.reference import REFERENCE_SCENARIOS, get_scenario, simulate, summarize, write_result


@pytest.fixture(scope="module")
def results():
    return {name: simulate(get_scenario(name), stop_time=6.0)
            for name in ("pcc", "upcc", "tlc", "tcc")}


@pytest.mark.parametrize("name,deadline", [("pcc", 2.5), ("upcc", 2.5), ("tlc", 1.5), ("tcc", 1.5)])
def test_paper_scenario_converges(results, name: str, deadline: float) -> None:
    r = results[name]
    assert r.status == "ok"
    err = r.image_error_norm()
    assert err[0] > 20.0  # starts far from the trajectory
    after = r.time >= deadline
    assert np.all(err[after] < 1.0), f"{name}: max error after {deadline} s = {err[after].max()}"
    assert err[-1] < 0.05


@pytest.mark.parametrize("name", ["pcc", "upcc", "tlc", "tcc"])
def test_projection_keeps_estimates_inside_bounds(results, name: str) -> None:
    r = results[name]
    est = r.scenario.resolved_estimates()
    pa = np.column_stack([r.columns[f"controller.phi_a_{i}"] for i in range(1, 9)])
    pb = np.column_stack([r.columns[f"controller.phi_b_{i}"] for i in range(1, 6)])
    tol = 1e-6
    for row in pa:
        assert est.box_a.contains(row, tol * np.max(np.abs(est.box_a.upper)))
    for row in pb:
        assert est.box_b.contains(row, tol * np.max(np.abs(est.box_b.upper)))


def test_avsdc_tracks_despite_disturbance(results) -> None:
    """TCC has the disturbance (58) and still converges, in about 1 s as the paper says."""
    s = summarize(results["tcc"])
    assert s["settling_time_1px"] is not None and s["settling_time_1px"] < 1.5
    assert results["tcc"].scenario.disturbance_amplitude == 3.0


def test_printed_gain_diverges_cleanly() -> None:
    """UPCC with the printed Φ_b = 1e4 turns N̂ singular within ~10 ms: reported, data kept."""
    r = simulate(get_scenario("upcc-printed"))
    assert r.status == "diverged"
    assert "singular" in r.message
    assert 0.0 < r.time[-1] < 0.05
    assert len(r.time) > 5
    for col in r.columns.values():
        assert np.all(np.isfinite(col))


def test_cli_writes_csv_and_summary(tmp_path: Path) -> None:
    out = tmp_path / "r"
    proc = subprocess.run(
        [sys.executable, "-m", "wmr_fmu.cli", "reference", "tcc", "--out", str(out),
         "--stop-time", "2"],
        capture_output=True, text=True, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    with open(out / "result.csv", newline="") as fh:
        header = next(csv.reader(fh))
        rows = list(csv.reader(fh))
    assert header[0] == "time"
    for name in ("camera.u", "camera.v", "trajectory.u_d", "plant.theta", "controller.force_cmd"):
        assert name in header
    assert len(rows) == 201
    assert (out / "result.csv").read_text().startswith('"time","camera.u"')
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["image_error_norm_at"]) == {"1", "2.5", "5", "10"}
    assert summary["image_error_norm_at"]["10"] is None  # run stopped at 2 s
    assert summary["settling_time_1px"] < 1.5
    assert summary["peak_commands"]["controller.force_cmd"] > 0


def test_cli_rejects_unknown_scenario_in_one_line(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "wmr_fmu.cli", "reference", "nope", "--out", str(tmp_path)],
        capture_output=True, text=True, check=False,
    )
    assert proc.returncode == 2
    assert "nope" in proc.stderr and "Traceback" not in proc.stderr


def test_write_result_is_complete(tmp_path: Path) -> None:
    r = simulate(REFERENCE_SCENARIOS["pcc"], stop_time=0.5)
    summary = write_result(r, tmp_path)
    assert summary["status"] == "ok"
    assert not list(tmp_path.glob("*.tmp"))
    data = np.genfromtxt(tmp_path / "result.csv", delimiter=",", names=True)
    assert len(data) == 51
