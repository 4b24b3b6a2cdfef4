"""Bad parameters, bad inputs and calls out of order: an FMI error status with a message,
never a crash; the CLI: one line on stderr and exit code 2; failures part-way keep data."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from cli_lines import PROGRESS
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from patience import hang_guard

from cosim.config import RunConfig
from cosim.fmi.build import FMU_NAMES
from cosim.fmi.instance import FmuError
from cosim.master import run_cosimulation
from plant.rov import RovModel, RovParameters


class Logged:
    """An FMU2Slave with a logger that keeps the messages."""

    def __init__(self, path):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages: list[str] = []
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName="x", fmiCallLogger=None)
        self.slave.instantiate(callbacks=self._callbacks())

    def _callbacks(self):
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(
            lambda env, name, status, cat, msg: self.messages.append(msg.decode()))
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._cb = cb
        return cb

    def close(self):
        self.slave.freeInstance()
        import shutil

        shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture
def logged(request):
    opened = []

    def open_(path):
        f = Logged(path)
        opened.append(f)
        return f

    yield open_
    for f in opened:
        f.close()


def _init_with(f, **params):
    f.slave.setupExperiment(startTime=0.0)
    f.slave.enterInitializationMode()
    for name, value in params.items():
        if isinstance(value, bool):
            f.slave.setBoolean([f.vr[name]], [value])
        elif isinstance(value, int):
            f.slave.setInteger([f.vr[name]], [value])
        else:
            f.slave.setReal([f.vr[name]], [value])
    f.slave.exitInitializationMode()


@pytest.mark.parametrize("fmu,params,name", [
    ("Regulator", {"k": 0.0}, "k"), ("Regulator", {"h": -1.0}, "h"),
    ("Regulator", {"T_r": 0.0}, "T_r"), ("Regulator", {"T_delta": -0.001}, "T_delta"),
    ("Regulator", {"u_min": 1.0, "u_max": 1.0}, "u_min"), ("Regulator", {"sigma": 0.3}, "sigma"),
    ("Regulator", {"k": math.nan}, "k"),
    ("RovPlant", {"m": 0.0}, "m"), ("RovPlant", {"towed": False, "L_c": 40.0}, "L_c"),
    ("RovPlant", {"D_c": -0.02}, "D_c"), ("RovPlant", {"C_n": -1.0}, "C_n"),
    ("RovPlant", {"rho": math.inf}, "rho"), ("RovPlant", {"y0": -55.0}, "y0"),
    ("RovPlant", {"towed": False, "y0": -25.0}, "y0"),
    ("RovPlant", {"tether_model": 1, "tether_segments": 5}, "tether_segments"),
    ("RovPlant", {"tether_model": 1, "tether_dt": 1e-3}, "tether_dt"),
    ("RovPlant", {"tether_model": 3}, "tether_model"),
])
def test_bad_parameter_is_an_error_that_names_it(fmu_dir, logged, fmu, params, name):
    f = logged(fmu_dir / f"{fmu}.fmu")
    with pytest.raises(FMICallException, match=r"fmi2ExitInitializationMode failed with status 3"):
        _init_with(f, **params)
    text = " ".join(f.messages)
    assert f"parameter {name} = " in text and "valid is" in text, f.messages
    with pytest.raises(FMICallException, match="status 3"):  # and it stays refused
        f.slave.doStep(0.0, 0.001)


def test_bad_task_kind(task_fmu, logged):
    f = logged(task_fmu)
    f.slave.setupExperiment(startTime=0.0)
    f.slave.enterInitializationMode()
    f.slave.setInteger([f.vr["kind"]], [7])
    with pytest.raises(FMICallException, match="status 3"):
        f.slave.exitInitializationMode()
    assert any("kind = 7" in m for m in f.messages)


@pytest.mark.parametrize("fmu,inp", [("Regulator", "y"), ("Regulator", "y_g"), ("RovPlant", "u")])
@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_input_is_an_error(fmu_dir, logged, fmu, inp, value):
    f = logged(fmu_dir / f"{fmu}.fmu")
    _init_with(f)
    with pytest.raises(FMICallException, match="status 3"):
        f.slave.setReal([f.vr[inp]], [value])
    assert any("non-finite" in m for m in f.messages)


@pytest.mark.parametrize("fmu", ["Regulator", "RovPlant", "Task"])
def test_calls_out_of_order_and_bad_references(fmu_dir, logged, fmu):
    f = logged(fmu_dir / f"{fmu}.fmu")
    s = f.slave
    with pytest.raises(FMICallException, match="status 3"):
        s.doStep(0.0, 0.001)  # before initialization
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    real_param = next(v for v in f.md.modelVariables
                      if v.causality == "parameter" and v.type == "Real")
    with pytest.raises(FMICallException, match="status 3"):
        s.setReal([real_param.valueReference], [1.0])  # fixed after initialization
    assert any("fixed" in m for m in f.messages)
    for call in (lambda: s.getReal([9999]), lambda: s.setReal([9999], [1.0]),
                 lambda: s.getBoolean([f.vr[real_param.name]]), lambda: s.getString([0]),
                 lambda: s.setString([0], ["x"]), lambda: s.setBoolean([9999], [True])):
        with pytest.raises(FMICallException, match="status 3"):
            call()
    assert any("9999" in m for m in f.messages)
    s.doStep(0.0, 0.001)  # after refused calls the instance still works
    s.terminate()


FMUS = list(FMU_NAMES)


@pytest.mark.parametrize("fmu", FMUS)
def test_after_terminate_only_reading_reset_and_free_remain(fmu_dir, logged, fmu):
    """pythonfmu's binary answered fmi2OK to fmi2DoStep and fmi2SetReal after
    fmi2Terminate. The FMI 2.0 state machine allows the getters there (the final values)."""
    f = logged(fmu_dir / f"{fmu}.fmu")
    s = f.slave
    _init_with(f)
    s.doStep(0.0, 0.001)
    out = next(v for v in f.md.modelVariables if v.causality == "output" and v.type == "Real")
    final = s.getReal([out.valueReference])
    s.terminate()
    assert s.getReal([out.valueReference]) == final
    inp = next((v for v in f.md.modelVariables if v.causality == "input"), out)
    for name, call in (("fmi2DoStep", lambda: s.doStep(0.001, 0.001)),
                       ("fmi2SetReal", lambda: s.setReal([inp.valueReference], [0.0])),
                       ("fmi2EnterInitializationMode", s.enterInitializationMode),
                       ("fmi2Terminate", s.terminate)):
        del f.messages[:]
        with pytest.raises(FMICallException, match="status 3"):
            call()
        assert f.messages == [f"{name} refused: the instance is terminated (fmi2Reset or "
                              "fmi2FreeInstance, or read its values)"]
    s.reset()  # and the instance runs again
    _init_with(f)
    s.doStep(0.0, 0.001)


_INSTANTIATED = "instantiated (fmi2EnterInitializationMode comes first)"
_INITIALIZING = "in initialization mode (fmi2ExitInitializationMode ends it)"
_STEPPING = "initialized (stepping)"


@pytest.mark.parametrize("fmu", FMUS)
def test_the_fmi_state_machine_is_followed(fmu_dir, logged, fmu):
    """Each call out of its state is fmi2Error naming the state the instance is in, and
    changes nothing: pythonfmu's binary answered fmi2OK (and a late setupExperiment
    moved the clock)."""
    f = logged(fmu_dir / f"{fmu}.fmu")
    s = f.slave

    def refused(name, call, state):
        del f.messages[:]
        with pytest.raises(FMICallException, match="status 3"):
            call()
        assert f.messages == [f"{name} refused: the instance is {state}"], f.messages

    refused("fmi2ExitInitializationMode", s.exitInitializationMode, _INSTANTIATED)
    refused("fmi2Terminate", s.terminate, _INSTANTIATED)
    refused("fmi2DoStep", lambda: s.doStep(0.0, 0.001), _INSTANTIATED)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    refused("fmi2EnterInitializationMode", s.enterInitializationMode, _INITIALIZING)
    refused("fmi2SetupExperiment", lambda: s.setupExperiment(startTime=5.0), _INITIALIZING)
    refused("fmi2Terminate", s.terminate, _INITIALIZING)
    s.exitInitializationMode()
    refused("fmi2ExitInitializationMode", s.exitInitializationMode, _STEPPING)
    refused("fmi2EnterInitializationMode", s.enterInitializationMode, _STEPPING)
    refused("fmi2SetupExperiment", lambda: s.setupExperiment(startTime=5.0), _STEPPING)
    s.doStep(0.0, 0.001)  # the clock did not move: the experiment still starts at 0 s
    s.terminate()
    s.reset()  # back to instantiated: the sequence runs again
    _init_with(f)
    s.doStep(0.0, 0.001)


@pytest.mark.parametrize("fmu", ["Regulator", "RovPlant"])
def test_a_step_starts_where_the_last_one_ended(fmu_dir, logged, fmu):
    """A communication point that is not finite, goes back, or skips ahead (beyond a
    relative 1e-9) is refused; pythonfmu's binary accepted each."""
    f = logged(fmu_dir / f"{fmu}.fmu")
    s = f.slave
    _init_with(f)  # the experiment starts at 0 s
    for t, say in ((math.nan, "currentCommunicationPoint nan s is not finite"),
                   (0.002, "currentCommunicationPoint 0.002 s is not where the last step "
                           "ended, 0 s")):
        del f.messages[:]
        with pytest.raises(FMICallException, match="status 3"):
            s.doStep(t, 0.001)
        assert f.messages == [f"fmi2DoStep refused: {say}"], f.messages
    for k in range(3):
        s.doStep(k * 0.001, 0.001)  # k dt, not the sum of the steps: both are accepted
    for t in (0.002, 0.004, math.inf):
        with pytest.raises(FMICallException, match="status 3"):
            s.doStep(t, 0.001)
    s.doStep(0.003 * (1 + 5e-10), 0.001)  # inside 1e-9 relative: a master's rounding


def test_a_freed_instance_is_refused_and_freeing_it_again_does_nothing(regulator_fmu, tmp_path):
    """pythonfmu's binary crashed the host (SIGSEGV) on a second fmi2FreeInstance. In a
    child process, so that a crash fails this test instead of the test worker."""
    script = f"""
from ctypes import c_double, c_uint
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
md = read_model_description({str(regulator_fmu)!r})
s = FMU2Slave(guid=md.guid, unzipDirectory=extract({str(regulator_fmu)!r},
                                                   unzipdir={str(tmp_path / "fmu")!r}),
              modelIdentifier="Regulator", instanceName="x")
s.instantiate()
c, dll = s.component, s.dll
dll.fmi2FreeInstance(c)
vr, v = (c_uint * 1)(0), (c_double * 1)()
print("after free:", dll.fmi2DoStep(c, c_double(0.0), c_double(0.001), 1),
      dll.fmi2GetReal(c, vr, 1, v), dll.fmi2Terminate(c))
dll.fmi2FreeInstance(c)
print("freed twice")
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=hang_guard(6), cwd=tmp_path)
    assert out.returncode == 0, (out.returncode, out.stderr)
    assert out.stdout.split("\n")[:2] == ["after free: 3 3 3", "freed twice"]


def test_reset_returns_to_the_initial_state(plant_fmu):
    f = Logged(plant_fmu)
    try:
        def run():
            _init_with(f)
            f.slave.setReal([f.vr["u"]], [0.6])
            for k in range(500):
                f.slave.doStep(k * 0.001, 0.001)
            return f.slave.getReal([f.vr["y"], f.vr["v"]])

        first = run()
        f.slave.reset()
        assert run() == first
    finally:
        f.close()


def test_two_plant_instances_are_independent(plant_fmu):
    a, b = Logged(plant_fmu), Logged(plant_fmu)
    try:
        _init_with(a)
        _init_with(b, y0=-12.0, m_payload=40.0)
        for k in range(300):
            a.slave.setReal([a.vr["u"]], [0.5])
            b.slave.setReal([b.vr["u"]], [-0.5])
            a.slave.doStep(k * 0.001, 0.001)
            b.slave.doStep(k * 0.001, 0.001)
        ya, yb = a.slave.getReal([a.vr["y"]])[0], b.slave.getReal([b.vr["y"]])[0]
        for y, u, params in ((ya, 0.5, {}), (yb, -0.5, {"y0": -12.0, "m_payload": 40.0})):
            model = RovModel(RovParameters(**params))
            model.set_input(u)
            for k in range(300):
                model.advance(k * 0.001, 0.001)
            assert y == model.y
    finally:
        a.close()
        b.close()


def test_unsafe_archive_is_not_extracted(tmp_path, regulator_fmu, plant_fmu):
    evil = tmp_path / "evil.fmu"
    with zipfile.ZipFile(regulator_fmu) as zin, zipfile.ZipFile(evil, "w") as zout:
        for info in zin.infolist():
            zout.writestr(info, zin.read(info))
        zout.writestr("../escaped.txt", "gotcha")
    with pytest.raises(FmuError, match="escapes the extraction folder"):
        run_cosimulation(evil, plant_fmu, RunConfig(duration=0.01), progress=False)
    assert not (Path(tempfile.gettempdir()) / "escaped.txt").exists()


# -- the command line ---------------------------------------------------------------------

def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True,
                          text=True, cwd=cwd)


def _one_line_exit_2(out, *needles):
    assert out.returncode == 2, (out.returncode, out.stderr)
    assert "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()  # a progress line may precede the error
    assert sum(line.startswith("error:") for line in lines) == 1, out.stderr
    assert all(line.startswith("error:") or PROGRESS.match(line) for line in lines), out.stderr
    for n in needles:
        assert n in out.stderr, out.stderr


def test_cli_bad_input(tmp_path, regulator_fmu, plant_fmu, monkeypatch):
    monkeypatch.setenv("ROV_COSIM_FMUS", str(regulator_fmu.parent))  # never the checkout's
    corrupt = tmp_path / "corrupt.fmu"
    corrupt.write_bytes(b"PK\x03\x04 broken")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    common = ["run", "--duration", "0.01", "--no-plot", "--out", str(tmp_path / "o")]
    _one_line_exit_2(_cli("run", "--scenario", "typhoon"), "typhoon")
    _one_line_exit_2(_cli(*common, "--regulator", str(tmp_path / "none.fmu"),
                          "--plant", str(plant_fmu)), "does not exist")
    _one_line_exit_2(_cli(*common, "--regulator", str(corrupt), "--plant", str(plant_fmu)),
                     "not an FMU")
    _one_line_exit_2(_cli(*common, "--regulator", str(plant_fmu), "--plant", str(plant_fmu)),
                     "missing Real input 'y_g'")
    _one_line_exit_2(_cli(*common, "--regulator", str(regulator_fmu), "--plant", str(plant_fmu),
                          "--set", "regulator.kk=3"), "no parameter 'kk'", "valid names")
    _one_line_exit_2(_cli(*common, "--regulator", str(regulator_fmu), "--plant", str(plant_fmu),
                          "--set", "plant.m=heavy"), "plant.m = 'heavy'")
    _one_line_exit_2(_cli(*common, "--regulator", str(regulator_fmu), "--plant", str(plant_fmu),
                          "--set", "regulator.k=-3"), "parameter k = -3.0")
    _one_line_exit_2(_cli("run", "--duration", "-1"), "--duration")
    _one_line_exit_2(_cli("run", "--dt", "abc"), "--dt")
    if os.geteuid() != 0:  # root can write anywhere: the two cases below work as root too
        _one_line_exit_2(_cli("run", "--out", str(ro), "--duration", "0.01"), "not writable")
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder\n")
    _one_line_exit_2(_cli("run", "--out", str(a_file), "--duration", "0.01"), "not writable")
    assert a_file.read_text() == "not a folder\n"
    _one_line_exit_2(_cli("run", "--out", "/proc/forbidden", "--duration", "0.01"), "not writable")


def test_cli_failure_part_way_keeps_the_csv(tmp_path, regulator_fmu, plant_fmu):
    out = _cli("run", "--scenario", "step", "--duration", "60", "--no-plot", "--out",
               str(tmp_path), "--regulator", str(regulator_fmu), "--plant", str(plant_fmu),
               "--set", "plant.F_break=1962", "--output-interval", "0.001")
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert "stopped at t = " in out.stderr and "tether overload" in out.stderr
    rows = np.loadtxt(tmp_path / "Regulator" / "step.csv", delimiter=",", skiprows=1)
    t_stop = float(out.stderr.split("stopped at t = ")[1].split()[0])
    # The tension at the stern passes 1962 N only below about 11.2 m (the towed line's
    # 1960.3 N at 10 m, 1964.9 N at 12.5 m), and the task first goes below 10 m at
    # t = 25 s (its first descending step); 60 s is the run's end.
    assert rows[-1, 0] == pytest.approx(t_stop) and 25.0 < t_stop < 60.0


def test_two_runs_give_byte_identical_csv(tmp_path, regulator_fmu, plant_fmu):
    for d in ("a", "b"):
        out = _cli("run", "--scenario", "harmonic", "--duration", "5", "--no-plot", "--out",
                   str(tmp_path / d), "--regulator", str(regulator_fmu), "--plant", str(plant_fmu),
                   "--output-interval", "0.001")
        assert out.returncode == 0, out.stderr
    a = (tmp_path / "a" / "Regulator" / "harmonic.csv").read_bytes()
    # 5001 rows of 13 numbers: well over 100 kB unless the file is cut short.
    assert a == (tmp_path / "b" / "Regulator" / "harmonic.csv").read_bytes() and len(a) > 100_000
