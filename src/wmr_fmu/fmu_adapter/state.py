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

The same machine serves the FMI 3.0 variants (``wmr-fmu build --fmi 3``): the calls keep their
FMI 2.0 names here, and :func:`fmi3_text` gives a message the FMI 3.0 names of the calls, types
and states (``fmi3DoStep``, ``fmi3GetFloat64``, *Step Mode*, ...); FMI 3.0 has no
``fmi3SetupExperiment`` (the start time comes with ``fmi3EnterInitializationMode``).

This module imports only the standard library (it is bundled into every FMU).
"""

from __future__ import annotations

import re
from enum import Enum, IntEnum


class Status(IntEnum):
    """An FMI status (``fmi2Status`` and ``fmi3Status`` have the same values)."""

    ok = 0
    warning = 1
    discard = 2
    error = 3
    fatal = 4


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


#: FMI 3.0 names of the states (the FMI 3.0 co-simulation state chart, section 4.2.4 there).
FMI3_STATE_NAMES: dict[FmiState, str] = {
    _S.INSTANTIATED: "Instantiated",
    _S.INITIALIZATION_MODE: "Initialization Mode",
    _S.STEP_COMPLETE: "Step Mode",
    _S.STEP_FAILED: "Step Mode after a discarded fmi3DoStep",
    _S.TERMINATED: "Terminated",
    _S.ERROR: "error",
    _S.FATAL: "fatal",
}
#: FMI 2.0 → FMI 3.0 names in messages (longest first; ``fmi2SetupExperiment``: its FMI 3.0
#: counterpart is the start time argument of ``fmi3EnterInitializationMode``).
_FMI3_WORDS: dict[str, str] = {
    "call fmi2SetupExperiment and fmi2EnterInitializationMode first":
        "call fmi3EnterInitializationMode first",
    "fmi2SetupExperiment": "fmi3EnterInitializationMode",
    "fmi2GetReal": "fmi3GetFloat64",
    "fmi2SetReal": "fmi3SetFloat64",
    "fmi2GetInteger": "fmi3GetInt32",
    "fmi2SetInteger": "fmi3SetInt32",
    "fmi2GetFMUstate": "fmi3GetFMUState",
    "fmi2SetFMUstate": "fmi3SetFMUState",
    "not a Real variable": "not a Float64 variable",
    "not a Integer variable": "not an Int32 variable",
}
_FMI3_PATTERN = re.compile("|".join(re.escape(w) for w in sorted(_FMI3_WORDS, key=len, reverse=True))
                           + r"|\bfmi2(?=[A-Z])")


def fmi3_text(message: str) -> str:
    """``message`` with the FMI 3.0 names of the calls and types it names."""
    if "fmi2" not in message and " variable" not in message:
        return message
    return _FMI3_PATTERN.sub(lambda m: _FMI3_WORDS.get(m.group(0), "fmi3"), message)


def fmi3_refusal(call: str, state: FmiState, where: str = "") -> str:
    """:func:`refusal` with the FMI 3.0 names of the call and the state."""
    way_out = fmi3_text(_WAY_OUT[state])
    return f"{fmi3_text(call)}{where} is not allowed in the {FMI3_STATE_NAMES[state]} state ({way_out})"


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
