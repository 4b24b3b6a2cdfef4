"""Steady-state propulsion device: DC motor, gearbox and propeller (paper section 4.6.1).

The motor is driven at ``U = k_u u``. At steady state the electrical and mechanical
balances of a DC motor with armature resistance ``R_a``, back-EMF constant ``k_e``
(= torque constant), viscous loss ``b_m`` of the liquid-filled motor and a seal friction
torque ``tau_f`` hold against the propeller torque through a gearbox of ratio ``N_g``::

    k_e (U - k_e w_m) / R_a = b_m w_m + tau_f + Q / N_g,    w_m = 2 pi N_g n

The propeller follows linear fits of its thrust and torque coefficients in the advance
ratio ``J = V_a / (n D)`` (Fossen's bilinear thruster model): with ``s = sign(U)``,
``m = |n|`` and the advance speed along the thrust direction ``V' = s v``::

    T = s rho D^4 (K_T0 m^2 - K_T1 V' m / D)
    Q =   rho D^5 (K_Q0 m^2 - K_Q1 V' m / D)

and separate (weaker) coefficients in reverse. The balance is a quadratic in ``m`` with
one positive root, so the steady state has a closed form: no iteration in the step.
Every constant, its unit and the origin of its value are in docs/model.md.

The same steady state gives the operating point (:meth:`Thruster.operating_point`): the
propeller speed ``n``, the armature current ``I_a = (U - k_e w_m) / R_a``, the
electrical power ``P_el = U I_a`` and the shaft power ``P_shaft = 2 pi n Q``. Inside the
dead zone the motor stands still and draws its stall current ``U / R_a``.

What the control ``u`` asks of the motor is the driver's business (:class:`Drive`): the
plain voltage drive sets ``U = k_u u``; the thrust-linearised drive (what an ESC's thrust
scaling does, e.g. ArduPilot's ``MOT_THST_EXPO``) reads ``u`` as a thrust request,
``F = F_side ((1 - e) |u| + e u^2) sign(u)`` with ``F_side`` the thruster's static thrust
at full command that way, and sets the voltage whose static thrust at rest is that
(:meth:`Thruster.control_for` at ``v = 0``). At ``e = 0`` the request is linear in ``u``;
at ``e = 1`` it is quadratic, like the voltage drive's thrust. In motion the thrust
differs from the request as the inflow makes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from paramspec import param, validate

__all__ = ["DRIVES", "Drive", "OperatingPoint", "PropulsionParameters", "Thruster"]


@dataclass(frozen=True)
class PropulsionParameters:
    """Constants of the thruster (fitted to Table-1's thrust range with bounds on its operating
    point: :mod:`cosim.study.thruster_fit`, docs/model.md)."""

    k_u: float = param(310.0, "V", "driver gain: motor voltage per unit control", gt=0.0)
    R_a: float = param(51.067, "Ohm", "armature resistance", gt=0.0)
    k_e: float = param(1.6835, "V.s/rad", "back-EMF constant (= torque constant)", gt=0.0)
    b_m: float = param(5.1583e-4, "N.m.s/rad", "viscous loss of the liquid-filled motor", ge=0.0)
    tau_f: float = param(0.028091, "N.m", "seal friction torque (dead zone)", ge=0.0)
    N_g: float = param(2.2996, "1", "gear ratio, motor speed / propeller speed", gt=0.0)
    D_p: float = param(0.30726, "m", "propeller diameter", gt=0.0)
    K_T0: float = param(0.42952, "1", "thrust coefficient at J = 0, ahead", gt=0.0)
    K_T1: float = param(0.70714, "1", "thrust coefficient slope -dK_T/dJ, ahead", ge=0.0)
    K_Q0: float = param(0.068086, "1", "torque coefficient at J = 0, ahead", gt=0.0)
    K_Q1: float = param(0.05696, "1", "torque coefficient slope -dK_Q/dJ, ahead", ge=0.0)
    K_T0r: float = param(0.29227, "1", "thrust coefficient at J = 0, astern", gt=0.0)
    K_T1r: float = param(0.50028, "1", "thrust coefficient slope, astern", ge=0.0)
    K_Q0r: float = param(0.080388, "1", "torque coefficient at J = 0, astern", gt=0.0)
    K_Q1r: float = param(0.030961, "1", "torque coefficient slope, astern", ge=0.0)

    def validate(self) -> None:
        """Raise :class:`paramspec.ParameterError` naming the first invalid constant."""
        validate(self)


class OperatingPoint(NamedTuple):
    """The thruster's steady state at one control and speed.

    Attributes
    ----------
    F : float
        Thrust (N, positive up), before the efficiency ``eta_T`` of the plant.
    n_p : float
        Propeller speed (1/s, revolutions per second; its sign is the thrust's).
    I_a : float
        Armature current (A; its sign is the voltage's).
    P_el : float
        Electrical power drawn by the motor, ``U I_a`` (W, >= 0).
    P_shaft : float
        Mechanical power at the propeller shaft, ``2 pi n Q`` (W).
    """

    F: float
    n_p: float
    I_a: float
    P_el: float
    P_shaft: float


class Thruster:
    """Steady-state thrust ``F_p(v, u)`` (N) of one vertical thruster.

    Parameters
    ----------
    params : PropulsionParameters
        Motor, gearbox and propeller constants.
    rho : float
        Water density (kg/m^3).
    """

    __slots__ = ("_ahead", "_astern", "_c_u", "_c_w", "_k_e", "_k_u", "_n_g", "_r_a", "_tau_r")

    def __init__(self, params: PropulsionParameters | None = None, rho: float = 1025.0) -> None:
        p = params if params is not None else PropulsionParameters()
        p.validate()
        self._k_u = p.k_u
        self._k_e, self._r_a, self._n_g = p.k_e, p.R_a, p.N_g
        self._c_u = p.k_e / p.R_a  # stall torque per volt (N m/V)
        self._tau_r = p.tau_f
        # Motor-side damping per unit of propeller speed n (rev/s): electrical + viscous.
        self._c_w = (p.k_e * p.k_e / p.R_a + p.b_m) * 2.0 * math.pi * p.N_g
        d = p.D_p
        self._ahead = self._side(rho, d, p.N_g, p.K_T0, p.K_T1, p.K_Q0, p.K_Q1)
        self._astern = self._side(rho, d, p.N_g, p.K_T0r, p.K_T1r, p.K_Q0r, p.K_Q1r)

    @staticmethod
    def _side(rho, d, n_g, kt0, kt1, kq0, kq1) -> tuple[float, float, float, float]:
        # (torque n^2 term at the motor, torque n V' term at the motor, thrust n^2, thrust n V')
        return (
            rho * d**5 * kq0 / n_g,
            rho * d**4 * kq1 / n_g,
            rho * d**4 * kt0,
            rho * d**3 * kt1,
        )

    def force(self, u: float, v: float) -> float:
        """Thrust (N, positive up) at control ``u`` (1) and vertical speed ``v`` (m/s)."""
        if u > 0.0:
            s, coef = 1.0, self._ahead
        elif u < 0.0:
            s, coef = -1.0, self._astern
        else:
            return 0.0
        drive = self._c_u * self._k_u * s * u - self._tau_r
        if drive <= 0.0:
            return 0.0  # inside the dead zone: friction holds the motor
        a, b_v, t_nn, t_nv = coef
        vp = s * v
        b = self._c_w - b_v * vp
        # Positive root of a m^2 + b m - drive = 0, in the form that stays accurate
        # when b > 0 and a*drive is small.
        disc = math.sqrt(b * b + 4.0 * a * drive)
        m = 2.0 * drive / (b + disc) if b > 0.0 else (disc - b) / (2.0 * a)
        return s * (t_nn * m * m - t_nv * vp * m)

    def operating_point(self, u: float, v: float) -> OperatingPoint:
        """The steady state at control ``u`` (1) and vertical speed ``v`` (m/s).

        Its thrust is :meth:`force`'s, to the last bit (the same expressions; ``force``
        keeps its own copy: the RK4 stages call it four times a step).
        """
        U = self._k_u * u
        if u > 0.0:
            s, coef = 1.0, self._ahead
        elif u < 0.0:
            s, coef = -1.0, self._astern
        else:
            return OperatingPoint(0.0, 0.0, 0.0, 0.0, 0.0)
        drive = self._c_u * self._k_u * s * u - self._tau_r
        if drive <= 0.0:  # friction holds the motor: stall current, no thrust, no shaft work
            return OperatingPoint(0.0, 0.0, U / self._r_a, U * U / self._r_a, 0.0)
        a, b_v, t_nn, t_nv = coef
        vp = s * v
        b = self._c_w - b_v * vp
        disc = math.sqrt(b * b + 4.0 * a * drive)
        m = 2.0 * drive / (b + disc) if b > 0.0 else (disc - b) / (2.0 * a)
        w_m = 2.0 * math.pi * self._n_g * m  # motor speed (rad/s), along U
        I_a = (U - s * self._k_e * w_m) / self._r_a
        # Propeller torque at the motor (N m, along U) times the motor speed.
        P_shaft = (a * m * m - b_v * vp * m) * w_m
        return OperatingPoint(s * (t_nn * m * m - t_nv * vp * m), s * m, I_a, U * I_a, P_shaft)

    def control_for(self, F: float, v: float) -> float:
        """Control ``u`` (1, unlimited) whose steady thrust at speed ``v`` (m/s) is ``F`` (N).

        The inverse of :meth:`force` in closed form: the propeller speed from the thrust
        quadratic, then the motor drive it needs. ``F = 0`` gives ``u = 0``; ``|u|`` may
        exceed 1 when ``F`` is beyond the thruster's range.
        """
        if F == 0.0:
            return 0.0
        s, coef = (1.0, self._ahead) if F > 0.0 else (-1.0, self._astern)
        a, b_v, t_nn, t_nv = coef
        vp = s * v
        c = t_nv * vp
        m = (c + math.sqrt(c * c + 4.0 * t_nn * s * F)) / (2.0 * t_nn)
        drive = max(a * m * m + (self._c_w - b_v * vp) * m, 0.0)
        return s * (drive + self._tau_r) / (self._c_u * self._k_u)

    def dforce_du(self, u: float, v: float, du: float = 1e-6) -> float:
        """dF_p/du (N per unit of u) by central difference."""
        return (self.force(u + du, v) - self.force(u - du, v)) / (2.0 * du)


#: The drives by their FMU parameter value: 0 = voltage, 1 = thrust-linearised.
DRIVES = {0: "voltage", 1: "thrust-linearised"}


class Drive:
    """The motor driver: control ``u`` (1) to the voltage command ``u_v = U / k_u`` (1).

    Parameters
    ----------
    thruster : Thruster
        The thruster it drives (its static thrust map sets the thrust-linearised drive).
    kind : int
        0, the voltage drive (``u_v = u``); 1, the thrust-linearised drive (``u`` asks for
        a thrust: see the module's docstring).
    expo : float
        The thrust-linearised drive's exponent ``e`` in [0, 1] (1).
    """

    __slots__ = ("_down", "_expo", "_force", "_inverse", "_up", "kind")

    def __init__(self, thruster: Thruster, kind: int = 1, expo: float = 0.0) -> None:
        if kind not in DRIVES:
            raise ValueError(f"drive {kind!r} is not one of {sorted(DRIVES)}")
        self.kind = kind
        self._expo = float(expo)
        self._up, self._down = thruster.force(1.0, 0.0), -thruster.force(-1.0, 0.0)
        self._force, self._inverse = thruster.force, thruster.control_for

    def thrust_request(self, u: float) -> float:
        """The static thrust ``u`` asks for (N, positive up): the thrust-linearised
        drive's map; the voltage drive's would need the thruster (not used)."""
        a, e = abs(u), self._expo
        side = self._up if u > 0.0 else self._down
        return math.copysign(side * ((1.0 - e) * a + e * a * a), u)

    def __call__(self, u: float) -> float:
        """The voltage command ``u_v`` (1, in [-1, 1]) for control ``u`` (1, in [-1, 1])."""
        if self.kind == 0 or u == 0.0:
            return u
        return min(max(self._inverse(self.thrust_request(u), 0.0), -1.0), 1.0)

    def inverse(self, u_v: float) -> float:
        """The control ``u`` (1, unlimited) whose voltage command is ``u_v`` (1, may
        exceed 1): the inverse of :meth:`__call__`."""
        if self.kind == 0 or u_v == 0.0:
            return u_v
        F = self._force(u_v, 0.0)
        if F == 0.0:  # inside the dead zone: the smallest request
            return 0.0
        e = self._expo
        r = abs(F) / (self._up if F > 0.0 else self._down)  # (1 - e) a + e a^2 = r
        a = r if e == 0.0 else ((e - 1.0) + math.sqrt((1.0 - e) ** 2 + 4.0 * e * r)) / (2.0 * e)
        return math.copysign(a, F)
