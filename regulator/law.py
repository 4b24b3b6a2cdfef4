"""The discrete control law of local-functional minimisation with conditional integration.

Continuous law (DESIGN.md section 2, paper eq. 18)::

    u     = sigma k (e + (2/T_r) e_i) + chi_i
    e_i   = integral of e dt + e_i0
    chi_i = integral of chi dt + chi_i0
    chi   = (sigma k / T_r^2) e_i - h u

Discrete form, explicit Euler at ``T_delta`` with conditional integration (eqs. 19, 20):
while ``u_hat`` lies outside ``[u_min, u_max]`` the integrators ``e_i`` and ``chi_i``
hold their values. The law reads nothing but the task ``y_g`` and the measurement ``y``:
no derivative of ``y`` and no model of the plant.

The per-step path uses only Python floats: it runs 1000 times per simulated second.
"""

from __future__ import annotations

from dataclasses import dataclass

from paramspec import ParameterError, param, validate

__all__ = ["LfmParameters", "LfmRegulator"]


@dataclass(frozen=True)
class LfmParameters:
    """Parameters of the law; defaults are the paper's (section 4.6.2)."""

    k: float = param(24.8, "1/m", "gain of the control-function contour", gt=0.0)
    h: float = param(21.2, "1/s", "damping of the second-order gradient search", ge=0.0)
    T_r: float = param(2.0, "s", "time constant of the reference model", gt=0.0)
    sigma: float = param(1.0, "1", "rule of signs, sign(d y''/d u)", choices=(-1.0, 1.0))
    T_delta: float = param(0.001, "s", "control (quantisation) period", gt=0.0)
    u_min: float = param(-1.0, "1", "lower limit of the control signal")
    u_max: float = param(1.0, "1", "upper limit of the control signal")
    e_i0: float = param(0.0, "m.s", "initial value C1 of the error integral")
    chi_i0: float = param(0.0, "1", "initial value C2 of the chi integral")

    def validate(self) -> None:
        """Raise :class:`paramspec.ParameterError` naming the first invalid parameter."""
        validate(self)
        if not self.u_min < self.u_max:
            raise ParameterError("u_min", self.u_min, f"(-inf, u_max = {self.u_max:g})")


class LfmRegulator:
    """One instance of the discrete law.

    The state is the pair of integrators ``(e_i, chi_i)`` at the current sample.
    :meth:`evaluate` computes the outputs of a sample from the inputs without touching
    the state; :meth:`step` evaluates and then advances the integrators by one period.

    Attributes
    ----------
    u : float
        Limited control signal of the last evaluation (1).
    u_hat : float
        Unlimited control signal (1).
    e : float
        Control error ``y_g - y`` (m).
    e_i : float
        Error integral used by the last evaluation, before its update (m s).
    chi_i : float
        Chi integral used by the last evaluation, before its update (1).
    saturated : bool
        Saturation flag ``s``: ``u_hat`` outside ``[u_min, u_max]``.
    """

    __slots__ = (
        "_a_e", "_a_i", "_c_chi", "_dt", "_h", "_hi", "_lo", "_state_chi", "_state_e",
        "chi_i", "e", "e_i", "params", "saturated", "u", "u_hat",
    )

    def __init__(self, params: LfmParameters | None = None) -> None:
        self.params = params if params is not None else LfmParameters()
        self.params.validate()
        p = self.params
        # Precomputed products keep the per-step path to a handful of float operations.
        self._a_e = p.sigma * p.k
        self._a_i = p.sigma * p.k * 2.0 / p.T_r
        self._c_chi = p.sigma * p.k / (p.T_r * p.T_r)
        self._h = float(p.h)
        self._dt = float(p.T_delta)
        self._lo = float(p.u_min)
        self._hi = float(p.u_max)
        self.reset()

    def reset(self) -> None:
        """Return the integrators to ``(e_i0, chi_i0)`` and clear the outputs."""
        self._state_e = float(self.params.e_i0)
        self._state_chi = float(self.params.chi_i0)
        self.evaluate(0.0, 0.0)

    @property
    def state(self) -> tuple[float, float]:
        """Integrator state ``(e_i, chi_i)`` at the current sample (m s, 1)."""
        return self._state_e, self._state_chi

    @state.setter
    def state(self, value: tuple[float, float]) -> None:
        self._state_e, self._state_chi = float(value[0]), float(value[1])

    def evaluate(self, y_g: float, y: float) -> float:
        """Outputs of the current sample for task ``y_g`` (m) and measurement ``y`` (m).

        Returns the limited control signal ``u``; every output is also left on the
        instance. The integrator state is not changed.
        """
        e = y_g - y
        e_i = self._state_e
        u_hat = self._a_e * e + self._a_i * e_i + self._state_chi
        if u_hat > self._hi:
            u, s = self._hi, True
        elif u_hat < self._lo:
            u, s = self._lo, True
        else:
            u, s = u_hat, False
        self.e, self.e_i, self.chi_i = e, e_i, self._state_chi
        self.u_hat, self.u, self.saturated = u_hat, u, s
        return u

    def advance(self) -> None:
        """Advance the integrators by one period using the last :meth:`evaluate`.

        While saturated both integrators hold (integration by condition).
        """
        if not self.saturated:
            dt = self._dt
            chi = self._c_chi * self.e_i - self._h * self.u
            self._state_e = self.e_i + self.e * dt
            self._state_chi = self.chi_i + chi * dt

    def step(self, y_g: float, y: float) -> float:
        """One period of the law: evaluate the outputs, then advance the integrators.

        Returns the limited control signal ``u`` (1) to hold over the next period.
        """
        u = self.evaluate(y_g, y)
        self.advance()
        return u
