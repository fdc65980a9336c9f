"""Nominal parameter vectors and the paper's estimate settings (Section 5).

The controllers never see the true camera; a user (or a scenario) derives bound boxes and initial
estimates from a *nominal* camera and feature offset. Section 5 uses bounds [0.6 φ, 1.3 φ] and
initial estimates 0.8 φ. Note that uniform factors are a degenerate case (N̂ = 0.8 N, ẑ = 0.8 z,
so even a non-adaptive controller tracks): use :func:`estimates_with_factors` for per-element
initial errors.

:class:`EstimateRule` is that derivation as data: the one implementation behind a scenario's
``[instances.NAME.estimates]`` table and a sweep's ``estimates.*`` variables.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from .camera import Camera
from .projection import ParameterBox, box_from_nominal
from .robot import RobotParameters

if TYPE_CHECKING:
    import numpy as np


@dataclass(frozen=True)
class EstimateSettings:
    """Bound boxes and initial estimates for φ̂_a (8), φ̂_b (5) and optionally φ̂_d (5)."""

    box_a: ParameterBox
    box_b: ParameterBox
    phi_a_initial: tuple[float, ...]
    phi_b_initial: tuple[float, ...]
    phi_d_initial: tuple[float, ...] = ()


def estimate_parameter_names(dynamic: bool = False) -> tuple[str, ...]:
    """Names of a controller's estimate parameters (the controller contract): initial values and
    bounds of φ̂_a (8) and φ̂_b (5), plus the initial φ̂_d (5) of the dynamic controller."""
    names = [f"{vector}_{kind}_{i}"
             for vector, count in (("phi_a", 8), ("phi_b", 5))
             for kind in ("initial", "lower", "upper")
             for i in range(1, count + 1)]
    if dynamic:
        names += [f"phi_d_initial_{i}" for i in range(1, 6)]
    return tuple(names)


def nominal_phi_values(
    camera: Camera, feature_offset: float
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(φ_a, φ_b) of (11)-(14) for a camera and feature offset d, as plain floats.

    φ_a = [D11, D12, d D11, d D12, D21, D22, d D21, d D22], φ_b = [D31, D32, d D31, d D32, D34].
    """
    if not feature_offset > 0.0:
        raise ValueError(f"feature_offset d must be > 0, got {feature_offset!r}")
    (d11, d12, _, _), (d21, d22, _, _), (d31, d32, _, d34) = camera.projection_rows
    d = feature_offset
    return ((d11, d12, d * d11, d * d12, d21, d22, d * d21, d * d22),
            (d31, d32, d * d31, d * d32, d34))


def nominal_phi(camera: Camera, feature_offset: float) -> tuple[np.ndarray, np.ndarray]:
    """(φ_a, φ_b) of a camera and feature offset d (Property 1), as numpy arrays."""
    import numpy as np

    pa, pb = nominal_phi_values(camera, feature_offset)
    return np.array(pa), np.array(pb)


def _scaled(nominal: Sequence[float], factors: Sequence[float] | float, name: str) -> tuple[float, ...]:
    if isinstance(factors, int | float):
        factors = [float(factors)] * len(nominal)
    factors = [float(f) for f in factors]
    if len(factors) != len(nominal):
        raise ValueError(f"{name} needs {len(nominal)} factors, got {len(factors)}")
    return tuple(p * f for p, f in zip(nominal, factors, strict=True))


def estimates_with_factors(
    camera: Camera,
    feature_offset: float,
    factors_a: Sequence[float] | float = 0.8,
    factors_b: Sequence[float] | float = 0.8,
    *,
    robot: RobotParameters | None = None,
    factors_d: Sequence[float] | float = 0.8,
    low_factor: float = 0.6,
    high_factor: float = 1.3,
    margin: float = 0.0,
) -> EstimateSettings:
    """Boxes [low·φ, high·φ] (± margin) and initial estimates factor·φ, element-wise."""
    pa, pb = nominal_phi_values(camera, feature_offset)
    box_a = box_from_nominal(pa, low_factor, high_factor, margin, name="phi_a")
    box_b = box_from_nominal(pb, low_factor, high_factor, margin, name="phi_b")
    ia = _scaled(pa, factors_a, "factors_a")
    ib = _scaled(pb, factors_b, "factors_b")
    idd: tuple[float, ...] = ()
    if robot is not None:
        idd = _scaled(robot.phi_d_values(), factors_d, "factors_d")
    box_a.check_inside(ia)
    box_b.check_inside(ib)
    return EstimateSettings(box_a, box_b, ia, ib, idd)


def estimate_parameters(settings: EstimateSettings) -> dict[str, float]:
    """The controller parameters (:func:`estimate_parameter_names` order) of estimate settings:
    ``phi_a_initial_1`` … ``phi_b_upper_5`` and, when there is a φ̂_d, ``phi_d_initial_1..5``."""
    values: dict[str, float] = {}
    for vector, initial, box in (("phi_a", settings.phi_a_initial, settings.box_a),
                                 ("phi_b", settings.phi_b_initial, settings.box_b)):
        for kind, vals in (("initial", initial), ("lower", box.lower), ("upper", box.upper)):
            for i, x in enumerate(vals, 1):
                values[f"{vector}_{kind}_{i}"] = x
    for i, x in enumerate(settings.phi_d_initial, 1):
        values[f"phi_d_initial_{i}"] = x
    return values


Factors = tuple[float, ...] | float


@dataclass(frozen=True)
class EstimateRule:
    """Initial estimates and projection boxes as a rule: what the user believes (a nominal camera,
    feature offset d and, for the dynamic controller, robot) and factors on it.

    φ̂(0) = factor·φ element-wise (a scalar factor or one per element), boxes
    [low_factor·φ, high_factor·φ] ± margin of :func:`estimates_with_factors`; φ̂_d(0) =
    factors_d·φ_d of ``robot`` when ``robot`` is given (φ_d is not projected).
    """

    camera: Camera
    feature_offset: float
    factors_a: Factors = 0.8
    factors_b: Factors = 0.8
    factors_d: Factors = 0.8
    low_factor: float = 0.6
    high_factor: float = 1.3
    margin: float = 0.0
    robot: RobotParameters | None = field(default=None)

    def settings(self) -> EstimateSettings:
        return estimates_with_factors(
            self.camera, self.feature_offset, self.factors_a, self.factors_b, robot=self.robot,
            factors_d=self.factors_d, low_factor=self.low_factor, high_factor=self.high_factor,
            margin=self.margin,
        )

    def parameters(self) -> dict[str, float]:
        """The controller parameters the rule sets (see :func:`estimate_parameters`)."""
        return estimate_parameters(self.settings())
