"""Declared parameters: SI unit, description and valid range on a dataclass field.

The regulator and the plant describe their parameters once, here-style, and both the
plain models and the FMU adapters read the same declarations: the FMU's variable
descriptions and units, and the error messages of bad values, come from one place.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, Field, dataclass, field, fields
from typing import Any

__all__ = ["ParameterError", "Spec", "check_limits", "param", "spec_of", "specs", "validate"]


class ParameterError(ValueError):
    """A parameter value outside its valid range.

    Attributes
    ----------
    name : str
        Parameter name.
    value : float
        The rejected value.
    valid : str
        The valid range, as text (e.g. ``"(0, inf)"``).
    """

    def __init__(self, name: str, value: Any, valid: str, unit: str = "") -> None:
        self.name, self.value, self.valid, self.unit = name, value, valid, unit
        unit_text = f" {unit}" if unit and unit != "1" else ""
        super().__init__(f"parameter {name} = {value!r}{unit_text} is invalid: valid is {valid}")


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
        if not math.isfinite(value):
            return False
        if self.choices is not None:
            return value in self.choices
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            return False
        return not (self.hi is not None and (value >= self.hi if self.hi_open else value > self.hi))


def param(
    default: float | bool,
    unit: str,
    description: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: tuple[float, ...] | None = None,
) -> Any:
    """A dataclass field that carries its :class:`Spec`; a bool default makes a switch."""
    spec = Spec(
        unit=unit,
        description=description,
        lo=gt if gt is not None else ge,
        hi=lt if lt is not None else le,
        lo_open=gt is not None,
        hi_open=lt is not None,
        choices=choices,
        boolean=isinstance(default, bool),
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
