"""The fast paths of the model are the vector formulations, bit for bit.

``avsdc_terms``, ``project_rates`` and ``rk4_dynamic`` are written out for speed (issue 14,
target 5) and promise the same floating-point operations in the same order as the readable
formulations they replaced: these are kept here (``reference_*``, verbatim, apart from names)
and compared on random inputs, including estimates at and beyond their bounds, zero and
negative-zero inputs, by the bits of every result (``float.hex``; NaN compared as NaN).
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence

import pytest

from wmr_fmu.model.avsdc import AvsdcGains, AvsdcTerms, avsdc_terms
from wmr_fmu.model.avskc import solve_2x2
from wmr_fmu.model.projection import ParameterBox, project_rate, project_rates
from wmr_fmu.model.robot import (
    ActuatorLimits,
    PlantModel,
    RobotParameters,
    SinusoidalDisturbance,
    dynamics_constants,
    rk4_dynamic,
)

Vec = Sequence[float]


def bits(value: object) -> object:
    """A hashable image of a result that tells every double apart (−0.0 from 0.0)."""
    if isinstance(value, bool):
        return value
    if isinstance(value, float):
        return "nan" if math.isnan(value) else value.hex()
    if isinstance(value, (tuple, list)):
        return tuple(bits(v) for v in value)
    raise TypeError(type(value))


def reference_project_rates(
    estimate: Sequence[float], rates: Sequence[float], box: ParameterBox
) -> tuple[list[float], bool]:
    """projection.project_rates before it inlined project_rate."""
    out = []
    active = False
    for x, u, lo, hi in zip(estimate, rates, box.lower, box.upper, strict=True):
        p = project_rate(x, u, lo, hi)
        if p != u and lo != hi:
            active = True
        out.append(p)
    return out, active


def reference_avsdc_terms(
    phi_a_hat: Vec, phi_b_hat: Vec, phi_d_hat: Vec,
    y: Vec, y_dot: Vec, y_d: Vec, yd_dot: Vec, yd_ddot: Vec,
    theta: float, xb: float, yb: float, v: float, omega: float,
    gains: AvsdcGains, box_a: ParameterBox, box_b: ParameterBox,
) -> AvsdcTerms:
    """The vector formulation of (39)-(51) (wmr_fmu.model.avsdc.avsdc_terms before it was written
    out for speed), with :func:`reference_project_rates`."""
    g = gains
    c, s = math.cos(theta), math.sin(theta)
    a, b, p = phi_a_hat, phi_b_hat, phi_d_hat
    # N̂_a, N̂_b (9) and ẑ (7), (14)
    na11 = a[0] * c + a[1] * s
    na12 = -a[2] * s + a[3] * c
    na21 = a[4] * c + a[5] * s
    na22 = -a[6] * s + a[7] * c
    nb1 = b[0] * c + b[1] * s
    nb2 = -b[2] * s + b[3] * c
    row = (xb, yb, c, s, 1.0)
    z_hat = b[0] * xb + b[1] * yb + b[2] * c + b[3] * s + b[4]
    n11 = na11 - y[0] * nb1
    n12 = na12 - y[0] * nb2
    n21 = na21 - y[1] * nb1
    n22 = na22 - y[1] * nb2
    e1, e2 = y[0] - y_d[0], y[1] - y_d[1]
    # (39), (40)
    yr1 = yd_dot[0] - g.gamma * e1
    yr2 = yd_dot[1] - g.gamma * e2
    ry1 = y_dot[0] - yr1
    ry2 = y_dot[1] - yr2
    what = "estimated interaction matrix N̂ of (41)"
    # (41), (43)
    tr1, tr2 = solve_2x2(n11, n12, n21, n22, z_hat * yr1, z_hat * yr2, what)
    rt1, rt2 = v - tr1, omega - tr2
    # Adaptation (49)-(51), projected
    k = g.beta_y * z_hat
    ky1, ky2 = k * ry1, k * ry2
    r = (v * c, v * s, -omega * s, omega * c)
    ka = 1.0 / g.adaptation_gain_a
    ua = [ka * ri * ky1 for ri in r] + [ka * ri * ky2 for ri in r]
    # [Ē_Kbᵀ(ẏ) + E_Kbᵀ(τ_K, y)] (β_y ẑ r_y) = (ẏ·k r_y) row + (y·k r_y) [r, 0]
    ydot_k = y_dot[0] * ky1 + y_dot[1] * ky2
    y_k = y[0] * ky1 + y[1] * ky2
    kb = -1.0 / g.adaptation_gain_b
    ub = [kb * (ydot_k * row[i] + y_k * r[i]) for i in range(4)] + [kb * ydot_k]
    rates_a, act_a = reference_project_rates(a, ua, box_a)
    rates_b, act_b = reference_project_rates(b, ub, box_b)
    # ẑ̇ = N̂_b τ_K + row · φ̂̇_b ;  N̂̇ = N̂̇_a − ẏ N̂_b − y N̂̇_b
    da, db = rates_a, rates_b
    z_hat_dot = nb1 * v + nb2 * omega + sum(row[i] * db[i] for i in range(5))
    dna11 = da[0] * c + da[1] * s + (-a[0] * s + a[1] * c) * omega
    dna12 = -da[2] * s + da[3] * c + (-a[2] * c - a[3] * s) * omega
    dna21 = da[4] * c + da[5] * s + (-a[4] * s + a[5] * c) * omega
    dna22 = -da[6] * s + da[7] * c + (-a[6] * c - a[7] * s) * omega
    dnb1 = db[0] * c + db[1] * s + (-b[0] * s + b[1] * c) * omega
    dnb2 = -db[2] * s + db[3] * c + (-b[2] * c - b[3] * s) * omega
    dn11 = dna11 - y_dot[0] * nb1 - y[0] * dnb1
    dn12 = dna12 - y_dot[0] * nb2 - y[0] * dnb2
    dn21 = dna21 - y_dot[1] * nb1 - y[1] * dnb1
    dn22 = dna22 - y_dot[1] * nb2 - y[1] * dnb2
    # (42) corrected
    yrr1 = yd_ddot[0] - g.gamma * (y_dot[0] - yd_dot[0])
    yrr2 = yd_ddot[1] - g.gamma * (y_dot[1] - yd_dot[1])
    q1 = z_hat_dot * yr1 + z_hat * yrr1 - (dn11 * tr1 + dn12 * tr2)
    q2 = z_hat_dot * yr2 + z_hat * yrr2 - (dn21 * tr1 + dn22 * tr2)
    trd1, trd2 = solve_2x2(n11, n12, n21, n22, q1, q2, what)
    # (46): E_D(ω, τ_r, τ̇_r) φ̂_d − β_τ r_τ − N̂ᵀ β_y ẑ r_y
    ed1 = (trd1, -omega * tr2, 0.0, tr1, 0.0)
    ed2 = (0.0, omega * tr1, trd2, 0.0, tr2)
    force = (ed1[0] * p[0] + ed1[1] * p[1] + ed1[3] * p[3]
             - g.beta_tau * rt1 - (n11 * ky1 + n21 * ky2))
    torque = (ed2[1] * p[1] + ed2[2] * p[2] + ed2[4] * p[4]
              - g.beta_tau * rt2 - (n12 * ky1 + n22 * ky2))
    # (48)
    kd = -1.0 / g.adaptation_gain_d
    rates_d = [kd * (ed1[i] * rt1 + ed2[i] * rt2) for i in range(5)]
    return AvsdcTerms(
        force, torque, rates_a, rates_b, rates_d, z_hat, (ry1, ry2), (rt1, rt2),
        (tr1, tr2), (trd1, trd2), act_a or act_b,
    )



def reference_saturate(value: float, limit: float) -> float:
    """The saturation of PlantModel.saturated_inputs before its limits were decided once."""
    if limit <= 0.0 or math.isinf(limit):
        return value
    return max(-limit, min(limit, value))


def reference_rk4(
    plant: PlantModel, h: float, u1: float, u2: float, f1: float, f2: float, substeps: int,
    t0: float,
) -> list[float]:
    """PlantModel.step's generic RK4 loop over PlantModel.derivative (dynamic mode)."""
    u1 = reference_saturate(u1, plant.limits.max_force)
    u2 = reference_saturate(u2, plant.limits.max_torque)
    x = list(plant.state)
    dt = h / substeps
    half = 0.5 * dt
    deriv = plant.derivative
    dist = plant.disturbance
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
    return x


def _value(rng: random.Random, scale: float) -> float:
    """Mostly ordinary values, sometimes exact zeros of either sign."""
    pick = rng.random()
    if pick < 0.04:
        return 0.0
    if pick < 0.08:
        return -0.0
    return rng.uniform(-scale, scale)


def _estimate_in(rng: random.Random, lo: float, hi: float) -> float:
    """Inside the box, on a bound, or (as a clipped Euler step can leave it) just beyond."""
    pick = rng.random()
    if pick < 0.15:
        return lo
    if pick < 0.3:
        return hi
    if pick < 0.35:
        return hi + abs(hi) * 1e-12
    return rng.uniform(lo, hi)


def _box(rng: random.Random, n: int, name: str) -> ParameterBox:
    lower, upper = [], []
    for _ in range(n):
        a, b = rng.uniform(-2.0, 2.0), rng.uniform(-2.0, 2.0)
        if rng.random() < 0.1:
            b = a  # a frozen element
        lower.append(min(a, b))
        upper.append(max(a, b))
    return ParameterBox(tuple(lower), tuple(upper), name)


@pytest.mark.parametrize("seed", range(4))
def test_project_rates_is_the_reference(seed: int) -> None:
    rng = random.Random(seed)
    for _ in range(500):
        n = rng.choice((5, 8))
        box = _box(rng, n, "phi")
        estimate = [_estimate_in(rng, lo, hi) for lo, hi in zip(box.lower, box.upper, strict=True)]
        rates = [rng.choice((_value(rng, 1.0), math.nan)) if rng.random() < 0.05
                 else _value(rng, 1.0) for _ in range(n)]
        assert bits(project_rates(estimate, rates, box)) == bits(
            reference_project_rates(estimate, rates, box))


@pytest.mark.parametrize("seed", range(4))
def test_avsdc_terms_is_the_reference(seed: int) -> None:
    rng = random.Random(100 + seed)
    compared = 0
    while compared < 400:
        box_a, box_b = _box(rng, 8, "phi_a"), _box(rng, 5, "phi_b")
        pa = [_estimate_in(rng, lo, hi) for lo, hi in zip(box_a.lower, box_a.upper, strict=True)]
        pb = [_estimate_in(rng, lo, hi) for lo, hi in zip(box_b.lower, box_b.upper, strict=True)]
        pd = [_value(rng, 10.0) for _ in range(5)]
        y, y_dot, y_d, yd_dot, yd_ddot = ((_value(rng, 400.0), _value(rng, 400.0))
                                          for _ in range(5))
        theta, xb, yb, v, omega = (_value(rng, 3.0) for _ in range(5))
        gains = AvsdcGains(*(rng.uniform(0.1, 20.0) for _ in range(3)),
                           *(10.0 ** rng.uniform(-2.0, 4.0) for _ in range(3)))
        args = (pa, pb, pd, y, y_dot, y_d, yd_dot, yd_ddot, theta, xb, yb, v, omega, gains,
                box_a, box_b)
        try:
            expected = reference_avsdc_terms(*args)
        except ValueError as exc:  # a singular N̂: the same error, the same message
            with pytest.raises(ValueError) as raised:
                avsdc_terms(*args)
            assert str(raised.value) == str(exc)
            continue
        got = avsdc_terms(*args)
        assert isinstance(got, AvsdcTerms)
        assert bits(tuple(got)) == bits(tuple(expected))
        compared += 1


@pytest.mark.parametrize("seed", range(4))
def test_rk4_dynamic_is_the_generic_rk4(seed: int) -> None:
    rng = random.Random(200 + seed)
    for _ in range(300):
        robot = RobotParameters(mass=rng.uniform(1.0, 20.0), inertia=rng.uniform(0.1, 2.0),
                                com_offset=rng.uniform(-0.1, 0.1),
                                friction_linear=rng.uniform(0.0, 2.0),
                                friction_angular=rng.uniform(0.0, 0.5))
        disturbance = (SinusoidalDisturbance(rng.uniform(-5.0, 5.0), rng.uniform(-3.0, 3.0),
                                             rng.uniform(-1.0, 1.0))
                       if rng.random() < 0.7 else None)
        limits = ActuatorLimits(*rng.choice(((0.0, 0.0), (300.0, 30.0), (1.0, 0.1),
                                             (math.inf, 0.5), (0.0, math.inf))))
        plant = PlantModel(robot, "dynamic", x0=_value(rng, 2.0), y0=_value(rng, 2.0),
                           theta0=_value(rng, 3.0), v0=_value(rng, 1.0),
                           omega0=_value(rng, 2.0), limits=limits, disturbance=disturbance)
        h, substeps, t0 = 10.0 ** rng.uniform(-5.0, -1.0), rng.choice((1, 2, 5)), _value(rng, 20.0)
        u1, u2, f1, f2 = _value(rng, 500.0), _value(rng, 50.0), _value(rng, 3.0), _value(rng, 3.0)
        if rng.random() < 0.05:
            u1 = math.nan  # min/max keep the limit for a NaN command, as they did
        expected = reference_rk4(plant, h, u1, u2, f1, f2, substeps, t0)
        state = plant.step(h, u1, u2, f1, f2, substeps=substeps, t=t0)
        assert bits(state) == bits(expected)
        assert bits(plant.state) == bits(expected)
        assert plant.time == t0 + h
        # the function itself, on saturated inputs
        again = rk4_dynamic(expected, t0, h, substeps, *plant.saturated_inputs(u1, u2), f1, f2,
                            dynamics_constants(robot), disturbance)
        plant.state = list(expected)
        assert bits(again) == bits(reference_rk4(plant, h, u1, u2, f1, f2, substeps, t0))
