"""The ROV + tether model: calibration, tether table, integrator accuracy, uncertainties."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from paramspec import ParameterError
from plant.propulsion import Thruster
from plant.rov import RovModel, RovParameters, tether_table
from plant.tether import TetherConfig, solve_tether
from regulator.tuning import alpha2_range_from_map


def test_thrust_calibration():
    t = Thruster()
    assert t.force(1.0, 0.0) == pytest.approx(205.0, rel=0.01)
    assert t.force(-1.0, 0.0) == pytest.approx(-126.0, rel=0.01)
    assert t.force(0.0, 0.3) == 0.0
    assert t.force(0.03, 0.0) == 0.0  # dead zone of the seal friction
    assert t.force(0.08, 0.0) == 0.0  # ... up to |u| of about 0.09
    # Thrust depends on the speed through the water: inflow along the thrust direction
    # (advance ratio J > 0) weakens it, ahead and astern.
    assert t.force(1.0, 0.5) < t.force(1.0, 0.0) < t.force(1.0, -0.5)
    assert t.force(-1.0, -0.5) > t.force(-1.0, 0.0) > t.force(-1.0, 0.5)


def test_alpha2_range_is_the_documented_one():
    t = Thruster()
    lo, hi = alpha2_range_from_map(lambda u, v: t.dforce_du(u, v) / 100.0)
    # docs/model.md: [0.297, 1.052] s^2/m against the paper's [0.22, 0.98].
    assert lo == pytest.approx(0.297, abs=0.002) and hi == pytest.approx(1.052, abs=0.005)


@pytest.mark.parametrize("depth,expected", [(7.5, 20.0), (10.0, 40.0), (12.5, 90.0)])
def test_tether_magnitudes(depth, expected):
    # The project's specification: about 20 N at 7.5 m, 40 N at 10 m, 90 N at 12.5 m, upward.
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


def test_tether_stiffens_and_overload_is_reported():
    p = RovParameters(F_break=500.0, y0=-19.0)
    m = RovModel(p)
    assert m.overload is False and 400 < m.F_c < 500
    m.y = -20.5
    m.evaluate()
    assert m.overload is True and m.F_c > 500


def test_rk4_against_solve_ivp():
    """100 s open loop, u piecewise constant (0.5 s pieces): |y - y_ref| < 1e-6 m."""
    from scipy.integrate import solve_ivp

    model = RovModel()
    ref = RovModel()
    dt, piece = 0.001, 500
    y_ref = [model.y, model.v]
    worst = 0.0
    for j in range(200):
        u = -0.4 + 0.35 * math.sin(0.065 * j) + 0.1 * math.sin(0.9 * j)
        model.set_input(u)
        ref.set_input(u)
        t0 = j * piece * dt
        for k in range(piece):
            model.advance(t0 + k * dt, dt)
        sol = solve_ivp(lambda t, x: [x[1], ref._accel(x[0], x[1], t)], (t0, t0 + piece * dt),
                        y_ref, method="DOP853", rtol=1e-10, atol=1e-12)
        y_ref = list(sol.y[:, -1])
        worst = max(worst, abs(model.y - y_ref[0]))
        assert 5.0 < -model.y < 20.0  # the run stays in the tether's working range
    assert worst < 1e-6


def _direct_force(cfg: TetherConfig, depth: float) -> float:
    """The shooting solution at ``depth`` (m), continued from near the taut end upward in
    0.5 m steps (the table is not used)."""
    guess, d = None, cfg.taut_depth - 0.3
    while d > depth:
        sol = solve_tether(cfg, d, guess)
        guess = (sol.tension_stern, sol.theta_stern)
        d -= 0.5
    return solve_tether(cfg, depth, guess).F_c


def test_uncertainty_parameters_are_neutral_by_default():
    """With the defaults the outputs are eq. (21) by hand, before and after the times
    the payload and the current would switch: m = 100 kg, F_b = 0, full thrust, the
    body drag -0.5 rho k_h S |v| v, and the tether force of the direct solution at 10 m
    (not the table) for the one flow of 1.5 - (-1) = 2.5 m/s."""
    model = RovModel()
    thruster = Thruster()
    direct = _direct_force(RovParameters().tether(2.5), 10.0)
    for t in (0.0, 45.0, 70.0):  # t_current = 40 s, t_payload = 60 s
        model.t, model.y, model.v = t, -10.0, 0.2
        model.set_input(-0.3)
        F_h = -0.5 * 1025.0 * 1.5 * 0.5 * 0.2 * 0.2  # = -15.375 N
        assert model.F_h == pytest.approx(F_h, rel=1e-12)
        assert model.F_p == thruster.force(-0.3, 0.2)
        assert model.F_c == pytest.approx(direct, rel=1e-3)  # the table's 0.1 %
        assert model.a == pytest.approx((model.F_p + F_h + model.F_c) / 100.0, rel=1e-12)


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
    wet.t, wet.y, wet.v, wet.u = 1.0, base.y, base.v, base.u
    wet.evaluate()
    assert wet.a == pytest.approx((base.a * 100.0 - 124.3) / 140.0)  # and its weight down
    assert cur.F_c == pytest.approx(base.F_c * (1.5 / 2.5) ** 2, rel=0.02)  # drag ~ U^2
    assert eff.F_p == pytest.approx(0.7 * Thruster().force(0.5, eff.v))


def test_input_is_clamped():
    m = RovModel()
    assert m.set_input(1.7) is True and m.u == 1.0
    assert m.set_input(-0.2) is False and m.u == -0.2


@pytest.mark.parametrize("kw,name", [
    ({"m": 0.0}, "m"), ({"L_c": 44.0}, "L_c"), ({"D_c": -0.01}, "D_c"), ({"C_n": -1.0}, "C_n"),
    ({"rho": math.nan}, "rho"), ({"v_vg": -1.0}, "v_vg"), ({"y0": -30.0}, "y0"),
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
