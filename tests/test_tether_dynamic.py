"""The dynamic tether on MoorDyn (issue 13): rest forces, convergence, speed dependence,
bad settings, instability, a missing or broken moordyn, and the closed loop on it.

The reference for every force is the quasi-static solution (an independent model and
solver: the boundary problem in arc length, inextensible and massless); the tolerances
are the issue's 3 % at rest or derived below.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap

import pytest
from fmpy_driver import open_slave
from patience import hang_guard

from cosim.study.tether_validation import line, rest_force, speed_coefficient
from paramspec import ParameterError
from plant.rov import RovModel, RovParameters
from plant.tether_dynamic import TetherUnstableError

pytest.importorskip("moordyn")  # a project dependency: missing only in a broken install


@pytest.fixture(scope="module")
def state_cache(tmp_path_factory):
    """Settled lines kept between this module's tests (each settle costs 1-3 s)."""
    return tmp_path_factory.mktemp("moordyn")


@pytest.mark.parametrize("towed", [True, False], ids=["towed", "held"])
@pytest.mark.parametrize("depth", [7.5, 10.0, 12.5])
def test_at_rest_the_dynamic_force_is_the_quasi_static_one(towed, depth, state_cache):
    """Within the issue's 3 % after settling (measured: towed -0.17 to -0.20 %, held
    -0.66 to +0.52 %: the line's stretch under EA = 1 MN and its 50 straight segments)."""
    dyn, qs = rest_force(RovParameters(towed=towed), depth, state_cache)
    assert dyn == pytest.approx(qs, rel=0.03)


def test_segment_convergence(state_cache):
    """Towed at 10 m: 25, 50 and 100 segments (each at 0.44 of its axial-wave step) move
    the rest force by less than 0.1 % (measured: 257.43 / 257.43 / 257.43 N, see
    docs/model.md); the internal step halved at 50 segments changes it less still."""
    p = RovParameters()
    f25 = rest_force(p, 10.0, state_cache, segments=25, dt=5e-4)[0]
    f50 = rest_force(p, 10.0, state_cache)[0]
    f100 = rest_force(p, 10.0, state_cache, segments=100, dt=1.25e-4)[0]
    f50_fine = rest_force(p, 10.0, state_cache, dt=1.25e-4)[0]
    assert f25 == pytest.approx(f100, rel=1e-3)
    assert f50 == pytest.approx(f100, rel=1e-3)
    assert f50_fine == pytest.approx(f50, rel=1e-3)


@pytest.mark.parametrize("towed", [True, False], ids=["towed", "held"])
def test_the_force_depends_on_the_vertical_speed(towed, state_cache):
    """A slow descent and ascent through 10 m at 0.1 m/s: the quasi-static model's speed
    coefficient is 0 by construction; the line's is negative (it resists the motion, like
    drag) and large: a regression guard on the values docs/model.md gives."""
    c, down, up = speed_coefficient(RovParameters(towed=towed), 0.1, cache=state_cache)
    assert c < -20.0
    assert down > up


def test_a_run_that_starts_at_rest_stays_at_rest(state_cache, tmp_path, monkeypatch):
    """The default plant on the dynamic tether, on its trim thrust: the settled line and
    the ballast trimmed on it hold the ROV; after 5 s it has moved less than 1 mm
    (measured 3e-5 m). MoorDyn's input folder is gone once the line exists."""
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    model = RovModel(RovParameters(tether_model=1))
    assert list(tmp_path.iterdir()) == []
    model.set_input(model.control_for(model.params.trim_thrust))
    assert abs(model.a) < 1e-9
    for k in range(5000):
        model.advance(k * 1e-3, 1e-3)
    assert abs(model.y + 10.0) < 1e-3 and abs(model.v) < 1e-3


@pytest.mark.parametrize("params,match", [
    ({"tether_segments": 5}, r"tether_segments = 5 is invalid: valid is \[25, 400\]"),
    ({"tether_model": 1, "tether_dt": 1e-3},
     r"tether_dt = 0.001 s is invalid: valid is \(0, 0.0002837\]"),
    ({"tether_model": 1, "tether_EA": 1e8},
     r"tether_dt = 0.00025 s is invalid: valid is \(0, 2.837e-05\]"),
    ({"tether_model": 3}, r"tether_model = 3 is invalid: valid is one of \{0, 1, 2\}"),
])
def test_settings_moordyn_cannot_run_are_refused(params, match):
    with pytest.raises(ParameterError, match=match):
        RovParameters(**params).validate()


def test_a_line_that_goes_unstable_says_so():
    """An internal step beyond the line's stability (set after the checks, as a host
    could not) stops with a message naming it, not with a tether overload."""
    p = RovParameters()
    d = line(p, 10.0)
    try:
        import moordyn

        moordyn.SetDt(d._sys, 5e-3)
        with pytest.raises(TetherUnstableError, match=r"the dynamic tether went unstable at "
                                                        r"t = \d"):
            for _ in range(2000):
                d.advance(1e-3, 10.0, 0.0)
    finally:
        d.close()


def test_the_fmu_refuses_bad_settings_when_initialization_ends(plant_fmu):
    messages = []
    with pytest.raises(Exception, match="ExitInitializationMode failed with status 3"), \
            open_slave(plant_fmu, parameters={"tether_model": 1, "tether_segments": 5},
                       messages=messages):
        pass
    text = [m[3] for m in messages if m[1] >= 3]
    assert any("tether_segments = 5 is invalid: valid is [25, 400]" in t for t in text), text


def test_the_fmu_runs_the_dynamic_tether(plant_fmu):
    """Through fmpy: the settled line at rest gives the model's force; 2 s later the ROV,
    on its trim thrust, is still where it started."""
    hover = RovModel().control_for(40.0)
    with open_slave(plant_fmu, parameters={"tether_model": 1}) as (s, vr):
        assert s.getReal([vr["F_c"]])[0] == pytest.approx(257.4, abs=0.5)
        s.setReal([vr["u"]], [hover])
        for k in range(2000):
            s.doStep(k * 1e-3, 1e-3)
        y, F_c = s.getReal([vr["y"], vr["F_c"]])
    assert y == pytest.approx(-10.0, abs=1e-3)
    assert F_c == pytest.approx(257.4, abs=0.5)


_BROKEN = """\
raise ImportError("libmoordyn.so.2: cannot open shared object file (test)")
"""

_HOST = """\
import sys
sys.path.insert(0, {tests!r})
from fmpy_driver import open_slave
messages = []
try:
    with open_slave({fmu!r}, parameters={params!r}, messages=messages,
                    logging_on={logging!r}) as (s, vr):
        s.doStep(0.0, 0.001)
        print("ran", s.getReal([vr["y"]])[0])
except Exception as exc:
    print("failed", type(exc).__name__)
for m in messages:
    print("log", m[1], m[3])
"""


@pytest.mark.parametrize(("model", "logging"), [(0, False), (0, True), (1, False)])
def test_a_broken_moordyn_is_said_where_it_matters(plant_fmu, tmp_path, model, logging):
    """A Python whose moordyn does not import (a fake compiled part that fails to load,
    first on the path). tether_model = 0 runs with no warning (an informational note,
    which a host sees only with logging on); 1 is warned of once when it is set and
    refused when initialization ends, with the reason (before: a warning at every
    instantiation, whatever the tether)."""
    (tmp_path / "cmoordyn.py").write_text(_BROKEN)
    code = _HOST.format(tests=os.path.dirname(__file__), fmu=str(plant_fmu),
                        params={"tether_model": model}, logging=logging)
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, timeout=hang_guard(6))
    lines = out.stdout.splitlines()
    logs = [ln for ln in lines if ln.startswith("log ")]
    notes = [ln for ln in logs if "moordyn is not importable in this Python" in ln]
    if model == 0:
        assert any(ln.startswith("ran -10") for ln in lines), out
        assert not [ln for ln in logs if not ln.startswith("log 0")], logs  # no warning
        assert len(notes) == (1 if logging else 0), logs
    else:
        assert "failed FMICallException" in lines, out.stdout
        warned = [ln for ln in logs if ln.startswith("log 1 tether_model = 1 set, but")]
        errors = [ln for ln in logs if ln.startswith("log 3") and "needs the moordyn" in ln]
        assert len(warned) == 1 and "libmoordyn.so.2: cannot open" in warned[0], logs
        assert errors, textwrap.indent(out.stdout, "  ")


class _PrescribedLine:
    """A line whose force on the ROV is a known history ``F(t) = F0 + rate t`` (N, up):
    what the plant's coupling does with the line's forces, apart from MoorDyn."""

    def __init__(self, F0: float, rate: float) -> None:
        self.F0, self.rate, self.t = F0, rate, 0.0
        self.F_c, self.T_max = F0, 0.0

    def advance(self, H: float, depth: float, v: float) -> float:
        self.t += H
        self.F_c = self.F0 + self.rate * self.t
        return self.F_c

    def set_flow(self, U: float) -> None:
        pass

    def close(self) -> None:
        pass


def test_a_step_a_few_ulps_off_gives_the_same_line(state_cache, monkeypatch):
    """A host that takes each step as t_(k+1) - t_k (fmusim) passes 1 ms give or take a
    few ulps (0.001000000000000001 s, 5 ulps, at t = 0.5 s); MoorDyn, stepping what is left of it down
    to zero, took one more step of 1e-18 s each time: after 0.3 s 1.2e-6 m, 5.8e-6 m/s
    and 7.6e-4 N. Now MoorDyn gets the same step, and what is left is the plant's own
    RK4 on a step 1e-15 longer (measured: 0 m, 2.6e-14 m/s, 1.1e-10 N; the bounds are
    a guard a thousand times below the old miss)."""
    monkeypatch.setenv("ROV_LFM_CACHE_DIR", str(state_cache))
    ends = []
    for H in (1e-3, 0.001000000000000001):
        assert H - 1e-3 == 5 * math.ulp(1e-3) or H == 1e-3  # what fmusim passed
        model = RovModel(RovParameters(tether_model=1))
        for k in range(300):
            model.advance(k * 1e-3, H)
        ends.append((model.y, model.v, model.F_c))
    (y0, v0, f0), (y1, v1, f1) = ends
    assert abs(y1 - y0) < 1e-9 and abs(v1 - v0) < 1e-9 and abs(f1 - f0) < 1e-6


@pytest.mark.parametrize("substeps", [1, 4])
def test_a_step_takes_the_impulse_of_the_line_force_over_the_step(substeps):
    """The documented scheme: the sub-steps of a 1 ms step take the mean of the line's
    forces at the step's two ends, which is the step's exact impulse for a force linear
    in time. By hand: two plants from the same state, one under ``F0`` and one under
    ``F0 + r t``, differ after one step H in speed by the ramp's impulse over the mass,
    ``r H^2 / (2 m)``; the force of either end alone gives 0 or twice that. What else
    differs between the two runs is the speed terms' response to that speed difference,
    of relative size ``H |da/dv|`` (< 1e-3 here), the tolerance."""
    H, rate = 1e-3, 2.0e5  # s, N/s
    p = RovParameters(dt_int=H / substeps)
    dv = []
    for r in (0.0, rate):
        model = RovModel(p)
        F0 = model.F_c
        model._dyn = _PrescribedLine(F0, r)  # the coupling under test, a known force
        model.set_input(0.3)
        model.advance(0.0, H)
        dv.append(model.v)
    expected = rate * H**2 / (2.0 * p.m)
    assert dv[1] - dv[0] == pytest.approx(expected, rel=1e-3)


@pytest.mark.parametrize(("towed", "bound"), [(True, 2.0), (False, 8.0)],
                         ids=["towed", "held"])
def test_the_line_force_over_a_prescribed_motion_holds_at_a_finer_step(towed, bound,
                                                                       state_cache):
    """The ROV end heaves 0.2 m at 0.5 Hz about 10 m for 2 s; the line advanced in 1 ms
    steps against the same motion in 0.1 ms steps, its force compared at every 1 ms.
    Regression guard: measured 0.51 N towed and 2.64 N held (the slack line's
    sensitivity to MoorDyn's own step) over force swings of 152 and 126 N; an end driven
    at the wrong speed gives 40 and 217 N."""
    p = RovParameters(towed=towed)
    forces = {}
    for H, n in ((1e-3, 1), (1e-4, 10)):
        d = line(p, 10.0, state_cache)
        try:
            out = []
            for k in range(2000):
                for j in range(n):
                    w, t = math.pi, (k * n + j) * H
                    d.advance(H, 10.0 + 0.2 * math.sin(w * t), -0.2 * w * math.cos(w * t))
                out.append(d.F_c)
        finally:
            d.close()
        forces[n] = out
    assert max(abs(a - b) for a, b in zip(forces[1], forces[10], strict=True)) < bound


def test_a_zero_step_is_refused_by_the_line_itself():
    """The line's own check, for callers that build its configuration directly (the
    plant's parameter check refuses 0 before): the interval is open at 0."""
    from dataclasses import replace

    from plant.tether_dynamic import check

    cfg = replace(RovParameters().dynamic_tether(), dt=0.0)
    with pytest.raises(ParameterError, match=r"tether_dt = 0.0 s is invalid: valid is \(0, "):
        check(cfg)
