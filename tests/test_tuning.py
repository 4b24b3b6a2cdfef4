"""Criteria (13), (14) and the ``tune`` command."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from paramspec import ParameterError
from regulator.tuning import (
    DEFAULT_U_GRID,
    DEFAULT_V_GRID,
    InfeasibleTuningError,
    alpha2_range_from_map,
    tune,
    tune_from_map,
)


def test_paper_numbers():
    r = tune((0.22, 0.9904), T_r=2, c=10, n=10, T_delta=0.001, zeta=1)
    assert r.k_min == pytest.approx(24.76)
    assert r.k_max == pytest.approx(2200.0)
    assert r.k == 24.8
    assert round(r.h, 1) == 21.2
    assert r.sigma == 1.0


def test_negative_alpha_gives_negative_sigma():
    r = tune((-0.22, -0.9904))
    assert r.sigma == -1.0 and r.k_min == pytest.approx(24.76)


def test_infeasible_names_the_inequality_and_the_fix():
    with pytest.raises(InfeasibleTuningError, match=r"criterion \(13\).*T_delta <= 0.009428 s"):
        tune((0.22, 0.99), T_delta=0.01)


def test_chosen_k_outside_range_is_an_error():
    with pytest.raises(InfeasibleTuningError, match=r"k = 5000 1/m violates"):
        tune((0.22, 0.99), k=5000)


def test_sign_change_violates_the_rule_of_signs():
    with pytest.raises(InfeasibleTuningError, match="rule of signs"):
        tune((-0.2, 0.5))
    with pytest.raises(InfeasibleTuningError, match="changes sign"):
        alpha2_range_from_map(lambda u, v: u)


def test_from_a_map():
    # y'' = 3 u^2 sign(u) + v: dy''/du = 6|u|, alpha_2 in [1/6, 1/0.6]
    r = tune_from_map(lambda u, v: 6.0 * abs(u))
    assert r.alpha2_min == pytest.approx(1 / 6)
    assert r.alpha2_max == pytest.approx(1 / 0.6)
    assert r.k_min == pytest.approx(100 * (1 / 0.6) / 4)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True, text=True)


def test_cli_tune_prints_the_paper_numbers():
    base = ["tune", "--alpha2", "0.22", "0.9904", "--Tr", "2", "--c", "10", "--n", "10",
            "--dt", "0.001", "--zeta", "1"]
    out = _cli(*base)
    assert out.returncode == 0, out.stderr
    assert "k in [24.76, 2200] 1/m" in out.stdout
    out = _cli(*base, "--k", "24.8")
    assert "k = 24.8 1/m" in out.stdout and "h = 21.2 1/s" in out.stdout
    js = json.loads(_cli(*base, "--k", "24.8", "--json").stdout)
    assert js["k_min"] == pytest.approx(24.76) and js["k_max"] == pytest.approx(2200)
    assert js["k"] == 24.8 and round(js["h"], 1) == 21.2 and js["alpha2_max"] == 0.9904


def test_cli_tune_infeasible_is_one_line_exit_2():
    out = _cli("tune", "--alpha2", "0.22", "0.99", "--dt", "0.01")
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr
    assert "criterion (13)" in out.stderr


def test_cli_tune_plant():
    out = _cli("tune", "--plant", "--json")
    assert out.returncode == 0, out.stderr
    js = json.loads(out.stdout)
    # Regression guard on the README's and docs/model.md's numbers, as printed there:
    # alpha_2 in [0.276, 1.484] s^2/m on the continuum of the paper's domain, through the
    # thrust-linearised drive, where the thrust follows the command (94.0 % of the grid),
    # k in [37.1, 2764] 1/m, k = 37.1, h = 23.2 1/s; the smallest alpha_2 at u = 0.1,
    # v = -1 m/s, the largest at u = -0.1, v = -0.406 m/s (where the thrust stops
    # following the command).
    assert f"{js['alpha2_min']:.3f}" == "0.276" and f"{js['alpha2_max']:.3f}" == "1.484"
    assert f"{js['k_min']:.3g}" == "37.1" and f"{js['k_max']:.4g}" == "2764"
    assert f"{js['k']:.3g}" == "37.1" and f"{js['h']:.3g}" == "23.2"
    assert f"{js['excluded']:.3f}" == "0.060"
    assert js["alpha2_min_at"] == pytest.approx([0.1, -1.0], abs=1e-9)
    assert js["alpha2_max_at"] == pytest.approx([-0.1, -0.4063], abs=1e-4)
    # Criteria (13), (14) by hand from the printed alpha_2 range (T_r = 2 s, c = n = 10,
    # T_delta = 1 ms, zeta = 1): k_min = c^2 max/T_r^2, k_max = min/(n T_delta)^2,
    # h = 2 zeta sqrt(k / min).
    a_lo, a_hi = js["alpha2_min"], js["alpha2_max"]
    assert js["k_min"] == pytest.approx(100 * a_hi / 4, rel=1e-12)
    assert js["k_max"] == pytest.approx(a_lo / 1e-4, rel=1e-12)
    assert js["h"] == pytest.approx(2 * (js["k"] / a_lo) ** 0.5, rel=1e-12)
    assert js["sigma"] == 1.0
    text = _cli("tune", "--plant", "--plant-preset", "paper")
    assert "alpha2 in [0.2764, 1.484] s^2/m" in text.stdout and "k = 37.1 1/m" in text.stdout


#: A map d y''/d u whose extremes over u in [0.1, 1], v in [-1, 1] are known in closed
#: form: a paraboloid with its top inside the box, off every grid point, and the domain
#: cut by a disk around the far corner (as the overrun propeller cuts ours), so that its
#: lowest value is where the disk's edge meets the box's edge v = -1.
_TOP = (0.237, 0.213)
_CUT = math.sqrt(0.1)  # radius of the disk around (1, -1) left out


def _paraboloid(u: float, v: float) -> float:
    return 4.0 - 1.5 * ((u - _TOP[0]) ** 2 + (v - _TOP[1]) ** 2)


def _outside_the_cut(u: float, v: float) -> bool:
    return (u - 1.0) ** 2 + (v + 1.0) ** 2 > _CUT**2


def test_the_continuum_extremes_of_a_map_known_in_closed_form():
    """Its largest d y''/d u is 4 at the top (alpha_2 = 0.25); the smallest on the box's
    edge v = -1 where the cut begins, u = 1 - sqrt(0.1), the farthest point of the domain
    from the top (farther than the corner (0.1, -1)). The grid alone misses both (it is a
    bound, not the answer)."""
    from regulator.tuning import Domain, alpha2_over

    found = alpha2_over(_paraboloid, Domain(((0.1, 1.0),), (-1.0, 1.0)), _outside_the_cut)
    u_low = 1.0 - _CUT
    assert found.smallest == pytest.approx(0.25, rel=1e-12)
    assert found.at_smallest == pytest.approx(_TOP, abs=1e-5)
    assert found.largest == pytest.approx(1.0 / _paraboloid(u_low, -1.0), rel=1e-10)
    assert found.at_largest == pytest.approx((u_low, -1.0), abs=1e-9)
    assert found.grid_smallest > found.smallest * (1 + 1e-5)  # measured 6.7e-5 above
    assert found.grid_largest < found.largest * (1 - 1e-3)  # measured 3.4e-3 below
    assert 0.0 < found.excluded < 0.1


def test_a_map_of_negative_sign_keeps_it_and_a_sign_change_is_refused():
    from regulator.tuning import alpha2_over

    found = alpha2_over(lambda u, v: -_paraboloid(abs(u), v))  # the paper's domain
    assert found.smallest == pytest.approx(-0.25, rel=1e-12) and found.largest < 0.0
    assert tune_from_map(lambda u, v: -_paraboloid(abs(u), v)).sigma == -1.0
    with pytest.raises(InfeasibleTuningError, match="changes sign"):
        alpha2_over(lambda u, v: u)


@pytest.mark.parametrize("drive", [0, 1])
def test_the_plants_extremes_agree_with_a_dense_independent_search(drive):
    """The plant's d y''/d u (both drives) against a search that shares nothing with the
    optimiser: a 201 x 201 grid per box, then around its six best points three levels of
    21 x 21 grids, each a tenth of the last's spacing (to 1e-5 of the domain), where the
    thrust follows the command. 1e-3 relative (measured: 3e-5 and 2e-11)."""
    from plant.rov import RovModel, RovParameters
    from regulator.tuning import alpha2_over

    model = RovModel(RovParameters(drive=drive))
    found = alpha2_over(model.dydu, where=model.thrust_follows)
    dense = _dense_extremes(model.dydu, model.thrust_follows)
    assert found.smallest == pytest.approx(dense[0], rel=1e-3)
    assert found.largest == pytest.approx(dense[1], rel=1e-3)


def _dense_extremes(dydu, where, n: int = 201, keep: int = 6, levels: int = 3):
    """(min, max) alpha_2 by nested grids over the paper's domain."""
    result = []
    for largest_g in (True, False):
        best = []
        for lo, hi in ((-1.0, -0.1), (0.1, 1.0)):
            hu, hv = (hi - lo) / (n - 1), 2.0 / (n - 1)
            cells = [(abs(dydu(lo + i * hu, -1.0 + j * hv)), lo + i * hu, -1.0 + j * hv)
                     for i in range(n) for j in range(n) if where(lo + i * hu, -1.0 + j * hv)]
            cells.sort(reverse=largest_g)
            cand = cells[:keep]
            for level in range(1, levels + 1):
                su, sv = hu / 10 ** (level - 1), hv / 10 ** (level - 1)
                nxt = []
                for _, u0, v0 in cand:
                    for a in range(21):
                        for b in range(21):
                            u = min(max(u0 - su + su * a / 10, lo), hi)
                            v = min(max(v0 - sv + sv * b / 10, -1.0), 1.0)
                            if where(u, v):
                                nxt.append((abs(dydu(u, v)), u, v))
                nxt.sort(reverse=largest_g)
                cand = nxt[:keep]
            best.append(cand[0][0])
        result.append(1.0 / (max(best) if largest_g else min(best)))
    return tuple(result)


def test_every_field_by_hand_with_the_default_criteria():
    """Defaults T_r = 2 s, c = n = 10, T_delta = 1 ms, zeta = 1: (13) k_min = 100 * 0.9904/4
    = 24.76, k_max = 0.22/1e-4 = 2200 1/m; k = 24.8 (k_min rounded up to 3 figures);
    (14) h = 2 sqrt(24.8/0.22); T_u = sqrt(|alpha_2|/k) at both ends."""
    r = tune((0.9904, 0.22))  # either order
    assert (r.alpha2_min, r.alpha2_max, r.T_r, r.c, r.n, r.T_delta, r.zeta) == (
        0.22, 0.9904, 2.0, 10.0, 10.0, 0.001, 1.0)
    assert r.k_min == pytest.approx(24.76, rel=1e-15) and r.k_max == pytest.approx(2200.0)
    assert r.k == 24.8 and r.sigma == 1.0
    assert r.h == pytest.approx(2.0 * math.sqrt(24.8 / 0.22), rel=1e-15)
    assert r.T_u_max == pytest.approx(math.sqrt(0.9904 / 24.8), rel=1e-15)
    assert r.T_u_min == pytest.approx(math.sqrt(0.22 / 24.8), rel=1e-15)
    assert r.as_dict()["h"] == r.h and len(r.as_dict()) == 17 and r.excluded == 0.0
    assert r.alpha2_min_at is None and r.alpha2_max_at is None  # a given range
    z = tune((0.22, 0.9904), zeta=2.0)  # (14) is linear in zeta
    assert z.h == pytest.approx(2.0 * r.h, rel=1e-15)


def test_the_default_k_is_k_min_rounded_up_but_never_beyond_k_max():
    assert tune((1.0, 1.0), T_r=math.sqrt(100 / 24.8)).k == 24.8  # k_min = 24.8: kept
    assert tune((1.0, 1.0), T_r=math.sqrt(100 / 24.81)).k == 24.9  # 24.81 -> 24.9
    assert tune((1.0, 1.0), T_r=math.sqrt(100 / 0.0012341)).k == 0.00124
    # k_min = 9999.0 rounds up to 10000, past k_max = 1/(n^2 T_delta^2) = 9999.8: k_max.
    r = tune((1.0, 1.0), T_r=math.sqrt(100 / 9999.0), n=math.sqrt(100 / 0.99998))
    assert r.k == r.k_max == pytest.approx(9999.8)
    # Both ends of [k_min, k_max] are valid choices.
    lo = tune((0.22, 0.9904), k=24.76)
    hi = tune((0.22, 0.9904), k=2200.0)
    assert (lo.k, hi.k) == (24.76, 2200.0)


def test_a_negative_map_keeps_its_signed_extremes():
    # d y''/d u = -(1 + |u|) on u in {0.1, 1, -0.5}: alpha_2 from -1/2 to -1/1.1 s^2/m.
    lo, hi = alpha2_range_from_map(lambda u, v: -(1.0 + abs(u)), [0.1, 1.0, -0.5], [0.0])
    assert (lo, hi) == (-0.5, -1.0 / 1.1)
    r = tune((lo, hi))
    assert r.sigma == -1.0 and (r.alpha2_min, r.alpha2_max) == (0.5, 1.0 / 1.1)


@pytest.mark.parametrize("call,kind,message", [
    (lambda: tune((0.0, 1.0)), ParameterError,
     "parameter alpha2 = (0.0, 1.0) s^2/m is invalid: valid is two finite non-zero values"),
    (lambda: tune((math.nan, 1.0)), ParameterError,
     "parameter alpha2 = (nan, 1.0) s^2/m is invalid: valid is two finite non-zero values"),
    (lambda: tune((0.22, 0.99), T_r=-1), ParameterError,
     "parameter T_r = -1 is invalid: valid is (0, inf)"),
    (lambda: tune((0.22, 0.99), c=0), ParameterError,
     "parameter c = 0 is invalid: valid is (0, inf)"),
    (lambda: tune((0.22, 0.99), n=math.inf), ParameterError,
     "parameter n = inf is invalid: valid is (0, inf)"),
    (lambda: tune((0.22, 0.99), T_delta="x"), ParameterError,
     "parameter T_delta = 'x' is invalid: valid is (0, inf)"),
    (lambda: tune((0.22, 0.99), zeta=0), ParameterError,
     "parameter zeta = 0 is invalid: valid is (0, inf)"),
    (lambda: tune((0.22, 0.99), k=-1), ParameterError,
     "parameter k = -1 is invalid: valid is (0, inf)"),
    (lambda: tune((1e-300, 1e-300), T_r=1e300), ParameterError,
     "criterion (13) bound k_min = 0.0 1/m is invalid: valid is (0, inf): change T_r, c, n "
     "or T_delta by fewer orders of magnitude"),
    (lambda: tune((1e300, 1e300), T_delta=1e-300, n=1e-300), ParameterError,
     "criterion (13) bound k_max = inf 1/m is invalid: valid is (0, inf): change T_r, c, n "
     "or T_delta by fewer orders of magnitude"),
    # The fixes by hand: T_delta <= sqrt(0.22/(100 * 24.75)) = 0.009428 s, T_r >= c n
    # T_delta sqrt(0.99/0.22) = 2.121 s, c n <= (T_r/T_delta) sqrt(0.22/0.99) = 94.28.
    (lambda: tune((0.22, 0.99), T_delta=0.01), InfeasibleTuningError,
     "criterion (13) has no solution: k_min = c^2 max|alpha2|/T_r^2 = 24.75 1/m exceeds "
     "k_max = min|alpha2|/(n^2 T_delta^2) = 22 1/m; to fix, use T_delta <= 0.009428 s, or "
     "T_r >= 2.121 s, or smaller c or n (c*n <= 94.28)"),
    (lambda: tune((0.22, 0.99), k=5000), InfeasibleTuningError,
     "k = 5000 1/m violates criterion (13): valid is [24.75, 2200] 1/m"),
    (lambda: tune((0.22, 0.99), k=24.7), InfeasibleTuningError,
     "k = 24.7 1/m violates criterion (13): valid is [24.75, 2200] 1/m"),
    (lambda: tune((-0.2, 0.5)), InfeasibleTuningError,
     "alpha2 changes sign over the domain (-0.2 .. 0.5 s^2/m): the rule of signs (3) needs "
     "d y''/d u of one sign; shrink the domain or change the actuator"),
    (lambda: alpha2_range_from_map(lambda u, v: u, [1.0, -1.0], [0.5]), InfeasibleTuningError,
     "d y''/d u changes sign (at u = -1, v = 0.5 m/s it is -1): the rule of signs (3) cannot "
     "hold over this domain"),
    (lambda: alpha2_range_from_map(lambda u, v: 0.0, [1.0], [0.5]), InfeasibleTuningError,
     "d y''/d u = 0.0 at u = 1, v = 0.5 m/s: alpha_2 is unbounded there"),
    (lambda: alpha2_range_from_map(lambda u, v: math.inf, [1.0], [0.5]), InfeasibleTuningError,
     "d y''/d u = inf at u = 1, v = 0.5 m/s: alpha_2 is unbounded there"),
    (lambda: alpha2_range_from_map(lambda u, v: 1.0, [], [0.5]), ParameterError,
     "tuning sampling grid = 'empty' is invalid: valid is at least one (u, v) point"),
])
def test_each_refusal_says_exactly_what_and_how_to_fix_it(call, kind, message):
    with pytest.raises(kind) as err:
        call()
    assert str(err.value) == message


def test_the_default_grids_are_the_papers_domain():
    # u in [-1, -0.1] and [0.1, 1] (46 points each, 0.02 apart), v in [-1, 1] m/s (41).
    u, v = DEFAULT_U_GRID, DEFAULT_V_GRID
    assert len(u) == 92 and len(v) == 41
    assert u[:46] == pytest.approx([-1.0 + 0.02 * i for i in range(46)], abs=1e-15)
    assert u[46:] == pytest.approx([0.1 + 0.02 * i for i in range(46)], abs=1e-15)
    assert v == pytest.approx([-1.0 + 0.05 * i for i in range(41)], abs=1e-15)


def test_a_speed_dependent_map_and_criteria_pass_through():
    # d y''/d u = 2 + v on u = +-0.5, v in {0, 0.5}: alpha_2 from 1/2.5 to 1/2 s^2/m.
    r = tune_from_map(lambda u, v: 2.0 + v, u_grid=[-0.5, 0.5], v_grid=[0.0, 0.5],
                      T_r=4.0, c=2.0, n=5.0, T_delta=0.01)
    assert (r.alpha2_min, r.alpha2_max) == pytest.approx((0.4, 0.5), rel=1e-15)
    assert (r.T_r, r.c, r.n, r.T_delta) == (4.0, 2.0, 5.0, 0.01)
    assert r.k_min == pytest.approx(4.0 * 0.5 / 16.0) and r.k_max == pytest.approx(
        0.4 / (25 * 1e-4))


def test_criterion_13_at_equality_and_just_beyond_k_max():
    # c = n = 2, T_delta = 0.5 s, T_r = 2 s, alpha_2 = 1: k_min = 4/4 = 1 = 1/(4 * 0.25)
    # = k_max exactly (binary-exact numbers): one valid k, not an infeasible criterion.
    r = tune((1.0, 1.0), T_r=2.0, c=2.0, n=2.0, T_delta=0.5)
    assert r.k_min == r.k_max == r.k == 1.0
    with pytest.raises(InfeasibleTuningError, match=r"k = 2222 1/m violates"):
        tune((0.22, 0.9904), k=2222.0)  # 1 % above k_max = 2200
