"""A scenario can use a pythonfmu script as an FMU (built on demand): the shipped disturbance
source of (58) fed to the dynamic plant agrees with the plant's built-in disturbance."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wmr_fmu.master import run_scenario
from wmr_fmu.master.recorder import read_result_csv
from wmr_fmu.scenario import load_scenario

SCRIPT = Path(__file__).resolve().parents[1] / "scenarios" / "fmus" / "wmr_scenario_disturbance.py"

HEADER = """
start_time = 0.0
stop_time = 2.0
output_interval = 0.01
record = ["plant.v", "plant.omega", "plant.theta"]
"""

PLANT = """
[instances.plant]
fmu = "WmrPlant"
step = 0.001
[instances.plant.parameters]
mode = "dynamic"
friction_linear = 0.0
friction_angular = 0.0
com_offset = 0.0
"""


def run(tmp_path: Path, name: str, text: str) -> np.ndarray:
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    result = run_scenario(load_scenario(path), tmp_path / name, progress=False)
    assert result.meta["status"] == "ok"
    names, data = read_result_csv(result.csv_path)
    return data[:, [names.index(c) for c in ("time", "plant.v", "plant.omega")]]


def test_script_disturbance_fmu_matches_built_in_disturbance(tmp_path: Path) -> None:
    external = run(tmp_path, "external", HEADER + """
connections = ["disturbance.force -> plant.disturbance_force",
               "disturbance.torque -> plant.disturbance_torque"]
""" + PLANT + f"""
[instances.disturbance]
fmu = "{SCRIPT.as_posix()}"
step = 0.001
[instances.disturbance.parameters]
amplitude = 3.0
rate = 1.0
""")
    built_in = run(tmp_path, "builtin", HEADER + PLANT.replace(
        'com_offset = 0.0', 'com_offset = 0.0\ndisturbance_amplitude = 3.0\ndisturbance_rate = 1.0'))
    t = built_in[:, 0]
    # frictionless, no offset: m v̇ = 3 sin t, I ω̇ = 3 cos t
    assert np.allclose(built_in[:, 1], 3.0 / 10.0 * (1 - np.cos(t)), atol=1e-9)
    assert np.allclose(built_in[:, 2], 3.0 / 0.5 * np.sin(t), atol=1e-9)
    # the external source is sampled and held over each 1 ms plant step: O(h) apart
    assert np.max(np.abs(external[:, 1] - built_in[:, 1])) < 2e-3 * 0.6
    assert np.max(np.abs(external[:, 2] - built_in[:, 2])) < 2e-3 * 6.0
    assert np.max(np.abs(external[:, 1] - built_in[:, 1])) > 0.0


def test_script_units_naming_a_missing_variable_are_refused(tmp_path: Path) -> None:
    """``PORT_UNITS`` naming no variable of the script (a typo) was silently ignored; the one
    modelDescription post-processor refuses it: exit 2, one line naming the script and the name."""
    import subprocess
    import sys

    script = tmp_path / "fmus" / "wmrtest_typo_disturbance.py"
    script.parent.mkdir()
    script.write_text(SCRIPT.read_text().replace('"force": "N", "torque"', '"forc": "N", "torque"'))
    scenario = tmp_path / "typo.toml"
    scenario.write_text(HEADER + """
connections = ["disturbance.torque -> plant.disturbance_torque"]
""" + PLANT + """
[instances.disturbance]
fmu = "fmus/wmrtest_typo_disturbance.py"
step = 0.001
""")
    proc = subprocess.run([sys.executable, "-m", "wmr_fmu.cli", "run", str(scenario), "--no-plots",
                           "--no-progress", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert "wmrtest_typo_disturbance.py" in last and "'forc'" in last, proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "out" / "result.csv").exists()
