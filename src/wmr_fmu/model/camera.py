"""Pinhole camera with unknown intrinsics and pose: projection (6)-(7) and interaction matrix (8)-(9).

The camera pose is the camera frame expressed in the base frame, H = [R p; 0 1]; the extrinsic
transformation of the paper is T = H^-1 (Table 1) and the perspective projection matrix is
D = Omega T (6). The floor is z_b = 0, so only columns 1, 2 and 4 of D act on a floor point.

The FMUs run this module without numpy (plain-float matrices; numpy is imported only by the
methods that return arrays, for tests and the reference simulation): a pythonfmu FMU that
imports numpy can abort its host at exit (numpy's bundled libgfortran finaliser after the
embedded interpreter is gone), and a non-Python host then needs nothing but a Python.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING

from ._checks import require_finite, require_positive
from .choices import CAMERA_PRESET

if TYPE_CHECKING:
    import numpy as np

Matrix = tuple[tuple[float, ...], ...]


def _matmul(a: Matrix, b: Matrix) -> Matrix:
    return tuple(
        tuple(sum(a[i][k] * b[k][j] for k in range(len(b))) for j in range(len(b[0])))
        for i in range(len(a))
    )


def _array(m: Matrix) -> np.ndarray:
    import numpy as np

    return np.array(m, dtype=float)


def rotation_x(angle: float) -> Matrix:
    """Rot(x, angle) as plain floats."""
    c, s = math.cos(angle), math.sin(angle)
    return ((1.0, 0.0, 0.0), (0.0, c, -s), (0.0, s, c))


def rotation_y(angle: float) -> Matrix:
    """Rot(y, angle) as plain floats."""
    c, s = math.cos(angle), math.sin(angle)
    return ((c, 0.0, s), (0.0, 1.0, 0.0), (-s, 0.0, c))


def rotation_z(angle: float) -> Matrix:
    """Rot(z, angle) as plain floats."""
    c, s = math.cos(angle), math.sin(angle)
    return ((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))


def rot_x(angle: float) -> np.ndarray:
    """Rotation about the x axis, Rot(x, angle)."""
    return _array(rotation_x(angle))


def rot_y(angle: float) -> np.ndarray:
    """Rotation about the y axis, Rot(y, angle)."""
    return _array(rotation_y(angle))


def rot_z(angle: float) -> np.ndarray:
    """Rotation about the z axis, Rot(z, angle)."""
    return _array(rotation_z(angle))


@dataclass(frozen=True)
class Intrinsics:
    """Intrinsic parameters of Table 1: f [m], u_k, v_k [px/m], u_o, v_o [px], skew angle ε [rad]."""

    focal_length: float = 0.04
    scale_u: float = 2000.0
    scale_v: float = 2000.0
    principal_u: float = 300.0
    principal_v: float = 300.0
    skew_angle: float = math.pi / 2

    def __post_init__(self) -> None:
        require_positive("focal_length", self.focal_length)
        require_positive("scale_u", self.scale_u)
        require_positive("scale_v", self.scale_v)
        require_finite("principal_u", self.principal_u)
        require_finite("principal_v", self.principal_v)
        require_finite("skew_angle", self.skew_angle)
        if not 0.0 < self.skew_angle < math.pi:
            raise ValueError(f"skew_angle must be in (0, pi), got {self.skew_angle!r}")

    def rows(self) -> Matrix:
        """Internal transformation matrix Ω ∈ R^{3×4} (standard form with skew angle ε)."""
        fu = self.focal_length * self.scale_u
        fv = self.focal_length * self.scale_v
        eps = self.skew_angle
        return (
            (fu, -fu / math.tan(eps), self.principal_u, 0.0),
            (0.0, fv / math.sin(eps), self.principal_v, 0.0),
            (0.0, 0.0, 1.0, 0.0),
        )

    def matrix(self) -> np.ndarray:
        """Ω as a numpy array."""
        return _array(self.rows())


@dataclass(frozen=True)
class CameraPose:
    """Camera frame in the base frame: position p [m] and rotation R = Rz(yaw) Ry(pitch) Rx(roll)."""

    position: tuple[float, float, float] = (1.0, 1.0, 3.0)
    roll: float = math.pi
    pitch: float = 0.0
    yaw: float = 0.0

    def __post_init__(self) -> None:
        if len(self.position) != 3:
            raise ValueError(f"position must have 3 elements, got {self.position!r}")
        for axis, value in zip("xyz", self.position, strict=True):
            require_finite(f"position_{axis}", value)
        for name in ("roll", "pitch", "yaw"):
            require_finite(name, getattr(self, name))

    def rotation_rows(self) -> Matrix:
        """R = Rz(yaw) Ry(pitch) Rx(roll) as plain floats."""
        return _matmul(_matmul(rotation_z(self.yaw), rotation_y(self.pitch)),
                       rotation_x(self.roll))

    def rotation(self) -> np.ndarray:
        return _array(self.rotation_rows())

    def homogeneous(self) -> np.ndarray:
        """H = [R p; 0 1], the camera pose in the base frame."""
        r = self.rotation_rows()
        p = self.position
        return _array((*((*r[i], float(p[i])) for i in range(3)), (0.0, 0.0, 0.0, 1.0)))

    def extrinsic_rows(self) -> Matrix:
        """T = H^-1 = [Rᵀ, −Rᵀp; 0 1], from base frame to camera frame (Table 1)."""
        r = self.rotation_rows()
        p = self.position
        rt = tuple(tuple(r[j][i] for j in range(3)) for i in range(3))
        t = tuple(-sum(rt[i][k] * p[k] for k in range(3)) for i in range(3))
        return (*(rt[i] + (t[i],) for i in range(3)), (0.0, 0.0, 0.0, 1.0))

    def extrinsic_matrix(self) -> np.ndarray:
        """T = H^-1, the homogeneous transformation from base frame to camera frame (Table 1)."""
        return _array(self.extrinsic_rows())


@dataclass(frozen=True)
class Camera:
    """A camera = intrinsics + pose, with its perspective projection matrix D = Ω T (6)."""

    intrinsics: Intrinsics = field(default_factory=Intrinsics)
    pose: CameraPose = field(default_factory=CameraPose)
    image_width: float = 600.0
    image_height: float = 600.0

    def __post_init__(self) -> None:
        require_positive("image_width", self.image_width)
        require_positive("image_height", self.image_height)
        d = _matmul(self.intrinsics.rows(), self.pose.extrinsic_rows())
        # Round-off of cos(π) etc. leaves entries like 1e-14 where the exact value is 0; a zero
        # nominal parameter has the box {0} (math notes), so make such entries exactly zero.
        tiny = 1e-12 * max(abs(x) for row in d for x in row)
        d = tuple(tuple(0.0 if abs(x) < tiny else float(x) for x in row) for row in d)
        object.__setattr__(self, "_D", d)
        # The floor columns (1, 2, 4) for the per-step hot path.
        object.__setattr__(self, "_floor", tuple((row[0], row[1], row[3]) for row in d))

    @property
    def projection_rows(self) -> Matrix:
        """Perspective projection matrix D = Ω T ∈ R^{3×4} (6), as plain floats."""
        return self._D  # type: ignore[attr-defined,no-any-return]

    @property
    def projection_matrix(self) -> np.ndarray:
        """Perspective projection matrix D = Ω T ∈ R^{3×4} (6)."""
        return _array(self._D)  # type: ignore[attr-defined]

    @property
    def floor_matrix(self) -> np.ndarray:
        """D̄ ∈ R^{3×2}: columns 1-2 of D, which multiply the floor coordinates (8)."""
        return _array(tuple(row[:2] for row in self._D))  # type: ignore[attr-defined]

    def depth(self, xp: float, yp: float) -> float:
        """Depth z = D_3^T [x; 0; 1] of a floor point (7)."""
        r3 = self._floor[2]  # type: ignore[attr-defined]
        return r3[0] * xp + r3[1] * yp + r3[2]

    def project(self, xp: float, yp: float) -> tuple[float, float, float]:
        """Image point (u, v) [px] and depth z [m] of the floor point (xp, yp): (6)-(7).

        Raises ``ValueError`` if the point is not in front of the camera (depth ≤ 0).
        """
        r1, r2, r3 = self._floor  # type: ignore[attr-defined]
        z = r3[0] * xp + r3[1] * yp + r3[2]
        if not z > 0.0:
            raise ValueError(
                f"floor point ({xp!r}, {yp!r}) has depth {z!r} <= 0: it is behind the camera"
            )
        u = (r1[0] * xp + r1[1] * yp + r1[2]) / z
        v = (r2[0] * xp + r2[1] * yp + r2[2]) / z
        return u, v, z

    def observe(
        self, xp: float, yp: float, noise: tuple[float, float] = (0.0, 0.0),
        quantization: float = 0.0,
    ) -> tuple[float, float, float, bool]:
        """A frame as the sensor delivers it: (u, v, depth, visible).

        The projection (6)-(7) plus pixel ``noise``, rounded to multiples of ``quantization``
        (0 = off). ``visible`` is false when the point is behind the camera (then u = v = 0) or
        the noisy, quantised point lies outside the image.
        """
        r1, r2, r3 = self._floor  # type: ignore[attr-defined]
        z = r3[0] * xp + r3[1] * yp + r3[2]
        if not z > 0.0:
            return 0.0, 0.0, z, False
        u = (r1[0] * xp + r1[1] * yp + r1[2]) / z + noise[0]
        v = (r2[0] * xp + r2[1] * yp + r2[2]) / z + noise[1]
        if quantization > 0.0:
            u = round(u / quantization) * quantization
            v = round(v / quantization) * quantization
        return u, v, z, self.in_image(u, v)

    def visibility_problem(
        self, xp: float, yp: float, noise: tuple[float, float] = (0.0, 0.0),
        quantization: float = 0.0,
    ) -> str | None:
        """Why the frame of the floor point (xp, yp) is not visible (``None`` when it is), for
        messages: behind the camera, or where it falls outside the image."""
        u, v, z, visible = self.observe(xp, yp, noise, quantization)
        if visible:
            return None
        if not z > 0.0:
            return f"behind the camera (depth {z:.6g} m)"
        return (f"outside the {self.image_width:g} x {self.image_height:g} px image, at "
                f"({u:.6g}, {v:.6g}) px")

    def in_image(self, u: float, v: float) -> bool:
        """True when (u, v) lies inside the image rectangle [0, width] × [0, height]."""
        return 0.0 <= u <= self.image_width and 0.0 <= v <= self.image_height

    def interaction_matrix(self, y: tuple[float, float], theta: float, d: float) -> np.ndarray:
        """Depth-independent interaction matrix N(y, θ) = (D̄_{2×2} − y D̄_3^T) J(θ, d) (8)-(9).

        N is 2×2 (the paper's "R^{2×1}" in (8) is a misprint); ẏ = N τ_K / z.
        """
        import numpy as np

        dbar = self.floor_matrix
        yv = np.asarray(y, dtype=float).reshape(2, 1)
        return (dbar[:2, :] - yv @ dbar[2:3, :]) @ feature_jacobian(theta, d)

    def require_in_front(self, xp: float, yp: float, what: str = "robot position") -> None:
        """Raise ``ValueError`` if the floor depth at (xp, yp) is ≤ 0."""
        z = self.depth(xp, yp)
        if not z > 0.0:
            raise ValueError(f"camera floor depth at the {what} ({xp!r}, {yp!r}) is {z!r} <= 0")


def feature_jacobian(theta: float, d: float) -> np.ndarray:
    """J(θ, d) of (5): ẋ = J τ_K for the feature point."""
    c, s = math.cos(theta), math.sin(theta)
    return _array(((c, -d * s), (s, d * c)))


#: The paper's cameras (Table 1). PCC uses p_z = +3 (the printed −3 puts the floor behind the
#: camera, see math notes); UPCC tilts the camera by π/10 about x.
CAMERA_PRESETS: dict[str, Camera] = {
    "pcc": Camera(Intrinsics(), CameraPose(position=(1.0, 1.0, 3.0), roll=math.pi)),
    "upcc": Camera(Intrinsics(), CameraPose(position=(1.0, 1.0, 3.0), roll=math.pi - math.pi / 10)),
}
if (*CAMERA_PRESETS, "custom") != CAMERA_PRESET.names:  # pragma: no cover - table out of step
    raise ImportError(f"choices.CAMERA_PRESET {CAMERA_PRESET.names} != presets {tuple(CAMERA_PRESETS)}")


#: CameraSensor parameters that describe the camera itself: used only with ``preset = "custom"``
#: (a named preset fixes every one of them; image size, noise, quantisation and latency apply to
#: every preset).
CUSTOM_CAMERA_PARAMETERS: tuple[str, ...] = (
    *(f.name for f in fields(Intrinsics)),
    "position_x", "position_y", "position_z",
    *(f.name for f in fields(CameraPose) if f.name != "position"),
)


def camera_parameters_ignored(preset: str, given: Iterable[str]) -> tuple[str, ...]:
    """The parameters among ``given`` that a camera with this ``preset`` ignores: the
    :data:`CUSTOM_CAMERA_PARAMETERS` unless the preset is ``custom`` (none for an unknown preset,
    which is an error of its own)."""
    if preset.lower() not in CAMERA_PRESETS:
        return ()
    return tuple(name for name in given if name in CUSTOM_CAMERA_PARAMETERS)


def angles_from_rotation(
    rotation: Iterable[Iterable[float]], tol: float = 1e-9
) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a rotation matrix R = Rz(yaw) Ry(pitch) Rx(roll), the pose angles
    the camera takes (pitch in [−π/2, π/2], roll and yaw in (−π, π]; at pitch = ±π/2, where only
    roll ∓ yaw is defined, yaw = 0).

    Raises ``ValueError`` unless R is 3×3 with finite entries, orthonormal and of determinant +1
    within ``tol``: a reflection or a scaled matrix is no camera pose.
    """
    rows = [list(row) for row in rotation]
    if len(rows) != 3 or any(len(row) != 3 for row in rows):
        raise ValueError(f"a rotation is a 3 x 3 matrix (3 rows of 3 numbers), got {rows!r}")
    r = [[require_finite(f"rotation[{i}][{j}]", x) for j, x in enumerate(row)]
         for i, row in enumerate(rows)]
    for i in range(3):
        for j in range(3):
            dot = sum(r[k][i] * r[k][j] for k in range(3))
            if abs(dot - (1.0 if i == j else 0.0)) > tol:
                raise ValueError(f"rotation is not orthonormal (column {i + 1} . column {j + 1} "
                                 f"= {dot:.12g}); give a proper rotation matrix")
    det = (r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
           - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
           + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]))
    if abs(det - 1.0) > tol:
        raise ValueError(f"rotation has determinant {det:.12g}, not +1: a reflection is no pose")
    s = max(-1.0, min(1.0, -r[2][0]))  # sin(pitch)
    pitch = math.asin(s) + 0.0  # + 0.0: no -0.0
    if math.hypot(r[0][0], r[1][0]) > 1e-12:
        roll = math.atan2(r[2][1], r[2][2])
        yaw = math.atan2(r[1][0], r[0][0])
    else:  # gimbal lock: yaw = 0, roll from the first row
        pitch = math.copysign(math.pi / 2, s)
        yaw = 0.0
        roll = math.atan2(r[0][1], r[1][1]) if s > 0 else math.atan2(-r[0][1], r[1][1])
    return roll, pitch, yaw


#: The CameraSensor parameters that make up a camera (the ``custom`` ones and the image size).
CAMERA_PARAMETERS: tuple[str, ...] = (*CUSTOM_CAMERA_PARAMETERS, "image_width", "image_height")


def camera_from_parameters(parameters: Mapping[str, object]) -> Camera:
    """The camera a CameraSensor with these parameters sees: ``preset`` (default ``pcc``) names a
    camera of Table 1 (only the image size applies), ``custom`` takes the intrinsics and pose from
    the parameters, each defaulting to the PCC value (the FMU's start values). ``preset_code``
    selects the preset as the FMU does (:meth:`.choices.Choice.resolve`)."""
    preset = str(CAMERA_PRESET.in_parameters(parameters)).lower()
    base = Camera() if preset == "custom" else camera_from_preset(preset)
    intr, pose = base.intrinsics, base.pose
    values: dict[str, float] = {
        "focal_length": intr.focal_length, "scale_u": intr.scale_u, "scale_v": intr.scale_v,
        "principal_u": intr.principal_u, "principal_v": intr.principal_v,
        "skew_angle": intr.skew_angle, "position_x": pose.position[0],
        "position_y": pose.position[1], "position_z": pose.position[2], "roll": pose.roll,
        "pitch": pose.pitch, "yaw": pose.yaw, "image_width": base.image_width,
        "image_height": base.image_height,
    }
    used = CAMERA_PARAMETERS if preset == "custom" else ("image_width", "image_height")
    for name in used:
        if name in parameters:
            value = parameters[name]
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name} must be a number, got {value!r}")
            values[name] = float(value)
    v = values
    return Camera(
        Intrinsics(v["focal_length"], v["scale_u"], v["scale_v"], v["principal_u"],
                   v["principal_v"], v["skew_angle"]),
        CameraPose((v["position_x"], v["position_y"], v["position_z"]), v["roll"], v["pitch"],
                   v["yaw"]),
        image_width=v["image_width"], image_height=v["image_height"],
    )


def camera_from_preset(name: str) -> Camera:
    """The named camera of Table 1 (``pcc`` or ``upcc``)."""
    try:
        return CAMERA_PRESETS[name.lower()]
    except KeyError:
        raise ValueError(
            f"camera preset must be one of {sorted(CAMERA_PRESETS)}, got {name!r}"
        ) from None
