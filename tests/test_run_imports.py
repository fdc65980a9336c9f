"""``wmr-fmu run --no-plots`` imports nothing the run does not use: no scipy (the reference's
solver), no matplotlib (plots), no Dask (sweeps) — they cost ≈ 0.4 s, 0.3 s and 0.5 s of start-up
— nor tqdm while the run is shorter than the progress bar's delay, the SSP code for a TOML
scenario, or importlib.metadata. (numpy is imported: FMPy's ``__init__`` imports it; the master
itself works on ctypes arrays and tuples.)"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from interop_support import SCENARIOS

UNUSED_BY_A_RUN = ("scipy", "matplotlib", "dask", "distributed", "pandas", "tqdm",
                   "wmr_fmu.ssp", "importlib.metadata")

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
    done = subprocess.run(
        [sys.executable, "-c", PROBE, "run", str(scenario), "--out", str(tmp_path / "out"),
         "--no-plots", "--stop-time", "0.2"],
        capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report == {"code": 0, "loaded": []}, report
