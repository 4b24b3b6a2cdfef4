"""Baseline: the classical inverse-dynamics controller of the paper (section 4.3, u_opt).

The reference model gives the desired acceleration (the paper's eq. 15)::

    y_d'' = y_g'' + (2/T_r)(y_g' - y') + (y_g - y)/T_r^2

and the controller inverts its own copy of the plant model (21) for the control that
produces it, at the measured depth ``y`` and the measured speed ``y'``::

    F_p(y', u) = (m y_d'' - F_h(y') - F_c(y) - F_b) / eta_T,    u = clamp(F_p^-1, u_min, u_max)

through the driver (``F_p^-1`` inverts the thruster for the voltage command, then the
drive's map for ``u``).

It needs what the LFM law does without: ``y'`` and the model. Its model is the nominal
plant (:class:`plant.rov.RovParameters` defaults) unless its parameters say otherwise;
with an exact model and no saturation the loop follows the reference model exactly,
and any model error shows as a tracking error (there is no integral action). The
thruster is inverted in closed form (:meth:`plant.propulsion.Thruster.control_for`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from paramspec import check_limits, param, validate
from plant.rov import RovParameters, tether_table

__all__ = ["InverseDynamics", "InverseParameters"]


@dataclass(frozen=True)
class InverseParameters:
    """Reference model, limits and the controller's own model of the plant."""

    T_r: float = param(2.0, "s", "time constant of the reference model", gt=0.0)
    T_delta: float = param(0.001, "s", "control period", gt=0.0)
    u_min: float = param(-1.0, "1", "lower limit of the control signal")
    u_max: float = param(1.0, "1", "upper limit of the control signal")
    m: float = param(100.0, "kg", "model: ROV mass including added mass", gt=0.0)
    eta_T: float = param(1.0, "1", "model: thrust efficiency factor", gt=0.0, le=2.0)
    L_c: float = param(50.0, "m", "model: released tether length", gt=0.0)
    v_wg: float = param(-1.0, "m/s", "model: water (current) speed over ground")
    F_b: float = param(0.0, "N", "model: net buoyancy beyond the ballast, positive up")
    towed: bool = param(True, "1", "model: the ROV towed and ballasted at 10 m (false: held "
                        "at x_c, no ballast)")
    drive: int = param(1, "1", "model: the motor driver, 0 = voltage, 1 = thrust-linearised",
                       choices=(0, 1))
    thrust_expo: float = param(0.0, "1", "model: exponent of the thrust-linearised drive",
                               ge=0.0, le=1.0)
    trim_thrust: float = param(40.0, "N", "model: the thrust the towed ROV hovers on at 10 m")

    def validate(self) -> None:
        """Raise :class:`paramspec.ParameterError` naming the first invalid parameter."""
        validate(self)
        check_limits(self)
        self.model().validate()

    def model(self) -> RovParameters:
        """The plant parameters the controller believes in."""
        return RovParameters(m=self.m, eta_T=self.eta_T, L_c=self.L_c, v_wg=self.v_wg,
                             F_b=self.F_b, towed=self.towed, drive=self.drive,
                             thrust_expo=self.thrust_expo, trim_thrust=self.trim_thrust)


class InverseDynamics:
    """One instance of the inverse-dynamics controller (no state: u is algebraic).

    Attributes
    ----------
    u, u_hat : float
        Limited and unlimited control signal (1).
    e : float
        Control error ``y_g - y`` (m).
    a_d : float
        Desired acceleration ``y_d''`` (m/s^2).
    saturated : bool
        ``u_hat`` outside ``[u_min, u_max]``.
    """

    #: Arguments of :meth:`evaluate`, in order (m, and m/s, m/s^2 for the rates).
    INPUTS = ("y_g", "y", "v", "y_g_dot", "y_g_ddot")

    __slots__ = ("_F_b", "_c_h", "_drive", "_eta", "_hi", "_inverse", "_lo", "_m", "_tether",
                 "_tr1", "_tr2", "a_d", "e", "params", "saturated", "u", "u_hat")

    def __init__(self, params: InverseParameters | None = None) -> None:
        self.params = p = params if params is not None else InverseParameters()
        p.validate()
        model = p.model()
        thruster, drive = model.thruster()
        self._inverse, self._drive = thruster.control_for, drive.inverse
        self._tether = tether_table(model.tether(model.U_before)).force
        self._c_h = 0.5 * model.rho * model.k_h * model.S
        self._m, self._eta = model.m, model.eta_T
        self._F_b = model.F_b + model.trim_ballast()
        self._tr1, self._tr2 = 2.0 / p.T_r, 1.0 / (p.T_r * p.T_r)
        self._lo, self._hi = float(p.u_min), float(p.u_max)
        self.reset()

    def reset(self) -> None:
        """Clear the outputs."""
        self.evaluate(0.0, 0.0, 0.0)

    def evaluate(self, y_g: float, y: float, v: float, y_g_dot: float = 0.0,
                 y_g_ddot: float = 0.0) -> float:
        """Control for task ``y_g`` (m), its rate (m/s) and acceleration (m/s^2), and the
        measured ``y`` (m) and ``v = y'`` (m/s). Returns the limited ``u`` (1)."""
        e = y_g - y
        a_d = y_g_ddot + self._tr1 * (y_g_dot - v) + self._tr2 * e
        depth = -y
        # Above the surface (a failed run) the tether table has no meaning: no force.
        F_c = self._tether(depth) if depth > 0.0 else 0.0
        F = (self._m * a_d + self._c_h * abs(v) * v - F_c - self._F_b) / self._eta
        # An overflowed force (inputs near 1e200) has no control: NaN, which the FMU
        # refuses, rather than the 0 the thruster's inverse would make of it.
        u_hat = self._drive(self._inverse(F, v)) if math.isfinite(F) else math.nan
        u = min(max(u_hat, self._lo), self._hi) if u_hat == u_hat else math.nan
        self.e, self.a_d, self.u_hat, self.u = e, a_d, u_hat, u
        self.saturated = u != u_hat
        return u

    def advance(self) -> None:
        """Nothing to integrate: kept for the common regulator interface."""
