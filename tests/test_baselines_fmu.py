"""The baseline FMUs and the option FMU against their plain laws, and in the master."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.config import RunConfig
from cosim.master import run_cosimulation
from cosim.plainloop import run_plain
from cosim.regulators import REGULATORS
from task.signals import Task


@pytest.mark.parametrize("name", ["lfm-exit", "pid", "inverse"])
@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
def test_fmu_equals_plain_law(fmu_dir, name, coupling):
    choice = REGULATORS[name]
    cfg = RunConfig(task=Task.paper("harmonic" if name == "inverse" else "step"), duration=8.0,
                    coupling=coupling, regulator_parameters=dict(choice.parameters),
                    noise_std=0.02 if name == "pid" else 0.0, noise_seed=5)
    fmu = run_cosimulation(fmu_dir / f"{choice.fmu}.fmu", fmu_dir / "RovPlant.fmu", cfg,
                           progress=False)
    plain = run_plain(cfg, name)
    assert fmu.completed
    assert np.array_equal(np.isnan(fmu.data), np.isnan(plain.data))
    assert np.nanmax(np.abs(fmu.data - plain.data)) <= 1e-12


def test_noise_reaches_the_regulator_only(fmu_dir):
    cfg = RunConfig(task=Task.paper("step"), duration=2.0, noise_std=0.02, noise_seed=1)
    res = run_cosimulation(fmu_dir / "Regulator.fmu", fmu_dir / "RovPlant.fmu", cfg,
                           progress=False)
    noise = res["y_m"] - res["y"]
    # 2001 samples of 2 cm: the sample std spreads by sigma/sqrt(2n) = 1.6 %, the mean by
    # sigma/sqrt(n) = 0.45 mm; both bounds are over six of those.
    assert noise.std() == pytest.approx(0.02, rel=0.1) and abs(noise.mean()) < 0.003
    again = run_cosimulation(fmu_dir / "Regulator.fmu", fmu_dir / "RovPlant.fmu", cfg,
                             progress=False)
    assert np.array_equal(res.data, again.data)  # seeded


def test_inverse_dynamics_gets_the_speed_and_task_rates(fmu_dir):
    # On the harmonic task the inverse controller with the exact model tracks to a few mm:
    # only possible if v, y_g' and y_g'' arrive.
    cfg = RunConfig(task=Task.paper("harmonic"), duration=60.0, output_interval=0.01)
    res = run_cosimulation(fmu_dir / "InverseDynamics.fmu", fmu_dir / "RovPlant.fmu", cfg,
                           progress=False)
    e = (res["y_g"] - res["y"])[res.time > 20.0]
    # Regression guard: measured 1.21 mm (the LFM law, without the rates, lags 0.20 m).
    assert np.abs(e).max() < 2e-3
