"""The towed configuration (issue 13): the tether carries the ROV's drag, x_c follows.

References: the shooting solution in arc length (scipy ``solve_ivp`` + ``root``, a
different method from the table's shape family) and hand computations of the balance.
"""

from __future__ import annotations

import math

import pytest

from paramspec import ParameterError
from plant.rov import RovModel, RovParameters, tether_table
from plant.tether import TetherConfig, solve_tether

#: The default towed flow: 0.5 rho C_dx A_x U^2 = 0.5 x 1025 x 1.2 x 0.25 x 2.5^2 N.
DRAG_N = 0.5 * 1025.0 * 1.2 * 0.25 * 2.5**2


def test_the_default_tether_carries_the_rov_s_drag():
    p = RovParameters()
    assert p.towed
    assert p.tether(p.U_before).drag_x == pytest.approx(DRAG_N, rel=1e-15)  # 960.9 N


@pytest.mark.parametrize("depth", [2.5, 7.5, 10.0, 12.5, 20.0])
def test_the_towed_table_is_the_shooting_solution(depth):
    """The table's force and offset against the shooting solution at the same drag: the
    line's horizontal pull at the ROV is then the drag (to the solver's 1e-12), and the
    table agrees to the 0.1 % its spline claims (measured: 2e-7 at these depths)."""
    p = RovParameters()
    cfg = p.tether(p.U_before)
    shot = solve_tether(cfg, depth)
    assert -shot.F_x == pytest.approx(DRAG_N, rel=1e-9)  # F_x: on the ROV, aft positive
    table = tether_table(cfg)
    assert table.force(depth) == pytest.approx(shot.F_c, rel=1e-3)
    assert table.offset(depth) == pytest.approx(shot.x_rov, abs=1e-3)
    # The line is nearly straight: its chord is its length less a little sag (0.5 % at
    # 20 m).
    assert math.hypot(shot.x_rov, depth) == pytest.approx(p.L_c, rel=1e-2)


def test_towed_forces_at_the_paper_s_depths():
    """The numbers docs/model.md gives (regression guard, measured 2026-12-17):
    178.34 / 257.89 / 351.32 N at 7.5 / 10 / 12.5 m, x = 49.43 / 48.97 / 48.37 m."""
    table = tether_table(RovParameters().tether(2.5))
    for depth, force, x in ((7.5, 178.34, 49.429), (10.0, 257.89, 48.972),
                            (12.5, 351.32, 48.368)):
        assert table.force(depth) == pytest.approx(force, abs=0.01)
        assert table.offset(depth) == pytest.approx(x, abs=1e-3)


def test_the_default_rov_hovers_at_its_trim_depth_on_the_trim_thrust():
    """A real equilibrium: on its 40 N of trim thrust the towed, ballasted ROV stays where
    it starts (its ballast is minus the tether's pull there and the trim thrust, so the
    net force is zero to rounding); with no thrust it sinks at 40 N / 100 kg."""
    model = RovModel()
    pull = tether_table(model.params.tether(2.5)).force(10.0)
    assert model.ballast == pytest.approx(-pull - 40.0, rel=1e-15)
    assert model.a == pytest.approx(-0.4, rel=1e-12)  # u = 0
    u = model.control_for(40.0)
    assert model.thruster_force(u) == pytest.approx(40.0, rel=1e-13)
    model.set_input(u)
    assert abs(model.a) < 1e-12
    for k in range(10_000):
        model.advance(k * 1e-3, 1e-3)
    assert model.y == pytest.approx(-10.0, abs=1e-9) and abs(model.v) < 1e-9


def test_the_held_configuration_has_no_ballast():
    """towed = false: x_c = 45 m, no ballast, the tether's 41.5 N at 10 m pulls the ROV
    up from rest (the paper's configuration)."""
    model = RovModel(RovParameters(towed=False))
    assert model.ballast == 0.0
    assert model.F_c == pytest.approx(41.48, abs=0.01)
    assert model.a == pytest.approx(41.48 / 100.0, abs=1e-4)
    assert tether_table(TetherConfig()).offset(10.0) == 45.0


def test_the_current_change_changes_the_drag_the_tether_carries():
    p = RovParameters(dv_wg=1.0)
    assert p.tether(p.U_after).drag_x == pytest.approx(DRAG_N * (1.5 / 2.5) ** 2, rel=1e-12)


def test_trim_depth_beyond_the_tether_is_refused():
    with pytest.raises(ParameterError, match=r"trim_depth = 60.0 m is invalid: valid is \[0, L_c"):
        RovModel(RovParameters(trim_depth=60.0))
