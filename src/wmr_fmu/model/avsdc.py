"""AVSDC: adaptive visual servoing dynamic controller (39)-(51), with τ̇_r of (42) corrected.

    ẏ_r = ẏ_d − γ Δy                                                   (39)
    r_y = ẏ − ẏ_r                                                      (40)
    τ_r = N̂⁻¹ ẑ ẏ_r                                                    (41)
    τ̇_r = N̂⁻¹ (ẑ̇ ẏ_r + ẑ ÿ_r − N̂̇ τ_r),  ÿ_r = ÿ_d − γ (ẏ − ẏ_d)      (42, corrected)
    r_τ = τ_K − τ_r                                                    (43)
    τ_D = E_D(ω, τ_r, τ̇_r) φ̂_d − β_τ r_τ − N̂ᵀ β_y ẑ r_y     (B̄ = I)   (46)
    φ̂̇_d = −Φ_d⁻¹ E_Dᵀ(ω, τ_r, τ̇_r) r_τ                                (48)
    φ̂̇_a = proj{+Φ_a⁻¹ E_Kaᵀ(θ, τ_K) β_y ẑ r_y}                         (49), (51)
    φ̂̇_b = proj{−Φ_b⁻¹ [Ē_Kbᵀ(θ, x_b, y_b, ẏ) + E_Kbᵀ(θ, τ_K, y)] β_y ẑ r_y}   (50), (51 corrected)

N̂̇ and ẑ̇ include the adaptation rates (no algebraic loop: φ̂̇_a, φ̂̇_b do not depend on τ̇_r).
With these, V̇_D = −β_τ|r_τ|² − β_y ẑ²|r_y|² − r_τᵀ F r_τ + r_τᵀ f for V_D of (52) (with Φ_d).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

from ._checks import require_non_negative, require_positive
from .avskc import solve_2x2
from .choices import VELOCITY_ESTIMATOR
from .projection import ParameterBox, integrate_projected, project_rates

Vec = Sequence[float]

#: The image velocity estimators (the table: :data:`.choices.VELOCITY_ESTIMATOR`).
VELOCITY_ESTIMATORS: tuple[str, ...] = VELOCITY_ESTIMATOR.names


@dataclass(frozen=True)
class AvsdcGains:
    """Gains of (39)-(51): γ, β_τ, β_y and scalar adaptation gains Φ_a, Φ_b, Φ_d."""

    gamma: float = 5.0
    beta_tau: float = 5.0
    beta_y: float = 10.0
    adaptation_gain_a: float = 1e4
    adaptation_gain_b: float = 1e4
    adaptation_gain_d: float = 1e3

    def __post_init__(self) -> None:
        for name in ("gamma", "beta_tau", "adaptation_gain_a", "adaptation_gain_b",
                     "adaptation_gain_d"):
            require_positive(name, getattr(self, name))
        require_non_negative("beta_y", self.beta_y)


class AvsdcTerms(NamedTuple):
    """Everything one evaluation of the AVSDC computes."""

    force: float
    torque: float
    rates_a: list[float]
    rates_b: list[float]
    rates_d: list[float]
    depth_estimate: float
    r_y: tuple[float, float]
    r_tau: tuple[float, float]
    tau_r: tuple[float, float]
    tau_r_dot: tuple[float, float]
    projection_active: bool


def avsdc_terms(
    phi_a_hat: Vec, phi_b_hat: Vec, phi_d_hat: Vec,
    y: Vec, y_dot: Vec, y_d: Vec, yd_dot: Vec, yd_ddot: Vec,
    theta: float, xb: float, yb: float, v: float, omega: float,
    gains: AvsdcGains, box_a: ParameterBox, box_b: ParameterBox,
) -> AvsdcTerms:
    """Evaluate the AVSDC (39)-(51) at one instant (continuous-time right-hand side).

    Written for speed (it runs at every controller step, 5 kHz in ``tcc``) with every
    floating-point operation of the vector formulation in its order: vectors unpacked into
    locals, sums written out left to right (``sum`` of the 3.11 runtime starts from 0, hence the
    ``0.0 +``); ``tests/test_model_fast_paths.py`` checks it bit for bit against the vector form.
    """
    gamma = gains.gamma
    c, s = math.cos(theta), math.sin(theta)
    a0, a1, a2, a3, a4, a5, a6, a7 = phi_a_hat
    b0, b1, b2, b3, b4 = phi_b_hat
    p = phi_d_hat
    y1, y2 = y[0], y[1]
    yd1, yd2 = y_dot[0], y_dot[1]
    ydd1, ydd2 = yd_dot[0], yd_dot[1]
    # N̂_a, N̂_b (9) and ẑ (7), (14)
    na11 = a0 * c + a1 * s
    na12 = -a2 * s + a3 * c
    na21 = a4 * c + a5 * s
    na22 = -a6 * s + a7 * c
    nb1 = b0 * c + b1 * s
    nb2 = -b2 * s + b3 * c
    z_hat = b0 * xb + b1 * yb + b2 * c + b3 * s + b4
    n11 = na11 - y1 * nb1
    n12 = na12 - y1 * nb2
    n21 = na21 - y2 * nb1
    n22 = na22 - y2 * nb2
    e1, e2 = y1 - y_d[0], y2 - y_d[1]
    # (39), (40)
    yr1 = ydd1 - gamma * e1
    yr2 = ydd2 - gamma * e2
    ry1 = yd1 - yr1
    ry2 = yd2 - yr2
    what = "estimated interaction matrix N̂ of (41)"
    # (41), (43)
    tr1, tr2 = solve_2x2(n11, n12, n21, n22, z_hat * yr1, z_hat * yr2, what)
    rt1, rt2 = v - tr1, omega - tr2
    # Adaptation (49)-(51), projected; r = (v c, v s, −ω s, ω c)
    k = gains.beta_y * z_hat
    ky1, ky2 = k * ry1, k * ry2
    r0, r1, r2, r3 = v * c, v * s, -omega * s, omega * c
    ka = 1.0 / gains.adaptation_gain_a
    ua = [ka * r0 * ky1, ka * r1 * ky1, ka * r2 * ky1, ka * r3 * ky1,
          ka * r0 * ky2, ka * r1 * ky2, ka * r2 * ky2, ka * r3 * ky2]
    # [Ē_Kbᵀ(ẏ) + E_Kbᵀ(τ_K, y)] (β_y ẑ r_y) = (ẏ·k r_y) row + (y·k r_y) [r, 0],
    # row = [x_b, y_b, c, s, 1]
    ydot_k = yd1 * ky1 + yd2 * ky2
    y_k = y1 * ky1 + y2 * ky2
    kb = -1.0 / gains.adaptation_gain_b
    ub = [kb * (ydot_k * xb + y_k * r0), kb * (ydot_k * yb + y_k * r1),
          kb * (ydot_k * c + y_k * r2), kb * (ydot_k * s + y_k * r3), kb * ydot_k]
    rates_a, act_a = project_rates(phi_a_hat, ua, box_a)
    rates_b, act_b = project_rates(phi_b_hat, ub, box_b)
    # ẑ̇ = N̂_b τ_K + row · φ̂̇_b ;  N̂̇ = N̂̇_a − ẏ N̂_b − y N̂̇_b
    da0, da1, da2, da3, da4, da5, da6, da7 = rates_a
    db0, db1, db2, db3, db4 = rates_b
    z_hat_dot = nb1 * v + nb2 * omega + (0.0 + xb * db0 + yb * db1 + c * db2 + s * db3
                                         + 1.0 * db4)
    dna11 = da0 * c + da1 * s + (-a0 * s + a1 * c) * omega
    dna12 = -da2 * s + da3 * c + (-a2 * c - a3 * s) * omega
    dna21 = da4 * c + da5 * s + (-a4 * s + a5 * c) * omega
    dna22 = -da6 * s + da7 * c + (-a6 * c - a7 * s) * omega
    dnb1 = db0 * c + db1 * s + (-b0 * s + b1 * c) * omega
    dnb2 = -db2 * s + db3 * c + (-b2 * c - b3 * s) * omega
    dn11 = dna11 - yd1 * nb1 - y1 * dnb1
    dn12 = dna12 - yd1 * nb2 - y1 * dnb2
    dn21 = dna21 - yd2 * nb1 - y2 * dnb1
    dn22 = dna22 - yd2 * nb2 - y2 * dnb2
    # (42) corrected
    yrr1 = yd_ddot[0] - gamma * (yd1 - ydd1)
    yrr2 = yd_ddot[1] - gamma * (yd2 - ydd2)
    q1 = z_hat_dot * yr1 + z_hat * yrr1 - (dn11 * tr1 + dn12 * tr2)
    q2 = z_hat_dot * yr2 + z_hat * yrr2 - (dn21 * tr1 + dn22 * tr2)
    trd1, trd2 = solve_2x2(n11, n12, n21, n22, q1, q2, what)
    # (46): E_D(ω, τ_r, τ̇_r) φ̂_d − β_τ r_τ − N̂ᵀ β_y ẑ r_y, with
    # E_D = [[τ̇_r1, −ω τ_r2, 0, τ_r1, 0], [0, ω τ_r1, τ̇_r2, 0, τ_r2]] (22)
    ed12 = -omega * tr2
    ed22 = omega * tr1
    beta_tau = gains.beta_tau
    force = (trd1 * p[0] + ed12 * p[1] + tr1 * p[3]
             - beta_tau * rt1 - (n11 * ky1 + n21 * ky2))
    torque = (ed22 * p[1] + trd2 * p[2] + tr2 * p[4]
              - beta_tau * rt2 - (n12 * ky1 + n22 * ky2))
    # (48): −Φ_d⁻¹ E_Dᵀ r_τ (the zero entries of E_D kept: they fix the sign of a zero rate)
    kd = -1.0 / gains.adaptation_gain_d
    rates_d = [kd * (trd1 * rt1 + 0.0 * rt2), kd * (ed12 * rt1 + ed22 * rt2),
               kd * (0.0 * rt1 + trd2 * rt2), kd * (tr1 * rt1 + 0.0 * rt2),
               kd * (0.0 * rt1 + tr2 * rt2)]
    return AvsdcTerms(
        force, torque, rates_a, rates_b, rates_d, z_hat, (ry1, ry2), (rt1, rt2),
        (tr1, tr2), (trd1, trd2), act_a or act_b,
    )


class AvsdcSample(NamedTuple):
    """One evaluation of the discrete AVSDC: the law's terms and the image data it used."""

    terms: AvsdcTerms
    y_used: tuple[float, float]
    y_dot: tuple[float, float]
    frame: bool
    image_error: tuple[float, float]


class ImageVelocityEstimator:
    """Image velocity ẏ (and image point between frames) from what a real controller sees.

    The controller receives an image point that changes only when a camera frame arrives (every
    ``frame_period`` seconds; 0 = every controller step is a fresh frame). Two methods:

    - ``model``: at each frame the image point is taken as measured; between frames it is
      propagated with ẏ̂ = N̂(ŷ, θ) τ_K / ẑ from the measured wheel velocities τ_K = (v, ω)
      through the *estimated* camera model (encoder dead-reckoning in image space). ẏ̂ is
      available at the controller rate with no frame delay, but is only as good as N̂ and ẑ.
    - ``finite_difference``: ẏ̂ = (y_k − y_{k−1}) / frame_period, held between frames: uses no
      model, but lags by about half a frame and amplifies pixel noise.

    The third, ``fused``, is :class:`FusedImageVelocityEstimator`.
    """

    __slots__ = ("frame_period", "has_frame", "last_frame", "method", "next_frame_time",
                 "time", "y_dot", "y_est")

    def __init__(self, method: str = "model", frame_period: float = 0.0) -> None:
        if method == "fused":
            raise ValueError("velocity_estimator 'fused' needs a nominal camera model: use "
                             "FusedImageVelocityEstimator")
        if method not in VELOCITY_ESTIMATORS:
            raise ValueError(
                f"velocity_estimator must be one of {list(VELOCITY_ESTIMATORS)}, got {method!r}"
            )
        self.method = method
        self.frame_period = require_non_negative("frame_period", frame_period)
        self.reset()

    def reset(self) -> None:
        self.time = 0.0
        self.next_frame_time = 0.0
        self.has_frame = False
        self.last_frame = (0.0, 0.0)
        self.y_est = (0.0, 0.0)
        self.y_dot = (0.0, 0.0)

    def is_frame_time(self) -> bool:
        if self.frame_period <= 0.0:
            return True
        return self.time >= self.next_frame_time - 1e-9 * self.frame_period

    def peek(
        self, y_measured: Vec, theta: float, v: float, omega: float, phi_a: Vec, phi_b: Vec,
        xb: float, yb: float,
    ) -> tuple[tuple[float, float], tuple[float, float], bool]:
        """(ŷ, ẏ̂, is_frame) at the present time, without changing the estimator."""
        frame = self.is_frame_time()
        y_dot = self.y_dot
        if frame:
            y = (float(y_measured[0]), float(y_measured[1]))
            if self.method == "finite_difference" and self.has_frame and self.frame_period > 0.0:
                period = self.frame_period
                y_dot = ((y[0] - self.last_frame[0]) / period, (y[1] - self.last_frame[1]) / period)
        else:
            y = self.y_est
        if self.method == "model":
            y_dot = model_image_velocity(y, theta, v, omega, phi_a, phi_b, xb, yb)
        return y, y_dot, frame

    def commit(self, y: tuple[float, float], y_dot: tuple[float, float], frame: bool) -> None:
        """Accept what :meth:`peek` returned as the estimator's present value."""
        if frame:
            self.last_frame = y
            self.has_frame = True
            if self.frame_period > 0.0:
                while self.next_frame_time <= self.time + 1e-9 * self.frame_period:
                    self.next_frame_time += self.frame_period
        self.y_est = y
        self.y_dot = y_dot

    def update(
        self, y_measured: Vec, theta: float, v: float, omega: float, phi_a: Vec, phi_b: Vec,
        xb: float, yb: float,
    ) -> tuple[tuple[float, float], tuple[float, float]]:
        """Current (ŷ, ẏ̂) at the controller's present time (call :meth:`advance` after)."""
        y, y_dot, frame = self.peek(y_measured, theta, v, omega, phi_a, phi_b, xb, yb)
        self.commit(y, y_dot, frame)
        return y, y_dot

    def advance(self, dt: float) -> None:
        """Move time forward by dt, propagating ŷ with ẏ̂ (``model``) between frames."""
        if self.method == "model":
            self.y_est = (self.y_est[0] + dt * self.y_dot[0], self.y_est[1] + dt * self.y_dot[1])
        self.time += dt

    def get_state(self) -> list[float]:
        return [self.time, self.next_frame_time, 1.0 if self.has_frame else 0.0,
                *self.last_frame, *self.y_est, *self.y_dot]

    def set_state(self, state: Vec) -> None:
        if len(state) != 9:
            raise ValueError(f"velocity estimator state has 9 values, got {len(state)}")
        self.time, self.next_frame_time = float(state[0]), float(state[1])
        self.has_frame = bool(state[2])
        self.last_frame = (float(state[3]), float(state[4]))
        self.y_est = (float(state[5]), float(state[6]))
        self.y_dot = (float(state[7]), float(state[8]))


class FusedImageVelocityEstimator(ImageVelocityEstimator):
    """``fused``: frames fused with the wheel encoders through a *fixed* nominal camera model.

    Design (ours, docs/fidelity.md). The ``model`` estimator propagates ŷ between frames with
    the controller's own, adapting N̂ and ẑ. At the paper's Φ_b = 1e4 those move fast during the
    first few hundred milliseconds (and not towards N/z: adaptation needs no parameter
    convergence), so its ẏ̂ is wrong exactly while the loop needs it most. This estimator does
    not trust the adapting estimates at all:

        ẏ̂(t) = N̂₀(ŷ, θ) τ_K / ẑ₀ + b_k,     t ∈ [t_k, t_k+1)                        (8)
        ŷ(t_k) = y_k,  ŷ̇ = ẏ̂ between frames                     (dead-reckoning, as ``model``)
        b_k = b_k−1 + κ (y_k − ŷ⁻(t_k)) / T,   κ = 0.5                  (frame innovation)

    with N̂₀, ẑ₀ the interaction matrix and depth (8), (7) of the controller's *initial*
    estimates φ̂_a(0), φ̂_b(0) — the user's nominal, uncalibrated camera model, which never
    moves — τ_K = (v, ω) from the encoders, T the frame period and ŷ⁻(t_k) the prediction at a
    frame before it is replaced by the measurement. The encoders give ẏ at the controller rate
    with no frame delay (as ``model``); the frames remove, through the innovation b, the part of
    the nominal model's error that persists from frame to frame (a complementary filter: low
    frequencies from the camera, high frequencies from the encoders). With the paper's uniform
    0.8 estimates N̂₀/ẑ₀ = N/z exactly (degenerate, b stays ≈ 0); with per-element errors b
    carries the correction.
    """

    __slots__ = ("bias", "phi_a_nominal", "phi_b_nominal")

    #: κ: share of each frame's innovation added to the velocity bias.
    BIAS_GAIN = 0.5

    def __init__(self, frame_period: float, phi_a_nominal: Vec, phi_b_nominal: Vec) -> None:
        self.phi_a_nominal = tuple(float(x) for x in phi_a_nominal)
        self.phi_b_nominal = tuple(float(x) for x in phi_b_nominal)
        if len(self.phi_a_nominal) != 8 or len(self.phi_b_nominal) != 5:
            raise ValueError("the fused estimator needs 8 phi_a and 5 phi_b nominal values")
        ImageVelocityEstimator.__init__(self, "model", frame_period)
        self.method = "fused"

    def reset(self) -> None:
        ImageVelocityEstimator.reset(self)
        self.bias = (0.0, 0.0)

    def _bias_at(self, y: tuple[float, float], frame: bool) -> tuple[float, float]:
        """b after the frame ``y`` (unchanged between frames and at the first frame)."""
        if frame and self.has_frame and self.frame_period > 0.0:
            k = self.BIAS_GAIN / self.frame_period
            return (self.bias[0] + k * (y[0] - self.y_est[0]),
                    self.bias[1] + k * (y[1] - self.y_est[1]))
        return self.bias

    def peek(
        self, y_measured: Vec, theta: float, v: float, omega: float, phi_a: Vec, phi_b: Vec,
        xb: float, yb: float,
    ) -> tuple[tuple[float, float], tuple[float, float], bool]:
        """(ŷ, ẏ̂, is_frame) now; ``phi_a``, ``phi_b`` (the adapting estimates) are ignored."""
        frame = self.is_frame_time()
        y = (float(y_measured[0]), float(y_measured[1])) if frame else self.y_est
        b = self._bias_at(y, frame)
        m = model_image_velocity(y, theta, v, omega, self.phi_a_nominal, self.phi_b_nominal,
                                 xb, yb)
        return y, (m[0] + b[0], m[1] + b[1]), frame

    def commit(self, y: tuple[float, float], y_dot: tuple[float, float], frame: bool) -> None:
        self.bias = self._bias_at(y, frame)
        ImageVelocityEstimator.commit(self, y, y_dot, frame)

    def advance(self, dt: float) -> None:
        """Move time forward by dt, propagating ŷ with ẏ̂ between frames."""
        self.y_est = (self.y_est[0] + dt * self.y_dot[0], self.y_est[1] + dt * self.y_dot[1])
        self.time += dt

    def get_state(self) -> list[float]:
        return [*ImageVelocityEstimator.get_state(self), *self.bias]

    def set_state(self, state: Vec) -> None:
        if len(state) != 11:
            raise ValueError(f"fused velocity estimator state has 11 values, got {len(state)}")
        ImageVelocityEstimator.set_state(self, state[:9])
        self.bias = (float(state[9]), float(state[10]))


def model_image_velocity(
    y: Vec, theta: float, v: float, omega: float, phi_a: Vec, phi_b: Vec, xb: float, yb: float
) -> tuple[float, float]:
    """ẏ̂ = N̂(y, θ) τ_K / ẑ (8) with the estimated parameters."""
    c, s = math.cos(theta), math.sin(theta)
    a, b = phi_a, phi_b
    nb1 = b[0] * c + b[1] * s
    nb2 = -b[2] * s + b[3] * c
    z_hat = b[0] * xb + b[1] * yb + b[2] * c + b[3] * s + b[4]
    if not z_hat > 0.0:
        raise ValueError(f"estimated depth {z_hat!r} <= 0: cannot estimate the image velocity")
    n1 = (a[0] * c + a[1] * s - y[0] * nb1) * v + (-a[2] * s + a[3] * c - y[0] * nb2) * omega
    n2 = (a[4] * c + a[5] * s - y[1] * nb1) * v + (-a[6] * s + a[7] * c - y[1] * nb2) * omega
    return n1 / z_hat, n2 / z_hat


class AvsdcController:
    """Discrete-time AVSDC: command τ_D from the current estimates, then adaptation over dt.

    ẏ comes from an :class:`ImageVelocityEstimator` fed with the held image point and the
    measured (v, ω); with the ``model`` estimator the image point used in Δy is also the
    propagated ŷ between frames. Estimates advance by explicit Euler (φ̂_a, φ̂_b projected and
    clipped to their boxes; φ̂_d free, as in (48), or — with ``box_d``, beyond the paper —
    projected the same way: with actuator limits the plant cannot follow τ_D, r_τ stays large and
    the free φ̂_d of (48) winds up (mass and inertia estimates of ±1e5…1e8, negative inertia
    within 5 ms at the printed gains; docs/fidelity.md).
    """

    def __init__(
        self,
        gains: AvsdcGains,
        box_a: ParameterBox,
        box_b: ParameterBox,
        phi_a_initial: Vec,
        phi_b_initial: Vec,
        phi_d_initial: Vec,
        *,
        velocity_estimator: str = "model",
        frame_period: float = 0.0,
        box_d: ParameterBox | None = None,
    ) -> None:
        if len(box_a) != 8 or len(box_b) != 5:
            raise ValueError(f"phi_a needs 8 bounds and phi_b 5, got {len(box_a)} and {len(box_b)}")
        if len(phi_d_initial) != 5:
            raise ValueError(f"phi_d_initial needs 5 values, got {len(phi_d_initial)}")
        box_a.check_inside(phi_a_initial)
        box_b.check_inside(phi_b_initial)
        for i, x in enumerate(phi_d_initial, 1):
            if not math.isfinite(x):
                raise ValueError(f"phi_d_initial_{i} must be finite, got {x!r}")
        if box_d is not None:
            if len(box_d) != 5:
                raise ValueError(f"phi_d needs 5 bounds, got {len(box_d)}")
            box_d.check_inside(phi_d_initial)
        self.gains = gains
        self.box_a = box_a
        self.box_b = box_b
        self.box_d = box_d
        self.phi_a_initial = tuple(float(x) for x in phi_a_initial)
        self.phi_b_initial = tuple(float(x) for x in phi_b_initial)
        self.phi_d_initial = tuple(float(x) for x in phi_d_initial)
        if velocity_estimator == "fused":
            self.estimator: ImageVelocityEstimator = FusedImageVelocityEstimator(
                frame_period, phi_a_initial, phi_b_initial)
        else:
            self.estimator = ImageVelocityEstimator(velocity_estimator, frame_period)
        #: None, or :func:`avsdc_terms` bound to these gains and boxes (the same arguments up to
        #: ``omega``, the same result bit for bit), e.g. a compiled one given by the FMU layer
        self.kernel: Callable[..., AvsdcTerms] | None = None
        self.reset()

    def reset(self) -> None:
        self.phi_a = list(self.phi_a_initial)
        self.phi_b = list(self.phi_b_initial)
        self.phi_d = list(self.phi_d_initial)
        self.command = (0.0, 0.0)
        self.depth_estimate = 0.0
        self.image_error = (0.0, 0.0)
        self.image_velocity = (0.0, 0.0)
        self.projection_active = False
        self.estimator.reset()
        self._cache: tuple[tuple[float, ...], AvsdcSample] | None = None

    def evaluate(
        self, y: Vec, y_d: Vec, yd_dot: Vec, yd_ddot: Vec,
        theta: float, xb: float, yb: float, v: float, omega: float,
    ) -> AvsdcSample:
        """The command of this sample from the current estimates, without changing anything.

        The result is cached: a following :meth:`step` with the same measurement reuses it.
        """
        key = (y[0], y[1], y_d[0], y_d[1], yd_dot[0], yd_dot[1], yd_ddot[0], yd_ddot[1],
               theta, xb, yb, v, omega)
        cached = self._cache
        if cached is not None and cached[0] == key:
            return cached[1]
        y_used, y_dot, frame = self.estimator.peek(y, theta, v, omega, self.phi_a, self.phi_b,
                                                   xb, yb)
        kernel = self.kernel
        if kernel is None:
            terms = avsdc_terms(
                self.phi_a, self.phi_b, self.phi_d, y_used, y_dot, y_d, yd_dot, yd_ddot,
                theta, xb, yb, v, omega, self.gains, self.box_a, self.box_b,
            )
        else:
            terms = kernel(self.phi_a, self.phi_b, self.phi_d, y_used, y_dot, y_d, yd_dot,
                           yd_ddot, theta, xb, yb, v, omega)
        sample = AvsdcSample(terms, y_used, y_dot, frame,
                             (y_used[0] - y_d[0], y_used[1] - y_d[1]))
        self._cache = (key, sample)
        return sample

    def step(
        self, dt: float, y: Vec, y_d: Vec, yd_dot: Vec, yd_ddot: Vec,
        theta: float, xb: float, yb: float, v: float, omega: float,
    ) -> tuple[float, float]:
        """Command (force, torque) for this sample, then advance estimates and estimator by dt."""
        return self.advance_with(self.evaluate(y, y_d, yd_dot, yd_ddot, theta, xb, yb, v, omega),
                                 dt)

    def advance_with(self, sample: AvsdcSample, dt: float) -> tuple[float, float]:
        """:meth:`step` from its sample: ``sample`` is :meth:`evaluate` of this sample's
        measurement with the current estimates (nothing advanced since). Returns the command
        (force, torque) and advances estimates and estimator by dt: (44)-(48) by explicit
        Euler, φ̂_a, φ̂_b projected (32)-(37)."""
        t = sample.terms
        self.estimator.commit(sample.y_used, sample.y_dot, sample.frame)
        self.command = (t.force, t.torque)
        self.depth_estimate = t.depth_estimate
        self.image_error = sample.image_error
        self.image_velocity = sample.y_dot
        act_a = integrate_projected(self.phi_a, t.rates_a, self.box_a, dt)
        act_b = integrate_projected(self.phi_b, t.rates_b, self.box_b, dt)
        self.projection_active = t.projection_active or act_a or act_b
        if self.box_d is None:  # (48) as printed: free
            for i in range(5):
                self.phi_d[i] += dt * t.rates_d[i]
        elif integrate_projected(self.phi_d, t.rates_d, self.box_d, dt):
            self.projection_active = True
        self.estimator.advance(dt)
        self._cache = None
        return t.force, t.torque

    def get_state(self) -> list[float]:
        """[φ̂_a (8), φ̂_b (5), φ̂_d (5), F, T, ẑ, Δu, Δv, u̇, v̇, active, estimator (9, fused 11)]."""
        return [
            *self.phi_a, *self.phi_b, *self.phi_d, *self.command, self.depth_estimate,
            *self.image_error, *self.image_velocity, 1.0 if self.projection_active else 0.0,
            *self.estimator.get_state(),
        ]

    def set_state(self, state: Vec) -> None:
        n = 26 + len(self.estimator.get_state())
        if len(state) != n:
            raise ValueError(f"AVSDC state has {n} values, got {len(state)}")
        self.phi_a = [float(x) for x in state[:8]]
        self.phi_b = [float(x) for x in state[8:13]]
        self.phi_d = [float(x) for x in state[13:18]]
        self.command = (float(state[18]), float(state[19]))
        self.depth_estimate = float(state[20])
        self.image_error = (float(state[21]), float(state[22]))
        self.image_velocity = (float(state[23]), float(state[24]))
        self.projection_active = bool(state[25])
        self.estimator.set_state(state[26:])
        self._cache = None
