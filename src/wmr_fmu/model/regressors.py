"""Parameter vectors and regressors of Property 1 (11)-(15) and Property 4 (22).

The feature offset d is uncalibrated, so products d·D_ij are separate unknowns:

- φ_a = [D11, D12, d D11, d D12, D21, D22, d D21, d D22]                  (8 elements)
- φ_b = [D31, D32, d D31, d D32, D34]                                      (5 elements)
- φ_d = [m, m a, I_c + m a², f_v, f_ω]                                     (5 elements)

With c = cos θ, s = sin θ and r(θ, ζ) = [ζ₁c, ζ₁s, −ζ₂s, ζ₂c]:
E_Ka(θ, ζ) = [[r, 0], [0, r]], E_Kb(θ, ζ, ξ) = ξ [r, 0], Ē_Kb(θ, x_b, y_b, ξ) = ξ [x_b, y_b, c, s, 1].
The depth regressor uses the robot position (x_b, y_b) instead of the paper's feature position x,
which would need the unknown d: z = [x_b, y_b, c, s, 1]·φ_b exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ._checks import require_positive

Vec = Sequence[float]


def phi_a(D: np.ndarray, d: float) -> np.ndarray:
    """Visual parameter vector φ_a of (11): the rows 1-2 of D̄ and their products with d."""
    require_positive("feature_offset d", d)
    return np.array(
        [D[0, 0], D[0, 1], d * D[0, 0], d * D[0, 1], D[1, 0], D[1, 1], d * D[1, 0], d * D[1, 1]],
        dtype=float,
    )


def phi_b(D: np.ndarray, d: float) -> np.ndarray:
    """Depth parameter vector φ_b of (12)-(14): row 3 of D, with d products and D34."""
    require_positive("feature_offset d", d)
    return np.array([D[2, 0], D[2, 1], d * D[2, 0], d * D[2, 1], D[2, 3]], dtype=float)


def _r(theta: float, zeta: Vec) -> list[float]:
    c, s = math.cos(theta), math.sin(theta)
    return [zeta[0] * c, zeta[0] * s, -zeta[1] * s, zeta[1] * c]


def E_Ka(theta: float, zeta: Vec) -> np.ndarray:
    """Regressor E_Ka(θ, ζ) ∈ R^{2×8} with N_a(θ) ζ = E_Ka φ_a (11)."""
    r = _r(theta, zeta)
    out = np.zeros((2, 8))
    out[0, :4] = r
    out[1, 4:] = r
    return out


def E_Kb(theta: float, zeta: Vec, xi: Vec) -> np.ndarray:
    """Regressor E_Kb(θ, ζ, ξ) ∈ R^{2×5} with diag(ξ) N_b(θ) ζ = E_Kb φ_b (12)-(13)."""
    r = np.array([*_r(theta, zeta), 0.0])
    return np.outer(np.asarray(xi, dtype=float), r)


def Ebar_Kb(theta: float, xb: float, yb: float, xi: Vec) -> np.ndarray:
    """Depth regressor Ē_Kb ∈ R^{2×5} with z ξ = Ē_Kb φ_b (14), on the robot position (x_b, y_b)."""
    row = np.array([xb, yb, math.cos(theta), math.sin(theta), 1.0])
    return np.outer(np.asarray(xi, dtype=float), row)


def depth_regressor_row(theta: float, xb: float, yb: float) -> tuple[float, ...]:
    """[x_b, y_b, cos θ, sin θ, 1]: z = row · φ_b (7), (14)."""
    return (xb, yb, math.cos(theta), math.sin(theta), 1.0)


def depth_estimate(phi_b_hat: Vec, theta: float, xb: float, yb: float) -> float:
    """Estimated depth ẑ = [x_b, y_b, c, s, 1] · φ̂_b (7) with estimated parameters."""
    c, s = math.cos(theta), math.sin(theta)
    b = phi_b_hat
    return b[0] * xb + b[1] * yb + b[2] * c + b[3] * s + b[4]


def interaction_parts(
    phi_a_hat: Vec, phi_b_hat: Vec, theta: float
) -> tuple[float, float, float, float, float, float]:
    """Entries of N̂_a (2×2, row-major) and N̂_b (1×2) of (9) with estimated parameters.

    N̂_a = [[a1 c + a2 s, −a3 s + a4 c], [a5 c + a6 s, −a7 s + a8 c]],
    N̂_b = [b1 c + b2 s, −b3 s + b4 c]. Returns (na11, na12, na21, na22, nb1, nb2).
    """
    c, s = math.cos(theta), math.sin(theta)
    a = phi_a_hat
    b = phi_b_hat
    return (
        a[0] * c + a[1] * s,
        -a[2] * s + a[3] * c,
        a[4] * c + a[5] * s,
        -a[6] * s + a[7] * c,
        b[0] * c + b[1] * s,
        -b[2] * s + b[3] * c,
    )


def estimated_interaction(phi_a_hat: Vec, phi_b_hat: Vec, y: Vec, theta: float) -> np.ndarray:
    """N̂(y, θ) = N̂_a(θ) − y N̂_b(θ) (9) with estimated parameters, as a 2×2 array."""
    na11, na12, na21, na22, nb1, nb2 = interaction_parts(phi_a_hat, phi_b_hat, theta)
    return np.array(
        [[na11 - y[0] * nb1, na12 - y[0] * nb2], [na21 - y[1] * nb1, na22 - y[1] * nb2]]
    )


def E_D(omega: float, rho: Vec, rho_dot: Vec) -> np.ndarray:
    """Dynamics regressor E_D(ω, ρ, ρ̇) ∈ R^{2×5} of Property 4 (22): M̄ρ̇ + V̄ρ + Fρ = E_D φ_d."""
    return np.array(
        [
            [rho_dot[0], -omega * rho[1], 0.0, rho[0], 0.0],
            [0.0, omega * rho[0], rho_dot[1], 0.0, rho[1]],
        ]
    )
