"""Bounded work: a setting whose initialization would run for minutes or more is refused
at once, naming its parameter and its valid range; a solver failure at initialization is
an FMI error with its message, never fmi2Fatal."""

from __future__ import annotations

import dataclasses
import math
import time

import pytest
from fmpy.fmi1 import FMICallException
from fmpy_driver import open_slave
from patience import hang_guard

from paramspec import ParameterError
from plant.rov import RovParameters
from plant.tether import TetherTable, solve_tether
from plant.tether_dynamic import SETTLE_WORK_MAX, check


@pytest.mark.parametrize("towed", [True, False])
@pytest.mark.parametrize("L_c", [1e9, 1e6, 2000.0])
def test_a_tether_too_long_to_tabulate_is_refused_at_once(L_c, towed):
    t0 = time.perf_counter()
    with pytest.raises(ParameterError, match=r"L_c = .* m is invalid: valid is \(") as info:
        RovParameters(L_c=L_c, towed=towed).validate()
    assert time.perf_counter() - t0 < hang_guard(0.05)  # closed form: no grid is made
    # The range's end is the longest line within the bound: it passes, a little more not.
    longest = float(str(info.value).split("]")[0].rsplit(", ", 1)[1])
    RovParameters(L_c=longest * (1 - 1e-4), towed=towed).validate()
    with pytest.raises(ParameterError, match="L_c"):
        RovParameters(L_c=longest * (1 + 1e-3), towed=towed).validate()


def test_node_count_is_the_grid_build_uses():
    """The closed form against the grid build walks (its q steps, counted here by hand):
    the 50 m towed line's grid and a 150 m one's."""
    for L_c in (50.0, 150.0):
        p = RovParameters(L_c=L_c)
        cfg = p.tether(p.U_before)
        dt, ds = cfg.taut_depth, TetherTable.D_S
        reach = min(math.sin(math.atan(20000.0 / cfg.drag_x)), TetherTable.TOWED_REACH)
        u, u_end, n = -math.log1p(-0.5 / dt), -math.log1p(-reach), 1
        q = 0.5 / ds + u
        while u < u_end:  # the grid's own walk, Newton per node as build does it
            q += 0.25
            for _ in range(50):
                step = (q - (-dt * math.expm1(-u) / ds + u)) / (dt * math.exp(-u) / ds + 1.0)
                u += step
            n += 1
        assert abs(TetherTable.node_count(cfg) - n) <= 1.0


@pytest.mark.parametrize("L_c", [150.0, 1173.0])
def test_a_long_towed_line_is_tabulated(L_c):
    """From about 130 m the straight-line first guess misses; the table is seeded by a
    shooting solve and still agrees with shooting (the independent solver) along it.
    Regression guard: 1e-6 relative, measured 9.5e-9 at 150 m and 7.8e-9 at 1173 m (the
    table's spline between its nodes)."""
    p = RovParameters(L_c=L_c)
    p.validate()
    cfg = p.tether(p.U_before)
    table = TetherTable.build(cfg)
    guess = None  # shooting continued upward, each depth from the one below it
    top = 0.99 * table.d_max  # deeper, the force passes F_max: the table continues linearly
    for depth in [top * 0.7**i for i in range(20) if top * 0.7**i > 10.0] + [10.0]:
        sol = solve_tether(cfg, depth, guess)
        guess = (sol.tension_stern, sol.theta_stern)
        assert table.force(depth) == pytest.approx(sol.F_c, rel=1e-6), depth


def test_a_tether_step_too_fine_to_settle_in_minutes_is_refused():
    cfg = RovParameters(tether_model=1).dynamic_tether()
    for dt in (1e-9, 1e-8):
        with pytest.raises(ParameterError, match=r"tether_dt = .* s is invalid: valid is \[3\.75e-06"):
            check(dataclasses.replace(cfg, dt=dt))
    least = cfg.segments * 300.0 / SETTLE_WORK_MAX
    check(dataclasses.replace(cfg, dt=least))  # the range's own end passes
    # The most segments at their largest stable step are within the bound.
    most = dataclasses.replace(cfg, segments=400)
    check(dataclasses.replace(most, dt=most.step_max()))


@pytest.mark.parametrize(("fmu", "parameters", "name"), [
    ("RovPlant.fmu", {"L_c": 1e9}, "L_c"),
    ("InverseDynamics.fmu", {"L_c": 1e6}, "L_c"),
    ("InverseDynamics.fmu", {"L_c": 1e9}, "L_c"),
    ("RovPlant.fmu", {"tether_model": 1, "tether_dt": 1e-9}, "tether_dt"),
])
def test_the_fmus_refuse_it_with_an_error_not_a_fatal(fmu_dir, fmu, parameters, name):
    messages = []
    t0 = time.perf_counter()
    with pytest.raises(FMICallException, match="fmi2ExitInitializationMode failed with "
                                               "status 3"):
        with open_slave(fmu_dir / fmu, parameters=parameters, messages=messages):
            pass
    assert time.perf_counter() - t0 < hang_guard(0.5)
    errors = [m[3] for m in messages if m[1] == 3]
    assert errors and f"parameter {name} = " in errors[0], messages
    assert not [m for m in messages if m[1] == 4]
