"""What the model descriptions say about the FMUs' structure (output dependencies,
default experiment, version), checked against the declarations and against the FMUs
themselves: every input of a running instance perturbed, every output read back."""

from __future__ import annotations

import importlib
import math
import shutil
import tomllib
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy_driver import open_slave

from cosim.config import RunConfig
from cosim.fmi.build import DEFAULT_EXPERIMENT, FMU_NAMES, SOURCES
from paramspec import specs

FMUS = list(FMU_NAMES)
ROOT = Path(__file__).resolve().parent.parent

#: An unsaturated operating point for each FMU's inputs (SI units), reached after a few
#: steps: near a 10 m task (the LFM law saturates 0.04 m off it), or a middling thrust.
OPERATING_POINT = {
    "Regulator": {"y_g": -10.0, "y": -9.99},
    "PidRegulator": {"y_g": -10.0, "y": -9.99},
    # Near saturation (u_hat about -0.95): the towed tether's pull changes with depth
    # almost as the reference model's 1/T_r^2 does, so moving y alone would not reach it.
    "InverseDynamics": {"y_g": -10.0, "y": -9.9, "v": 0.05, "y_g_dot": 0.0, "y_g_ddot": -1.15},
    "RovPlant": {"u": 0.3},
    "Task": {},
}
#: Declared dependent, yet unchanged by these probes, and why.
CONDITIONAL = {
    # Only exit prediction (off by default) re-initialises the integrators from the inputs,
    # at the sample a saturated transient leaves saturation.
    ("Regulator", "e_i"), ("Regulator", "chi_i"),
}


def _slave_spec(name: str):
    return importlib.import_module(SOURCES[name].module).SLAVE


@pytest.mark.parametrize("name", FMUS)
def test_the_model_description_states_the_declared_structure(fmu_dir, name):
    spec = _slave_spec(name)
    md = read_model_description(str(fmu_dir / f"{name}.fmu"))
    got = {u.variable.name: (tuple(d.name for d in u.dependencies), u.dependenciesKind)
           for u in md.outputs}
    assert got == {s.name: (spec.dependencies(s.name), ["dependent"] * len(spec.dependencies(s.name)))
                   for s in spec.signals if s.causality == "output"}
    with open(ROOT / "pyproject.toml", "rb") as fh:
        assert md.version == tomllib.load(fh)["project"]["version"]
    de = md.defaultExperiment
    step = (specs(spec.parameters)["T_delta"][1]
            if spec.parameters is not None and "T_delta" in specs(spec.parameters) else 0.001)
    assert (float(de.startTime), float(de.stopTime), float(de.stepSize)) == (0.0, 100.0, step)
    if "T_delta" in (md.description or ""):
        assert "whole multiple of the parameter T_delta" in md.description


@pytest.mark.parametrize("name", FMUS)
def test_the_initial_unknowns_state_their_dependencies(fmu_dir, name):
    """Each output's dependencies during initialization: the inputs it depends on when
    stepping (its feedthrough) and every parameter; never every input, which the
    attribute's absence meant (OMSimulator saw an algebraic loop through the plant's y)."""
    spec = _slave_spec(name)
    md = read_model_description(str(fmu_dir / f"{name}.fmu"))
    params = {v.name for v in md.modelVariables if v.causality == "parameter"}
    got = {u.variable.name: {d.name for d in u.dependencies} for u in md.initialUnknowns}
    outputs = [s.name for s in spec.signals if s.causality == "output"]
    assert got == {o: set(spec.dependencies(o)) | params for o in outputs}
    if name == "RovPlant":
        assert "u" not in got["y"] and "u" in got["F_p"]


@pytest.mark.parametrize("name", FMUS)
def test_an_input_set_during_initialization_moves_only_its_dependents(fmu_dir, name):
    """The dependencies above, observed: each input set before fmi2ExitInitializationMode
    to its operating value and to a value away from it; the outputs that differ after
    initialization are among those declared to depend on it."""
    spec = _slave_spec(name)
    path = fmu_dir / f"{name}.fmu"
    md = read_model_description(str(path))
    for inp, value in OPERATING_POINT[name].items():
        seen = []
        for v in (value, value + (0.5 if inp == "u" else 5.0)):
            with open_slave(path, parameters={inp: v}) as (slave, _vr):
                seen.append(_outputs(slave, md))
        moved = {o for o in seen[0] if seen[0][o] != seen[1][o]}
        declared = {o for o in seen[0] if inp in spec.dependencies(o)}
        assert moved <= declared, f"{name}: {inp} at initialization moved {moved - declared}"


def test_the_default_experiment_is_the_masters_default_run():
    cfg = RunConfig()
    assert DEFAULT_EXPERIMENT == {"startTime": cfg.t0, "stopTime": cfg.t0 + cfg.duration,
                                  "stepSize": cfg.dt}


def _outputs(slave, md) -> dict[str, float | bool]:
    out = {}
    for v in md.modelVariables:
        if v.causality == "output":
            get = slave.getBoolean if v.type == "Boolean" else slave.getReal
            out[v.name] = get([v.valueReference])[0]
    return out


@pytest.mark.parametrize("name", FMUS)
def test_outputs_change_with_exactly_the_inputs_they_are_declared_to_depend_on(fmu_dir, name):
    """Each input moved a little (1e-3) and a lot (+-5, enough to saturate a regulator and
    flip its flag), then set back: the outputs that change are those declared dependent
    on it, and setting it back restores them (they are recomputed on set)."""
    spec = _slave_spec(name)
    path = fmu_dir / f"{name}.fmu"
    md = read_model_description(str(path))
    point = OPERATING_POINT[name]
    seen: dict[str, set[str]] = {s.name: set() for s in spec.signals if s.causality == "output"}
    with open_slave(path) as (slave, vr):
        if point:
            slave.setReal([vr[k] for k in point], list(point.values()))
        for k in range(10):
            slave.doStep(currentCommunicationPoint=k * 0.001, communicationStepSize=0.001)
        before = _outputs(slave, md)
        for inp, value in point.items():
            for delta in (1e-3, 5.0, -5.0) if inp != "u" else (1e-3, 0.5, -0.5):
                slave.setReal([vr[inp]], [value + delta])
                moved = _outputs(slave, md)
                seen_now = {o for o in moved if moved[o] != before[o]}
                for o in seen_now:
                    seen[o].add(inp)
                slave.setReal([vr[inp]], [value])
                assert _outputs(slave, md) == before, (inp, delta)
    for out, inputs in seen.items():
        declared = set(spec.dependencies(out))
        assert inputs <= declared, f"{name}.{out} changes with {inputs - declared}, undeclared"
        if (name, out) not in CONDITIONAL:
            assert inputs == declared, f"{name}.{out} declared on {declared}, moved by {inputs}"


@pytest.mark.parametrize("case", ["no memory callbacks", "model exchange", "wrong GUID"])
def test_an_instantiation_the_fmu_cannot_serve_is_null_with_a_message(regulator_fmu, case):
    """canNotUseMemoryManagementFunctions is false (pythonfmu's binary allocates its
    instance through the host's allocateMemory), there is no ModelExchange element, and
    the GUID names one build: asked for another, fmi2Instantiate returns NULL and says
    why (it returned NULL silently, or served model exchange as if it were
    co-simulation, or any GUID)."""
    from ctypes import byref

    from fmpy import extract
    from fmpy.fmi2 import (
        FMU2Slave,
        defaultCallbacks,
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
        fmi2CoSimulation,
        fmi2False,
        fmi2ModelExchange,
    )

    md = read_model_description(str(regulator_fmu))
    assert md.coSimulation.canNotUseMemoryManagementFunctions is False
    assert md.modelExchange is None
    folder = extract(str(regulator_fmu))
    messages = []

    @fmi2CallbackLoggerTYPE
    def logger(env, name, status, category, message):
        messages.append((name, status, category, message))

    no_memory = case == "no memory callbacks"
    callbacks = fmi2CallbackFunctions(
        logger=logger,
        allocateMemory=(fmi2CallbackAllocateMemoryTYPE() if no_memory
                        else defaultCallbacks.allocateMemory),
        freeMemory=fmi2CallbackFreeMemoryTYPE() if no_memory else defaultCallbacks.freeMemory,
        stepFinished=defaultCallbacks.stepFinished, componentEnvironment=None)
    guid = "{00000000-0000-0000-0000-000000000000}" if case == "wrong GUID" else md.guid
    expected = {
        "no memory callbacks": "fmi2Instantiate: this FMU needs the host's allocateMemory and "
                               "freeMemory (canNotUseMemoryManagementFunctions is false)",
        "model exchange": "fmi2Instantiate: this FMU supports co-simulation only "
                          "(fmi2CoSimulation), not model exchange",
        "wrong GUID": f"fmi2Instantiate: GUID {guid} is not this FMU's, {md.guid}",
    }[case].encode()
    try:
        slave = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName="probe")
        component = slave.fmi2Instantiate(
            b"probe", fmi2ModelExchange if case == "model exchange" else fmi2CoSimulation,
            guid.encode(),
            Path(folder, "resources").as_uri().encode(), byref(callbacks), fmi2False, fmi2False)
        assert not component
        assert messages == [(b"probe", 3, b"logStatusError", expected)]
        slave.freeLibrary()
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _inputs(name: str, k: int) -> dict[str, float]:
    """A deterministic input at step k around the operating point (SI units)."""
    wobble = math.sin(k / 40.0)
    return {n: v + (0.02 if n != "u" else 0.2) * wobble
            for n, v in OPERATING_POINT[name].items()}


def _drive(slave, md, vr, name: str, k0: int, k1: int) -> list[tuple]:
    """Steps k0..k1-1 of 1 ms with the inputs above; every output after each step."""
    trace = []
    for k in range(k0, k1):
        inputs = _inputs(name, k)
        if inputs:
            slave.setReal([vr[n] for n in inputs], list(inputs.values()))
        slave.doStep(currentCommunicationPoint=k * 0.001, communicationStepSize=0.001)
        trace.append(tuple(_outputs(slave, md).values()))
    return trace


@pytest.mark.parametrize("name", FMUS)
def test_a_restored_fmu_state_continues_bit_identically(fmu_dir, name):
    """Run 0.3 s, get the state, run to 0.6 s, set the state, run to 0.6 s again: the same
    trace to the bit; the state serialized, then deserialized and set in a fresh instance,
    continues the same way. pythonfmu's binary answered fmi2OK and restored nothing."""
    path = fmu_dir / f"{name}.fmu"
    md = read_model_description(str(path))
    assert md.coSimulation.canGetAndSetFMUstate is True
    assert md.coSimulation.canSerializeFMUstate is True
    k0 = 24_500 if name == "Task" else 0  # the window holds the task's switch at 25 s
    with open_slave(path) as (slave, vr):
        _drive(slave, md, vr, name, 0, k0 + 300)
        state = slave.getFMUstate()
        first = _drive(slave, md, vr, name, k0 + 300, k0 + 600)
        slave.setFMUstate(state)
        again = _drive(slave, md, vr, name, k0 + 300, k0 + 600)
        slave.setFMUstate(state)  # a state can be set again
        assert _drive(slave, md, vr, name, k0 + 300, k0 + 310) == first[:10]
        blob = slave.serializeFMUstate(state)
        slave.freeFMUstate(state)
    assert again == first
    assert len(set(first)) > 1  # the outputs do move over the interval
    with open_slave(path, name="fresh") as (fresh, vr):
        restored = fresh.deSerializeFMUstate(blob)
        fresh.setFMUstate(restored)
        assert _drive(fresh, md, vr, name, k0 + 300, k0 + 600) == first
        fresh.freeFMUstate(restored)


def test_a_restored_state_carries_the_damped_tethers_lagged_speed(fmu_dir):
    """RovPlant with tether_model = 2 has a third state, the lagged speed its speed terms
    act on: restored from a state taken mid-motion, the trace continues to the bit."""
    path = fmu_dir / "RovPlant.fmu"
    md = read_model_description(str(path))
    with open_slave(path, parameters={"tether_model": 2}) as (slave, vr):
        _drive(slave, md, vr, "RovPlant", 0, 300)
        state = slave.getFMUstate()
        first = _drive(slave, md, vr, "RovPlant", 300, 600)
        slave.setFMUstate(state)
        assert _drive(slave, md, vr, "RovPlant", 300, 600) == first
        slave.freeFMUstate(state)
    assert len(set(first)) > 1


def test_a_state_restores_the_clock_and_foreign_bytes_are_refused(regulator_fmu):
    """The shim keeps its own record of where the next step starts in the state: after
    a restore, the step from the state's time is the one accepted."""
    messages: list = []
    with open_slave(regulator_fmu, messages=messages) as (slave, _):
        slave.doStep(0.0, 0.001)
        state = slave.getFMUstate()
        slave.doStep(0.001, 0.001)
        slave.setFMUstate(state)
        with pytest.raises(FMICallException, match="status 3"):
            slave.doStep(0.002, 0.001)
        slave.doStep(0.001, 0.001)
        del messages[:]
        with pytest.raises(FMICallException, match="status 3"):
            slave.deSerializeFMUstate(b"not a state of this FMU, long enough")
        assert messages[-1][3] == ("fmi2DeSerializeFMUstate refused: 36 bytes that are not a "
                                   "state this FMU serialized (a state starts with 88 bytes "
                                   "of header, \"rovfmus3\" first)")
        slave.freeFMUstate(state)
