"""Desired image trajectories y_d(t) with ẏ_d and ÿ_d: circle (56), line (57), figure eight."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, fields

from ._checks import require_finite
from .choices import TRAJECTORY_SHAPE

Vec2 = tuple[float, float]
TrajectorySample = tuple[Vec2, Vec2, Vec2]


def _require_finite_fields(shape: object) -> None:
    """Every parameter of a trajectory must be finite (``ValueError`` names the field)."""
    for f in fields(shape):  # type: ignore[arg-type]
        require_finite(f.name, getattr(shape, f.name))


@dataclass(frozen=True)
class Circle:
    """Circle (56): u = c_u + A_u sin(ω t + φ), v = c_v + A_v cos(ω t + φ) [px]."""

    center_u: float = 310.0
    center_v: float = 340.0
    amplitude_u: float = 10.0
    amplitude_v: float = 10.0
    angular_rate: float = 1.0
    phase: float = 0.0

    def __post_init__(self) -> None:
        _require_finite_fields(self)

    def evaluate(self, t: float) -> TrajectorySample:
        """(y_d, ẏ_d, ÿ_d) at time t."""
        w = self.angular_rate
        a = w * t + self.phase
        s, c = math.sin(a), math.cos(a)
        au, av = self.amplitude_u, self.amplitude_v
        return (
            (self.center_u + au * s, self.center_v + av * c),
            (au * w * c, -av * w * s),
            (-au * w * w * s, -av * w * w * c),
        )


@dataclass(frozen=True)
class Line:
    """Line (57): y_d = start + velocity · t [px], constant ẏ_d, zero ÿ_d."""

    center_u: float = 310.0
    center_v: float = 340.0
    velocity_u: float = 3.0
    velocity_v: float = 3.0

    def __post_init__(self) -> None:
        _require_finite_fields(self)

    def evaluate(self, t: float) -> TrajectorySample:
        return (
            (self.center_u + self.velocity_u * t, self.center_v + self.velocity_v * t),
            (self.velocity_u, self.velocity_v),
            (0.0, 0.0),
        )


@dataclass(frozen=True)
class FigureEight:
    """Lissajous figure eight: u = c_u + A_u sin(ω t + φ), v = c_v + A_v sin(2(ω t + φ)) [px]."""

    center_u: float = 310.0
    center_v: float = 340.0
    amplitude_u: float = 20.0
    amplitude_v: float = 10.0
    angular_rate: float = 0.5
    phase: float = 0.0

    def __post_init__(self) -> None:
        _require_finite_fields(self)

    def evaluate(self, t: float) -> TrajectorySample:
        w = self.angular_rate
        a = w * t + self.phase
        au, av = self.amplitude_u, self.amplitude_v
        s1, c1 = math.sin(a), math.cos(a)
        s2, c2 = math.sin(2 * a), math.cos(2 * a)
        return (
            (self.center_u + au * s1, self.center_v + av * s2),
            (au * w * c1, 2 * av * w * c2),
            (-au * w * w * s1, -4 * av * w * w * s2),
        )


Trajectory = Circle | Line | FigureEight

_SHAPES: dict[str, type[Circle] | type[Line] | type[FigureEight]] = {
    "circle": Circle, "line": Line, "figure_eight": FigureEight,
}
#: Shape names accepted by :func:`trajectory_from_shape` (and the trajectory FMU's ``shape``), in
#: the order of their codes (the table: :data:`.choices.TRAJECTORY_SHAPE`).
TRAJECTORY_SHAPES: tuple[str, ...] = TRAJECTORY_SHAPE.names
if tuple(_SHAPES) != TRAJECTORY_SHAPES:  # pragma: no cover - the table out of step with the model
    raise ImportError(f"choices.TRAJECTORY_SHAPE {TRAJECTORY_SHAPES} != shapes {tuple(_SHAPES)}")
#: The parameters each shape uses (its fields); :func:`trajectory_from_shape` takes them all.
TRAJECTORY_PARAMETERS: dict[str, tuple[str, ...]] = {
    shape: tuple(f.name for f in fields(cls)) for shape, cls in _SHAPES.items()
}
#: Every shape's parameters (the trajectory FMU declares them all).
ALL_TRAJECTORY_PARAMETERS: tuple[str, ...] = tuple(
    dict.fromkeys(name for names in TRAJECTORY_PARAMETERS.values() for name in names)
)


def trajectory_parameters_ignored(shape: str, given: Iterable[str]) -> tuple[str, ...]:
    """The trajectory parameters among ``given`` that ``shape`` does not use (none for an unknown
    shape, which is an error of its own)."""
    used = TRAJECTORY_PARAMETERS.get(shape)
    if used is None:
        return ()
    return tuple(name for name in given if name in ALL_TRAJECTORY_PARAMETERS and name not in used)


def trajectory_from_shape(
    shape: str,
    *,
    center_u: float = 310.0,
    center_v: float = 340.0,
    amplitude_u: float = 10.0,
    amplitude_v: float = 10.0,
    angular_rate: float = 1.0,
    phase: float = 0.0,
    velocity_u: float = 3.0,
    velocity_v: float = 3.0,
) -> Trajectory:
    """Build a trajectory from a shape name and the union of all shapes' parameters."""
    if shape == "circle":
        return Circle(center_u, center_v, amplitude_u, amplitude_v, angular_rate, phase)
    if shape == "line":
        return Line(center_u, center_v, velocity_u, velocity_v)
    if shape == "figure_eight":
        return FigureEight(center_u, center_v, amplitude_u, amplitude_v, angular_rate, phase)
    raise ValueError(f"trajectory shape must be one of {list(TRAJECTORY_SHAPES)}, got {shape!r}")
