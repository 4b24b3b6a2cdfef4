"""Vertical motion of the tethered ROV (paper eq. 21) with a fixed-step RK4 integrator.

    m y'' = eta_T F_p(v, u_v) + F_h(v) + F_c(y) + F_b,    F_h = -0.5 rho k_h S |v| v

with ``u_v`` the voltage command the driver makes of ``u`` (:class:`plant.propulsion.Drive`:
the thrust-linearised drive by default, ``u`` asks for a thrust in [-126, 205] N)
and from ``t_payload`` on ``m + m_payload`` and ``F_b - W_payload`` replace ``m`` and ``F_b``.

``y`` is the position relative to the vessel (m, positive up, so y = -10 is 10 m deep),
``v = y'`` (m/s). The tether force comes from a :class:`plant.tether.TetherTable` built
once per parameter set; the step path is pure Python floats. The damped quasi-static
tether (``tether_model = 2``) adds a third state, the lagged speed ``w`` its speed terms
act on (:mod:`plant.tether_damping`).

Uncertainty parameters, all neutral by default: a payload of mass ``m_payload`` and wet
weight ``W_payload`` captured at ``t_payload``, a thrust efficiency ``eta_T``, a change
``dv_wg`` of the current speed at ``t_current``, and the tether length ``L_c`` itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

from paramspec import ParameterError, param, validate
from plant.propulsion import DRIVES, Drive, PropulsionParameters, Thruster
from plant.tether import TetherConfig, TetherTable
from plant.tether_cache import cached_table
from plant.tether_damping import DampingTable, cached_damping
from plant.tether_dynamic import (
    SEGMENTS_MAX,
    SEGMENTS_MIN,
    DynamicTether,
    DynamicTetherConfig,
    settled_cache,
)
from plant.tether_dynamic import check as check_line

__all__ = ["DT_INT_MIN", "SPEED_LIMIT", "SWITCHED", "RovModel", "RovParameters", "tether_table"]

#: Smallest internal step (s): below it each 1 ms communication step takes more than 100
#: RK4 sub-steps (over half a millisecond of wall time) for no accuracy a user can see
#: (the RK4 error at 1 ms is already 1.7e-10 m over 100 s).
DT_INT_MIN = 1e-5
#: Speed (m/s) beyond which the state is taken as diverged: the thruster's 205 N and the
#: tether's pull against the body drag give at most about 0.8 m/s.
SPEED_LIMIT = 100.0

#: The parameters that act only from a switching time on: the time's name -> the names of
#: what acts from it (a payload captured at ``t_payload``, the current's change at
#: ``t_current``).
SWITCHED = {"t_payload": ("m_payload", "W_payload"), "t_current": ("dv_wg",)}


@dataclass(frozen=True)
class RovParameters:
    """Every parameter of the plant; defaults and their sources in docs/model.md."""

    m: float = param(100.0, "kg", "ROV mass including added mass of water", gt=0.0)
    rho: float = param(1025.0, "kg/m3", "water density", gt=0.0)
    S: float = param(0.5, "m2", "characteristic area of the body", gt=0.0)
    k_h: float = param(1.5, "1", "hydrodynamic drag coefficient of the body", ge=0.0)
    k_u: float = param(310.0, "V", "driver gain: motor voltage per unit control", gt=0.0)
    L_c: float = param(50.0, "m", "released tether length", gt=0.0)
    D_c: float = param(0.02, "m", "tether diameter", gt=0.0)
    C_n: float = param(1.0, "1", "normal drag coefficient of the tether", ge=0.0)
    C_t: float = param(0.1, "1", "tangential drag coefficient of the tether", ge=0.0)
    w_c: float = param(0.0, "N/m", "wet weight of the tether per metre", ge=0.0)
    x_c: float = param(45.0, "m", "horizontal distance of the ROV behind the stern", gt=0.0)
    v_vg: float = param(1.5, "m/s", "vessel speed over ground")
    v_wg: float = param(-1.0, "m/s", "water (current) speed over ground")
    F_b: float = param(0.0, "N", "net buoyancy, positive up")
    F_break: float = param(20000.0, "N", "breaking strength of the tether: the largest tension "
                           "along it may not exceed it (emergency above; 20 kN: a 14 mm2 "
                           "aramid strength member, docs/model.md)", gt=0.0)
    y0: float = param(-10.0, "m", "initial position, positive up (at or below the surface)",
                      le=0.0)
    v0: float = param(0.0, "m/s", "initial vertical speed")
    m_payload: float = param(0.0, "kg", "payload mass captured at t_payload", ge=0.0)
    W_payload: float = param(0.0, "N", "wet weight of the payload (weight less buoyancy, "
                             "negative if buoyant), acting down from t_payload")
    t_payload: float = param(60.0, "s", "time the payload is captured")
    eta_T: float = param(1.0, "1", "thrust efficiency factor", gt=0.0, le=2.0)
    dv_wg: float = param(0.0, "m/s", "change of the current speed v_wg at t_current")
    t_current: float = param(40.0, "s", "time the current speed changes by dv_wg")
    dt_int: float = param(0.001, "s", "largest internal RK4 step (at least 1e-5 s: below it a "
                          "1 ms step costs over 100 sub-steps)", ge=DT_INT_MIN, le=1.0)
    # Appended last: the variables before keep their value references.
    towed: bool = param(True, "1", "the tether tows the ROV, carrying its horizontal drag "
                        "(x_c follows from that balance); false: the ROV is held at x_c "
                        "(the paper's configuration: not an equilibrium)")
    A_x: float = param(0.25, "m2", "frontal area of the ROV (towed)", gt=0.0)
    C_dx: float = param(1.2, "1", "horizontal drag coefficient of the ROV (towed)", gt=0.0)
    trim_depth: float = param(10.0, "m", "depth at which the towed ROV is ballasted to hang "
                              "at rest with no thrust (its net weight is the tether's pull "
                              "there); 0 = no ballast", ge=0.0)
    tether_model: int = param(0, "1", "0 = quasi-static tether (a table over depth), "
                              "1 = dynamic lumped-mass line on MoorDyn v2 (fmi2GetFMUstate "
                              "is not supported with 1: the line's state cannot be saved), "
                              "2 = quasi-static with the speed terms and their lag measured "
                              "on the dynamic line", choices=(0, 1, 2))
    tether_segments: int = param(50, "1", "segments of the dynamic tether",
                                 ge=SEGMENTS_MIN, le=SEGMENTS_MAX)
    tether_dt: float = param(2.5e-4, "s", "internal step of the dynamic tether (at most "
                             "0.5 of an axial wave's time along one segment)", gt=0.0)
    tether_EA: float = param(1.0e6, "N", "axial stiffness of the dynamic tether", gt=0.0)
    drive: int = param(1, "1", "motor driver: 0 = voltage (U = k_u u), 1 = thrust-linearised "
                       "(u asks for a static thrust in [-126, 205] N, ESC-style)",
                       choices=tuple(DRIVES))
    thrust_expo: float = param(0.0, "1", "exponent of the thrust-linearised drive's request "
                               "F_side ((1 - e)|u| + e u^2): 0 linear, 1 quadratic",
                               ge=0.0, le=1.0)
    trim_thrust: float = param(40.0, "N", "thrust (positive up) that holds the towed ROV at "
                               "rest at trim_depth: its ballast is set so (40 N: the middle "
                               "of the thrust range, equal authority up and down)")

    def validate(self) -> None:
        """Raise :class:`paramspec.ParameterError` naming the first invalid parameter."""
        validate(self)
        if not self.towed and not self.L_c > self.x_c:
            raise ParameterError(
                "L_c", self.L_c, f"(x_c = {self.x_c:g}, inf): longer than the straight "
                "distance the tether must span", "m")
        for name, U in (("v_vg", self.U_before), ("dv_wg", self.U_after)):
            if not U > 0.0:
                raise ParameterError(
                    name, getattr(self, name),
                    f"values giving water speed past the system v_vg - v_wg > 0 m/s (got {U:g})",
                    "m/s")
        self._check_table_size()
        depth = -self.y0
        if self.tether_model == 1:
            check_line(self.dynamic_tether())
        if self.towed and self.trim_depth >= self.L_c:
            raise ParameterError("trim_depth", self.trim_depth,
                                 f"[0, L_c = {self.L_c:g}): shallower than the tether's length",
                                 "m")
        if self.towed and self.trim_depth > 0.0:
            th = Thruster(self.propulsion(), rho=self.rho)
            lo, hi = (self.eta_T * th.force(u, 0.0) for u in (-1.0, 1.0))
            if not lo <= self.trim_thrust <= hi:
                raise ParameterError(
                    "trim_thrust", self.trim_thrust,
                    f"[{lo:.4g}, {hi:.4g}]: the thruster's range at rest times eta_T = "
                    f"{self.eta_T:g}", "N")
        if depth >= self.tether(self.U_before).taut_depth:
            raise ParameterError(
                "y0", self.y0,
                f"(-{self.tether(self.U_before).taut_depth:.4g}, inf): shallower than the "
                "depth where the tether is taut", "m")

    def _check_table_size(self) -> None:
        """Refuse an L_c whose quasi-static table would take more than seconds to build."""
        def nodes(L_c: float) -> float:
            return max(TetherTable.node_count(replace(self.tether(U), L_c=L_c))
                       for U in (self.U_before, self.U_after))

        n = nodes(self.L_c)
        if n <= TetherTable.NODES_MAX:
            return
        lo, hi = 1.0, self.L_c  # the largest L_c within the bound, to 1e-4 m
        while hi - lo > 1e-4 * lo:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if nodes(mid) <= TetherTable.NODES_MAX else (lo, mid)
        least = f"x_c = {self.x_c:g}" if not self.towed else f"trim_depth = {self.trim_depth:g}"
        raise ParameterError(
            "L_c", self.L_c,
            f"({least}, {lo:.5g}]: the tether's equilibrium table would need {n:.3g} depths, "
            f"at most {TetherTable.NODES_MAX} (a solve each: seconds in all)", "m")

    @property
    def U_before(self) -> float:
        """Water speed past the system before ``t_current`` (m/s)."""
        return self.v_vg - self.v_wg

    @property
    def U_after(self) -> float:
        """Water speed past the system from ``t_current`` on (m/s)."""
        return self.v_vg - (self.v_wg + self.dv_wg)

    def tether(self, U: float) -> TetherConfig:
        """The tether problem at water speed ``U`` (m/s)."""
        return TetherConfig(L_c=self.L_c, D_c=self.D_c, C_n=self.C_n, C_t=self.C_t,
                            w_c=self.w_c, x_c=self.x_c, rho=self.rho, U=U,
                            drag_x=self.drag_coefficient_x * U * U if self.towed else 0.0)

    def trim_ballast(self, pull_scale: float = 1.0) -> float:
        """The towed ROV's ballast (N, positive up): minus the tether's pull at
        ``trim_depth`` in the flow at the start (the quasi-static table's, times
        ``pull_scale``) and minus ``trim_thrust``, so that it hovers there on that
        thrust; 0 when held or ``trim_depth = 0``."""
        if not (self.towed and self.trim_depth > 0.0):
            return 0.0
        pull = tether_table(self.tether(self.U_before)).force(self.trim_depth)
        return -(pull * pull_scale + self.trim_thrust)

    @property
    def drag_coefficient_x(self) -> float:
        """``0.5 rho C_dx A_x`` (N s^2/m^2): the ROV's horizontal drag over the square of
        the water's speed past it."""
        return 0.5 * self.rho * self.C_dx * self.A_x

    def towed_end(self) -> tuple[float, float] | None:
        """``(c_x, m)`` of the dynamic tether's towed ROV end (its horizontal drag
        coefficient, N s^2/m^2, and mass, kg), or None when the ROV is held."""
        return (self.drag_coefficient_x, self.m) if self.towed else None

    def damping(self, table: TetherTable, U: float) -> DampingTable:
        """The damped quasi-static tether's speed terms (``tether_model = 2``) for the
        quasi-static ``table`` in the flow ``U`` (m/s), measured about the initial depth
        over the depths the table reaches short of taut (cached on disk)."""
        return cached_damping(self.dynamic_tether(), table, -self.y0, U, self.towed_end(),
                              reach=min(table.d_max, 0.9 * table.cfg.taut_depth))

    def dynamic_tether(self) -> DynamicTetherConfig:
        """The dynamic tether's line and numerics."""
        return DynamicTetherConfig(L_c=self.L_c, D_c=self.D_c, C_n=self.C_n, C_t=self.C_t,
                                   w_c=self.w_c, rho=self.rho, EA=self.tether_EA,
                                   segments=self.tether_segments, dt=self.tether_dt)

    def propulsion(self) -> PropulsionParameters:
        """Thruster constants with this plant's driver gain."""
        return PropulsionParameters(k_u=self.k_u)

    def thruster(self) -> tuple[Thruster, Drive]:
        """The thruster and its driver."""
        th = Thruster(self.propulsion(), rho=self.rho)
        return th, Drive(th, self.drive, self.thrust_expo)


@lru_cache(maxsize=16)
def tether_table(cfg: TetherConfig) -> TetherTable:
    """Tether table for ``cfg``: once per process, from the disk cache of
    :mod:`plant.tether_cache` when it holds it (a build takes 0.1-0.3 s)."""
    return cached_table(cfg)


def _rk4(f, y: float, v: float, t: float, h: float) -> tuple[float, float]:
    """One classical RK4 step of ``h`` (s) from ``t`` of ``y' = v, v' = f(y, v, t)``."""
    k1v = f(y, v, t)
    k2y = v + 0.5 * h * k1v
    k2v = f(y + 0.5 * h * v, k2y, t)
    k3y = v + 0.5 * h * k2v
    k3v = f(y + 0.5 * h * k2y, k3y, t)
    k4y = v + h * k3v
    k4v = f(y + h * k3y, k4y, t)
    return (y + h / 6.0 * (v + 2.0 * k2y + 2.0 * k3y + k4y),
            v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v))


class RovModel:
    """State ``(t, y, v)`` (and ``w`` with ``tether_model = 2``), held input ``u`` and
    outputs of the ROV.

    Attributes
    ----------
    t, y, v : float
        Time (s), position (m, up), speed (m/s).
    w : float
        The lagged speed (m/s, up) the damped tether's speed terms act on,
        ``tau w' = v - w``; ``v`` itself with another tether (or ``tau = 0``).
    u : float
        Control input held over the step, clamped to [-1, 1].
    u_v : float
        The voltage command the driver makes of ``u`` (1; ``U = k_u u_v``).
    a, F_p, F_h, F_c : float
        Acceleration (m/s^2) and forces (N) at the current state and input.
    T_max : float
        The largest tension along the tether (N): at the stern for the quasi-static line
        (:meth:`plant.tether.TetherTable.tension`), MoorDyn's largest segment tension for
        the dynamic one.
    n_p, I_a, P_el, P_shaft : float
        The thruster's operating point at the current state and input: propeller speed
        (1/s), armature current (A), electrical and shaft power (W).
    E_el : float
        Electrical energy drawn since the start (J): the trapezoid rule over each step
        (``u`` is held over a step; ``P_el`` at its two ends).
    overload : bool
        ``T_max`` has exceeded ``F_break``.
    ballast : float
        Net weight added to trim the towed ROV at ``trim_depth`` (N, positive up):
        minus the tether's pull there and minus ``trim_thrust``; 0 when held. With the
        dynamic tether, the quasi-static table's pull there times the ratio of the dynamic
        line's settled force at the start to the table's (0.2 % at 10 m): exact when
        ``trim_depth`` is the initial depth, the default, so the ROV starts at rest on
        ``trim_thrust``.

    With ``tether_model = 1`` the tether is a :class:`plant.tether_dynamic.DynamicTether`:
    each step advances it first from the state at the step's start, and the RK4 sub-steps
    take the mean of its forces at the step's two ends (the step's impulse of a force
    linear in time, exactly). With ``tether_model = 2`` the force is the table's plus the
    speed terms ``-c(d) w + q(d) w^2`` measured on that line, ``w`` the speed through
    the line's measured lag ``tau`` (:mod:`plant.tether_damping`), integrated with ``y``
    and ``v`` in the same RK4 sub-steps.
    """

    __slots__ = (
        "E_el", "F_c", "F_h", "F_p", "I_a", "P_el", "P_shaft", "T_max", "_F_b0", "_F_b1",
        "_F_step", "_c_h", "_damp0", "_damp1", "_drive", "_dt", "_dyn", "_eta", "_evaluated_at",
        "_m0", "_m1", "_operating_point", "_rate0", "_rate1", "_t_cur", "_t_pay", "_tab0",
        "_tab1", "_tension0", "_tension1", "_thrust", "a", "ballast", "n_p", "overload",
        "params", "t", "u", "u_v", "v", "w", "y",
    )

    def __init__(self, params: RovParameters | None = None) -> None:
        self.params = p = params if params is not None else RovParameters()
        p.validate()
        thruster, self._drive = p.thruster()
        self._thrust, self._operating_point = thruster.force, thruster.operating_point
        table = tether_table(p.tether(p.U_before))
        after = tether_table(p.tether(p.U_after)) if p.dv_wg != 0.0 else table
        self._tab0, self._tab1 = table.force, after.force
        self._tension0, self._tension1 = table.tension, after.tension
        self._damp0 = self._damp1 = None
        self._rate0 = self._rate1 = 0.0  # 1 / tau (1/s); 0: no lag
        if p.tether_model == 2:
            d0 = p.damping(table, p.U_before)
            d1 = p.damping(after, p.U_after) if p.dv_wg != 0.0 else d0
            self._damp0, self._damp1 = d0.speed_force, d1.speed_force
            self._rate0, self._rate1 = (1.0 / d.tau if d.tau > 0.0 else 0.0 for d in (d0, d1))
        self._c_h = 0.5 * p.rho * p.k_h * p.S
        self.ballast = p.trim_ballast()
        self._eta = p.eta_T
        self._m0 = p.m
        self._m1 = p.m + p.m_payload
        self._t_pay = p.t_payload
        self._t_cur = p.t_current
        self._dt = p.dt_int
        self._dyn = None
        self._F_step = 0.0
        if p.tether_model == 1:
            self._dyn = self._new_line(table.offset(-p.y0))
            # Trimmed on the line's own rest force at the start.
            self.ballast = p.trim_ballast(self._dyn.F_c / table.force(-p.y0))
        self._F_b0 = p.F_b + self.ballast
        self._F_b1 = self._F_b0 - p.W_payload
        self.reset()

    def _new_line(self, x0: float) -> DynamicTether:
        p = self.params
        return DynamicTether(p.dynamic_tether(), x0, -p.y0, p.U_before,
                             cache=settled_cache(), towed=p.towed_end())

    def reset(self, t0: float = 0.0) -> None:
        """Initial state ``(y0, v0)`` at time ``t0`` (s), zero input."""
        self.t = float(t0)
        if self._dyn is not None and self._dyn.t > 0.0:  # a line that moved: settle anew
            self._dyn.close()
            self._dyn = self._new_line(self._dyn.x0)
        self.y = float(self.params.y0)
        self.v = self.w = float(self.params.v0)  # as if moving at v0 for long
        self.u = self.u_v = 0.0
        self.overload = False
        self.E_el = 0.0
        self.evaluate()

    def set_input(self, u: float) -> bool:
        """Hold control ``u`` (1); returns True when it had to be clamped to [-1, 1]."""
        clamped = u > 1.0 or u < -1.0
        self.u = min(max(u, -1.0), 1.0)
        self.u_v = self._drive(self.u)
        if (self.t, self.y, self.v) == self._evaluated_at:
            self._input_outputs()  # the state has not moved: the tether's force stands
        else:  # the state was set by hand
            self.evaluate()
        return clamped

    def _accel_dynamic(self, y: float, v: float, t: float) -> float:
        m, F_b = (self._m1, self._F_b1) if t >= self._t_pay else (self._m0, self._F_b0)
        return (self._eta * self._thrust(self.u_v, v) - self._c_h * abs(v) * v + self._F_step
                + F_b) / m

    def _accel(self, y: float, v: float, t: float) -> float:
        m, F_b = (self._m1, self._F_b1) if t >= self._t_pay else (self._m0, self._F_b0)
        F_c = (self._tab1 if t >= self._t_cur else self._tab0)(-y)
        return (self._eta * self._thrust(self.u_v, v) - self._c_h * abs(v) * v + F_c + F_b) / m

    def _accel_damped(self, y: float, v: float, t: float) -> float:
        m, F_b = (self._m1, self._F_b1) if t >= self._t_pay else (self._m0, self._F_b0)
        tab, damp = (self._tab1, self._damp1) if t >= self._t_cur else (self._tab0, self._damp0)
        F_c = tab(-y) + damp(-y, v)
        return (self._eta * self._thrust(self.u_v, v) - self._c_h * abs(v) * v + F_c + F_b) / m

    def _accel_lagged(self, y: float, v: float, w: float, t: float) -> float:
        m, F_b = (self._m1, self._F_b1) if t >= self._t_pay else (self._m0, self._F_b0)
        tab, damp = (self._tab1, self._damp1) if t >= self._t_cur else (self._tab0, self._damp0)
        F_c = tab(-y) + damp(-y, w)
        return (self._eta * self._thrust(self.u_v, v) - self._c_h * abs(v) * v + F_c + F_b) / m

    def evaluate(self) -> None:
        """Outputs ``a, F_p, F_h, F_c, T_max`` and the operating point at the current state
        and input."""
        t, y, v = self.t, self.y, self.v
        self._evaluated_at = (t, y, v)
        self.F_h = -self._c_h * abs(v) * v
        if self._dyn is not None:
            self.F_c, self.T_max = self._dyn.F_c, self._dyn.T_max
        else:
            after = t >= self._t_cur
            self.F_c = (self._tab1 if after else self._tab0)(-y)
            if self._damp0 is not None:
                self.F_c += (self._damp1 if after else self._damp0)(-y, self.w)
            self.T_max = (self._tension1 if after else self._tension0)(-y)
        self._input_outputs()
        if self.T_max > self.params.F_break and self.divergence() is None:
            self.overload = True  # a real overload, not the tension of a diverged state

    def _input_outputs(self) -> None:
        """The outputs the input moves: ``F_p``, the operating point and ``a`` (``F_h`` and
        ``F_c`` as :meth:`evaluate` left them)."""
        F, self.n_p, self.I_a, self.P_el, self.P_shaft = self._operating_point(self.u_v, self.v)
        self.F_p = self._eta * F
        m, F_b = (self._m1, self._F_b1) if self.t >= self._t_pay else (self._m0, self._F_b0)
        self.a = (self.F_p + self.F_h + self.F_c + F_b) / m

    def overload_message(self) -> str:
        """What broke, where and when: the tension against ``F_break``."""
        where = (self._dyn.where_max() if self._dyn is not None
                 else "at the stern (the tow point)")
        return (f"tether overload at t = {self.t:.6g} s: the tension {where}, "
                f"{self.T_max:.6g} N, exceeds F_break = {self.params.F_break:g} N (ROV at "
                f"depth {-self.y:.4g} m)")

    def advance(self, t: float, H: float) -> None:
        """Integrate from ``t`` to ``t + H`` (s) with ``u`` held, by RK4 sub-steps.

        The sub-step count is ``ceil(H / dt_int)``; time-switched uncertainties act from
        the first sub-step that starts at or after their time.
        """
        n = max(1, math.ceil(H / self._dt - 1e-9))
        h = H / n
        if self._damp0 is not None:
            self._advance_damped(t, n, h)
            self._end_step(t, H)
            return
        y, v = self.y, self.v
        f = self._accel
        if self._dyn is not None:
            f = self._accel_dynamic
            if t >= self._t_cur:
                self._dyn.set_flow(self.params.U_after)
            F_start = self._dyn.F_c
            self._F_step = 0.5 * (F_start + self._dyn.advance(H, -y, v))
        for j in range(n):
            y, v = _rk4(f, y, v, t + j * h, h)
        self.y = y
        self.v = self.w = v
        self._end_step(t, H)

    def _advance_damped(self, t: float, n: int, h: float) -> None:
        """``n`` RK4 sub-steps of ``h`` (s) from ``t`` of ``(y, v, w)``, the damped tether's
        speed terms on the lagged speed ``w`` (on ``v`` for a flow without a lag)."""
        y, v, w = self.y, self.v, self.w
        f = self._accel_lagged
        for j in range(n):
            ts = t + j * h
            r = self._rate1 if ts >= self._t_cur else self._rate0
            if r == 0.0:  # this flow's line shows no lag: w is v
                y, v = _rk4(self._accel_damped, y, v, ts, h)
                w = v
                continue
            k1v, k1w = f(y, v, w, ts), r * (v - w)
            v2, w2 = v + 0.5 * h * k1v, w + 0.5 * h * k1w
            k2v, k2w = f(y + 0.5 * h * v, v2, w2, ts), r * (v2 - w2)
            v3, w3 = v + 0.5 * h * k2v, w + 0.5 * h * k2w
            k3v, k3w = f(y + 0.5 * h * v2, v3, w3, ts), r * (v3 - w3)
            v4, w4 = v + h * k3v, w + h * k3w
            k4v, k4w = f(y + h * v3, v4, w4, ts), r * (v4 - w4)
            y += h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
            v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
            w += h / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w)
        self.y, self.v, self.w = y, v, w

    def _end_step(self, t: float, H: float) -> None:
        """The step's time, outputs and energy once the state is at ``t + H``."""
        self.t = t + H
        P_start = self.P_el
        self.evaluate()
        self.E_el += 0.5 * H * (P_start + self.P_el)

    def divergence(self) -> str | None:
        """Why the state is not physical (non-finite, or absurd depth or speed), else None.

        A numerical blow-up (e.g. a mass of 1e-12 kg, an unstable sub-step) reaches such
        states long before anything else notices; the depth bound is ten tether lengths.
        """
        y, v, a = self.y, self.v, self.a
        if not (math.isfinite(y) and math.isfinite(v) and math.isfinite(a)):
            why = "non-finite state"
        elif abs(y) > 10.0 * self.params.L_c:
            why = f"|y| beyond 10 L_c = {10.0 * self.params.L_c:g} m"
        elif abs(v) > SPEED_LIMIT:
            why = f"|v| beyond {SPEED_LIMIT:g} m/s"
        else:
            return None
        return (f"the plant's state diverged at t = {self.t:.6g} s ({why}: y = {y:.6g} m, "
                f"v = {v:.6g} m/s, a = {a:.6g} m/s2): the integration is unstable; check m = "
                f"{self.params.m:g} kg, m_payload and dt_int = {self.params.dt_int:g} s")

    def thruster_force(self, u: float, v: float = 0.0) -> float:
        """Thrust ``eta_T F_p(v, u_v(u))`` (N) at control ``u`` (1) and speed ``v`` (m/s)."""
        return self._eta * self._thrust(self._drive(u), v)

    def control_for(self, F: float, v: float = 0.0) -> float:
        """The control ``u`` (1, unlimited) whose thrust at speed ``v`` (m/s) is ``F`` (N):
        the inverse of :meth:`thruster_force`."""
        th = Thruster(self.params.propulsion(), rho=self.params.rho)
        return self._drive.inverse(th.control_for(F / self._eta, v))

    def thrust_follows(self, u: float, v: float) -> bool:
        """Whether the thrust at control ``u`` (1) and speed ``v`` (m/s) has the command's
        sign (False inside the dead zone, and where the flow along the thrust overruns the
        propeller: the linear open-water curves' advance ratio beyond zero thrust)."""
        return self._thrust(self._drive(u), v) * u > 0.0

    def dydu(self, u: float, v: float, du: float = 1e-6) -> float:
        """d y''/d u (m/s^2 per unit of u) of the nominal plant at ``(u, v)``, through the
        driver: central, one-sided at u = +-1 (beyond, the driver clamps u: a difference
        across the clamp would halve the slope, doubling alpha_2 there)."""
        drive, thrust = self._drive, self._thrust
        a, b = max(u - du, -1.0), min(u + du, 1.0)
        return self._eta * (thrust(drive(b), v) - thrust(drive(a), v)) / ((b - a) * self._m0)
