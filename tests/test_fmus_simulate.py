"""``fmpy.simulate_fmu`` runs each FMU alone (output_interval = communication step for CS)."""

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


@pytest.mark.parametrize("name", fmubuild.FMU_NAMES)
def test_simulate_fmu_alone(built_fmus, name: str) -> None:
    result = simulate_fmu(str(built_fmus[name]), stop_time=0.05, output_interval=0.005,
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
