"""Paper fidelity (issue 15): the AVSDC at the printed gains, and the sampled-data reference.

- The shipped tlc/tcc run the printed Φ_b = 1e4 with actuator limits and the ``fused`` ẏ
  estimator (and φ̂_d projected), through the real FMUs, and converge to within 0.1 px of the
  unlimited continuous reference after 1.5 s (measured 0.037 / 0.044 px, docs/fidelity.md).
- The sampled AVSDC approaches the continuous one (with the same limits and φ̂_d box) as the
  controller step shrinks: 0.049 px at 0.2 ms, 0.0052 px at 0.05 ms over [0.05, 0.1] s (9.3×).
- ``wmr-fmu reference NAME --sampled`` is the co-simulation's loop without FMI: the derived
  Gauss–Seidel master adds nothing to it (measured 0 px on pcc/upcc, goal ≤ 1e-6 px).
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from wmr_fmu.master import run_scenario
from wmr_fmu.master.recorder import read_result_csv
from wmr_fmu.model.avsdc import AvsdcController, AvsdcGains, FusedImageVelocityEstimator
from wmr_fmu.model.projection import ParameterBox
from wmr_fmu.model.robot import RobotParameters
from wmr_fmu.reference import get_scenario, simulate
from wmr_fmu.sampled import simulate_sampled
from wmr_fmu.scenario import load_scenario, with_overrides, with_steps

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def cosim(name: str, stop: float, out: Path, fmus: dict[str, Path],
          sets: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    sc = with_overrides(load_scenario(SCENARIOS / f"{name}.toml"), list(sets), stop_time=stop)
    result = run_scenario(sc, out, progress=False, resolve_fmu=fmus.__getitem__)
    names, data = read_result_csv(result.csv_path)
    return {n: data[:, i] for i, n in enumerate(names)}


def image_distance(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> np.ndarray:
    n = min(len(a["camera.u"]), len(b["camera.u"]))
    return np.hypot(a["camera.u"][:n] - b["camera.u"][:n], a["camera.v"][:n] - b["camera.v"][:n])


@pytest.mark.parametrize("name", ["tlc", "tcc"])
def test_avsdc_at_the_printed_gains_converges_with_actuator_limits(
        name: str, built_fmus: dict[str, Path], tmp_path: Path) -> None:
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    ctl, plant = sc.instances["controller"].parameters, sc.instances["plant"].parameters
    assert ctl["adaptation_gain_b"] == 1e4 and ctl["adaptation_gain_a"] == 1e4  # as printed
    assert ctl["beta_y"] == 10.0 and ctl["adaptation_gain_d"] == 1e3
    assert ctl["velocity_estimator"] == "fused" and sc.instances["camera"].step == Fraction(1, 100)
    f_max, t_max = float(plant["max_force"]), float(plant["max_torque"])
    stop = 2.0
    cols = cosim(name, stop, tmp_path, built_fmus)
    ref = simulate(get_scenario(name), stop_time=stop)  # the paper's law, unlimited, continuous
    assert ref.status == "ok"
    t = cols["time"]
    late = t >= 1.5 - 1e-9
    error = cols["controller.image_error_norm"]
    assert error[0] > 40.0 and np.max(error[late]) < 0.2  # converged: 49-58 px down to ~0.05
    far = image_distance(cols, ref.columns)
    print(f"{name}: |y - y_ref| over [1.5, 2] s: max {far[late].max():.4f} px")
    assert np.max(far[late]) < 0.1
    # the limits matter: the law asks far more than the motors give ...
    assert np.max(np.abs(cols["controller.force_cmd"])) > 100 * f_max
    # ... and the robot's acceleration never exceeds what the limits allow (|dv/dt| ≤ (F + f + m a ω²)/m)
    dv = np.abs(np.diff(cols["plant.v"])) / np.diff(t)
    omega = np.max(np.abs(cols["plant.omega"]))
    assert np.max(dv) <= (f_max + 3.0 + 0.5 * omega**2) / 10.0 * 1.01
    dw = np.abs(np.diff(cols["plant.omega"])) / np.diff(t)
    assert np.max(dw) <= (t_max + 3.0 + 0.5 * omega * np.max(np.abs(cols["plant.v"]))) / 0.525 * 1.01
    # φ̂_d stays in its box (projected, beyond the paper) and moves
    for i in range(1, 6):
        est = cols[f"controller.phi_d_{i}"]
        assert ctl[f"phi_d_lower_{i}"] <= est.min() and est.max() <= ctl[f"phi_d_upper_{i}"]
    assert np.ptp(cols["controller.phi_d_1"]) > 0.0
    # the monolithic sampled-data loop is the same system: the master adds nothing
    sampled = simulate_sampled(with_overrides(sc, stop_time=stop))
    assert sampled.status == "ok"
    assert np.max(image_distance(cols, sampled.columns)) <= 1e-9


def test_sampled_avsdc_approaches_the_continuous_one_as_the_step_shrinks() -> None:
    stop = 0.1
    d0 = RobotParameters().phi_d_values()
    box_d = ParameterBox(tuple(0.6 * x for x in d0), tuple(1.3 * x for x in d0), name="phi_d")
    # the continuous loop with the scenario's limits and φ̂_d box: the limit of the sampled one
    ref = simulate(replace(get_scenario("tlc"), max_force=300.0, max_torque=30.0, phi_d_box=box_d),
                   stop_time=stop, rtol=1e-8, atol=1e-8)
    assert ref.status == "ok"
    far = {}
    for h in ("0.0002", "0.00005"):
        sc = with_steps(load_scenario(SCENARIOS / "tlc.toml"),
                        {"camera": h, "controller": h, "trajectory": h, "plant": str(float(h) / 2)})
        sc = with_overrides(sc, [f"controller.frame_period={float(h)!r}"], stop_time=stop)
        r = simulate_sampled(sc)
        assert r.status == "ok"
        d = image_distance(r.columns, ref.columns)
        far[h] = float(np.max(d[r.time >= 0.05 - 1e-9]))
    print(f"sampled vs continuous AVSDC (limits, fused ẏ, frames at the controller rate): "
          f"{far['0.0002']:.4g} px at 0.2 ms, {far['0.00005']:.4g} px at 0.05 ms "
          f"(ratio {far['0.0002'] / far['0.00005']:.1f})")
    assert far["0.0002"] < 1.0
    assert far["0.00005"] <= far["0.0002"] / 4.0


@pytest.mark.parametrize("name", ["pcc", "upcc"])
def test_the_master_adds_nothing_to_the_sampled_loop(
        name: str, built_fmus: dict[str, Path], tmp_path: Path) -> None:
    stop = 2.0
    out = tmp_path / "sampled"
    proc = subprocess.run(
        [sys.executable, "-m", "wmr_fmu.cli", "reference", name, "--sampled", "--out", str(out),
         "--stop-time", str(stop)], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    names, data = read_result_csv(out / "result.csv")
    sampled = {n: data[:, i] for i, n in enumerate(names)}
    gauss_seidel = cosim(name, stop, tmp_path / "gs", built_fmus)
    assert len(sampled["time"]) == len(gauss_seidel["time"]) == 201
    d = image_distance(sampled, gauss_seidel)
    print(f"{name}: sampled reference vs co-simulation (derived Gauss–Seidel): max {d.max():.3g} px")
    assert d.max() <= 1e-6
    # the sampled reference is not the continuous one: sampling is physics (≈ 0.2-0.3 px)
    ref = simulate(get_scenario(name), stop_time=stop)
    assert image_distance(sampled, ref.columns)[sampled["time"] >= 0.5].max() > 0.05


def test_sampled_reference_cli_refuses_what_it_does_not_model(tmp_path: Path) -> None:
    text = (SCENARIOS / "upcc.toml").read_text()
    odd = tmp_path / "odd.toml"
    odd.write_text(text.replace('"controller.omega_cmd -> plant.omega_cmd",', ""))
    cases = [
        (["reference", str(odd), "--sampled"], "connections: not the paper's loop"),
        (["reference", "upcc", "--plant-refine", "2"], "--plant-refine needs --sampled"),
        (["reference", "upcc", "--sampled", "--plant-refine", "0"], "--plant-refine must be >= 1"),
    ]
    for args, message in cases:
        proc = subprocess.run([sys.executable, "-m", "wmr_fmu.cli", *args, "--out",
                               str(tmp_path / "out")], capture_output=True, text=True, check=False)
        assert proc.returncode == 2, (args, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], (args, proc.stderr)
    assert not (tmp_path / "out").exists()


def test_fused_estimator_ignores_the_adapting_estimates_and_learns_a_bias() -> None:
    est = get_scenario("tlc").resolved_estimates()
    f = FusedImageVelocityEstimator(0.01, est.phi_a_initial, est.phi_b_initial)
    y, theta, v, w = (300.0, 320.0), 0.1, 0.5, 0.2
    far_a = [x * 1.2 for x in est.phi_a_initial]
    assert f.peek(y, theta, v, w, far_a, est.phi_b_initial, 0.1, 0.1) == \
        f.peek(y, theta, v, w, est.phi_a_initial, est.phi_b_initial, 0.1, 0.1)
    y0, yd0, frame = f.peek(y, theta, v, w, far_a, est.phi_b_initial, 0.1, 0.1)
    f.commit(y0, yd0, frame)
    for _ in range(50):  # 10 ms of dead-reckoning at 5 kHz
        f.advance(0.0002)
    predicted = f.y_est
    # the next frame is 1 px off the prediction in u: the bias takes half of that per frame
    _, yd1, frame = f.peek((predicted[0] + 1.0, predicted[1]), theta, v, w, far_a,
                           est.phi_b_initial, 0.1, 0.1)
    assert frame
    f.commit((predicted[0] + 1.0, predicted[1]), yd1, frame)
    assert f.bias == pytest.approx((0.5 / 0.01, 0.0))
    law = AvsdcController(AvsdcGains(), est.box_a, est.box_b, est.phi_a_initial,
                          est.phi_b_initial, est.phi_d_initial, velocity_estimator="fused",
                          frame_period=0.01)
    state = law.get_state()
    assert len(state) == 37
    law.set_state(state)
    assert law.get_state() == state
