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


@pytest.fixture(scope="session")  # once a worker: its tests may not run together
def paper_runs(regulator_fmu, plant_fmu):
    """The paper's two experiments as the main job runs them: the default plant, the
    gains of criteria (13), (14) for it (k = 37.1 1/m, h = 23.2 1/s); through the FMUs
    and through the plain models."""
    from cosim.study.scenarios import SCENARIOS

    runs = {}
    for kind in ("step", "harmonic"):
        cfg = SCENARIOS[kind].run("lfm").config
        runs[kind] = (run_cosimulation(regulator_fmu, plant_fmu, cfg, progress=False),
                      run_plain(cfg))
    return runs


def _replayed(result):
    """The default plain plant stepped by hand (1 ms) on a run's recorded ``u``: the model
    at the end and its ``y`` at every step."""
    from plant.rov import RovModel

    model = RovModel()
    y = [model.y]
    for t, u in zip(result["time"][:-1], result["u"][:-1], strict=True):
        model.set_input(u)
        model.advance(t, 0.001)
        y.append(model.y)
    return model, np.array(y)


@pytest.mark.parametrize("kind", ["step", "harmonic"])
def test_fmus_equal_the_plain_models(paper_runs, kind):
    fmu, plain = paper_runs[kind]
    assert fmu.completed and fmu.n == plain.n == 100_001
    diff = np.nanmax(np.abs(fmu.data - plain.data))
    assert diff <= 1e-12


def test_the_runs_energy_is_what_the_plain_plant_draws_under_its_control_signal(paper_runs):
    """The JSON's energy_J (the plant FMU's E_el at the end) against the plain model driven
    by the recorded u of every step: the same arithmetic (1e-12, rounding only)."""
    fmu, plain = paper_runs["step"]
    model, _ = _replayed(fmu)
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
    # At k_min the ascents end within 1 cm, the descents do not (docs/results.md: no force
    # is missing, u is inside its limits for the last 15 s; the error decays with the
    # law's 3.4 s integral mode from the saturation's end); from k = 55 they all do.
    ends = m.segment_end_errors_m
    assert ends[0] < 0.01 and ends[2] < 0.01 and 0.01 < min(ends[1], ends[3])
    # Regression guards, measured 2026-12-17 (docs/results.md): overshoot 0.0168 m, end
    # errors 0.9 / 13.0 / 7.2 / 13.0 mm, saturated 35.0 % of the time.
    assert m.overshoot_m == pytest.approx(0.01679, abs=5e-4)
    assert ends == pytest.approx([0.00094, 0.01297, 0.00722, 0.01300], abs=5e-5)
    assert m.saturation_fraction == pytest.approx(0.3495, abs=5e-4)


def test_harmonic_is_followed_after_the_transient(paper_runs):
    res = paper_runs["harmonic"][0]
    m = compute_metrics(res)
    # The law lags a moving task by about h T_r^2 du/dt / k (docs/results.md), below the
    # 2.5 m amplitude: it follows, never settles.
    assert m.settling_time_s is None and m.max_abs_error_m < 0.1 * 2.5
    # Regression guards, measured 2026-12-17: RMS 0.1181 m, max 0.2047 m, overshoot
    # 0.1653 m (the first lobe), error after 30 s at most the max.
    assert m.rms_error_m == pytest.approx(0.11809, abs=5e-4)
    assert m.max_abs_error_m == pytest.approx(0.20465, abs=5e-4)
    assert m.overshoot_m == pytest.approx(0.16529, abs=5e-4)
    late = res.time > 30.0
    assert np.max(np.abs(res["y_g"][late] - res["y"][late])) <= m.max_abs_error_m + 1e-12


def test_the_papers_gains_on_the_default_plant_are_measured_beside():
    """The paper's k = 24.8, h = 21.2 on the same plant (the FMU's own defaults; below the
    criterion's k_min = 37.1): regression guards of docs/results.md's second table,
    measured 2026-12-17: the descents end 21.5 mm short, the harmonic's RMS 0.161 m."""
    from cosim.study.scenarios import SCENARIOS

    step = compute_metrics(run_plain(SCENARIOS["step"].run("lfm", gains="paper").config))
    harm = compute_metrics(run_plain(SCENARIOS["harmonic"].run("lfm", gains="paper").config))
    assert step.segment_end_errors_m == pytest.approx([0.00145, 0.02149, 0.01020, 0.02156],
                                                      abs=5e-5)
    assert harm.rms_error_m == pytest.approx(0.16066, abs=5e-4)
    assert harm.max_abs_error_m == pytest.approx(0.27920, abs=5e-4)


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
    # The tension at the stern passes 1962 N below about 11.2 m: on the first descent.
    cfg = RunConfig(task=Task.paper("step"), duration=40.0, plant_parameters={"F_break": 1962.0})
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


def test_noise_reaches_the_measurement_only(regulator_fmu, plant_fmu):
    """With 2 cm of noise on the measured depth: ``y_m - y`` is exactly the seeded noise
    sequence (drawn here from the same seed), and ``y`` is the noise-free plant's response
    to the recorded control signal (the plain model stepped by hand: the same arithmetic,
    1e-12 m). Noise added to the plant's ``y`` breaks both."""
    from cosim.noise import MeasurementNoise

    cfg = RunConfig(task=Task.paper("step"), duration=5.0, noise_std=0.02, noise_seed=7)
    res = run_cosimulation(regulator_fmu, plant_fmu, cfg, progress=False)
    noise = MeasurementNoise(0.02, 7)
    seeded = np.array([noise.sample(k) for k in range(res.n)])
    y, y_m = res["y"], res["y_m"]
    assert np.max(np.abs((y_m - y) - seeded)) <= 1e-12
    assert np.std(seeded) == pytest.approx(0.02, rel=0.05)  # 5001 draws: 1 % standard error
    _, hand = _replayed(res)
    assert np.max(np.abs(hand - y)) <= 1e-12



def test_a_csv_that_fills_its_disk_mid_run_ends_the_run_where_the_write_failed(
        regulator_fmu, plant_fmu, tmp_path):
    """The CSV on a 200 KiB tmpfs (its own mount namespace, as root): a block of 10,000
    rows does not fit, so the run fails part-way; it claims no step beyond the instant
    its message names, and its step count is its end time's."""
    import json
    import subprocess
    import sys

    from patience import hang_guard

    disk = tmp_path / "disk"
    disk.mkdir()
    code = (
        "import json, sys; from pathlib import Path; from cosim.config import RunConfig; "
        "from cosim.master import run_cosimulation; from task.signals import Task; "
        "cfg = RunConfig(task=Task.paper('step'), duration=30.0, output_interval=0.001); "
        f"r = run_cosimulation(Path('{regulator_fmu}'), Path('{plant_fmu}'), cfg, "
        f"csv_path=Path('{disk}/run.csv'), progress=False); "
        "print(json.dumps({'status': str(r.info.status), 'reason': r.info.stop_reason, "
        "'t_end': r.info.t_end_s, 'steps': r.info.steps}))")
    out = subprocess.run(["unshare", "-m", "bash", "-c",
                          f"mount -t tmpfs -o size=200k tmpfs {disk} && {sys.executable} "
                          f"-c \"{code}\""], capture_output=True, text=True,
                         timeout=hang_guard(30))
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout.strip().splitlines()[-1])
    assert info["status"] == "failed" and "No space left" in info["reason"], info
    said = float(info["reason"].split("(at t = ")[1].split()[0])
    assert 0.0 < info["t_end"] <= said < 30.0
    assert info["steps"] == round(info["t_end"] / 0.001)
