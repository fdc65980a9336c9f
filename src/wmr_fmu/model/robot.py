"""Differential-drive robot: kinematics (1)-(5), reduced dynamics (19), disturbance (58).

Dynamics (our choice; the paper only cites [38]): (x_b, y_b) is the axle midpoint, the centre of
mass sits a ahead of it, friction is viscous:

    M̄ τ̇_K + V̄ τ_K + F τ_K = τ_D + f,                                          (19), (58)
    M̄ = diag(m, I_c + m a²),  V̄ = [[0, −m a ω], [m a ω, 0]],  F = diag(f_v, f_ω),  B̄ = I, Ḡ = 0

with τ_K = [v, ω] and τ_D = [force N, torque N·m]. Friction stays out of V̄ so that Ṁ̄ − 2V̄ is
skew-symmetric (Property 3).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ._checks import require_finite, require_non_negative, require_positive
from .choices import PLANT_MODE

if TYPE_CHECKING:
    import numpy as np

#: The plant modes (the table: :data:`.choices.PLANT_MODE`).
PLANT_MODES: tuple[str, ...] = PLANT_MODE.names


@dataclass(frozen=True)
class RobotParameters:
    """True robot parameters (never visible to the controllers)."""

    mass: float = 10.0
    inertia: float = 0.5
    com_offset: float = 0.05
    friction_linear: float = 1.0
    friction_angular: float = 0.1
    feature_offset: float = 0.3

    def __post_init__(self) -> None:
        require_positive("mass", self.mass)
        require_positive("inertia", self.inertia)
        require_finite("com_offset", self.com_offset)
        require_non_negative("friction_linear", self.friction_linear)
        require_non_negative("friction_angular", self.friction_angular)
        require_positive("feature_offset", self.feature_offset)

    @property
    def rotational_inertia(self) -> float:
        """I_c + m a², the inertia about the axle midpoint."""
        return self.inertia + self.mass * self.com_offset**2

    def phi_d_values(self) -> tuple[float, float, float, float, float]:
        """Dynamics parameter vector φ_d = [m, m a, I_c + m a², f_v, f_ω] of (22)."""
        return (
            self.mass,
            self.mass * self.com_offset,
            self.rotational_inertia,
            self.friction_linear,
            self.friction_angular,
        )

    def phi_d(self) -> np.ndarray:
        """φ_d of (22) as a numpy array."""
        import numpy as np

        return np.array(self.phi_d_values())

    def inertia_matrix(self) -> np.ndarray:
        """M̄ of (19)."""
        import numpy as np

        return np.diag([self.mass, self.rotational_inertia])

    def coriolis_matrix(self, omega: float) -> np.ndarray:
        """V̄(θ, θ̇) of (19)."""
        import numpy as np

        ma = self.mass * self.com_offset
        return np.array([[0.0, -ma * omega], [ma * omega, 0.0]])

    def friction_matrix(self) -> np.ndarray:
        """F = diag(f_v, f_ω)."""
        import numpy as np

        return np.diag([self.friction_linear, self.friction_angular])


@dataclass(frozen=True)
class ActuatorLimits:
    """Symmetric actuator limits; 0 (or inf) means unlimited."""

    max_force: float = 0.0
    max_torque: float = 0.0
    max_linear_velocity: float = 0.0
    max_angular_velocity: float = 0.0

    def __post_init__(self) -> None:
        for name in ("max_force", "max_torque", "max_linear_velocity", "max_angular_velocity"):
            value = float(getattr(self, name))
            if math.isnan(value) or value < 0.0:
                raise ValueError(f"{name} must be >= 0 (0 = unlimited), got {value!r}")


def _active_limit(limit: float) -> float | None:
    """``limit`` if it limits (clip to [−limit, limit]), None if it means unlimited (0 or inf)."""
    return None if limit <= 0.0 or math.isinf(limit) else limit


def feature_point(xb: float, yb: float, theta: float, d: float) -> tuple[float, float]:
    """Feature point on the floor, x = [x_b + d cos θ, y_b + d sin θ] (4)."""
    return xb + d * math.cos(theta), yb + d * math.sin(theta)


def feature_velocity(theta: float, d: float, v: float, omega: float) -> tuple[float, float]:
    """ẋ = [[cos θ, −d sin θ], [sin θ, d cos θ]] τ_K (5)."""
    c, s = math.cos(theta), math.sin(theta)
    return c * v - d * s * omega, s * v + d * c * omega


def unicycle_rates(theta: float, v: float, omega: float) -> tuple[float, float, float]:
    """(ẋ_b, ẏ_b, θ̇) = (v cos θ, v sin θ, ω), kinematics (1)-(2); satisfies (3)."""
    return v * math.cos(theta), v * math.sin(theta), omega


def dynamics_acceleration(
    robot: RobotParameters, v: float, omega: float, force: float, torque: float,
    disturbance_force: float = 0.0, disturbance_torque: float = 0.0,
) -> tuple[float, float]:
    """τ̇_K = M̄⁻¹(τ_D + f − V̄ τ_K − F τ_K), the reduced dynamics (19) with disturbance (58)."""
    ma = robot.mass * robot.com_offset
    v_dot = (force + disturbance_force + ma * omega * omega - robot.friction_linear * v) / robot.mass
    omega_dot = (
        torque + disturbance_torque - ma * omega * v - robot.friction_angular * omega
    ) / robot.rotational_inertia
    return v_dot, omega_dot


def sinusoidal_disturbance(
    t: float, amplitude: float = 3.0, rate: float = 1.0, phase: float = 0.0
) -> tuple[float, float]:
    """The disturbance of (58): f = [A sin(r t + φ), A cos(r t + φ)] (paper: A = 3, r = 1, φ = 0)."""
    a = rate * t + phase
    return amplitude * math.sin(a), amplitude * math.cos(a)


@dataclass(frozen=True)
class SinusoidalDisturbance:
    """Built-in disturbance (58) f(t) = [A sin(r t + φ), A cos(r t + φ)] on the reduced dynamics."""

    amplitude: float = 3.0
    rate: float = 1.0
    phase: float = 0.0

    def __post_init__(self) -> None:
        require_finite("disturbance_amplitude", self.amplitude)
        require_finite("disturbance_rate", self.rate)
        require_finite("disturbance_phase", self.phase)

    def __call__(self, t: float) -> tuple[float, float]:
        return sinusoidal_disturbance(t, self.amplitude, self.rate, self.phase)


def dynamics_constants(robot: RobotParameters) -> tuple[float, float, float, float, float]:
    """(m, m a, I_c + m a², f_v, f_ω): the constants of the reduced dynamics (19), computed as
    :meth:`PlantModel.derivative` computes them."""
    return (robot.mass, robot.mass * robot.com_offset, robot.rotational_inertia,
            robot.friction_linear, robot.friction_angular)


def rk4_dynamic(
    state: Sequence[float], t0: float, h: float, substeps: int, u1: float, u2: float,
    f1: float, f2: float, constants: tuple[float, float, float, float, float],
    disturbance: SinusoidalDisturbance | None,
) -> list[float]:
    """``substeps`` classical RK4 steps over h of the reduced dynamics (19) with the disturbance
    (58): the state [x_b, y_b, θ, v, ω] after them, from t0 with τ_D = (u1, u2) (saturated by
    the caller) and f = (f1, f2) held, plus ``disturbance`` f(t) at every stage time.

    Exactly :meth:`PlantModel.derivative` in :meth:`PlantModel.step`'s RK4 loop, written out for
    speed (the plant of ``tcc`` steps at 10 kHz): the same floating-point operations in the same
    order, with the stage states' x_b, y_b (which no derivative reads) not formed, the
    disturbance evaluated as :func:`sinusoidal_disturbance` does and the robot's constants
    (:func:`dynamics_constants`) computed once. ``tests/test_model_fast_paths.py`` checks it
    bit for bit.
    """
    m, ma, inertia, fv, fw = constants
    sin, cos = math.sin, math.cos
    xb, yb, th, v, w = state
    dt = h / substeps
    half = 0.5 * dt
    sixth = dt / 6.0
    fa1 = fb1 = fc1 = f1
    fa2 = fb2 = fc2 = f2
    for k in range(substeps):
        if disturbance is not None:
            amp, rate, phase = disturbance.amplitude, disturbance.rate, disturbance.phase
            ts = t0 + k * dt
            a, b, e = rate * ts + phase, rate * (ts + half) + phase, rate * (ts + dt) + phase
            fa1, fa2 = f1 + amp * sin(a), f2 + amp * cos(a)
            fb1, fb2 = f1 + amp * sin(b), f2 + amp * cos(b)
            fc1, fc2 = f1 + amp * sin(e), f2 + amp * cos(e)
        # k1 at (θ, v, ω)
        c, s = cos(th), sin(th)
        k1x, k1y = v * c, v * s
        k1v = (u1 + fa1 + ma * w * w - fv * v) / m
        k1w = (u2 + fa2 - ma * w * v - fw * w) / inertia
        # k2 at x + h/2 k1
        th2, v2, w2 = th + half * w, v + half * k1v, w + half * k1w
        c, s = cos(th2), sin(th2)
        k2x, k2y = v2 * c, v2 * s
        k2v = (u1 + fb1 + ma * w2 * w2 - fv * v2) / m
        k2w = (u2 + fb2 - ma * w2 * v2 - fw * w2) / inertia
        # k3 at x + h/2 k2
        th3, v3, w3 = th + half * w2, v + half * k2v, w + half * k2w
        c, s = cos(th3), sin(th3)
        k3x, k3y = v3 * c, v3 * s
        k3v = (u1 + fb1 + ma * w3 * w3 - fv * v3) / m
        k3w = (u2 + fb2 - ma * w3 * v3 - fw * w3) / inertia
        # k4 at x + h k3
        th4, v4, w4 = th + dt * w3, v + dt * k3v, w + dt * k3w
        c, s = cos(th4), sin(th4)
        k4x, k4y = v4 * c, v4 * s
        k4v = (u1 + fc1 + ma * w4 * w4 - fv * v4) / m
        k4w = (u2 + fc2 - ma * w4 * v4 - fw * w4) / inertia
        xb = xb + sixth * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
        yb = yb + sixth * (k1y + 2.0 * k2y + 2.0 * k3y + k4y)
        th, v, w = (th + sixth * (w + 2.0 * w2 + 2.0 * w3 + w4),
                    v + sixth * (k1v + 2.0 * k2v + 2.0 * k3v + k4v),
                    w + sixth * (k1w + 2.0 * k2w + 2.0 * k3w + k4w))
    return [xb, yb, th, v, w]


class PlantModel:
    """The robot as a fixed-step RK4 system, in kinematic or dynamic mode.

    State: [x_b, y_b, θ, v, ω].

    - ``kinematic``: inputs (v_cmd, ω_cmd), saturated by the velocity limits and applied through a
      first-order lag of time constant ``actuator_time_constant`` (0 = ideal: v, ω follow the
      command at once).
    - ``dynamic``: inputs (force, torque) = τ_D, saturated by the force/torque limits, plus the
      disturbance f of (58) — an external input held over the step, plus the optional built-in
      ``disturbance`` f(t), evaluated at every RK4 stage time — through the reduced dynamics (19).

    Inputs are held constant over a call to :meth:`step`, which integrates ``substeps`` RK4 steps.
    """

    __slots__ = ("_constants", "_disturbance_terms", "_input_limits", "_lag", "disturbance",
                 "limits", "mode", "rk4_kernel", "robot", "state", "time", "time_constant")

    def __init__(
        self,
        robot: RobotParameters,
        mode: str = "kinematic",
        *,
        x0: float = 0.1,
        y0: float = 0.1,
        theta0: float = 0.0,
        v0: float = 0.0,
        omega0: float = 0.0,
        actuator_time_constant: float = 0.0,
        limits: ActuatorLimits | None = None,
        disturbance: SinusoidalDisturbance | None = None,
    ) -> None:
        if mode not in PLANT_MODES:
            raise ValueError(f"mode must be one of {list(PLANT_MODES)}, got {mode!r}")
        for name, value in (("x0", x0), ("y0", y0), ("theta0", theta0), ("v0", v0), ("omega0", omega0)):
            require_finite(name, value)
        self.time_constant = require_non_negative("actuator_time_constant", actuator_time_constant)
        self.robot = robot
        self.mode = mode
        self.limits = limits or ActuatorLimits()
        self.disturbance = disturbance if mode == "dynamic" else None
        self._lag = mode == "kinematic" and self.time_constant > 0.0
        self.state = [float(x0), float(y0), float(theta0), float(v0), float(omega0)]
        self.time = 0.0
        # fixed at construction (robot, mode and limits are): per step only the arithmetic
        self._constants = dynamics_constants(robot)
        dist = self.disturbance
        self._disturbance_terms = (None if dist is None else
                                   (dist.amplitude, dist.rate, dist.phase))
        #: None, or :func:`rk4_dynamic` with the disturbance given as (A, r, φ) or None,
        #: returning the same list bit for bit, or None where it declines (then rk4_dynamic runs):
        #: e.g. a compiled one given by the FMU layer
        self.rk4_kernel: Callable[..., list[float] | None] | None = None
        lim = self.limits
        self._input_limits = (
            (_active_limit(lim.max_linear_velocity), _active_limit(lim.max_angular_velocity))
            if mode == "kinematic" else
            (_active_limit(lim.max_force), _active_limit(lim.max_torque)))

    def saturated_inputs(self, u1: float, u2: float) -> tuple[float, float]:
        """The inputs clipped to the velocity (kinematic) or force/torque (dynamic) limits."""
        l1, l2 = self._input_limits
        # max(−l, min(l, u)) by comparisons: what min and max return, NaN (→ l) included
        if l1 is not None:
            u1 = u1 if u1 < l1 else l1
            u1 = u1 if u1 > -l1 else -l1
        if l2 is not None:
            u2 = u2 if u2 < l2 else l2
            u2 = u2 if u2 > -l2 else -l2
        return u1, u2

    def derivative(
        self, state: list[float], u1: float, u2: float, f1: float, f2: float
    ) -> tuple[float, float, float, float, float]:
        """Time derivative of the state for (already saturated) inputs and disturbance."""
        _, _, theta, v, omega = state
        c, s = math.cos(theta), math.sin(theta)
        if self.mode == "kinematic":
            if self._lag:
                k = 1.0 / self.time_constant
                return v * c, v * s, omega, k * (u1 - v), k * (u2 - omega)
            # Ideal actuator: v, ω are set to the command at the start of the step.
            return u1 * c, u1 * s, u2, 0.0, 0.0
        r = self.robot
        ma = r.mass * r.com_offset
        v_dot = (u1 + f1 + ma * omega * omega - r.friction_linear * v) / r.mass
        w_dot = (u2 + f2 - ma * omega * v - r.friction_angular * omega) / r.rotational_inertia
        return v * c, v * s, omega, v_dot, w_dot

    def step(
        self, h: float, u1: float, u2: float, f1: float = 0.0, f2: float = 0.0, substeps: int = 1,
        t: float | None = None,
    ) -> list[float]:
        """Advance by h from time t (default: the plant's own clock) with inputs held:
        ``substeps`` classical RK4 steps. Returns the state."""
        u1, u2 = self.saturated_inputs(u1, u2)
        x = self.state
        if self.mode == "dynamic":  # the same RK4, written out (rk4_dynamic)
            t0 = self.time if t is None else t
            kernel = self.rk4_kernel
            new = (None if kernel is None else
                   kernel(x, t0, h, substeps, u1, u2, f1, f2, self._constants,
                          self._disturbance_terms))
            if new is None:
                new = rk4_dynamic(x, t0, h, substeps, u1, u2, f1, f2, self._constants,
                                  self.disturbance)
            self.state = x = new
            self.time = t0 + h
            return x
        if self.mode == "kinematic" and not self._lag:
            x[3], x[4] = u1, u2
        t0 = self.time if t is None else t
        dt = h / substeps
        half = 0.5 * dt
        deriv = self.derivative
        dist = self.disturbance
        for k in range(substeps):
            if dist is None:
                fa1 = fb1 = fc1 = f1
                fa2 = fb2 = fc2 = f2
            else:
                ts = t0 + k * dt
                da, db, dc = dist(ts), dist(ts + half), dist(ts + dt)
                fa1, fa2 = f1 + da[0], f2 + da[1]
                fb1, fb2 = f1 + db[0], f2 + db[1]
                fc1, fc2 = f1 + dc[0], f2 + dc[1]
            k1 = deriv(x, u1, u2, fa1, fa2)
            x2 = [x[i] + half * k1[i] for i in range(5)]
            k2 = deriv(x2, u1, u2, fb1, fb2)
            x3 = [x[i] + half * k2[i] for i in range(5)]
            k3 = deriv(x3, u1, u2, fb1, fb2)
            x4 = [x[i] + dt * k3[i] for i in range(5)]
            k4 = deriv(x4, u1, u2, fc1, fc2)
            x = [x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in range(5)]
        self.state = x
        self.time = t0 + h
        return x

    def feature_point(self) -> tuple[float, float]:
        xb, yb, theta = self.state[0], self.state[1], self.state[2]
        return feature_point(xb, yb, theta, self.robot.feature_offset)
