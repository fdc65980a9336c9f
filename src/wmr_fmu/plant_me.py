"""The plant as an FMI 3.0 Model Exchange FMU (``WmrPlantME``): the host integrates it.

:class:`PlantModelExchange` is mixed in front of the ``WmrPlant`` slave (``fmus/WmrPlant.py``,
unchanged) by the FMI 3.0 build (:mod:`wmr_fmu.fmubuild3`). Ports, parameters, checks, state
machine and FMU state are the co-simulation plant's; what changes is who integrates:

- **Continuous states** ``state_x_b``, ``state_y_b``, ``state_theta``, ``state_v``,
  ``state_omega`` (FMI 3.0 has a fixed number of states), with derivatives
  ``der(state_x_b)`` ... from :meth:`wmr_fmu.model.robot.PlantModel.derivative` — the function
  the co-simulation plant's RK4 evaluates at each stage — for the saturated inputs
  (:meth:`~wmr_fmu.model.robot.PlantModel.saturated_inputs`) plus the built-in disturbance (58)
  f(t) at the host's time. *dynamic* mode: all five evolve by (19). *kinematic* mode with an
  actuator lag: v, ω are the lag states. *kinematic* without lag: v, ω are not dynamic — their
  states have derivative 0 and are not used, and the outputs ``v``, ``omega`` are the saturated
  commands (the co-simulation plant holds the command over the step; before the first step it
  shows v0, ω0).
- **Outputs** are computed from the states (and, for v, ω in ideal kinematic mode, the inputs)
  whenever the host changed the time, the states or an input.
- No events, no event indicators; ``fmi3CompletedIntegratorStep`` needs no call.

Imports only the standard library and the adapter (bundled into the ME FMU).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, ClassVar

from .fmu_adapter import FmiState, StepError

#: (state, output it stands for, unit).
STATES: tuple[tuple[str, str, str], ...] = (
    ("state_x_b", "x_b", "m"),
    ("state_y_b", "y_b", "m"),
    ("state_theta", "theta", "rad"),
    ("state_v", "v", "m/s"),
    ("state_omega", "omega", "rad/s"),
)
#: Unit of the time derivative of a state's unit.
_RATE_UNITS = {"m": "m/s", "rad": "rad/s", "m/s": "m/s2", "rad/s": "rad/s2"}
#: The parameters the states start from, in state order.
INITIAL_STATE_PARAMETERS = ("x0", "y0", "theta0", "v0", "omega0")


class PlantModelExchange:
    """Model Exchange mixin of the ``WmrPlant`` slave (see the module). The FMU's class is
    ``WmrPlantME(PlantModelExchange, WmrPlant, Fmi3Slave, ModelExchange)``: pythonfmu3's
    ``ModelExchange`` last, after ``Fmi3SlaveBase`` (its metaclass wraps the ``__init__`` a
    class has when created, so in front of the slave's it would end the ``__init__`` chain)."""

    #: Read by the build: the ModelExchange interface, and these continuous states.
    model_exchange: ClassVar[bool] = True
    #: In ideal kinematic mode the outputs v, ω follow the inputs at once.
    direct_feedthrough: ClassVar[bool] = True
    #: Read by the build: the inputs each output depends on directly (every output also depends
    #: on the continuous states); declared in ``<ModelStructure>``.
    me_feedthrough: ClassVar[dict[str, tuple[str, ...]]] = {
        "v": ("v_cmd", "omega_cmd"), "omega": ("v_cmd", "omega_cmd")}

    def declare(self) -> None:
        super().declare()  # type: ignore[misc]  (the WmrPlant ports)
        ports = self.ports  # type: ignore[attr-defined]
        # the CS plant's RK4 sub-steps: kept (same value references as WmrPlant), not used here
        ports["substeps"] = replace(ports["substeps"], description=(
            "not used by the Model Exchange plant (the importer's solver integrates it); "
            "kept so the ports match WmrPlant"))
        register = self.register_extra  # type: ignore[attr-defined]
        #: value references of the states and of their derivatives, in state order
        self.state_references: list[int] = []
        self.derivative_references: list[int] = []
        for i, (state, output, unit) in enumerate(STATES):
            self.state_references.append(register(
                state, lambda i=i: self.get_continuous_states()[i],
                "is a continuous state: set it with fmi3SetContinuousStates",
                description=f"continuous state of the output {output}", unit=unit))
        for i, (state, _, unit) in enumerate(STATES):
            self.derivative_references.append(register(
                f"der({state})", lambda i=i: self.get_continuous_state_derivatives()[i],
                "is a state derivative and cannot be set",
                description=f"time derivative of {state}", unit=_RATE_UNITS[unit],
                derivative=self.state_references[i]))

    # ------------------------------------------------------------------ outputs
    def update_outputs(self) -> None:
        super().update_outputs()  # type: ignore[misc]
        plant = self.plant  # type: ignore[attr-defined]
        if plant.mode == "kinematic" and not plant._lag:
            p = self.values  # type: ignore[attr-defined]
            p["v"], p["omega"] = plant.saturated_inputs(p["v_cmd"], p["omega_cmd"])

    # ------------------------------------------------------------------ continuous states
    def get_number_of_continuous_states(self) -> int:
        return len(STATES)

    def get_nominals_of_continuous_states(self, size: int = len(STATES)) -> list[float]:
        return [1.0] * size

    def get_continuous_states(self) -> list[float]:
        plant = self._plant()
        if plant is None:  # before initialisation ends: the initial state from the parameters
            return [float(self.values[n]) for n in INITIAL_STATE_PARAMETERS]  # type: ignore[attr-defined]
        return list(plant.state)

    def set_continuous_states(self, values: list[float]) -> None:
        def store() -> None:
            plant = getattr(self, "plant", None)
            if plant is None:
                raise ValueError("the continuous states are set when initialisation has ended")
            state = [float(v) for v in values]
            if len(state) != len(STATES) or not all(map(math.isfinite, state)):
                raise ValueError(f"continuous states must be {len(STATES)} finite numbers, "
                                 f"got {state!r}")
            plant.state = state
            self.outputs_stale = True

        self._guarded("fmi3SetContinuousStates", store)  # type: ignore[attr-defined]

    def set_time(self, time: float) -> None:
        self.time = float(time)
        self.outputs_stale = True

    def get_continuous_state_derivatives(self) -> list[float]:
        """ẋ of the states at the current time, states and inputs (zeros, with an error logged,
        if they are not finite or the plant is not initialised)."""
        derivatives = self._guarded("fmi3GetContinuousStateDerivatives",  # type: ignore[attr-defined]
                                    self._derivatives, default=None)
        return list(derivatives) if derivatives is not None else [0.0] * len(STATES)

    def _plant(self) -> Any:
        """The plant model (None before initialisation); in Initialization Mode the provisional
        one of the parameters set so far (as the initial outputs are)."""
        if self.state is FmiState.INITIALIZATION_MODE and self.initial_outputs_stale:  # type: ignore[attr-defined]
            self._initial_outputs()  # type: ignore[attr-defined]
        return getattr(self, "plant", None)

    def _derivatives(self) -> tuple[float, ...]:
        plant = self._plant()
        if plant is None:
            raise StepError("the derivatives are available when initialisation has ended")
        if not self._inputs_finite():  # type: ignore[attr-defined]
            self._check_finite("input", "input")  # type: ignore[attr-defined]  (raises)
        p = self.values  # type: ignore[attr-defined]
        if plant.mode == "kinematic":
            u1, u2, f1, f2 = p["v_cmd"], p["omega_cmd"], 0.0, 0.0
        else:
            u1, u2 = p["force_cmd"], p["torque_cmd"]
            f1, f2 = p["disturbance_force"], p["disturbance_torque"]
        u1, u2 = plant.saturated_inputs(u1, u2)
        if plant.disturbance is not None:
            d1, d2 = plant.disturbance(self.time)
            f1, f2 = f1 + d1, f2 + d2
        derivatives = plant.derivative(plant.state, u1, u2, f1, f2)
        if not all(map(math.isfinite, derivatives)):
            raise StepError(f"the model produced non-finite derivatives {list(derivatives)!r} "
                            f"at t={self.time!r}")
        return derivatives

