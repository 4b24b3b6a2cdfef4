"""Quasi-static towed tether: vertical force on the ROV from a two-point boundary problem.

The tether runs from the vessel's stern (origin) to the ROV at depth ``d = -y``, held
``x_c`` behind the stern, or, towed (``drag_x > 0``), wherever the line's pull forward at
the ROV balances the ROV's horizontal drag ``drag_x`` (its distance ``x_rov`` then follows
from the solution); water passes the whole system at ``U = v_vg - v_wg``. Along the arc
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
part (positive up). :func:`solve_tether` solves one depth this way (about 100 ms).

:class:`TetherTable` needs some 70 depths per parameter set. It solves them on the
family of all equilibrium shapes in the flow, integrated once in ``theta`` instead of
``s`` (:class:`_ShapeFamily`), which costs a few hundred milliseconds for the whole
table; the step then interpolates a cubic spline in pure Python.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import pairwise

from paramspec import RovError
from plant.numerics import integrate, not_a_knot_spline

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
    #: N, the ROV's horizontal drag, carried by the tether (towed); 0: held at x_c
    drag_x: float = 0.0

    @property
    def towed(self) -> bool:
        """True when the tether carries the ROV's drag and ``x_c`` follows from it."""
        return self.drag_x > 0.0

    @property
    def taut_depth(self) -> float:
        """Depth (m) at which the tether is a straight line from stern to ROV (towed: the
        depth where it would hang straight down, ``L_c``)."""
        return self.L_c if self.towed else math.sqrt(self.L_c**2 - self.x_c**2)


@dataclass(frozen=True)
class TetherSolution:
    """One equilibrium: force on the ROV and the shooting unknowns."""

    depth: float  # m
    F_c: float  # N, vertical force on the ROV, positive up
    F_x: float  # N, horizontal force on the ROV, positive aft
    tension_rov: float  # N
    tension_stern: float  # N
    theta_stern: float  # rad
    tension_min: float  # N, lowest tension along the line
    x_rov: float = math.nan  # m, horizontal distance stern -> ROV (x_c when held there)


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
    """End state ``(T, theta, x, z)`` and the lowest tension on the way (N)."""
    from scipy.integrate import solve_ivp

    sol = solve_ivp(
        rhs, (0.0, cfg.L_c), [math.exp(log_t0), th0, 0.0, 0.0],
        method="DOP853", rtol=1e-10, atol=1e-10,
    )
    return sol.y[:, -1], float(min(sol.y[0]))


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
        If the shooting does not converge, or scipy, which it runs on, cannot be
        imported (the error's cause is then the ImportError).
    """
    try:
        import scipy.integrate  # noqa: F401  (_shoot's solve_ivp)
        from scipy.optimize import root
    except ImportError as exc:
        raise TetherSolveError(
            f"a heavy tether (w_c = {cfg.w_c:g} N/m) is solved by shooting, which needs "
            f"scipy, and this Python cannot import it ({exc})") from exc

    rhs = _rhs_factory(cfg)
    if guess is None:
        x = math.sqrt(max(cfg.L_c**2 - depth**2, 0.0)) if cfg.towed else cfg.x_c
        guess = (max(1000.0 * cfg.U**2, cfg.drag_x), math.atan2(-depth, x))

    def residual(end):
        if cfg.towed:  # the line's pull forward at the ROV balances its drag
            return [end[0] * math.cos(end[1]) / cfg.drag_x - 1.0, end[3] + depth]
        return [end[2] - cfg.x_c, end[3] + depth]

    def miss(p):
        return residual(_shoot(cfg, rhs, p[0], p[1])[0])

    try:
        res = root(miss, [math.log(guess[0]), guess[1]], method="hybr", options={"xtol": 1e-12})
        end, tension_min = _shoot(cfg, rhs, res.x[0], res.x[1])
    except (ValueError, OverflowError, ZeroDivisionError) as exc:  # a trial line went slack
        raise TetherSolveError(
            f"tether equilibrium at depth {depth:g} m did not converge ({exc})") from None
    first, second = residual(end)
    err = math.hypot(cfg.L_c * first if cfg.towed else first, second)
    if not res.success and err > 1e-6:
        raise TetherSolveError(
            f"tether equilibrium at depth {depth:g} m did not converge (miss {err:.3g} m)"
        )
    T, th = float(end[0]), float(end[1])
    return TetherSolution(
        depth=depth, F_c=-T * math.sin(th), F_x=-T * math.cos(th), tension_rov=T,
        tension_stern=math.exp(res.x[0]), theta_stern=float(res.x[1]),
        tension_min=tension_min, x_rov=float(end[2]),
    )


class TetherTable:
    """Cubic-spline table of ``F_c`` over depth, evaluated with floats only (and of the
    ROV's horizontal distance and of the tension at the stern, the tow point).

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
                 "_slope_lo", "_t_coef", "_x_coef", "cfg", "d_max", "d_min", "depths",
                 "forces", "offsets", "tensions")

    D_S = 3.0  # m, depth scale of the slack part of the grid
    SLACK = 1e-3  # 1, least tension along the line over that at the ROV, for a node
    #: 1, deepest node of a towed table over L_c: deeper, the line hangs nearly straight
    #: down, where the straight-line guess fails and the force is beyond any thruster
    TOWED_REACH = 0.95

    def __init__(self, cfg: TetherConfig, depths: list[float], forces: list[float],
                 q0: float, dq: float, offsets: list[float] | None = None,
                 tensions: list[float] | None = None) -> None:
        self.cfg = cfg
        self.depths, self.forces = list(depths), list(forces)
        # Horizontal distance stern -> ROV at each node (m): x_c, or the towed balance's.
        self.offsets = list(offsets) if offsets is not None else [cfg.x_c] * len(depths)
        self._x_coef = not_a_knot_spline(self.offsets, dq)
        # Tension at the stern at each node (N): the line's largest (see tension()).
        self.tensions = (list(tensions) if tensions is not None
                         else [abs(f) for f in self.forces])
        self._t_coef = not_a_knot_spline(self.tensions, dq)
        self._dt = cfg.taut_depth
        self._ds = self.D_S
        self._q0, self._dq, self._n = q0, dq, len(depths)
        # (c3, c2, c1, c0) of (q - q_i)^3 .. (q - q_i)^0 on interval i.
        self._coef = not_a_knot_spline(self.forces, dq)
        self.d_min, self.d_max = depths[0], depths[-1]
        dqdd = lambda d: 1.0 / self._ds + 1.0 / (self._dt - d)  # noqa: E731  dq/dd
        self._f_lo, self._f_hi = forces[0], forces[-1]
        c3, c2, c1, _ = self._coef[-1]
        self._slope_lo = self._coef[0][2] * dqdd(self.d_min)
        self._slope_hi = ((3.0 * c3 * dq + 2.0 * c2) * dq + c1) * dqdd(self.d_max)

    #: Most grid depths a table may have: each is a solve of milliseconds (1.3 s for the
    #: 1,000 m towed line's 1,300), so a table is built in seconds, whatever L_c asks.
    NODES_MAX = 1500

    @classmethod
    def node_count(cls, cfg: TetherConfig, *, d_min: float = 0.5, q_step: float = 0.25,
                   F_max: float = 20000.0) -> float:
        """Depths on :meth:`build`'s grid for ``cfg`` (closed form: no grid is made)."""
        dt, u_end = cfg.taut_depth, 11.0
        if not dt > d_min:
            return 1.0
        if cfg.towed:
            reach = min(math.sin(math.atan(F_max / cfg.drag_x)), cls.TOWED_REACH)
            u_end = min(u_end, -math.log1p(-reach))
        q_end = -dt * math.expm1(-u_end) / cls.D_S + u_end
        q_min = d_min / cls.D_S - math.log1p(-d_min / dt)
        return max(q_end - q_min, 0.0) / q_step + 2.0

    @classmethod
    def build(cls, cfg: TetherConfig, *, d_min: float = 0.5, q_step: float = 0.25,
              F_max: float = 20000.0, d_shallowest_fallback: float = 3.0) -> TetherTable:
        """Solve the boundary problem on the grid, from the taut end up to ``d_min``.

        Nodes run up to the depth where the force first exceeds ``F_max`` (N). Going up,
        the table stops before the first node whose line goes slack somewhere (its least
        tension below :attr:`SLACK` of the tension at the ROV: the line folds at a point
        there, which a line with no bending stiffness and no motion cannot meaningfully
        do; with the defaults the node at 1.16 m has a least tension of 1e-5 of the
        ROV's, so the table starts at 1.81 m), or before the first node with no
        solution if that is shallower than ``d_shallowest_fallback`` (m); above it the
        force continues linearly.

        Raises
        ------
        TetherSolveError
            If a node deeper than ``d_shallowest_fallback`` has no solution, or fewer
            than four nodes are good.
        """
        dt = cfg.taut_depth
        ds = cls.D_S

        def q_of(d: float) -> float:
            return d / ds - math.log1p(-d / dt)

        # In u = -ln(1 - d / d_taut), q = d_taut (1 - e^-u) / d_s + u is concave and
        # increasing, so Newton from the node before converges from below.
        qs, us = [q_of(d_min)], [-math.log1p(-d_min / dt)]
        u_end = 11.0
        if cfg.towed:  # no deeper than where a straight line pulls F_max up, nor 0.95 L_c
            reach = min(math.sin(math.atan(F_max / cfg.drag_x)), cls.TOWED_REACH)
            u_end = min(u_end, -math.log1p(-reach))
        while us[-1] < u_end:
            q, u = qs[-1] + q_step, us[-1]
            for _ in range(50):
                step = (q - (-dt * math.expm1(-u) / ds + u)) / (dt * math.exp(-u) / ds + 1.0)
                u += step
                if abs(step) <= 1e-15 * max(1.0, u):
                    break
            qs.append(q)
            us.append(u)
        ds_nodes = [-dt * math.expm1(-u) for u in us]
        # Solve from near-taut (where a shallow-sag cable is an excellent guess) upward,
        # each depth from the two solved before it. A node the family cannot hold (a
        # heavy line shallower than where its chord meets the critical angle) and every
        # node above it are shot from their neighbour instead, about 100 ms each.
        family = _ShapeFamily(cfg)
        path: list[tuple[float, float, tuple[float, float, float]]] = []
        sols: dict[int, TetherSolution] = {}
        shooting = False
        for i in range(len(qs) - 1, -1, -1):
            try:
                if not shooting:
                    try:
                        sol = _continue_to(family, ds_nodes[i], qs[i], path)
                    except TetherSolveError:
                        if not sols:
                            raise
                        shooting = True
                if shooting:
                    prev = sols[i + 1]  # shot from its neighbour's stern values
                    sol = solve_tether(cfg, ds_nodes[i], (prev.tension_stern, prev.theta_stern))
            except TetherSolveError:
                if ds_nodes[i] > d_shallowest_fallback:
                    raise
                break  # the table starts at the shallowest good node, linear above it
            if sol.tension_min < cls.SLACK * sol.tension_rov:
                break  # likewise: the model ends where the line goes slack
            sols[i] = sol
        if len(sols) < 4:
            raise TetherSolveError(
                f"the tether has a good equilibrium at only {len(sols)} depths of its "
                f"table (none above {ds_nodes[min(sols, default=len(qs) - 1)]:g} m)")
        first = min(sols)
        qs = qs[first:]
        sols = {i - first: s for i, s in sols.items()}
        # Drop nodes far beyond F_max: they only cost accuracy near the end.
        keep = [i for i in range(len(qs)) if i == 0 or sols[i - 1].F_c <= F_max]
        depths = [sols[i].depth for i in keep]
        forces = [sols[i].F_c for i in keep]
        offsets = [sols[i].x_rov if cfg.towed else cfg.x_c for i in keep]
        tensions = [sols[i].tension_stern for i in keep]
        return cls(cfg, depths, forces, qs[0], q_step, offsets, tensions)

    @property
    def q0(self) -> float:
        """Grid coordinate of the first node (1)."""
        return self._q0

    @property
    def dq(self) -> float:
        """Grid spacing (1)."""
        return self._dq

    def _clamped(self, coef: list, depth: float) -> float:
        """A node spline's value at ``depth`` (m), constant beyond the nodes."""
        depth = min(max(depth, self.d_min), self.d_max)
        q = depth / self._ds - math.log1p(-depth / self._dt)
        x = (q - self._q0) / self._dq
        i = min(max(int(x), 0), self._n - 2)
        c3, c2, c1, c0 = coef[i]
        t = (x - i) * self._dq
        return ((c3 * t + c2) * t + c1) * t + c0

    def offset(self, depth: float) -> float:
        """Horizontal distance stern -> ROV (m) at ``depth`` (m): ``x_c`` when the ROV is
        held there, the towed balance's otherwise (constant beyond the nodes)."""
        return self._clamped(self._x_coef, depth)

    def tension(self, depth: float) -> float:
        """The largest tension along the line (N) with the ROV at ``depth`` (m): the
        tension at the stern, the tow point. Along the arc from the stern ``dT/ds =
        -(f_t - w_c sin theta)``, and on a line that runs down and aft both terms are
        negative (``theta < 0``, the flow's tangential drag aft), so the tension falls
        from the stern to the ROV. Beyond the nodes, at least the force on the ROV."""
        return max(self._clamped(self._t_coef, depth), abs(self.force(depth)))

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


def _continue_to(family: _ShapeFamily, depth: float, q: float,
                 path: list[tuple[float, float, tuple[float, float, float]]]) -> TetherSolution:
    """Solve at ``depth`` (grid coordinate ``q``) from a linear extrapolation in ``q`` of
    the last two solutions on ``path`` (``(q, depth, p)``, appended to). Raises
    TetherSolveError where the family cannot hold the node (the caller shoots then). No
    walk in smaller steps: from the default tether's solution at 21.7 m, Newton converged
    at every depth tried up to 3 m, and one such walk never succeeded where the direct
    solve had failed on any of twelve parameter sets."""
    def predict(q: float, depth: float) -> tuple[float, float, float]:
        if not path:
            return family.first_guess(depth)
        if len(path) == 1:
            return path[-1][2]
        (q1, _, p1), (q2, _, p2) = path[-2], path[-1]
        f = (q - q2) / (q2 - q1)
        return tuple(b + f * (b - a) for a, b in zip(p1, p2, strict=True))

    try:
        sol, p = family.solve(depth, predict(q, depth))
    except TetherSolveError:
        if path:
            raise
        # The straight-line guess misses on a long towed line (from about 130 m its own
        # weight and drag, not the ROV's, set the tension): seed from one shooting solve.
        sol, p = family.solve(depth, family.p_of(solve_tether(family.cfg, depth)))
    path.append((q, depth, p))
    return sol


class _ShapeFamily:
    """Every equilibrium shape of the tether in one flow, with the tangent angle as variable.

    In a uniform flow the drag and weight per metre depend on ``theta`` alone, so along
    any solution ``d ln T / d theta = E / D`` with ``D = f_n - w_c cos theta`` and
    ``E = f_t - w_c sin theta``: ``T = lam exp(H(theta))`` with ``H' = E / D``, and
    ``ds / d theta = -T / D``. Arc length, x and z of a solution running from the stern
    angle ``theta_0`` to the ROV angle ``theta_L`` are then ``lam`` times differences of
    three functions ``P_A, P_B, P_C`` of one variable (``P_A' = -exp(H) / D``,
    ``P_B' = P_A' cos theta``, ``P_C' = P_A' sin theta``). One integration of
    ``(H, P_A, P_B, P_C)`` in ``theta`` (from the taut angle both ways, to where
    ``|H|`` reaches :attr:`H_CAP` or ``D`` vanishes) serves every depth, and each depth
    is a 3-by-3 Newton solve on its dense output: milliseconds instead of a shooting
    solve of about 100 ms a depth. ``theta`` is monotone along any solution (``D`` keeps
    its sign between the angles where it vanishes), and the chord's angle lies between
    the end angles, so the angles of every depth's solution lie in the interval of
    ``D``'s sign that holds the straight line at the taut depth, or the depth has no
    solution this family holds.
    """

    H_CAP = 60.0  # 1, |ln(T / lam)| beyond which the family is not integrated
    RTOL = 1e-10  # relative tolerance of the integration in theta

    def __init__(self, cfg: TetherConfig) -> None:
        self.cfg = cfg
        self._qn = 0.5 * cfg.rho * cfg.C_n * cfg.D_c * cfg.U * abs(cfg.U)
        self._qt = 0.5 * cfg.rho * cfg.C_t * math.pi * cfg.D_c * cfg.U * abs(cfg.U)
        # Integrated from here both ways; towed, from the straight line at half the length.
        self.theta_taut = (-math.pi / 6.0 if cfg.towed
                           else math.atan2(-cfg.taut_depth, cfg.x_c))
        if self._D(self.theta_taut) == 0.0:
            raise TetherSolveError(
                "the tether carries no normal load (C_n = 0 and w_c = 0): no equilibrium "
                "shape other than the straight line at the taut depth")

        def rhs(theta: float, y) -> list[float]:
            D = self._D(theta)
            a = -math.exp(y[0]) / D
            return [self._E(theta) / D, a, a * math.cos(theta), a * math.sin(theta)]

        def capped(y) -> bool:
            return abs(y[0]) >= self.H_CAP

        self._pieces = [integrate(rhs, self.theta_taut, [0.0] * 4, self._zero_of_D(d),
                                  rtol=self.RTOL, stop=capped) for d in (-1.0, 1.0)]
        self.lo, self.hi = self._pieces[0].span[0], self._pieces[1].span[1]

    def _D(self, theta: float) -> float:
        s = math.sin(theta)
        return -self._qn * abs(s) * s - self.cfg.w_c * math.cos(theta)

    def _E(self, theta: float) -> float:
        c = math.cos(theta)
        return self._qt * abs(c) * c - self.cfg.w_c * math.sin(theta)

    def _zero_of_D(self, direction: float) -> float:
        """The angle nearest the taut one, towards ``direction``, where ``D`` vanishes
        (less a margin of 1e-9 rad), or ``theta_taut +- pi``."""
        sign = math.copysign(1.0, self._D(self.theta_taut))
        a = self.theta_taut
        for _ in range(3142):
            b = a + 1e-3 * direction
            if self._D(b) * sign <= 0.0:
                return _bisect(self._D, a, b) - 1e-9 * direction
            a = b
        return self.theta_taut + math.pi * direction

    def values(self, theta: float, exact: bool = False) -> list[float]:
        """``[H, P_A, P_B, P_C]`` at ``theta`` (rad, within ``[lo, hi]``): interpolated,
        or ``exact`` to the integration's tolerance."""
        piece = self._pieces[0 if theta < self.theta_taut else 1]
        return piece.exact(theta) if exact else piece(theta)

    def solve(self, depth: float, p: tuple[float, float, float]
              ) -> tuple[TetherSolution, tuple[float, float, float]]:
        """Newton from ``p = (ln lam, theta_0, theta_L)`` for the ROV at ``depth`` (m):
        on the interpolated family first, then polished on exact values (interpolation
        errors would otherwise reach 4e-5 of the force near the taut limit, where the
        solution is a small difference of the family's functions).

        Raises
        ------
        TetherSolveError
            If it does not converge, or leaves the family's angles.
        """
        p, miss, _ = self._newton(depth, p, exact=False, tol=1e-12, iterations=40)
        p, miss, values = self._newton(depth, p, exact=True, tol=1e-14, iterations=4)
        if values is None or not miss < 1e-9:
            raise TetherSolveError(f"tether equilibrium at depth {depth:g} m did not converge "
                                   f"(miss {miss * self.cfg.L_c:.3g} m)")
        ln_lam, th0, thL = p
        v0, vL = values
        T_rov = math.exp(ln_lam + vL[0])
        sol = TetherSolution(depth=depth, F_c=-T_rov * math.sin(thL),
                             F_x=-T_rov * math.cos(thL), tension_rov=T_rov,
                             tension_stern=math.exp(ln_lam + v0[0]), theta_stern=th0,
                             tension_min=math.exp(ln_lam + self.lowest_H(th0, thL)),
                             x_rov=math.exp(ln_lam) * (vL[2] - v0[2]))
        return sol, p

    def lowest_H(self, a: float, b: float) -> float:
        """The least ``H`` between the angles ``a`` and ``b`` (rad): at an end, or where
        ``H' = E / D`` changes sign (found by bisection between the integration's steps,
        which resolve ``E`` and ``D`` finely)."""
        lo, hi = min(a, b), max(a, b)
        grid = sorted({lo, hi, *(t for piece in self._pieces for t in piece.t if lo < t < hi)})
        candidates = [lo, hi]
        for x, y in pairwise(grid):
            if self._E(x) * self._E(y) < 0.0:
                candidates.append(_bisect(self._E, x, y))
        return min(self.values(t, exact=True)[0] for t in candidates)

    def _newton(self, depth: float, p: tuple[float, float, float], *, exact: bool,
                tol: float, iterations: int):
        """Damped Newton on the three conditions (length, x and z of the ROV end, over
        ``L_c``; towed, the line's horizontal pull at the ROV over ``drag_x`` instead of
        x); returns the last ``p``, its largest residual and the family's values at its
        two angles (the residual is ``inf`` if ``p`` left the angles' range)."""
        cfg, L = self.cfg, self.cfg.L_c
        target = (L, cfg.x_c, -depth)
        miss, values = math.inf, None
        for it in range(iterations + 1):
            ln_lam, th0, thL = p
            if not (self.lo <= thL <= self.hi and self.lo <= th0 <= self.hi):
                return p, math.inf, None
            lam = math.exp(ln_lam)
            v0, vL = values = self.values(th0, exact), self.values(thL, exact)
            delta = [vL[k] - v0[k] for k in (1, 2, 3)]
            res = [(lam * delta[k] - target[k]) / L for k in range(3)]
            if cfg.towed:
                pull = lam * math.exp(vL[0]) * math.cos(thL)
                res[1] = pull / cfg.drag_x - 1.0
            miss = max(abs(r) for r in res)
            if miss < tol or it == iterations:
                break
            a0 = -math.exp(v0[0]) / self._D(th0)
            aL = -math.exp(vL[0]) / self._D(thL)
            dir0, dirL = (1.0, math.cos(th0), math.sin(th0)), (1.0, math.cos(thL),
                                                               math.sin(thL))
            jac = [[lam * delta[k] / L, -lam * a0 * dir0[k] / L, lam * aL * dirL[k] / L]
                   for k in range(3)]
            if cfg.towed:
                h1 = self._E(thL) / self._D(thL)  # dH/dtheta at the ROV
                jac[1] = [pull / cfg.drag_x, 0.0,
                          pull * (h1 - math.tan(thL)) / cfg.drag_x]
            step = _solve3(jac, [-r for r in res])
            # Damped: a full step far from the solution may leave the angles' range.
            scale = min(1.0, 0.2 / max(abs(step[1]), abs(step[2]), 1e-300),
                        1.0 / max(abs(step[0]), 1e-300))
            p = (ln_lam + scale * step[0], th0 + scale * step[1], thL + scale * step[2])
        return p, miss, values

    def p_of(self, sol: TetherSolution) -> tuple[float, float, float]:
        """The family's ``p = (ln lam, theta_0, theta_L)`` of a solution found otherwise."""
        theta_L = math.atan2(-sol.F_c, -sol.F_x)
        return (math.log(sol.tension_stern) - self.values(sol.theta_stern)[0],
                sol.theta_stern, theta_L)

    def first_guess(self, depth: float) -> tuple[float, float, float]:
        """A nearly taut tether's ``p`` at ``depth`` from the shallow-sag cable: under a
        normal load ``q`` per metre a chord ``c`` with tension ``T`` has an extra length
        ``q^2 c^3 / (24 T^2)`` and turns by ``q c / T``."""
        cfg = self.cfg
        if cfg.towed:  # a straight line pulling the drag: nearly so at any depth
            theta = -math.asin(min(depth / cfg.L_c, 1.0 - 1e-12))
            T = cfg.drag_x / math.cos(theta)
            turn = self._D(theta) * cfg.L_c / T  # the flow bows it aft a little
            return (math.log(T) - self.values(theta - 0.5 * turn)[0], theta + 0.5 * turn,
                    theta - 0.5 * turn)
        c = math.hypot(cfg.x_c, depth)
        theta = math.atan2(-depth, cfg.x_c)
        q = self._D(theta)
        T = abs(q) * math.sqrt(c**3 / (24.0 * max(cfg.L_c - c, 1e-12)))
        turn = q * c / T
        return (math.log(T) - self.values(theta)[0], theta + 0.5 * turn, theta - 0.5 * turn)


def _bisect(f, a: float, b: float) -> float:
    """The end on ``a``'s side of ``[a, b]`` after 60 halvings (below 1e-15 rad for the
    angles here) of an interval where ``f`` changes sign."""
    sign = math.copysign(1.0, f(a))
    for _ in range(60):
        m = 0.5 * (a + b)
        a, b = (m, b) if f(m) * sign > 0.0 else (a, m)
    return a


def _solve3(a: list[list[float]], b: list[float]) -> list[float]:
    """``x`` with ``a x = b`` for a 3-by-3 ``a`` (Cramer's rule; singular gives inf)."""
    def det(m):
        return (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
                - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))

    d = det(a)
    if d == 0.0:
        return [math.inf, math.inf, math.inf]
    return [det([[b[i] if j == k else a[i][j] for j in range(3)] for i in range(3)]) / d
            for k in range(3)]
