"""The ROV + tether model: calibration, tether table, integrator accuracy, uncertainties."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest

from paramspec import ParameterError
from plant.propulsion import Drive, PropulsionParameters, Thruster
from plant.rov import RovModel, RovParameters, tether_table
from plant.tether import TetherConfig, solve_tether
from regulator.tuning import alpha2_range_from_map

#: The default (towed) tether problem, the default driver (thrust-linearised, a linear
#: request) of the default thruster, and the trim thrust (N): the by-hand equations of
#: the plant below go through them.
TOWED = RovParameters().tether(2.5)
DRIVE = Drive(Thruster())
TRIM = 40.0


def _ballast() -> float:
    """The trim's definition by hand: minus the line's pull at 10 m and the trim thrust."""
    return -tether_table(TOWED).force(10.0) - TRIM


def test_thrust_calibration():
    t = Thruster()
    # Table-1's thrust range, which the fit targets (docs/model.md; measured 204.99 N and
    # -126.02 N): within the 2 %.
    assert t.force(1.0, 0.0) == pytest.approx(205.0, rel=0.02)
    assert t.force(-1.0, 0.0) == pytest.approx(-126.0, rel=0.02)
    assert t.force(0.0, 0.3) == 0.0
    # Dead zone of the seal friction: |u| <= tau_f R_a / (k_e k_u) = 0.00275 by hand.
    p = PropulsionParameters()
    u0 = p.tau_f * p.R_a / (p.k_e * p.k_u)
    assert u0 == pytest.approx(0.00275, abs=1e-5)
    assert t.force(u0 * 0.999, 0.0) == 0.0 == t.force(-u0 * 0.999, 0.0)
    assert t.force(u0 * 1.01, 0.0) > 0.0 > t.force(-u0 * 1.01, 0.0)
    # Thrust depends on the speed through the water: inflow along the thrust direction
    # (advance ratio J > 0) weakens it, ahead and astern.
    assert t.force(1.0, 0.5) < t.force(1.0, 0.0) < t.force(1.0, -0.5)
    assert t.force(-1.0, -0.5) > t.force(-1.0, 0.0) > t.force(-1.0, 0.5)


def test_alpha2_range_is_the_documented_one():
    t = Thruster()
    lo, hi = alpha2_range_from_map(lambda u, v: t.dforce_du(u, v) / 100.0,
                                   where=lambda u, v: t.force(u, v) * u > 0.0)
    # docs/model.md: [0.288, 2.687] s^2/m against the paper's [0.22, 0.98], as printed,
    # where the thrust has the command's sign (the overrun propeller left out).
    assert f"{lo:.3f}" == "0.288" and f"{hi:.3f}" == "2.687"
    with pytest.raises(ValueError, match="changes sign"):  # and why it is left out
        alpha2_range_from_map(lambda u, v: t.dforce_du(u, v) / 100.0)


@pytest.mark.parametrize("depth,expected", [(7.5, 20.0), (10.0, 40.0), (12.5, 90.0)])
def test_tether_magnitudes(depth, expected):
    # The project's specification: about 20 N at 7.5 m, 40 N at 10 m, 90 N at 12.5 m, upward
    # (its estimates, to 10 %; the solved values are checked exactly against an
    # independent solver below).
    f = tether_table(TetherConfig()).force(depth)
    assert f > 0 and f == pytest.approx(expected, rel=0.1)


def test_tether_table_matches_the_direct_solution_between_nodes():
    """Midpoints of every interval (the worst place for a spline) up to 5 kN: within the
    0.1 % docs/model.md claims (measured worst: 0.097 %)."""
    cfg = TetherConfig()
    table = tether_table(cfg)
    guess, checked = None, 0
    for j in range(len(table.depths) - 2, -1, -1):  # from the taut end up, continuing
        mid = 0.5 * (table.depths[j] + table.depths[j + 1])
        sol = solve_tether(cfg, mid, guess)
        guess = (sol.tension_stern, sol.theta_stern)
        if table.forces[j + 1] <= 5000.0:
            assert table.force(mid) == pytest.approx(sol.F_c, rel=1e-3), mid
            checked += 1
    assert checked > 40 and table.d_min < 2.0  # shallower, the force continues linearly


def _collocation_forces(cfg: TetherConfig, depths: list[float], start: float = 21.0,
                        T_start: float = 3000.0) -> dict[float, float]:
    """``F_c`` (N) at each depth from scipy's collocation solver ``solve_bvp`` (tol 1e-8),
    independent of the shooting in ``plant/tether.py``: the same equilibrium equations
    (Zajac 1957) written here again in ``ln T``, both ends pinned (stern at the origin, ROV
    at ``(x_c, -depth)``). The first mesh is one integration from a taut-ish guess at
    ``start`` (m); each later depth starts from the solution 0.5 m away (continuation)."""
    from scipy.integrate import solve_bvp, solve_ivp

    qn = 0.5 * cfg.rho * cfg.C_n * cfg.D_c
    qt = 0.5 * cfg.rho * cfg.C_t * math.pi * cfg.D_c

    def rhs(_s, y):
        T, th = np.exp(y[0]), y[1]
        un, ut = -cfg.U * np.sin(th), cfg.U * np.cos(th)
        return np.vstack([-(qt * np.abs(ut) * ut - cfg.w_c * np.sin(th)) / T,
                          -(qn * np.abs(un) * un - cfg.w_c * np.cos(th)) / T,
                          np.cos(th), np.sin(th)])

    def solve(depth, s, y):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # trial steps may overflow exp
            sol = solve_bvp(rhs, lambda a, b: np.array([a[2], a[3], b[2] - cfg.x_c,
                                                        b[3] + depth]),
                            s, y, tol=1e-8, max_nodes=100_000)
        assert sol.status == 0, (depth, sol.message)
        return sol.x, sol.y

    s = np.linspace(0.0, cfg.L_c, 101)
    first = solve_ivp(lambda _s, y: rhs(_s, y[:, None])[:, 0], (0.0, cfg.L_c),
                      [math.log(T_start), math.atan2(-start, cfg.x_c), 0.0, 0.0],
                      t_eval=s, rtol=1e-8)
    base = solve(start, s, first.y)
    out = {}
    deeper = sorted(d for d in depths if d >= start)
    shallower = sorted((d for d in depths if d < start), reverse=True)
    for side in (deeper, shallower):
        (s, y), at = base, start
        for d in side:
            n = max(1, math.ceil(abs(d - at) / 0.5))
            for j in range(1, n + 1):
                s, y = solve(at + (d - at) * j / n, s, y)
            at = d
            out[d] = -math.exp(y[0, -1]) * math.sin(y[1, -1])
    return out


def test_tether_table_against_an_independent_collocation_solution():
    """docs/model.md's forces (18.4, 41.5, 91.2, 184, 536 N at 7.5, 10, 12.5, 15, 20 m;
    F_break = 2000 N reached at about 21.7 m) from scipy's collocation solver, and the
    table within its claimed 0.1 % of it (measured: 1.5e-6 at worst, at 12.5 m)."""
    cfg = TetherConfig()
    table = tether_table(cfg)
    ref = _collocation_forces(cfg, [21.75, 21.7, 21.65, 20.0, 15.0, 12.5, 10.0, 7.5])
    for depth, printed in ((7.5, "18.4"), (10.0, "41.5"), (12.5, "91.2"), (15.0, "184"),
                           (20.0, "536")):
        assert f"{ref[depth]:.{len(printed) - 1 if '.' in printed else 3}g}" == printed
    for depth, F in ref.items():
        assert table.force(depth) == pytest.approx(F, rel=1e-3), depth
    assert ref[21.65] < 2000.0 < ref[21.75]  # F_break, "about 21.7 m"
    # The taut depth in closed form: the straight line of length L_c, sqrt(50^2 - 45^2).
    assert cfg.taut_depth == pytest.approx(21.794495, abs=1e-6)
    assert cfg.taut_depth - 1e-3 < table.d_max < cfg.taut_depth  # nodes up to the limit


def test_top_speed_is_where_thrust_and_tether_balance_the_drag():
    """docs/model.md: full thrust gives at most about 0.72 m/s. By hand, the terminal
    speed v* solves F_p(1, v) + F_c + ballast = 0.5 rho k_h S v^2 (F_c the tether's
    upward pull at the depth, the ballast minus its pull at 10 m and the 40 N trim
    thrust): 0.60 m/s with no net pull, 0.69 m/s with the net 53 N of 12.5 m, the deepest
    point of the step run. An open-loop climb from rest at 12.5 m never exceeds that
    bound, and after its first second follows v* of the depth it is at within 0.01 m/s:
    it decelerates by at most 0.04 m/s^2 (4 N on 100 kg), against the drag's slope 2 q v
    plus the thrust's loss with speed (112 N per m/s), at least 450 N per m/s: at most
    0.009 m/s above v* (measured 0.0076)."""
    from scipy.optimize import brentq

    thruster, table, q = Thruster(), tether_table(TOWED), 0.5 * 1025.0 * 1.5 * 0.5
    ballast = _ballast()

    def v_star(F: float) -> float:
        return brentq(lambda v: thruster.force(1.0, v) + F - q * v * abs(v), 0.0, 3.0)

    net = table.force(12.5) + ballast
    assert f"{v_star(0.0):.2f}" == "0.60" and f"{v_star(net):.2f}" == "0.69"
    m = RovModel(RovParameters(y0=-12.5))
    m.set_input(1.0)
    top = 0.0
    for k in range(15_000):  # 15 s: up to about 5.2 m deep
        m.advance(k * 0.001, 0.001)
        top = max(top, m.v)
        assert m.v <= v_star(net)
        if k % 500 == 499 and k > 1000:
            assert 0.0 <= m.v - v_star(table.force(-m.y) + ballast) < 0.01, k
    assert f"{top:.2f}" == "0.66"


def test_tether_stiffens_and_overload_is_reported():
    """The break is on the line's largest tension, at the stern: 1300.5 N at 19 m on the
    held line near taut (its vertical pull on the ROV, 432.7 N, is a third of that),
    1644.5 N at 20.5 m."""
    p = RovParameters(towed=False, F_break=1500.0, y0=-19.0)  # the held line, near taut
    m = RovModel(p)
    assert m.overload is False and 400 < m.F_c < 500 and 1250 < m.T_max < 1500
    sol = solve_tether(p.tether(2.5), 19.0)
    assert m.T_max == pytest.approx(sol.tension_stern, rel=1e-3)  # the table's 0.1 %
    assert sol.tension_stern > sol.tension_rov  # the largest along the line
    m.y = -20.5
    m.evaluate()
    assert m.overload is True and m.F_c < 1500 < m.T_max
    assert m.overload_message() == (
        f"tether overload at t = 0 s: the tension at the stern (the tow point), "
        f"{m.T_max:.6g} N, exceeds F_break = 1500 N (ROV at depth 20.5 m)")


def test_rk4_against_solve_ivp():
    """100 s open loop, u piecewise constant (0.5 s pieces), against scipy's DOP853.

    The reference is solved at two tolerances, 1e-12 and 1e-13 relative: their spread
    bounds its own error (measured: 1.4e-13 m with scipy 1.10 and 1.17; the reference's
    error at the 1e-10 used before was 4e-11 m with either, and 1.4e-8 m in one user's
    install), and must stay below a tenth of the bound. Then |y - y_ref| < 1e-9 m + the
    spread: a regression guard on the measured 1.2e-12 m (RK4's global error at 1 ms,
    dt^4), which still fails a second-order scheme by three orders (dt^2 = 1e-6 m)."""
    from scipy.integrate import solve_ivp

    model = RovModel()
    thruster, table, ballast = Thruster(), tether_table(TOWED), _ballast()
    dt, piece = 0.001, 500
    refs = {rtol: [model.y, model.v] for rtol in (1e-12, 1e-13)}
    worst = spread = 0.0

    def accel(x, u):
        # Eq. (21) written out here, not the model's own right-hand side: 100 kg, the
        # ballast, full efficiency, the body drag by hand, the tether table.
        y, v = x
        return (thruster.force(DRIVE(u), v) - 0.5 * 1025.0 * 1.5 * 0.5 * abs(v) * v
                + table.force(-y) + ballast) / 100.0

    for j in range(200):
        u = -0.4 + 0.35 * math.sin(0.065 * j) + 0.1 * math.sin(0.9 * j)
        model.set_input(u)
        t0 = j * piece * dt
        for k in range(piece):
            model.advance(t0 + k * dt, dt)
        for rtol, x0 in refs.items():
            sol = solve_ivp(lambda _t, x, u=u: [x[1], accel(x, u)], (t0, t0 + piece * dt),
                            x0, method="DOP853", rtol=rtol, atol=rtol * 1e-2)
            refs[rtol] = list(sol.y[:, -1])
        spread = max(spread, abs(refs[1e-12][0] - refs[1e-13][0]))
        worst = max(worst, abs(model.y - refs[1e-13][0]))
        assert 5.0 < -model.y < 20.0  # the run stays in the tether's working range
    assert spread < 1e-10, f"the reference itself is uncertain by {spread:.3g} m"
    assert worst < 1e-9 + spread


@pytest.mark.parametrize("lagged", [True, False])
def test_the_damped_tether_integrates_as_solve_ivp_does(lagged, monkeypatch):
    """tether_model = 2: the state (y, v, w) with the speed terms on the lagged speed w,
    tau w' = v - w, 20 s open loop (u in 0.5 s pieces) against DOP853 on the same
    equations written out here (the measured c(d), q(d) and tau are the model's data, not
    its integrator); and a line measured without a lag (tau = 0): the terms on v. The
    reference at two tolerances as above; |y - y_ref| < 1e-9 m + their spread (measured
    below 1e-12 m), which a scheme that held w over a sub-step would miss by orders."""
    from scipy.integrate import solve_ivp

    measured = RovParameters().damping(tether_table(TOWED), 2.5)
    assert 0.5 < measured.tau < 1.2  # measured 0.80 s (docs/model.md)
    damping = measured if lagged else replace(measured, tau=0.0)
    monkeypatch.setattr(RovParameters, "damping", lambda self, table, U: damping)
    model = RovModel(RovParameters(tether_model=2))
    thruster, table, ballast = Thruster(), tether_table(TOWED), _ballast()
    dt, piece = 0.001, 500
    refs = {rtol: [model.y, model.v, model.w] for rtol in (1e-12, 1e-13)}
    worst = spread = 0.0

    def rates(x, u):
        y, v, w = x
        w = w if lagged else v
        return [v, (thruster.force(DRIVE(u), v) - 0.5 * 1025.0 * 1.5 * 0.5 * abs(v) * v
                    + table.force(-y) + damping.speed_force(-y, w) + ballast) / 100.0,
                (v - w) / damping.tau if lagged else 0.0]

    for j in range(40):
        u = 0.3 * math.sin(0.4 * j) + 0.1 * math.sin(1.7 * j)
        model.set_input(u)
        t0 = j * piece * dt
        for k in range(piece):
            model.advance(t0 + k * dt, dt)
        for rtol, x0 in refs.items():
            sol = solve_ivp(lambda _t, x, u=u: rates(x, u), (t0, t0 + piece * dt),
                            x0, method="DOP853", rtol=rtol, atol=rtol * 1e-2)
            refs[rtol] = list(sol.y[:, -1])
        spread = max(spread, abs(refs[1e-12][0] - refs[1e-13][0]))
        worst = max(worst, abs(model.y - refs[1e-13][0]))
    assert (abs(model.v - model.w) > 1e-3) is lagged  # w lags v, or is v
    assert model.F_c == table.force(-model.y) + damping.speed_force(-model.y, model.w)
    assert spread < 1e-10, f"the reference itself is uncertain by {spread:.3g} m"
    assert worst < 1e-9 + spread


def _direct_force(cfg: TetherConfig, depth: float) -> float:
    """The shooting solution at ``depth`` (m), continued from near the taut end upward in
    0.5 m steps (the table is not used)."""
    if cfg.towed:  # its straight-line guess holds at any depth
        return solve_tether(cfg, depth).F_c
    guess, d = None, cfg.taut_depth - 0.3
    while d > depth:
        sol = solve_tether(cfg, d, guess)
        guess = (sol.tension_stern, sol.theta_stern)
        d -= 0.5
    return solve_tether(cfg, depth, guess).F_c


def test_uncertainty_parameters_are_neutral_by_default():
    """With the defaults the outputs are eq. (21) by hand, before and after the times
    the payload and the current would switch: m = 100 kg, F_b = 0 beyond the ballast,
    full thrust through the drive, the body drag -0.5 rho k_h S |v| v, and the tether
    force of the direct solution at 10 m (not the table) for the one flow of
    1.5 - (-1) = 2.5 m/s; the ballast is minus that force and the 40 N trim thrust."""
    model = RovModel()
    thruster = Thruster()
    direct = _direct_force(RovParameters().tether(2.5), 10.0)
    for t in (0.0, 45.0, 70.0):  # t_current = 40 s, t_payload = 60 s
        model.t, model.y, model.v = t, -10.0, 0.2
        model.set_input(-0.3)
        F_h = -0.5 * 1025.0 * 1.5 * 0.5 * 0.2 * 0.2  # = -15.375 N
        assert model.F_h == pytest.approx(F_h, rel=1e-12)
        assert model.F_p == thruster.force(DRIVE(-0.3), 0.2)
        assert model.F_c == pytest.approx(direct, rel=1e-3)  # the table's 0.1 %
        assert model.ballast == pytest.approx(-direct - TRIM, rel=1e-3)
        assert model.a == pytest.approx((model.F_p + F_h + model.F_c + model.ballast) / 100.0,
                                        rel=1e-12)


def test_payload_current_and_efficiency_act_when_set():
    base = RovModel()
    pay = RovModel(RovParameters(m_payload=40.0, t_payload=0.5))
    cur = RovModel(RovParameters(dv_wg=1.0, t_current=0.5))
    eff = RovModel(RovParameters(eta_T=0.7))
    for m in (base, pay, cur, eff):
        m.set_input(0.5)
        for k in range(1000):
            m.advance(k * 0.001, 0.001)
    pay.y, pay.v = base.y, base.v
    pay.evaluate()
    assert pay.a == pytest.approx(base.a * 100.0 / 140.0)  # same force, heavier
    wet = RovModel(RovParameters(m_payload=40.0, W_payload=124.3, t_payload=0.5))
    wet.t, wet.y, wet.v = 1.0, base.y, base.v
    wet.set_input(base.u)
    assert wet.a == pytest.approx((base.a * 100.0 - 124.3) / 140.0)  # and its weight down
    # A weightless tether (w_c = 0) is loaded by drag alone, which goes as U^2: the same
    # shape with every tension scaled, so F_c(U = 1.5) = (1.5/2.5)^2 F_c(U = 2.5) at one
    # depth, exactly; up to the two tables' 0.1 % each.
    cur.y, cur.v = base.y, base.v
    cur.evaluate()
    assert cur.F_c == pytest.approx(base.F_c * (1.5 / 2.5) ** 2, rel=2e-3)
    assert eff.F_p == pytest.approx(0.7 * Thruster().force(DRIVE(0.5), eff.v))


def test_payload_and_current_act_from_their_instant_on():
    """Before t_payload (t_current) the plant is the neutral one exactly; from that
    instant on, inclusive, the payload (the new current) acts."""
    base = RovModel()
    base.t, base.y, base.v = 0.0, -10.0, 0.3
    base.set_input(0.4)
    pay = RovModel(RovParameters(m_payload=40.0, W_payload=124.3, t_payload=0.5))
    cur = RovModel(RovParameters(dv_wg=1.0, t_current=0.5))
    for m in (pay, cur):
        m.y, m.v = base.y, base.v
        m.t = 0.4999
        m.set_input(base.u)
        assert (m.a, m.F_c) == (base.a, base.F_c)
        m.t = 0.5
        m.evaluate()
    assert pay.a == pytest.approx((base.a * 100.0 - 124.3) / 140.0, rel=1e-12)
    assert cur.F_c == pytest.approx(base.F_c * (1.5 / 2.5) ** 2, rel=2e-3)


def test_plant_refusals_name_the_parameter_its_value_and_range():
    """The refusals of RovParameters.validate beyond the per-parameter bounds, at their
    boundaries, with the message in full (and the nearest valid values pass); the held
    line must span x_c and reach the ROV, the towed one reach its depth."""
    taut = TetherConfig().taut_depth
    cases = [
        ({"towed": False, "L_c": 45.0}, "parameter L_c = 45.0 m is invalid: valid is (x_c = "
                                        "45, inf): longer than the straight distance the "
                                        "tether must span"),
        ({"v_vg": -1.0}, "parameter v_vg = -1.0 m/s is invalid: valid is values giving "
                         "water speed past the system v_vg - v_wg > 0 m/s (got 0)"),
        ({"dv_wg": 2.5}, "parameter dv_wg = 2.5 m/s is invalid: valid is values giving "
                         "water speed past the system v_vg - v_wg > 0 m/s (got 0)"),
        ({"towed": False, "y0": -taut}, f"parameter y0 = {-taut!r} m is invalid: valid is "
                                        "(-21.79, inf): shallower than the depth where the "
                                        "tether is taut"),
        ({"y0": -50.0}, "parameter y0 = -50.0 m is invalid: valid is (-50, inf): shallower "
                        "than the depth where the tether is taut"),
    ]
    for changes, message in cases:
        with pytest.raises(ParameterError) as info:
            RovParameters(**changes).validate()
        assert str(info.value) == message
    for fine in ({"v_vg": -0.5}, {"dv_wg": 2.4}, {"towed": False, "y0": -taut + 1e-9},
                 {"y0": -49.9}):
        RovParameters(**fine).validate()


def test_driver_gain_and_density_reach_the_thruster():
    """k_u and rho of the plant are the thruster's (a mutation run found no test that
    would notice the thruster built with its own defaults)."""
    p = RovParameters(k_u=280.0, rho=1000.0, drive=0)  # the voltage drive: u_v = u
    m = RovModel(p)
    m.v = 0.2
    m.set_input(0.6)
    expected = Thruster(PropulsionParameters(k_u=280.0), rho=1000.0).force(0.6, 0.2)
    assert m.F_p == expected > 0.0
    assert expected not in (Thruster(PropulsionParameters(k_u=280.0)).force(0.6, 0.2),
                            Thruster(rho=1000.0).force(0.6, 0.2))


def test_input_is_clamped():
    m = RovModel()
    assert m.set_input(1.7) is True and m.u == 1.0
    assert m.set_input(-1.5) is True and m.u == -1.0
    assert m.set_input(-0.2) is False and m.u == -0.2
    assert m.set_input(1.0) is False and m.set_input(-1.0) is False  # the limits are inside
    assert m.thruster_force(0.5) == Thruster().force(DRIVE(0.5), 0.0)  # at rest by default
    m.t, m.y = 3.0, -12.0
    m.reset()
    assert (m.t, m.y, m.v, m.u) == (0.0, -10.0, 0.0, 0.0)


def test_one_long_step_is_its_substeps():
    """advance(t, 5 ms) runs five RK4 steps of dt_int = 1 ms: the same floats as five calls
    of 1 ms, payload captured in between (t_payload = 2.5 ms) included."""
    p = RovParameters(m_payload=40.0, W_payload=124.3, t_payload=0.0025)
    one, five = RovModel(p), RovModel(p)
    for m in (one, five):
        m.set_input(0.7)
    one.advance(0.0, 0.005)
    for k in range(5):
        five.advance(k * 0.001, 0.001)
    assert (one.t, one.y, one.v, one.a) == (five.t, five.y, five.v, five.a)
    assert one.t == pytest.approx(0.005, abs=1e-18)


def test_the_uncertainties_act_on_the_motion_from_their_instant():
    """1 s from rest at 10 m, u = 0.5, each uncertainty switching at t = 0.5 s (on a step
    boundary): RK4 against solve_ivp on eq. (21) by hand in two pieces, before and after
    (rtol 1e-10; the RK4 error at 1 ms is far below the 1e-9 m asked)."""
    from scipy.integrate import solve_ivp

    thruster, q = Thruster(), 0.5 * 1025.0 * 1.5 * 0.5
    slow = tether_table(RovParameters().tether(1.5))  # v_wg = -1 + 1: 1.5 m/s past
    base, ballast = tether_table(TOWED), _ballast()
    cases = {  # name: parameters, (mass, extra force, efficiency, table) after 0.5 s
        "payload": ({"m_payload": 40.0, "W_payload": 124.3, "t_payload": 0.5},
                    (140.0, ballast - 124.3, 1.0, base)),
        "current": ({"dv_wg": 1.0, "t_current": 0.5}, (100.0, ballast, 1.0, slow)),
        "buoyancy": ({"F_b": 20.0, "t_payload": 0.5, "m_payload": 10.0},
                     (110.0, ballast + 20.0, 1.0, base)),
    }
    for name, (kw, (m1, f1, eta1, tab1)) in cases.items():
        model = RovModel(RovParameters(**kw))
        model.set_input(0.5)
        for k in range(1000):
            model.advance(k * 0.001, 0.001)
        before = (100.0, ballast + kw.get("F_b", 0.0), 1.0, base)
        x = [-10.0, 0.0]
        for (t0, t1), (m, f, eta, tab) in (((0.0, 0.5), before), ((0.5, 1.0),
                                                                  (m1, f1, eta1, tab1))):
            sol = solve_ivp(lambda _t, s, m=m, f=f, eta=eta, tab=tab: [
                s[1], (eta * thruster.force(DRIVE(0.5), s[1]) - q * abs(s[1]) * s[1]
                       + tab.force(-s[0]) + f) / m], (t0, t1), x, method="DOP853",
                rtol=1e-10, atol=1e-12)
            x = list(sol.y[:, -1])
        assert abs(model.y - x[0]) < 1e-9 and abs(model.v - x[1]) < 1e-8, name
    cur = RovModel(RovParameters(dv_wg=1.0, t_current=0.5))
    cur.t = 0.2
    cur.evaluate()
    assert cur.F_c == RovModel().F_c  # before t_current: today's flow


def test_divergence_is_named_and_its_thresholds_are_inside():
    m = RovModel()
    assert m.divergence() is None
    m.y = math.nan
    assert m.divergence() == (
        "the plant's state diverged at t = 0 s (non-finite state: y = nan m, v = 0 m/s, "
        "a = -0.4 m/s2): the integration is unstable; check m = 100 kg, m_payload and "
        "dt_int = 0.001 s")
    for attr, value, why in (("y", math.nan, "non-finite state"),
                             ("v", math.inf, "non-finite state"),
                             ("a", math.nan, "non-finite state"),
                             ("y", -500.001, "|y| beyond 10 L_c = 500 m"),
                             ("v", -100.001, "|v| beyond 100 m/s")):
        m = RovModel()
        setattr(m, attr, value)
        assert f"({why}: y = " in m.divergence(), (attr, value)
    m = RovModel()
    m.y, m.v = -500.0, 100.0  # exactly on the limits: not diverged
    assert m.divergence() is None


def test_every_tether_parameter_reaches_the_tether_problem():
    p = RovParameters(L_c=60.0, D_c=0.03, C_n=1.2, C_t=0.2, w_c=1.0, x_c=40.0, rho=1000.0,
                      A_x=0.4, C_dx=0.9)
    assert p.tether(2.0) == TetherConfig(L_c=60.0, D_c=0.03, C_n=1.2, C_t=0.2, w_c=1.0,
                                         x_c=40.0, rho=1000.0, U=2.0,
                                         drag_x=0.5 * 1000.0 * 0.9 * 0.4 * 2.0**2)
    assert replace(p, towed=False).tether(2.0).drag_x == 0.0


@pytest.mark.parametrize("kw,name", [
    ({"m": 0.0}, "m"), ({"towed": False, "L_c": 44.0}, "L_c"), ({"D_c": -0.01}, "D_c"),
    ({"C_n": -1.0}, "C_n"), ({"rho": math.nan}, "rho"), ({"v_vg": -1.0}, "v_vg"),
    ({"y0": -60.0}, "y0"), ({"towed": False, "y0": -30.0}, "y0"), ({"A_x": 0.0}, "A_x"),
    ({"F_break": 0.0}, "F_break"),
])
def test_invalid_parameters_name_themselves(kw, name):
    with pytest.raises(ParameterError, match=rf"parameter {name} = .* valid is"):
        RovModel(replace(RovParameters(), **kw))


def test_per_step_path_is_pure_floats():
    m = RovModel()
    m.set_input(0.3)
    m.advance(0.0, 0.001)
    for name in ("y", "v", "a", "F_p", "F_h", "F_c"):
        assert type(getattr(m, name)) is float, name


def _motor_by_hand(u: float, v: float, p: PropulsionParameters,
                   rho: float = 1025.0) -> dict[str, float]:
    """The thruster's steady state from its equations (module docstring of
    plant/propulsion.py), the propeller speed by a root search instead of the closed form."""
    from scipy.optimize import brentq

    U = p.k_u * u
    s = math.copysign(1.0, u)
    kt0, kt1, kq0, kq1 = ((p.K_T0, p.K_T1, p.K_Q0, p.K_Q1) if u > 0
                          else (p.K_T0r, p.K_T1r, p.K_Q0r, p.K_Q1r))
    D, vp = p.D_p, s * v

    def Q(m):  # propeller torque (N m), along U
        return rho * D**5 * (kq0 * m * m - kq1 * vp * m / D)

    def balance(m):  # motor torque minus the loads at the motor shaft, along U
        w = 2 * math.pi * p.N_g * m
        return p.k_e * (abs(U) - p.k_e * w) / p.R_a - p.b_m * w - p.tau_f - Q(m) / p.N_g

    m = brentq(balance, 0.0, 100.0, xtol=1e-15, rtol=1e-15)
    w = 2 * math.pi * p.N_g * m
    I_a = s * (abs(U) - p.k_e * w) / p.R_a
    return {"F": s * rho * D**4 * (kt0 * m * m - kt1 * vp * m / D), "n_p": s * m, "I_a": I_a,
            "P_el": U * I_a, "P_shaft": 2 * math.pi * m * Q(m), "w": w}


@pytest.mark.parametrize("u", [1.0, -1.0, 0.5, -0.3])
@pytest.mark.parametrize("v", [0.0, 0.7, -0.7])
def test_the_operating_point_solves_the_motor_and_propeller_equations(u, v):
    """Against a root search of the balance (1e-9 relative: brentq to 1e-15, and the
    closed form rounds at 1e-16), and the energy balance: the electrical power is the
    copper loss, the motor's viscous and friction losses and the shaft power."""
    p = PropulsionParameters()
    op = Thruster(p).operating_point(u, v)
    ref = _motor_by_hand(u, v, p)
    for name in ("F", "n_p", "I_a", "P_el", "P_shaft"):
        assert getattr(op, name) == pytest.approx(ref[name], rel=1e-9), name
    assert op.F == Thruster(p).force(u, v)  # the same number as the thrust the RK4 uses
    w = ref["w"]
    losses = op.I_a**2 * p.R_a + (p.b_m * w + p.tau_f) * w
    assert op.P_el == pytest.approx(losses + op.P_shaft, rel=1e-9)


def test_in_the_dead_zone_the_motor_stands_and_draws_its_stall_current():
    p = PropulsionParameters()
    u = 0.5 * p.tau_f * p.R_a / (p.k_e * p.k_u)  # half the voltage that overcomes friction
    op = Thruster(p).operating_point(u, 0.3)
    assert (op.F, op.n_p, op.P_shaft) == (0.0, 0.0, 0.0)
    assert op.I_a == pytest.approx(p.k_u * u / p.R_a, rel=1e-15)
    assert op.P_el == pytest.approx((p.k_u * u) ** 2 / p.R_a, rel=1e-15)
    assert Thruster(p).operating_point(0.0, 0.3) == (0.0, 0.0, 0.0, 0.0, 0.0)


def test_the_energy_drawn_against_solve_ivp():
    """E_el over 20 s of piecewise-constant u against dE/dt = P_el(u, v) integrated with
    the motion (DOP853, rtol 1e-11). The model's trapezoid rule over each 1 ms step has
    the error T h^2 / 12 max|P''|: P depends on t through v only, P'' = P_vv a^2 + P_v a',
    of the order of 1e2 W/s^2 here (P_v of 1e2 W per m/s times a' of 1 m/s^3 after each
    change of u), so about 20 * 1e-6 / 12 * 1e2 = 1.7e-4 J against some 7e3 J drawn:
    1e-6 relative is that bound with a margin of 40 (measured: 9.3e-9)."""
    from scipy.integrate import solve_ivp

    model = RovModel()
    thruster, table, ballast = Thruster(), tether_table(TOWED), _ballast()
    dt, piece = 0.001, 2000
    x_ref = [model.y, model.v, 0.0]

    def rhs(_t, x, u):
        y, v, _ = x
        a = (thruster.force(DRIVE(u), v) - 0.5 * 1025.0 * 1.5 * 0.5 * abs(v) * v
             + table.force(-y) + ballast) / 100.0
        return [v, a, thruster.operating_point(DRIVE(u), v).P_el]

    for j in range(10):
        u = (0.9, -0.6, 0.4, -1.0, 0.2)[j % 5]
        model.set_input(u)
        for k in range(piece):
            model.advance((j * piece + k) * dt, dt)
        sol = solve_ivp(rhs, (j * piece * dt, (j + 1) * piece * dt), x_ref, args=(u,),
                        method="DOP853", rtol=1e-11, atol=1e-9)
        x_ref = list(sol.y[:, -1])
    assert x_ref[2] > 5e3
    assert model.E_el == pytest.approx(x_ref[2], rel=1e-6)
    assert model.P_el == thruster.operating_point(model.u_v, model.v).P_el
