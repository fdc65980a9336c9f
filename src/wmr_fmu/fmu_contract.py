"""The published controller port contract, declared once for every controller FMU.

A kinematic controller FMU (``AvskcController``, ``BaselineController`` or a user's own, built with
any tool) has exactly these ports; the dynamic controller (``AvsdcController``) extends them.
:class:`KinematicController` is the slave both kinematic FMUs are: the law (24) with the
adaptation (32)-(37) on or off (:attr:`KinematicController.adapt`).
Bundled into each FMU next to :mod:`wmr_fmu.fmu_adapter`. Also the switch to the compiled
model kernels (:func:`avsdc_kernel`, :func:`rk4_kernel`): the module ``_wmr_kernels`` our C
runtime puts into ``sys.modules`` before it imports a slave (``fmi_runtime/wmr_kernels.c``);
under another binary (pythonfmu's) it is absent and the models run their Python arithmetic.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

from pythonfmu import DefaultExperiment

from .fmu_adapter import StepError, WmrSlave
from .model.avsdc import AvsdcController as AvsdcLaw
from .model.avsdc import AvsdcGains, AvsdcTerms, avsdc_terms
from .model.avskc import SINGULAR_TOLERANCE, AvskcGains
from .model.avskc import AvskcController as AvskcLaw
from .model.camera import camera_from_preset
from .model.measurement import NoMeasurementError, require_initial_measurement
from .model.projection import ParameterBox
from .model.robot import RobotParameters
from .model.settings import estimates_with_factors

try:  # the compiled kernels of our C runtime (wmr_kernels.c): bit for bit the Python functions
    from _wmr_kernels import avsdc_terms as _c_avsdc_terms  # type: ignore[import-not-found]
    from _wmr_kernels import rk4_dynamic as _c_rk4_dynamic  # type: ignore[import-not-found]
except ImportError:  # another binary (pythonfmu's), or no C compiler at build time
    _c_avsdc_terms = _c_rk4_dynamic = None


class AvsdcKernel:
    """:func:`~wmr_fmu.model.avsdc.avsdc_terms` bound to gains and boxes, computed by the compiled
    kernel ``c_terms`` (for :attr:`AvsdcController.kernel <wmr_fmu.model.avsdc.AvsdcController>`).
    Where the kernel declines (a singular N̂, sin of an infinity, an argument it does not take)
    the Python function runs, and raises or computes as always. Pickled (an FMU state) as the
    recipe: unpickled, it is this process's kernel again, or None (the Python runs)."""

    __slots__ = ("box_a", "box_b", "c_terms", "consts", "gains")

    def __init__(self, gains: AvsdcGains, box_a: ParameterBox, box_b: ParameterBox,
                 c_terms: Callable[..., Any]) -> None:
        self.gains, self.box_a, self.box_b, self.c_terms = gains, box_a, box_b, c_terms
        self.consts = (gains.gamma, gains.beta_tau, gains.beta_y, gains.adaptation_gain_a,
                       gains.adaptation_gain_b, gains.adaptation_gain_d, SINGULAR_TOLERANCE,
                       *box_a.lower, *box_a.upper, *box_b.lower, *box_b.upper)

    def __call__(self, phi_a: Sequence[float], phi_b: Sequence[float], phi_d: Sequence[float],
                 y: Sequence[float], y_dot: Sequence[float], y_d: Sequence[float],
                 yd_dot: Sequence[float], yd_ddot: Sequence[float], theta: float, xb: float,
                 yb: float, v: float, omega: float) -> AvsdcTerms:
        r = self.c_terms(self.consts, phi_a, phi_b, phi_d, y, y_dot, y_d, yd_dot, yd_ddot, theta,
                         xb, yb, v, omega)
        if r is None:
            return avsdc_terms(phi_a, phi_b, phi_d, y, y_dot, y_d, yd_dot, yd_ddot, theta, xb, yb,
                               v, omega, self.gains, self.box_a, self.box_b)
        return _make_terms(r)

    def __reduce__(self) -> tuple[Any, ...]:
        return (_avsdc_kernel_again, (self.gains, self.box_a, self.box_b))


_make_terms = AvsdcTerms._make


def _avsdc_kernel_again(gains: AvsdcGains, box_a: ParameterBox, box_b: ParameterBox
                        ) -> AvsdcKernel | None:
    return None if _c_avsdc_terms is None else AvsdcKernel(gains, box_a, box_b, _c_avsdc_terms)


def avsdc_kernel(law: AvsdcLaw, c_terms: Callable[..., Any] | None = None) -> AvsdcKernel | None:
    """An :class:`AvsdcKernel` for ``law``'s gains and boxes with ``c_terms`` (default:
    ``_wmr_kernels.avsdc_terms``); None without a kernel."""
    c_terms = _c_avsdc_terms if c_terms is None else c_terms
    if c_terms is None or len(law.box_a) != 8 or len(law.box_b) != 5:
        return None
    return AvsdcKernel(law.gains, law.box_a, law.box_b, c_terms)


def rk4_kernel() -> Callable[..., Any] | None:
    """The compiled :func:`~wmr_fmu.model.robot.rk4_dynamic` for
    :attr:`PlantModel.rk4_kernel <wmr_fmu.model.robot.PlantModel>`; None without it."""
    return _c_rk4_dynamic


#: Default estimate settings: the paper's PCC camera, d = 0.3 m, bounds [0.6 φ, 1.3 φ] and
#: initial estimates 0.8 φ (Section 5). Scenarios set their own.
DEFAULT_ESTIMATES = estimates_with_factors(
    camera_from_preset("pcc"), RobotParameters().feature_offset, robot=RobotParameters()
)

#: (port, unit, description) of the kinematic contract's Real inputs.
KINEMATIC_INPUTS: tuple[tuple[str, str, str], ...] = (
    ("u", "px", "measured image point u"),
    ("v", "px", "measured image point v"),
    ("u_d", "px", "desired image point u"),
    ("v_d", "px", "desired image point v"),
    ("u_d_dot", "px/s", "desired image velocity u"),
    ("v_d_dot", "px/s", "desired image velocity v"),
    ("u_d_ddot", "px/s2", "desired image acceleration u"),
    ("v_d_ddot", "px/s2", "desired image acceleration v"),
    ("theta", "rad", "robot heading θ (odometry)"),
    ("x_b", "m", "robot axle midpoint x_b (odometry)"),
    ("y_b", "m", "robot axle midpoint y_b (odometry)"),
)

#: Units of the estimated parameter vectors: φ_a = [D11, D12, dD11, dD12, D21, D22, dD21, dD22],
#: φ_b = [D31, D32, dD31, dD32, D34] (D rows 1-2 in px, row 3 dimensionless per metre of floor).
PHI_A_UNITS = ("px", "px", "px.m", "px.m", "px", "px", "px.m", "px.m")
PHI_B_UNITS = ("1", "1", "m", "m", "m")
#: φ_d = [m, m a, I_c + m a², f_v, f_ω].
PHI_D_UNITS = ("kg", "kg.m", "kg.m2", "N.s/m", "N.m.s")


def declare_kinematic_inputs(slave: WmrSlave) -> None:
    for name, unit, description in KINEMATIC_INPUTS[:2]:
        slave.input(name, 0.0, description, unit)
    slave.input("visible", True,
                "the image point is valid; when false the controller holds its last command and "
                "freezes adaptation; false when initialisation ends is an error (nothing to hold)",
                kind="Boolean")
    for name, unit, description in KINEMATIC_INPUTS[2:]:
        slave.input(name, 0.0, description, unit)


def declare_logging_outputs(slave: WmrSlave) -> None:
    last = " (of the last sample with visible true)"
    slave.output("image_error_u", 0.0, f"image error Δu = u − u_d{last}", "px")
    slave.output("image_error_v", 0.0, f"image error Δv = v − v_d{last}", "px")
    slave.output("image_error_norm", 0.0, f"|Δy|{last}", "px", minimum=0.0)
    slave.output("depth_estimate", 0.0, "estimated depth ẑ of the feature point", "m")
    for i, unit in enumerate(PHI_A_UNITS, 1):
        slave.output(f"phi_a_{i}", 0.0, f"estimate of φ_a element {i}", unit)
    for i, unit in enumerate(PHI_B_UNITS, 1):
        slave.output(f"phi_b_{i}", 0.0, f"estimate of φ_b element {i}", unit)
    slave.output("projection_active", False,
                 "a parameter estimate is held at a bound by the projection (36)-(37)",
                 kind="Boolean")


def declare_estimate_parameters(slave: WmrSlave) -> None:
    est = DEFAULT_ESTIMATES
    for vector, units, initial, box in (
        ("phi_a", PHI_A_UNITS, est.phi_a_initial, est.box_a),
        ("phi_b", PHI_B_UNITS, est.phi_b_initial, est.box_b),
    ):
        for i, unit in enumerate(units, 1):
            slave.parameter(f"{vector}_initial_{i}", initial[i - 1],
                            f"initial estimate of {vector} element {i}", unit)
        for i, unit in enumerate(units, 1):
            slave.parameter(f"{vector}_lower_{i}", box.lower[i - 1],
                            f"lower bound of {vector} element {i} (projection)", unit)
        for i, unit in enumerate(units, 1):
            slave.parameter(f"{vector}_upper_{i}", box.upper[i - 1],
                            f"upper bound of {vector} element {i} (projection)", unit)


def require_measurement_at_start(slave: WmrSlave) -> None:
    """fmi2Error at the end of initialisation when ``visible`` is false: a controller has no
    command to hold and no image error to report before its first measurement
    (:mod:`wmr_fmu.model.measurement`)."""
    try:
        require_initial_measurement(bool(slave.values["visible"]), slave.time)
    except NoMeasurementError as exc:
        raise StepError(str(exc)) from None


def write_logging_outputs(
    slave: WmrSlave, error: tuple[float, float], depth: float, phi_a: list[float],
    phi_b: list[float], projection_active: bool,
) -> None:
    out = slave.values
    e1, e2 = error
    # plain stores: cheaper than dict.update(zip(...)) at this size (every controller step);
    # the unpacking insists on 8 φ̂_a and 5 φ̂_b
    out["image_error_u"] = e1
    out["image_error_v"] = e2
    out["image_error_norm"] = math.hypot(e1, e2)
    out["depth_estimate"] = depth
    (out["phi_a_1"], out["phi_a_2"], out["phi_a_3"], out["phi_a_4"], out["phi_a_5"],
     out["phi_a_6"], out["phi_a_7"], out["phi_a_8"]) = map(float, phi_a)
    out["phi_b_1"], out["phi_b_2"], out["phi_b_3"], out["phi_b_4"], out["phi_b_5"] = map(
        float, phi_b)
    out["projection_active"] = bool(projection_active)


class KinematicController(WmrSlave):
    """A sampled kinematic controller: the law (24), estimates adapted by (32)-(37) when
    :attr:`adapt` is true, frozen at ``phi_*_initial_*`` otherwise.

    At each communication point the command τ_K = (v_cmd, omega_cmd) of (24) is computed from the
    inputs at that point (direct feedthrough) and held until the next; ``fmi2DoStep`` then
    advances the estimates φ̂_a, φ̂_b over the step (explicit Euler of the projected laws). When
    ``visible`` is false the controller holds its last command and freezes adaptation: an image
    point that is not a measurement is never used. At the start there is nothing to hold:
    ``visible`` false when initialisation ends is fmi2Error.

    A slave script subclasses it under the FMU's name, setting :attr:`adapt` and the
    description (the build takes the deepest ``Fmi2Slave`` subclass of the script).
    """

    #: Adapt the estimates (AVSKC) or keep them at their initial values (baseline).
    adapt: ClassVar[bool] = True
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=0.001)
    direct_feedthrough = True
    lazy_outputs_after_step = True
    state_attributes = ("law", "held_command", "held_error")

    def declare(self) -> None:
        self.parameter("alpha", 10.0, "image error gain α of (24)", "1/s", minimum=0.0)
        gain_use = "" if self.adapt else " (unused: no adaptation)"
        self.parameter("adaptation_gain_a", 1e4, f"adaptation gain Φ_a (Φ_a I){gain_use}", "1",
                       minimum=0.0)
        self.parameter("adaptation_gain_b", 1e4, f"adaptation gain Φ_b (Φ_b I){gain_use}", "1",
                       minimum=0.0)
        declare_estimate_parameters(self)
        declare_kinematic_inputs(self)
        self.output("v_cmd", 0.0, "commanded linear velocity", "m/s")
        self.output("omega_cmd", 0.0, "commanded angular velocity", "rad/s")
        declare_logging_outputs(self)

    def setup(self) -> None:
        require_measurement_at_start(self)  # fmi2Error: no measurement to start from
        p = self.values
        gains = AvskcGains(p["alpha"], p["adaptation_gain_a"], p["adaptation_gain_b"])
        box_a = ParameterBox(tuple(self.vector("phi_a_lower_", 8)),
                             tuple(self.vector("phi_a_upper_", 8)), name="phi_a")
        box_b = ParameterBox(tuple(self.vector("phi_b_lower_", 5)),
                             tuple(self.vector("phi_b_upper_", 5)), name="phi_b")
        self.law = AvskcLaw(gains, box_a, box_b, self.vector("phi_a_initial_", 8),
                            self.vector("phi_b_initial_", 5), adapt=self.adapt)
        self.held_command = (0.0, 0.0)
        self.held_error = (0.0, 0.0)

    def _measurement(self) -> tuple:
        p = self.values
        return ((p["u"], p["v"]), (p["u_d"], p["v_d"]), (p["u_d_dot"], p["v_d_dot"]),
                p["theta"], p["x_b"], p["y_b"])

    def update_outputs(self) -> None:
        law = self.law
        if self.values["visible"]:
            y, y_d, yd_dot, theta, xb, yb = self._measurement()
            # this sample's command; fmi2DoStep's law.step reuses it (the law caches it)
            v, w, z_hat = law.evaluate(y, y_d, yd_dot, theta, xb, yb)
            command, error = (v, w), (y[0] - y_d[0], y[1] - y_d[1])
        else:
            command, error, z_hat = self.held_command, self.held_error, law.depth_estimate
        self.values["v_cmd"], self.values["omega_cmd"] = command
        write_logging_outputs(self, error, z_hat, law.phi_a, law.phi_b, law.projection_active)

    def advance(self, t: float, h: float) -> None:
        if not self.values["visible"]:
            return  # hold the last command, no adaptation on a missing measurement
        y, y_d, yd_dot, theta, xb, yb = self._measurement()
        self.held_command = self.law.step(h, y, y_d, yd_dot, theta, xb, yb)
        self.held_error = self.law.image_error
