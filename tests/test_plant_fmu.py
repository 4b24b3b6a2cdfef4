"""RovPlant.fmu driven through fmpy, against the plain model."""

from __future__ import annotations

import math

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy_driver import open_slave

from plant.rov import RovModel, RovParameters

OUT = ["y", "v", "a", "F_p", "F_h", "F_c"]


def test_interface_and_units(plant_fmu):
    md = read_model_description(str(plant_fmu))
    v = {x.name: x for x in md.modelVariables}
    units = {"u": "1", "y": "m", "v": "m/s", "a": "m/s2", "F_p": "N", "F_h": "N", "F_c": "N",
             "m": "kg", "rho": "kg/m3", "S": "m2", "k_u": "V", "L_c": "m", "D_c": "m",
             "w_c": "N/m", "v_vg": "m/s", "F_break": "N", "y0": "m", "v0": "m/s",
             "m_payload": "kg", "t_payload": "s", "eta_T": "1", "dv_wg": "m/s"}
    for name, unit in units.items():
        assert v[name].unit == unit, name
    assert v["u"].causality == "input" and float(v["u"].min) == -1 and float(v["u"].max) == 1
    assert v["tether_overload"].type == "Boolean"
    assert v["tether_overload"].variability == "discrete"
    for name in ("C_n", "C_t", "x_c", "F_b", "k_h"):
        assert v[name].causality == "parameter"


@pytest.mark.parametrize("params", [{}, {"m_payload": 40.0, "t_payload": 1.0, "L_c": 70.0}])
def test_outputs_equal_the_plain_model(plant_fmu, params):
    model = RovModel(RovParameters(**params))
    with open_slave(plant_fmu, parameters=params) as (s, vr):
        out_vr = [vr[x] for x in OUT]
        assert s.getReal(out_vr) == [getattr(model, x) for x in OUT]  # valid after init
        for k in range(2000):
            u = 0.8 * math.sin(0.004 * k) - 0.3
            s.setReal([vr["u"]], [u])
            model.set_input(u)
            got = s.getReal(out_vr)
            want = [getattr(model, x) for x in OUT]
            assert max(abs(g - w) for g, w in zip(got, want, strict=True)) <= 1e-12, k
            s.doStep(k * 0.001, 0.001)
            model.advance(k * 0.001, 0.001)


def test_the_fmus_outputs_obey_eq_21_by_hand(plant_fmu):
    """Independent of the bundled model: on the FMU's own outputs, the drag is
    -0.5 rho k_h S |v| v (Table-1: 1025 kg/m3, 1.5, 0.5 m2), opposes the motion, and
    m a = F_p + F_h + F_c + ballast with m = 100 kg, F_b = 0 and the ballast trimming the
    ROV at its start (10 m) on 40 N of thrust: minus F_c there and minus 40 N."""
    with open_slave(plant_fmu) as (s, vr):
        out_vr = [vr[x] for x in OUT]
        ballast = -s.getReal([vr["F_c"]])[0] - 40.0
        assert 290.0 < -ballast < 300.0  # the towed line's 257.9 N of docs/model.md, + 40
        seen_up = seen_down = False
        for k in range(6000):
            s.setReal([vr["u"]], [1.0 if k < 3000 else -1.0])
            _, v, a, F_p, F_h, F_c = s.getReal(out_vr)
            assert F_h == pytest.approx(-0.5 * 1025.0 * 1.5 * 0.5 * abs(v) * v, rel=1e-12, abs=1e-12)
            assert a == pytest.approx((F_p + F_h + F_c + ballast) / 100.0, rel=1e-12,
                                      abs=1e-12)
            seen_up |= v > 0.1 and F_h < 0
            seen_down |= v < -0.1 and F_h > 0
            s.doStep(k * 0.001, 0.001)
        assert seen_up and seen_down


def test_any_step_size_uses_internal_substeps(plant_fmu):
    fine = RovModel()
    with open_slave(plant_fmu) as (s, vr):
        s.setReal([vr["u"]], [0.5])
        fine.set_input(0.5)
        s.doStep(0.0, 0.0125)  # 13 sub-steps of at most 1 ms
        fine.advance(0.0, 0.0125)
        assert s.getReal([vr["y"], vr["v"]]) == [fine.y, fine.v]


def test_out_of_range_u_is_clamped_and_nonfinite_is_an_error(plant_fmu):
    with open_slave(plant_fmu) as (s, vr):
        s.setReal([vr["u"]], [3.0])
        assert s.getReal([vr["F_p"]])[0] == pytest.approx(RovModel().thruster_force(1.0))
        s.doStep(0.0, 0.001)
        with pytest.raises(FMICallException, match="status 3"):
            s.setReal([vr["u"]], [math.nan])


def test_tether_overload_fails_the_step_and_sets_the_flag(plant_fmu):
    messages = []
    with open_slave(plant_fmu, parameters={"F_break": 1962.0}, messages=messages) as (s, vr):
        s.setReal([vr["u"]], [-1.0])  # dive until the tension passes 1962 N (11.2 m)
        k = 0
        with pytest.raises(FMICallException):
            while k < 60000:
                s.doStep(k * 0.001, 0.001)
                k += 1
        assert s.getBoolean([vr["tether_overload"]]) == [True]
        T_max, y = s.getReal([vr["T_max"], vr["y"]])
    assert T_max > 1962.0 and 11.0 < -y < 11.5  # the step that passed F_break
    assert any("the tension at the stern (the tow point)" in m[3] and "exceeds F_break = "
               "1962 N" in m[3] for m in messages)
