"""Helpers shared by the pythonfmu adapters (imported only inside the FMUs' slaves).

pythonfmu's generic ``get_real``/``set_real`` look every variable up and type-check it
on each call; the adapters instead keep one table per type from value reference to
getter or setter, built once, so a call costs a dict lookup and a function call.
"""

from __future__ import annotations

import abc
import math
import operator
import struct
import sys
import threading
import weakref
from array import array
from typing import Any

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Boolean

from paramspec import ParameterError, RovError, Signal, SlaveSpec, fmu_state, specs
from paramspec.slave_common import (
    REFERENCE,
    check_state,
    check_step,
    params_from,
    restore_state,
    running_python,
    state_from_bytes,
    state_to_bytes,
    step_periods,
    take_state,
)

__all__ = ["AccessTables", "check_step", "register_parameters", "register_signals"]


def register_parameters(slave: Fmi2Slave, params_cls: type) -> list[str]:
    """Register every :func:`paramspec.param` field of ``params_cls`` as a fixed parameter.

    The slave gets one attribute per parameter holding its default; the variable's
    description carries the unit and the valid range.
    """
    names = []
    for name, (spec, default) in specs(params_cls).items():
        kind = Boolean if spec.boolean else Integer if spec.integer else Real
        setattr(slave, name, bool(default) if spec.boolean
                else int(default) if spec.integer else float(default))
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
            vars(slave).setdefault("_input_bounds", {})[s.name] = (
                -math.inf if s.lo is None else s.lo, math.inf if s.hi is None else s.hi)
            var = kind(s.name, causality=Fmi2Causality.input, description=s.description)
        else:
            var = kind(s.name, causality=Fmi2Causality.parameter,
                       variability=Fmi2Variability.fixed, description=s.description)
        slave.register_variable(var)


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
            values = [table[vr]() for vr in vrs]
        except KeyError:
            _refuse(self, vrs, kind, table)
            return [zero] * len(vrs)
        if kind == "Real" and not all(map(math.isfinite, values)):
            bad = ", ".join(f"{self.vars[vr].name} = {x!r}" for vr, x in zip(vrs, values,
                                                                             strict=True)
                            if not math.isfinite(x))
            log_error(self, f"values that are not finite ({bad}): the inputs are beyond what "
                            "the model represents")
        return values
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


# The shim's fast path (cosim/fmi/shim/fmu_shim.c, "fast path"). pythonfmu's binary builds
# and parses Python lists for every get and set and looks the method up by name: 3-15 us a
# call, most of a step. The shim instead serves get/set of outputs and inputs from one
# buffer of doubles this object shares with it, and calls the methods below through
# the C API: the Python side runs only where a model must (a step, outputs after new inputs).

#: One record per value reference the shim serves: (vr, kind, slot, is_input, lo, hi);
#: kind 0 Real, 1 Integer, 2 Boolean; an input outside [lo, hi] (or not finite) takes the
#: slow path, whose setter reports it.
_LAYOUT = struct.Struct("<iiiidd")
_KIND_CODE = {"Real": 0, "Integer": 1, "Boolean": 2}
_FROM_DOUBLE = {"Real": float, "Integer": int, "Boolean": bool}


def _assigner(names: tuple[str, ...]):
    """``f(obj, values)`` setting the attributes ``names`` of ``obj`` to ``values``: one
    tuple assignment, generated, because setattr in a loop costs about 0.5 us an input on
    this project's machine and pull runs every step."""
    if not names:
        return lambda obj, values: None
    if not all(n.isidentifier() for n in names):
        raise ValueError(f"input names {names} are not all identifiers")
    scope: dict[str, Any] = {}
    exec(f"def assign(obj, values):\n    {', '.join('obj.' + n for n in names)}, = values\n",
         scope)
    return scope["assign"]


class FastPath:
    """The value buffer of one slave: its outputs, then its inputs, as doubles.

    ``buffer[:n_out]`` holds the outputs as of the last :meth:`push`; the shim writes new
    input values into their slots and the slave reads them in :meth:`pull`. A Boolean is
    0.0 or 1.0, an Integer its exact value.

    Two optional class attributes of the slave make these quicker (they run every step):
    ``_fast_outputs(slave)``, every output's value in registration order (what the getters
    give), and ``_fast_inputs_changed(slave, values)``, what ``_inputs_changed`` does with
    input values the shim has checked (finite, within their declared bounds).
    """

    def __init__(self, slave: Fmi2Slave) -> None:
        outs, ins = [], []
        for vr, var in slave.vars.items():
            kind = type(var).__name__
            if kind in _KIND_CODE and var.causality == Fmi2Causality.output:
                outs.append((vr, kind, var))
            elif kind in _KIND_CODE and var.causality == Fmi2Causality.input:
                ins.append((vr, kind, var))
        bounds = getattr(slave, "_input_bounds", {})
        ins = [(vr, kind, var.name, *bounds.get(var.name, (-math.inf, math.inf)))
               for vr, kind, var in ins]
        records = [_LAYOUT.pack(vr, _KIND_CODE[kind], slot, 0, -math.inf, math.inf)
                   for slot, (vr, kind, _) in enumerate(outs)]
        records += [_LAYOUT.pack(vr, _KIND_CODE[kind], slot, 1, lo, hi)
                    for slot, (vr, kind, _, lo, hi) in enumerate(ins, start=len(outs))]
        self.layout = b"".join(records)
        self.buffer = array("d", [0.0] * max(1, len(outs) + len(ins)))
        self._pack = struct.Struct(f"{len(outs)}d").pack_into
        inputs = struct.Struct(f"{len(ins)}d")
        self._unpack, self._pack_inputs = inputs.unpack_from, inputs.pack_into
        self._offset = 8 * len(outs)
        self._read = tuple((name, lo, hi) for _, _, name, lo, hi in ins)  # for refresh
        self._convert = tuple(_FROM_DOUBLE[kind] for _, kind, *_ in ins)
        self._all_real = all(kind == "Real" for _, kind, *_ in ins)
        self._assign = _assigner(tuple(name for _, _, name, _, _ in ins))
        getters = tuple(var.getter for _, _, var in outs)
        cls = type(slave)
        self._outputs = getattr(cls, "_fast_outputs", None) or (
            lambda _: tuple(get() for get in getters))
        self._changed = getattr(cls, "_fast_inputs_changed", None) or (
            lambda slave, _: slave._inputs_changed())

    def pull(self, slave: Fmi2Slave) -> None:
        """Give the slave the input values the shim wrote (as a set_real would)."""
        values = self._unpack(self.buffer, self._offset)
        if not self._all_real:
            values = tuple(f(v) for f, v in zip(self._convert, values, strict=True))
        self._assign(slave, values)
        self._changed(slave, values)

    def push(self, slave: Fmi2Slave) -> None:
        """Write the slave's outputs into the buffer."""
        self._pack(self.buffer, 0, *self._outputs(slave))

    def outputs(self) -> memoryview:
        """The outputs in the buffer, as of the last :meth:`push`."""
        return memoryview(self.buffer)[: self._offset // 8]

    @staticmethod
    def values_of(slave: Fmi2Slave) -> tuple[float, ...]:
        """The slave's outputs now, in the buffer's order (for a slave with no fast path)."""
        return tuple(float(v.getter()) for v in slave.vars.values()
                     if v.causality == Fmi2Causality.output and type(v).__name__ in _KIND_CODE)

    def refresh(self, slave: Fmi2Slave) -> bool:
        """Write the slave's input values into the buffer (after a call through pythonfmu,
        which may have set them); True if every one is finite and within its bounds."""
        values = [float(getattr(slave, name)) for name, _, _ in self._read]
        self._pack_inputs(self.buffer, self._offset, *values)
        return all(math.isfinite(v) and lo <= v <= hi
                   for v, (_, lo, hi) in zip(values, self._read, strict=True))


# The methods the shim calls.

def _fast_publish(self, dirty: int) -> None:
    fast = self._fast
    if dirty:
        fast.pull(self)
    fast.push(self)
    if not all(map(math.isfinite, fast.outputs())):  # a get that would hand them over
        _refuse_outputs(self, None, fast.outputs())


def _fast_step(self, current_time: float, step_size: float, dirty: int) -> bool:
    fast = self._fast
    if dirty:
        fast.pull(self)
    step = type(self).do_step  # the outputs' check below replaces fast_access's own
    try:
        ok = getattr(step, "unchecked", step)(self, current_time, step_size)
    finally:
        fast.push(self)  # also after a failed step: its outputs say why (tether_overload)
    if ok and not all(map(math.isfinite, fast.outputs())):
        return _refuse_outputs(self, current_time, fast.outputs())
    return ok


def _refuse_outputs(self, current_time: float | None, values) -> bool:
    """Log the outputs a step left non-finite (inputs finite but beyond what the model
    represents, such as 1e308 m): the step fails instead of answering fmi2OK."""
    names = [v.name for v in self.vars.values() if v.causality == Fmi2Causality.output
             and type(v).__name__ in _KIND_CODE]
    bad = ", ".join(f"{n} = {x!r}" for n, x in zip(names, values, strict=True)
                    if not math.isfinite(x))
    when = "the inputs set" if current_time is None else f"doStep at t = {current_time!r} s"
    log_error(self, f"{when} left outputs that are not finite ({bad}): the inputs are beyond "
                    "what the model represents")
    return False


def _fast_pull(self) -> None:
    self._fast.pull(self)


def _fast_refresh(self) -> bool:
    return self._fast.refresh(self)


def _fast_messages(self) -> tuple:
    """The queued log messages as (status, category, text), the queue emptied."""
    queue = self.log_queue
    out = tuple((int(m.status), m.category, str(m.msg)) for m in queue)
    queue.clear()
    return out


#: Thread -> the slave last created on it; pythonfmu's binary creates a slave on the
#: thread that calls fmi2Instantiate (or fmi2Reset), and the shim claims it right after.
_CREATED: dict[int, weakref.ref] = {}


def _claim() -> tuple | None:
    """The shim's handle on the slave just created on this thread: (slave, buffer address,
    slots, layout), or None."""
    ref = _CREATED.pop(threading.get_ident(), None)
    slave = ref() if ref is not None else None
    if slave is None:
        return None
    fast = slave._fast = FastPath(slave)
    address, n = fast.buffer.buffer_info()
    return slave, address, n, fast.layout


_ACCESSORS = {
    "get_real": get_real, "get_integer": get_integer, "get_boolean": get_boolean,
    "get_string": get_string, "set_real": set_real, "set_integer": set_integer,
    "set_boolean": set_boolean, "set_string": set_string,
    "_get_fmu_state": lambda self: take_state(self, log_error, "fmi2GetFMUstate"),
    "_set_fmu_state": lambda self, state: restore_state(self, state, log_error,
                                                        "fmi2SetFMUstate"),
    "_fmu_state_to_bytes": classmethod(state_to_bytes),
    "_fmu_state_from_bytes": classmethod(state_from_bytes),
    "_fast_publish": _fast_publish, "_fast_step": _fast_step, "_fast_pull": _fast_pull,
    "_fast_refresh": _fast_refresh, "_fast_messages": _fast_messages,
}


def fast_access(cls: type) -> type:
    """Class decorator: give a slave the get/set entry points and the FMU state above.

    A decorator rather than a base class: the slaves stay direct ``Fmi2Slave``
    subclasses, which is what pythonfmu's builder and binary look for.
    """
    for name, fn in _ACCESSORS.items():
        setattr(cls, name, fn)
    init = cls.__init__

    def registered_init(self, **kwargs):
        init(self, **kwargs)
        if kwargs.get("instance_name") != REFERENCE:  # a reference is never claimed
            _CREATED[threading.get_ident()] = weakref.ref(self)

    cls.__init__ = registered_init
    step = cls.do_step

    def checked_step(self, current_time, step_size):  # pythonfmu's path; the fast one checks
        ok = step(self, current_time, step_size)    # its buffer instead (_fast_step)
        if not ok:
            return ok
        values = FastPath.values_of(self)
        return ok if all(map(math.isfinite, values)) else _refuse_outputs(
            self, current_time, values)

    checked_step.unchecked = step
    cls.do_step = checked_step
    module = sys.modules[cls.__module__]
    module._rovfmu_claim = _claim  # what the shim looks for
    module._rovfmu_check_state = lambda data: check_state(cls, data)
    return cls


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
    # The outputs' getters read the law's attributes: one attrgetter gives them all.
    outputs = tuple(s.name for s in spec.signals if s.causality == "output")
    if len(outputs) < 2:
        raise ValueError("a regulator has u and at least one more output")
    read_outputs = operator.attrgetter(*outputs)  # a tuple: several names

    def fast_outputs(self):
        return read_outputs(self._law)

    def setup(self) -> None:
        register_parameters(self, params_cls)
        self._law = law_cls(params_cls())
        register_signals(self, spec.signals, lambda n: (lambda: getattr(self._law, n)))
        self._tables = AccessTables(self)
        self._initialized = False
        self._failed = None  # message of the error that stops this instance
        self._step = (None, 0)  # (step size, its periods or the error), for do_step
        self._law.evaluate(*read_inputs(self))

    def describe(values) -> str:
        return ", ".join(f"{n} = {v!r}" for n, v in zip(names, values, strict=True))

    def exit_initialization_mode(self):
        try:
            self._law = law_cls(params_from(self, params_cls))
        except RovError as exc:  # a bad parameter, or a model that cannot be built
            self._failed = str(exc)
            log_error(self, self._failed)
            return
        self._initialized = True
        self._step = (None, 0)  # (step size, its periods or the error), for do_step
        self._law.evaluate(*read_inputs(self))

    def do_step(self, current_time, step_size):
        values = read_inputs(self)
        n = step_periods(self, current_time, step_size, values, describe, "doStep",
                         "fmi2ExitInitializationMode")
        if isinstance(n, str):
            log_error(self, n)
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
        outputs = FastPath.values_of(self)
        if not all(map(math.isfinite, outputs)):
            _refuse_outputs(self, None, outputs)

    def fast_inputs_changed(self, values):
        self._law.evaluate(*values)  # finite: the shim checked them

    methods = {"_setup_regulator": setup, "exit_initialization_mode": exit_initialization_mode,
               "do_step": do_step, "_inputs_changed": _inputs_changed,
               "_fast_inputs_changed": fast_inputs_changed, "_fast_outputs": fast_outputs}

    fmu_state.allow(law_cls, params_cls)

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
