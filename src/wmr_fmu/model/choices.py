"""The named choices of the FMUs, one table each: the values, their Integer codes, descriptions.

A choice is a String (or Boolean) parameter with a fixed set of values, such as the camera's
``preset``. Each FMU that has one also declares an Integer companion ``<name>_code`` so that a
host which sets only Real and Integer variables (FMPy's ``simulate_ssp``, many simple masters)
can select every value:

- ``<name>_code = 0`` (its start value): use the String/Boolean parameter itself;
- ``<name>_code = k`` (1 ≤ k ≤ n): the k-th item of the table below, in order;
- both given and disagreeing (the String/Boolean not at its default and not the item of the code)
  is an error at the end of initialisation naming both parameters.

This module is the only place that lists the values (the model modules take their name tuples
from it, the FMUs declare both variables from it with ``WmrSlave.choice``, the SSP export writes
the codes from it). Pure data: no FMI import.

In the FMI 3.0 variants the companion is an **Enumeration** of the type :attr:`Choice.type_name`
(``CameraPreset`` ...) whose items are :meth:`Choice.enumeration_items`: value 0 named
``use_<name>`` (:attr:`Choice.zero_item`), then the items of the table with their codes; in FMI
2.0 it is an Integer with the same values.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass


@dataclass(frozen=True)
class ChoiceItem:
    """One value of a choice; its code is its position in :attr:`Choice.items`, from 1."""

    name: str  # the String value ("false"/"true" for a Boolean choice)
    description: str


@dataclass(frozen=True)
class Choice:
    """A parameter with a fixed set of values and its Integer companion ``<name>_code``."""

    name: str  # the String (or Boolean) parameter
    items: tuple[ChoiceItem, ...]  # code k selects items[k - 1]
    default: str  # the parameter's start value (an item name)
    description: str  # what is chosen (the parameter's description starts with it)
    kind: str = "String"  # "String" or "Boolean" (items "false", "true")
    case_sensitive: bool = True  # False: "UPCC" is "upcc" (the camera's preset)
    #: The name of the companion's FMI 3.0 EnumerationType (CamelCase, distinct from every
    #: variable name); "" only for a choice no FMU declares.
    type_name: str = ""

    def __post_init__(self) -> None:
        if self.default not in self.names:
            raise ValueError(f"choice {self.name}: default {self.default!r} is not an item")
        if self.zero_item in self.names or len(set(self.names)) != len(self.names):
            raise ValueError(f"choice {self.name}: the item names must be distinct and not "
                             f"{self.zero_item!r}")
        if self.kind == "Boolean" and self.names != ("false", "true"):
            raise ValueError(f"choice {self.name}: a Boolean choice has the items false, true")

    @property
    def code_name(self) -> str:
        """The Integer companion's name."""
        return f"{self.name}_code"

    @property
    def names(self) -> tuple[str, ...]:
        """The item names in code order (code = index + 1)."""
        return tuple(item.name for item in self.items)

    @property
    def start(self) -> str | bool:
        """The parameter's start value in its own type."""
        return self.default == "true" if self.kind == "Boolean" else self.default

    @property
    def zero_item(self) -> str:
        """The name of code 0 in the FMI 3.0 Enumeration: ``use_<name>``."""
        return f"use_{self.name}"

    def enumeration_items(self) -> tuple[tuple[str, int, str], ...]:
        """The FMI 3.0 EnumerationType's items, (name, value, description): 0 = ``use_<name>``,
        then the table's items with their codes 1..n."""
        return ((self.zero_item, 0, f"use the {self.kind} parameter {self.name}"),
                *((item.name, k, item.description) for k, item in enumerate(self.items, 1)))

    def codes(self) -> dict[str, int]:
        """Item name → code."""
        return {item.name: k for k, item in enumerate(self.items, 1)}

    def text(self, value: str | bool) -> str:
        """The item name of a parameter value (a Boolean as ``"false"``/``"true"``; a
        case-insensitive choice in lower case); not checked against the items."""
        if self.kind == "Boolean":
            return "true" if value else "false"
        return str(value) if self.case_sensitive else str(value).lower()

    def code_of(self, value: str | bool) -> int:
        """The code of a parameter value (ValueError naming the parameter if it is no item)."""
        code = self.codes().get(self.text(value))
        if code is None:
            raise ValueError(f"{self.name} must be one of {list(self.names)}, got {value!r}")
        return code

    def value_of(self, code: int) -> str | bool:
        """The parameter value (in its own type) that code ``code`` ≥ 1 selects."""
        if not 1 <= code <= len(self.items):
            raise ValueError(
                f"{self.code_name} must be 0 (use {self.name}) or 1..{len(self.items)} "
                f"({self.legend()}), got {code!r}"
            )
        name = self.items[code - 1].name
        return name == "true" if self.kind == "Boolean" else name

    def resolve(self, value: str | bool, code: int) -> str | bool:
        """The value in effect for parameter value ``value`` and companion ``code``: ``value``
        when ``code`` is 0, else the code's item; ValueError naming both when ``value`` is not at
        its default and names another item (a value that is no item is left to the model)."""
        if code == 0:
            return value
        chosen = self.value_of(code)
        if self.text(value) != self.default and self.text(value) != self.text(chosen):
            raise ValueError(
                f"{self.name} = {value!r} and {self.code_name} = {code} ({self.text(chosen)!r}) "
                f"disagree: set one of them (or both to the same value)"
            )
        return chosen

    def in_parameters(self, parameters: Mapping[str, object]) -> str | bool:
        """The value in effect for the parameters ``parameters`` of an FMU (a scenario's
        ``[instances.X.parameters]``), as the FMU resolves it: the parameter (default its start
        value) and its companion (default 0) through :meth:`resolve`; ValueError naming the
        parameter for a companion that is not an integer or a disagreement. Unlike the FMU,
        which cannot tell a String left at its default from one set to it, a parameter *given*
        here with another item than the code's disagrees too (``preset = "pcc"`` with
        ``preset_code = 2``), as ``wmr-fmu run`` refuses it (:mod:`wmr_fmu.parameter_use`)."""
        code = parameters.get(self.code_name, 0)
        if isinstance(code, bool) or not isinstance(code, int):
            raise ValueError(f"{self.code_name} must be an integer, got {code!r}")
        value = parameters.get(self.name, self.start)
        if self.kind == "Boolean" and not isinstance(value, bool):
            raise ValueError(f"{self.name} must be true or false, got {value!r}")
        value = value if self.kind == "Boolean" else str(value)
        if code != 0 and self.name in parameters and self.text(value) != self.text(self.value_of(code)):
            raise ValueError(
                f"{self.name} = {value!r} and {self.code_name} = {code} "
                f"({self.text(self.value_of(code))!r}) disagree: set one of them (or both to the "
                "same value)"
            )
        return self.resolve(value, code)

    def legend(self) -> str:
        """``1 = pcc, 2 = upcc, 3 = custom``."""
        return ", ".join(f"{k} = {item.name}" for k, item in enumerate(self.items, 1))

    def code_description(self, as_type: str = "Integer") -> str:
        """The companion's description (written into modelDescription.xml; ``as_type``: its FMI
        type, Integer in FMI 2.0, Enumeration in FMI 3.0)."""
        article = "an" if as_type[0] in "AEIOU" else "a"
        return (f"{self.description}, as {article} {as_type} for hosts that set no {self.kind}: "
                f"0 = use {self.name}; {self.legend()}")


def _items(*pairs: tuple[str, str]) -> tuple[ChoiceItem, ...]:
    return tuple(ChoiceItem(name, description) for name, description in pairs)


#: CameraSensor ``preset``: the camera of Table 1, or explicit intrinsics and pose.
CAMERA_PRESET = Choice(
    "preset",
    _items(("pcc", "parallel camera case of Table 1 (p = (1, 1, 3) m, roll π)"),
           ("upcc", "unparallel camera case of Table 1 (the PCC camera tilted by π/10)"),
           ("custom", "the explicit intrinsics and pose parameters")),
    "pcc", "camera of Table 1", case_sensitive=False, type_name="CameraPreset",
)

#: WmrPlant ``mode``: velocity commands (kinematics (1)-(5)) or force/torque (dynamics (19)).
PLANT_MODE = Choice(
    "mode",
    _items(("kinematic", "inputs v_cmd, omega_cmd, kinematics (1)-(5)"),
           ("dynamic", "inputs force_cmd, torque_cmd and the disturbance, dynamics (19), (58)")),
    "kinematic", "plant mode", type_name="PlantMode",
)

#: ImageTrajectory ``shape``: the desired image trajectory.
TRAJECTORY_SHAPE = Choice(
    "shape",
    _items(("circle", "circle (56)"), ("line", "straight line (57)"),
           ("figure_eight", "figure eight (a Lissajous curve)")),
    "circle", "trajectory shape", type_name="TrajectoryShape",
)

#: AvsdcController ``velocity_estimator``: the source of the image velocity ẏ.
VELOCITY_ESTIMATOR = Choice(
    "velocity_estimator",
    _items(("model", "frames, and the estimated camera model with the wheel velocities between"),
           ("finite_difference", "differences of consecutive frames"),
           ("fused", "frames, the nominal camera model and a learnt bias between")),
    "model", "image velocity estimate", type_name="VelocityEstimator",
)

#: AvsdcController ``phi_d_bounded`` (Boolean): φ̂_d free as (48) or projected onto its box.
PHI_D_BOUNDED = Choice(
    "phi_d_bounded",
    _items(("false", "φ̂_d free, as (48)"),
           ("true", "φ̂_d projected onto [phi_d_lower, phi_d_upper]")),
    "false", "project φ̂_d onto its box", kind="Boolean", type_name="PhiDBounded",
)

#: Every choice, by parameter name (the names are distinct across the FMUs).
CHOICES: dict[str, Choice] = {c.name: c for c in (CAMERA_PRESET, PLANT_MODE, TRAJECTORY_SHAPE,
                                                  VELOCITY_ESTIMATOR, PHI_D_BOUNDED)}


def enumeration_codes(parameters: Mapping[str, object]) -> dict[str, object]:
    """``parameters`` of an FMI 3.0 instance with each choice's companion given by Enumeration
    item name (``preset_code = "upcc"``, ``"use_preset"``; for a Boolean choice also ``true`` /
    ``false``) as the item's value, as the master sets it; everything else as it is (a name that
    is no item stays, for :meth:`Choice.in_parameters` to refuse)."""
    out = dict(parameters)
    for choice in CHOICES.values():
        code = out.get(choice.code_name)
        if isinstance(code, bool) and choice.kind == "Boolean":
            code = choice.text(code)
        if isinstance(code, str):
            value = 0 if code == choice.zero_item else choice.codes().get(code)
            if value is not None:
                out[choice.code_name] = value
    return out
