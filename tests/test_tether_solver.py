"""The tether table's solver (plant/tether.py's shape family, plant/numerics.py) against
independent references: scipy's spline, closed-form ODE solutions, and the shooting
solver ``solve_tether`` (scipy ``solve_ivp`` + ``root`` in arc length) it replaced."""

from __future__ import annotations

import math
import re
import subprocess
import sys
import warnings

import numpy as np
import pytest

from plant.numerics import integrate, not_a_knot_spline
from plant.rov import tether_table
from plant.tether import TetherConfig, TetherSolveError, TetherTable, solve_tether


@pytest.mark.parametrize("n", [4, 5, 6, 70])
def test_spline_equals_scipys_not_a_knot_spline(n):
    from scipy.interpolate import CubicSpline

    rng = np.random.default_rng(n)
    h = 0.25
    f = np.cumsum(rng.normal(size=n)) * 10.0
    ref = CubicSpline(np.arange(n) * h, f, bc_type="not-a-knot").c
    ours = np.array(not_a_knot_spline(list(f), h)).T
    # Both solve the same linear system; rounding differs: 1e-12 of the values' scale.
    assert np.allclose(ours, ref, rtol=0.0, atol=1e-12 * np.abs(f).max())


def test_spline_needs_four_values():
    with pytest.raises(ValueError, match="at least 4 values"):
        not_a_knot_spline([1.0, 2.0, 3.0], 0.25)


def test_integration_against_closed_forms():
    """y' = y and the harmonic oscillator: the error stays within a few rtol per unit of
    growth (the control is per step, relative to |y|; 40 steps' worth of error for the
    exponential's 20 e-foldings, measured 4e-10), and exact() is as good as the steps
    while the Hermite interpolant is not (measured 3.8e-9 against 4.4e-11)."""
    rtol = 1e-10
    expo = integrate(lambda t, y: [y[0]], 0.0, [1.0], 20.0, rtol=rtol)
    assert expo.t[-1] == 20.0
    assert expo.y[-1][0] == pytest.approx(math.exp(20.0), rel=40 * 20 * rtol)
    osc = integrate(lambda t, y: [y[1], -y[0]], 0.0, [0.0, 1.0], -6.0, rtol=rtol)
    assert osc.span == (-6.0, 0.0)
    mids = [0.5 * (a + b) for a, b in zip(osc.t, osc.t[1:], strict=False)]
    exact = max(abs(osc.exact(t)[0] - math.sin(t)) for t in mids)
    interp = max(abs(osc(t)[0] - math.sin(t)) for t in mids)
    # The interpolant's own bound, h^4 / 384 times max |y^(4)| (1 here): 5e-9 for the
    # largest step, 0.037 rad (measured 3.8e-9); 1e-7 leaves room for other step choices.
    assert exact < 1e-9 < interp < 1e-7
    # Each interval is interpolated from its own two ends, the last one too: the
    # interpolant passes through every step's value (to rounding).
    for t, y in zip(osc.t, osc.y, strict=True):
        assert osc(t) == pytest.approx(y, rel=1e-15, abs=1e-15), t


def test_integration_stops_where_told():
    grow = integrate(lambda t, y: [y[0]], 0.0, [1.0], 100.0, rtol=1e-8, stop=lambda y: y[0] > 1e3)
    assert 1e3 < grow.y[-1][0] < 1e3 * math.exp(5.0) and grow.t[-1] < 100.0
    # y' = y^2 from 1 blows up at t = 1: the steps shrink below h_min before it.
    blow = integrate(lambda t, y: [y[0] ** 2], 0.0, [1.0], 2.0, rtol=1e-8, h_min=1e-9)
    assert 0.99 < blow.t[-1] < 1.0


def _shooting_forces(cfg: TetherConfig, depths: list[float],
                     via: list[float] = ()) -> list[float]:
    """``F_c`` at each depth by the shooting solver, continuing from the deepest through
    ``depths`` and ``via`` (its guess from the taut line holds only near the taut end)."""
    out, guess = {}, None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for d in sorted({*depths, *via}, reverse=True):
            sol = solve_tether(cfg, d, guess)
            guess = (sol.tension_stern, sol.theta_stern)
            out[d] = sol
    return [out[d] for d in depths]


@pytest.mark.parametrize("changes", [{}, {"U": 1.0}, {"L_c": 75.0}, {"L_c": 46.8},
                                     {"x_c": 30.0}, {"C_t": 0.0}, {"C_n": 2.0, "D_c": 0.01}])
def test_table_nodes_equal_the_shooting_solution(changes):
    """Every 4th node (and the deepest), against the shooting solver: a regression guard
    at 1e-7, ten times the worst measured over these parameter sets (2.4e-8, the
    shooting's own error: its DOP853 runs at rtol 1e-10 over some thousand steps)."""
    cfg = TetherConfig(**changes)
    table = TetherTable.build(cfg)
    picked = [*table.depths[::4], table.depths[-1]]
    forces = dict(zip(table.depths, table.forces, strict=True))
    for d, sol in zip(picked, _shooting_forces(cfg, picked), strict=True):
        assert forces[d] == pytest.approx(sol.F_c, rel=1e-7), d


def test_the_deepest_intervals_against_the_shooting_solution():
    """Near the taut end (15-20 kN, beyond F_break but where an overload is detected) the
    spline between nodes, against the shooting at each of the last three midpoints:
    within 1e-4, a regression guard (measured 5.6e-6 at worst; test_plant.py checks the
    midpoints up to 5 kN at the 0.1 % docs/model.md claims)."""
    cfg = TetherConfig()
    table = tether_table(cfg)
    for j in (-2, -3, -4):
        mid = 0.5 * (table.depths[j] + table.depths[j + 1])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ref = solve_tether(cfg, mid).F_c  # the taut guess converges this close
        assert table.force(mid) == pytest.approx(ref, rel=1e-4), mid


def test_the_table_continues_smoothly_beyond_its_nodes():
    """Above the shallowest node and below the deepest the force continues along the
    spline's end tangent: continuous in value (the same number from both sides) and in
    slope: one-sided differences over h, a thousandth of the end interval, agree to 1e-2
    (the spline's curvature changes its slope over h by about h / interval, times the
    few units by which the slope varies over an interval)."""
    table = tether_table(TetherConfig())
    ends = ((table.d_min, table.forces[0], table.depths[1] - table.depths[0]),
            (table.d_max, table.forces[-1], -(table.depths[-1] - table.depths[-2])))
    for d, node_force, interval in ends:
        h = 1e-3 * interval  # towards the inside
        f = table.force(d)
        assert f == pytest.approx(node_force, rel=1e-12)
        slope_in = (table.force(d + h) - f) / h
        slope_out = (f - table.force(d - h)) / h
        assert slope_out == pytest.approx(slope_in, rel=1e-2), d


def test_the_force_on_the_rov_is_the_line_tension_along_its_end():
    """F_c and F_x (aft positive) are the components of -T t at the ROV: |F| = T, and
    the family's and the shooting's agree (at 15 m, continuing from the taut end). The
    line, bowed aft by the flow, reaches the ROV heading forward and down: it pulls the
    vehicle up and aft (issue 13's 63-90 N aft)."""
    from plant.tether import _ShapeFamily

    cfg = TetherConfig()
    family = _ShapeFamily(cfg)
    p = family.first_guess(21.79)
    for d in (21.79, 21.5, 21.0, 20.0, 18.0, 15.0):
        sol, p = family.solve(d, p)
    shot = _shooting_forces(cfg, [15.0], via=[21.79, 21.5, 21.0, 20.0, 18.0])[0]
    for s in (sol, shot):
        assert math.hypot(s.F_c, s.F_x) == pytest.approx(s.tension_rov, rel=1e-12)
        assert 63.0 < s.F_x < 90.0 and s.F_c > 0.0
    assert sol.F_x == pytest.approx(shot.F_x, rel=1e-7)
    assert sol.tension_stern == pytest.approx(shot.tension_stern, rel=1e-7)


def test_the_table_ends_where_the_line_goes_slack():
    """With the defaults the nodes at 1.16 m and above fold at a point of near-zero
    tension (the shooting solver, independently: 5.5e-4 N against 50 N at the ROV); the
    table starts at the node below, 1.81 m (least tension 0.065 N, 1.3e-3 of the ROV's),
    and continues linearly above it."""
    cfg = TetherConfig()
    table = TetherTable.build(cfg)
    assert table.d_min == pytest.approx(1.8095864763, abs=1e-9)
    slack = 1.1561120144  # the node above
    above = _shooting_forces(cfg, [table.d_min, slack], via=table.depths[::2])
    assert above[0].tension_min > TetherTable.SLACK * above[0].tension_rov
    assert above[1].tension_min < TetherTable.SLACK * above[1].tension_rov
    slope = (table.forces[1] - table.forces[0]) / (table.depths[1] - table.depths[0])
    assert table.force(1.0) == pytest.approx(table.forces[0] - 0.81 * slope, rel=0.3)


def test_a_heavy_line_up_to_its_critical_angle():
    """w_c = 1 N/m: the normal drag balances the weight at -7.1 deg (chord depth 5.6 m).
    The shape family holds the nodes below it; the first node above it is shot instead,
    goes slack (its line folds) and ends the table at 6.3 m. The force there is small
    (-0.13 N): its error scales with the line's tension, not with its vertical part."""
    cfg = TetherConfig(w_c=1.0)
    table = TetherTable.build(cfg)
    assert 5.6 < table.d_min < 6.4
    picked = [table.depths[0], table.depths[len(table.depths) // 2], table.depths[-1]]
    forces = dict(zip(table.depths, table.forces, strict=True))
    shot = _shooting_forces(cfg, picked, via=table.depths[::2])
    for d, sol in zip(picked, shot, strict=True):
        assert forces[d] == pytest.approx(sol.F_c, rel=0.0, abs=1e-7 * sol.tension_rov), d


def test_no_normal_load_is_refused_by_name():
    with pytest.raises(TetherSolveError, match=re.escape(
            "the tether carries no normal load (C_n = 0 and w_c = 0): no equilibrium shape "
            "other than the straight line at the taut depth")):
        TetherTable.build(TetherConfig(C_n=0.0))


def test_a_depth_the_line_cannot_reach_is_a_shooting_failure_saying_by_how_much():
    # 22 m below a point 45 m aft is sqrt(45^2 + 22^2) = 50.09 m from the stern: a 50 m
    # line misses it by 0.09 m at the very least (straight towards it).
    with pytest.raises(TetherSolveError) as err:
        solve_tether(TetherConfig(), 22.0)
    found = re.fullmatch(r"tether equilibrium at depth 22 m did not converge "
                         r"\(miss ([0-9.e-]+) m\)", str(err.value))
    assert found, str(err.value)
    assert float(found.group(1)) >= math.hypot(45.0, 22.0) - 50.0 - 5e-4  # .3g rounding


def test_a_table_is_built_without_importing_scipy():
    """scipy's import alone costs 1-1.5 s on this project's machines: the plant's
    start-up must not pay it."""
    code = ("import sys; from plant.tether import TetherConfig, TetherTable; "
            "t = TetherTable.build(TetherConfig()); "
            "print(len(t.depths), 'scipy' in sys.modules, 'numpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.split() == ["68", "False", "False"]
