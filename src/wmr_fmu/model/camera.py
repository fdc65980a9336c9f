"""Pinhole camera with unknown intrinsics and pose: projection (6)-(7) and interaction matrix (8)-(9).

The camera pose is the camera frame expressed in the base frame, H = [R p; 0 1]; the extrinsic
transformation of the paper is T = H^-1 (Table 1) and the perspective projection matrix is
D = Omega T (6). The floor is z_b = 0, so only columns 1, 2 and 4 of D act on a floor point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._checks import require_finite, require_positive


def rot_x(angle: float) -> np.ndarray:
    """Rotation about the x axis, Rot(x, angle)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    """Rotation about the y axis, Rot(y, angle)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    """Rotation about the z axis, Rot(z, angle)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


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

    def matrix(self) -> np.ndarray:
        """Internal transformation matrix Ω ∈ R^{3×4} (standard form with skew angle ε)."""
        fu = self.focal_length * self.scale_u
        fv = self.focal_length * self.scale_v
        eps = self.skew_angle
        return np.array(
            [
                [fu, -fu / math.tan(eps), self.principal_u, 0.0],
                [0.0, fv / math.sin(eps), self.principal_v, 0.0],
                [0.0, 0.0, 1.0, 0.0],
            ]
        )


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

    def rotation(self) -> np.ndarray:
        return rot_z(self.yaw) @ rot_y(self.pitch) @ rot_x(self.roll)

    def homogeneous(self) -> np.ndarray:
        """H = [R p; 0 1], the camera pose in the base frame."""
        h = np.eye(4)
        h[:3, :3] = self.rotation()
        h[:3, 3] = self.position
        return h

    def extrinsic_matrix(self) -> np.ndarray:
        """T = H^-1, the homogeneous transformation from base frame to camera frame (Table 1)."""
        r = self.rotation()
        t = np.eye(4)
        t[:3, :3] = r.T
        t[:3, 3] = -r.T @ np.asarray(self.position, dtype=float)
        return t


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
        d = self.intrinsics.matrix() @ self.pose.extrinsic_matrix()
        # Round-off of cos(π) etc. leaves entries like 1e-14 where the exact value is 0; a zero
        # nominal parameter has the box {0} (math notes), so make such entries exactly zero.
        d[np.abs(d) < 1e-12 * np.max(np.abs(d))] = 0.0
        object.__setattr__(self, "_D", d)
        # Plain-float copies of the floor columns for the per-step hot path.
        object.__setattr__(
            self,
            "_floor",
            tuple(tuple(float(d[i, j]) for j in (0, 1, 3)) for i in range(3)),
        )

    @property
    def projection_matrix(self) -> np.ndarray:
        """Perspective projection matrix D = Ω T ∈ R^{3×4} (6)."""
        return self._D.copy()  # type: ignore[attr-defined]

    @property
    def floor_matrix(self) -> np.ndarray:
        """D̄ ∈ R^{3×2}: columns 1-2 of D, which multiply the floor coordinates (8)."""
        return self._D[:, :2].copy()  # type: ignore[attr-defined]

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

    def in_image(self, u: float, v: float) -> bool:
        """True when (u, v) lies inside the image rectangle [0, width] × [0, height]."""
        return 0.0 <= u <= self.image_width and 0.0 <= v <= self.image_height

    def interaction_matrix(self, y: tuple[float, float], theta: float, d: float) -> np.ndarray:
        """Depth-independent interaction matrix N(y, θ) = (D̄_{2×2} − y D̄_3^T) J(θ, d) (8)-(9).

        N is 2×2 (the paper's "R^{2×1}" in (8) is a misprint); ẏ = N τ_K / z.
        """
        dbar = self._D[:, :2]  # type: ignore[attr-defined]
        yv = np.asarray(y, dtype=float).reshape(2, 1)
        c, s = math.cos(theta), math.sin(theta)
        jac = np.array([[c, -d * s], [s, d * c]])
        return (dbar[:2, :] - yv @ dbar[2:3, :]) @ jac

    def require_in_front(self, xp: float, yp: float, what: str = "robot position") -> None:
        """Raise ``ValueError`` if the floor depth at (xp, yp) is ≤ 0."""
        z = self.depth(xp, yp)
        if not z > 0.0:
            raise ValueError(f"camera floor depth at the {what} ({xp!r}, {yp!r}) is {z!r} <= 0")


def feature_jacobian(theta: float, d: float) -> np.ndarray:
    """J(θ, d) of (5): ẋ = J τ_K for the feature point."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -d * s], [s, d * c]])


#: The paper's cameras (Table 1). PCC uses p_z = +3 (the printed −3 puts the floor behind the
#: camera, see math notes); UPCC tilts the camera by π/10 about x.
CAMERA_PRESETS: dict[str, Camera] = {
    "pcc": Camera(Intrinsics(), CameraPose(position=(1.0, 1.0, 3.0), roll=math.pi)),
    "upcc": Camera(Intrinsics(), CameraPose(position=(1.0, 1.0, 3.0), roll=math.pi - math.pi / 10)),
}


def camera_from_preset(name: str) -> Camera:
    """The named camera of Table 1 (``pcc`` or ``upcc``)."""
    try:
        return CAMERA_PRESETS[name.lower()]
    except KeyError:
        raise ValueError(
            f"camera preset must be one of {sorted(CAMERA_PRESETS)}, got {name!r}"
        ) from None
