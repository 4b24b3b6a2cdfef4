"""The shim's fast path (cosim/fmi/shim/fmu_shim.c): hot get/set/doStep served without
pythonfmu's binary, with every FMI behaviour of the path it replaces.

``ROV_FMU_FAST=0`` turns it off: the reference for each comparison here is the same FMU
driven through pythonfmu's binary."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from c_hosts import ClosedLoop, environment
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2LastSuccessfulTime, fmi2Terminated, fmi2Warning
from fmpy_driver import fmu_variant, open_slave
from patience import hang_guard

from plant.rov import RovModel, RovParameters

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(params=["fast", "pythonfmu"])
def path(request, monkeypatch):
    """Each test of a behaviour runs on both paths."""
    if request.param == "pythonfmu":
        monkeypatch.setenv("ROV_FMU_FAST", "0")
    else:
        monkeypatch.delenv("ROV_FMU_FAST", raising=False)
    return request.param


def _run_cli(fmu_dir: Path, out: Path, fast: bool, *args: str) -> None:
    env = os.environ | {"ROV_FMU_FAST": "1" if fast else "0"}
    subprocess.run([sys.executable, "-m", "cosim", "run", "--fmu-dir", str(fmu_dir), "--out",
                    str(out), "--no-plot", "--quiet", *args], env=env, check=True, cwd=ROOT,
                   capture_output=True, timeout=hang_guard(30))


@pytest.mark.parametrize("args", [
    ("--scenario", "noise", "--duration", "3"),
    ("--scenario", "step", "--duration", "3", "--coupling", "jacobi", "--controller", "inverse"),
])
def test_a_run_gives_the_same_bytes_on_both_paths(fmu_dir, tmp_path, args):
    _run_cli(fmu_dir, tmp_path / "fast", True, *args)
    _run_cli(fmu_dir, tmp_path / "slow", False, *args)
    csvs = sorted((tmp_path / "fast").rglob("*.csv"))
    assert csvs
    for f in csvs:
        assert f.read_bytes() == (tmp_path / "slow" / f.relative_to(tmp_path / "fast")).read_bytes()


def test_the_c_host_gives_the_same_bytes_on_both_paths(host_binary, regulator_fmu, plant_fmu,
                                                        tmp_path):
    loop = ClosedLoop(regulator_fmu, plant_fmu, tmp_path)
    out = {}
    for fast in ("1", "0"):
        out[fast] = tmp_path / f"run{fast}.csv"
        proc = subprocess.run([*environment(ROV_FMU_FAST=fast), str(host_binary),
                               *loop.args(2.0, out[fast])], capture_output=True, text=True,
                              timeout=hang_guard(15))
        assert proc.returncode == 0, proc.stderr
    assert out["1"].read_bytes() == out["0"].read_bytes()
    assert len(out["1"].read_bytes().splitlines()) == 2002


def test_calls_take_effect_in_the_hosts_order(regulator_fmu, path):
    with open_slave(regulator_fmu) as (s, vr):
        s.setReal([vr["y_g"], vr["y"]], [-7.5, -7.0])
        # An input read back (pythonfmu's path) sees the value set (the fast path's).
        assert s.getReal([vr["y_g"], vr["y"]]) == [-7.5, -7.0]
        u1 = s.getReal([vr["u"]])[0]
        state = s.getFMUstate()  # taken with the inputs just set, not applied yet
        s.setReal([vr["y"]], [-8.0])
        u2 = s.getReal([vr["u"]])[0]
        assert u2 != u1  # u depends on y directly
        s.setFMUstate(state)
        assert s.getReal([vr["u"], vr["y"]]) == [u1, -7.0]
        # A set of one input after the restore keeps the other's restored value.
        s.setReal([vr["y_g"]], [-7.5])
        assert s.getReal([vr["u"], vr["y"]]) == [u1, -7.0]
        s.freeFMUstate(state)


def test_outputs_after_a_set_are_refreshed_and_bad_values_reported_at_the_set(plant_fmu, path):
    messages = []
    with open_slave(plant_fmu, messages=messages) as (s, vr):
        model = RovModel(RovParameters())
        for u in (0.5, -0.3):
            s.setReal([vr["u"]], [u])
            model.set_input(u)
            assert s.getReal([vr["F_p"], vr["a"]]) == [model.F_p, model.a]
        # Outside [-1, 1]: clamped, and the warning comes during that set.
        before = len(messages)
        s.setReal([vr["u"]], [2.0])
        assert [m[1] for m in messages[before:]] == [fmi2Warning]
        assert "clamped" in messages[-1][3]
        model.set_input(2.0)
        assert s.getReal([vr["F_p"]]) == [model.F_p]
        with pytest.raises(FMICallException, match="fmi2SetReal failed with status 3"):
            s.setReal([vr["u"]], [float("nan")])
        assert "non-finite input u = nan" in messages[-1][3] and messages[-1][1] == 3


def test_step_status_queries_follow_the_steps(plant_fmu, path):
    with open_slave(plant_fmu, parameters={"F_break": 1962.0}) as (s, vr):
        assert s.getBooleanStatus(fmi2Terminated) == 0
        k = 0
        for k in range(3):
            s.doStep(k * 0.001, 0.001)
        assert s.getRealStatus(fmi2LastSuccessfulTime) == 2 * 0.001 + 0.001
        s.setReal([vr["u"]], [-1.0])  # dive until the tension passes 1962 N (11.2 m)
        with pytest.raises(FMICallException, match="status 3"):
            for k in range(3, 60000):
                s.doStep(k * 0.001, 0.001)
        assert s.getBooleanStatus(fmi2Terminated) == 1
        assert s.getRealStatus(fmi2LastSuccessfulTime) == k * 0.001  # where the step began
        assert s.getBoolean([vr["tether_overload"]]) == [True]  # the failed step's outputs


def _raising_regulator(regulator_fmu: Path, dest: Path) -> Path:
    """Regulator.fmu whose do_step raises (its slave module patched)."""
    with zipfile.ZipFile(regulator_fmu) as z:
        module = z.read("resources/slavemodule.txt").decode().strip()
        src = z.read(f"resources/{module}.py").decode()
    src += "\n\ndef _boom(self, current_time, step_size):\n    raise RuntimeError('boom')\n\n" \
           "Regulator.do_step = _boom\n"
    return fmu_variant(regulator_fmu, dest, drop=(f"resources/{module}.py",),
                       add={f"resources/{module}.py": src.encode()})


#: Run in a process of its own: the patched FMU's modules have the real one's names, and
#: the first loaded in a process would serve both.
_RAISING = """
import json, sys
from fmpy.fmi1 import FMICallException
from fmpy_driver import open_slave
messages, calls = [], []
try:
    with open_slave(sys.argv[1], messages=messages) as (s, vr):
        for call in (lambda: s.doStep(0.0, 0.001), lambda: s.getReal([vr["u"]])):
            try:
                call()
                calls.append("ok")
            except FMICallException as exc:
                calls.append(str(exc))
except FMICallException as exc:
    calls.append(str(exc))
print(json.dumps({"messages": messages, "calls": calls}))
"""


def test_an_exception_in_a_step_is_fatal_with_its_message(regulator_fmu, tmp_path, path):
    fmu = _raising_regulator(regulator_fmu, tmp_path / "Raising.fmu")
    out = subprocess.run([sys.executable, "-c", _RAISING, str(fmu)], capture_output=True,
                         text=True, timeout=hang_guard(6), cwd=Path(__file__).parent, check=True)
    got = json.loads(out.stdout)
    doStep, get, terminate = got["calls"]
    assert "fmi2DoStep failed with status 4" in doStep
    # Refused after a fatal error, never served: the getter (fast) and the terminate.
    assert "status 3" in get and "fmi2Terminate failed with status 3" in terminate
    fatal = [m[3] for m in got["messages"] if m[1] == 4]
    assert len(fatal) == 1 and "Fatal py exception encountered: [doStep" in fatal[0]
    assert "boom" in fatal[0]
    assert "failed fatally" in got["messages"][-1][3]


#: An exception in pythonfmu's own path (initialization), the instance freed, the garbage
#: collected, a new instance of the same FMU run. pythonfmu's handler releases the slave,
#: its class and its log list once, its destructor would again (the shim does not call it
#: after a fatal): the slave, kept alive here as a long-lived object would be, was freed
#: while referenced and the collector crashed.
_FATAL_IN_INIT = """
import gc, sys
from fmpy.fmi1 import FMICallException
from fmpy_driver import open_slave
try:
    with open_slave(sys.argv[1]) as (s, vr):
        pass
except FMICallException as exc:
    print(exc)
for _ in range(3):
    gc.collect()
with open_slave(sys.argv[1], parameters={"k": 30.0}) as (s, vr):
    s.doStep(0.0, 0.001)
    print("second instance stepped")
"""


def test_a_fatal_exception_in_initialization_leaves_the_host_whole(regulator_fmu, tmp_path):
    with zipfile.ZipFile(regulator_fmu) as z:
        module = z.read("resources/slavemodule.txt").decode().strip()
        src = z.read(f"resources/{module}.py").decode()
    src += ("\n\n_exit = Regulator.exit_initialization_mode\n_calls = []\n\n\n"
            "def _boom_once(self):\n    _calls.append(self)\n    if len(_calls) == 1:\n"
            "        raise RuntimeError('boom')\n    return _exit(self)\n\n\n"
            "Regulator.exit_initialization_mode = _boom_once\n")
    fmu = fmu_variant(regulator_fmu, tmp_path / "Raising.fmu", drop=(f"resources/{module}.py",),
                      add={f"resources/{module}.py": src.encode()})
    # Python's debug allocator overwrites what is freed: a use after free shows at once.
    out = subprocess.run([sys.executable, "-c", _FATAL_IN_INIT, str(fmu)], capture_output=True,
                         text=True, timeout=hang_guard(6), cwd=Path(__file__).parent,
                         env={**os.environ, "PYTHONMALLOC": "debug"})
    assert out.returncode == 0, out.stderr[-2000:]  # -11: the host crashed
    assert "fmi2ExitInitializationMode failed with status 4" in out.stdout
    assert "second instance stepped" in out.stdout


def test_the_fast_path_is_announced_and_survives_a_reset(regulator_fmu, monkeypatch):
    monkeypatch.delenv("ROV_FMU_FAST", raising=False)
    messages = []
    with open_slave(regulator_fmu, messages=messages, logging_on=True) as (s, vr):
        assert sum("fast path on" in m[3] for m in messages) == 1
        s.setReal([vr["y_g"], vr["y"]], [-7.5, -7.0])
        before = s.getReal([vr["u"]])
        s.doStep(0.0, 0.001)
        s.reset()
        assert sum("fast path on" in m[3] for m in messages) == 2
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        s.setReal([vr["y_g"], vr["y"]], [-7.5, -7.0])
        assert s.getReal([vr["u"]]) == before


@pytest.mark.parametrize(("fmu", "inputs"), [
    ("Regulator.fmu", {"y": 1e308, "y_g": -1e308}),
    ("PidRegulator.fmu", {"y": 1e308, "y_g": -1e308}),
    ("InverseDynamics.fmu", {"v": 1e200}),
    ("InverseDynamics.fmu", {"y_g_ddot": 1e308}),
])
def test_outputs_that_are_not_finite_are_an_error(fmu_dir, path, fmu, inputs):
    """Huge finite inputs overflowed to inf or NaN outputs with fmi2OK (the inverse
    dynamics' NaN force even became u = 0). A get or a step that would hand such outputs
    over is fmi2Error, with the names and values."""
    messages = []
    with open_slave(fmu_dir / fmu, messages=messages) as (s, vr):
        for name, value in inputs.items():
            try:
                s.setReal([vr[name]], [value])  # pythonfmu's path checks here already
            except FMICallException as exc:
                assert path == "pythonfmu" and "status 3" in str(exc)
        with pytest.raises(FMICallException, match="status 3"):
            s.getReal([vr["u"], vr["u_hat"]])
        with pytest.raises(FMICallException, match="fmi2DoStep failed with status 3"):
            s.doStep(0.0, 0.001)
        errors = [m[3] for m in messages if m[1] == 3]
        assert any("left outputs that are not finite (" in m and "u_hat = " in m
                   for m in errors), errors
