"""AVSKC: adaptive visual servoing kinematic controller (24) with adaptation (32)-(37).

(24) contains the estimated depth rate ẑ̇ = N̂_b τ_K, which itself contains τ_K; solved exactly:

    [N̂_a − ½(y + y_d) N̂_b] τ_K = ẑ ẏ_d − α Δy,        Δy = y − y_d.

Adaptation (corrected signs, see math notes; Δφ = φ − φ̂):

    U_a = +Φ_a⁻¹ E_Kaᵀ(θ, τ_K) Δy                                                    (32)
    U_b = +Φ_b⁻¹ [E_Kbᵀ(θ, τ_K, −(y + y_d)/2) + Ē_Kbᵀ(θ, x_b, y_b, −ẏ_d)] Δy        (34)
    φ̂̇ = proj{U}                                                              (33), (35)-(37)

With these V̇_k = −α|Δy|² for V_k of (29) while no bound is active.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from ._checks import require_finite, require_positive
from .projection import ParameterBox, integrate_projected, project_rates

Vec = Sequence[float]

#: Relative determinant below which an estimated interaction matrix counts as singular.
SINGULAR_TOLERANCE = 1e-9


class SingularInteractionError(ValueError):
    """The estimated interaction matrix is (numerically) singular: no finite command exists."""


def solve_2x2(
    m11: float, m12: float, m21: float, m22: float, b1: float, b2: float, what: str
) -> tuple[float, float]:
    """Solve a 2×2 system by Cramer's rule; raise :class:`SingularInteractionError` if singular."""
    det = m11 * m22 - m12 * m21
    scale = m11 * m11 + m12 * m12 + m21 * m21 + m22 * m22
    if not (abs(det) > SINGULAR_TOLERANCE * scale) or not math.isfinite(det):
        raise SingularInteractionError(
            f"{what} is singular (det = {float(det):.6g}, entries "
            f"[[{float(m11):.6g}, {float(m12):.6g}], [{float(m21):.6g}, {float(m22):.6g}]])"
        )
    inv = 1.0 / det
    return (m22 * b1 - m12 * b2) * inv, (m11 * b2 - m21 * b1) * inv


@dataclass(frozen=True)
class AvskcGains:
    """α of (24) and scalar adaptation gains Φ_a = Φ_a I, Φ_b = Φ_b I of (32)-(35)."""

    alpha: float = 10.0
    adaptation_gain_a: float = 1e4
    adaptation_gain_b: float = 1e4

    def __post_init__(self) -> None:
        require_positive("alpha", self.alpha)
        require_positive("adaptation_gain_a", self.adaptation_gain_a)
        require_positive("adaptation_gain_b", self.adaptation_gain_b)


def avskc_command(
    phi_a_hat: Vec, phi_b_hat: Vec, y: Vec, y_d: Vec, yd_dot: Vec,
    theta: float, xb: float, yb: float, alpha: float,
) -> tuple[float, float, float]:
    """Kinematic command τ_K = (v, ω) of (24) and the depth estimate ẑ it used."""
    c, s = math.cos(theta), math.sin(theta)
    a, b = phi_a_hat, phi_b_hat
    na11 = a[0] * c + a[1] * s
    na12 = -a[2] * s + a[3] * c
    na21 = a[4] * c + a[5] * s
    na22 = -a[6] * s + a[7] * c
    nb1 = b[0] * c + b[1] * s
    nb2 = -b[2] * s + b[3] * c
    z_hat = b[0] * xb + b[1] * yb + b[2] * c + b[3] * s + b[4]
    mu = 0.5 * (y[0] + y_d[0])
    mv = 0.5 * (y[1] + y_d[1])
    rhs1 = z_hat * yd_dot[0] - alpha * (y[0] - y_d[0])
    rhs2 = z_hat * yd_dot[1] - alpha * (y[1] - y_d[1])
    v, w = solve_2x2(
        na11 - mu * nb1, na12 - mu * nb2, na21 - mv * nb1, na22 - mv * nb2, rhs1, rhs2,
        "estimated interaction matrix N̂_a − ½(y + y_d) N̂_b of (24)",
    )
    return v, w, z_hat


def avskc_adaptation_rates(
    tau: Vec, y: Vec, y_d: Vec, yd_dot: Vec, theta: float, xb: float, yb: float,
    adaptation_gain_a: float, adaptation_gain_b: float,
) -> tuple[list[float], list[float]]:
    """Unprojected adaptation rates U_a (32) and U_b (34) (corrected signs)."""
    c, s = math.cos(theta), math.sin(theta)
    r = (tau[0] * c, tau[0] * s, -tau[1] * s, tau[1] * c)
    e1 = y[0] - y_d[0]
    e2 = y[1] - y_d[1]
    ka = 1.0 / adaptation_gain_a
    kb = 1.0 / adaptation_gain_b
    rates_a = [ka * ri * e1 for ri in r] + [ka * ri * e2 for ri in r]
    # E_Kbᵀ(θ, τ, ξ) Δy = (ξ·Δy) [r, 0] with ξ = −(y + y_d)/2
    xi_dot_e = -0.5 * ((y[0] + y_d[0]) * e1 + (y[1] + y_d[1]) * e2)
    # Ē_Kbᵀ(θ, x_b, y_b, η) Δy = (η·Δy) [x_b, y_b, c, s, 1] with η = −ẏ_d
    eta_dot_e = -(yd_dot[0] * e1 + yd_dot[1] * e2)
    rates_b = [
        kb * (xi_dot_e * r[0] + eta_dot_e * xb),
        kb * (xi_dot_e * r[1] + eta_dot_e * yb),
        kb * (xi_dot_e * r[2] + eta_dot_e * c),
        kb * (xi_dot_e * r[3] + eta_dot_e * s),
        kb * eta_dot_e,
    ]
    return rates_a, rates_b


def avskc_rhs(
    phi_a_hat: Vec, phi_b_hat: Vec, y: Vec, y_d: Vec, yd_dot: Vec,
    theta: float, xb: float, yb: float,
    gains: AvskcGains, box_a: ParameterBox, box_b: ParameterBox,
) -> tuple[tuple[float, float], list[float], list[float], bool]:
    """Continuous-time AVSKC: command τ_K (24) and projected rates φ̂̇_a, φ̂̇_b (33), (35).

    Returns (τ_K, φ̂̇_a, φ̂̇_b, any_bound_active).
    """
    v, w, _ = avskc_command(phi_a_hat, phi_b_hat, y, y_d, yd_dot, theta, xb, yb, gains.alpha)
    ua, ub = avskc_adaptation_rates(
        (v, w), y, y_d, yd_dot, theta, xb, yb, gains.adaptation_gain_a, gains.adaptation_gain_b
    )
    pa, act_a = project_rates(phi_a_hat, ua, box_a)
    pb, act_b = project_rates(phi_b_hat, ub, box_b)
    return (v, w), pa, pb, act_a or act_b


class AvskcController:
    """Discrete-time AVSKC: state in, command out, adaptation integrated over the controller step.

    At each :meth:`step` the command τ_K is computed from the current estimates and measurement
    (and held by the caller for the step); then the estimates advance by dt·proj{U} (explicit
    Euler, clipped to the box). With ``adapt=False`` the estimates stay at their initial values:
    the same law with a fixed (uncalibrated) model, used as the baseline controller.
    """

    def __init__(
        self,
        gains: AvskcGains,
        box_a: ParameterBox,
        box_b: ParameterBox,
        phi_a_initial: Vec,
        phi_b_initial: Vec,
        *,
        adapt: bool = True,
    ) -> None:
        if len(box_a) != 8 or len(box_b) != 5:
            raise ValueError(f"phi_a needs 8 bounds and phi_b 5, got {len(box_a)} and {len(box_b)}")
        box_a.check_inside(phi_a_initial)
        box_b.check_inside(phi_b_initial)
        self.gains = gains
        self.box_a = box_a
        self.box_b = box_b
        self.adapt = adapt
        self.phi_a_initial = tuple(float(x) for x in phi_a_initial)
        self.phi_b_initial = tuple(float(x) for x in phi_b_initial)
        self.reset()

    def reset(self) -> None:
        """Back to the initial estimates and a zero command."""
        self.phi_a = list(self.phi_a_initial)
        self.phi_b = list(self.phi_b_initial)
        self.command = (0.0, 0.0)
        self.depth_estimate = 0.0
        self.image_error = (0.0, 0.0)
        self.projection_active = False
        self._cache: tuple[tuple[float, ...], tuple[float, float, float]] | None = None

    def evaluate(
        self, y: Vec, y_d: Vec, yd_dot: Vec, theta: float, xb: float, yb: float
    ) -> tuple[float, float, float]:
        """(v, ω, ẑ) of (24) for this sample from the current estimates, changing nothing.

        The result is cached: a following :meth:`step` with the same measurement reuses it.
        """
        key = (y[0], y[1], y_d[0], y_d[1], yd_dot[0], yd_dot[1], theta, xb, yb)
        cached = self._cache
        if cached is not None and cached[0] == key:
            return cached[1]
        result = avskc_command(self.phi_a, self.phi_b, y, y_d, yd_dot, theta, xb, yb,
                               self.gains.alpha)
        self._cache = (key, result)
        return result

    def check_depth(self, theta: float, xb: float, yb: float) -> None:
        """Raise ``ValueError`` if the estimated depth at the robot position is not positive."""
        b = self.phi_b
        z = b[0] * xb + b[1] * yb + b[2] * math.cos(theta) + b[3] * math.sin(theta) + b[4]
        if not z > 0.0:
            raise ValueError(f"estimated depth at the robot position is {z!r} <= 0 (phi_b initial)")

    def step(
        self, dt: float, y: Vec, y_d: Vec, yd_dot: Vec, theta: float, xb: float, yb: float
    ) -> tuple[float, float]:
        """Command for this sample, then advance the estimates over dt. Returns (v, ω)."""
        g = self.gains
        v, w, z_hat = self.evaluate(y, y_d, yd_dot, theta, xb, yb)
        self._cache = None  # the estimates change below
        self.command = (v, w)
        self.depth_estimate = z_hat
        self.image_error = (y[0] - y_d[0], y[1] - y_d[1])
        if self.adapt:
            ua, ub = avskc_adaptation_rates(
                (v, w), y, y_d, yd_dot, theta, xb, yb, g.adaptation_gain_a, g.adaptation_gain_b
            )
            act_a = integrate_projected(self.phi_a, ua, self.box_a, dt)
            act_b = integrate_projected(self.phi_b, ub, self.box_b, dt)
            self.projection_active = act_a or act_b
        return v, w

    # State for FMU get/set (plain floats; order documented here).
    def get_state(self) -> list[float]:
        """[φ̂_a (8), φ̂_b (5), v, ω, ẑ, Δu, Δv, projection_active]."""
        return [
            *self.phi_a, *self.phi_b, *self.command, self.depth_estimate, *self.image_error,
            1.0 if self.projection_active else 0.0,
        ]

    def set_state(self, state: Vec) -> None:
        if len(state) != 19:
            raise ValueError(f"AVSKC state has 19 values, got {len(state)}")
        self.phi_a = [float(x) for x in state[:8]]
        self.phi_b = [float(x) for x in state[8:13]]
        self.command = (float(state[13]), float(state[14]))
        self.depth_estimate = float(state[15])
        self.image_error = (float(state[16]), float(state[17]))
        self.projection_active = bool(state[18])
        self._cache = None


def require_finite_vector(name: str, values: Vec) -> None:
    for i, x in enumerate(values, 1):
        require_finite(f"{name}_{i}", x)
