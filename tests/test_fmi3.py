"""The FMI 3.0 Regulator (Regulator3.fmu, pythonfmu3 behind our FMI 3.0 shim): fmpy's FMI
3.0 validation, the same variables and units as the FMI 2.0 Regulator, the same outputs
step for step in one loop against RovPlant.fmu, its errors, its states."""

from __future__ import annotations

import json
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
from c_hosts import BUILD_PYTHON, DEBIAN_PYTHON, SOURCE3, compile_host, elsewhere, environment
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Model, FMU3Slave
from fmpy.validation import validate_fmu
from fmpy_driver import open_slave, open_slave3
from patience import hang_guard

OUTPUTS = ("u", "u_hat", "e", "e_i", "chi_i", "u_hold")


def test_fmpy_validates_it(regulator3_fmu):
    assert validate_fmu(str(regulator3_fmu)) == []
    md = read_model_description(str(regulator3_fmu))
    assert md.fmiVersion == "3.0" and md.coSimulation is not None
    assert md.modelExchange is None and md.scheduledExecution is None


def test_the_same_variables_units_and_dependencies_as_the_fmi2_regulator(regulator_fmu,
                                                                          regulator3_fmu):
    two = {v.name: v for v in read_model_description(str(regulator_fmu)).modelVariables}
    three = {v.name: v for v in read_model_description(str(regulator3_fmu)).modelVariables}
    assert three.pop("time").causality == "independent"
    assert three.keys() == two.keys()
    types = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
    for name, v2 in two.items():
        v3 = three[name]
        assert (types[v2.type], v2.causality, v2.variability, v2.unit, v2.start, v2.min, v2.max,
                v2.description) == (v3.type, v3.causality, v3.variability, v3.unit, v3.start,
                                    v3.min, v3.max, v3.description), name
    deps2 = {o.variable.name: sorted(d.name for d in o.dependencies)
             for o in read_model_description(str(regulator_fmu)).outputs}
    deps3 = {o.variable.name: sorted(d.name for d in o.dependencies)
             for o in read_model_description(str(regulator3_fmu)).outputs}
    assert deps3 == deps2


def test_equal_to_the_fmi2_regulator_step_for_step_against_rovplant(regulator_fmu,
                                                                    regulator3_fmu, plant_fmu):
    """One loop at 1 ms: RovPlant.fmu driven by Regulator3.fmu, Regulator.fmu beside it on
    the same inputs; every output equal at every step, bit for bit (the same law in the
    same Python), through the paper's step task: a 2.5 m descent at t = 1 s, the thruster
    saturated for seconds, then settling (20 s)."""
    with open_slave(plant_fmu, "plant") as (plant, pv), \
            open_slave(regulator_fmu, "fmi2") as (r2, v2), \
            open_slave3(regulator3_fmu, "fmi3") as (r3, v3):
        out2 = [v2[n] for n in OUTPUTS]
        out3 = [v3[n] for n in OUTPUTS]
        y0 = plant.getReal([pv["y"]])[0]
        dt, saturated, steps = 1e-3, 0, 20_000
        for k in range(steps + 1):
            t = k * dt
            y_g = y0 if t < 1.0 else y0 - 2.5
            y = plant.getReal([pv["y"]])[0]
            r2.setReal([v2["y_g"], v2["y"]], [y_g, y])
            r3.setFloat64([v3["y_g"], v3["y"]], [y_g, y])
            a, b = r2.getReal(out2), r3.getFloat64(out3)
            assert a == b, (t, a, b)
            assert r2.getBoolean([v2["saturated"]]) == r3.getBoolean([v3["saturated"]]), t
            saturated += r3.getBoolean([v3["saturated"]])[0]
            if k == steps:
                break
            plant.setReal([pv["u"]], [b[0]])
            plant.doStep(t, dt)
            r2.doStep(t, dt)
            event, stop, early, last = r3.doStep(t, dt)
            assert not (event or stop or early) and last == pytest.approx(t + dt, abs=1e-12)
        assert saturated > 500  # the descent saturated the thruster (measured 5690 steps)
        assert abs(y_g - plant.getReal([pv["y"]])[0]) < 0.05  # in the 2 % band (measured 2.0 cm)


def test_a_model_description_with_fmi3_structure(regulator3_fmu):
    """Units declared for every Float64, the structure by value reference: what an FMI
    3.0 tool reads."""
    root = ET.fromstring(zipfile.ZipFile(regulator3_fmu).read("modelDescription.xml"))
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    floats = root.find("ModelVariables").findall("Float64")
    assert floats and all(f.get("unit") in units for f in floats)
    vrs = {v.get("valueReference"): v.get("name") for v in root.find("ModelVariables")}
    outs = [vrs[o.get("valueReference")] for o in root.find("ModelStructure").findall("Output")]
    assert outs == ["u", "u_hat", "e", "e_i", "chi_i", "u_hold", "saturated"]
    assert root.get("instantiationToken") == zipfile.ZipFile(regulator3_fmu).read(
        "resources/guid.txt").decode().strip()
    # pythonfmu3's C++ sources would tell a host the FMU can be built from them.
    assert not [n for n in zipfile.ZipFile(regulator3_fmu).namelist()
                if n.startswith(("sources/", "binaries/x86_64-windows"))]


# -- hosts: C, another machine's Python, two builds, load-free-reload ---------------------

#: The ramp the hosts run: y_g = -10 m, y = -10 m + 1 mm k, 1 ms steps.
STEPS = 300


def _ramp_in_fmpy(fmu: Path) -> list[list[float]]:
    """(u, u_hat) of each step of the ramp, driven through fmpy in this process."""
    out = []
    with open_slave3(fmu) as (s, vr):
        for k in range(STEPS):
            s.setFloat64([vr["y_g"], vr["y"]], [-10.0, -10.0 + 1e-3 * k])
            out.append(s.getFloat64([vr["u"], vr["u_hat"]]))
            s.doStep(k * 1e-3, 1e-3)
    return out


@pytest.fixture(scope="module")
def host3(tmp_path_factory) -> Path:
    return compile_host(tmp_path_factory.mktemp("fmi3_host"), source=SOURCE3)


def _extracted(fmu: Path, where: Path) -> list[str]:
    """FOLDER ID TOKEN of ``fmu`` for the C host, extracted under ``where``."""
    md = read_model_description(str(fmu))
    return [extract(str(fmu), str(where)), md.coSimulation.modelIdentifier, md.guid]


def _host_rows(proc) -> list[list[float]]:
    """The C host's (u, u_hat) of each FMU, a row a step."""
    assert proc.returncode == 0, proc.stderr
    return [[float(x) for x in line.split(",")[2:]] for line in proc.stdout.splitlines()]


def test_a_c_host_runs_it_three_times_loading_and_unloading_it(host3, regulator3_fmu,
                                                              tmp_path):
    """No Python in the host: the shim starts the build's interpreter, and it keeps
    running through three rounds of load, instantiate, free and unload (pythonfmu3's
    binary alone would finalize it on unload); every round gives fmpy's numbers."""
    md = read_model_description(str(regulator3_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    assert (vr["y_g"], vr["y"], vr["u"], vr["u_hat"]) == (14, 15, 16, 17)  # the host's
    proc = subprocess.run([*environment(), str(host3), "3", str(STEPS),
                           *_extracted(regulator3_fmu, tmp_path / "a")],
                          capture_output=True, text=True, timeout=hang_guard(15))
    rows = _host_rows(proc)
    want = _ramp_in_fmpy(regulator3_fmu)
    assert len(rows) == 3 * STEPS
    for run in range(3):
        assert rows[run * STEPS:(run + 1) * STEPS] == want, run
    assert want[0] == [0.0, 0.0] and want[-1][0] == -1.0 > want[-1][1]  # to saturation


def test_a_c_host_without_the_build_python_runs_it_on_debians(host3, regulator3_fmu,
                                                              tmp_path):
    """The build's interpreter and venv hidden (another machine): the shim finds
    Debian's libpython3.11 by its soname, and the numbers are fmpy's."""
    proc = subprocess.run(elsewhere([*environment(), str(host3), "1", str(STEPS),
                                     *_extracted(regulator3_fmu, tmp_path / "a")]),
                          capture_output=True, text=True, timeout=hang_guard(15))
    assert _host_rows(proc) == _ramp_in_fmpy(regulator3_fmu)


_DEBIAN = """
import json, sys
sys.path.insert(0, sys.argv[2])
from fmpy_driver import open_slave3
out = []
with open_slave3(sys.argv[1]) as (s, vr):
    for k in range(int(sys.argv[3])):
        s.setFloat64([vr["y_g"], vr["y"]], [-10.0, -10.0 + 1e-3 * k])
        out.append(s.getFloat64([vr["u"], vr["u_hat"]]))
        s.doStep(k * 1e-3, 1e-3)
print(json.dumps({"sys": [sys.version, sys.base_prefix], "out": out}))
"""


def test_fmpy_in_debians_python3_runs_it(debian_fmpy, regulator3_fmu):
    """fmpy on Debian's python3 3.11.2, the build's Python hidden: fmpy's numbers."""
    cmd = elsewhere([*environment(PYTHONPATH=str(debian_fmpy)), DEBIAN_PYTHON, "-c", _DEBIAN,
                     str(regulator3_fmu), str(Path(__file__).parent), str(STEPS)],
                    hide=BUILD_PYTHON)
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=hang_guard(15))
    assert proc.returncode == 0, proc.stderr
    there = json.loads(proc.stdout)
    assert there["sys"][0].startswith("3.11.") and there["sys"][1] == "/usr"
    assert there["out"] == _ramp_in_fmpy(regulator3_fmu)


def test_two_builds_in_one_process_each_run_their_own_code(host3, regulator3_fmu, other_fmus,
                                                           tmp_path):
    """Regulator3.fmu and a build of it from another tree (k = 20 1/m): in one fmpy
    process and in one C process, each gives what it gives alone."""
    other = other_fmus / "Regulator3.fmu"
    alone = _ramp_in_fmpy(regulator3_fmu), _ramp_in_fmpy(other)
    assert alone[0][0][1] == pytest.approx(24.8 / 20.0 * alone[1][0][1])  # u_hat = k e
    together: tuple[list, list] = ([], [])
    with open_slave3(regulator3_fmu, "a") as (a, vr), open_slave3(other, "b") as (b, _):
        for k in range(STEPS):
            for slave, out in zip((a, b), together, strict=True):
                slave.setFloat64([vr["y_g"], vr["y"]], [-10.0, -10.0 + 1e-3 * k])
                out.append(slave.getFloat64([vr["u"], vr["u_hat"]]))
                slave.doStep(k * 1e-3, 1e-3)
    assert together == alone
    proc = subprocess.run([*environment(), str(host3), "1", str(STEPS),
                           *_extracted(regulator3_fmu, tmp_path / "a"),
                           *_extracted(other, tmp_path / "b")],
                          capture_output=True, text=True, timeout=hang_guard(15))
    rows = _host_rows(proc)
    assert [r[:2] for r in rows] == alone[0] and [r[2:] for r in rows] == alone[1]


# -- errors: a status and a message, never a crash or fmi3OK -----------------------------

def _instance(fmu: Path, where: Path, messages: list) -> FMU3Slave:
    """An instantiated FMU3Slave of ``fmu`` (extracted under ``where``) that logs
    ``(status, message)`` into ``messages``."""
    md = read_model_description(str(fmu))
    slave = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(fmu), str(where)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="r3")
    slave.instantiate(logMessage=lambda env, status, category, message: messages.append(
        (status, message.decode())))
    return slave


def _fails(call, messages: list, *words: str) -> str:
    """``call`` raises fmpy's error for a status of fmi3Error (3) and the FMU said why, in
    one message holding ``words``; that message."""
    del messages[:]
    with pytest.raises(FMICallException, match=r"failed with status 3 \(error\)"):
        call()
    said = [m for status, m in messages if status == 3]
    assert len(said) == 1 and all(w in said[0] for w in words), messages
    return said[0]


def test_a_bad_parameter_is_an_error_naming_it(regulator3_fmu, tmp_path):
    messages: list = []
    slave = _instance(regulator3_fmu, tmp_path / "x", messages)
    try:
        vr = {v.name: v.valueReference
              for v in read_model_description(str(regulator3_fmu)).modelVariables}
        slave.enterInitializationMode()
        slave.setFloat64([vr["k"]], [-1.0])
        _fails(slave.exitInitializationMode, messages, "k = -1.0", "valid is (0, inf)")
        _fails(lambda: slave.doStep(0.0, 1e-3), messages, "fmi3DoStep refused",
               "in initialization mode")
    finally:
        slave.freeInstance()


def test_misuse_is_an_error_and_the_instance_goes_on(regulator3_fmu, tmp_path):
    """Calls out of order, a step that is not a whole number of periods, a step that
    does not start where the last ended, value references it does not have, functions
    it does not offer: each fmi3Error with a message; then it steps as if none had come."""
    messages: list = []
    slave = _instance(regulator3_fmu, tmp_path / "x", messages)
    vr = {v.name: v.valueReference
          for v in read_model_description(str(regulator3_fmu)).modelVariables}
    try:
        _fails(lambda: slave.doStep(0.0, 1e-3), messages, "fmi3DoStep refused", "instantiated")
        _fails(slave.exitInitializationMode, messages, "fmi3ExitInitializationMode refused")
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        _fails(slave.exitInitializationMode, messages, "in step mode")
        _fails(lambda: slave.doStep(0.0, 1.5e-3), messages, "not a whole multiple of T_delta")
        _fails(lambda: slave.doStep(0.5, 1e-3), messages, "not where the last step ended")
        _fails(lambda: slave.getFloat64([999]), messages, "[999]", "not Float64 variables")
        _fails(lambda: slave.getBoolean([vr["u"]]), messages, "not Boolean variables")
        _fails(lambda: slave.setFloat64([vr["u"]], [0.5]), messages, "not a settable")
        _fails(lambda: slave.setFloat64([vr["k"]], [30.0]), messages, "k is fixed")
        _fails(lambda: slave.getString([vr["u"]]), messages, "not String variables")
        _fails(lambda: slave.getInt64([vr["u"]]), messages, "not Int64 variables")
        _fails(lambda: slave.getFloat32([vr["u"]]), messages, "fmi3GetFloat32 is not supported")
        _fails(slave.enterEventMode, messages, "fmi3EnterEventMode is not supported")
        _fails(lambda: slave.setFloat64([vr["y"]], [float("nan")]), messages,
               "non-finite input")
        slave.setFloat64([vr["y_g"], vr["y"]], [-10.0, -10.1])
        slave.doStep(0.0, 1e-3)
        assert slave.getFloat64([vr["u"]])[0] == 1.0  # k e = 2.48 > u_max: saturated
        slave.terminate()
        _fails(lambda: slave.setFloat64([vr["y"]], [0.0]), messages, "terminated")
        slave.reset()  # back to a fresh instance: its initial outputs, its clock from 0
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        assert slave.getFloat64([vr["u"], vr["e_i"]]) == [0.0, 0.0]
        slave.doStep(0.0, 1e-3)
    finally:
        slave.freeInstance()


def test_only_co_simulation_without_event_mode_is_offered(regulator3_fmu, tmp_path):
    md = read_model_description(str(regulator3_fmu))
    folder = extract(str(regulator3_fmu), str(tmp_path / "x"))
    messages: list = []
    log = lambda env, status, category, message: messages.append(message.decode())  # noqa: E731
    model = FMU3Model(guid=md.guid, unzipDirectory=folder,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="me")
    with pytest.raises(Exception, match="Failed to instantiate"):
        model.instantiate(logMessage=log)
    slave = FMU3Slave(guid=md.guid, unzipDirectory=folder,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="ev")
    with pytest.raises(Exception, match="Failed to instantiate"):
        slave.instantiate(eventModeUsed=True, logMessage=log)
    wrong = FMU3Slave(guid="{not-this-one}", unzipDirectory=folder,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="tok")
    with pytest.raises(Exception, match="Failed to instantiate"):
        wrong.instantiate(logMessage=log)
    assert any("co-simulation only" in m for m in messages), messages
    assert any("eventModeUsed must be false" in m for m in messages), messages
    assert any("{not-this-one} is not this FMU's" in m for m in messages), messages


# -- FMU states ---------------------------------------------------------------------------

def _run(slave, vr, first: int, last: int) -> list[list[float]]:
    out = []
    for k in range(first, last):
        slave.setFloat64([vr["y_g"], vr["y"]], [-10.0, -10.0 + 1e-4 * k])
        out.append(slave.getFloat64([vr["u"], vr["u_hat"], vr["e_i"], vr["chi_i"]]))
        slave.doStep(k * 1e-3, 1e-3)
    return out


def test_a_state_restored_or_serialized_continues_bit_identically(regulator3_fmu):
    """A state taken at step 100 of a ramp, set back, and serialized into a fresh
    instance: steps 100-400 again, bit for bit, and the shim's clock with them."""
    with open_slave3(regulator3_fmu, "a") as (a, vr):
        _run(a, vr, 0, 100)
        state = a.getFMUState()
        first = _run(a, vr, 100, 400)
        a.setFMUState(state)
        assert _run(a, vr, 100, 400) == first
        data = a.serializeFMUState(state)
        a.freeFMUState(state)
    with open_slave3(regulator3_fmu, "b") as (b, vr):
        b.setFMUState(b.deserializeFMUState(data))
        assert _run(b, vr, 100, 400) == first
    assert first[0][2] != 0.0  # the integrators had moved: the state carried them


def test_a_crafted_state_is_refused_and_the_instance_goes_on(regulator3_fmu, other_fmus,
                                                             tmp_path):
    """Bytes that are not a state of this FMU: another format, a damaged header, a
    document that is not the slave's, a state of another build: each fmi3Error with a
    message, nothing read; the instance then steps on."""
    with open_slave3(other_fmus / "Regulator3.fmu", "other") as (o, vr):
        _run(o, vr, 0, 10)
        foreign = o.serializeFMUState(o.getFMUState())
    messages: list = []
    slave = _instance(regulator3_fmu, tmp_path / "x", messages)
    try:
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        vr = {v.name: v.valueReference
              for v in read_model_description(str(regulator3_fmu)).modelVariables}
        _run(slave, vr, 0, 10)
        good = bytearray(slave.serializeFMUState(slave.getFMUState()))
        header = 8 + 64 + 8 + 4 + 4
        damaged = bytearray(good)
        damaged[8 + 64 + 8:header] = (7).to_bytes(4, "little") * 2
        body = bytearray(good[:header]) + b'{"format": 1, "slave": "Regulator3", "state": []}'
        pickled = bytearray(good[:header]) + b"\x80\x04\x95"
        cases = [(b"not a state at all, no", "not a state this FMU serialized"),
                 (bytes(damaged), "header is damaged"),
                 (bytes(body), "fmi3DeserializeFMUState refused"),
                 (bytes(pickled), "fmi3DeserializeFMUState refused"),
                 (foreign, "instantiation token")]
        for data, words in cases:
            _fails(lambda data=data: slave.deserializeFMUState(data), messages, words)
        assert len(_run(slave, vr, 10, 20)) == 10
    finally:
        slave.freeInstance()


def test_a_pointer_that_is_not_a_state_given_out_is_refused(regulator3_fmu, tmp_path):
    """fmusim 0.0.39 passes the state itself to fmi3FreeFMUState, not its address; a
    state may be used after it was freed: fmi3Error with a message, no crash (pythonfmu3's
    binary alone segfaults on the first)."""
    import ctypes

    messages: list = []
    slave = _instance(regulator3_fmu, tmp_path / "x", messages)
    try:
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        state = slave.getFMUState()
        as_address = ctypes.cast(state, ctypes.POINTER(ctypes.c_void_p))
        _fails(lambda: slave.fmi3FreeFMUState(slave.component, as_address), messages,
               "fmi3FreeFMUState refused", "not an FMU state this instance gave out")
        slave.freeFMUState(state)
        _fails(lambda: slave.setFMUState(state), messages, "fmi3SetFMUState refused")
        again = slave.getFMUState()
        slave.doStep(0.0, 1e-3)
        slave.setFMUState(again)
        slave.freeFMUState(again)
    finally:
        slave.freeInstance()


@pytest.mark.parametrize("categories", [["logAll"], ["logStatusWarning"]])
def test_a_category_list_does_not_hide_an_error(regulator3_fmu, tmp_path, categories):
    """pythonfmu3's binary drops the messages a category list leaves out, errors too: the
    shim has it log every one, so a bad parameter is still fmi3Error with its message."""
    messages: list = []
    slave = _instance(regulator3_fmu, tmp_path / "x", messages)
    vr = {v.name: v.valueReference
          for v in read_model_description(str(regulator3_fmu)).modelVariables}
    try:
        slave.setDebugLogging(True, categories)
        slave.enterInitializationMode()
        slave.setFloat64([vr["k"]], [-1.0])
        _fails(slave.exitInitializationMode, messages, "k = -1.0 1/m is invalid")
    finally:
        slave.freeInstance()
