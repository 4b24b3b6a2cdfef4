"""Helpers shared by the pythonfmu adapters (imported only inside the FMUs' slaves).

pythonfmu's generic ``get_real``/``set_real`` look every variable up and type-check it
on each call; the adapters instead keep one table per type from value reference to
getter or setter, built once, so a call costs a dict lookup and a function call.
"""

from __future__ import annotations

import abc
import copy
import json
import math
import operator
import os
import pickle
import sys
from pathlib import Path
from typing import Any

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Boolean

from paramspec import ParameterError, Signal, SlaveSpec, specs

__all__ = ["AccessTables", "check_step", "register_parameters", "register_signals"]


def _add_build_site_packages() -> None:
    """Append the build interpreter's site-packages to ``sys.path`` when it is the one
    running this FMU (a C host that loaded its libpython, or the build venv itself).

    Another interpreter (Debian's python3, another version) keeps its own packages: the
    build's compiled ones would not load in it. Appended last, these folders never shadow
    what a Python host already provides.
    """
    # The folder the top-level package sits in: the FMU's resources/ (in an FMU this
    # module is <bundle>.paramspec.slave_support).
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


def register_parameters(slave: Fmi2Slave, params_cls: type) -> list[str]:
    """Register every :func:`paramspec.param` field of ``params_cls`` as a fixed parameter.

    The slave gets one attribute per parameter holding its default; the variable's
    description carries the unit and the valid range.
    """
    names = []
    for name, (spec, default) in specs(params_cls).items():
        kind = Boolean if spec.boolean else Real
        setattr(slave, name, bool(default) if spec.boolean else float(default))
        slave.register_variable(
            kind(
                name,
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                description=f"{spec.description}, valid {spec.valid_text()}",
            )
        )
        names.append(name)
    return names


_KINDS = {"Real": Real, "Integer": Integer, "Boolean": Boolean}


def register_signals(slave: Fmi2Slave, signals: tuple[Signal, ...], getter) -> None:
    """Register each declared signal, in order, as the slave's variable.

    Inputs get an attribute holding 0 (pythonfmu's setter writes it); outputs read
    ``getter(name)()``; parameters (fixed) read the attribute the slave has already set
    to its default. Boolean and Integer outputs are discrete.
    """
    for s in signals:
        kind = _KINDS[s.type]
        if s.causality == "output":
            extra = {} if s.type == "Real" else {"variability": Fmi2Variability.discrete}
            var = kind(s.name, causality=Fmi2Causality.output, description=s.description,
                       getter=getter(s.name), **extra)
        elif s.causality == "input":
            setattr(slave, s.name, {"Real": 0.0, "Integer": 0, "Boolean": False}[s.type])
            var = kind(s.name, causality=Fmi2Causality.input, description=s.description)
        else:
            var = kind(s.name, causality=Fmi2Causality.parameter,
                       variability=Fmi2Variability.fixed, description=s.description)
        slave.register_variable(var)


def params_from(slave: Fmi2Slave, params_cls: type) -> Any:
    """Build and validate a ``params_cls`` from the slave's parameter attributes.

    Raises :class:`paramspec.ParameterError` for the first invalid value.
    """
    params = params_cls(**{name: (bool(getattr(slave, name)) if spec.boolean
                                  else getattr(slave, name))
                           for name, (spec, _) in specs(params_cls).items()})
    params.validate()
    return params


class AccessTables:
    """Value reference -> getter/setter, per FMI type, for fast get/set paths.

    ``get[kind]`` and ``set[kind]`` map value references of type ``kind`` ("Real",
    "Integer", "Boolean") to callables; ``fixed`` holds the parameters that may not be
    set after initialization.
    """

    def __init__(self, slave: Fmi2Slave) -> None:
        self.get: dict[str, dict[int, Any]] = {"Real": {}, "Integer": {}, "Boolean": {}}
        self.set: dict[str, dict[int, Any]] = {"Real": {}, "Integer": {}, "Boolean": {}}
        self.fixed: set[int] = set()
        for vr, var in slave.vars.items():
            kind = type(var).__name__
            if kind not in self.get:
                continue
            self.get[kind][vr] = var.getter
            if var.setter is not None and var.causality in (
                Fmi2Causality.input, Fmi2Causality.parameter
            ):
                self.set[kind][vr] = var.setter
                if var.variability == Fmi2Variability.fixed:
                    self.fixed.add(vr)


def _refuse(slave: Fmi2Slave, vrs, kind: str, table: dict) -> None:
    bad = [vr for vr in vrs if vr not in table]
    log_error(slave, f"value reference(s) {bad} are not {kind} variables of {type(slave).__name__}"
                     " that can be accessed this way")


# The FMI get/set entry points, shared by the adapters (assigned in their class bodies).
# Each slave provides ``_tables`` (AccessTables), ``_initialized`` and ``_inputs_changed()``.
# Unknown or mistyped value references log an error (the shim turns that into
# fmi2Error) instead of raising, which pythonfmu would report as fmi2Fatal and which
# would destroy the instance.

def _getter(kind: str, zero: Any):
    def get(self, vrs):
        table = self._tables.get[kind]
        try:
            return [table[vr]() for vr in vrs]
        except KeyError:
            _refuse(self, vrs, kind, table)
            return [zero] * len(vrs)
    get.__name__ = f"get_{kind.lower()}"
    return get


def _setter(kind: str):
    def set_(self, vrs, values):
        tables = self._tables
        table = tables.set[kind]
        for vr, value in zip(vrs, values, strict=False):
            setter = table.get(vr)
            if setter is None:
                _refuse(self, [vr], f"settable {kind}", table)
            elif self._initialized and vr in tables.fixed:
                log_error(self, f"parameter {self.vars[vr].name} is fixed: it cannot be set after "
                                "initialization")
            else:
                setter(value)
        self._inputs_changed()
    set_.__name__ = f"set_{kind.lower()}"
    return set_


get_real = _getter("Real", 0.0)
get_integer = _getter("Integer", 0)
get_boolean = _getter("Boolean", False)
set_real = _setter("Real")
set_integer = _setter("Integer")
set_boolean = _setter("Boolean")


def get_string(self, vrs):
    _refuse(self, vrs, "String", {})
    return [""] * len(vrs)


def set_string(self, vrs, values):
    _refuse(self, vrs, "String", {})


#: A slave's attributes that are FMI machinery, not state: pythonfmu's registry of
#: variables (getters that close over the slave), its log and identity, our access tables.
_NOT_STATE = frozenset({"vars", "log_queue", "_tables", "instance_name", "resources",
                        "visible", "guid", "author", "license", "version", "copyright",
                        "modelName", "description", "default_experiment"})


def _get_fmu_state(self) -> dict[str, Any]:
    """A deep copy of everything else: the model or law object with all its internal
    state, the inputs, the parameters, the flags (initialized, failed)."""
    return copy.deepcopy({k: v for k, v in vars(self).items() if k not in _NOT_STATE})


def _set_fmu_state(self, state: dict[str, Any]) -> None:
    # A copy again: the host may set one state any number of times.
    for name, value in copy.deepcopy(state).items():
        setattr(self, name, value)


def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
    return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)


def _fmu_state_from_bytes(data: bytes) -> dict[str, Any]:
    # Bytes this FMU serialized for the host (FMI trusts the host with its own states).
    return pickle.loads(data)


_ACCESSORS = {
    "get_real": get_real, "get_integer": get_integer, "get_boolean": get_boolean,
    "get_string": get_string, "set_real": set_real, "set_integer": set_integer,
    "set_boolean": set_boolean, "set_string": set_string,
    "_get_fmu_state": _get_fmu_state, "_set_fmu_state": _set_fmu_state,
    "_fmu_state_to_bytes": staticmethod(_fmu_state_to_bytes),
    "_fmu_state_from_bytes": staticmethod(_fmu_state_from_bytes),
}


def fast_access(cls: type) -> type:
    """Class decorator: give a slave the get/set entry points and the FMU state above.

    A decorator rather than a base class, because pythonfmu's binary finds the slave
    class by the literal pattern ``class Name(Fmi2Slave):``.
    """
    for name, fn in _ACCESSORS.items():
        setattr(cls, name, fn)
    return cls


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


def log_error(slave: Fmi2Slave, message: str) -> None:
    """Queue ``message`` at fmi2Error level in the FMU log."""
    slave.log(message, Fmi2Status.error)


__all__ += ["ParameterError", "fast_access", "log_error", "params_from", "running_python"]


def regulator_adapter(law_cls: type, spec: SlaveSpec):
    """Class decorator: make a slave the FMI shell of a discrete regulator.

    The regulator object (``law_cls(params)``) provides ``evaluate(*inputs)``, an
    ``advance()`` of one period ``T_delta`` and attributes named like the outputs. The
    slave gets: the parameters of ``spec.parameters``; the variables ``spec.signals`` (Real
    inputs, in the order ``evaluate`` takes them, and outputs); outputs valid after
    initialization and before the first step (recomputed when an input is set); a
    ``doStep`` of ``n T_delta`` that runs ``n`` periods with the inputs held; and FMI
    errors with a log message for bad parameters, non-finite inputs and misuse.
    """
    params_cls = spec.parameters
    names = tuple(s.name for s in spec.signals if s.causality == "input")
    read_inputs = operator.attrgetter(*names)  # a tuple, built in C: set_real is hot

    def setup(self) -> None:
        register_parameters(self, params_cls)
        self._law = law_cls(params_cls())
        register_signals(self, spec.signals, lambda n: (lambda: getattr(self._law, n)))
        self._tables = AccessTables(self)
        self._initialized = False
        self._failed = None  # message of the error that stops this instance
        self._law.evaluate(*read_inputs(self))

    def describe(values) -> str:
        return ", ".join(f"{n} = {v!r}" for n, v in zip(names, values, strict=True))

    def exit_initialization_mode(self):
        try:
            self._law = law_cls(params_from(self, params_cls))
        except ParameterError as exc:
            self._failed = str(exc)
            log_error(self, self._failed)
            return
        self._initialized = True
        self._law.evaluate(*read_inputs(self))

    def do_step(self, current_time, step_size):
        if self._failed is not None:
            log_error(self, f"doStep refused: {self._failed}")
            return False
        if not self._initialized:
            log_error(self, "doStep called before fmi2ExitInitializationMode")
            return False
        n = check_step(step_size, self._law.params.T_delta)
        if isinstance(n, str):
            log_error(self, n)
            return False
        values = read_inputs(self)
        if not all(map(math.isfinite, values)):
            log_error(self, f"non-finite input at t = {current_time!r} s: {describe(values)}")
            return False
        law = self._law
        for _ in range(n):
            law.advance()
            law.evaluate(*values)
        return True

    def _inputs_changed(self):
        values = read_inputs(self)
        if not all(map(math.isfinite, values)):
            log_error(self, f"non-finite input: {describe(values)}")
            return
        self._law.evaluate(*values)

    methods = {"_setup_regulator": setup, "exit_initialization_mode": exit_initialization_mode,
               "do_step": do_step, "_inputs_changed": _inputs_changed}

    def decorate(cls: type) -> type:
        for name, fn in methods.items():
            setattr(cls, name, fn)
        # The one constraint canHandleVariableCommunicationStepSize does not express.
        cls.description = (f"{cls.description}. Each doStep must be a whole multiple of the "
                           "parameter T_delta (within 1e-9 relative; a step of at most "
                           "1e-9 T_delta does nothing)")
        abc.update_abstractmethods(cls)  # do_step was abstract when the class was made
        return fast_access(cls)
    return decorate


__all__ += ["regulator_adapter"]
