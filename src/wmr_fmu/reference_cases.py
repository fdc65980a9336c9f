"""The reference's experiments come from the scenario files (issue 13, item 4).

``wmr-fmu reference NAME`` reads ``scenarios/NAME.toml`` — the file ``wmr-fmu run NAME`` runs —
or any scenario file, and takes the whole experiment from it: the camera (``CameraSensor``
parameters), the robot, its initial pose and the disturbance (``WmrPlant``), the trajectory
(``ImageTrajectory``), the gains and the initial estimates and boxes (the controller's parameters,
its estimates rule expanded), the force/torque limits of a dynamic plant and a projected φ̂_d
(``phi_d_bounded``). What the continuous reference cannot represent is refused with a one-line
error naming the parameter: a sensor with noise, quantisation or latency, actuator lag or
velocity limits, a plant not at rest, a controller without adaptation. The shipped AVSDC cases
``tlc`` and ``tcc`` are the paper's continuous loop: their reference drops the scenario's actuator
limits and φ̂_d box (:attr:`ReferenceCase.paper_loop`), which only the sampled loop needs.
Rates, the ``velocity_estimator`` and ``frame_period`` of the sampled AVSDC do not apply: the
reference is the continuous loop with the true image velocity. Only the time grid of a case may
differ from its file (:data:`REFERENCE_CASES`: the printed-gain UPCC diverges within 10 ms, so its
reference integrates 0.1 s at a 0.5 ms output interval).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import WmrFmuError
from .model.avsdc import AvsdcGains
from .model.avskc import AvskcGains
from .model.camera import camera_from_parameters, camera_from_preset
from .model.choices import PHI_D_BOUNDED, PLANT_MODE, TRAJECTORY_SHAPE, Choice
from .model.projection import ParameterBox
from .model.robot import RobotParameters
from .model.settings import EstimateSettings, estimates_with_factors
from .model.trajectory import trajectory_from_shape
from .scenario import (
    SCENARIO_DIR,
    InstanceSpec,
    Scenario,
    is_fmu_path,
    load_scenario,
    with_enumeration_codes,
)

if TYPE_CHECKING:  # (imported where used: the CLI lists the cases without loading numpy)
    from .reference import ReferenceScenario


@dataclass(frozen=True)
class ReferenceCase:
    """A shipped reference case: its scenario file stem, a short description and, if the
    reference integrates on another grid than the file's, that stop time and output interval."""

    description: str
    stop_time: float | None = None
    output_interval: float | None = None
    #: the paper's loop: no actuator limits and a free φ̂_d (48), whatever the scenario sets
    paper_loop: bool = False


#: ``wmr-fmu reference NAME`` for the shipped scenarios ``scenarios/NAME.toml``.
REFERENCE_CASES: dict[str, ReferenceCase] = {
    "pcc": ReferenceCase("AVSKC, parallel camera, circle (56)"),
    "upcc": ReferenceCase(
        "AVSKC, tilted camera, circle (56), Φ_b = 1e8 (printed 1e4 diverges)"),
    "upcc-printed": ReferenceCase(
        "AVSKC, tilted camera, the printed Φ_b = 1e4: diverges (N̂ turns singular)",
        stop_time=0.1, output_interval=0.0005),
    "tlc": ReferenceCase("AVSDC, tilted camera, line (57), printed gains, unlimited",
                         paper_loop=True),
    "tcc": ReferenceCase("AVSDC, tilted camera, circle (56), disturbance (58), printed gains, "
                         "unlimited", paper_loop=True),
    "tlc-phi-b-1e8": ReferenceCase("AVSDC, tilted camera, line (57), Φ_b = 1e8 (the setting "
                                   "before the printed gains ran)"),
    "tcc-phi-b-1e8": ReferenceCase("AVSDC, tilted camera, circle (56), disturbance (58), "
                                   "Φ_b = 1e8"),
}

#: Parameters whose non-default values the continuous reference cannot represent.
_UNSUPPORTED = {
    "WmrPlant": {"actuator_time_constant": 0.0, "max_linear_velocity": 0.0,
                 "max_angular_velocity": 0.0, "v0": 0.0, "omega0": 0.0},
    "CameraSensor": {"noise_std": 0.0, "quantization": 0.0, "latency_frames": 0},
}
_CONTROLLERS = {"AvskcController": ("avskc", "kinematic"), "AvsdcController": ("avsdc", "dynamic")}
_ROLES = ("WmrPlant", "CameraSensor", "ImageTrajectory", "controller")


def _model(spec: InstanceSpec) -> str:
    return Path(spec.fmu).stem if is_fmu_path(spec.fmu) else spec.fmu


def _float(sc: Scenario, spec: InstanceSpec, name: str, default: float) -> float:
    value = spec.parameters.get(name, default)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise WmrFmuError(f"{sc.where(f'instances.{spec.name}.parameters.{name}')}: the reference "
                          f"needs a number, got {value!r}")
    return float(value)


def _choice(sc: Scenario, spec: InstanceSpec, choice: Choice) -> str | bool:
    """A choice's value in effect for an instance, as its FMU resolves the parameter and its
    Integer companion (``mode`` / ``mode_code`` ...: :meth:`.model.choices.Choice.in_parameters`);
    an error naming the parameter otherwise."""
    try:
        return choice.in_parameters(spec.parameters)
    except ValueError as exc:
        raise _fail(sc, f"instances.{spec.name}.parameters.{choice.name}", str(exc)) from None


def _fail(sc: Scenario, item: str, what: str) -> WmrFmuError:
    return WmrFmuError(f"reference: {sc.where(item)}: {what}")


def _estimates(sc: Scenario, ctrl: InstanceSpec, dynamic: bool) -> EstimateSettings:
    """The controller's estimate parameters; any not given has the FMU's default (the paper's
    PCC settings, as the FMU would start from)."""
    robot = RobotParameters()
    default = estimates_with_factors(camera_from_preset("pcc"), robot.feature_offset, robot=robot)
    fallback: dict[str, float] = {}
    for vector, initial, box in (("phi_a", default.phi_a_initial, default.box_a),
                                 ("phi_b", default.phi_b_initial, default.box_b)):
        for kind, values in (("initial", initial), ("lower", box.lower), ("upper", box.upper)):
            fallback.update({f"{vector}_{kind}_{i}": x for i, x in enumerate(values, 1)})
    fallback.update({f"phi_d_initial_{i}": x for i, x in enumerate(default.phi_d_initial, 1)})

    def vec(prefix: str, n: int) -> tuple[float, ...]:
        return tuple(_float(sc, ctrl, f"{prefix}{i}", fallback[f"{prefix}{i}"])
                     for i in range(1, n + 1))

    try:
        box_a = ParameterBox(vec("phi_a_lower_", 8), vec("phi_a_upper_", 8), name="phi_a")
        box_b = ParameterBox(vec("phi_b_lower_", 5), vec("phi_b_upper_", 5), name="phi_b")
        init_a, init_b = vec("phi_a_initial_", 8), vec("phi_b_initial_", 5)
        box_a.check_inside(init_a)
        box_b.check_inside(init_b)
    except ValueError as exc:
        raise _fail(sc, f"instances.{ctrl.name}.parameters", str(exc)) from None
    return EstimateSettings(box_a, box_b, init_a, init_b,
                            vec("phi_d_initial_", 5) if dynamic else ())


def reference_from_scenario(sc: Scenario, case: ReferenceCase | None = None) -> ReferenceScenario:
    """The reference experiment of a scenario (see the module docstring)."""
    sc = with_enumeration_codes(sc)
    found: dict[str, list[InstanceSpec]] = {role: [] for role in _ROLES}
    for spec in sc.instances.values():
        model = _model(spec)
        role = "controller" if model in _CONTROLLERS or model == "BaselineController" else model
        if role in found:
            found[role].append(spec)
    for role, specs in found.items():
        if len(specs) != 1:
            what = "an AvskcController or AvsdcController" if role == "controller" else f"a {role}"
            raise _fail(sc, "instances", f"the reference needs exactly one instance of {what}, "
                        f"found {len(specs)}")
    plant, camera_spec = found["WmrPlant"][0], found["CameraSensor"][0]
    trajectory_spec, ctrl = found["ImageTrajectory"][0], found["controller"][0]
    if _model(ctrl) == "BaselineController":
        raise _fail(sc, f"instances.{ctrl.name}.fmu", "BaselineController (adaptation off) has "
                    "no reference: the reference is the adaptive loop")
    kind, mode = _CONTROLLERS[_model(ctrl)]
    plant_mode = _choice(sc, plant, PLANT_MODE)
    if plant_mode != mode:
        raise _fail(sc, f"instances.{plant.name}.parameters.mode", f"{_model(ctrl)} drives a "
                    f"{mode} plant in the reference, got mode = {plant_mode!r}")
    for spec in (plant, camera_spec):
        for name, default in _UNSUPPORTED[_model(spec)].items():
            if name in spec.parameters and spec.parameters[name] != default:
                raise _fail(sc, f"instances.{spec.name}.parameters.{name}",
                            f"{spec.parameters[name]!r} is not {default!r}: the continuous "
                            "reference has an ideal sensor and an ideal plant, starting at rest")
    try:
        robot = RobotParameters(
            *(_float(sc, plant, n, getattr(RobotParameters(), n)) for n in (
                "mass", "inertia", "com_offset", "friction_linear", "friction_angular",
                "feature_offset")))
        try:
            camera = camera_from_parameters(camera_spec.parameters)
        except ValueError as exc:  # preset / preset_code, a pose or intrinsic not a number
            raise _fail(sc, f"instances.{camera_spec.name}.parameters", str(exc)) from None
        t = trajectory_spec.parameters
        shape = _choice(sc, trajectory_spec, TRAJECTORY_SHAPE)
        trajectory = trajectory_from_shape(str(shape), **{
            k: _float(sc, trajectory_spec, k, 0.0) for k in t
            if k not in (TRAJECTORY_SHAPE.name, TRAJECTORY_SHAPE.code_name)})
        if kind == "avskc":
            gains = {"avskc_gains": AvskcGains(*(
                _float(sc, ctrl, n, getattr(AvskcGains(), n))
                for n in ("alpha", "adaptation_gain_a", "adaptation_gain_b")))}
        else:
            gains = {"avsdc_gains": AvsdcGains(*(
                _float(sc, ctrl, n, getattr(AvsdcGains(), n))
                for n in ("gamma", "beta_tau", "beta_y", "adaptation_gain_a",
                          "adaptation_gain_b", "adaptation_gain_d")))}
    except (TypeError, ValueError) as exc:
        raise _fail(sc, "instances", str(exc)) from None
    disturbance = _float(sc, plant, "disturbance_amplitude", 0.0) if mode == "dynamic" else 0.0
    case = case or ReferenceCase(sc.description.strip().splitlines()[0] if sc.description else "")
    limits = {"max_force": 0.0, "max_torque": 0.0}
    if not case.paper_loop:
        limits = {n: _float(sc, plant, n, 0.0) for n in limits}
        if mode == "kinematic" and any(limits.values()):
            raise _fail(sc, f"instances.{plant.name}.parameters", "force/torque limits of a "
                        "kinematic plant: the reference has no actuator model for them")
    phi_d_box = None
    if kind == "avsdc" and not case.paper_loop and _choice(sc, ctrl, PHI_D_BOUNDED):
        try:
            phi_d_box = ParameterBox(
                tuple(_float(sc, ctrl, f"phi_d_lower_{i}", 0.0) for i in range(1, 6)),
                tuple(_float(sc, ctrl, f"phi_d_upper_{i}", 0.0) for i in range(1, 6)),
                name="phi_d")
        except ValueError as exc:
            raise _fail(sc, f"instances.{ctrl.name}.parameters", str(exc)) from None
    from .reference import ReferenceScenario

    return ReferenceScenario(
        name=sc.reference or sc.name, controller=kind, camera=camera, trajectory=trajectory,
        robot=robot, estimates=_estimates(sc, ctrl, kind == "avsdc"),
        disturbance_amplitude=disturbance, phi_d_box=phi_d_box, **limits,
        disturbance_rate=_float(sc, plant, "disturbance_rate", 1.0),
        disturbance_phase=_float(sc, plant, "disturbance_phase", 0.0),
        x0=_float(sc, plant, "x0", 0.1), y0=_float(sc, plant, "y0", 0.1),
        theta0=_float(sc, plant, "theta0", 0.0),
        stop_time=case.stop_time if case.stop_time is not None else float(sc.stop_time),
        output_interval=(case.output_interval if case.output_interval is not None
                         else float(sc.output_interval)),
        description=case.description, **gains,
    )


@cache
def _shipped(name: str) -> ReferenceScenario:
    return reference_from_scenario(load_scenario(SCENARIO_DIR / f"{name}.toml"),
                                   REFERENCE_CASES[name])


def load_reference_case(name: str) -> ReferenceScenario:
    """The reference of a shipped case (``scenarios/NAME.toml``) or of a scenario file."""
    if name in REFERENCE_CASES:
        return _shipped(name)
    path = Path(name)
    if path.suffix == ".toml" or path.is_file():
        return reference_from_scenario(load_scenario(path))
    raise WmrFmuError(f"unknown reference scenario {name!r}; choose one of "
                      f"{sorted(REFERENCE_CASES)} or give a scenario file (.toml)")
