"""Criteria (13), (14) and the ``tune`` command."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from regulator.tuning import InfeasibleTuningError, alpha2_range_from_map, tune, tune_from_map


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
    # alpha_2 in [0.297, 1.052] s^2/m, k in [26.3, 2966] 1/m, k = 26.4, h = 18.9 1/s.
    assert f"{js['alpha2_min']:.3f}" == "0.297" and f"{js['alpha2_max']:.3f}" == "1.052"
    assert f"{js['k_min']:.3g}" == "26.3" and f"{js['k_max']:.4g}" == "2966"
    assert f"{js['k']:.3g}" == "26.4" and f"{js['h']:.3g}" == "18.9"
    # Criteria (13), (14) by hand from the printed alpha_2 range (T_r = 2 s, c = n = 10,
    # T_delta = 1 ms, zeta = 1): k_min = c^2 max/T_r^2, k_max = min/(n T_delta)^2,
    # h = 2 zeta sqrt(k / min).
    a_lo, a_hi = js["alpha2_min"], js["alpha2_max"]
    assert js["k_min"] == pytest.approx(100 * a_hi / 4, rel=1e-12)
    assert js["k_max"] == pytest.approx(a_lo / 1e-4, rel=1e-12)
    assert js["h"] == pytest.approx(2 * (js["k"] / a_lo) ** 0.5, rel=1e-12)
    assert js["sigma"] == 1.0
