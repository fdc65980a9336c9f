"""Sweep files: a base scenario, grid axes, random distributions, a sample count and a master seed.

A sweep file is TOML (read with :mod:`tomllib`, strict keys)::

    name = "initial-estimates"          # optional, defaults to the file stem
    description = "..."
    base = "../upcc.toml"               # the scenario every run starts from (relative to this file)
    stop_time = 20.0                    # optional override of the base scenario's stop time
    samples = 100                       # random samples per grid point
    seed = 20261214                     # master seed

    [run]                               # per-run limits and metrics (all optional)
    timeout = 300.0                     # s of wall clock; then the run is stopped (status timeout)
    kill_grace = 10.0                   # s after the timeout before a stuck worker is restarted
    divergence_bound = 2000.0           # px; |Δy| above it (or NaN) stops the run as "diverged"
    settle_threshold = 1.0              # px, for the time to stay below it
    metrics_window = 5.0                # s, window of the RMS error (halved runs: see metrics)
    series = false                      # keep every run's time series in DIR/series/
    controller = "controller"           # instance whose outputs give the metrics
    camera = "camera"                   # instance that is the camera (for pose variables)

    [grid]                              # cartesian product of every axis
    "controller.fmu" = ["AvskcController", "BaselineController"]
    "camera.tilt_deg" = [0, 10, 20]

    [random]                            # drawn once per sample
    "estimates.factors_a" = { distribution = "uniform", low = 0.7, high = 1.25, size = 8 }
    "camera.noise_seed" = { distribution = "integer", low = 0, high = 1000000 }
    "camera.roll" = { distribution = "normal", mean = 0.0, std = 0.01, perturbation = true }

    [estimates]                         # controller estimates and bounds from each run's nominal camera
    low_factor = 0.6
    high_factor = 1.3
    margin = 0.0
    feature_offset = 0.3                # nominal d (default: the base rule's, else the plant's
                                        # feature_offset, else 0.3)

Variables (grid axes and random entries) are named ``instance.parameter``:

* ``INSTANCE.fmu`` (grid only) replaces the instance's FMU (one of ours by name);
* ``INSTANCE.step`` sets the instance's communication step in seconds (a number or ``"1/30"``):
  for a camera that is its frame period;
* ``CAMERA.tilt_deg`` sets the camera roll to π − tilt (tilt 0 = image plane parallel to the floor,
  the PCC; 18° is the UPCC); ``CAMERA.roll/pitch/yaw/position_x/y/z`` and the intrinsics set the
  camera directly. Any pose or intrinsic variable turns the camera into ``preset = "custom"``
  (and a ``preset_code`` of the base into 0) with the base preset's values (the preset as the FMU
  resolves ``preset`` and ``preset_code``) for everything not swept, so the FMU sees exactly the camera the
  estimates were derived from;
* ``estimates.factors_a`` (size 8 or scalar), ``estimates.factors_b`` (size 5 or scalar) or
  ``estimates.factor`` (both): initial estimate = factor × true value of the *nominal* camera of
  the run, element by element;
* anything else sets that FMU parameter.

``perturbation = true`` (random entries on numeric camera parameters) adds the draw to the value
of the true camera only: the nominal camera the estimates and bounds are derived from stays
unperturbed, as for a camera whose pose is known only approximately.

When any ``estimates.*`` variable or an ``[estimates]`` table is present, every run gives the
controller an estimates rule (the scenario's ``[instances.controller.estimates]``, see
``docs/scenarios.md``; one implementation, :class:`wmr_fmu.model.settings.EstimateRule`) whose
nominal camera is the run's (unperturbed) camera, with the sweep's ``[estimates]`` keys and factor
variables over the base scenario's rule, if it has one; every ``phi_a_*``/``phi_b_*`` literal of
the base controller gives way to it. The run's scenario comes from typed
:class:`wmr_fmu.scenario.Override` values (:func:`wmr_fmu.scenario.apply_overrides`, as ``--set``).

Reproducibility: run ``k`` is grid point ``k // samples`` and sample ``k % samples``; its random
draws come from ``numpy.random.default_rng([seed, sample])`` in the order of the file, so every
grid point sees the same draws for a given sample (a paired comparison: AVSKC and baseline get the
same initial errors) and a run's parameters depend only on the file, the seed and its index.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import WmrFmuError
from ..master.timebase import exact_seconds
from ..model.camera import CAMERA_PRESETS, Camera
from ..model.choices import CAMERA_PRESET, enumeration_codes
from ..model.settings import estimate_parameter_names
from ..scenario import REMOVE, Override, Scenario, apply_overrides, load_scenario, parse_port, read_toml

DISTRIBUTIONS = ("uniform", "normal", "loguniform", "integer", "choice")
_TOP_KEYS = frozenset({"name", "description", "base", "stop_time", "samples", "seed", "run", "grid",
                       "random", "estimates"})
_RUN_KEYS = frozenset({"timeout", "kill_grace", "divergence_bound", "settle_threshold",
                       "metrics_window", "series", "controller", "camera"})
_ESTIMATE_KEYS = frozenset({"low_factor", "high_factor", "margin", "feature_offset"})
_DIST_KEYS = {
    "uniform": {"low", "high"},
    "normal": {"mean", "std"},
    "loguniform": {"low", "high"},
    "integer": {"low", "high"},
    "choice": {"values"},
}
_COMMON_DIST_KEYS = {"distribution", "size", "perturbation"}
_INTRINSIC_PARAMS = ("focal_length", "scale_u", "scale_v", "principal_u", "principal_v",
                     "skew_angle")
_POSE_PARAMS = ("position_x", "position_y", "position_z", "roll", "pitch", "yaw")
_IMAGE_PARAMS = ("image_width", "image_height")
CAMERA_PARAMS = (*_INTRINSIC_PARAMS, *_POSE_PARAMS, *_IMAGE_PARAMS)
_ESTIMATE_VARIABLES = {"estimates.factors_a": 8, "estimates.factors_b": 5, "estimates.factor": 1}
DEFAULT_FEATURE_OFFSET = 0.3


@dataclass(frozen=True)
class RunLimits:
    """Per-run limits and metric settings (``[run]``)."""

    timeout: float = 600.0
    kill_grace: float = 10.0
    divergence_bound: float = 2000.0
    settle_threshold: float = 1.0
    metrics_window: float = 5.0
    series: bool = False
    controller: str = "controller"
    camera: str = "camera"


@dataclass(frozen=True)
class Distribution:
    """One ``[random]`` entry."""

    name: str
    kind: str
    params: dict[str, Any]
    size: int | None = None
    perturbation: bool = False

    def draw(self, rng: np.random.Generator) -> Any:
        n = self.size
        p = self.params
        if self.kind == "uniform":
            x = rng.uniform(p["low"], p["high"], n)
        elif self.kind == "normal":
            x = rng.normal(p["mean"], p["std"], n)
        elif self.kind == "loguniform":
            x = np.exp(rng.uniform(math.log(p["low"]), math.log(p["high"]), n))
        elif self.kind == "integer":
            x = rng.integers(p["low"], p["high"], n, endpoint=True)
        else:
            idx = rng.integers(0, len(p["values"]), n)
            return [p["values"][i] for i in idx] if n is not None else p["values"][int(idx)]
        if n is None:
            return int(x) if self.kind == "integer" else float(x)
        return [int(v) for v in x] if self.kind == "integer" else [float(v) for v in x]


@dataclass(frozen=True)
class RunSpec:
    """Everything a worker needs for one run (picklable)."""

    index: int
    grid_point: int
    sample: int
    values: dict[str, Any]  # flat column name -> value (the parameters of this run)
    scenario: Scenario | None  # None when deriving it failed (then ``error`` says why)
    error: str = ""


@dataclass(frozen=True)
class Sweep:
    """A parsed sweep file."""

    path: Path
    name: str
    description: str
    base_path: Path
    base: Scenario
    stop_time: float | None
    samples: int
    seed: int
    limits: RunLimits
    grid: dict[str, tuple[Any, ...]]
    random: tuple[Distribution, ...]
    #: ``[estimates]`` keys given (low_factor, high_factor, margin, feature_offset), or None when
    #: the sweep does not derive the controller's estimates
    estimates: dict[str, float] | None
    fingerprint: str = field(default="")

    @property
    def grid_points(self) -> list[dict[str, Any]]:
        names = list(self.grid)
        return [dict(zip(names, combo, strict=True))
                for combo in itertools.product(*(self.grid[n] for n in names))]

    @property
    def size(self) -> int:
        return len(self.grid_points) * self.samples

    @property
    def parameter_columns(self) -> list[str]:
        """Column names of the swept values, in a fixed order."""
        cols = list(self.grid)
        for d in self.random:
            if d.size is None:
                cols.append(d.name)
            else:
                cols += [f"{d.name}_{i}" for i in range(1, d.size + 1)]
        return cols

    def run(self, index: int) -> RunSpec:
        """The parameters and scenario of run ``index`` (deterministic)."""
        if not 0 <= index < self.size:
            raise WmrFmuError(f"{self.path}: run index {index} outside 0..{self.size - 1}")
        gp, sample = divmod(index, self.samples)
        point = self.grid_points[gp]
        rng = np.random.default_rng([self.seed, sample])
        draws = {d.name: d.draw(rng) for d in self.random}
        values: dict[str, Any] = dict(point)
        for d in self.random:
            v = draws[d.name]
            if d.size is None:
                values[d.name] = v
            else:
                for i, x in enumerate(v, 1):
                    values[f"{d.name}_{i}"] = x
        try:
            scenario = self._derive(point, draws)
        except (WmrFmuError, ValueError) as exc:
            return RunSpec(index, gp, sample, values, None, str(exc).splitlines()[0])
        return RunSpec(index, gp, sample, values, scenario)

    # -- derivation of a run's scenario ------------------------------------------------------

    def _derive(self, point: dict[str, Any], draws: dict[str, Any]) -> Scenario:
        base = self.base
        cam_name = self.limits.camera
        instances = dict(base.instances)
        nominal_sets: dict[tuple[str, str], Any] = {}
        perturb: dict[tuple[str, str], float] = {}
        factors: dict[str, Any] = {}
        changes: list[Override] = []  # typed overrides of the base scenario (fmu, step first)
        settings = [(name, value, False) for name, value in point.items()]
        settings += [(d.name, draws[d.name], d.perturbation) for d in self.random]
        for name, value, is_perturbation in settings:
            if name in _ESTIMATE_VARIABLES:
                factors[name] = value
                continue
            ref = parse_port(name)
            assert ref is not None  # checked at parse time
            if ref.variable == "fmu":
                changes.append(Override(ref.instance, "fmu", str(value), "fmu", f"{self.path}: {name}"))
                continue
            if ref.variable == "step" and not is_perturbation:
                try:
                    step = exact_seconds(value)
                except (TypeError, ValueError) as exc:
                    raise WmrFmuError(f"{self.path}: {name} = {value!r}: {exc}") from None
                if step <= 0:
                    raise WmrFmuError(f"{self.path}: {name} = {value!r}: must be > 0")
                changes.append(Override(ref.instance, "step", step, "step", f"{self.path}: {name}"))
                continue
            key = (ref.instance, ref.variable)
            if is_perturbation:
                perturb[key] = perturb.get(key, 0.0) + float(value)
            elif ref.instance == cam_name and ref.variable == "tilt_deg":
                nominal_sets[(cam_name, "roll")] = math.pi - math.radians(float(value))
            else:
                nominal_sets[key] = value

        camera_touched = any(i == cam_name and p in CAMERA_PARAMS
                             for i, p in (*nominal_sets, *perturb))
        sets: dict[tuple[str, str], Any] = dict(nominal_sets)
        nominal_camera: dict[str, Any] | None = None  # the run's nominal camera, as parameters
        if camera_touched or self.estimates is not None:
            cam_params = dict(instances[cam_name].parameters) if cam_name in instances else {}
            nominal_sets_cam = {p: v for (i, p), v in nominal_sets.items() if i == cam_name}
            try:
                if cam_name in instances and base.fmi_of(cam_name) == 3:  # preset_code = "upcc"
                    nominal_values = _camera_values(enumeration_codes(cam_params),
                                                    enumeration_codes(nominal_sets_cam))
                else:
                    nominal_values = _camera_values(cam_params, nominal_sets_cam)
            except ValueError as exc:
                raise WmrFmuError(f"{self.path}: {cam_name}: {exc}") from None
            nominal_camera = {"preset": "custom", **nominal_values}
            if camera_touched:
                true_values = dict(nominal_values)
                for (i, p), dv in perturb.items():
                    if i == cam_name and p in true_values:
                        true_values[p] += dv
                sets[(cam_name, "preset")] = "custom"
                if any(CAMERA_PRESET.code_name in given for given in (cam_params, nominal_sets_cam)):
                    sets[(cam_name, CAMERA_PRESET.code_name)] = 0  # use preset: "custom"
                for p, v in true_values.items():
                    sets[(cam_name, p)] = v
        for (i, p), dv in perturb.items():
            if not (i == cam_name and p in CAMERA_PARAMS):
                current = sets.get((i, p), instances[i].parameters.get(p))
                if not isinstance(current, int | float) or isinstance(current, bool):
                    raise WmrFmuError(
                        f"{self.path}: random.{i}.{p}: a perturbation needs a numeric value of "
                        f"{i}.{p} in the base scenario, found {current!r}"
                    )
                sets[(i, p)] = current + dv

        for (i, p), v in sets.items():
            changes.append(Override(i, p, v, "parameter", f"{self.path}: {i}.{p}"))
        if self.estimates is not None:
            # the controller's estimates rule (scenario.EstimateSpec, model.settings.EstimateRule),
            # from the run's nominal camera: every phi_a/phi_b literal of the base gives way to it
            assert nominal_camera is not None
            ctrl, origin = self.limits.controller, f"{self.path}: estimates"
            changes += [Override(ctrl, n, REMOVE, "parameter", origin)
                        for n in estimate_parameter_names(dynamic=False)]
            rule: dict[str, Any] = {"camera": nominal_camera, **self.estimates}
            if "estimates.factor" in factors:  # φ_a and φ_b (φ̂_d keeps the base's rule)
                rule["factors_a"] = rule["factors_b"] = factors["estimates.factor"]
            for key in ("factors_a", "factors_b"):
                if f"estimates.{key}" in factors:
                    rule[key] = factors[f"estimates.{key}"]
            changes += [Override(ctrl, k, v, "estimates", origin) for k, v in rule.items()]
        return apply_overrides(base, changes, stop_time=self.stop_time)


def _camera_values(params: dict[str, Any], overrides: dict[str, Any]) -> dict[str, float]:
    """Every explicit camera parameter of a camera instance (preset expanded), with overrides;
    the preset as the FMU resolves ``preset`` and ``preset_code`` (ValueError if they disagree)."""
    preset = str(CAMERA_PRESET.in_parameters({**params, **overrides})).lower()
    if preset == "custom":
        base_cam = Camera()
        explicit = {**params, **overrides}
    elif preset in CAMERA_PRESETS:
        base_cam = CAMERA_PRESETS[preset]
        explicit = {k: v for k, v in overrides.items()}
        for k in _IMAGE_PARAMS:  # image size is used with presets too
            if k in params and k not in explicit:
                explicit[k] = params[k]
    else:
        raise WmrFmuError(f"camera preset must be one of pcc, upcc, custom, got {preset!r}")
    intr, pose = base_cam.intrinsics, base_cam.pose
    values = {
        "focal_length": intr.focal_length, "scale_u": intr.scale_u, "scale_v": intr.scale_v,
        "principal_u": intr.principal_u, "principal_v": intr.principal_v,
        "skew_angle": intr.skew_angle,
        "position_x": pose.position[0], "position_y": pose.position[1],
        "position_z": pose.position[2], "roll": pose.roll, "pitch": pose.pitch, "yaw": pose.yaw,
        "image_width": base_cam.image_width, "image_height": base_cam.image_height,
    }
    for k in CAMERA_PARAMS:
        if k in explicit:
            values[k] = float(explicit[k])
    return values


# ------------------------------------------------------------------------------------------
# parsing


def _fail(path: Path, item: str, what: str) -> WmrFmuError:
    return WmrFmuError(f"{path}: {item}: {what}")


def _number(path: Path, item: str, value: Any, *, positive: bool = False,
            integer: bool = False) -> Any:
    kinds = (int,) if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kinds):
        raise _fail(path, item, f"expected {'an integer' if integer else 'a number'}, got {value!r}")
    try:
        finite = math.isfinite(value)
    except OverflowError:  # an integer beyond a double
        raise _fail(path, item, f"out of range: an integer of {len(str(value))} digits does not "
                    "fit a double") from None
    if not finite:
        raise _fail(path, item, f"must be finite, got {value!r}")
    if positive and value <= 0:
        raise _fail(path, item, f"must be > 0, got {value!r}")
    return value


def _check_keys(path: Path, item: str, table: dict[str, Any], allowed: set[str] | frozenset[str]
                ) -> None:
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        prefix = f"{item}." if item else ""
        raise _fail(path, f"{prefix}{unknown[0]}", f"unknown key (allowed: {', '.join(sorted(allowed))})")


def _check_variable(path: Path, item: str, name: str, base: Scenario, limits: RunLimits) -> None:
    if name in _ESTIMATE_VARIABLES:
        return
    ref = parse_port(name)
    if ref is None or "." in ref.variable:
        raise _fail(path, item, "a variable is named 'instance.parameter' or 'estimates.factors_a|"
                    "factors_b|factor'")
    if ref.instance not in base.instances:
        raise _fail(path, item, f"unknown instance '{ref.instance}' in {base.path} "
                    f"(instances: {', '.join(base.instances)})")
    if ref.variable in ("fmi", "solver_steps"):  # instance keys, not FMU parameters
        raise _fail(path, item, f"'{ref.variable}' is a key of the instance, not a parameter, and "
                    "cannot be swept: set it in the base scenario (one sweep per value)")
    if ref.variable == "tilt_deg" and ref.instance != limits.camera:
        raise _fail(path, item, f"tilt_deg belongs to the camera instance '{limits.camera}'")


def _parse_distribution(path: Path, item: str, name: str, table: Any) -> Distribution:
    if not isinstance(table, dict):
        raise _fail(path, item, "expected a table like { distribution = \"uniform\", low = 0, "
                    "high = 1 }")
    kind = table.get("distribution")
    if kind not in DISTRIBUTIONS:
        raise _fail(path, f"{item}.distribution", f"must be one of {', '.join(DISTRIBUTIONS)}, "
                    f"got {kind!r}")
    _check_keys(path, item, table, _DIST_KEYS[kind] | _COMMON_DIST_KEYS)
    missing = sorted(_DIST_KEYS[kind] - set(table))
    if missing:
        raise _fail(path, f"{item}.{missing[0]}", f"missing (a {kind} distribution needs "
                    f"{', '.join(sorted(_DIST_KEYS[kind]))})")
    params: dict[str, Any] = {}
    if kind == "choice":
        values = table["values"]
        if not isinstance(values, list) or not values:
            raise _fail(path, f"{item}.values", "expected a non-empty array")
        params["values"] = list(values)
    else:
        for k in _DIST_KEYS[kind]:
            params[k] = _number(path, f"{item}.{k}", table[k], integer=kind == "integer")
        if kind in ("uniform", "loguniform", "integer") and params["high"] < params["low"]:
            raise _fail(path, f"{item}.high", f"must be ≥ low ({params['low']}), got {params['high']}")
        if kind == "loguniform" and params["low"] <= 0:
            raise _fail(path, f"{item}.low", f"a log-uniform distribution needs low > 0, got "
                        f"{params['low']}")
        if kind == "normal" and params["std"] < 0:
            raise _fail(path, f"{item}.std", f"must be ≥ 0, got {params['std']}")
    size = table.get("size")
    if size is not None:
        size = _number(path, f"{item}.size", size, positive=True, integer=True)
    expected = _ESTIMATE_VARIABLES.get(name)
    if expected is not None and size is not None and size != expected:
        raise _fail(path, f"{item}.size", f"{name} has {expected} elements, got size = {size}")
    if expected is None and size is not None:
        raise _fail(path, f"{item}.size", "only estimates.factors_a/factors_b take a size")
    perturbation = table.get("perturbation", False)
    if not isinstance(perturbation, bool):
        raise _fail(path, f"{item}.perturbation", f"expected true or false, got {perturbation!r}")
    if perturbation and (kind == "choice" or name in _ESTIMATE_VARIABLES
                         or name.endswith(".fmu") or name.endswith(".tilt_deg")):
        raise _fail(path, f"{item}.perturbation", "only numeric parameters can be perturbed")
    return Distribution(name, kind, params, size, perturbation)


def parse_sweep(data: dict[str, Any], path: Path) -> Sweep:
    """Validate a decoded sweep file; errors name the file and the item."""
    _check_keys(path, "", data, _TOP_KEYS)
    name = data.get("name", path.stem)
    description = data.get("description", "")
    for key, v in (("name", name), ("description", description)):
        if not isinstance(v, str):
            raise _fail(path, key, f"expected a string, got {v!r}")
    if "base" not in data or not isinstance(data["base"], str):
        raise _fail(path, "base", "missing: the path of the base scenario (relative to this file)")
    base_path = Path(data["base"]).expanduser()
    if not base_path.is_absolute():
        base_path = (path.parent / base_path).resolve()
    try:
        base = load_scenario(base_path)
    except WmrFmuError as exc:
        raise WmrFmuError(f"{path}: base: {exc}") from None
    stop_time = data.get("stop_time")
    if stop_time is not None:
        stop_time = float(_number(path, "stop_time", stop_time, positive=True))
    samples = _number(path, "samples", data.get("samples", 1), positive=True, integer=True)
    if "seed" not in data:
        raise _fail(path, "seed", "missing: the master seed (an integer ≥ 0)")
    seed = _number(path, "seed", data["seed"], integer=True)
    if seed < 0:
        raise _fail(path, "seed", f"must be ≥ 0, got {seed}")

    run_table = data.get("run", {})
    if not isinstance(run_table, dict):
        raise _fail(path, "run", "expected a table")
    _check_keys(path, "run", run_table, _RUN_KEYS)
    lim: dict[str, Any] = {}
    for key in ("timeout", "kill_grace", "divergence_bound", "settle_threshold", "metrics_window"):
        if key in run_table:
            lim[key] = float(_number(path, f"run.{key}", run_table[key], positive=True))
    if "series" in run_table:
        if not isinstance(run_table["series"], bool):
            raise _fail(path, "run.series", f"expected true or false, got {run_table['series']!r}")
        lim["series"] = run_table["series"]
    for key in ("controller", "camera"):
        if key in run_table:
            v = run_table[key]
            if not isinstance(v, str) or v not in base.instances:
                raise _fail(path, f"run.{key}", f"unknown instance {v!r} in {base_path} "
                            f"(instances: {', '.join(base.instances)})")
            lim[key] = v
    limits = RunLimits(**lim)
    if limits.controller not in base.instances:
        raise _fail(path, "run.controller", f"the base scenario {base_path} has no instance "
                    f"'{limits.controller}'; name the controller instance")

    grid_table = data.get("grid", {})
    if not isinstance(grid_table, dict):
        raise _fail(path, "grid", "expected a table of arrays")
    grid: dict[str, tuple[Any, ...]] = {}
    for key, values in grid_table.items():
        item = f"grid.{key}"
        _check_variable(path, item, key, base, limits)
        if not isinstance(values, list) or not values:
            raise _fail(path, item, "expected a non-empty array of values")
        for v in values:
            if isinstance(v, list | dict):
                if key in ("estimates.factors_a", "estimates.factors_b") and isinstance(v, list):
                    continue
                raise _fail(path, item, f"values must be numbers, booleans or strings, got {v!r}")
        if key.endswith(".fmu") and not all(isinstance(v, str) for v in values):
            raise _fail(path, item, "FMU names must be strings")
        grid[key] = tuple(values)

    random_table = data.get("random", {})
    if not isinstance(random_table, dict):
        raise _fail(path, "random", "expected a table of distributions")
    random: list[Distribution] = []
    for key, table in random_table.items():
        item = f"random.{key}"
        _check_variable(path, item, key, base, limits)
        if key in grid:
            raise _fail(path, item, "is also a grid axis")
        if key.endswith(".fmu"):
            raise _fail(path, item, "FMU choices go on the grid")
        random.append(_parse_distribution(path, item, key, table))

    est_table = data.get("estimates")
    has_factor_variable = any(k in _ESTIMATE_VARIABLES for k in (*grid, *random_table))
    estimates: dict[str, float] | None = None
    if est_table is not None or has_factor_variable:
        est_table = est_table or {}
        if not isinstance(est_table, dict):
            raise _fail(path, "estimates", "expected a table")
        _check_keys(path, "estimates", est_table, _ESTIMATE_KEYS)
        estimates = {}
        for key in ("low_factor", "high_factor", "feature_offset"):
            if key in est_table:
                estimates[key] = float(_number(path, f"estimates.{key}", est_table[key],
                                               positive=True))
        if "margin" in est_table:
            estimates["margin"] = float(_number(path, "estimates.margin", est_table["margin"]))
        if estimates.get("high_factor", 1.3) <= estimates.get("low_factor", 0.6):
            raise _fail(path, "estimates.high_factor", "must be greater than low_factor")
        if limits.camera not in base.instances:
            raise _fail(path, "run.camera", f"estimates need the camera instance; {base_path} has "
                        f"no instance '{limits.camera}'")

    sweep = Sweep(path=path, name=name, description=description, base_path=base_path, base=base,
                  stop_time=stop_time, samples=samples, seed=seed, limits=limits, grid=grid,
                  random=tuple(random), estimates=estimates)
    digest = hashlib.sha256()
    digest.update(json.dumps(data, sort_keys=True, default=str).encode())
    digest.update(base_path.read_bytes())
    sweep = replace(sweep, fingerprint=digest.hexdigest()[:16])
    first = sweep.run(0)  # catches a mistake before any worker starts
    if first.scenario is None and not has_factor_variable:
        raise WmrFmuError(f"{path}: run 0: {first.error}")
    return sweep


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file; errors are one-line :class:`WmrFmuError`."""
    p = Path(path)
    return parse_sweep(read_toml(p, "sweep"), p.resolve())
