"""A controller without a measurement of the image point.

While the camera does not see the feature point (``visible`` false) a controller holds its last
command and freezes adaptation: an image point that is not a measurement is never used. At the
start there is no last command to hold and no image error to report, so a controller refuses to
start without a measurement (:func:`require_initial_measurement`) instead of holding a zero
command and reporting an image error of 0 that was never measured.
"""

from __future__ import annotations


class NoMeasurementError(ValueError):
    """The controller has no measurement of the image point to start from."""


def require_initial_measurement(visible: bool, time: float) -> None:
    """Raise :class:`NoMeasurementError` when the image point is not valid at the start."""
    if not visible:
        raise NoMeasurementError(
            f"no measurement at the start (t = {time:g} s): input 'visible' is false, the camera "
            "does not see the feature point (behind it or outside the image), so there is no "
            "image point to compute a first command from; start the robot where the camera sees "
            "its feature point"
        )
