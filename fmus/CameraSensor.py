"""CameraSensor FMU: the ceiling camera that sees the feature point, (6)-(7).

Its communication step is the frame period: one frame per communication point. Frame k is the
projection of the feature-point floor position (inputs ``x_p``, ``y_p``) at t_k, plus seeded
Gaussian pixel noise (one draw per frame, so re-reading a frame never changes it), rounded to the
quantisation step. With ``latency_frames`` = L the outputs at t_k show frame k − L (frame 0 until
L frames have been taken). Outputs are direct feedthrough of the inputs at the same
communication point (latency 0).

``visible`` is false when the point is behind the camera or outside the image rectangle
[0, image_width] × [0, image_height]; then ``u``, ``v`` keep the last visible frame's values (never
NaN; 0 before the first visible frame: not a measurement) and a warning is logged when visibility
is lost or the point is not visible from the start (an info message when it returns).
``depth`` is the true depth, for logging only (a controller must not use it). Pose and intrinsic
parameters set while ``preset`` is not ``custom`` are ignored, with a warning at the end of
initialisation naming them. ``preset_code`` (Integer: 0 = use ``preset``, 1 = pcc, 2 = upcc,
3 = custom; :data:`wmr_fmu.model.choices.CAMERA_PRESET`) selects the same for hosts that set no
String.
"""

import math
import operator
import random
from collections import deque

from pythonfmu import DefaultExperiment

from wmr_fmu.fmu_adapter import WmrSlave
from wmr_fmu.model.camera import (
    CAMERA_PRESETS,
    CUSTOM_CAMERA_PARAMETERS,
    Camera,
    CameraPose,
    Intrinsics,
    camera_from_preset,
    camera_parameters_ignored,
)
from wmr_fmu.model.choices import CAMERA_PRESET

_PCC = CAMERA_PRESETS["pcc"]


class CameraSensor(WmrSlave):
    description = (
        "Pinhole camera with uncalibrated intrinsics and pose looking at the floor: image point "
        "of the feature point [px], visibility, optional seeded pixel noise, quantisation and "
        "frame latency. Communication step = frame period."
    )
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=0.01)
    direct_feedthrough = True
    #: the frame after fmi2DoStep is computed when read: the master sets the next x_p, y_p first
    lazy_outputs_after_step = True
    state_attributes = (
        "camera", "rng", "frame_noise", "history", "last_visible_uv", "was_visible", "seen",
    )

    def declare(self) -> None:
        intr, pose = _PCC.intrinsics, _PCC.pose
        self.choice(
            CAMERA_PRESET,
            "camera of Table 1: pcc | upcc, or custom (then the explicit intrinsics and pose "
            "below are used; with a preset they are ignored, with a warning)",
        )
        self.parameter("focal_length", intr.focal_length, "focal length f (custom)", "m",
                       minimum=0.0)
        self.parameter("scale_u", intr.scale_u, "pixels per metre along u, u_k (custom)", "px/m",
                       minimum=0.0)
        self.parameter("scale_v", intr.scale_v, "pixels per metre along v, v_k (custom)", "px/m",
                       minimum=0.0)
        self.parameter("principal_u", intr.principal_u, "principal point u_o (custom)", "px")
        self.parameter("principal_v", intr.principal_v, "principal point v_o (custom)", "px")
        self.parameter("skew_angle", intr.skew_angle,
                       "angle ε between the image axes, π/2 = no skew (custom)", "rad",
                       minimum=0.0, maximum=math.pi)
        for axis, value in zip("xyz", pose.position, strict=True):
            self.parameter(f"position_{axis}", float(value),
                           f"camera position in the base frame, {axis} (custom)", "m")
        self.parameter("roll", pose.roll, "camera roll, R = Rz(yaw) Ry(pitch) Rx(roll) (custom)",
                       "rad")
        self.parameter("pitch", pose.pitch, "camera pitch (custom)", "rad")
        self.parameter("yaw", pose.yaw, "camera yaw (custom)", "rad")
        self.parameter("image_width", _PCC.image_width, "image width", "px", minimum=0.0)
        self.parameter("image_height", _PCC.image_height, "image height", "px", minimum=0.0)
        self.parameter("noise_std", 0.0, "standard deviation of Gaussian pixel noise (0 = off)",
                       "px", minimum=0.0)
        self.parameter("noise_seed", 0, "seed of the pixel-noise generator", kind="Integer",
                       minimum=0)
        self.parameter("quantization", 0.0, "pixel quantisation step (0 = off)", "px",
                       minimum=0.0)
        self.parameter("latency_frames", 0, "frames of latency between capture and output",
                       kind="Integer", minimum=0)
        self.input("x_p", 0.4, "feature point on the floor, x", "m")
        self.input("y_p", 0.1, "feature point on the floor, y", "m")
        held = " (held while visible is false; 0 before the first visible frame)"
        self.output("u", 0.0, f"image point u of the feature point{held}", "px")
        self.output("v", 0.0, f"image point v of the feature point{held}", "px")
        self.output("visible", False,
                    "feature point in front of the camera and inside the image", kind="Boolean")
        self.output("depth", 0.0, "true depth of the feature point (logging only)", "m")

    def setup(self) -> None:
        p = self.values
        preset = str(self.choice_value("preset")).lower()  # preset, or preset_code
        if preset == "custom":
            self.camera = Camera(
                Intrinsics(p["focal_length"], p["scale_u"], p["scale_v"], p["principal_u"],
                           p["principal_v"], p["skew_angle"]),
                CameraPose((p["position_x"], p["position_y"], p["position_z"]),
                           p["roll"], p["pitch"], p["yaw"]),
                p["image_width"], p["image_height"],
            )
        else:
            try:
                base = camera_from_preset(preset)
            except ValueError as exc:
                raise ValueError(f"preset: {exc} (or 'custom')") from None
            self.camera = Camera(base.intrinsics, base.pose, p["image_width"], p["image_height"])
        for name in ("noise_std", "quantization"):
            if not p[name] >= 0.0:
                raise ValueError(f"{name} must be >= 0, got {p[name]!r}")
        if p["latency_frames"] < 0:
            raise ValueError(f"latency_frames must be >= 0, got {p['latency_frames']!r}")
        if p["noise_seed"] < 0:
            raise ValueError(f"noise_seed must be >= 0, got {p['noise_seed']!r}")
        # Python's Mersenne Twister (seeded, part of the FMU state): no numpy at run time
        self.rng = random.Random(int(p["noise_seed"]))
        self.history: deque = deque(maxlen=int(p["latency_frames"]))
        self.last_visible_uv = (0.0, 0.0)
        self.was_visible = True
        self.seen = False  # a visible frame has been output
        self.frame_noise = self._draw_noise()
        self._last_frame: tuple | None = None  # (what the last frame was made of, the frame)

    def parameter_warnings(self) -> list[str]:
        preset = str(self.choice_value("preset"))
        ignored = camera_parameters_ignored(
            preset, self.changed_parameters(CUSTOM_CAMERA_PARAMETERS))
        if not ignored:
            return []
        given = ", ".join(f"{n} = {self.values[n]!r}" for n in ignored)
        return [f"parameters ignored with preset = {preset!r}: {given}; a preset fixes the pose "
                "and intrinsics (set preset = 'custom' to use explicit ones)"]

    def _draw_noise(self) -> tuple[float, float]:
        std = self.values["noise_std"]
        if std <= 0.0:
            return (0.0, 0.0)
        return self.rng.gauss(0.0, std), self.rng.gauss(0.0, std)

    def _live_frame(self) -> tuple[float, float, bool, float]:
        """(u, v, visible, depth) of the frame at the current communication point.

        fmi2DoStep needs the frame its outputs showed: it is taken again only if one of what it
        is made of (inputs, noise, held point, camera) is not the very object it was made from."""
        p = self.values
        x, y = p["x_p"], p["y_p"]
        made = (x, y, self.frame_noise, self.last_visible_uv, self.camera)
        last = self._last_frame
        if last is not None and all(map(operator.is_, made, last[0])):
            return last[1]
        u, v, depth, visible = self.camera.observe(x, y, self.frame_noise, p["quantization"])
        frame = (u, v, True, depth) if visible else (*self.last_visible_uv, False, depth)
        self._last_frame = (made, frame)
        return frame

    def update_outputs(self) -> None:
        live = self._live_frame()
        frames = [*self.history, live]
        latency = int(self.values["latency_frames"])
        u, v, visible, depth = frames[max(0, len(frames) - 1 - latency)]
        out = self.values
        out["u"], out["v"], out["visible"], out["depth"] = u, v, visible, depth
        if visible != self.was_visible and not self.in_initialization:  # once, at its end
            if visible:
                again = " again" if self.seen else ""
                self.log_info(f"t={self.time:.6g}: feature point visible{again} at ({u:.6g}, {v:.6g})")
            else:
                p = self.values
                why = self.camera.visibility_problem(p["x_p"], p["y_p"], self.frame_noise,
                                                     p["quantization"])
                held = ("u and v hold the last visible frame" if self.seen else
                        "no visible frame yet: u and v are 0, not a measurement")
                self.log_warning(
                    f"t={self.time:.6g}: feature point (x_p={p['x_p']:.6g}, y_p={p['y_p']:.6g}) "
                    f"is not visible ({why or f'in the frame {latency} frames ago'}): "
                    f"visible=false, {held}"
                )
            self.was_visible = visible
        if visible:
            self.seen = True

    def advance(self, t: float, h: float) -> None:
        live = self._live_frame()
        if live[2]:
            self.last_visible_uv = (live[0], live[1])
        self.history.append(live)
        self.frame_noise = self._draw_noise()
