"""The pythonfmu3 (FMI 3.0) shell of a discrete regulator (imported only inside its FMU).

The same law, variables, units, parameter checks and FMU-state format as the FMI 2.0
adapters of :mod:`paramspec.slave_support`, in FMI 3.0's types: Float64 for Real, Int32
for Integer, Boolean, and the independent variable ``time``. pythonfmu3's binary makes
any exception of the slave fmi3Fatal (and the instance unusable), so every refusal is
logged as an error and the call returns normally: the FMU's shim
(``cosim/fmi/shim/fmu_shim3.c``) answers fmi3Error for it.
"""

from __future__ import annotations

import abc
import math
import operator
import sys
from typing import Any

from pythonfmu3 import Boolean, Float64, Fmi3Causality, Fmi3Status, Fmi3Variability, Int32

from paramspec import RovError, SlaveSpec, fmu_state, specs
from paramspec.slave_common import (
    check_state,
    params_from,
    restore_state,
    state_from_bytes,
    state_to_bytes,
    step_periods,
    take_state,
)

__all__ = ["log_error", "regulator_adapter3"]

#: FMI 2.0's type names (paramspec.Signal.type) -> FMI 3.0's variable classes.
_KINDS = {"Real": Float64, "Integer": Int32, "Boolean": Boolean}
_ZERO = {Float64: 0.0, Int32: 0, Boolean: False}


def log_error(slave, message: str) -> None:
    """Queue ``message`` at fmi3Error level in the FMU log."""
    slave.log(message, Fmi3Status.error)


def _register_parameters(slave, params_cls: type) -> None:
    """Every :func:`paramspec.param` field of ``params_cls`` as a fixed parameter with
    its unit and default; the description carries the valid range."""
    for name, (spec, default) in specs(params_cls).items():
        kind = Boolean if spec.boolean else Int32 if spec.integer else Float64
        setattr(slave, name, bool(default) if spec.boolean
                else int(default) if spec.integer else float(default))
        extra = {"unit": spec.unit} if kind is Float64 else {}
        slave.register_variable(kind(name, causality=Fmi3Causality.parameter,
                                     variability=Fmi3Variability.fixed,
                                     description=f"{spec.description}, valid "
                                                 f"{spec.valid_text()}", **extra))


def _register_signals(slave, spec: SlaveSpec) -> None:
    """The declared signals, in order: inputs (an attribute holding 0), outputs (read
    from the law object), with their units; Boolean outputs are discrete."""
    for s in spec.signals:
        kind = _KINDS[s.type]
        extra = {"unit": s.unit} if kind is Float64 else {}
        if s.causality == "output":
            if kind is not Float64:
                extra["variability"] = Fmi3Variability.discrete
            var = kind(s.name, causality=Fmi3Causality.output, description=s.description,
                       getter=(lambda n=s.name: getattr(slave._law, n)), **extra)
        elif s.causality == "input":
            setattr(slave, s.name, _ZERO[kind])
            var = kind(s.name, causality=Fmi3Causality.input, description=s.description,
                       **extra)
        else:  # a fixed signal: none of the regulator's so far
            raise ValueError(f"{s.name}: the FMI 3.0 shell takes inputs and outputs only, "
                             f"not a {s.causality}")
        slave.register_variable(var)


def _getter(kind: type):
    def get(self, vrs):
        variables = self.vars
        bad = [vr for vr in vrs if not isinstance(variables.get(vr), kind)]
        if bad:
            log_error(self, f"value reference(s) {bad} are not {kind.__name__} variables of "
                            f"{type(self).__name__}")
            return [_ZERO[kind]] * len(vrs)
        return [variables[vr].getter() for vr in vrs]
    get.__name__ = f"get_{kind.__name__.lower()}"
    return get


def _setter(kind: type):
    def set_(self, vrs, values):
        variables = self.vars
        for vr, value in zip(vrs, values, strict=False):
            var = variables.get(vr)
            if not isinstance(var, kind) or var.causality not in (Fmi3Causality.input,
                                                                  Fmi3Causality.parameter):
                log_error(self, f"value reference {vr} is not a settable {kind.__name__} "
                                f"variable of {type(self).__name__}")
            elif self._initialized and var.causality == Fmi3Causality.parameter:
                log_error(self, f"parameter {var.name} is fixed: it cannot be set after "
                                "initialization")
            else:
                setattr(self, var.name, value)
        self._inputs_changed()
    set_.__name__ = f"set_{kind.__name__.lower()}"
    return set_


def _refused_type(kind: str, zero: Any):
    """get_/set_ of a type the regulator has no variable of: an error, the type's zeros."""
    def refuse(self, vrs, values=None):
        log_error(self, f"value reference(s) {list(vrs)} are not {kind} variables of "
                        f"{type(self).__name__}: it has none")
        return None if values is not None else [zero] * len(vrs)
    return refuse


def regulator_adapter3(law_cls: type, spec: SlaveSpec):
    """Class decorator: make a pythonfmu3 slave the FMI 3.0 shell of a discrete regulator.

    What :func:`paramspec.slave_support.regulator_adapter` gives an FMI 2.0 slave: the
    law ``law_cls(params)`` with ``evaluate(*inputs)`` and ``advance()`` of one period
    ``T_delta``; outputs valid after initialization and before the first step
    (recomputed when an input is set); a step of ``n T_delta`` running ``n`` periods with
    the inputs held; errors with a log message for bad parameters, non-finite inputs and
    outputs, unknown value references and misuse; FMU states as data.
    """
    params_cls = spec.parameters
    names = tuple(s.name for s in spec.signals if s.causality == "input")
    read_inputs = operator.attrgetter(*names)
    outputs = tuple(s.name for s in spec.signals if s.causality == "output")

    def setup(self) -> None:
        # pythonfmu3's __init__ sets these to None over the class's own.
        self.author, self.description = type(self).author, type(self).description
        self.time = 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous, unit="s",
                                       description="simulation time"))
        _register_parameters(self, params_cls)
        self._law = law_cls(params_cls())
        _register_signals(self, spec)
        self._initialized = False
        self._failed = None  # message of the error that stops this instance
        self._step = (None, 0)  # (step size, its periods or the error), for do_step
        self._law.evaluate(*read_inputs(self))

    def describe(values) -> str:
        return ", ".join(f"{n} = {v!r}" for n, v in zip(names, values, strict=True))

    def outputs_finite(self, when: str) -> bool:
        values = [getattr(self._law, n) for n in outputs]
        bad = [f"{n} = {v!r}" for n, v in zip(outputs, values, strict=True)
               if isinstance(v, float) and not math.isfinite(v)]
        if bad:
            log_error(self, f"{when} left outputs that are not finite ({', '.join(bad)}): the "
                            "inputs are beyond what the model represents")
        return not bad

    def exit_initialization_mode(self):
        try:
            self._law = law_cls(params_from(self, params_cls))
        except RovError as exc:  # a bad parameter, or a law that cannot be built
            self._failed = str(exc)
            log_error(self, self._failed)
            return
        self._initialized = True
        self._step = (None, 0)
        self._law.evaluate(*read_inputs(self))

    def do_step(self, current_time, step_size):
        values = read_inputs(self)
        n = step_periods(self, current_time, step_size, values, describe, "fmi3DoStep",
                         "fmi3ExitInitializationMode")
        if isinstance(n, str):
            log_error(self, n)
            return False
        law = self._law
        for _ in range(n):
            law.advance()
            law.evaluate(*values)
        self.time = current_time + step_size
        return outputs_finite(self, f"the step at t = {current_time!r} s")

    def inputs_changed(self):
        values = read_inputs(self)
        if not all(map(math.isfinite, values)):
            log_error(self, f"non-finite input: {describe(values)}")
            return
        self._law.evaluate(*values)
        outputs_finite(self, "setting the inputs")

    methods: dict[str, Any] = {
        "_setup_regulator": setup, "exit_initialization_mode": exit_initialization_mode,
        "do_step": do_step, "_inputs_changed": inputs_changed,
        "get_float64": _getter(Float64), "get_int32": _getter(Int32),
        "get_boolean": _getter(Boolean), "set_float64": _setter(Float64),
        "set_int32": _setter(Int32), "set_boolean": _setter(Boolean),
        **{f"{op}_{kind.lower()}": _refused_type(kind, zero) for op in ("get", "set")
           for kind, zero in (("Int64", 0), ("UInt64", 0), ("String", ""))},
        "_get_fmu_state": lambda self: take_state(self, log_error, "fmi3GetFMUState"),
        "_set_fmu_state": lambda self, state: restore_state(self, state, log_error,
                                                            "fmi3SetFMUState"),
        "_fmu_state_to_bytes": classmethod(state_to_bytes),
        "_fmu_state_from_bytes": classmethod(state_from_bytes),
    }
    fmu_state.allow(law_cls, params_cls)

    def decorate(cls: type) -> type:
        for name, fn in methods.items():
            setattr(cls, name, fn)
        cls.description = (f"{cls.description}. Each fmi3DoStep must be a whole multiple of "
                           "the parameter T_delta (within 1e-9 relative; a step of at most "
                           "1e-9 T_delta does nothing)")
        abc.update_abstractmethods(cls)
        # What the shim asks before it hands a serialized state on (pythonfmu3's builder
        # runs the script without registering its module: nothing to ask then).
        module = sys.modules.get(cls.__module__)
        if module is not None:
            module._rovfmu_check_state = lambda data: check_state(cls, data)
        return cls
    return decorate
