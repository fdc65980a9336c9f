"""Scenario parameters that one of our FMUs would ignore, or silently default (issue 12).

Checked by ``wmr-fmu run`` (:func:`wmr_fmu.master.load_system`) and ``wmr-fmu export-ssp`` /
``export-osp`` before anything runs or is written. The rules come from the model
(:mod:`wmr_fmu.model.camera`, :mod:`wmr_fmu.model.trajectory`, :mod:`wmr_fmu.model.settings`) and
apply to the FMUs of those model names:

- **error** — a ``CameraSensor`` pose or intrinsic parameter while ``preset`` is not ``custom``, an
  ``ImageTrajectory`` parameter that the chosen ``shape`` does not use: the FMU ignores the value,
  so the run would not be the one the file describes;
- **error** — ``substeps`` on the model exchange plant ``WmrPlantME``: it declares the CS plant's
  parameter but never steps itself (the master's ``solver_steps`` is what sets its integration);
- **error** — a choice given both ways in the scenario (``preset = "pcc"`` and ``preset_code = 2``)
  whose two values disagree: the FMU takes the code, and cannot tell a String left at its default
  from one set to it, so without this check ``preset = "pcc"`` would be silently ignored;
- **warning** — a controller (``AvskcController``, ``BaselineController``, ``AvsdcController``)
  not given all its estimate parameters: the FMU does use its documented defaults (the paper's
  PCC settings), which may be what the user wants, but they do not depend on the scenario's camera.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import TYPE_CHECKING

from .errors import WmrFmuError
from .model.camera import camera_parameters_ignored
from .model.choices import CHOICES
from .model.settings import estimate_parameter_names
from .model.trajectory import TRAJECTORY_PARAMETERS, trajectory_parameters_ignored

if TYPE_CHECKING:
    from .master.fmu import LoadedFmu
    from .scenario import Scenario

#: The warnings' logger (a sweep worker silences it: the same warning for every run).
log = logging.getLogger(__name__)

#: Parameters of our model exchange FMUs that only their co-simulation twin uses (the ME plant
#: inherits the CS plant's ports; the host, not ``substeps``, sets how it is integrated).
MODEL_EXCHANGE_IGNORED: dict[str, tuple[str, ...]] = {"WmrPlantME": ("substeps",)}

#: Our controllers and whether they are the dynamic one (with φ̂_d).
CONTROLLERS: dict[str, bool] = {
    "AvskcController": False,
    "BaselineController": False,
    "AvsdcController": True,
}


def _selector(parameters: Mapping[str, object], fmu: LoadedFmu, name: str) -> str | None:
    """The value of a String parameter such as ``preset``: the item its Integer companion
    ``preset_code`` ≥ 1 selects (:mod:`wmr_fmu.model.choices`; in FMI 3.0 also by item name,
    ``preset_code = "custom"``), else given, else the FMU's start value (a code out of range
    or disagreeing with the String is refused by :func:`check_choice_agreement` first)."""
    choice = CHOICES[name]
    code = parameters.get(choice.code_name)
    if isinstance(code, str):  # an FMI 3.0 Enumeration item name (use_<name>: 0)
        code = choice.codes().get(code, 0)
    if isinstance(code, int) and not isinstance(code, bool) and 1 <= code <= len(choice.items):
        return str(choice.value_of(code))
    if name in parameters:
        value = parameters[name]
        return value if isinstance(value, str) else None
    var = fmu.variables.get(name)
    return var.start if var is not None and var.causality == "parameter" else None


def _chosen(parameters: Mapping[str, object], name: str, value: str) -> str:
    """How the scenario chose ``value`` of choice ``name``: ``preset = 'upcc'``, or
    ``preset_code = 2 ('upcc')`` when its companion selected it."""
    choice = CHOICES[name]
    code = parameters.get(choice.code_name)
    if isinstance(code, str) and code != choice.zero_item:  # FMI 3.0: by item name
        return f"{choice.code_name} = {code!r}"
    if isinstance(code, int) and not isinstance(code, bool) and code >= 1:
        return f"{choice.code_name} = {code!r} ({value!r})"
    return f"{name} = {value!r}"


def _also(names: tuple[str, ...]) -> str:
    return f" (so are {', '.join(names[1:])})" if len(names) > 1 else ""


def check_choice_agreement(scenario: Scenario, fmus: Mapping[str, LoadedFmu]) -> None:
    """Raise :class:`WmrFmuError` naming both parameters when an instance sets a choice
    (``preset``) and its companion (``preset_code``, an Integer in FMI 2.0, an Enumeration in
    FMI 3.0 given by value or item name) to different items (:mod:`wmr_fmu.model.choices`),
    or naming the companion when an FMI 2.0 Integer code is none of 0..n.
    A code of 0 (``use_preset``) defers to the String and agrees with anything."""
    for name, spec in scenario.instances.items():
        fmu, params = fmus[name], spec.parameters
        for choice in CHOICES.values():
            if choice.code_name not in params:
                continue
            if choice.name not in fmu.variables or choice.code_name not in fmu.variables:
                continue
            code = params[choice.code_name]
            if (fmu.variables[choice.code_name].type == "Integer" and isinstance(code, int)
                    and not isinstance(code, bool) and not 0 <= code <= len(choice.items)):
                # FMI 2.0: the Integer declares no range, the FMU would refuse it only at the
                # end of initialisation (the FMI 3.0 Enumeration's items are checked before)
                raise WmrFmuError(
                    f"{scenario.where(f'instances.{name}.parameters.{choice.code_name}')}: "
                    f"{choice.code_name} must be 0 (use {choice.name}) or 1..{len(choice.items)} "
                    f"({choice.legend()}), got {code!r}"
                )
            if choice.name not in params:
                continue
            if isinstance(code, bool) and choice.kind == "Boolean":  # item "true" / "false"
                code = choice.text(code)
            if isinstance(code, str):  # an FMI 3.0 Enumeration item name
                code = 0 if code == choice.zero_item else choice.codes().get(code)
            value = params[choice.name]
            if (not isinstance(code, int) or isinstance(code, bool)
                    or not 1 <= code <= len(choice.items) or not isinstance(value, str | bool)):
                continue  # no item, or the wrong type: check_parameters names it
            chosen = choice.text(choice.value_of(code))
            if choice.text(value) != chosen:
                raise WmrFmuError(
                    f"{scenario.where(f'instances.{name}.parameters.{choice.code_name}')}: "
                    f"{choice.code_name} = {params[choice.code_name]!r} selects {chosen!r} but "
                    f"instances.{name}.parameters.{choice.name} = {value!r}: they disagree; set "
                    "one of them (or both to the same item)"
                )


def check_parameter_use(scenario: Scenario, fmus: Mapping[str, LoadedFmu]) -> list[str]:
    """Raise :class:`WmrFmuError` for a parameter the FMU would ignore; the warnings (one line
    each, naming file and instance) for controllers left on their default estimates, also logged
    (logger ``wmr_fmu.parameter_use``)."""
    check_choice_agreement(scenario, fmus)
    warnings: list[str] = []
    for name, spec in scenario.instances.items():
        fmu = fmus[name]
        model, params = fmu.model_name, spec.parameters
        if model == "CameraSensor":
            preset = _selector(params, fmu, "preset")
            ignored = camera_parameters_ignored(preset, params) if preset is not None else ()
            if ignored:
                raise WmrFmuError(
                    f"{scenario.where(f'instances.{name}.parameters.{ignored[0]}')}: ignored by "
                    f"{model} with {_chosen(params, 'preset', preset)}{_also(ignored)}: a preset "
                    "fixes the pose and intrinsics; set preset = \"custom\" (or preset_code = 3) "
                    "to use explicit ones, or remove them"
                )
        elif model == "ImageTrajectory":
            shape = _selector(params, fmu, "shape")
            ignored = trajectory_parameters_ignored(shape, params) if shape is not None else ()
            if ignored:
                raise WmrFmuError(
                    f"{scenario.where(f'instances.{name}.parameters.{ignored[0]}')}: not used by "
                    f"{_chosen(params, 'shape', shape)}{_also(ignored)}: {model} uses only "
                    f"{', '.join(TRAJECTORY_PARAMETERS[shape])} for it; remove it or choose the "
                    "shape it belongs to"
                )
        elif model in MODEL_EXCHANGE_IGNORED and fmu.interface == "me":
            ignored = tuple(n for n in MODEL_EXCHANGE_IGNORED[model] if n in params)
            if ignored:
                raise WmrFmuError(
                    f"{scenario.where(f'instances.{name}.parameters.{ignored[0]}')}: ignored by "
                    f"{model}{_also(ignored)}: a model exchange FMU does not step itself, the "
                    "master integrates it; remove it and set the instance's solver_steps instead "
                    "(docs/master.md)"
                )
        elif model in CONTROLLERS:
            names = [n for n in estimate_parameter_names(CONTROLLERS[model]) if n in fmu.variables]
            missing = [n for n in names if n not in params]
            if missing:
                what = ("no estimate parameters given" if len(missing) == len(names) else
                        f"{len(missing)} of its {len(names)} estimate parameters not given "
                        f"({', '.join(missing[:3])}{', ...' if len(missing) > 3 else ''})")
                warnings.append(
                    f"{scenario.where(f'instances.{name}.parameters')}: {what}: {model} starts "
                    "from its defaults, the paper's settings for the PCC camera (initial 0.8 phi, "
                    "bounds [0.6 phi, 1.3 phi], d = 0.3 m), whatever this scenario's camera; set "
                    f"them, or derive them from a camera with an [instances.{name}.estimates] rule "
                    "(docs/scenarios.md)"
                )
    for warning in warnings:
        log.warning("%s", warning)
    return warnings
