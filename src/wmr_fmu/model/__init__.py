"""Pure math of the visually servoed WMR: camera, robot, regressors, adaptation and control laws.

No FMI import anywhere in this package, and only *relative* imports between its modules, so the
FMU build can copy it into each FMU under a unique package name. Equation numbers refer to the
paper (``shared/seeds/000_09a794c001868cef.txt``); corrections follow ``design/math-notes.md``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: where each public name lives: imported on first use (an FMU or a run loads only the modules
#: it needs, each FMU its own copy of this package: ≈ 5 ms of start-up per FMU)
_WHERE = {
    "AvsdcController": "avsdc", "AvsdcGains": "avsdc", "ImageVelocityEstimator": "avsdc",
    "AvskcController": "avskc", "AvskcGains": "avskc",
    "CAMERA_PRESETS": "camera", "Camera": "camera", "CameraPose": "camera",
    "Intrinsics": "camera", "camera_from_preset": "camera",
    "ParameterBox": "projection", "box_from_nominal": "projection", "project_rate": "projection",
    "ActuatorLimits": "robot", "PlantModel": "robot", "RobotParameters": "robot",
    "TRAJECTORY_SHAPES": "trajectory", "Circle": "trajectory", "FigureEight": "trajectory",
    "Line": "trajectory", "trajectory_from_shape": "trajectory",
}

if TYPE_CHECKING:
    from .avsdc import AvsdcController, AvsdcGains, ImageVelocityEstimator
    from .avskc import AvskcController, AvskcGains
    from .camera import CAMERA_PRESETS, Camera, CameraPose, Intrinsics, camera_from_preset
    from .projection import ParameterBox, box_from_nominal, project_rate
    from .robot import ActuatorLimits, PlantModel, RobotParameters
    from .trajectory import TRAJECTORY_SHAPES, Circle, FigureEight, Line, trajectory_from_shape


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_WHERE])


__all__ = [
    "CAMERA_PRESETS",
    "TRAJECTORY_SHAPES",
    "ActuatorLimits",
    "AvsdcController",
    "AvsdcGains",
    "AvskcController",
    "AvskcGains",
    "Camera",
    "CameraPose",
    "Circle",
    "FigureEight",
    "ImageVelocityEstimator",
    "Intrinsics",
    "Line",
    "ParameterBox",
    "PlantModel",
    "RobotParameters",
    "box_from_nominal",
    "camera_from_preset",
    "project_rate",
    "trajectory_from_shape",
]
