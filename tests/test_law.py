"""The discrete LFM law: hand-computed steps, conditional integration, limit to (16)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from paramspec import ParameterError
from regulator.law import LfmParameters, LfmRegulator


def test_first_steps_by_hand():
    p = LfmParameters(k=2.0, h=3.0, T_r=0.5, T_delta=0.1, u_min=-10.0, u_max=10.0)
    law = LfmRegulator(p)
    # step 0: e = 1, e_i = 0, chi_i = 0 -> u_hat = 2 * (1 + 4 * 0) + 0 = 2
    assert law.step(1.0, 0.0) == pytest.approx(2.0, abs=1e-15)
    assert (law.e, law.e_i, law.chi_i, law.saturated) == (1.0, 0.0, 0.0, False)
    # update: chi = (2 / 0.25) * 0 - 3 * 2 = -6 ; e_i = 0.1 ; chi_i = -0.6
    assert law.state == pytest.approx((0.1, -0.6), abs=1e-15)
    # step 1: e = 0.5 -> u_hat = 2 * (0.5 + 4 * 0.1) - 0.6 = 1.2
    assert law.step(1.0, 0.5) == pytest.approx(1.2, abs=1e-14)
    assert law.e_i == pytest.approx(0.1) and law.chi_i == pytest.approx(-0.6)
    # update: chi = 8 * 0.1 - 3 * 1.2 = -2.8 ; e_i = 0.15 ; chi_i = -0.88
    assert law.state == pytest.approx((0.15, -0.88), abs=1e-14)


def test_sigma_negative_mirrors_the_law():
    a = LfmRegulator(LfmParameters(sigma=1.0))
    b = LfmRegulator(LfmParameters(sigma=-1.0))
    for k in range(500):
        y = 0.01 * math.sin(0.01 * k)
        assert b.step(0.0, y) == pytest.approx(-a.step(0.0, y), abs=1e-12)


def test_saturation_clamps_and_holds_both_integrators():
    law = LfmRegulator(LfmParameters(e_i0=0.3, chi_i0=-0.2))
    u = law.step(-10.0, 0.0)  # e = -10 -> u_hat far below -1
    assert u == -1.0 and law.saturated and law.u_hat < -1.0
    assert law.state == (0.3, -0.2)
    for _ in range(100):
        law.step(5.0, 0.0)
        assert law.saturated and law.u == 1.0
    assert law.state == (0.3, -0.2)  # held, bit for bit
    law.step(0.0, 0.0)  # u_hat = k (2/T_r) 0.3 - 0.2 = 7.24 - 0.2 > 1: still held
    assert law.state == (0.3, -0.2)
    law2 = LfmRegulator(LfmParameters(e_i0=0.0, chi_i0=0.5))
    law2.step(0.01, 0.0)  # u_hat = 0.248 + 0.5, inside: integrates
    assert not law2.saturated
    assert law2.state[0] == pytest.approx(0.01 * 0.001)


def test_outputs_use_integrators_before_update():
    law = LfmRegulator()
    law.step(0.01, 0.0)
    before = law.state
    law.step(0.01, 0.0)
    assert law.e_i == before[0] and law.chi_i == before[1]


def test_reset_restores_initial_conditions():
    law = LfmRegulator(LfmParameters(e_i0=0.1, chi_i0=0.2))
    for _ in range(10):
        law.step(0.001, 0.0)
    law.reset()
    assert law.state == (0.1, 0.2)


@pytest.mark.parametrize("name,value", [
    ("k", 0.0), ("k", -1.0), ("h", -0.1), ("T_r", 0.0), ("T_delta", 0.0), ("sigma", 0.5),
    ("k", math.nan), ("h", math.inf),
])
def test_invalid_parameters_name_themselves(name, value):
    with pytest.raises(ParameterError, match=rf"parameter {name} = .* valid is"):
        LfmRegulator(LfmParameters(**{name: value}))


def test_u_limits_must_be_ordered():
    with pytest.raises(ParameterError, match="u_min"):
        LfmRegulator(LfmParameters(u_min=1.0, u_max=1.0))


def test_discrete_law_reproduces_continuous_law_16():
    """On y'' = b u (a known linear plant), the discrete law converges to law (16).

    Law (16) with the plant gives a linear ODE in (y, y', u, u'). We integrate it with
    scipy at tight tolerance and compare the Euler-discretised law at T_delta = 1e-4 s,
    plant integrated exactly over each period, against it. The error must fall with
    T_delta (first order) and be small.
    """
    import numpy as np
    from scipy.integrate import solve_ivp
    from scipy.linalg import expm

    b, k, h, Tr = 2.0, 5.0, 6.0, 1.0
    yg = lambda t: 0.5 * math.sin(0.7 * t)  # noqa: E731
    yg_dd = lambda t: -0.5 * 0.49 * math.sin(0.7 * t)  # noqa: E731
    yg_d = lambda t: 0.5 * 0.7 * math.cos(0.7 * t)  # noqa: E731

    def rhs(t, x):
        y, yd, u, ud = x
        e, ed = yg(t) - y, yg_d(t) - yd
        ydd = b * u
        udd = -h * ud + k * (yg_dd(t) - ydd + 2 / Tr * ed + e / Tr**2)
        return [yd, ydd, ud, udd]

    # Initial conditions of the discrete law: e_i = chi_i = 0 and y = y_g(0) = 0,
    # so u(0) = k e(0) = 0 and u'(0) = k e'(0) + k (2/T_r) e(0) + chi(0) = k y_g'(0).
    T = 10.0
    ref = solve_ivp(rhs, (0, T), [0.0, 0.0, 0.0, k * yg_d(0.0)], method="DOP853",
                    rtol=1e-12, atol=1e-12, dense_output=True)

    def discrete(dt):
        law = LfmRegulator(LfmParameters(k=k, h=h, T_r=Tr, T_delta=dt, u_min=-1e9, u_max=1e9))
        A = np.array([[0.0, 1.0], [0.0, 0.0]])
        Phi = expm(A * dt)
        gam = np.array([0.5 * dt * dt * b, dt * b])
        x = np.zeros(2)
        n = round(T / dt)
        err = 0.0
        for j in range(n):
            u = law.step(yg(j * dt), x[0])
            x = Phi @ x + gam * u
            err = max(err, abs(x[0] - ref.sol((j + 1) * dt)[0]))
        return err

    e1, e2 = discrete(1e-3), discrete(5e-4)
    assert e2 < 1e-3
    assert 1.6 < e1 / e2 < 2.4  # first-order convergence to the continuous law


# --- exit_prediction (docs/overshoot.md) -------------------------------------------------

def _ramp_run(law: LfmRegulator, speed: float, t_end: float):
    """Feed y_g = 0 and y = -5 + speed t: a vehicle coming up at a constant speed (m/s)."""
    dt = law.params.T_delta
    trace = []
    for j in range(round(t_end / dt)):
        y = -5.0 + speed * j * dt
        law.evaluate(0.0, y)
        trace.append((j * dt, law.e, law.u, law.saturated, law.exits, law.state))
        law.advance()
    return trace


def test_exit_prediction_leaves_saturation_on_the_reference_tail():
    p = LfmParameters(exit_prediction=True)
    law = LfmRegulator(p)
    trace = _ramp_run(law, 0.5, 9.0)
    first = next(i for i, row in enumerate(trace) if not row[3])
    t, e, u, _, _, _ = trace[first]
    # Leaves when e + T_r de/dt reaches 0: e = T_r * 0.5 m/s = 1 m, at t = 8 s.
    assert e == pytest.approx(1.0, abs=1e-3) and t == pytest.approx(8.0, abs=2e-3)
    # Bumpless: u equals the limit it left; the re-initialised state satisfies the law's
    # sliding relation e' + (2/T_r) e + e_i/T_r^2 = h u_hold/k for e' = -0.5 m/s, with
    # u_hold = 0 (never unsaturated before) minus the margin du_exit.
    assert u == 1.0 and trace[first - 1][2] == 1.0
    e_i, chi_i = trace[first + 1][5]  # the state after the exit sample's integration
    e_i_expected = p.T_r ** 2 * (p.h * (0.0 - p.du_exit) / p.k + 0.5 - 2.0 * e / p.T_r)
    assert e_i == pytest.approx(e_i_expected + e * p.T_delta, rel=1e-6)
    # Bumpless by hand: chi_i re-initialised so that u_hat = sigma k (e + (2/T_r) e_i)
    # + chi_i equals u (sigma = +1), then one Euler step of chi = (k/T_r^2) e_i - h u.
    chi_reinit = u - p.k * e - 2.0 * p.k / p.T_r * e_i_expected
    chi_expected = chi_reinit + (p.k / p.T_r ** 2 * e_i_expected - p.h * u) * p.T_delta
    assert chi_i == pytest.approx(chi_expected, rel=1e-9, abs=1e-9)
    assert trace[-1][4] == 1  # one exit per transient


def test_exit_prediction_is_the_paper_law_when_nothing_saturates():
    a = LfmRegulator(LfmParameters())
    b = LfmRegulator(LfmParameters(exit_prediction=True))
    for k in range(5000):
        y = 0.01 * math.sin(0.003 * k)
        assert b.step(0.0, y) == a.step(0.0, y)
    assert a.state == b.state and b.exits == 0


def test_exit_prediction_needs_a_full_window_of_saturation():
    # A short saturated burst (shorter than T_w) is left the paper's way.
    law = LfmRegulator(LfmParameters(exit_prediction=True, T_w=2.0))
    _ramp_run(law, 4.0, 1.2)  # reaches the task within 1.25 s
    assert law.exits == 0


def test_exit_prediction_window_must_hold_two_periods():
    with pytest.raises(ParameterError, match="T_w"):
        LfmRegulator(LfmParameters(exit_prediction=True, T_w=0.001))
    with pytest.raises(ParameterError, match="exit_prediction"):
        LfmRegulator(LfmParameters(exit_prediction=1.0))


def test_the_law_is_its_transfer_function_on_a_driven_run():
    """Unsaturated, the law is linear: from (16), U/E = k (T_r s + 1)^2 / (T_r^2 s (s + h)).
    Driven by e = A sin(w t) (y_g = e, y = 0), its output after the transient (the pole at
    -h decays within 0.3 s; the integrator's pole at 0 leaves a constant) is a sinusoid
    whose gain and phase are those of (a) the discrete law's transfer function, worked
    out by hand from the difference equations below with z = exp(j w T_delta), to the
    least-squares fit's precision, and (b) the continuous one, to within the explicit Euler step's
    error: the pole -h lands at ln(1 - h T_delta)/T_delta, h T_delta / 2 = 1.1 % off.

        e_i+ = e_i + T e,  chi_i+ = chi_i + T (k e_i / T_r^2 - h u),
        u = k e + (2 k / T_r) e_i + chi_i
        => U/E = (k + 2 k T / (T_r (z-1)) + k T^2 / (T_r^2 (z-1)^2)) / (1 + h T / (z-1))
    """
    p = LfmParameters()
    k, h, T_r, T = p.k, p.h, p.T_r, p.T_delta
    A, w = 1e-3, 1.0  # |u| stays below 0.01: far from the limits
    law = LfmRegulator(p)
    n = round(40.0 / T)
    t = np.arange(n) * T
    u = np.empty(n)
    for i in range(n):
        u[i] = law.step(A * math.sin(w * t[i]), 0.0)
    assert not law.saturated and np.max(np.abs(u)) < 0.01
    keep = t >= 10.0
    basis = np.column_stack([np.sin(w * t[keep]), np.cos(w * t[keep]), np.ones(keep.sum())])
    a, b, _ = np.linalg.lstsq(basis, u[keep], rcond=None)[0]
    measured = complex(a, b) / A  # u = Im(G A e^{jwt}) = A (Re G sin + Im G cos)
    z = complex(math.cos(w * T), math.sin(w * T))
    d = z - 1
    discrete = (k + 2 * k * T / (T_r * d) + k * T * T / (T_r * T_r * d * d)) / (1 + h * T / d)
    s = 1j * w
    continuous = k * (T_r * s + 1) ** 2 / (T_r ** 2 * s * (s + h))
    assert abs(measured - discrete) <= 1e-9 * abs(discrete)  # measured: 7e-15
    # Bounded by Euler's 1.1 % shift of -h, plus margin (measured: 0.04 %, 3e-4 rad).
    assert abs(abs(measured) / abs(continuous) - 1) < 0.015
    assert abs(np.angle(measured / continuous)) < 0.015


def test_the_rate_window_needs_two_periods():
    """T_w must hold at least two samples (the rate is a difference of two half-window
    means): 2 T_delta is accepted, 1.5 T_delta refused with the range in the message."""
    LfmParameters(T_w=0.002).validate()
    with pytest.raises(ParameterError) as err:
        LfmParameters(T_w=0.0014).validate()
    assert (err.value.name, err.value.value) == ("T_w", 0.0014)
    assert str(err.value) == "parameter T_w = 0.0014 s is invalid: valid is [2 T_delta = 0.002, 60]"


# --- exit_prediction against a direct transcription of its definition -------------------

def _exit_prediction_by_definition(p: LfmParameters, inputs):
    """docs/overshoot.md's rule written out again, the slow and obvious way: the window
    means recomputed from a list of every past error (the law keeps running sums in a
    ring), the held effort a first-order filter over the unsaturated samples, and the
    run of samples saturated towards the task counted afresh. Yields per sample
    ``(u, u_hat, e_i, chi_i, saturated, u_hold, exits)``."""
    sk = p.sigma * p.k
    half = max(1, round(p.T_w / p.T_delta) // 2)
    w_f = min(1.0, p.T_delta / p.T_f)
    e_i, chi_i = p.e_i0, p.chi_i0
    past: list[float] = []
    run, u_hold, exits = 0, 0.0, 0
    for y_g, y in inputs:
        e = y_g - y
        u_hat = sk * e + sk * 2.0 / p.T_r * e_i + chi_i
        u = min(max(u_hat, p.u_min), p.u_max)
        s = u_hat != u
        side = 1.0 if u_hat > p.u_max else -1.0  # which limit holds u
        toward = s and (side > 0.0) == (sk * e > 0.0)  # pushing y towards y_g
        exiting = False
        if toward and run >= 2 * half:
            window = past[-2 * half:]
            rate = (sum(window[half:]) / half - sum(window[:half]) / half) / (half * p.T_delta)
            if (e + p.T_r * rate) * e <= 0.0:  # e + T_r de/dt has reached zero
                held = min(max(u_hold, p.u_min), p.u_max) - p.du_exit * side
                e_i = p.T_r ** 2 * (p.h * held / sk - rate - 2.0 * e / p.T_r)
                chi_i = u - sk * e - sk * 2.0 / p.T_r * e_i  # bumpless: u_hat = u
                u_hat, s, exiting = u, False, True
        yield u, u_hat, e_i, chi_i, s, u_hold, exits + exiting
        past.append(e)
        exits += exiting
        run = 0 if exiting else (run + 1 if toward else 0)
        if not s:
            u_hold += w_f * (u - u_hold)
            e_i, chi_i = e_i + e * p.T_delta, chi_i + (sk / p.T_r ** 2 * e_i - p.h * u) * p.T_delta


def _closed_loop_inputs(params: dict, noise: float):
    """(y_g, y_m) of the law with exit prediction closing the loop around a small vehicle
    (y'' = 1.4 u - 0.3 |y'| y', close to the nominal plant's b = 1.39 m/s^2), 2 m steps
    every 5 s for 12 s: saturated transients up and down, held phases and, with noise,
    chatter at the limits."""
    rng = np.random.default_rng(4)
    law = LfmRegulator(LfmParameters(exit_prediction=True, **params))
    dt, y, v, out = law.params.T_delta, -10.0, 0.0, []
    for j in range(12_000):
        y_g = -10.0 + (1.0 if (j // 5000) % 2 == 0 else -1.0)
        y_m = y + noise * float(rng.standard_normal())
        out.append((y_g, y_m))
        u = law.step(y_g, y_m)
        y, v = y + v * dt, v + (1.4 * u - 0.3 * abs(v) * v) * dt
    return out


@pytest.mark.parametrize("params,noise", [
    ({}, 0.0),
    ({}, 0.02),
    ({"T_w": 0.1, "T_f": 0.5, "du_exit": 0.1, "u_min": -0.8, "e_i0": 0.05, "chi_i0": -0.2},
     0.0),
    ({"T_w": 0.004, "T_f": 0.0005, "du_exit": 0.0}, 0.005),  # a 4-sample window, w_f = 1
    ({"T_w": 0.002}, 0.002),  # the smallest window: two samples, halves of one
    ({"u_min": 0.0, "u_max": 0.6, "chi_i0": 0.3}, 0.0),  # a limit at u = 0 exactly
    ({"k": 5.0, "h": 5.0, "T_r": 0.5, "chi_i0": 0.5}, 0.0),  # saturated with k e < 1
])
def test_exit_prediction_is_its_definition(params, noise):
    p = LfmParameters(exit_prediction=True, **params)
    inputs = _closed_loop_inputs(params, noise)
    law = LfmRegulator(p)
    exits = 0
    for k, (want, (y_g, y)) in enumerate(zip(_exit_prediction_by_definition(p, inputs),
                                              inputs, strict=True)):
        law.evaluate(y_g, y)
        got = (law.u, law.u_hat, law.e_i, law.chi_i, law.u_hold)
        # Running sums against sums recomputed: equal to their rounding, far below 1e-9.
        assert law.saturated == want[4], k
        assert got == pytest.approx(want[:4] + want[5:6], abs=1e-9), k
        law.advance()
        assert law.exits == want[6], k
        exits = want[6]
    assert exits >= 1  # the rule acted


def test_exit_prediction_on_a_fast_ramp_is_its_definition():
    """y = -5 + 3 t towards y_g = 0: e + T_r de/dt < 0 from the start, so the exit comes
    on the first sample that has a full window behind it (sample 2 half = 500), no
    earlier."""
    p = LfmParameters(exit_prediction=True)
    inputs = [(0.0, -5.0 + 3.0 * j * p.T_delta) for j in range(1500)]
    law = LfmRegulator(p)
    for k, (want, (y_g, y)) in enumerate(zip(_exit_prediction_by_definition(p, inputs),
                                              inputs, strict=True)):
        law.evaluate(y_g, y)
        assert law.saturated == want[4] and law.u == pytest.approx(want[0], abs=1e-9), k
        law.advance()
        assert law.exits == want[6] == (1 if k >= 500 else 0), k


def test_outputs_before_the_first_evaluation_and_at_the_limit_itself():
    law = LfmRegulator(LfmParameters(chi_i0=0.25, e_i0=0.01, exit_prediction=True))
    # After construction (and reset) the outputs are those of y_g = y = 0:
    # u = u_hat = sigma k (2/T_r) e_i0 + chi_i0 = 24.8 * 0.01 + 0.25, e = 0, unsaturated.
    assert (law.e, law.e_i, law.chi_i, law.saturated) == (0.0, 0.01, 0.25, False)
    assert law.u == law.u_hat == pytest.approx(24.8 * 0.01 + 0.25, rel=1e-15)
    # u_hat exactly on a limit is inside [u_min, u_max]: not saturated, integrators run.
    at = LfmRegulator(LfmParameters(k=2.0, h=1.0))
    assert at.step(0.5, 0.0) == 1.0 and not at.saturated and at.state[0] == 0.5e-3
    at = LfmRegulator(LfmParameters(k=2.0, h=1.0))
    assert at.step(-0.5, 0.0) == -1.0 and not at.saturated and at.state[0] == -0.5e-3
