"""What the pythonfmu (FMI 2.0) and pythonfmu3 (FMI 3.0) adapters share, free of either:
the build's site-packages for the build's own interpreter, the step-size rule, and FMU
states as data (``paramspec.fmu_state``), checked against the slave's own attributes.
"""

from __future__ import annotations

import copy
import json
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from paramspec import fmu_state, specs

__all__ = ["REFERENCE", "check_state", "check_step", "params_from", "restore_state",
           "running_python", "state_from_bytes", "state_to_bytes", "step_periods", "take_state"]


def _add_build_site_packages() -> None:
    """Append the build interpreter's site-packages to ``sys.path`` when it is the one
    running this FMU (a C host that loaded its libpython, or the build venv itself).

    Another interpreter (Debian's python3, another version) keeps its own packages: the
    build's compiled ones would not load in it. Appended last, these folders never shadow
    what a Python host already provides.
    """
    # The folder the top-level package sits in: the FMU's resources/ (in an FMU this
    # module is <bundle>.paramspec.slave_common).
    listing = Path(__file__).resolve().parents[__name__.count(".")] / "python_paths.txt"
    if not listing.is_file():
        return
    head, *folders = listing.read_text().splitlines()
    build = json.loads(head)
    same = (tuple(build["version"]) == sys.version_info[:2]
            and os.path.realpath(build["base_prefix"]) == os.path.realpath(sys.base_prefix))
    for line in folders if same else ():
        if line and line not in sys.path:
            sys.path.append(line)


_add_build_site_packages()


#: A slave's attributes that are FMI machinery, not state: pythonfmu's (and pythonfmu3's)
#: registry of variables (getters that close over the slave), its log and identity, our
#: access tables, and what the slave found of the machine it runs on (whether moordyn
#: imports).
_NOT_STATE = frozenset({"vars", "log_queue", "_tables", "_fast", "_input_bounds",
                        "instance_name", "resources", "visible", "guid", "author",
                        "license", "version", "copyright", "_moordyn",
                        "modelName", "description", "default_experiment",
                        "event_indicators", "type_definitions", "units"})


class _Refused:
    """A state that could not be taken or read, and why: setting it is an error."""

    __slots__ = ("reason",)

    def __init__(self, reason: str) -> None:
        self.reason = reason


def _state_of(slave) -> dict[str, Any]:
    return {k: v for k, v in vars(slave).items() if k not in _NOT_STATE}


def take_state(slave, log_error: Callable[[Any, str], None], call: str):
    """A deep copy of everything else: the model or law object with all its internal
    state, the inputs, the parameters, the flags (initialized, failed). A slave whose
    state cannot be copied (``_state_refusal()`` says why) logs an error, naming ``call``
    (the FMI function), and gives none."""
    refusal = getattr(slave, "_state_refusal", lambda: None)()
    if refusal is None:
        try:
            return copy.deepcopy(_state_of(slave))
        except (TypeError, copy.Error) as exc:
            refusal = f"the slave's state cannot be copied ({exc})"
    log_error(slave, f"{call} refused: {refusal}")
    return _Refused(refusal)


def _check_attributes(state, reference: dict[str, Any]) -> None:
    """Raise :class:`paramspec.fmu_state.StateError` unless ``state`` has the attributes
    of ``reference`` (a slave's), each value of the same type."""
    if not isinstance(state, dict):
        raise fmu_state.StateError("the state is not a table of attributes")
    if set(state) != set(reference):
        raise fmu_state.StateError(
            f"the state's attributes are not this slave's (missing "
            f"{sorted(set(reference) - set(state))}, unknown "
            f"{sorted(set(state) - set(reference))})")
    for name, value in state.items():
        fmu_state.check_like(value, reference[name], name)


def restore_state(slave, state, log_error: Callable[[Any, str], None], call: str) -> None:
    """Every attribute of ``state`` at once, each checked against the slave's own (the
    same names, each value of the same type); nothing changes if one is refused (an error
    logged, naming ``call``)."""
    if isinstance(state, _Refused):
        log_error(slave, f"{call} refused: {state.reason}")
        return
    try:
        _check_attributes(state, _state_of(slave))
    except fmu_state.StateError as exc:
        log_error(slave, f"{call} refused: {exc}")
        return
    # A copy again: the host may set one state any number of times.
    for name, value in copy.deepcopy(state).items():
        setattr(slave, name, value)


def state_to_bytes(cls, state) -> bytes:
    # Data only (paramspec.fmu_state): a state travels as a file and must never run code.
    if isinstance(state, _Refused):  # never handed to the host (the shim frees it): empty
        return fmu_state.encode(cls.__name__, {})
    return fmu_state.encode(cls.__name__, state)


def state_from_bytes(cls, data: bytes):
    # Never raises (pythonfmu would make that fatal): a refusal is set as an error.
    try:
        return fmu_state.decode(cls.__name__, data)
    except fmu_state.StateError as exc:
        return _Refused(str(exc))


#: The instance name of the slaves made to know a class's attributes (never claimed).
REFERENCE = "rovfmu-state-reference"
_REFERENCES: dict[type, dict[str, Any]] = {}


def _reference_state(cls) -> dict[str, Any]:
    """The state of a fresh ``cls`` slave (made once): the attributes and types a state
    of that class must have."""
    if cls not in _REFERENCES:
        _REFERENCES[cls] = _state_of(cls(instance_name=REFERENCE, resources="", visible=False))
    return _REFERENCES[cls]


def check_state(cls, data: bytes) -> str | None:
    """Why the serialized state ``data`` cannot be read into a ``cls`` slave, or None:
    the shim asks before handing the bytes on."""
    state = state_from_bytes(cls, data)
    if isinstance(state, _Refused):
        return state.reason
    try:
        _check_attributes(state, _reference_state(cls))
    except fmu_state.StateError as exc:
        return str(exc)
    return None


def check_step(step_size: float, T_delta: float) -> int | str:
    """Number of internal periods in a communication step, or an error message.

    The step must be a whole multiple of ``T_delta`` within 1e-9 relative. A vanishing
    step (``|H| <= 1e-9 T_delta``, e.g. the rounding left at the end of a master's summed
    clock, 1e-13 s in OMSimulator) is zero periods: a no-op.
    """
    if math.isfinite(step_size) and abs(step_size) <= 1e-9 * T_delta:
        return 0
    if not (math.isfinite(step_size) and step_size > 0.0):
        return f"communication step size {step_size!r} s is invalid: valid is (0, inf)"
    n = round(step_size / T_delta)
    if n < 1 or abs(n * T_delta - step_size) > 1e-9 * step_size:
        return (
            f"communication step size {step_size!r} s is not a whole multiple of "
            f"T_delta = {T_delta!r} s (within 1e-9 relative)"
        )
    return n


def running_python() -> str:
    """Which Python runs the FMU, and how to give it another: for a missing package."""
    return (f"The FMU runs on Python {sys.version.split()[0]} at {sys.base_prefix}: install "
            "the package for it, or run the FMU on a Python that has it (in a host that is "
            "not Python, name its executable in the environment variable ROV_FMU_PYTHON)")


def step_periods(slave, current_time: float, step_size: float, values: tuple[float, ...],
                 describe: Callable[[tuple[float, ...]], str], call: str,
                 init_call: str) -> int | str:
    """How many periods T_delta of its law a regulator slave runs in a step of
    ``step_size`` (s) from ``current_time`` (s) with the inputs ``values``, or why it
    refuses the step (naming ``call``, the FMI function, and ``init_call``, the one that
    ends initialization). The slave has ``_failed``, ``_initialized``, ``_step`` (the
    last step size and its periods, so that a step size is checked once) and ``_law``."""
    if slave._failed is not None:
        return f"{call} refused: {slave._failed}"
    if not slave._initialized:
        return f"{call} called before {init_call}"
    if step_size != slave._step[0]:
        slave._step = (step_size, check_step(step_size, slave._law.params.T_delta))
    n = slave._step[1]
    if isinstance(n, str):
        return n
    if not all(map(math.isfinite, values)):
        return f"non-finite input at t = {current_time!r} s: {describe(values)}"
    return n


def params_from(slave, params_cls: type) -> Any:
    """Build and validate a ``params_cls`` from the slave's parameter attributes.

    Raises :class:`paramspec.ParameterError` for the first invalid value.
    """
    params = params_cls(**{name: (bool(getattr(slave, name)) if spec.boolean
                                  else getattr(slave, name))
                           for name, (spec, _) in specs(params_cls).items()})
    params.validate()
    return params
