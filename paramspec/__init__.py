"""Declared parameters: SI unit, description and valid range on a dataclass field.

The regulator and the plant describe their parameters once, here-style, and both the
plain models and the FMU adapters read the same declarations: the FMU's variable
descriptions and units, and the error messages of bad values, come from one place.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, Field, dataclass, field, fields
from typing import Any

__all__ = [
    "ParameterError", "RovError", "Spec", "check_limits", "param", "spec_of", "specs", "validate",
]


class RovError(Exception):
    """Base of every error this project raises on purpose: bad input, an FMU that cannot
    be used, a build or a solver that fails. Anything else escaping is a bug.

    It lives here, in the one package every other one (and every FMU) includes, so that
    the plant's and the regulator's errors belong to the same family as the master's.
    """


class ParameterError(RovError, ValueError):
    """A parameter value outside its valid range.

    The message reads ``"{kind} {name} = {value} {unit} is invalid: valid is {valid}"``.

    Attributes
    ----------
    name : str
        Parameter name.
    value : float
        The rejected value.
    valid : str
        The valid range, as text (e.g. ``"(0, inf)"``).
    """

    def __init__(self, name: str, value: Any, valid: str, unit: str = "", *,
                 kind: str = "parameter") -> None:
        self.name, self.value, self.valid, self.unit = name, value, valid, unit
        unit_text = f" {unit}" if unit and unit != "1" else ""
        super().__init__(f"{kind} {name} = {value!r}{unit_text} is invalid: valid is {valid}")


@dataclass(frozen=True)
class Spec:
    """Unit, description and bounds of one parameter.

    Bounds are ``None`` when open; ``lo_open``/``hi_open`` make them strict.
    ``choices`` restricts the value to a finite set (e.g. ``sigma`` in {-1, +1}).
    """

    unit: str
    description: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[float, ...] | None = None
    boolean: bool = False
    integer: bool = False

    def valid_text(self) -> str:
        """The valid range, in interval notation."""
        if self.boolean:
            return "true or false"
        if self.choices is not None:
            return "one of {" + ", ".join(f"{c:g}" for c in self.choices) + "}"
        left = "(" if self.lo is None or self.lo_open else "["
        right = ")" if self.hi is None or self.hi_open else "]"
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f"{left}{lo}, {hi}{right} (finite)"

    def accepts(self, value: float) -> bool:
        """Whether ``value`` is finite and inside the range (or a bool, for a switch)."""
        if self.boolean:
            return isinstance(value, bool)
        if not isinstance(value, int | float) or isinstance(value, bool):
            return False
        if self.integer and not isinstance(value, int):
            return False
        if not math.isfinite(value):
            return False
        if self.choices is not None:
            return value in self.choices
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            return False
        return not (self.hi is not None and (value >= self.hi if self.hi_open else value > self.hi))


def param(
    default: float | int | bool,
    unit: str,
    description: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: tuple[float, ...] | None = None,
) -> Any:
    """A dataclass field that carries its :class:`Spec`; a bool default makes a switch, an
    int default an Integer (an FMU's Integer parameter, no unit)."""
    spec = Spec(
        unit=unit,
        description=description,
        lo=gt if gt is not None else ge,
        hi=lt if lt is not None else le,
        lo_open=gt is not None,
        hi_open=lt is not None,
        choices=choices,
        boolean=isinstance(default, bool),
        integer=isinstance(default, int) and not isinstance(default, bool),
    )
    return field(default=default, metadata={"spec": spec})


def spec_of(f: Field) -> Spec:
    """The :class:`Spec` of a field declared with :func:`param`."""
    return f.metadata["spec"]


def specs(obj_or_cls: Any) -> dict[str, tuple[Spec, float]]:
    """Name -> (spec, default) of every declared parameter, in declaration order."""
    out = {}
    for f in fields(obj_or_cls):
        if "spec" in f.metadata:
            default = f.default if f.default is not MISSING else None
            out[f.name] = (spec_of(f), default)
    return out


def validate(obj: Any) -> None:
    """Raise :class:`ParameterError` for the first parameter outside its range."""
    for f in fields(obj):
        if "spec" not in f.metadata:
            continue
        value = getattr(obj, f.name)
        s = spec_of(f)
        if not s.accepts(value):
            raise ParameterError(f.name, value, s.valid_text(), s.unit)


def check_limits(obj: Any, lo: str = "u_min", hi: str = "u_max") -> None:
    """Raise :class:`ParameterError` on ``lo`` unless ``obj.lo < obj.hi`` (control limits)."""
    a, b = getattr(obj, lo), getattr(obj, hi)
    if not a < b:
        raise ParameterError(lo, a, f"(-inf, {hi} = {b:g})")


CAUSALITIES = ("input", "output", "parameter")
TYPES = ("Real", "Integer", "Boolean")


@dataclass(frozen=True)
class Signal:
    """One FMU variable declared once: read by the slave adapter, the build (units and
    bounds in the model description), the master (its ports) and the result columns.

    Attributes
    ----------
    name : str
        Variable name.
    unit : str
        SI unit of a Real (FMI 2.0 unit name, e.g. ``"m/s2"``); ``""`` for other types.
    description : str
        The model description's text.
    causality : {"input", "output", "parameter"}
        FMI causality. Parameters declared here are the hand-written ones (an Integer
        switch); dataclass parameters are declared with :func:`param`.
    type : {"Real", "Integer", "Boolean"}
        FMI type.
    lo, hi : float, optional
        Declared ``min``/``max`` (closed bounds).
    """

    name: str
    unit: str
    description: str
    causality: str
    type: str = "Real"
    lo: float | None = None
    hi: float | None = None

    def __post_init__(self) -> None:
        if self.causality not in CAUSALITIES or self.type not in TYPES:
            raise ValueError(f"signal {self.name!r}: causality {self.causality!r} / type "
                             f"{self.type!r} not in {CAUSALITIES} / {TYPES}")
        if (self.type == "Real") != bool(self.unit):
            raise ValueError(f"signal {self.name!r}: a Real needs a unit, other types none")


@dataclass(frozen=True)
class SlaveSpec:
    """Everything an FMU declares: its dataclass parameters and its other variables.

    Attributes
    ----------
    parameters : type or None
        Dataclass whose :func:`param` fields are the FMU's tunable parameters.
    signals : tuple of Signal
        The other variables, in registration order (after the parameters).
    feedthrough : dict of str to tuple of str
        Output name -> the inputs it depends on directly: setting one of them changes
        the output before the next ``doStep`` (the model description's
        ``dependencies``). An output not listed depends on no input: it changes only
        in ``doStep``.
    requires : dict of str to str
        Package -> when the FMU needs it ("" = always), for packages beyond the standard
        library (the build refuses a slave that imports an undeclared one).
    """

    parameters: type | None
    signals: tuple[Signal, ...]
    feedthrough: dict[str, tuple[str, ...]] = field(default_factory=dict)
    requires: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        outputs = {s.name for s in self.signals if s.causality == "output"}
        inputs = {s.name for s in self.signals if s.causality == "input"}
        for out, deps in self.feedthrough.items():
            if out not in outputs or not set(deps) <= inputs:
                raise ValueError(f"feedthrough {out!r} <- {deps!r}: outputs are {sorted(outputs)}, "
                                 f"inputs {sorted(inputs)}")

    def dependencies(self, output: str) -> tuple[str, ...]:
        """The inputs ``output`` depends on directly, in declaration order."""
        deps = self.feedthrough.get(output, ())
        return tuple(s.name for s in self.signals if s.name in deps)

    def signal(self, name: str) -> Signal:
        """The declared signal ``name`` (KeyError if none)."""
        for s in self.signals:
            if s.name == name:
                return s
        raise KeyError(name)

    def units(self) -> dict[str, str]:
        """Name -> unit of every Real variable, parameters included."""
        out = {s.name: s.unit for s in self.signals if s.type == "Real"}
        if self.parameters is not None:
            out |= {n: spec.unit for n, (spec, _) in specs(self.parameters).items()
                    if not (spec.boolean or spec.integer)}
        return out

    def ranges(self) -> dict[str, tuple[float | None, float | None]]:
        """Name -> declared (min, max) of every bounded variable; open bounds are left out
        (FMI's min/max are closed), a finite set of choices gives its extremes."""
        out = {s.name: (s.lo, s.hi) for s in self.signals if s.lo is not None or s.hi is not None}
        if self.parameters is not None:
            for name, (spec, _) in specs(self.parameters).items():
                lo = None if spec.lo_open else spec.lo
                hi = None if spec.hi_open else spec.hi
                if spec.choices is not None:
                    lo, hi = min(spec.choices), max(spec.choices)
                if lo is not None or hi is not None:
                    out[name] = (lo, hi)
        return out


__all__ += ["CAUSALITIES", "TYPES", "Signal", "SlaveSpec"]
