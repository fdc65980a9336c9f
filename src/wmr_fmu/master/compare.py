"""Co-simulation vs the monolithic reference: image-point differences on the same grid."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..errors import WmrFmuError
from ..scenario import Scenario, with_overrides, with_steps_divided


@dataclass(frozen=True)
class ImagePointDifference:
    """|y_cosim − y_reference| over t ≥ ``after``: maximum, RMS and where the maximum is."""

    max_px: float
    rms_px: float
    at_time: float
    after: float
    points: int


def image_point_difference(
    cosim: Mapping[str, np.ndarray], reference_time: np.ndarray,
    reference: Mapping[str, np.ndarray], after: float = 0.5,
    u: str = "camera.u", v: str = "camera.v",
) -> ImagePointDifference:
    """Difference of the image point at the co-simulation's output times ≥ ``after``.

    The reference (dense output of a tight solve_ivp) is interpolated linearly onto the
    co-simulation's times; with both on the same output grid this is an exact match of points.
    """
    for name in (u, v):
        if name not in cosim or name not in reference:
            raise WmrFmuError(f"image point column '{name}' missing in a result")
    t = np.asarray(cosim["time"])
    mask = t >= after - 1e-12
    if not mask.any():
        raise WmrFmuError(f"no co-simulation output at t >= {after} s")
    du = np.interp(t[mask], reference_time, reference[u]) - np.asarray(cosim[u])[mask]
    dv = np.interp(t[mask], reference_time, reference[v]) - np.asarray(cosim[v])[mask]
    e = np.hypot(du, dv)
    k = int(np.argmax(e))
    return ImagePointDifference(float(e[k]), float(np.sqrt(np.mean(e**2))), float(t[mask][k]),
                                after, int(mask.sum()))


def refined(scenario: Scenario, divisor: int, camera: str = "camera",
            controller: str = "controller") -> Scenario:
    """All steps divided by ``divisor``; an AVSDC controller's ``frame_period`` (which must
    equal the camera step) follows the camera."""
    out = with_steps_divided(scenario, divisor)
    ctl = out.instances.get(controller)
    if ctl is not None and ctl.parameters.get("frame_period") and camera in out.instances:
        step = float(out.instances[camera].step)
        out = with_overrides(out, [f"{controller}.frame_period={step!r}"])
    return out
