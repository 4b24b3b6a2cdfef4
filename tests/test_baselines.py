"""The baseline regulators on their own: PID rule and law, inverse dynamics."""

from __future__ import annotations

import math

import pytest
from scipy.optimize import brentq

from cosim.config import RunConfig
from cosim.plainloop import run_plain
from paramspec import ParameterError
from plant.propulsion import Thruster
from plant.rov import RovModel, RovParameters
from regulator.inverse import InverseDynamics, InverseParameters
from regulator.pid import PidParameters, PidRegulator, tune_pid
from task.signals import Task


def _hover(model: RovModel) -> float:
    """The control holding ``model`` at rest where it is (its net pull down there), by a
    root search."""
    return brentq(lambda u: model.thruster_force(u, 0.0) + model.F_c + model.ballast,
                  -1.0, 1.0)


def test_pid_defaults_are_the_stated_rule_for_the_nominal_plant():
    """b is the mean control effectiveness over the full command at rest: with the
    thrust-linearised drive that is also the mean of its two slopes at rest, 205 and
    126 N per unit (the request is linear in u each way)."""
    model = RovModel(RovParameters())  # at y0 = -10 m, trimmed there on 40 N of thrust
    b = (model.thruster_force(1.0) - model.thruster_force(-1.0)) / (2.0 * 100.0)
    assert b == pytest.approx(1.655, abs=1e-3)
    slopes = (model.dydu(0.5, 0.0), model.dydu(-0.5, 0.0))
    assert 0.5 * sum(slopes) == pytest.approx(b, rel=1e-6)
    rule = tune_pid(b, T_c=1.0, N=10.0)
    defaults = PidParameters()
    for name, value in rule.items():
        assert getattr(defaults, name) == pytest.approx(value, rel=1e-3), name


def test_pid_rule_places_the_three_poles():
    g = tune_pid(2.0, 0.5)
    # s^3 + b K_d s^2 + b K_p s + b K_i = (s + 2)^3 = s^3 + 6 s^2 + 12 s + 8
    assert (2.0 * g["K_d"], 2.0 * g["K_p"], 2.0 * g["K_i"]) == pytest.approx((6.0, 12.0, 8.0))
    with pytest.raises(ValueError, match="b"):
        tune_pid(0.0, 1.0)


def test_pid_steps_by_hand_no_derivative_kick_and_held_integral():
    p = PidParameters(K_p=2.0, K_i=0.5, K_d=1.0, T_f=0.1, T_delta=0.01, u_min=-5, u_max=5)
    pid = PidRegulator(p)
    assert pid.step(1.0, 0.0) == pytest.approx(2.0)  # P only: the filter starts at y
    # e_i = 0.01; y_f = 0 + (0.2 - 0) * 0.1 after the next step's input
    assert pid.evaluate(1.0, 0.2) == pytest.approx(2.0 * 0.8 + 0.5 * 0.01 - 1.0 * 0.2 / 0.1)
    pid.advance()
    # A task step moves u by K_p * step only: the derivative acts on y.
    before = pid.evaluate(1.0, 0.2)
    assert pid.evaluate(2.0, 0.2) - before == pytest.approx(2.0)
    sat = PidRegulator(PidParameters())
    sat.step(10.0, 0.0)
    assert sat.saturated and sat.e_i == 0.0  # held while saturated
    with pytest.raises(ParameterError, match="T_f"):
        PidRegulator(PidParameters(T_f=0.0))


def test_thruster_inverse_is_exact():
    t = Thruster()
    for F in (-125.0, -60.0, -3.0, 0.0, 0.5, 1.0, 2.0, 80.0, 204.0):
        for v in (-0.8, -0.2, 0.0, 0.3, 0.8):
            assert t.force(t.control_for(F, v), v) == pytest.approx(F, abs=1e-9)


def test_inverse_dynamics_holds_the_hover_and_follows_the_reference_model():
    ctrl = InverseDynamics()
    for depth in (10.0, 12.5):  # trimmed at 10 m on 40 N; 93 N more pull up at 12.5 m
        model = RovModel(RovParameters(y0=-depth))
        assert ctrl.evaluate(-depth, -depth, 0.0) == pytest.approx(_hover(model), abs=1e-9)
    assert RovModel().thruster_force(ctrl.evaluate(-10.0, -10.0, 0.0)) == pytest.approx(40.0)
    # A small step that never saturates: with the exact model the loop is the reference
    # model, e(t) = e0 (1 + t/T_r) exp(-t/T_r), up to the 1 ms sample-and-hold.
    res = run_plain(RunConfig(task=Task(kind="step", y_g0=-10.0, A=0.3, f=0.01), duration=20.0),
                    "inverse")
    assert not res["saturated"].any()
    t, y = res.time, res["y"]
    ref = -9.7 - 0.3 * (1.0 + t / 2.0) * math.e ** (-t / 2.0)
    # The hold lags the control by T_delta/2 on average: at the reference model's peak
    # speed e0/(e T_r) = 0.055 m/s that is 2.8e-5 m of position. Measured 4.0e-5 m; the
    # bound (1e-4) would fail a model error of a few per cent.
    assert abs(y[1:] - ref[1:]).max() < 1e-4


def test_inverse_dynamics_model_parameters_are_checked():
    with pytest.raises(ParameterError, match="L_c"):
        InverseDynamics(InverseParameters(L_c=30.0, towed=False))
    with pytest.raises(ParameterError, match="trim_depth"):
        InverseDynamics(InverseParameters(L_c=9.0))
