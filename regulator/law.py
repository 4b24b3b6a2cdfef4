"""The discrete control law of local-functional minimisation with conditional integration.

Continuous law (the paper's eq. 18, integrated twice from the differential law (16)
``u'' + h u' = sigma k (e'' + (2/T_r) e' + e/T_r^2)``; the OCR copy of (20) shows
``k/T_r`` and ``sigma k/T_r``, both missing a factor: differentiate twice to check)::

    u     = sigma k (e + (2/T_r) e_i) + chi_i
    e_i   = integral of e dt + e_i0
    chi_i = integral of chi dt + chi_i0
    chi   = (sigma k / T_r^2) e_i - h u

Discrete form, explicit Euler at ``T_delta`` with conditional integration (eqs. 19, 20):
while ``u_hat`` lies outside ``[u_min, u_max]`` the integrators ``e_i`` and ``chi_i``
hold their values. The law reads nothing but the task ``y_g`` and the measurement ``y``:
no derivative of ``y`` and no model of the plant.

Option ``exit_prediction`` (default off; docs/overshoot.md): a saturated transient is left
early, when the error has come within ``T_r`` times its mean rate of the task, and the
integrators are re-initialised there (bumplessly, ``u_hat = u``) so the loop resumes on
the reference model's first-order tail ``e(t) = e_x exp(-(t - t_x)/T_r)`` instead of
braking too late. It reads nothing more than ``y_g`` and ``y``: the rate is the mean
slope of the error samples over the last ``T_w`` seconds, used once per transient, and
the effort that will hold the vehicle afterwards is guessed from the law's own past
output (its mean over the unsaturated time, minus a margin ``du_exit`` against the
direction of motion).

The per-step path uses only Python floats: it runs 1000 times per simulated second.
"""

from __future__ import annotations

from dataclasses import dataclass

from paramspec import ParameterError, check_limits, param, validate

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
    exit_prediction: bool = param(
        False, "1", "leave saturated transients early and re-initialise the integrators "
        "onto the reference model's tail (removes the overshoot; off = the paper's law)")
    T_w: float = param(0.5, "s", "window of the mean error rate used by exit_prediction",
                       gt=0.0, le=60.0)
    T_f: float = param(2.0, "s", "time constant of the held-effort mean used by "
                       "exit_prediction", gt=0.0)
    du_exit: float = param(0.3, "1", "margin of the held-effort guess against the "
                           "direction of motion, exit_prediction", ge=0.0, le=2.0)

    def validate(self) -> None:
        """Raise :class:`paramspec.ParameterError` naming the first invalid parameter."""
        validate(self)
        check_limits(self)
        if round(self.T_w / self.T_delta) < 2:
            raise ParameterError("T_w", self.T_w, f"[2 T_delta = {2 * self.T_delta:g}, 60]", "s")


class LfmRegulator:
    """One instance of the discrete law.

    The state is the pair of integrators ``(e_i, chi_i)`` at the current sample (plus,
    with ``exit_prediction``, the recent error samples and the held-effort mean).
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
    u_hold : float
        Mean of ``u`` over the unsaturated time, time constant ``T_f`` (1); updated only
        with ``exit_prediction``.
    exits : int
        Number of predicted exits from saturation so far.
    """

    #: Arguments of :meth:`evaluate`, in order (m, and m/s, m/s^2 for the rates).
    INPUTS = ("y_g", "y")

    __slots__ = (
        "_a_e", "_a_i", "_c_chi", "_dt", "_exiting", "_h", "_half", "_hi", "_lo",
        "_predict", "_ring", "_ring_pos", "_run", "_state_chi", "_state_e", "_sum_new",
        "_sum_old", "_toward", "_w_f", "chi_i", "e", "e_i", "exits", "params", "saturated",
        "u", "u_hat", "u_hold",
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
        self._predict = bool(p.exit_prediction)
        self._half = max(1, round(p.T_w / p.T_delta) // 2)
        self._w_f = min(1.0, p.T_delta / p.T_f)
        self.reset()

    def reset(self) -> None:
        """Return the integrators to ``(e_i0, chi_i0)`` and clear the outputs."""
        self._state_e = float(self.params.e_i0)
        self._state_chi = float(self.params.chi_i0)
        self._ring = [0.0] * (2 * self._half)
        self._ring_pos = 0
        self._sum_old = self._sum_new = 0.0
        self._run = 0
        self._toward = False
        self._exiting = False
        self.u_hold = 0.0
        self.exits = 0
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
        chi_i = self._state_chi
        u_hat = self._a_e * e + self._a_i * e_i + chi_i
        if u_hat > self._hi:
            u, s = self._hi, True
        elif u_hat < self._lo:
            u, s = self._lo, True
        else:
            u, s = u_hat, False
        if self._predict:
            self._exiting = False
            # Saturated towards the task (pushing y towards y_g), as in a step transient.
            self._toward = s and (u > 0.0) == (self._a_e * e > 0.0)
            if self._toward and self._run >= 2 * self._half:
                exit_state = self._exit_state(e, u)
                if exit_state is not None:
                    # advance() integrates from these re-initialised values (self.e_i,
                    # self.chi_i), since the sample is no longer saturated.
                    self._exiting = True
                    e_i, chi_i = exit_state
                    u_hat, s = u, False
        self.e, self.e_i, self.chi_i = e, e_i, chi_i
        self.u_hat, self.u, self.saturated = u_hat, u, s
        return u

    def _exit_state(self, e: float, u: float) -> tuple[float, float] | None:
        """Re-initialised ``(e_i, chi_i)`` if the transient should leave saturation now.

        The mean error rate over the window is the difference of the means of its two
        halves over the time between their centres. Leaving when ``e + T_r de/dt`` changes
        sign puts the loop on the reference model's tail ``e' = -e/T_r`` at the current
        speed; ``e_i`` is set so that the law's sliding variable
        ``e' + (2/T_r) e + e_i/T_r^2 = h u/k`` holds for that speed and for the held
        effort, ``chi_i`` so that ``u_hat`` equals the present ``u``.
        """
        p = self.params
        half = self._half
        rate = (self._sum_new - self._sum_old) / (half * half * self._dt)
        if (e + p.T_r * rate) * e > 0.0:
            return None
        u_hold = min(max(self.u_hold, self._lo), self._hi) - p.du_exit * (1.0 if u > 0 else -1.0)
        e_i = p.T_r * p.T_r * (self._h * u_hold / (p.sigma * p.k) - rate - 2.0 * e / p.T_r)
        chi_i = u - self._a_e * e - self._a_i * e_i
        return e_i, chi_i

    def advance(self) -> None:
        """Advance the integrators by one period using the last :meth:`evaluate`.

        While saturated both integrators hold (integration by condition).
        """
        if self._predict:
            self._record()
        if not self.saturated:
            dt = self._dt
            chi = self._c_chi * self.e_i - self._h * self.u
            self._state_e = self.e_i + self.e * dt
            self._state_chi = self.chi_i + chi * dt

    def _record(self) -> None:
        """Bookkeeping of exit_prediction: error window, saturated run, held effort."""
        ring, pos, half = self._ring, self._ring_pos, self._half
        # The ring holds the last 2*half errors; the sample half places back crosses
        # from the newer half of the window to the older one.
        middle = ring[pos - half]
        self._sum_old += middle - ring[pos]
        self._sum_new += self.e - middle
        ring[pos] = self.e
        self._ring_pos = (pos + 1) % len(ring)
        if self._exiting:
            self.exits += 1
            self._run = 0
        else:
            self._run = self._run + 1 if self._toward else 0
        if not self.saturated:
            self.u_hold += self._w_f * (self.u - self.u_hold)

    def step(self, y_g: float, y: float) -> float:
        """One period of the law: evaluate the outputs, then advance the integrators.

        Returns the limited control signal ``u`` (1) to hold over the next period.
        """
        u = self.evaluate(y_g, y)
        self.advance()
        return u
