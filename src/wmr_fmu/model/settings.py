"""Nominal parameter vectors and the paper's estimate settings (Section 5).

The controllers never see the true camera; a user (or a scenario) derives bound boxes and initial
estimates from a *nominal* camera and feature offset. Section 5 uses bounds [0.6 φ, 1.3 φ] and
initial estimates 0.8 φ. Note that uniform factors are a degenerate case (N̂ = 0.8 N, ẑ = 0.8 z,
so even a non-adaptive controller tracks): use :func:`estimates_with_factors` for per-element
initial errors.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .camera import Camera
from .projection import ParameterBox, box_from_nominal
from .regressors import phi_a, phi_b
from .robot import RobotParameters


@dataclass(frozen=True)
class EstimateSettings:
    """Bound boxes and initial estimates for φ̂_a (8), φ̂_b (5) and optionally φ̂_d (5)."""

    box_a: ParameterBox
    box_b: ParameterBox
    phi_a_initial: tuple[float, ...]
    phi_b_initial: tuple[float, ...]
    phi_d_initial: tuple[float, ...] = ()


def nominal_phi(camera: Camera, feature_offset: float) -> tuple[np.ndarray, np.ndarray]:
    """(φ_a, φ_b) of a camera and feature offset d (Property 1)."""
    d = camera.projection_matrix
    return phi_a(d, feature_offset), phi_b(d, feature_offset)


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
    pa, pb = nominal_phi(camera, feature_offset)
    box_a = box_from_nominal(pa, low_factor, high_factor, margin, name="phi_a")
    box_b = box_from_nominal(pb, low_factor, high_factor, margin, name="phi_b")
    ia = tuple(float(x) for x in pa * np.broadcast_to(np.asarray(factors_a, float), pa.shape))
    ib = tuple(float(x) for x in pb * np.broadcast_to(np.asarray(factors_b, float), pb.shape))
    idd: tuple[float, ...] = ()
    if robot is not None:
        pd = robot.phi_d()
        idd = tuple(float(x) for x in pd * np.broadcast_to(np.asarray(factors_d, float), pd.shape))
    box_a.check_inside(ia)
    box_b.check_inside(ib)
    return EstimateSettings(box_a, box_b, ia, ib, idd)
