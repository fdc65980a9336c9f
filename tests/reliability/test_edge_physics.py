"""Edge physics, each through the real FMUs and showing the documented behaviour:

* the feature point leaves the image: ``visible`` false, ``u``, ``v`` held at the last visible
  frame, the controller holds its last command and freezes adaptation (docs/fmus.md "Visibility");
* the camera nearly edge-on to the floor: finite outputs, points at or behind the image plane or
  projected far outside the image are not visible — never NaN/inf;
* estimates pinned at their bounds: the projection (36)–(37) keeps every estimate inside its box,
  ``projection_active`` says so;
* a near-singular estimated interaction matrix: just outside the singular tolerance the command
  is finite (large); at or inside it the controller returns fmi2Error naming the singular matrix,
  never inf/NaN (docs/math.md); the printed Φ_b = 1e4 (upcc-printed) gives commands of ~10³ m/s;
* actuator saturation: with velocity limits the plant never exceeds them while the commands do.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import FMI_ERROR, FMI_OK, FMI_WARNING

from wmr_fmu.master import run_scenario
from wmr_fmu.master.recorder import read_result_csv
from wmr_fmu.scenario import load_scenario, with_overrides

from .support import SCENARIOS, count


def _run(name: str, tmp_path: Path, stop: str, sets: list[str] | None = None) -> dict[str, np.ndarray]:
    scenario = with_overrides(load_scenario(SCENARIOS / f"{name}.toml"), sets or [], stop)
    result = run_scenario(scenario, tmp_path / name, progress=False)
    assert result.meta["status"] == "ok"
    names, data = read_result_csv(result.csv_path)
    assert np.isfinite(data).all()
    return {n: data[:, i] for i, n in enumerate(names)}


def test_feature_point_leaving_the_image(tmp_path: Path) -> None:
    # desired point far outside the 600 × 600 image: the controller drives the point to the edge,
    # where it leaves and re-enters the image again and again
    s = _run("upcc", tmp_path, "3", ["trajectory.center_u=1500.0"])
    visible = s["camera.visible"]
    assert visible[0] == 1 and (visible == 0).any()
    stretches = []
    k = 0
    while k < len(visible):
        if visible[k] == 0:
            e = k
            while e < len(visible) and visible[e] == 0:
                e += 1
            stretches.append((k, e))
            k = e
        else:
            k += 1
    held_rows = 0
    for k, e in stretches:
        # u, v: the last visible frame's; the command computed at the last visible point is held;
        # the estimates stop moving (no adaptation on a missing measurement)
        assert (s["camera.u"][k:e] == s["camera.u"][k - 1]).all()
        assert (s["camera.v"][k:e] == s["camera.v"][k - 1]).all()
        assert 0.0 <= s["camera.u"][k - 1] <= 600.0 and 0.0 <= s["camera.v"][k - 1] <= 600.0
        for name in ("controller.v_cmd", "controller.omega_cmd"):
            assert (s[name][k - 1:e] == s[name][k - 1]).all(), (name, k, e)
        for name in (*(f"controller.phi_a_{i}" for i in range(1, 9)),
                     *(f"controller.phi_b_{i}" for i in range(1, 6))):
            assert (s[name][k:e] == s[name][k]).all(), (name, k, e)
        held_rows += e - k
    count("edge: feature point leaves the image",
          f"{len(stretches)} times in 3 s (first at t = {s['time'][stretches[0][0]]:g} s); u, v, "
          f"commands and estimates held in all {held_rows} rows without a visible frame")


@pytest.mark.parametrize("delta", [0.3, 0.05, 1e-3, 1e-6, 1e-12, 0.0, -1e-6, -0.05])
def test_camera_nearly_edge_on(built_fmus, fmu_instance, delta: float) -> None:
    """roll = π/2 + δ: the optical axis nearly parallel to the floor (PCC looks down: roll π)."""
    inst = fmu_instance(built_fmus["CameraSensor"])
    status = inst.initialize(preset="custom", roll=math.pi / 2 + delta, position_x=1.0,
                             position_y=1.0, position_z=3.0, x_p=0.4, y_p=0.1)
    assert status in (FMI_OK, FMI_WARNING), inst.messages
    visible_points = 0
    for x_p in np.linspace(-5.0, 5.0, 11):
        for y_p in (-50.0, 0.1, 1.0, 1e3, 1e9):
            inst.set(x_p=float(x_p), y_p=float(y_p))
            assert inst.step(0.01) in (FMI_OK, FMI_WARNING), inst.messages[-2:]
            u, v, depth = inst.get("u"), inst.get("v"), inst.get("depth")
            assert math.isfinite(u) and math.isfinite(v) and math.isfinite(depth)
            if inst.get("visible"):
                visible_points += 1
                assert depth > 0 and 0 <= u <= 600 and 0 <= v <= 600
    count(f"edge: camera edge-on roll = pi/2 {delta:+g}", f"{visible_points} of 55 floor points visible")


def _avskc_measurement() -> dict[str, float]:
    return {"u": 290.0, "v": 330.0, "u_d": 310.0, "v_d": 340.0, "x_b": 0.1, "y_b": 0.1}


def test_estimates_pinned_at_their_bounds(tmp_path: Path) -> None:
    """Initial estimates at the upper bounds of their boxes and a large gain: the adaptation pushes
    outwards, the projection pins them; no estimate ever leaves its box."""
    scenario = load_scenario(SCENARIOS / "upcc.toml")
    params = scenario.instances["controller"].parameters
    sets = ["controller.adaptation_gain_a=1e6"]
    for kind, n in (("a", 8), ("b", 5)):
        for i in range(1, n + 1):
            sets.append(f"controller.phi_{kind}_initial_{i}={params[f'phi_{kind}_upper_{i}']!r}")
    s = _run("upcc", tmp_path, "2", sets)
    pinned = 0
    for kind, n in (("a", 8), ("b", 5)):
        for i in range(1, n + 1):
            lo, hi = params[f"phi_{kind}_lower_{i}"], params[f"phi_{kind}_upper_{i}"]
            x = s[f"controller.phi_{kind}_{i}"]
            assert (x >= lo).all() and (x <= hi).all(), (kind, i, x.min(), x.max(), lo, hi)
            if lo != hi and ((x == lo) | (x == hi)).mean() > 0.5:
                pinned += 1
    assert pinned >= 1
    assert s["controller.projection_active"].mean() > 0.3
    count("edge: estimates at bounds", f"{pinned} non-degenerate estimates pinned at a bound for "
          f"most of the run, projection active in {s['controller.projection_active'].mean():.0%} "
          "of rows, none outside its box")


def test_near_singular_interaction_matrix(built_fmus, fmu_instance) -> None:
    """Scale every φ̂_a and φ̂_b by a common factor c → 0: N̂ shrinks with c while the relative
    tolerance does not, so the command grows like 1/c and stays finite; with φ̂_a = 0 (N̂ = 0)
    the controller refuses with fmi2Error naming the singular matrix."""
    scenario = load_scenario(SCENARIOS / "pcc.toml")
    params = scenario.instances["controller"].parameters
    commands = []
    for c in (1.0, 1e-3, 1e-6):
        inst = fmu_instance(built_fmus["AvskcController"])
        values = {k: (v * c if k.startswith("phi_a_") else v) for k, v in params.items()
                  if isinstance(v, float) and k.startswith(("phi_a_", "phi_b_"))}
        assert inst.initialize(**values, **_avskc_measurement()) == FMI_OK, inst.messages
        v_cmd = inst.get("v_cmd")
        assert math.isfinite(v_cmd)
        commands.append(abs(v_cmd) + abs(inst.get("omega_cmd")))
    assert commands[2] > 1e5 * commands[0]  # grows like 1/c: near-singular, still finite
    zeros = {f"phi_a_{k}_{i}": 0.0 for k in ("initial", "lower", "upper") for i in range(1, 9)}
    inst = fmu_instance(built_fmus["AvskcController"])
    assert inst.initialize(**zeros, **_avskc_measurement()) == FMI_ERROR
    assert "singular" in inst.errors()[0]
    assert math.isfinite(inst.get("v_cmd"))
    count("edge: near-singular N-hat", f"|command| x {commands[2] / commands[0]:.3g} at scale 1e-6, "
          "finite; N-hat = 0 refused with fmi2Error 'singular'")


def test_printed_gain_gives_huge_but_finite_commands(tmp_path: Path) -> None:
    s = _run("upcc-printed", tmp_path, "0.5")
    peak = float(np.max(np.abs(s["controller.v_cmd"])))
    assert peak > 100.0  # docs/scenarios.md: commands of ~10³ m/s
    count("edge: upcc-printed", f"peak |v_cmd| = {peak:.3g} m/s, every value finite")


def test_actuator_saturation(tmp_path: Path) -> None:
    s = _run("avskc-on-dynamics", tmp_path, "3")
    v, w = s["plant.v"], s["plant.omega"]
    assert np.abs(v).max() <= 0.5 and np.abs(w).max() <= 2.0
    assert np.abs(s["controller.v_cmd"]).max() > 0.5 or np.abs(s["controller.omega_cmd"]).max() > 2.0
    count("edge: actuator saturation", f"peak |v| = {np.abs(v).max():.3g} m/s (limit 0.5), "
          f"peak |omega| = {np.abs(w).max():.3g} rad/s (limit 2), peak commands "
          f"{np.abs(s['controller.v_cmd']).max():.3g} m/s, "
          f"{np.abs(s['controller.omega_cmd']).max():.3g} rad/s")
