"""Criteria (13) and (14) for choosing the law's gains k and h.

With ``alpha_2 = (d y''/d u)^-1`` over the operating domain (paper section 4.3)::

    k_min = c^2 max|alpha_2| / T_r^2          (13), left side:  T_r / T_u >= c
    k_max = min|alpha_2| / (n^2 T_delta^2)    (13), right side: T_u / T_delta >= n
    h     = 2 zeta sqrt(k / min|alpha_2|)     (14)

Plain Python: no FMI, no numpy.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, replace

from paramspec import ParameterError, RovError

__all__ = [
    "DEFAULT_U_GRID",
    "DEFAULT_V_GRID",
    "InfeasibleTuningError",
    "TuningResult",
    "alpha2_range_from_map",
    "tune",
    "tune_from_map",
]


def _grid(lo: float, hi: float, n: int) -> list[float]:
    return [lo + (hi - lo) * i / (n - 1) for i in range(n)]


#: Control signals sampled by default: u in [-1, -0.1] U [0.1, 1] (paper section 4.6.2).
DEFAULT_U_GRID: tuple[float, ...] = tuple(_grid(-1.0, -0.1, 46) + _grid(0.1, 1.0, 46))
#: Speeds sampled by default: y' in [-1, 1] m/s.
DEFAULT_V_GRID: tuple[float, ...] = tuple(_grid(-1.0, 1.0, 41))


class InfeasibleTuningError(RovError, ValueError):
    """Criterion (13) has no solution, or the rule of signs (3) cannot be met."""


@dataclass(frozen=True)
class TuningResult:
    """Outcome of criteria (13), (14) and every input used.

    Attributes
    ----------
    alpha2_min, alpha2_max : float
        min and max of |alpha_2| over the domain (s^2/m).
    T_r : float
        Reference-model time constant (s).
    c, n : float
        Ratios T_r/T_u >= c and T_u/T_delta >= n (1).
    T_delta : float
        Control period (s).
    zeta : float
        Damping of the control-function contour (1).
    k_min, k_max : float
        Bounds of criterion (13) (1/m).
    k : float
        Chosen gain (1/m).
    h : float
        Gain from criterion (14) for the chosen k (1/s).
    sigma : float
        Rule of signs, sign(d y''/d u) (1).
    T_u_max, T_u_min : float
        Time constants of the control-function contour at the chosen k,
        sqrt(max|alpha_2|/k) and sqrt(min|alpha_2|/k) (s).
    excluded : float
        Share of a sampled domain left out of the alpha_2 range (1; 0 for a given range):
        with :func:`tune_from_map`'s ``where``, e.g. where the propeller is overrun.
    """

    alpha2_min: float
    alpha2_max: float
    T_r: float
    c: float
    n: float
    T_delta: float
    zeta: float
    k_min: float
    k_max: float
    k: float
    h: float
    sigma: float
    T_u_max: float
    T_u_min: float
    excluded: float = 0.0

    def as_dict(self) -> dict[str, float]:
        """Plain dict, for JSON."""
        return asdict(self)


def _positive(name: str, value: float) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ParameterError(name, value, "(0, inf)")
    return float(value)


def _quotient(a: float, b: float) -> float:
    """``a / b``, infinite when ``b`` underflowed to zero (inputs far apart in magnitude)."""
    return a / b if b != 0.0 else math.inf


def _round_up(x: float, digits: int = 3) -> float:
    """Smallest number of ``digits`` significant figures not below ``x``."""
    if x <= 0:
        return x
    scale = 10.0 ** (math.floor(math.log10(x)) - digits + 1)
    r = math.ceil(x / scale - 1e-9) * scale
    return float(f"{r:.{digits}g}")


def tune(
    alpha2: tuple[float, float],
    *,
    T_r: float = 2.0,
    c: float = 10.0,
    n: float = 10.0,
    T_delta: float = 0.001,
    zeta: float = 1.0,
    k: float | None = None,
) -> TuningResult:
    """Apply criteria (13) and (14) to a range of alpha_2.

    Parameters
    ----------
    alpha2 : (float, float)
        Two values bounding alpha_2 over the domain (s^2/m); both of one sign.
    T_r : float
        Reference-model time constant (s).
    c, n : float
        Required ratios T_r/T_u and T_u/T_delta (1), both > 1.
    T_delta : float
        Control period (s).
    zeta : float
        Damping of the control-function contour, >= 1 for an aperiodic contour.
    k : float, optional
        Gain to use (1/m). Default: k_min rounded up to three significant figures
        (the paper's choice, 24.76 -> 24.8).

    Raises
    ------
    InfeasibleTuningError
        If k_min > k_max, if the chosen k lies outside [k_min, k_max], or if alpha_2
        changes sign (the rule of signs (3) needs one sign over the domain).
    ValueError
        If an input is not a positive finite number.
    """
    a_lo, a_hi = (float(a) for a in alpha2)
    if not (math.isfinite(a_lo) and math.isfinite(a_hi)) or a_lo == 0.0 or a_hi == 0.0:
        raise ParameterError("alpha2", alpha2, "two finite non-zero values", "s^2/m")
    if (a_lo > 0) != (a_hi > 0):
        raise InfeasibleTuningError(
            f"alpha2 changes sign over the domain ({a_lo:g} .. {a_hi:g} s^2/m): the rule of "
            "signs (3) needs d y''/d u of one sign; shrink the domain or change the actuator"
        )
    sigma = 1.0 if a_lo > 0 else -1.0
    amin, amax = sorted((abs(a_lo), abs(a_hi)))
    T_r = _positive("T_r", T_r)
    c = _positive("c", c)
    n = _positive("n", n)
    T_delta = _positive("T_delta", T_delta)
    zeta = _positive("zeta", zeta)

    k_min = _quotient(c * c * amax, T_r * T_r)
    k_max = _quotient(amin, n * n * T_delta * T_delta)
    for name, value in (("k_min", k_min), ("k_max", k_max)):
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(name, value, "(0, inf): change T_r, c, n or T_delta by fewer "
                                 "orders of magnitude", "1/m", kind="criterion (13) bound")
    if k_min > k_max:
        # What would restore k_min <= k_max, one input at a time.
        dt_fix = math.sqrt(amin / (n * n * k_min))
        tr_fix = c * n * T_delta * math.sqrt(amax / amin)
        raise InfeasibleTuningError(
            f"criterion (13) has no solution: k_min = c^2 max|alpha2|/T_r^2 = {k_min:.4g} 1/m "
            f"exceeds k_max = min|alpha2|/(n^2 T_delta^2) = {k_max:.4g} 1/m; to fix, use "
            f"T_delta <= {dt_fix:.4g} s, or T_r >= {tr_fix:.4g} s, or smaller c or n "
            f"(c*n <= {T_r / T_delta * math.sqrt(amin / amax):.4g})"
        )
    if k is None:
        k = min(_round_up(k_min), k_max)
    k = _positive("k", k)
    if not (k_min * (1 - 1e-12) <= k <= k_max * (1 + 1e-12)):
        raise InfeasibleTuningError(
            f"k = {k:g} 1/m violates criterion (13): valid is [{k_min:.4g}, {k_max:.4g}] 1/m"
        )
    h = 2.0 * zeta * math.sqrt(k / amin)
    return TuningResult(
        alpha2_min=amin, alpha2_max=amax, T_r=T_r, c=c, n=n, T_delta=T_delta, zeta=zeta,
        k_min=k_min, k_max=k_max, k=k, h=h, sigma=sigma,
        T_u_max=math.sqrt(amax / k), T_u_min=math.sqrt(amin / k),
    )


def alpha2_range_from_map(
    dydu: Callable[[float, float], float],
    u_grid: Iterable[float] = DEFAULT_U_GRID,
    v_grid: Iterable[float] = DEFAULT_V_GRID,
    where: Callable[[float, float], bool] | None = None,
) -> tuple[float, float]:
    """Signed extremes of alpha_2 = 1 / (d y''/d u) over a grid.

    Parameters
    ----------
    dydu : callable
        ``dydu(u, v)`` returns d y''/d u (m/s^2 per unit of u) at control ``u`` (1)
        and speed ``v`` (m/s).
    u_grid, v_grid : iterable of float
        Sample points; defaults are the paper's domain.
    where : callable, optional
        ``where(u, v)``: whether a point belongs to the domain (default: all do).

    Returns
    -------
    (float, float)
        alpha_2 values of smallest and largest magnitude (s^2/m), signs kept.

    Raises
    ------
    InfeasibleTuningError
        If d y''/d u is zero, non-finite, or changes sign somewhere on the grid.
    """
    vs = list(v_grid)
    smallest = largest = None
    sign = 0.0
    for u in u_grid:
        for v in vs:
            if where is not None and not where(u, v):
                continue
            g = float(dydu(u, v))
            if not math.isfinite(g) or g == 0.0:
                raise InfeasibleTuningError(
                    f"d y''/d u = {g!r} at u = {u:g}, v = {v:g} m/s: alpha_2 is unbounded there"
                )
            s = math.copysign(1.0, g)
            if sign == 0.0:
                sign = s
            elif s != sign:
                raise InfeasibleTuningError(
                    f"d y''/d u changes sign (at u = {u:g}, v = {v:g} m/s it is {g:.4g}): "
                    "the rule of signs (3) cannot hold over this domain"
                )
            a = 1.0 / g
            if smallest is None or abs(a) < abs(smallest):
                smallest = a
            if largest is None or abs(a) > abs(largest):
                largest = a
    if smallest is None or largest is None:
        raise ParameterError("sampling grid", "empty", "at least one (u, v) point", kind="tuning")
    return smallest, largest


def tune_from_map(
    dydu: Callable[[float, float], float],
    *,
    u_grid: Iterable[float] = DEFAULT_U_GRID,
    v_grid: Iterable[float] = DEFAULT_V_GRID,
    where: Callable[[float, float], bool] | None = None,
    **criteria: float,
) -> TuningResult:
    """Criteria (13), (14) from a plant's sampled map d y''/d u (u, v).

    ``where(u, v)`` restricts the domain (see :func:`alpha2_range_from_map`); the share
    it leaves out is the result's ``excluded``. Other keyword arguments are those of
    :func:`tune`.
    """
    us, vs = list(u_grid), list(v_grid)
    result = tune(alpha2_range_from_map(dydu, us, vs, where), **criteria)
    if where is None:
        return result
    out = sum(not where(u, v) for u in us for v in vs)
    return replace(result, excluded=out / (len(us) * len(vs)))
