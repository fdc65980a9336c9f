"""A sweep whose base scenario asks for FMI 3.0 (``fmi = 3``) bundles and runs the FMI 3.0
variants of our FMUs, and its rows equal those of the same sweep on FMI 2.0."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

from sweep_support import comparable, upcc_scenario_text

from wmr_fmu.sweep import load_sweep, read_runs, run_sweep
from wmr_fmu.sweep.driver import _collect_fmus

NAMES = {n: n for n in ("WmrPlant", "CameraSensor", "ImageTrajectory", "AvskcController")}

SWEEP = '''
name = "fmi-test"
base = "base.toml"
samples = 2
seed = 7
[random]
"estimates.factors_a" = { distribution = "uniform", low = 0.8, high = 1.2, size = 8 }
[run]
timeout = 60.0
'''


def test_sweep_runs_the_fmi3_variants(tmp_path: Path) -> None:
    rows = {}
    for fmi in (2, 3):
        d = tmp_path / f"fmi{fmi}"
        d.mkdir()
        (d / "base.toml").write_text(f"fmi = {fmi}\n" + upcc_scenario_text(NAMES, stop_time=0.2),
                                     encoding="utf-8")
        (d / "sweep.toml").write_text(SWEEP, encoding="utf-8")
        sweep = load_sweep(d / "sweep.toml")
        bundle, _ = _collect_fmus(sweep, [sweep.run(0)])
        assert len(bundle) == 4
        for data in bundle.values():  # the bundled files are the asked version's builds
            with zipfile.ZipFile(io.BytesIO(data)) as zf:
                assert f'fmiVersion="{fmi}.0"'.encode() in zf.read("modelDescription.xml")
        summary = run_sweep(sweep, d / "out", workers=1, progress=False, series=True)
        assert summary.ran == 2 and summary.statuses["ok"] == 2, summary
        _, rows[fmi] = read_runs(d / "out")
    assert comparable(rows[2]) == comparable(rows[3])
