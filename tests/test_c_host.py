"""The FMUs in a plain C host: nothing preloaded, an empty environment."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import extract, read_model_description

from cosim.config import RunConfig
from cosim.master import run_cosimulation
from task.signals import Task

HOST = Path(__file__).parent / "c_host" / "cosim_host.c"


@pytest.fixture(scope="module")
def host_binary(tmp_path_factory):
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.fail("gcc is needed for the C host test (.ci/run installs it)")
    exe = tmp_path_factory.mktemp("c_host") / "cosim_host"
    include = Path(fmpy.__file__).parent / "c-code"
    subprocess.run([cc, "-O2", "-Wall", f"-I{include}", "-o", str(exe), str(HOST), "-ldl", "-lm"],
                   check=True)
    return exe


def test_closed_loop_in_a_c_host_matches_the_fmpy_master(host_binary, regulator_fmu, plant_fmu,
                                                         tmp_path):
    reg_md, pl_md = read_model_description(str(regulator_fmu)), read_model_description(str(plant_fmu))
    rv = {v.name: v.valueReference for v in reg_md.modelVariables}
    pv = {v.name: v.valueReference for v in pl_md.modelVariables}
    reg_dir, pl_dir = extract(str(regulator_fmu)), extract(str(plant_fmu))
    out = tmp_path / "c_host.csv"
    try:
        proc = subprocess.run(
            ["env", "-i", "PATH=/usr/bin:/bin", str(host_binary),
             reg_dir, reg_md.coSimulation.modelIdentifier, pl_dir,
             pl_md.coSimulation.modelIdentifier, str(rv["y_g"]), str(rv["y"]), str(rv["u"]),
             str(pv["u"]), str(pv["y"]), "10", "0.001", str(out)],
            capture_output=True, text=True, timeout=300,
        )
    finally:
        shutil.rmtree(reg_dir, ignore_errors=True)
        shutil.rmtree(pl_dir, ignore_errors=True)
    assert proc.returncode == 0, proc.stderr
    c = np.loadtxt(out, delimiter=",", skiprows=1)
    ours = run_cosimulation(regulator_fmu, plant_fmu,
                            RunConfig(task=Task.paper("step"), duration=10.0), progress=False)
    assert len(c) == ours.n == 10001
    assert np.max(np.abs(c[:, 0] - ours.time)) == 0.0
    assert np.max(np.abs(c[:, 1] - ours["y"])) <= 1e-9
    assert np.max(np.abs(c[:, 2] - ours["u"])) <= 1e-9
    assert ours["y"][-1] > -8.0  # the loop did move the vehicle toward -7.5 m
