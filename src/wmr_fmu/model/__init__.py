"""Pure math of the visually servoed WMR: camera, robot, regressors, adaptation and control laws.

No FMI import anywhere in this package, and only *relative* imports between its modules, so the
FMU build can copy it into each FMU under a unique package name. Equation numbers refer to the
paper (``shared/seeds/000_09a794c001868cef.txt``); corrections follow ``design/math-notes.md``.
"""

from .avsdc import AvsdcController, AvsdcGains, ImageVelocityEstimator
from .avskc import AvskcController, AvskcGains
from .camera import CAMERA_PRESETS, Camera, CameraPose, Intrinsics, camera_from_preset
from .projection import ParameterBox, box_from_nominal, project_rate
from .robot import ActuatorLimits, PlantModel, RobotParameters
from .trajectory import TRAJECTORY_SHAPES, Circle, FigureEight, Line, trajectory_from_shape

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
