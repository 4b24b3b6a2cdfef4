"""The paper's method applied as the paper applies it: a drive that commands thrust, a trim
off the flat zone, the criterion's gains in the main job, the paper's configuration, the
tether's limit where it breaks, and the damped quasi-static tether (docs/model.md,
docs/results.md)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from cosim.gains import gains_for
from cosim.metrics import compute_metrics
from cosim.plainloop import run_plain
from cosim.study.scenarios import SCENARIOS
from paramspec import ParameterError
from plant.presets import PRESETS, preset
from plant.propulsion import Drive, Thruster
from plant.rov import RovModel, RovParameters, tether_table

# -- the drive -------------------------------------------------------------------------

@pytest.mark.parametrize("expo", [0.0, 0.26, 1.0])
def test_the_thrust_linearised_drive_gives_the_thrust_it_is_asked_at_rest(expo):
    """At rest the thrust is the request F_side ((1 - e)|u| + e u^2) sign(u), with F_side
    the thruster's own 204.99 N ahead and 126.02 N astern (1e-12: the closed-form
    inverse rounds); the inverse gives the control back; at full command the voltage is
    the voltage drive's."""
    th = Thruster()
    drive = Drive(th, 1, expo)
    up, down = th.force(1.0, 0.0), -th.force(-1.0, 0.0)
    for u in (-1.0, -0.7, -0.1, -0.01, 0.01, 0.2, 0.5, 1.0):
        side = up if u > 0 else down
        request = math.copysign(side * ((1 - expo) * abs(u) + expo * u * u), u)
        assert th.force(drive(u), 0.0) == pytest.approx(request, rel=1e-12)
        assert drive.inverse(drive(u)) == pytest.approx(u, rel=1e-12)
    assert drive(1.0) == pytest.approx(1.0, rel=1e-14) and drive(-1.0) == pytest.approx(-1.0)
    assert Drive(th, 0)(0.37) == 0.37  # the voltage drive passes u through


def test_the_drives_slopes_at_rest_and_their_alpha_2():
    """Linear request: d y''/d u at rest is F_side / m each way, alpha_2 = 100 / 204.99 =
    0.4878 ahead and 100 / 126.02 = 0.7935 s^2/m astern, whatever |u|: no flat zone. The
    voltage drive's thrust grows nearly as the square of u, its slope vanishing toward
    u = 0: 8.8 N per unit at u = 0.01 (a square law's 2 x 205 x 0.01 = 4.1), 4 % of the
    linear request's."""
    model = RovModel()
    for u in (0.1, 0.19, 0.6, 1.0 - 1e-5):
        assert 1.0 / model.dydu(u, 0.0) == pytest.approx(100.0 / 204.992, rel=1e-6)
        assert 1.0 / model.dydu(-u, 0.0) == pytest.approx(100.0 / 126.021, rel=1e-6)
    volt = RovModel(RovParameters(drive=0))
    assert 0.0 < volt.dydu(0.01, 0.0) < 0.05 * model.dydu(0.01, 0.0)


# -- the trim --------------------------------------------------------------------------

def test_hover_is_off_the_flat_zone_and_the_criterion_separates_the_time_scales():
    """The default ROV hovers at 10 m on 40 N (u = 0.195); there alpha_2 = 0.488 s^2/m,
    and with the criterion's k = 37.1 the control-function contour's T_u =
    sqrt(alpha_2 / k) = 0.115 s <= T_r / 10 = 0.2 s (criterion (11) at the operating
    point). The paper's k = 24.8 there gives 0.140 s; on the earlier trim at u = 0 of a
    voltage drive the slope was 0 (alpha_2 unbounded)."""
    model = RovModel()
    u = model.control_for(model.params.trim_thrust)
    assert u == pytest.approx(40.0 / model.thruster_force(1.0), rel=1e-12)
    alpha = 1.0 / model.dydu(u, 0.0)
    gains = gains_for("criterion")
    T_u = math.sqrt(alpha / gains.k)
    assert T_u <= 2.0 / 10.0 and T_u == pytest.approx(0.1147, abs=5e-4)
    assert gains.tuning.T_u_max <= 0.2 * (1 + 1e-9)  # and everywhere in the domain
    assert RovModel(RovParameters(drive=0, trim_thrust=0.0)).dydu(1e-6, 0.0) == 0.0


@pytest.mark.parametrize("changes,valid", [
    ({"trim_thrust": 210.0}, "[-126, 205]"),
    ({"trim_thrust": -130.0}, "[-126, 205]"),
    ({"trim_thrust": 150.0, "eta_T": 0.7}, "[-88.21, 143.5]"),
])
def test_a_trim_thrust_the_thruster_cannot_give_is_refused(changes, valid):
    with pytest.raises(ParameterError) as info:
        RovParameters(**changes).validate()
    assert str(info.value).startswith(f"parameter trim_thrust = {changes['trim_thrust']!r} N "
                                      f"is invalid: valid is {valid}: the thruster's range")
    RovParameters(towed=False, trim_thrust=500.0).validate()  # held: no trim, not checked


# -- the gains -------------------------------------------------------------------------

def test_the_criterions_gains_are_kept_and_a_damaged_entry_is_computed_again(
        tmp_path, monkeypatch):
    import cosim.gains as g

    monkeypatch.setenv("ROV_LFM_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(g, "_MEMO", {})
    first = gains_for("criterion", {"m": 120.0})
    (entry,) = (tmp_path / "gains").iterdir()
    record = json.loads(entry.read_text())
    assert record["result"]["k"] == first.k
    # k_min = c^2 max alpha_2 / T_r^2 scales with the mass
    assert first.tuning.alpha2_max == pytest.approx(1.2 * gains_for("criterion").tuning.alpha2_max)
    record["result"]["k"] = 1000.0  # plausible, wrong
    entry.write_text(json.dumps(record))
    monkeypatch.setattr(g, "_MEMO", {})
    again = gains_for("criterion", {"m": 120.0})
    assert again.k == first.k and json.loads(entry.read_text())["result"]["k"] == first.k
    assert gains_for("paper").parameters() == {"k": 24.8, "h": 21.2}


def test_an_empty_criterion_range_is_refused_before_anything_is_written(tmp_path, fmu_dir):
    """With T_delta = 10 ms, k_max = min alpha_2 / (n T_delta)^2 = 27.6 < k_min = 37.1."""
    out = subprocess.run(
        [sys.executable, "-m", "cosim", "run", "--scenario", "step", "--duration", "1",
         "--dt", "0.01", "--set", "regulator.T_delta=0.01", "--no-plot", "--out",
         str(tmp_path / "out"), "--fmu-dir", str(fmu_dir)], capture_output=True, text=True)
    assert out.returncode == 2 and out.stderr.count("\n") == 1, out.stderr
    assert "criterion (13) has no solution: k_min" in out.stderr and "37.09" in out.stderr
    assert not (tmp_path / "out").exists()
    ok = subprocess.run(
        [sys.executable, "-m", "cosim", "run", "--scenario", "step", "--duration", "1",
         "--dt", "0.01", "--set", "regulator.T_delta=0.01", "--gains", "paper", "--no-plot",
         "--out", str(tmp_path / "out"), "--fmu-dir", str(fmu_dir)], capture_output=True,
        text=True)
    assert ok.returncode == 0, ok.stderr
    report = json.loads((tmp_path / "out" / "lfm" / "step.json").read_text())
    assert report["gains"] == {"source": "paper", "k": 24.8, "h": 21.2}


def test_an_unknown_preset_is_refused_naming_the_valid_ones(tmp_path, fmu_dir):
    with pytest.raises(ParameterError, match=r"plant preset = 'nope' is invalid: valid is "
                                             r"one of default, paper"):
        preset("nope")
    out = subprocess.run([sys.executable, "-m", "cosim", "run", "--plant-preset", "nope",
                          "--out", str(tmp_path)], capture_output=True, text=True)
    assert out.returncode == 2 and "invalid choice: 'nope'" in out.stderr
    assert "'default', 'paper'" in out.stderr and not list(tmp_path.iterdir())


def test_a_campaign_chooses_the_gains_for_the_nominal_plant_not_the_sampled_one():
    from cosim.campaign.execution import RunTask, run_config

    task = RunTask("x", 0, "step", "lfm", {"plant.m": 150.0}, 1.0, 0.001)
    config = run_config(task)
    assert config.regulator_parameters["k"] == gains_for("criterion").k
    assert config.plant_parameters["m"] == 150.0
    paper = run_config(RunTask("x", 0, "step", "lfm", {}, 1.0, 0.001, "paper", "paper"))
    assert paper.regulator_parameters == {"k": 24.8, "h": 21.2}
    assert paper.plant_parameters == PRESETS["paper"]


# -- the paper's configuration ---------------------------------------------------------

def test_the_paper_preset_is_the_scan_s_least_miss():
    """The preset's exponent is the least log-square miss against [0.22, 0.98] rounded to
    two figures (its miss within 1 % of the least), on the shipped thruster: the linear
    request, alpha_2 in [0.276, 1.484], +26 % and +51 %."""
    from cosim.study.paper_preset import best_expo, miss

    best = best_expo()
    assert best.thrust_expo == pytest.approx(PRESETS["paper"]["thrust_expo"], abs=0.005)
    shipped = miss(PRESETS["paper"]["thrust_expo"])
    assert shipped.score <= best.score * 1.01
    assert (f"{shipped.found.smallest:.3f}", f"{shipped.found.largest:.3f}") == ("0.276", "1.484")
    model = RovModel(RovParameters(**preset("paper")))
    assert model.ballast == 0.0 and model.params.towed is False


def test_the_paper_preset_reproduces_the_papers_figures():
    """The paper's law with the criterion's gains for the preset (k = 37.1, h = 23.2): the
    step overshoots within the paper's 0.1-0.4 m (measured 0.140 m); the harmonic task is
    followed after its first lobe. The descents end 31.0 mm short at k_min (regression
    guard; docs/results.md gives the cause: the law's integral of the error that a new
    hover thrust costs falls as 1 / sqrt(k)), within 1 cm from k = 300 inside (13)."""
    step = SCENARIOS["step-held"]
    run = step.run("lfm")
    assert (run.gains.k, round(run.gains.h, 1)) == (37.1, 23.2)
    m = compute_metrics(run_plain(run.config))
    assert 0.1 <= m.overshoot_m <= 0.4
    assert m.segment_end_errors_m == pytest.approx([0.00001, 0.03098, 0.00133, 0.03100],
                                                   abs=5e-5)
    alpha_min = run.gains.tuning.alpha2_min
    higher = step.run("lfm", regulator_overrides={"k": 300.0,
                                                  "h": 2 * math.sqrt(300.0 / alpha_min)})
    assert max(compute_metrics(run_plain(higher.config)).segment_end_errors_m) < 0.01
    harm = compute_metrics(run_plain(SCENARIOS["harmonic-held"].run("lfm").config))
    assert harm.settling_time_s is None and harm.max_abs_error_m < 0.18  # measured 0.170


# -- the tether's limit ----------------------------------------------------------------

def test_the_dynamic_line_reports_its_largest_segment_tension(tmp_path, monkeypatch):
    """MoorDyn's largest segment tension at rest at 10 m, towed: 1950.5 N at the stern
    node, against the quasi-static stern tension of 1960.3 N (-0.5 %)."""
    monkeypatch.setenv("ROV_LFM_CACHE_DIR", str(tmp_path))
    model = RovModel(RovParameters(tether_model=1))
    table = tether_table(model.params.tether(2.5))
    assert model.T_max == pytest.approx(table.tension(10.0), rel=0.01)
    assert model._dyn.where_max() == "at the stern (the tow point)"
    low = RovModel(RovParameters(tether_model=1, F_break=1900.0))
    assert low.overload and "the tension at the stern (the tow point)" in low.overload_message()


# -- the damped quasi-static tether ----------------------------------------------------

def test_the_damped_tether_follows_the_dynamic_line_in_the_closed_loop():
    """tether_model = 2 against MoorDyn's line, the harmonic task with the criterion's
    gains, every step (docs/model.md): F_c within 15 N RMS (measured 2.68 N; the table
    alone misses by 44.8 N), y within 2 cm RMS (measured 0.57 cm; 2.15 cm without the
    lag). Its damping at 10 m is the dynamic line's speed coefficient measured
    independently (tether_validation.speed_coefficient: 20 s of constant-speed motion
    each way)."""
    from cosim.study.tether_validation import closed_loop_miss, speed_coefficient
    from plant.tether_damping import SPEED, cached_damping

    p = RovParameters()
    table = tether_table(p.tether(2.5))
    d = cached_damping(p.dynamic_tether(), table, 10.0, 2.5, p.towed_end(), reach=45.0)
    _, down, up = speed_coefficient(p, speed=SPEED)
    assert d.speed_force(10.0, SPEED) - d.speed_force(10.0, -SPEED) == pytest.approx(
        up - down, rel=0.01)
    miss = closed_loop_miss()
    assert miss[2]["F_c_rms_N"] < 15.0 and miss[2]["y_rms_m"] < 0.02
    assert miss[0]["F_c_rms_N"] > 3 * miss[2]["F_c_rms_N"]  # what the speed terms buy


def test_the_damped_tether_lag_is_what_the_line_shows():
    """The line driven 2.5 m up and down about 10 m at a 50 s period, open loop, over the
    second period (docs/model.md): without a lag the speed terms leave 5.28 N RMS, nearly
    all in phase with the depth, what a lag of 0.81 s gives (regression guard, 10 %); the
    model's tau is measured apart (one period at 2.39 m after 10 s) and must agree with
    that (measured 0.80 s; 10 %, the two fits' spread over their amplitudes and windows);
    with it the miss is 0.86 N RMS and the in-phase part 0.006 N/m (regression guards:
    below 1 N, below 0.1 N/m against 2.66)."""
    from cosim.study.tether_validation import oscillation_residual

    bare = oscillation_residual(RovParameters(), 50.0, lagged=False)
    r = oscillation_residual(RovParameters(), 50.0)
    assert bare["lag_s"] == pytest.approx(0.81, rel=0.1)
    assert r["tau_s"] == pytest.approx(bare["lag_s"], rel=0.1)
    assert bare["rms_N"] > 4 * r["rms_N"]  # what the lag buys (measured 6.1 times)
    assert r["rms_N"] < 1.0
    assert abs(r["in_phase_N_per_m"]) < 0.1
    assert abs(r["lag_s"]) < 0.05  # no lag left beyond the model's


def test_a_damaged_damping_entry_is_measured_again(tmp_path, monkeypatch):
    """Measured twice: on the coarsest line the dynamic tether allows (25 segments at
    0.5 ms, a quarter of the default's cost)."""
    from plant.tether_damping import cached_damping

    monkeypatch.setenv("ROV_LFM_CACHE_DIR", str(tmp_path))
    p = RovParameters(tether_segments=25, tether_dt=5e-4)
    table = tether_table(p.tether(2.5))
    args = (p.dynamic_tether(), table, 10.0, 2.5, p.towed_end(), 45.0)
    first = cached_damping(*args)
    (entry,) = (tmp_path / "damping").iterdir()
    record = json.loads(entry.read_text())
    record["c"] = [1.3 * x for x in record["c"]]  # plausible, wrong
    entry.write_text(json.dumps(record))
    assert cached_damping(*args) == first


def test_the_fmu_runs_the_damped_tether_as_the_model_does(plant_fmu):
    from fmpy_driver import open_slave

    model = RovModel(RovParameters(tether_model=2))
    with open_slave(plant_fmu, parameters={"tether_model": 2}) as (s, vr):
        for k in range(300):
            u = 0.6 * math.sin(0.01 * k)
            s.setReal([vr["u"]], [u])
            model.set_input(u)
            s.doStep(k * 0.001, 0.001)
            model.advance(k * 0.001, 0.001)
        assert s.getReal([vr["y"], vr["F_c"]]) == [model.y, model.F_c]
    assert model.v != 0.0
