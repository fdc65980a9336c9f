"""The FMI 2.0 co-simulation state machine of a wmr-fmu slave: the states and the calls allowed in each.

The states are those of the FMI 2.0 co-simulation state chart (section 4.2.4 of the standard):

================== ==============================================================================
state              entered by
================== ==============================================================================
instantiated       ``fmi2Instantiate``; ``fmi2Reset`` (the runtime creates a fresh slave object)
initializationMode ``fmi2EnterInitializationMode``
stepComplete       ``fmi2ExitInitializationMode`` or ``fmi2DoStep`` returning fmi2OK/fmi2Warning
                   (the standard's *slaveInitialized* super-state; ``fmi2DoStep`` never returns
                   fmi2Pending here, so stepInProgress and stepCanceled are never entered)
stepFailed         ``fmi2DoStep`` returning fmi2Discard
terminated         ``fmi2Terminate``
error              any call that returns fmi2Error (a call the state does not allow included)
fatal              any call that returns fmi2Fatal
================== ==============================================================================

``fmi2SetFMUstate`` returns the instance to the state it was in when the FMU state was taken
(from *error* too: the standard's way to continue after an error).

:data:`ALLOWED` lists, per FMI function that reaches the slave, the states it may be called in —
the masks of the standard's table (as the Reference FMUs keep them). A call outside its mask is
refused with fmi2Error naming the call and the state (:func:`refusal`). The table deviates from
the standard in one place, deliberately: ``fmi2Get*`` is also allowed in *instantiated*, where it
returns the start values (FMI 2.0 leaves reading them there undefined; tools read start values
before initialisation and nothing can go wrong by answering).

Functions that never reach the slave are decided by the runtime (``fmi_runtime``): ``fmi2Reset``
and ``fmi2FreeInstance`` (allowed in every state but after an exception escaped the slave),
``fmi2SetDebugLogging``, ``fmi2CancelStep``/``fmi2Get*Status``, serialisation (a class method on
an FMU state object, no instance state involved) and the unsupported derivative functions.

This module imports only the standard library (it is bundled into every FMU).
"""

from __future__ import annotations

from enum import Enum


class FmiState(Enum):
    """An FMI 2.0 co-simulation state (value: the standard's name for it)."""

    INSTANTIATED = "instantiated"
    INITIALIZATION_MODE = "initializationMode"
    STEP_COMPLETE = "stepComplete"
    STEP_FAILED = "stepFailed"
    TERMINATED = "terminated"
    ERROR = "error"
    FATAL = "fatal"


_S = FmiState
#: Every state in which the instance still holds a usable model (get and FMU state calls).
_READABLE = frozenset({_S.INITIALIZATION_MODE, _S.STEP_COMPLETE, _S.STEP_FAILED, _S.TERMINATED,
                       _S.ERROR})
_SETTABLE = frozenset({_S.INSTANTIATED, _S.INITIALIZATION_MODE, _S.STEP_COMPLETE})
_GET = _READABLE | {_S.INSTANTIATED}  # the one deviation: start values (see the module)
_FMU_STATE = _READABLE | {_S.INSTANTIATED}

#: FMI function → the states it may be called in.
ALLOWED: dict[str, frozenset[FmiState]] = {
    "fmi2SetupExperiment": frozenset({_S.INSTANTIATED}),
    "fmi2EnterInitializationMode": frozenset({_S.INSTANTIATED}),
    "fmi2ExitInitializationMode": frozenset({_S.INITIALIZATION_MODE}),
    "fmi2DoStep": frozenset({_S.STEP_COMPLETE}),
    "fmi2Terminate": frozenset({_S.STEP_COMPLETE, _S.STEP_FAILED}),
    "fmi2GetReal": _GET,
    "fmi2GetInteger": _GET,
    "fmi2GetBoolean": _GET,
    "fmi2GetString": _GET,
    "fmi2SetReal": _SETTABLE,
    "fmi2SetInteger": _SETTABLE,
    "fmi2SetBoolean": _SETTABLE,
    "fmi2SetString": _SETTABLE,
    "fmi2GetFMUstate": _FMU_STATE,
    "fmi2SetFMUstate": _FMU_STATE,
}

#: What a host can do next, per state (the end of a refusal message).
_WAY_OUT: dict[FmiState, str] = {
    _S.INSTANTIATED: "call fmi2SetupExperiment and fmi2EnterInitializationMode first",
    _S.INITIALIZATION_MODE: "call fmi2ExitInitializationMode first",
    _S.STEP_COMPLETE: "the instance is initialised",
    _S.STEP_FAILED: "the last fmi2DoStep was discarded; terminate, reset or restore a saved "
                    "FMU state",
    _S.TERMINATED: "call fmi2Reset to simulate again",
    _S.ERROR: "a call returned fmi2Error; call fmi2Reset or restore a saved FMU state",
    _S.FATAL: "a call returned fmi2Fatal; free the instance",
}


def allowed(call: str, state: FmiState) -> bool:
    """True when FMI function ``call`` may be called in ``state``."""
    return state in ALLOWED[call]


def refusal(call: str, state: FmiState, where: str = "") -> str:
    """The fmi2Error message for ``call`` (``where``: e.g. `` at t=0.5``) made in a state that
    does not allow it."""
    return f"{call}{where} is not allowed in the {state.value} state ({_WAY_OUT[state]})"


def after_status(state: FmiState, status: int) -> FmiState:
    """The state after a call logged a message of FMI status ``status`` (2 discard, 3 error,
    4 fatal) in ``state``: fatal stays fatal; error and fatal are entered from anywhere; a
    discarded step fails the step."""
    if state is _S.FATAL or status >= 4:
        return _S.FATAL
    if status == 3:
        return _S.ERROR
    if status == 2 and state is _S.STEP_COMPLETE:
        return _S.STEP_FAILED
    return state
