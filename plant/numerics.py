"""Two small numerical tools in pure Python, so that a tether table needs no scipy.

Importing scipy's integrator costs one to two seconds on this project's machines, more
than solving a whole tether table; these two functions do the table's share of its work.

- :class:`Trajectory` / :func:`integrate`: Dormand-Prince 5(4) with step-size control
  (the method of scipy's ``RK45``) and cubic Hermite interpolation between steps.
- :func:`not_a_knot_spline`: the coefficients of scipy's ``CubicSpline(bc_type=
  "not-a-knot")`` on a uniform grid.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable, Sequence

__all__ = ["Trajectory", "integrate", "not_a_knot_spline"]

# Dormand & Prince (1980), the 5th-order solution and its embedded 4th-order error.
_C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0)
_A = (
    (),
    (1 / 5,),
    (3 / 40, 9 / 40),
    (44 / 45, -56 / 15, 32 / 9),
    (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
    (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
)
_B = (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84)
_E = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)

Rhs = Callable[[float, Sequence[float]], list[float]]


def _step(rhs: Rhs, t: float, y: list[float], f: list[float], h: float
          ) -> tuple[list[float], list[float], list[float]]:
    """One Dormand-Prince step of size ``h``: ``y``, ``y'`` at ``t + h``, error estimate.
    Written out stage by stage: loops over the tableau cost three times as much."""
    (a21,), (a31, a32), (a41, a42, a43), (a51, a52, a53, a54), (a61, a62, a63, a64, a65) = _A[1:]
    b1, _, b3, b4, b5, b6 = _B
    e1, _, e3, e4, e5, e6, e7 = _E
    k1 = f
    k2 = rhs(t + _C[1] * h, [y0 + h * a21 * p for y0, p in zip(y, k1, strict=True)])
    k3 = rhs(t + _C[2] * h, [y0 + h * (a31 * p + a32 * q)
                             for y0, p, q in zip(y, k1, k2, strict=True)])
    k4 = rhs(t + _C[3] * h, [y0 + h * (a41 * p + a42 * q + a43 * r)
                             for y0, p, q, r in zip(y, k1, k2, k3, strict=True)])
    k5 = rhs(t + _C[4] * h, [y0 + h * (a51 * p + a52 * q + a53 * r + a54 * s)
                             for y0, p, q, r, s in zip(y, k1, k2, k3, k4, strict=True)])
    k6 = rhs(t + h, [y0 + h * (a61 * p + a62 * q + a63 * r + a64 * s + a65 * u)
                     for y0, p, q, r, s, u in zip(y, k1, k2, k3, k4, k5, strict=True)])
    y_new = [y0 + h * (b1 * p + b3 * r + b4 * s + b5 * u + b6 * v)
             for y0, p, r, s, u, v in zip(y, k1, k3, k4, k5, k6, strict=True)]
    k7 = rhs(t + h, y_new)
    err = [h * (e1 * p + e3 * r + e4 * s + e5 * u + e6 * v + e7 * w)
           for p, r, s, u, v, w in zip(k1, k3, k4, k5, k6, k7, strict=True)]
    return y_new, k7, err


class Trajectory:
    """Accepted steps of one integration: ``t``, ``y`` and ``y'`` at each.

    Attributes
    ----------
    t : list of float
        Monotone in the direction of integration; ``t[0]`` is the start.
    """

    __slots__ = ("_rhs", "_ts", "dy", "t", "y")

    def __init__(self, rhs: Rhs, t: list[float], y: list[list[float]],
                 dy: list[list[float]]) -> None:
        self._rhs = rhs
        self.t, self.y, self.dy = t, y, dy
        self._ts = t if t[-1] >= t[0] else [-x for x in t]  # ascending, for bisect

    @property
    def span(self) -> tuple[float, float]:
        """``(min t, max t)`` covered."""
        return min(self.t[0], self.t[-1]), max(self.t[0], self.t[-1])

    def _index(self, t: float) -> int:
        key = t if self._ts is self.t else -t
        return min(max(bisect_right(self._ts, key) - 1, 0), len(self.t) - 2)

    def __call__(self, t: float) -> list[float]:
        """``y(t)`` by the cubic Hermite interpolant of the step that holds ``t``: cheap,
        but its error (of the order of h^4 / 384 times the fourth derivative) exceeds
        the steps' own."""
        i = self._index(t)
        t0, h = self.t[i], self.t[i + 1] - self.t[i]
        s = (t - t0) / h
        h00, h10 = (1 + 2 * s) * (1 - s) ** 2, s * (1 - s) ** 2
        h01, h11 = s * s * (3 - 2 * s), s * s * (s - 1)
        y0, y1, f0, f1 = self.y[i], self.y[i + 1], self.dy[i], self.dy[i + 1]
        return [h00 * a + h10 * h * fa + h01 * b + h11 * h * fb
                for a, b, fa, fb in zip(y0, y1, f0, f1, strict=True)]

    def exact(self, t: float) -> list[float]:
        """``y(t)`` by one step from the accepted step before ``t``: as accurate as the
        steps themselves (it is shorter than a step that passed the error test)."""
        i = self._index(t)
        if t == self.t[i]:
            return list(self.y[i])
        return _step(self._rhs, self.t[i], self.y[i], self.dy[i], t - self.t[i])[0]


def integrate(rhs: Rhs, t0: float, y0: Sequence[float], t_end: float, *, rtol: float,
              stop: Callable[[Sequence[float]], bool] | None = None,
              h_min: float = 1e-14) -> Trajectory:
    """Integrate ``y' = rhs(t, y)`` from ``t0`` towards ``t_end``.

    The error of each step is held below ``rtol`` relative to the larger of ``|y|`` at
    its two ends, component by component (no absolute floor: every component here is
    relative, and those starting at zero grow from the first step). Integration ends at
    ``t_end``, after the first step whose end state makes ``stop`` true, or when the
    step would fall below ``h_min`` (units of ``t``; a singularity ahead).
    """
    direction = 1.0 if t_end >= t0 else -1.0
    t, y = t0, list(y0)
    f = rhs(t, y)
    ts, ys, fs = [t], [y], [f]
    h = 1e-6 * direction
    while (t_end - t) * direction > 0.0 and abs(h) >= h_min:
        if (t + h - t_end) * direction > 0.0:
            h = t_end - t
        y_new, f_new, e = _step(rhs, t, y, f, h)
        err = 0.0
        for a, b, ej in zip(y, y_new, e, strict=True):
            scale = rtol * max(abs(a), abs(b))
            err = max(err, abs(ej) / scale if scale > 0.0 else (0.0 if ej == 0.0 else math.inf))
        if not math.isfinite(err) or err > 1.0:
            h *= 0.2 if not math.isfinite(err) else max(0.2, 0.9 * err ** -0.2)
            continue
        t, y, f = t + h, y_new, f_new
        ts.append(t)
        ys.append(y)
        fs.append(f)
        h *= min(5.0, 0.9 * err ** -0.2) if err > 0.0 else 5.0
        if stop is not None and stop(y):
            break
    return Trajectory(rhs, ts, ys, fs)


def not_a_knot_spline(values: Sequence[float], h: float
                      ) -> list[tuple[float, float, float, float]]:
    """Cubic spline through ``values`` at the uniform spacing ``h``, not-a-knot ends.

    Returns, for each interval ``i``, ``(c3, c2, c1, c0)`` of
    ``c3 t^3 + c2 t^2 + c1 t + c0`` with ``t`` measured from node ``i``. With a uniform
    grid the not-a-knot conditions fix the second derivatives at nodes 1 and ``n-2``
    directly (``6 M_1 = r_1``), and the rest is a tridiagonal solve.

    Raises
    ------
    ValueError
        With fewer than 4 values.
    """
    f = list(values)
    n = len(f)
    if n < 4:
        raise ValueError(f"a not-a-knot spline needs at least 4 values (got {n})")
    r = [6.0 * (f[i + 1] - 2.0 * f[i] + f[i - 1]) / (h * h) for i in range(1, n - 1)]
    M = [0.0] * n
    M[1], M[n - 2] = r[0] / 6.0, r[-1] / 6.0
    # Rows 2 .. n-3: M[i-1] + 4 M[i] + M[i+1] = r[i-1], Thomas algorithm.
    inner = list(range(2, n - 2))
    if inner:
        diag, rhs = [4.0] * len(inner), [r[i - 1] for i in inner]
        rhs[0] -= M[1]
        rhs[-1] -= M[n - 2]
        for j in range(1, len(inner)):
            w = 1.0 / diag[j - 1]
            diag[j] -= w
            rhs[j] -= w * rhs[j - 1]
        M[inner[-1]] = rhs[-1] / diag[-1]
        for j in range(len(inner) - 2, -1, -1):
            M[inner[j]] = (rhs[j] - M[inner[j + 1]]) / diag[j]
    M[0] = 2.0 * M[1] - M[2]
    M[n - 1] = 2.0 * M[n - 2] - M[n - 3]
    return [((M[i + 1] - M[i]) / (6.0 * h), 0.5 * M[i],
             (f[i + 1] - f[i]) / h - h * (2.0 * M[i] + M[i + 1]) / 6.0, f[i])
            for i in range(n - 1)]
