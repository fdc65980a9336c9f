"""Loading a scenario's FMUs and every check that can be made before anything runs.

The one place where a scenario is checked against its FMUs' model descriptions, used by
``wmr-fmu run`` (:func:`load_system`), SSP/OSP export and any other tool that needs a checked
system. Each check raises :class:`~wmr_fmu.errors.WmrFmuError` with one line naming the file, the
item and the port or parameter at fault.

* :func:`resolve_fmus` — every instance's FMU file (one of ours by name, built when missing; a
  path; a scenario-local ``.py`` script, built), each distinct file read and checked once;
* :func:`check_connection` — both ends exist, output → input, same numeric type, units
  compatible (:func:`units_compatible`);
* :func:`check_parameters` — every parameter exists, is a parameter, and its value has the
  variable's type (:func:`check_parameter_value`); parameters one of our FMUs would ignore are an
  error, default estimates a warning (:mod:`wmr_fmu.parameter_use`);
* :func:`check_recorded` — recorded signals are numeric outputs;
* :func:`check_no_algebraic_loop` — no cycle through direct feed-through;
* :func:`check_scenario` — all of the above, giving a :class:`CheckedScenario`;
* :func:`load_system` — :func:`resolve_fmus` + :func:`check_scenario` + the coupling scheme:
  the :class:`LoadedSystem` the runner executes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import WmrFmuError
from ..parameter_use import check_parameter_use
from ..units import units_compatible as compatible_units
from .coupling import CouplingScheme, scheme_for
from .fmu import LoadedFmu, Variable, type_label
from .graph import Edge, find_algebraic_loop, initialization_groups
from .scripts import build_script_fmu

if TYPE_CHECKING:
    from ..scenario import Connection, Scenario

#: ``name → path`` of an FMU given by name in a scenario; called ``resolve(name, fmi=3)`` for an
#: instance that asks for FMI 3.0 (``fmi = 3``, :meth:`~wmr_fmu.scenario.Scenario.fmi_of`).
FmuResolver = Callable[..., Path]

#: Types that can be connected and recorded.
NUMERIC_TYPES = ("Real", "Integer", "Boolean", "Enumeration")


def _a(word: str) -> str:
    """``word`` with its indefinite article."""
    return f"{'an' if word[:1] in 'aeiou' else 'a'} {word}"


def default_fmu_resolver(name: str, fmi: int = 2) -> Path:
    """Path of one of our FMUs by name (its FMI 2.0 or 3.0 build), building it when missing."""
    try:
        from .. import fmubuild
    except ImportError:
        raise WmrFmuError(
            f"FMU '{name}' is one of ours but wmr_fmu.fmubuild is not available"
        ) from None
    names = fmubuild.FMU_NAMES if fmi == 2 else _fmi3_names()
    if name not in names:
        only3 = name in _fmi3_names()
        raise WmrFmuError(
            f"FMU '{name}' exists only as FMI 3.0 (fmi = 3)" if only3 else
            f"unknown FMU name '{name}' (ours: {', '.join(names)}; "
            "or give a path ending in .fmu)"
        )
    if fmi == 2:
        return Path(fmubuild.ensure_built(name))
    return Path(fmubuild.ensure_built(name, fmi=fmi))


def _fmi3_names() -> tuple[str, ...]:
    """Our FMUs that have an FMI 3.0 build (the six, and those that exist only as FMI 3.0, such
    as the model exchange plant ``WmrPlantME``)."""
    try:
        from .. import fmubuild3
    except ImportError:
        return ()
    return tuple(fmubuild3.FMU_NAMES)


def _fmi3_only(name: str) -> bool:
    from .. import fmubuild

    return name not in fmubuild.FMU_NAMES and name in _fmi3_names()


# ------------------------------------------------------------------------------------------
# the FMU files


def fmu_path_of(scenario: Scenario, instance: str, resolve_fmu: FmuResolver | None = None) -> Path:
    """The (absolute) FMU file of one instance: by name, a path, or a built ``.py`` script."""
    spec = scenario.instances[instance]
    where = scenario.where(f"instances.{instance}.fmu")
    if spec.fmu.endswith(".py"):
        path = build_script_fmu(scenario.resolve_fmu_path(spec), where)
    elif spec.fmu_is_path:
        path = scenario.resolve_fmu_path(spec)
    else:
        fmi = scenario.fmi_of(instance)
        if fmi == 2 and spec.fmi is None and _fmi3_only(spec.fmu):
            fmi = 3  # one of ours that exists only as FMI 3.0 (WmrPlantME)
        resolve = resolve_fmu or default_fmu_resolver
        try:
            path = resolve(spec.fmu) if fmi == 2 else resolve(spec.fmu, fmi=fmi)
        except WmrFmuError as exc:
            raise WmrFmuError(f"{where}: {exc}") from None
    return Path(path).resolve()


def resolve_fmus(scenario: Scenario, resolve_fmu: FmuResolver | None = None,
                 loaded_fmus: dict[Path, LoadedFmu] | None = None,
                 ) -> tuple[dict[Path, LoadedFmu], dict[str, LoadedFmu]]:
    """``(path → LoadedFmu, instance → LoadedFmu)``: each distinct file read and checked once.

    ``loaded_fmus`` lets a caller that checks many scenarios over the same files (a sweep
    worker) read each archive once: an FMU found there is reused, FMUs read here are added to
    it, and the caller owns their clean-up.
    """
    fmus: dict[Path, LoadedFmu] = {}
    instance_fmu: dict[str, LoadedFmu] = {}
    for name in scenario.instances:
        path = fmu_path_of(scenario, name, resolve_fmu)
        if path not in fmus:
            if loaded_fmus is not None and path in loaded_fmus:
                fmus[path] = loaded_fmus[path]
            else:
                fmus[path] = LoadedFmu(path, scenario.where(f"instances.{name}.fmu"))
                if loaded_fmus is not None:
                    loaded_fmus[path] = fmus[path]
        instance_fmu[name] = fmus[path]
        check_scalar_ports(scenario, name, fmus[path])
        if scenario.instances[name].solver_steps is not None and fmus[path].interface != "me":
            raise WmrFmuError(f"{scenario.where(f'instances.{name}.solver_steps')}: only for a "
                              f"model exchange FMU; {path} is a co-simulation FMU (it steps "
                              "itself)")
        asked = scenario.instances[name].fmi
        if asked is not None and fmus[path].fmi_version != asked:
            raise WmrFmuError(f"{scenario.where(f'instances.{name}.fmi')}: asks for FMI {asked}.0 "
                              f"but {path} is FMI {fmus[path].fmi_version}.0")
    return fmus, instance_fmu


# ------------------------------------------------------------------------------------------
# single checks


def check_scalar_ports(scenario: Scenario, instance: str, fmu: LoadedFmu) -> None:
    """Refuse an FMI 3.0 array input or output (a variable with ``<Dimension>``): the master
    reads, writes and records scalars only, so it would take the first element for the whole
    array. Array parameters and locals are refused only when set (:func:`check_parameters`)."""
    for v in fmu.model_description.modelVariables:
        dims = getattr(v, "dimensions", None)
        if dims and v.causality in ("input", "output"):
            raise WmrFmuError(
                f"{scenario.where(f'instances.{instance}.fmu')}: {fmu.path}: {v.causality} "
                f"'{v.name}' is an array ({v.type} with {len(dims)} dimension(s)); the master "
                "connects and records scalar variables only"
            )


def variable_of(scenario: Scenario, instance_fmu: Mapping[str, LoadedFmu], instance: str,
                name: str, item: str, what: str) -> Variable:
    """The variable ``instance.name``; raises naming ``item`` if the FMU has none."""
    fmu = instance_fmu[instance]
    var = fmu.variables.get(name)
    if var is None:
        raise WmrFmuError(
            f"{scenario.where(item)}: {what} '{instance}.{name}': {instance} ({fmu.model_name}) "
            f"has no variable '{name}'"
        )
    return var


def units_compatible(src_fmu: LoadedFmu, src: Variable, dst_fmu: LoadedFmu,
                     dst: Variable) -> bool:
    """Whether an output in ``src.unit`` may feed an input in ``dst.unit`` unconverted: either
    undeclared, the same name, or the same base-unit signature and the same power of px
    (:func:`wmr_fmu.units.units_compatible`)."""
    return compatible_units(src.unit, src_fmu.base_unit(src.unit), dst.unit,
                            dst_fmu.base_unit(dst.unit))


def check_connection(scenario: Scenario, instance_fmu: Mapping[str, LoadedFmu],
                     conn: Connection) -> Edge:
    """One connection: both ends exist, output → input, one numeric type, compatible units."""
    item = f"{conn.item} '{conn}'"
    where = scenario.where(item)
    src = variable_of(scenario, instance_fmu, conn.source.instance, conn.source.variable, item,
                      "source")
    dst = variable_of(scenario, instance_fmu, conn.target.instance, conn.target.variable, item,
                      "target")
    if src.causality != "output":
        raise WmrFmuError(f"{where}: source '{conn.source}' is {_a(src.causality)}, not an output")
    if dst.causality != "input":
        raise WmrFmuError(f"{where}: target '{conn.target}' is {_a(dst.causality)}, not an input")
    if src.type != dst.type:
        raise WmrFmuError(f"{where}: type mismatch: '{conn.source}' is {type_label(src)}, "
                          f"'{conn.target}' is {type_label(dst)}")
    if src.type not in NUMERIC_TYPES:
        raise WmrFmuError(f"{where}: {type_label(src)} connections are not supported")
    if not units_compatible(instance_fmu[conn.source.instance], src,
                            instance_fmu[conn.target.instance], dst):
        raise WmrFmuError(f"{where}: unit mismatch: '{conn.source}' is [{src.unit}], "
                          f"'{conn.target}' is [{dst.unit}]")
    return Edge(conn.source.instance, src.name, conn.target.instance, dst.name)


def check_parameter_value(where: str, var: Variable, value: Any) -> Any:
    """``value`` as the variable's type needs it (Real: a float; Enumeration: its integer or
    the name of one of its items, given as the item's value); raises naming ``where``."""
    t = var.type
    label = type_label(var)
    if t == "Real":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise WmrFmuError(f"{where}: {label} parameter needs a number, got {value!r}")
        return float(value)
    if (t == "Enumeration" and isinstance(value, bool)
            and {"false", "true"} <= {n for n, _ in var.items}):
        value = "true" if value else "false"  # a Boolean choice's items (phi_d_bounded_code)
    if t == "Enumeration" and var.items and isinstance(value, str):
        by_name = dict(var.items)
        if value not in by_name:
            raise WmrFmuError(f"{where}: '{value}' is not an item of the Enumeration "
                              f"(items: {', '.join(n for n, _ in var.items)})")
        return by_name[value]
    if t == "Enumeration" and var.items and isinstance(value, int) and not isinstance(value, bool):
        if value not in {v for _, v in var.items}:
            raise WmrFmuError(f"{where}: {value} is not the value of an item of the Enumeration "
                              "(items: " + ", ".join(f"{n} = {v}" for n, v in var.items) + ")")
        return value
    if t in ("Integer", "Enumeration"):
        if isinstance(value, bool) or not isinstance(value, int):
            raise WmrFmuError(f"{where}: {label} parameter needs an integer"
                              + (" or an item name" if t == "Enumeration" else "")
                              + f", got {value!r}")
        if not -(2**31) <= value < 2**31:
            raise WmrFmuError(f"{where}: {value} does not fit a 32-bit {label}")
        return value
    if t == "Boolean":
        if not isinstance(value, bool):
            raise WmrFmuError(f"{where}: Boolean parameter needs true or false, got {value!r}")
        return value
    if t == "String":
        if not isinstance(value, str):
            raise WmrFmuError(f"{where}: String parameter needs a string, got {value!r}")
        return value
    raise WmrFmuError(f"{where}: parameters of type {label} are not supported")


def check_parameters(scenario: Scenario, instance_fmu: Mapping[str, LoadedFmu],
                     instance: str) -> list[tuple[Variable, Any]]:
    """``[(variable, checked value)]`` of one instance's parameters."""
    fmu = instance_fmu[instance]
    values = []
    for pname, value in scenario.instances[instance].parameters.items():
        where = scenario.where(f"instances.{instance}.parameters.{pname}")
        var = fmu.variables.get(pname)
        if var is None:
            raise WmrFmuError(f"{where}: unknown parameter: {instance} ({fmu.model_name}) has "
                              f"no variable '{pname}'")
        if var.causality != "parameter":
            raise WmrFmuError(f"{where}: '{instance}.{pname}' is {_a(var.causality)}, "
                              "not a parameter")
        if fmu.fmi_version == 3 and any(
                getattr(v, "dimensions", None) for v in fmu.model_description.modelVariables
                if v.name == pname):
            raise WmrFmuError(f"{where}: '{instance}.{pname}' is an array parameter; a scenario "
                              "sets scalar parameters only")
        values.append((var, check_parameter_value(where, var, value)))
    return values


@dataclass(frozen=True)
class Port:
    """One variable of one instance."""

    instance: str
    var: Variable


def check_recorded(scenario: Scenario, instance_fmu: Mapping[str, LoadedFmu]) -> list[Port]:
    """The recorded signals: ``record`` (numeric outputs only), default every numeric output."""
    if scenario.record is None:
        return [Port(name, v) for name in scenario.instances
                for v in instance_fmu[name].outputs() if v.type in NUMERIC_TYPES]
    recorded = []
    for i, ref in enumerate(scenario.record):
        item = f"record[{i}]"
        var = variable_of(scenario, instance_fmu, ref.instance, ref.variable, item,
                          "recorded signal")
        if var.causality != "output":
            raise WmrFmuError(f"{scenario.where(item)}: '{ref}' is {_a(var.causality)}; only "
                              "outputs can be recorded")
        if var.type not in NUMERIC_TYPES:
            raise WmrFmuError(f"{scenario.where(item)}: {type_label(var)} signals cannot be "
                              "recorded")
        recorded.append(Port(ref.instance, var))
    return recorded


def unrecorded_outputs(scenario: Scenario, instance_fmu: Mapping[str, LoadedFmu]) -> list[str]:
    """A warning (also logged) when the default ``record`` (every output) leaves out outputs of
    a type the master does not record (an FMI 3.0 Float32, Int64, UInt8, Binary, Clock ...; a
    String), so that a column missing from ``result.csv`` is never a silent surprise."""
    if scenario.record is not None:
        return []
    left = [f"{name}.{v.name} ({type_label(v)})" for name in scenario.instances
            for v in instance_fmu[name].outputs() if v.type not in NUMERIC_TYPES]
    if not left:
        return []
    from ..parameter_use import log

    warning = (f"{scenario.where('record')}: not recorded (default: every output): "
               f"{', '.join(left[:4])}{', ...' if len(left) > 4 else ''}: the master records "
               "Float64/Real, Int32/Integer, Boolean and Enumeration outputs only")
    log.warning("%s", warning)
    return [warning]


def check_no_algebraic_loop(scenario: Scenario, edges: list[Edge],
                            feedthrough: Mapping[str, Mapping[str, tuple[str, ...]]]) -> None:
    loop = find_algebraic_loop(edges, feedthrough)
    if loop is not None:
        raise WmrFmuError(f"{scenario.where('connections')}: algebraic loop through direct "
                          "feed-through: " + " -> ".join(loop))


# ------------------------------------------------------------------------------------------
# the whole scenario


@dataclass
class CheckedScenario:
    """A scenario whose connections, parameters and recorded signals passed every check."""

    scenario: Scenario
    instance_fmu: dict[str, LoadedFmu]
    edges: list[Edge]
    #: instance → [(variable, value converted to its type)]
    parameters: dict[str, list[tuple[Variable, Any]]]
    recorded: list[Port]
    #: instance → {output: the inputs it depends on directly}
    feedthrough: dict[str, dict[str, tuple[str, ...]]]
    #: one-line warnings (e.g. a controller left on its default estimates)
    warnings: list[str] = field(default_factory=list)


def check_scenario(scenario: Scenario, instance_fmu: Mapping[str, LoadedFmu]) -> CheckedScenario:
    """Every static check of ``scenario`` against its FMUs (see the module)."""
    edges = [check_connection(scenario, instance_fmu, c) for c in scenario.connections]
    parameters = {name: check_parameters(scenario, instance_fmu, name)
                  for name in scenario.instances}
    warnings = check_parameter_use(scenario, dict(instance_fmu))
    recorded = check_recorded(scenario, instance_fmu)
    warnings += unrecorded_outputs(scenario, instance_fmu)
    feedthrough = {n: instance_fmu[n].feedthrough for n in scenario.instances}
    check_no_algebraic_loop(scenario, edges, feedthrough)
    return CheckedScenario(scenario, dict(instance_fmu), edges, parameters, recorded,
                           feedthrough, warnings)


@dataclass
class LoadedSystem(CheckedScenario):
    """A checked scenario with its FMU files, coupling scheme and initialisation order."""

    fmus: dict[Path, LoadedFmu] = field(default_factory=dict)
    scheme: CouplingScheme | None = None
    #: instances grouped for initial-value propagation, in dependency order
    init_groups: list[list[str]] = field(default_factory=list)

    @property
    def order(self) -> list[str]:
        """The instances in the order the coupling scheme handles them at a point."""
        assert self.scheme is not None
        return list(self.scheme.order)

    def cleanup(self) -> None:
        for f in self.fmus.values():
            f.cleanup()


def load_system(scenario: Scenario, resolve_fmu: FmuResolver | None = None,
                loaded_fmus: dict[Path, LoadedFmu] | None = None) -> LoadedSystem:
    """Read every FMU of the scenario and check everything that can be checked statically.

    Nothing is instantiated. ``loaded_fmus``: see :func:`resolve_fmus`.
    """
    fmus, instance_fmu = resolve_fmus(scenario, resolve_fmu, loaded_fmus)
    checked = check_scenario(scenario, instance_fmu)
    names = list(scenario.instances)
    scheme = scheme_for(scenario, checked.edges, checked.feedthrough)
    groups = initialization_groups(names, checked.edges, checked.feedthrough)
    return LoadedSystem(**vars(checked), fmus=fmus, scheme=scheme, init_groups=groups)
