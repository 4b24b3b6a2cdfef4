"""Quasi-static towed tether: vertical force on the ROV from a two-point boundary problem.

The tether runs from the vessel's stern (origin) to the ROV, held ``x_c`` behind the stern
at depth ``d = -y``; water passes the whole system at ``U = v_vg - v_wg``. Along the arc
``s`` from the stern, with tension ``T`` and angle ``theta`` of the tangent from the
horizontal (aft positive, up positive), Morison drag per metre, normal
``0.5 rho C_n D_c |U_n| U_n`` and tangential ``0.5 rho C_t pi D_c |U_t| U_t``, and wet
weight ``w_c`` per metre (Zajac 1957; Ablow & Schechter 1983)::

    dT/ds     = -(f_t - w_c sin theta)
    dtheta/ds = -(f_n - w_c cos theta) / T
    dx/ds = cos theta,   dz/ds = sin theta

with ``U_t = U cos theta`` and ``U_n = -U sin theta``. The stern tension and angle are
found by shooting (scipy ``solve_ivp`` + ``root``) so that the end of the given length
lands on the ROV. The force on the ROV is ``-T t`` at that end; ``F_c`` is its vertical
part (positive up).

Solving this takes tens of milliseconds, so :class:`TetherTable` solves it once per
parameter set on a grid and the step interpolates a cubic spline in pure Python.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from paramspec import RovError

__all__ = ["TetherConfig", "TetherSolution", "TetherSolveError", "TetherTable", "solve_tether"]


class TetherSolveError(RovError, RuntimeError):
    """The tether's boundary problem did not converge at some depth."""


@dataclass(frozen=True)
class TetherConfig:
    """Geometry, hydrodynamics and flow of the tether problem (SI units)."""

    L_c: float = 50.0  # m, released length
    D_c: float = 0.02  # m, diameter
    C_n: float = 1.0  # 1, normal drag coefficient
    C_t: float = 0.1  # 1, tangential drag coefficient
    w_c: float = 0.0  # N/m, wet weight per metre (positive sinks)
    x_c: float = 45.0  # m, horizontal distance stern -> ROV
    rho: float = 1025.0  # kg/m^3
    U: float = 2.5  # m/s, water speed past the system, v_vg - v_wg

    @property
    def taut_depth(self) -> float:
        """Depth (m) at which the tether is a straight line from stern to ROV."""
        return math.sqrt(self.L_c**2 - self.x_c**2)


@dataclass(frozen=True)
class TetherSolution:
    """One equilibrium: force on the ROV and the shooting unknowns."""

    depth: float  # m
    F_c: float  # N, vertical force on the ROV, positive up
    F_x: float  # N, horizontal force on the ROV, positive aft
    tension_rov: float  # N
    tension_stern: float  # N
    theta_stern: float  # rad


def _rhs_factory(cfg: TetherConfig):
    qn = 0.5 * cfg.rho * cfg.C_n * cfg.D_c
    qt = 0.5 * cfg.rho * cfg.C_t * math.pi * cfg.D_c
    U, w = cfg.U, cfg.w_c

    def rhs(_s, state):
        T, th = state[0], state[1]
        sn, cs = math.sin(th), math.cos(th)
        un, ut = -U * sn, U * cs
        fn = qn * abs(un) * un
        ft = qt * abs(ut) * ut
        return [-(ft - w * sn), -(fn - w * cs) / T, cs, sn]

    return rhs


def _shoot(cfg: TetherConfig, rhs, log_t0: float, th0: float):
    from scipy.integrate import solve_ivp

    sol = solve_ivp(
        rhs, (0.0, cfg.L_c), [math.exp(log_t0), th0, 0.0, 0.0],
        method="DOP853", rtol=1e-10, atol=1e-10,
    )
    return sol.y[:, -1]


def solve_tether(
    cfg: TetherConfig, depth: float, guess: tuple[float, float] | None = None
) -> TetherSolution:
    """Solve the boundary problem for the ROV at ``depth`` (m, positive down).

    ``guess`` is ``(tension_stern, theta_stern)`` (N, rad) of a nearby solution; the
    default, a taut straight line, suits depths close to :attr:`TetherConfig.taut_depth`.
    Use :meth:`TetherTable.build`, which continues from the taut end, for shallow depths.

    Raises
    ------
    TetherSolveError
        If the shooting does not converge.
    """
    from scipy.optimize import root

    rhs = _rhs_factory(cfg)
    if guess is None:
        guess = (1000.0 * cfg.U**2, math.atan2(-depth, cfg.x_c))

    def miss(p):
        end = _shoot(cfg, rhs, p[0], p[1])
        return [end[2] - cfg.x_c, end[3] + depth]

    res = root(miss, [math.log(guess[0]), guess[1]], method="hybr", options={"xtol": 1e-12})
    end = _shoot(cfg, rhs, res.x[0], res.x[1])
    err = math.hypot(end[2] - cfg.x_c, end[3] + depth)
    if not res.success and err > 1e-6:
        raise TetherSolveError(
            f"tether equilibrium at depth {depth:g} m did not converge (miss {err:.3g} m)"
        )
    T, th = float(end[0]), float(end[1])
    return TetherSolution(
        depth=depth, F_c=-T * math.sin(th), F_x=-T * math.cos(th), tension_rov=T,
        tension_stern=math.exp(res.x[0]), theta_stern=float(res.x[1]),
    )


class TetherTable:
    """Cubic-spline table of ``F_c`` over depth, evaluated with floats only.

    The grid is uniform in ``q = d / d_s - ln(1 - d / d_taut)``: fine near the taut limit,
    where the force rises without bound, and about ``q_step d_s`` apart in depth where the
    tether is slack (``d_s`` = 3 m). Above the
    shallowest node (``d_min``) and below the deepest (``d_max``) the spline continues
    linearly with its end slope in depth.

    Attributes
    ----------
    d_min, d_max : float
        Depth range of the nodes (m).
    """

    __slots__ = ("_coef", "_dq", "_ds", "_dt", "_f_hi", "_f_lo", "_n", "_q0", "_slope_hi",
                 "_slope_lo", "cfg", "d_max", "d_min", "depths", "forces")

    D_S = 3.0  # m, depth scale of the slack part of the grid

    def __init__(self, cfg: TetherConfig, depths: list[float], forces: list[float],
                 q0: float, dq: float) -> None:
        from scipy.interpolate import CubicSpline

        self.cfg = cfg
        self.depths, self.forces = list(depths), list(forces)
        self._dt = cfg.taut_depth
        self._ds = self.D_S
        self._q0, self._dq, self._n = q0, dq, len(depths)
        qs = [q0 + i * dq for i in range(self._n)]
        spline = CubicSpline(qs, forces, bc_type="not-a-knot")
        # c[0..3, i]: coefficients of (q - q_i)^3 .. (q - q_i)^0 on interval i.
        self._coef = [tuple(float(x) for x in spline.c[:, i]) for i in range(self._n - 1)]
        self.d_min, self.d_max = depths[0], depths[-1]
        dqdd = lambda d: 1.0 / self._ds + 1.0 / (self._dt - d)  # noqa: E731  dq/dd
        self._f_lo, self._f_hi = forces[0], forces[-1]
        self._slope_lo = float(spline(qs[0], 1)) * dqdd(self.d_min)
        self._slope_hi = float(spline(qs[-1], 1)) * dqdd(self.d_max)

    @classmethod
    def build(cls, cfg: TetherConfig, *, d_min: float = 0.5, q_step: float = 0.25,
              F_max: float = 20000.0, d_shallowest_fallback: float = 3.0) -> TetherTable:
        """Solve the boundary problem on the grid, from the taut end up to ``d_min``.

        Nodes run up to the depth where the force first exceeds ``F_max`` (N). If the
        shooting cannot converge at a node shallower than ``d_shallowest_fallback`` (m),
        the table starts at the shallowest node that converged.

        Raises
        ------
        TetherSolveError
            If a node deeper than ``d_shallowest_fallback`` does not converge.
        """
        from scipy.optimize import brentq

        dt = cfg.taut_depth
        ds = cls.D_S

        def q_of(d: float) -> float:
            return d / ds - math.log1p(-d / dt)

        qs, ds_nodes = [q_of(d_min)], [d_min]
        while -math.log1p(-ds_nodes[-1] / dt) < 11.0:
            q = qs[-1] + q_step
            d = brentq(lambda x, q=q: q_of(x) - q, ds_nodes[-1], dt * (1.0 - 1e-12), xtol=1e-13)
            qs.append(q)
            ds_nodes.append(d)
        # Solve from near-taut (where a straight line is an excellent guess) upward.
        sols: dict[int, TetherSolution] = {}
        guess = None
        for i in range(len(qs) - 1, -1, -1):
            d = ds_nodes[i]
            try:
                sol = _continue_to(cfg, d, sols.get(i + 1), guess)
            except TetherSolveError:
                if d > d_shallowest_fallback:
                    raise
                # Very slack shallow states can defeat the shooting; the table then starts
                # at the shallowest converged node and continues linearly above it.
                break
            sols[i] = sol
            guess = (sol.tension_stern, sol.theta_stern)
        first = min(sols)
        qs = qs[first:]
        sols = {i - first: s for i, s in sols.items()}
        # Drop nodes far beyond F_max: they only cost accuracy near the end.
        keep = [i for i in range(len(qs)) if i == 0 or sols[i - 1].F_c <= F_max]
        depths = [sols[i].depth for i in keep]
        forces = [sols[i].F_c for i in keep]
        return cls(cfg, depths, forces, qs[0], q_step)


    def force(self, depth: float) -> float:
        """Vertical tether force on the ROV (N, positive up) at ``depth`` (m, positive down)."""
        if depth <= self.d_min:
            return self._f_lo + self._slope_lo * (depth - self.d_min)
        if depth >= self.d_max:
            return self._f_hi + self._slope_hi * (depth - self.d_max)
        q = depth / self._ds - math.log1p(-depth / self._dt)
        x = (q - self._q0) / self._dq
        i = int(x)
        if i >= self._n - 1:
            i = self._n - 2
        c3, c2, c1, c0 = self._coef[i]
        t = (x - i) * self._dq
        return ((c3 * t + c2) * t + c1) * t + c0


def _continue_to(cfg: TetherConfig, depth: float, prev: TetherSolution | None,
                 guess: tuple[float, float] | None) -> TetherSolution:
    """Solve at ``depth``; on failure, walk there from ``prev`` in smaller steps."""
    try:
        return solve_tether(cfg, depth, guess)
    except TetherSolveError:
        if prev is None:
            raise
    sol = prev
    for j in range(1, 9):
        d = prev.depth + (depth - prev.depth) * j / 8
        sol = solve_tether(cfg, d, (sol.tension_stern, sol.theta_stern))
    return sol
