"""The regulator in other people's vehicles: ``tune --plant-fmu`` on a black-box plant
FMU, and the Regulator controlling a plant that is not ours (tests/c_plant: an AUV's
heave in C, no Python) in our master, ecos and libcosim, checked against scipy."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from c_plants import Auv, build_auv
from fmpy_driver import fmu_variant
from patience import hang_guard
from scipy.integrate import solve_ivp

from cosim.config import RunConfig
from cosim.fmi.ssp import COMPONENTS, PARAMETERS, ssp_bytes
from cosim.master import run_cosimulation
from plant.rov import RovModel, RovParameters
from regulator.tuning import Domain, alpha2_over
from task.signals import Task

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def auvs(tmp_path_factory) -> dict[str, Path]:
    """AuvHeave.fmu built twice: with fmi2Get/SetFMUstate and without."""
    d = tmp_path_factory.mktemp("auv")
    (d / "stateless").mkdir()
    return {"FMU state": build_auv(d / "AuvHeave.fmu"),
            "fresh initialization": build_auv(d / "stateless" / "AuvHeave.fmu",
                                              with_state=False)}


def _tune(*args: str, tmp: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    if tmp is not None:
        tmp.mkdir(exist_ok=True)
        env["TMPDIR"] = str(tmp)
    return subprocess.run([sys.executable, "-m", "cosim", "tune", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=hang_guard(30), env=env)


@pytest.mark.parametrize("method", ["FMU state", "fresh initialization"])
def test_the_probe_finds_the_c_plants_closed_form(auvs, method, tmp_path):
    """alpha_2 = m / (2 K_t |u|) over u in [-1, -0.1] U [0.1, 1]: [0.375, 3.75] s^2/m.
    Regression guard 1e-3: measured 8.5e-5 and 2.1e-5 (the probe's step, extrapolated)."""
    out = _tune("--plant-fmu", str(auvs[method]), "--json", tmp=tmp_path / "t")
    assert out.returncode == 0, out.stderr
    js = json.loads(out.stdout)
    auv = Auv()
    assert js["alpha2_min"] == pytest.approx(auv.alpha2(1.0), rel=1e-3)
    assert js["alpha2_max"] == pytest.approx(auv.alpha2(0.1), rel=1e-3)
    assert js["probe"]["method"] == method and 0.0 < js["probe"]["error_bound"] < 0.01
    assert abs(js["alpha2_min_at"][0]) == pytest.approx(1.0)
    assert abs(js["alpha2_max_at"][0]) == pytest.approx(0.1)
    assert not list((tmp_path / "t").iterdir())


def test_the_probe_agrees_with_the_white_box_tuner_on_rovplant(plant_fmu):
    """RovPlant.fmu probed against the model's own d y''/d u, on a domain where the
    white box leaves nothing out (v in [-0.3, 0.3] m/s: beyond, the flow overruns the
    propeller at low command, which only the white box can see). Regression guard 1e-3:
    measured 4.8e-5 and 2.6e-5."""
    out = _tune("--plant-fmu", str(plant_fmu), "--v-range", "-0.3", "0.3", "--json")
    assert out.returncode == 0, out.stderr
    js = json.loads(out.stdout)
    model = RovModel(RovParameters(tether_model=0))
    white = alpha2_over(model.dydu, Domain(v_range=(-0.3, 0.3)), where=model.thrust_follows)
    assert js["alpha2_min"] == pytest.approx(white.smallest, rel=1e-3)
    assert js["alpha2_max"] == pytest.approx(white.largest, rel=1e-3)
    assert js["probe"]["method"] == "FMU state"


def _model_exchange_only(src: Path, dest: Path) -> Path:
    import re

    with zipfile.ZipFile(src) as z:
        xml = z.read("modelDescription.xml").decode()
    xml = re.sub(r"<CoSimulation [^>]*/>", '<ModelExchange modelIdentifier="AuvHeave"/>', xml)
    return fmu_variant(src, dest, drop=("modelDescription.xml",),
                       add={"modelDescription.xml": xml.encode()})


@pytest.mark.parametrize(("args", "needle"), [
    (("--input", "x"), "--input x: AuvHeave.fmu has no Real input of that name; its Real "
                       "inputs: u"),
    (("--output", "z"), "--output z: AuvHeave.fmu has no Real output of that name"),
    (("--u-range", "1", "0.1"), "u range 1 = (1.0, 0.1)"),
    (("--v-range", "0.5", "0.5"), "v range = (0.5, 0.5)"),
    (("--set", "nope=1"), "--set nope: AuvHeave.fmu has no parameter of that name"),
    (("--set", "m=-1"), "m, K_t and h_max must be > 0"),
    (("--set", "B=1e308"), "the probe at u = "),  # the plant's step fails there
    (("--speed-parameter", "w0"), "--speed-parameter w0: AuvHeave.fmu has no parameter"),
])
def test_what_the_probe_cannot_take_is_one_line_and_exit_2(auvs, tmp_path, args, needle):
    out = _tune("--plant-fmu", str(auvs["FMU state"]), *args, tmp=tmp_path / "t")
    assert out.returncode == 2, out.stderr
    assert out.stderr.count("\n") == 1 and needle in out.stderr, out.stderr
    assert not list((tmp_path / "t").iterdir())  # its extraction went with the instance


def test_a_model_exchange_fmu_is_refused(auvs, tmp_path):
    fmu = _model_exchange_only(auvs["FMU state"], tmp_path / "Me.fmu")
    out = _tune("--plant-fmu", str(fmu), tmp=tmp_path / "t")
    assert out.returncode == 2 and "not a co-simulation FMU" in out.stderr, out.stderr
    assert out.stderr.count("\n") == 1 and not list((tmp_path / "t").iterdir())


# -- the Regulator on the C plant -----------------------------------------------------------

@pytest.fixture(scope="module")
def tuned(auvs) -> dict[str, float]:
    """k, h the criteria give for the C plant, through the probe."""
    out = _tune("--plant-fmu", str(auvs["FMU state"]), "--json")
    assert out.returncode == 0, out.stderr
    js = json.loads(out.stdout)
    return {"k": js["k"], "h": js["h"]}


DURATION = 5.0  # s: the first step's transient and its settling
START = {"y0": -10.0}


def _config(tuned, coupling="gauss-seidel") -> RunConfig:
    return RunConfig(task=Task.paper("step"), duration=DURATION, coupling=coupling,
                     regulator_parameters=dict(tuned), plant_parameters=START)


def test_the_regulator_controls_the_c_plant_and_scipy_agrees(regulator_fmu, auvs, tuned):
    """Our master, Regulator.fmu on AuvHeave.fmu with the tuned gains. The plant's own
    integration (RK4, 1 ms sub-steps) against scipy's DOP853 at rtol 1e-12 over each
    step, u held as the master held it: regression guard 1e-10 m, measured 8.6e-12."""
    res = run_cosimulation(regulator_fmu, auvs["FMU state"], _config(tuned), progress=False)
    assert res.completed, res.info.stop_reason
    t, y, u = res.time, res["y"], res["u"]
    auv = Auv(y0=START["y0"])
    state, worst = np.array([auv.y0, auv.v0]), 0.0
    for i in range(len(t) - 1):
        sol = solve_ivp(lambda _t, x, ui=u[i]: [x[1], auv.acceleration(ui, x[1])],
                        (t[i], t[i + 1]), state, method="DOP853", rtol=1e-12, atol=1e-14)
        state = sol.y[:, -1]
        worst = max(worst, abs(state[0] - y[i + 1]))
    assert worst <= 1e-10, worst
    # The task's first half-period (-10 to -7.5 m at t = 0) is on its way: the regulator
    # works the plant.
    assert abs(y[-1] + 7.5) < 0.5 and np.all(np.abs(u) <= 1.0)


def _auv_ssp(tmp: Path, regulator_fmu: Path, auv: Path, tuned) -> Path:
    fmus = tmp / "fmus"
    fmus.mkdir()
    for f in (regulator_fmu, regulator_fmu.parent / "Task.fmu", auv):
        (fmus / f.name).write_bytes(f.read_bytes())
    components = dict(COMPONENTS) | {"plant": ("AuvHeave.fmu", {"u": "input", "y": "output"})}
    parameters = dict(PARAMETERS) | {"regulator": PARAMETERS["regulator"] | tuned,
                                     "plant": dict(START)}
    path = tmp / "AuvDepthControl.ssp"
    path.write_bytes(ssp_bytes(fmus, components, parameters))
    return path


@pytest.fixture(scope="module")
def jacobi(regulator_fmu, auvs, tuned):
    """Our master's trace in the peers' coupling (each steps on the last point's inputs)."""
    res = run_cosimulation(regulator_fmu, auvs["FMU state"], _config(tuned, "jacobi"),
                           progress=False)
    assert res.completed
    return res["y"]


def test_ecos_runs_the_regulator_on_the_c_plant(regulator_fmu, auvs, tuned, jacobi, tmp_path,
                                                monkeypatch):
    from ecospy import EcosSimulation

    ssp = _auv_ssp(tmp_path, regulator_fmu, auvs["FMU state"], tuned)
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    sim = EcosSimulation(step_size=0.001, ssp_path=str(ssp))
    try:
        sim.init(parameter_set="paper")
        y = [sim.get_real("plant::y")]
        for _ in range(round(DURATION / 0.001) // 500):
            sim.step(500)
            y.append(sim.get_real("plant::y"))
    finally:
        sim.terminate()
        sim.free()
    assert np.max(np.abs(np.asarray(y) - jacobi[::500])) <= 1e-9


def test_libcosim_runs_the_regulator_on_the_c_plant(regulator_fmu, auvs, tuned, jacobi,
                                                    tmp_path):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    ssp = _auv_ssp(tmp_path, regulator_fmu, auvs["FMU state"], tuned)
    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=1_000_000)
    plant = {s.name.decode(): s.index for s in ex.slave_infos()}["plant"]
    y_ref = {v.name.decode(): v.reference for v in ex.slave_variables(plant)}["y"]
    observer = CosimObserver.create_last_value()
    ex.add_observer(observer)
    y = []
    for _ in range(round(DURATION / 0.001) // 500):
        ex.step(500)
        y.append(observer.last_real_values(plant, [y_ref])[0])
    assert np.max(np.abs(np.asarray(y) - jacobi[500::500])) <= 1e-9
