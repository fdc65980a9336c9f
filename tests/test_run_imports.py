"""``wmr-fmu run --no-plots`` imports nothing the run does not use: no scipy (the reference's
solver), no matplotlib (plots), no Dask (sweeps) — they cost ≈ 0.4 s, 0.3 s and 0.5 s of start-up
— nor tqdm while the run is shorter than the progress bar's delay, the SSP code for a TOML
scenario, or importlib.metadata; and for a system of our own FMUs no FMPy and no numpy (≈ 0.1 s:
their model descriptions and binaries are read and loaded by :mod:`wmr_fmu.master.native`, the
master works on ctypes arrays and tuples, the FMUs' models import numpy only where they use it),
no lxml, attrs or ``ctypes.util``; nor the other commands' modules (the reference cases import the
whole model). The run is done twice: cold (the FMUs extracted into a fresh
cache of extracted FMUs) and warm (taken from it)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from interop_support import SCENARIOS

UNUSED_BY_A_RUN = ("scipy", "matplotlib", "dask", "distributed", "pandas", "tqdm",
                   "wmr_fmu.ssp", "importlib.metadata", "fmpy", "numpy", "lxml", "attrs", "ctypes.util",
                   "wmr_fmu.reference_cases", "wmr_fmu.commands.sweep")

PROBE = f"""
import json, sys
from wmr_fmu.cli import main
code = main(sys.argv[1:])
print(json.dumps({{"code": code, "loaded": sorted(m for m in {UNUSED_BY_A_RUN!r} if m in sys.modules)}}))
"""


def test_run_imports_only_what_it_uses(built_fmus: dict[str, Path], tmp_path: Path) -> None:
    scenario = tmp_path / "upcc.toml"
    text = (SCENARIOS / "upcc.toml").read_text(encoding="utf-8")
    for name in ("WmrPlant", "CameraSensor", "ImageTrajectory", "AvskcController"):
        text = text.replace(f'fmu = "{name}"', f'fmu = "{built_fmus[name]}"')
    scenario.write_text(text, encoding="utf-8")
    env = {**os.environ, "WMR_FMU_CACHE": str(tmp_path / "cache")}
    for run in ("cold", "warm"):
        done = subprocess.run(
            [sys.executable, "-c", PROBE, "run", str(scenario), "--out", str(tmp_path / run),
             "--no-plots", "--stop-time", "0.2"],
            capture_output=True, text=True, timeout=300, check=False, env=env)
        assert done.returncode == 0, done.stderr
        report = json.loads(done.stdout.strip().splitlines()[-1])
        assert report == {"code": 0, "loaded": []}, (run, report)
    assert len(list((tmp_path / "cache").iterdir())) == 4  # one entry per FMU
    assert (tmp_path / "cold" / "result.csv").read_bytes() == (tmp_path / "warm" / "result.csv").read_bytes()
