"""Baseline: PID regulator with the LFM law's limits and conditional-integration anti-windup.

Discrete form at ``T_delta`` (explicit Euler, like the LFM law)::

    e     = y_g - y
    d     = (y - y_f) / T_f                    filtered derivative of the measurement
    u_hat = K_p e + K_i e_i - K_d d            derivative on y: no kick on task steps
    u     = clamp(u_hat, u_min, u_max)
    e_i  += e T_delta        unless u_hat is outside [u_min, u_max] (held, as in the LFM law)
    y_f  += d T_delta                          first-order filter, time constant T_f

Tuning rule (:func:`tune_pid`): pole placement on the double integrator ``y'' = b u``,
all three closed-loop poles at ``-1/T_c``, and the derivative filter ``T_f = T_d / N``
with ``T_d = K_d/K_p``. The nominal ROV, towed and ballasted, hovers at 10 m with
``u = 0``, where its thrust curve is flat (a motor's thrust grows as the square of its
voltage), so ``b`` is the mean control effectiveness over the full command at rest,
``(F_p(1, 0) - F_p(-1, 0)) / (2 m) = 1.655 m/s^2``, not the slope at hover. The defaults
are that rule with ``T_c = T_r/2 = 1 s`` (a triple pole twice as fast as the LFM
reference model's double pole) and ``N = 10``; ``tests/test_baselines.py`` recomputes
them from the plant model.
"""

from __future__ import annotations

from dataclasses import dataclass

from paramspec import ParameterError, check_limits, param, validate

__all__ = ["PidParameters", "PidRegulator", "tune_pid"]


def tune_pid(b: float, T_c: float, N: float = 10.0) -> dict[str, float]:
    """Gains placing the closed-loop poles of ``y'' = b u`` at ``(s + 1/T_c)^3``.

    Parameters
    ----------
    b : float
        Control effectiveness ``d y''/d u`` at the operating point (m/s^2).
    T_c : float
        Closed-loop time constant (s).
    N : float
        Derivative filter ratio: ``T_f = (K_d/K_p) / N``.

    Returns
    -------
    dict
        ``K_p`` (1/m), ``K_i`` (1/(m s)), ``K_d`` (s/m), ``T_f`` (s).
    """
    for name, x in (("b", b), ("T_c", T_c), ("N", N)):
        if not x > 0:
            raise ParameterError(name, x, "(0, inf)", kind="tune_pid argument")
    w = 1.0 / T_c
    K_p, K_i, K_d = 3.0 * w * w / b, w ** 3 / b, 3.0 * w / b
    return {"K_p": K_p, "K_i": K_i, "K_d": K_d, "T_f": K_d / K_p / N}


@dataclass(frozen=True)
class PidParameters:
    """Gains and limits; defaults are :func:`tune_pid` for the nominal ROV at 10 m."""

    K_p: float = param(1.813, "1/m", "proportional gain", ge=0.0)
    K_i: float = param(0.6042, "1/(m.s)", "integral gain", ge=0.0)
    K_d: float = param(1.813, "s/m", "derivative gain, on the measurement", ge=0.0)
    T_f: float = param(0.1, "s", "time constant of the derivative filter", gt=0.0)
    T_delta: float = param(0.001, "s", "control (quantisation) period", gt=0.0)
    u_min: float = param(-1.0, "1", "lower limit of the control signal")
    u_max: float = param(1.0, "1", "upper limit of the control signal")

    def validate(self) -> None:
        """Raise :class:`paramspec.ParameterError` naming the first invalid parameter."""
        validate(self)
        check_limits(self)


class PidRegulator:
    """One instance of the discrete PID law, with the LFM law's evaluate/advance split.

    Attributes
    ----------
    u, u_hat : float
        Limited and unlimited control signal (1).
    e : float
        Control error ``y_g - y`` (m).
    e_i : float
        Error integral used by the last evaluation (m s).
    saturated : bool
        ``u_hat`` outside ``[u_min, u_max]``: the integral holds.
    """

    #: Arguments of :meth:`evaluate`, in order (m, and m/s, m/s^2 for the rates).
    INPUTS = ("y_g", "y")

    __slots__ = ("_dt", "_hi", "_lo", "_primed", "_y", "_y_f", "e", "e_i", "params", "saturated",
                 "u", "u_hat")

    def __init__(self, params: PidParameters | None = None) -> None:
        self.params = params if params is not None else PidParameters()
        self.params.validate()
        self._dt = float(self.params.T_delta)
        self._lo, self._hi = float(self.params.u_min), float(self.params.u_max)
        self.reset()

    def reset(self) -> None:
        """Zero integral; the derivative filter starts at the first measurement."""
        self.e_i = 0.0
        self._y_f = 0.0
        self._primed = False
        self.evaluate(0.0, 0.0)

    def evaluate(self, y_g: float, y: float) -> float:
        """Outputs for task ``y_g`` (m) and measurement ``y`` (m); the state is unchanged."""
        p = self.params
        e = y_g - y
        # Until the first period the filter has no past: it starts at y (no kick at t0).
        d = (y - self._y_f) / p.T_f if self._primed else 0.0
        u_hat = p.K_p * e + p.K_i * self.e_i - p.K_d * d
        u = min(max(u_hat, self._lo), self._hi)
        self.e, self._y, self.u_hat, self.u = e, y, u_hat, u
        self.saturated = u != u_hat
        return u

    def advance(self) -> None:
        """One period: integral (unless saturated) and derivative filter."""
        if not self._primed:
            self._y_f, self._primed = self._y, True
        if not self.saturated:
            self.e_i += self.e * self._dt
        self._y_f += (self._y - self._y_f) * (self._dt / self.params.T_f)

    def step(self, y_g: float, y: float) -> float:
        """Evaluate, then advance; returns ``u`` (1)."""
        u = self.evaluate(y_g, y)
        self.advance()
        return u
