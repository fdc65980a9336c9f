"""``fmpy.simulate_fmu`` runs each FMU alone (output_interval = communication step for CS), the FMI 2.0
FMUs and their FMI 3.0 variants (``build_all(fmi=3)``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import simulate_fmu

from wmr_fmu import fmubuild

START_VALUES = {
    "WmrPlant": {"mode": "dynamic", "force_cmd": 1.0, "disturbance_torque": 0.1, "substeps": 2},
    "CameraSensor": {"preset": "upcc", "x_p": 0.5, "y_p": 0.2, "noise_std": 0.3},
    "ImageTrajectory": {"shape": "line"},
    "AvskcController": {"u": 290.0, "v": 330.0, "u_d": 310.0, "v_d": 340.0, "x_b": 0.1,
                        "y_b": 0.1},
    "BaselineController": {"u": 290.0, "v": 330.0, "u_d": 310.0, "v_d": 340.0},
    "AvsdcController": {"u": 290.0, "v": 330.0, "u_d": 310.0, "v_d": 340.0,
                        "v_measured": 0.01},
}


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name", fmubuild.FMU_NAMES)
def test_simulate_fmu_alone(built_by_version, name: str, fmi: int) -> None:
    result = simulate_fmu(str(built_by_version(fmi)[name]), stop_time=0.05, output_interval=0.005,
                          start_values=START_VALUES[name])
    assert len(result) == 11
    assert result["time"][-1] == pytest.approx(0.05)
    for field in result.dtype.names:
        values = result[field]
        if values.dtype.kind == "f":
            assert np.all(np.isfinite(values)), field
    if name == "WmrPlant":
        assert result["v"][-1] > 0.0  # the force accelerates the robot
    if name == "ImageTrajectory":
        assert result["u_d"][-1] == pytest.approx(310.0 + 3.0 * 0.05)
    if name == "AvskcController":
        assert math.isclose(result["image_error_norm"][0], math.hypot(20.0, 10.0))


BLOCKED_RUN = """
import sys
from importlib.abc import MetaPathFinder


class NoWmrFmu(MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "wmr_fmu" or name.startswith("wmr_fmu.") or name in ("pythonfmu", "pythonfmu3"):
            raise ImportError(f"{name} is blocked: the FMU must bring its own code")
        return None


sys.meta_path.insert(0, NoWmrFmu())
from fmpy import simulate_fmu

for path in sys.argv[1:]:
    result = simulate_fmu(path, stop_time=0.02, output_interval=0.01)
    print(path, len(result))
"""


@pytest.mark.parametrize("fmi", [2, 3])
def test_fmus_run_without_wmr_fmu_or_pythonfmu_installed(built_by_version, fmi: int,
                                                         tmp_path) -> None:
    """In a fresh process where ``wmr_fmu``, ``pythonfmu`` and ``pythonfmu3`` cannot be
    imported, every FMU still runs: each bundles the model, the adapter and pythonfmu (FMI 2.0)
    or pythonfmu3 (FMI 3.0) under its own names."""
    import subprocess
    import sys

    script = tmp_path / "blocked.py"
    script.write_text(BLOCKED_RUN)
    paths = [str(p) for p in built_by_version(fmi).values()]
    done = subprocess.run([sys.executable, str(script), *paths], capture_output=True,
                          text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.count(" 3\n") == len(paths), done.stdout
