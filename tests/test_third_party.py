"""The SSP system file in two independent masters from PyPI, against our master.

Both libcosim (libcosimpy) and ecos (ecospy) step all components with the inputs they
got at the previous communication point and exchange values afterwards: our
``jacobi`` coupling. The depth traces must agree to 1e-9.
"""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.config import RunConfig
from cosim.master import run_cosimulation
from task.signals import Task

STEPS = 100_000  # the paper's 100 s at 1 ms


@pytest.fixture(scope="module")
def ours(regulator_fmu, plant_fmu):
    cfg = RunConfig(task=Task.paper("step"), duration=STEPS * 1e-3, coupling="jacobi")
    return run_cosimulation(regulator_fmu, plant_fmu, cfg, progress=False)


def test_libcosimpy_runs_the_ssp(ssp_file, plant_fmu, ours):
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    # Time is in integer nanoseconds; without an explicit step size libcosimpy 0.0.6
    # crashes on this (and libcosim's own demo) SSP file.
    ex = CosimExecution.from_ssp_file(str(ssp_file), step_size=1_000_000)
    index = {s.name.decode(): s.index for s in ex.slave_infos()}
    assert set(index) == {"task", "regulator", "plant"}
    vr_y = {v.name: v.valueReference for v in read_model_description(str(plant_fmu)).modelVariables}["y"]
    observer = CosimObserver.create_time_series(buffer_size=STEPS + 10)
    ex.add_observer(observer)
    observer.start_time_series(index["plant"], vr_y, CosimVariableType.REAL)
    ex.step(STEPS)
    times, _steps, y = observer.time_series_real_samples(index["plant"], vr_y, from_step=0,
                                                          sample_count=STEPS + 1)
    y = np.asarray(y)
    # libcosimpy trims the sample of step 0 from the end: compare what it returns.
    n = len(y)
    assert n >= STEPS
    assert np.array_equal(np.asarray(times[:n]), np.arange(n) * 1_000_000)
    assert np.max(np.abs(y - ours["y"][:n])) <= 1e-9


def test_ecospy_runs_the_ssp(ssp_file, ours, tmp_path, monkeypatch):
    from ecospy import EcosSimulation

    # ecos unpacks the SSP into $TMPDIR/ecos_ssp_<uuid> and leaves it there.
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    sim = EcosSimulation(step_size=0.001, ssp_path=str(ssp_file))
    try:
        sim.init(parameter_set="paper")
        y = [sim.get_real("plant::y")]
        for _ in range(STEPS):
            sim.step(1)
            y.append(sim.get_real("plant::y"))
        assert sim.get_time() == pytest.approx(100.0, abs=1e-9)
    finally:
        sim.terminate()
        sim.free()
    assert np.max(np.abs(np.asarray(y) - ours["y"])) <= 1e-9


def _ecos_trace(ssp_file, chunks: int) -> list[float]:
    from ecospy import EcosSimulation

    sim = EcosSimulation(step_size=0.001, ssp_path=str(ssp_file))
    try:
        sim.init(parameter_set="paper")
        y = [sim.get_real("plant::y")]
        for _ in range(chunks):
            sim.step(500)  # the way its users run it: many steps a call
            y.append(sim.get_real("plant::y"))
    finally:
        sim.terminate()
        sim.free()
    return y


def _libcosim_trace(ssp_file, chunks: int) -> list[float]:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_ssp_file(str(ssp_file), step_size=1_000_000)
    plant = {s.name.decode(): s.index for s in ex.slave_infos()}["plant"]
    y_ref = {v.name.decode(): v.reference for v in ex.slave_variables(plant)}["y"]
    observer = CosimObserver.create_last_value()
    ex.add_observer(observer)
    y = []
    for _ in range(chunks):
        ex.step(500)
        y.append(observer.last_real_values(plant, [y_ref])[0])
    return y


@pytest.mark.parametrize("trace", [_ecos_trace, _libcosim_trace], ids=["ecospy", "libcosimpy"])
def test_a_peer_gets_the_same_trace_on_the_shims_fast_path_and_pythonfmus(
        ssp_file, tmp_path, monkeypatch, trace):
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    runs = {}
    for fast in ("1", "0"):  # ROV_FMU_FAST is read as each instance is made
        monkeypatch.setenv("ROV_FMU_FAST", fast)
        runs[fast] = trace(ssp_file, 4)
    assert runs["1"] == runs["0"]
    assert len(set(runs["1"])) == len(runs["1"])  # the vehicle moved between the samples
