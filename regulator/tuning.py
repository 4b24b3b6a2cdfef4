"""Criteria (13) and (14) for choosing the law's gains k and h.

With ``alpha_2 = (d y''/d u)^-1`` over the operating domain (paper section 4.3)::

    k_min = c^2 max|alpha_2| / T_r^2          (13), left side:  T_r / T_u >= c
    k_max = min|alpha_2| / (n^2 T_delta^2)    (13), right side: T_u / T_delta >= n
    h     = 2 zeta sqrt(k / min|alpha_2|)     (14)

The extremes of alpha_2 over a domain of ``(u, v)`` are found on the continuum
(:func:`alpha2_over`): a grid first, then an optimiser from the grid's best points and
along the domain's edges, because an extremum of a smooth map found by sampling alone
is only a bound (the map's extremes often sit on an edge, or where the domain ends
inside it: where the thrust stops following the command).

Plain Python (scipy's optimisers for the continuum, imported there): no FMI.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, replace
from decimal import ROUND_CEILING, Decimal

from paramspec import ParameterError, RovError

__all__ = [
    "DEFAULT_U_GRID",
    "DEFAULT_V_GRID",
    "Alpha2Range",
    "Domain",
    "InfeasibleTuningError",
    "PreciseGains",
    "TuningResult",
    "alpha2_over",
    "alpha2_range_from_map",
    "noise_activity",
    "precise_gains",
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
    alpha2_min_at, alpha2_max_at : (float, float) or None
        ``(u, v)`` (1, m/s) where the domain's smallest and largest |alpha_2| are (None
        for a given range).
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
    alpha2_min_at: tuple[float, float] | None = None
    alpha2_max_at: tuple[float, float] | None = None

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
    """Smallest number of ``digits`` significant figures not below ``x`` (less 1e-9 of
    the last figure: rounding errors do not push it up a figure). In decimal: a power
    of ten as a float underflows for a subnormal ``x``."""
    if not (x > 0 and math.isfinite(x)):
        return x
    d = Decimal(x)
    figures = d.scaleb(digits - 1 - d.adjusted())  # digits figures before the point
    up = (figures - Decimal("1e-9")).to_integral_value(rounding=ROUND_CEILING)
    return float(up.scaleb(d.adjusted() - digits + 1))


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


@dataclass(frozen=True)
class Domain:
    """The operating domain alpha_2 is taken over: boxes of ``u`` (1) times ``v`` (m/s).

    The default is the paper's (section 4.6.2): u in [-1, -0.1] U [0.1, 1] (the dead zone
    left out), v in [-1, 1] m/s.
    """

    u_ranges: tuple[tuple[float, float], ...] = ((-1.0, -0.1), (0.1, 1.0))
    v_range: tuple[float, float] = (-1.0, 1.0)

    def validate(self) -> None:
        """Raise :class:`paramspec.ParameterError` for a range that is not ``min < max``."""
        for name, (lo, hi), unit in ((f"u range {i + 1}", r, "1") for i, r in
                                     enumerate(self.u_ranges)):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ParameterError(name, (lo, hi), "min < max, both finite", unit,
                                     kind="domain")
        lo, hi = self.v_range
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ParameterError("v range", (lo, hi), "min < max, both finite", "m/s",
                                 kind="domain")
        if not self.u_ranges:
            raise ParameterError("u ranges", "none", "at least one", kind="domain")

    def grid(self, n_u: int, n_v: int) -> tuple[list[float], list[float]]:
        """``n_u`` points across each u range and ``n_v`` across the v range, ends included."""
        us = [u for lo, hi in self.u_ranges for u in _grid(lo, hi, n_u)]
        return us, _grid(*self.v_range, n_v)


@dataclass(frozen=True)
class Alpha2Range:
    """The extremes of alpha_2 over a domain, and where they are.

    Attributes
    ----------
    smallest, largest : float
        alpha_2 of the smallest and the largest magnitude (s^2/m), signs kept.
    at_smallest, at_largest : (float, float)
        ``(u, v)`` (1, m/s) where each is.
    grid_smallest, grid_largest : float
        The same from the grid alone (s^2/m): what sampling would have said.
    excluded : float
        Share of the grid left out by ``where`` (1).
    evaluations : int
        Evaluations of the map, grid and optimiser together.
    """

    smallest: float
    largest: float
    at_smallest: tuple[float, float]
    at_largest: tuple[float, float]
    grid_smallest: float
    grid_largest: float
    excluded: float
    evaluations: int


class _Map:
    """``|d y''/d u|`` on the domain, counted, checked for one sign, ``None`` outside."""

    def __init__(self, dydu, where) -> None:
        self.dydu, self.where = dydu, where
        self.sign = 0.0
        self.calls = 0

    def __call__(self, u: float, v: float) -> float | None:
        if self.where is not None and not self.where(u, v):
            return None
        self.calls += 1
        g = float(self.dydu(u, v))
        if not math.isfinite(g) or g == 0.0:
            raise InfeasibleTuningError(
                f"d y''/d u = {g!r} at u = {u:g}, v = {v:g} m/s: alpha_2 is unbounded there")
        s = math.copysign(1.0, g)
        if self.sign == 0.0:
            self.sign = s
        elif s != self.sign:
            raise InfeasibleTuningError(
                f"d y''/d u changes sign (at u = {u:g}, v = {v:g} m/s it is {g:.4g}): "
                "the rule of signs (3) cannot hold over this domain")
        return abs(g)


def _edge_extremes(f: _Map, point, lo: float, hi: float, n: int, best: dict) -> None:
    """Both extremes of ``|g|`` along one edge ``t -> point(t)``, t in [lo, hi]: on each
    stretch where the domain holds (its ends found by bisection to 1e-12), the stretch's
    ends and a bounded Brent search each way."""
    from scipy.optimize import minimize_scalar

    ts = _grid(lo, hi, n)
    inside = [f(*point(t)) is not None for t in ts]

    def boundary(a: float, b: float) -> float:  # a inside, b outside
        for _ in range(60):
            m = 0.5 * (a + b)
            if f(*point(m)) is not None:
                a = m
            else:
                b = m
            if abs(b - a) <= 1e-12 * max(1.0, abs(a)):
                break
        return a

    i = 0
    while i < n:
        if not inside[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and inside[j + 1]:
            j += 1
        a = boundary(ts[i], ts[i - 1]) if i > 0 else ts[i]
        b = boundary(ts[j], ts[j + 1]) if j + 1 < n else ts[j]
        for t in (a, b):
            _offer(best, f, *point(t))
        if b > a:
            for sign in (1.0, -1.0):
                def obj(t, sign=sign):
                    g = f(*point(t))
                    return math.inf if g is None else sign * g
                res = minimize_scalar(obj, bounds=(a, b), method="bounded",
                                      options={"xatol": 1e-12 * max(1.0, abs(b - a))})
                _offer(best, f, *point(float(res.x)))
        i = j + 1


def _offer(best: dict, f: _Map, u: float, v: float) -> None:
    g = f(u, v)
    if g is None:
        return
    if best.get("max") is None or g > best["max"][0]:
        best["max"] = (g, (u, v))
    if best.get("min") is None or g < best["min"][0]:
        best["min"] = (g, (u, v))


def _box_objective(f: _Map, sign: float, box):
    """``sign |g|`` inside the box and the domain, ``inf`` outside (for Nelder-Mead)."""
    (u_lo, u_hi), (v_lo, v_hi) = box

    def obj(x) -> float:
        u, v = float(x[0]), float(x[1])
        if not (u_lo <= u <= u_hi and v_lo <= v <= v_hi):
            return math.inf
        g = f(u, v)
        return math.inf if g is None else sign * g
    return obj


def alpha2_over(
    dydu: Callable[[float, float], float],
    domain: Domain | None = None,
    where: Callable[[float, float], bool] | None = None,
    n_u: int = 46,
    n_v: int = 41,
    starts: int = 4,
) -> Alpha2Range:
    """The extremes of alpha_2 = 1 / (d y''/d u) over ``domain``, on the continuum.

    A grid of ``n_u`` by ``n_v`` points per box first; then each extreme is sought from
    the ``starts`` best grid points of its kind (Nelder-Mead within the box) and along
    every edge of every box (bounded Brent searches on the stretches where the domain
    holds, and those stretches' ends, found by bisection: an extreme on the boundary
    where ``where`` stops holding is found there). The grid's own extremes are kept in
    the result beside them.

    Parameters
    ----------
    dydu : callable
        ``dydu(u, v)``: d y''/d u (m/s^2 per unit of u) at control ``u`` (1) and speed
        ``v`` (m/s).
    domain : Domain, optional
        Default: the paper's.
    where : callable, optional
        ``where(u, v)``: whether a point belongs to the domain (default: all do).
    n_u, n_v : int
        Grid points per u range and across the v range (at least 3 each).
    starts : int
        Optimiser starts per extreme and box.

    Returns
    -------
    Alpha2Range

    Raises
    ------
    InfeasibleTuningError
        If d y''/d u is zero, non-finite, or changes sign anywhere looked at.
    paramspec.ParameterError
        For a domain that is not one, or no point of it where ``where`` holds.
    """
    from scipy.optimize import minimize

    domain = domain if domain is not None else Domain()
    domain.validate()
    n_u, n_v = max(int(n_u), 3), max(int(n_v), 3)
    f = _Map(dydu, where)
    (v_lo, v_hi) = domain.v_range
    vs = _grid(v_lo, v_hi, n_v)
    best: dict = {}
    grid_g: list[float] = []
    total = out = 0
    for u_lo, u_hi in domain.u_ranges:
        cells = []
        for u in _grid(u_lo, u_hi, n_u):
            for v in vs:
                total += 1
                g = f(u, v)
                if g is None:
                    out += 1
                else:
                    cells.append((g, (u, v)))
                    _offer(best, f, u, v)
        if not cells:
            continue
        grid_g += [g for g, _ in cells]
        cells.sort()
        box = [(u_lo, u_hi), (v_lo, v_hi)]
        for sign, picks in ((1.0, cells[:starts]), (-1.0, cells[-starts:])):
            for _, (u0, v0) in picks:
                x0 = (min(max(u0, u_lo), u_hi), min(max(v0, v_lo), v_hi))
                res = minimize(_box_objective(f, sign, box), x0, method="Nelder-Mead",
                               bounds=box,
                               options={"xatol": 1e-10, "fatol": 1e-13, "maxiter": 2000})
                _offer(best, f, float(res.x[0]), float(res.x[1]))
        for point, lo, hi, n in (
                (lambda t, u=u_lo: (u, t), v_lo, v_hi, n_v),
                (lambda t, u=u_hi: (u, t), v_lo, v_hi, n_v),
                (lambda t: (t, v_lo), u_lo, u_hi, n_u),
                (lambda t: (t, v_hi), u_lo, u_hi, n_u)):
            _edge_extremes(f, point, lo, hi, n, best)
    if not grid_g:
        raise ParameterError("domain", "empty", "at least one (u, v) point where the map "
                             "applies", kind="tuning")
    sign = f.sign
    g_max, at_small = best["max"]
    g_min, at_large = best["min"]
    grid_max, grid_min = max(grid_g), min(grid_g)
    return Alpha2Range(smallest=sign / g_max, largest=sign / g_min, at_smallest=at_small,
                       at_largest=at_large, grid_smallest=sign / grid_max,
                       grid_largest=sign / grid_min, excluded=out / total,
                       evaluations=f.calls)


def tune_from_map(
    dydu: Callable[[float, float], float],
    *,
    u_grid: Iterable[float] | None = None,
    v_grid: Iterable[float] | None = None,
    where: Callable[[float, float], bool] | None = None,
    domain: Domain | None = None,
    **criteria: float,
) -> TuningResult:
    """Criteria (13), (14) from a plant's map d y''/d u (u, v).

    By default alpha_2's extremes are taken on the continuum of ``domain`` (the paper's
    unless given; :func:`alpha2_over`), and the result says where they lie; with
    ``u_grid`` and ``v_grid`` on those points only (:func:`alpha2_range_from_map`).
    ``where(u, v)`` restricts the domain; the share of the grid it leaves out is the
    result's ``excluded``. Other keyword arguments are those of :func:`tune`.
    """
    if u_grid is None and v_grid is None:
        found = alpha2_over(dydu, domain, where)
        result = tune((found.smallest, found.largest), **criteria)
        return replace(result, excluded=found.excluded, alpha2_min_at=found.at_smallest,
                       alpha2_max_at=found.at_largest)
    us = list(u_grid if u_grid is not None else DEFAULT_U_GRID)
    vs = list(v_grid if v_grid is not None else DEFAULT_V_GRID)
    result = tune(alpha2_range_from_map(dydu, us, vs, where), **criteria)
    if where is None:
        return result
    out = sum(not where(u, v) for u in us for v in vs)
    return replace(result, excluded=out / (len(us) * len(vs)))


def noise_activity(k: float, noise_std: float, T_delta: float, u_mean: float = 0.0,
                   u_min: float = -1.0, u_max: float = 1.0) -> float:
    """Total variation per second (1/s) that white measurement noise of ``noise_std`` (m)
    gives the LFM law's output at gain ``k`` (1/m) and period ``T_delta`` (s).

    Above the law's own dynamics the output is ``clip(u_mean + k n)`` with ``n`` the noise:
    ``u = sigma k (e + (2/T_r) e_i) + chi_i`` takes the measurement's jump whole, the
    integrators being orders slower. For independent samples the mean absolute step of
    a clipped normal ``Y`` is ``2 int F(y) (1 - F(y)) dy`` over the limits (``F`` its
    distribution function), ``2 s / sqrt(pi)`` with no clipping (``s = k noise_std``):
    the activity is that over ``T_delta``. An upper bound over a run, whose saturated
    transients the noise does not move (measured: 0.5-0.7 of it; docs/precision.md).
    """
    s = abs(k) * noise_std
    if s == 0.0:
        return 0.0
    # Simpson's rule where F (1 - F) is not negligible (within 10 s of the mean: below
    # 1e-23 beyond) and inside the limits.
    lo, hi = max(u_min, u_mean - 10.0 * s), min(u_max, u_mean + 10.0 * s)
    if hi <= lo:
        return 0.0
    n = 400
    width = (hi - lo) / n
    total = 0.0
    for i in range(n + 1):
        F = 0.5 * (1.0 + math.erf((lo + i * width - u_mean) / (s * math.sqrt(2.0))))
        total += (1 if i in (0, n) else 4 if i % 2 else 2) * F * (1.0 - F)
    return 2.0 * total * width / 3.0 / T_delta


@dataclass(frozen=True)
class PreciseGains:
    """The gain rule's choice (:func:`precise_gains`) and why.

    Attributes
    ----------
    k, h : float
        The gains to use (1/m, 1/s).
    criterion : TuningResult
        Criteria (13), (14) for the same alpha_2 range: the range ``k`` lies in.
    noise_std : float
        Standard deviation of the measurement noise assumed (m).
    activity_budget : float
        The total variation of u per second allowed (1/s).
    activity : float
        What the noise makes of u at ``k`` (1/s, :func:`noise_activity`: an upper bound).
    limited_by : {"k_max", "activity budget", "budget not met"}
        What stopped k: criterion (13)'s upper end, the budget, or nothing inside the
        criterion meets the budget (then ``k = k_min``, the least activity it allows).
    lag_scale : float
        The structural lag's factor ``T_r^2 h / k`` (s): the harmonic error is about it
        times ``|u'|``; it falls as ``1 / sqrt(k)``.
    """

    k: float
    h: float
    criterion: TuningResult
    noise_std: float
    activity_budget: float
    activity: float
    limited_by: str
    lag_scale: float

    @property
    def budget_met(self) -> bool:
        """Whether the noise activity fits the budget."""
        return self.activity <= self.activity_budget * (1 + 1e-9)

    def as_dict(self) -> dict:
        """Plain dict, for JSON."""
        out = asdict(self)
        out["budget_met"] = self.budget_met
        return out


def precise_gains(alpha2: tuple[float, float], noise_std: float, activity: float, *,
                  u_mean: float = 0.0, **criteria: float) -> PreciseGains:
    """The most precise gains inside criterion (13) whose noise activity fits a budget.

    The law's tracking error falls as ``1 / sqrt(k)`` (the structural lag ``T_r^2 h u' /
    k`` with ``h`` from (14)), and the noise it passes to u grows with ``k``
    (:func:`noise_activity`): so the rule takes the largest ``k`` in [k_min, k_max] whose
    noise activity is at most ``activity``, and ``h`` from (14). With no noise that is
    k_max. When even k_min exceeds the budget, no gains inside the criterion meet it: the
    noise then clips u into a dither whose activity hardly depends on k (684 to 747 1/s
    from k_min to k_max at 2 cm on our plant, measured in docs/precision.md), while the
    tracking still improves with k (66 to 13 mm RMS there): the rule returns k_max and
    says so (``limited_by = "budget not met"``); meeting such a budget takes a filtered
    measurement, outside this law, which stays the paper's.

    Parameters
    ----------
    alpha2 : (float, float)
        alpha_2's extremes over the domain (s^2/m).
    noise_std : float
        Standard deviation of white noise on the measured y (m), >= 0.
    activity : float
        Total variation of u per second allowed (1/s), > 0.
    u_mean : float
        The control the vehicle hovers on (1): where the noise's excursions are clipped.
    criteria
        ``T_r``, ``c``, ``n``, ``T_delta``, ``zeta`` as :func:`tune` takes them.

    Raises
    ------
    paramspec.ParameterError
        For a noise < 0 or not finite, or an activity <= 0 or not finite.
    InfeasibleTuningError
        If criterion (13) has no solution.
    """
    if not (isinstance(noise_std, int | float) and math.isfinite(noise_std) and noise_std >= 0):
        raise ParameterError("noise_std", noise_std, "[0, inf) (finite)", "m")
    if not (isinstance(activity, int | float) and math.isfinite(activity) and activity > 0):
        raise ParameterError("activity", activity, "(0, inf) (finite)", "1/s")
    base = tune(alpha2, **criteria)
    T_delta = base.T_delta

    def act(k: float) -> float:
        return noise_activity(k, noise_std, T_delta, u_mean)

    if act(base.k_max) <= activity:
        k, why = base.k_max, "k_max"
    elif act(base.k_min) > activity:
        k, why = base.k_max, "budget not met"
    else:  # the largest k in [k_min, k_max] within the budget: act grows with k
        lo, hi = base.k_min, base.k_max
        for _ in range(100):
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if act(mid) <= activity else (lo, mid)
            if hi / lo - 1.0 < 1e-9:
                break
        k, why = lo, "activity budget"
    chosen = tune(alpha2, **(criteria | {"k": k}))
    return PreciseGains(k=chosen.k, h=chosen.h, criterion=base, noise_std=float(noise_std),
                        activity_budget=float(activity), activity=act(chosen.k),
                        limited_by=why, lag_scale=chosen.T_r ** 2 * chosen.h / chosen.k)
