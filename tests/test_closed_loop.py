"""The closed loop through the built FMUs: equality with the plain models, the paper's
qualitative result, and the master's checks."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.config import OverrideError, RunConfig, parse_overrides
from cosim.fmi.instance import FmuError, InterfaceError
from cosim.master import run_cosimulation
from cosim.metrics import compute_metrics
from cosim.plainloop import run_plain
from task.signals import Task


@pytest.fixture(scope="module")
def paper_runs(regulator_fmu, plant_fmu):
    runs = {}
    for kind in ("step", "harmonic"):
        cfg = RunConfig(task=Task.paper(kind), duration=100.0)
        runs[kind] = (run_cosimulation(regulator_fmu, plant_fmu, cfg, progress=False),
                      run_plain(cfg))
    return runs


@pytest.mark.parametrize("kind", ["step", "harmonic"])
def test_fmus_equal_the_plain_models(paper_runs, kind):
    fmu, plain = paper_runs[kind]
    assert fmu.completed and fmu.n == plain.n == 100_001
    diff = np.nanmax(np.abs(fmu.data - plain.data))
    assert diff <= 1e-12


def test_the_runs_energy_is_what_the_plain_plant_draws_under_its_control_signal(paper_runs):
    """The JSON's energy_J (the plant FMU's E_el at the end) against the plain model driven
    by the recorded u of every step: the same arithmetic (1e-12, rounding only)."""
    from plant.rov import RovModel

    fmu, plain = paper_runs["step"]
    model = RovModel()
    for t, u in zip(fmu["time"][:-1], fmu["u"][:-1], strict=True):
        model.set_input(u)
        model.advance(t, 0.001)
    assert fmu.info.energy_J == pytest.approx(model.E_el, rel=1e-12)
    assert fmu.info.energy_J > 2e4  # some 460 W on average: the thruster of docs/model.md
    assert plain.info.energy_J is None  # the plain loop reports none


def test_jacobi_equals_the_plain_models_and_differs_from_gauss_seidel(regulator_fmu, plant_fmu):
    cfg = RunConfig(task=Task.paper("step"), duration=5.0, coupling="jacobi")
    fmu = run_cosimulation(regulator_fmu, plant_fmu, cfg, progress=False)
    plain = run_plain(cfg)
    assert np.max(np.abs(fmu.data - plain.data)) <= 1e-12
    gs = run_plain(RunConfig(task=Task.paper("step"), duration=5.0))
    assert 1e-6 < np.max(np.abs(fmu["y"] - gs["y"])) < 0.05  # one period of extra delay


def test_step_result_is_the_papers_qualitative_result(paper_runs):
    m = compute_metrics(paper_runs["step"][0])
    # The paper's claim, from the metric's definition: the error is removed after each
    # of the four steps, i.e. every half-period ends settled inside its 2 % band (0.1 m
    # of the 5 m step), and the transient overshoots (saturation winds the law up).
    assert len(m.segment_end_errors_m) == 4 and m.settling_time_s is not None
    assert max(m.segment_end_errors_m) < 0.1 and m.overshoot_m > 0.0
    # Regression guards, measured 2026-12-17 on the towed plant and the refitted thruster
    # (docs/results.md): overshoot 0.0426 m, end errors 1.2 / 42.8 / 9.4 / 43.2 mm,
    # saturated 37.0 % of the time.
    assert m.overshoot_m == pytest.approx(0.0426, abs=5e-4)
    assert m.segment_end_errors_m == pytest.approx([0.00121, 0.04282, 0.00938, 0.04320], abs=5e-5)
    assert m.saturation_fraction == pytest.approx(0.3699, abs=5e-4)


def test_harmonic_is_followed_after_the_transient(paper_runs):
    res = paper_runs["harmonic"][0]
    m = compute_metrics(res)
    # With the paper's gains the law lags the task by about h T_r^2 du/dt / k
    # (docs/results.md), below the 2.5 m amplitude: it follows, never settles. With the
    # refitted thruster (flat at u = 0, where the towed ROV hovers) and the paper's k
    # below criterion (13)'s new k_min, the lag is some 17 % of the amplitude.
    assert m.settling_time_s is None and m.max_abs_error_m < 0.2 * 2.5
    # Regression guards, measured 2026-12-17 on the towed plant and the refitted
    # thruster: RMS 0.2286 m, max 0.4234 m, overshoot 0.4063 m (the first lobe), error
    # after 30 s at most 0.4234 m.
    assert m.rms_error_m == pytest.approx(0.2286, abs=5e-4)
    assert m.max_abs_error_m == pytest.approx(0.4234, abs=5e-4)
    assert m.overshoot_m == pytest.approx(0.4063, abs=5e-4)
    late = res.time > 30.0
    assert np.max(np.abs(res["y_g"][late] - res["y"][late])) <= m.max_abs_error_m + 1e-12


def test_interface_errors_name_the_missing_variable(regulator_fmu, plant_fmu):
    # The plant where the regulator should be: no y_g input, y is an output.
    with pytest.raises(InterfaceError, match=r"missing Real input 'y_g'.*'y' is Real output"):
        run_cosimulation(plant_fmu, plant_fmu, RunConfig(duration=0.01), progress=False)


def test_overrides_are_checked(regulator_fmu, plant_fmu):
    with pytest.raises(OverrideError, match=r"valid names: .*T_r.*k"):
        run_cosimulation(regulator_fmu, plant_fmu,
                         RunConfig(duration=0.01, regulator_parameters={"kk": "1"}), progress=False)
    with pytest.raises(OverrideError, match="not a valid Real"):
        run_cosimulation(regulator_fmu, plant_fmu,
                         RunConfig(duration=0.01, plant_parameters={"m": "heavy"}), progress=False)
    with pytest.raises(OverrideError, match="malformed"):
        parse_overrides(["regulator.k"])
    with pytest.raises(OverrideError, match="unknown FMU"):
        parse_overrides(["ship.k=3"])


def test_override_reaches_the_fmu(regulator_fmu, plant_fmu):
    cfg = RunConfig(task=Task.paper("step"), duration=2.0, regulator_parameters={"k": 30.0},
                    plant_parameters={"m_payload": 40.0, "t_payload": 0.0})
    fmu = run_cosimulation(regulator_fmu, plant_fmu, cfg, progress=False)
    assert np.max(np.abs(fmu.data - run_plain(cfg).data)) <= 1e-12


def test_missing_or_corrupt_fmu(tmp_path, plant_fmu):
    with pytest.raises(FmuError, match="does not exist"):
        run_cosimulation(tmp_path / "nope.fmu", plant_fmu, RunConfig(duration=0.01),
                         progress=False)
    bad = tmp_path / "bad.fmu"
    bad.write_bytes(b"not a zip")
    with pytest.raises(FmuError, match="not an FMU"):
        run_cosimulation(bad, plant_fmu, RunConfig(duration=0.01), progress=False)


def test_failure_part_way_keeps_the_rows(regulator_fmu, plant_fmu, tmp_path):
    csv = tmp_path / "out.csv"
    cfg = RunConfig(task=Task.paper("step"), duration=40.0, plant_parameters={"F_break": 300.0})
    res = run_cosimulation(regulator_fmu, plant_fmu, cfg, csv_path=csv, progress=False)
    assert res.info.status == "failed"
    assert "tether overload" in res.info.stop_reason
    assert 25.0 < res.info.t_end_s < 40.0
    assert res.info.energy_J > 0.0  # drawn until the failure
    rows = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert len(rows) == res.n and rows[-1, 0] == pytest.approx(res.info.t_end_s)
    assert np.array_equal(rows, res.data[: res.n])


def test_time_grid_is_not_accumulated(regulator_fmu, plant_fmu):
    cfg = RunConfig(duration=3.0, dt=0.001)
    res = run_cosimulation(regulator_fmu, plant_fmu, cfg, progress=False)
    assert np.array_equal(res.time, np.arange(3001) * 0.001)


def test_output_interval_keeps_every_nth_sample_exactly(regulator_fmu, plant_fmu):
    full = run_cosimulation(regulator_fmu, plant_fmu,
                            RunConfig(task=Task.paper("step"), duration=6.0), progress=False)
    coarse = run_cosimulation(regulator_fmu, plant_fmu,
                              RunConfig(task=Task.paper("step"), duration=6.0,
                                        output_interval=0.05), progress=False)
    assert coarse.n == 121 and coarse.info.steps == 6000
    assert np.array_equal(coarse.data[: coarse.n], full.data[::50])
    with pytest.raises(ValueError, match="output interval"):
        RunConfig(output_interval=0.0015).validate()
