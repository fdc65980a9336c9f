"""Co-simulation vs the monolithic reference (issue 4, item 4), on shortened runs.

At the default rates the image point is within 0.5 px of the reference after the first 0.5 s,
and the difference shrinks linearly (first order: sample-and-hold) when every step is divided
by 4: the ratio is ≈ 4 (measured 3.8–4.1); the test asks for ≥ 3.5.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from wmr_fmu.master import run_scenario
from wmr_fmu.master.compare import image_point_difference, refined
from wmr_fmu.master.recorder import read_result_csv
from wmr_fmu.reference import get_scenario, simulate
from wmr_fmu.scenario import load_scenario, with_overrides

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


@pytest.mark.parametrize(("name", "stop"), [("pcc", 1.5), ("upcc", 1.5), ("tlc", 1.0),
                                            ("tcc", 1.0)])
def test_matches_reference_and_converges_linearly(
    name: str, stop: float, built_fmus: dict[str, Path], tmp_path: Path
) -> None:
    ref = simulate(get_scenario(name), stop_time=stop)
    assert ref.status == "ok"
    base = with_overrides(load_scenario(SCENARIOS / f"{name}.toml"), stop_time=stop)
    assert base.reference == name
    diffs = []
    for div in (1, 4):
        result = run_scenario(refined(base, div), tmp_path / f"div{div}", progress=False,
                              resolve_fmu=built_fmus.__getitem__)
        names, data = read_result_csv(result.csv_path)
        cols = {n: data[:, i] for i, n in enumerate(names)}
        diffs.append(image_point_difference(cols, ref.time, ref.columns, after=0.5))
        if div == 1:
            # the controller's own error signal agrees with the recorded camera and trajectory
            assert cols["controller.image_error_norm"][-1] < 1.0
    coarse, fine = diffs
    print(f"{name}: max {coarse.max_px:.4f} px, rms {coarse.rms_px:.4f} px; steps / 4: "
          f"max {fine.max_px:.4f} px, rms {fine.rms_px:.4f} px")
    assert coarse.max_px <= 0.5
    assert fine.max_px <= coarse.max_px / 3.5
    assert fine.rms_px <= coarse.rms_px / 3.5
