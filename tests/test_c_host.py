"""The FMUs in a plain C host: nothing preloaded, an empty environment."""

from __future__ import annotations

import subprocess

import numpy as np
from c_hosts import ClosedLoop, environment, read_csv
from patience import hang_guard

from cosim.config import RunConfig
from cosim.master import run_cosimulation
from task.signals import Task


def test_closed_loop_in_a_c_host_matches_the_fmpy_master(host_binary, regulator_fmu, plant_fmu,
                                                         tmp_path):
    loop = ClosedLoop(regulator_fmu, plant_fmu, tmp_path)
    out = tmp_path / "c_host.csv"
    proc = subprocess.run([*environment(), str(host_binary), *loop.args(10.0, out)],
                          capture_output=True, text=True, timeout=hang_guard(15))
    assert proc.returncode == 0, proc.stderr
    c = read_csv(out)
    ours = run_cosimulation(regulator_fmu, plant_fmu,
                            RunConfig(task=Task.paper("step"), duration=10.0), progress=False)
    assert len(c["time"]) == ours.n == 10001
    assert np.max(np.abs(c["time"] - ours.time)) == 0.0
    # The same Python code on the same interpreter, the same doubles in the same order.
    assert np.array_equal(c["y"], ours["y"]) and np.array_equal(c["u"], ours["u"])
    assert ours["y"][-1] > -8.0  # the loop did move the vehicle toward -7.5 m


def test_an_fmu_freed_unloaded_and_loaded_again_runs_again(host_binary, regulator_fmu,
                                                           plant_fmu, tmp_path):
    """Three runs in one process, each loading both FMUs with dlopen and freeing and
    unloading them at its end, the plant with a heavy tether and no tether cache, so each
    run imports scipy and numpy (pythonfmu's binary alone finalized the interpreter on
    unload; numpy then fails in the next: 'cannot load module more than once per
    process')."""
    loop = ClosedLoop(regulator_fmu, plant_fmu, tmp_path)
    out = tmp_path / "run.csv"
    proc = subprocess.run([*environment(ROV_LFM_CACHE_DIR="",
                                        COSIM_HOST_SET_plant=loop.set_plant(w_c=2.0)),
                           str(host_binary), *loop.args(2.0, out, runs=3)],
                          capture_output=True, text=True, timeout=hang_guard(15))
    assert proc.returncode == 0, proc.stderr
    first = out.read_bytes()
    assert len(first.splitlines()) == 2002
    assert (tmp_path / "run.csv.1").read_bytes() == first
    assert (tmp_path / "run.csv.2").read_bytes() == first
    ours = run_cosimulation(regulator_fmu, plant_fmu,
                            RunConfig(task=Task.paper("step"), duration=2.0,
                                      plant_parameters={"w_c": 2.0}), progress=False)
    assert np.array_equal(read_csv(out)["y"], ours["y"])  # the heavy tether did act
