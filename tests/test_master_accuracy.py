"""Co-simulation vs the monolithic reference (issue 4, item 4), on shortened runs.

At the default rates the image point is within 0.5 px of the reference after the first 0.5 s.
The difference shrinks linearly (first order: sample-and-hold) when every step is divided by 4:
the ratio is ≈ 4 (measured 3.8–4.9); the test asks for ≥ 3.5.

For the AVSDC this runs tlc-phi-b-1e8 and tcc-phi-b-1e8 (Φ_b = 1e8, no actuator limits, the
``model`` estimator): the shipped tlc/tcc have actuator limits the continuous reference lacks, so
their first second differs by design (docs/fidelity.md; tests/test_fidelity.py checks them).
There the default difference is tiny (≈ 0.002 px) and mostly *not* a
discretisation error: between frames the controller's image velocity comes from the estimated
model (N̂ τ_K / ẑ, the ``model`` estimator), while the reference uses the true ẏ, so the two
systems differ by a model error that no step size removes. The convergence check therefore
runs the AVSDC with frames at the controller rate and the ``finite_difference`` estimator,
whose ẏ tends to the true one as the steps shrink (docs/master.md).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from wmr_fmu.master import run_scenario
from wmr_fmu.master.compare import ImagePointDifference, image_point_difference, refined
from wmr_fmu.master.recorder import read_result_csv
from wmr_fmu.reference import ReferenceResult, get_scenario, simulate
from wmr_fmu.scenario import Scenario, load_scenario, with_overrides, with_steps

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def difference(sc: Scenario, ref: ReferenceResult, out: Path, fmus: dict[str, Path],
               after: float, converged: bool = False) -> ImagePointDifference:
    result = run_scenario(sc, out, progress=False, resolve_fmu=fmus.__getitem__)
    names, data = read_result_csv(result.csv_path)
    cols = {n: data[:, i] for i, n in enumerate(names)}
    if converged:
        assert cols["controller.image_error_norm"][-1] < 1.0
    return image_point_difference(cols, ref.time, ref.columns, after=after)


@pytest.mark.parametrize("name", ["pcc", "upcc", "tlc-phi-b-1e8", "tcc-phi-b-1e8"])
def test_matches_reference_and_converges_linearly(
    name: str, built_fmus: dict[str, Path], tmp_path: Path
) -> None:
    stop = 1.5 if name in ("pcc", "upcc") else 1.0
    ref = simulate(get_scenario(name), stop_time=stop)
    assert ref.status == "ok"
    base = with_overrides(load_scenario(SCENARIOS / f"{name}.toml"), stop_time=stop)
    assert base.reference == name
    default = difference(base, ref, tmp_path / "default", built_fmus, after=0.5, converged=True)
    print(f"{name} at the default rates: max {default.max_px:.4f} px, "
          f"rms {default.rms_px:.4f} px (t >= 0.5 s)")
    assert default.max_px <= 0.5

    after = 0.5
    system = base
    if "frame_period" in base.instances["controller"].parameters:
        system = with_steps(base, {"camera": base.instances["controller"].step})
        system = with_overrides(system, [
            f"controller.frame_period={float(system.instances['camera'].step)!r}",
            "controller.velocity_estimator=finite_difference"], stop_time=0.6)
        ref = simulate(get_scenario(name), stop_time=0.6)
        after = 0.1
    coarse = difference(system, ref, tmp_path / "coarse", built_fmus, after)
    fine = difference(refined(system, 4), ref, tmp_path / "fine", built_fmus, after)
    print(f"{name} convergence: max {coarse.max_px:.4f} -> {fine.max_px:.4f} px "
          f"(ratio {coarse.max_px / fine.max_px:.2f}), rms {coarse.rms_px:.4f} -> "
          f"{fine.rms_px:.4f} px (t >= {after} s)")
    assert fine.max_px <= coarse.max_px / 3.5
    assert fine.rms_px <= coarse.rms_px / 3.5
