"""Regulator.fmu driven through fmpy, against the plain law."""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy_driver import open_slave

from regulator.law import LfmParameters, LfmRegulator

OUTPUTS = ["u", "u_hat", "e", "e_i", "chi_i"]


def _inputs(n=3000):
    # A recorded-like sequence: steps, a ramp and noise-like wiggles, saturating at times.
    seq = []
    for k in range(n):
        t = k * 0.001
        y_g = -10.0 + (2.5 if t > 0.5 else 0.0) + 0.3 * math.sin(7 * t)
        y = -10.0 + 0.8 * t + 0.01 * math.sin(311 * t)
        seq.append((y_g, y))
    return seq


def _after_one_step():
    law = LfmRegulator()
    law.step(0.01, 0.0)
    return law.evaluate(0.01, 0.0)


def test_interface_matches_the_contract(regulator_fmu):
    md = read_model_description(str(regulator_fmu))
    v = {x.name: x for x in md.modelVariables}
    expect = {"y_g": ("input", "m"), "y": ("input", "m"), "u": ("output", "1"),
              "u_hat": ("output", "1"), "e": ("output", "m"), "e_i": ("output", "m.s"),
              "chi_i": ("output", "1"), "k": ("parameter", "1/m"), "h": ("parameter", "1/s"),
              "T_r": ("parameter", "s"), "sigma": ("parameter", "1"),
              "T_delta": ("parameter", "s"), "u_min": ("parameter", "1"),
              "u_max": ("parameter", "1"), "e_i0": ("parameter", "m.s"),
              "chi_i0": ("parameter", "1")}
    for name, (causality, unit) in expect.items():
        assert v[name].causality == causality and v[name].type == "Real", name
        assert v[name].unit == unit, name
    assert v["saturated"].type == "Boolean" and v["saturated"].variability == "discrete"
    assert float(v["k"].start) == 24.8 and float(v["h"].start) == 21.2


@pytest.mark.parametrize("params", [{}, {"k": 30.0, "h": 15.0, "e_i0": 0.01, "chi_i0": -0.1}])
def test_outputs_equal_the_plain_law(regulator_fmu, params):
    law = LfmRegulator(LfmParameters(**params))
    n_sat = 0
    with open_slave(regulator_fmu, parameters=params) as (s, vr):
        out_vr = [vr[x] for x in OUTPUTS]
        for k, (y_g, y) in enumerate(_inputs()):
            s.setReal([vr["y_g"], vr["y"]], [y_g, y])
            got = s.getReal(out_vr)
            sat = s.getBoolean([vr["saturated"]])[0]
            law.evaluate(y_g, y)
            want = [getattr(law, x) for x in OUTPUTS]
            for g, w in zip(got, want, strict=True):
                assert abs(g - w) <= 1e-12, (k, got, want)
            assert bool(sat) == law.saturated
            n_sat += law.saturated
            s.doStep(k * 0.001, 0.001)
            law.advance()
    assert 0 < n_sat < 3000  # the sequence exercises both branches


def test_outputs_valid_after_initialization(regulator_fmu):
    with open_slave(regulator_fmu, parameters={"chi_i0": 0.25}) as (s, vr):
        assert s.getReal([vr["u"]]) == [0.25]
        s.setReal([vr["y_g"], vr["y"]], [-10.0, -10.01])
        assert s.getReal([vr["u"], vr["e"]]) == pytest.approx([0.25 + 24.8 * 0.01, 0.01])


def test_long_communication_step_runs_internal_periods(regulator_fmu):
    law = LfmRegulator()
    with open_slave(regulator_fmu) as (s, vr):
        for k in range(100):
            y_g, y = 0.02 * math.sin(0.1 * k), 0.0
            s.setReal([vr["y_g"], vr["y"]], [y_g, y])
            law.evaluate(y_g, y)
            s.doStep(k * 0.005, 0.005)
            for _ in range(5):
                law.advance()
                law.evaluate(y_g, y)
        assert s.getReal([vr["e_i"], vr["chi_i"]]) == pytest.approx(
            [law.e_i, law.chi_i], abs=1e-12)


def test_step_not_a_multiple_of_T_delta_is_refused(regulator_fmu):
    with open_slave(regulator_fmu) as (s, _):
        with pytest.raises(FMICallException, match="status 3"):
            s.doStep(0.0, 0.0015)


@pytest.mark.parametrize("tiny", [1e-13, -1e-13, 1e-12])
def test_a_vanishing_step_does_nothing(regulator_fmu, tiny):
    """OMSimulator's summed clock ends a 1 ms run with a 1e-13 s step: at most 1e-9 T_delta
    is a no-op that returns OK (it was refused as not a multiple of T_delta)."""
    with open_slave(regulator_fmu) as (s, vr):
        s.setReal([vr["y_g"], vr["y"]], [-10.0, -9.99])
        s.doStep(0.0, 0.001)
        names = ["u", "u_hat", "e_i", "chi_i"]
        before = s.getReal([vr[n] for n in names])
        s.doStep(0.001, tiny)
        assert s.getReal([vr[n] for n in names]) == before
        s.doStep(0.001 + tiny, 0.001)  # and the next step starts where that one ended
        assert s.getReal([vr["e_i"]]) != before[2:3]


def test_two_instances_are_independent_and_reinstantiation_works(regulator_fmu):
    with open_slave(regulator_fmu, "a") as (a, vr), \
            open_slave(regulator_fmu, "b", {"k": 50.0}) as (b, _):
        for k in range(200):
            a.setReal([vr["y_g"], vr["y"]], [0.01, 0.0])
            b.setReal([vr["y_g"], vr["y"]], [-0.01, 0.0])
            a.doStep(k * 1e-3, 1e-3)
            b.doStep(k * 1e-3, 1e-3)
        ua, ub = a.getReal([vr["u"]])[0], b.getReal([vr["u"]])[0]
    assert ua > 0 > ub and ua != -ub
    for _ in range(3):  # instantiate / free / instantiate again
        with open_slave(regulator_fmu) as (s, vr):
            s.setReal([vr["y_g"], vr["y"]], [0.01, 0.0])
            s.doStep(0.0, 0.001)
            assert s.getReal([vr["u"]])[0] == pytest.approx(_after_one_step(), abs=1e-12)


def test_runs_in_a_host_without_the_project(regulator_fmu, tmp_path):
    """The FMU brings its own copy of the regulator code: hide the project, then run it."""
    root = str(Path(__file__).resolve().parent.parent)
    script = textwrap.dedent(f"""
        import sys, importlib.util
        # Drop the editable-install finder and every path into the project.
        sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in repr(f).lower()]
        sys.path[:] = [p for p in sys.path if p not in ("", ".", {root!r})]
        for mod in ("regulator", "paramspec"):
            assert importlib.util.find_spec(mod) is None, mod + " importable outside the FMU"
        sys.path.append({root + "/tests"!r})
        from fmpy_driver import open_slave
        with open_slave({str(regulator_fmu)!r}) as (s, vr):
            s.setReal([vr["y_g"], vr["y"]], [0.01, 0.0])
            s.doStep(0.0, 0.001)
            print(s.getReal([vr["u"]])[0])
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert float(out.stdout.strip().splitlines()[-1]) == pytest.approx(_after_one_step(), abs=1e-12)


def test_reset_returns_to_the_instantiated_state(regulator_fmu):
    """fmi2Reset (FMI 2.0, 4.2.4): back to the state right after instantiation, so the
    parameters set before are their start values again and the integrator is emptied.
    After a saturating run with k = 50 and a reset, a second initialization with the
    defaults runs exactly as the plain law with its defaults."""
    with open_slave(regulator_fmu, parameters={"k": 50.0, "chi_i0": 0.3}) as (s, vr):
        for k, (y_g, y) in enumerate(_inputs(500)):
            s.setReal([vr["y_g"], vr["y"]], [y_g, y])
            s.doStep(k * 0.001, 0.001)
        assert s.getReal([vr["k"]]) == [50.0] and s.getReal([vr["e_i"]])[0] != 0.0
        s.reset()
        assert s.getReal([vr["k"], vr["chi_i0"]]) == [24.8, 0.0]
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        law = LfmRegulator()
        for k, (y_g, y) in enumerate(_inputs(500)):
            s.setReal([vr["y_g"], vr["y"]], [y_g, y])
            law.evaluate(y_g, y)
            assert s.getReal([vr["u"], vr["e_i"], vr["chi_i"]]) == pytest.approx(
                [law.u, law.e_i, law.chi_i], abs=1e-12), k
            s.doStep(k * 0.001, 0.001)
            law.advance()


@pytest.mark.parametrize("categories", [["logAll"], ["logStatusWarning"]])
def test_a_category_list_does_not_hide_an_error(regulator_fmu, tmp_path, categories):
    """A host that asks for some log categories only still gets fmi2Error and the message
    for a bad parameter (pythonfmu's binary drops the messages a category list leaves
    out, errors too: the call answered fmi2OK)."""
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

    md = read_model_description(str(regulator_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    messages = []
    logger = fmi2CallbackLoggerTYPE(lambda env, name, status, category, message:
                                    messages.append((status, message.decode())))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(regulator_fmu), str(tmp_path)),
                      modelIdentifier="Regulator", instanceName="r")
    slave.instantiate(callbacks=fmi2CallbackFunctions(
        logger=logger, allocateMemory=defaultCallbacks.allocateMemory,
        freeMemory=defaultCallbacks.freeMemory, stepFinished=defaultCallbacks.stepFinished,
        componentEnvironment=None))
    try:
        slave.setDebugLogging(True, categories)
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.setReal([vr["k"]], [-1.0])
        with pytest.raises(FMICallException, match="status 3"):
            slave.exitInitializationMode()
        assert [m for s, m in messages if s == 3] == [
            "parameter k = -1.0 1/m is invalid: valid is (0, inf) (finite)"], messages
    finally:
        slave.freeInstance()
