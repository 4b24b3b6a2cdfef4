"""A serialized FMU state is data: crafted, damaged or foreign bytes are refused with
fmi2Error and a message, run no code, and leave the instance usable (paramspec/fmu_state.py,
the shim's header in cosim/fmi/shim/fmu_shim.c)."""

from __future__ import annotations

import json
import pickle
import struct

import pytest
from fmpy.fmi1 import FMICallException
from fmpy_driver import open_slave

HEADER = 88  # magic (8), GUID (64), next time (8), two flags (4 + 4)


class _Exploit:
    """A pickle that runs a command when it is loaded."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        import os

        return (os.system, (f"touch {self.marker}",))


def _good_state(path, steps: int = 50):
    with open_slave(path) as (slave, _):
        for k in range(steps):
            slave.doStep(k * 0.001, 0.001)
        state = slave.getFMUstate()
        blob = bytes(slave.serializeFMUstate(state))
        slave.freeFMUstate(state)
    return blob


def _refused(path, blob: bytes) -> str:
    """The message of deserializing ``blob`` into a fresh instance; the instance then still
    steps and takes a good state."""
    messages: list = []
    with open_slave(path, messages=messages) as (slave, _):
        with pytest.raises(FMICallException, match="status 3"):
            slave.deSerializeFMUstate(blob)
        reason = messages[-1][3]
        slave.doStep(0.0, 0.001)  # usable: no fatal state
        good = slave.deSerializeFMUstate(_good_state(path, 5))
        slave.setFMUstate(good)
        slave.freeFMUstate(good)
        slave.doStep(0.005, 0.001)
    return reason


def test_a_pickled_payload_runs_nothing(regulator_fmu, tmp_path):
    """The format before was a magic and a pickle: such a state, and the new header with a
    pickle inside, are refused, and the command in the pickle never runs."""
    marker = tmp_path / "pwned"
    payload = pickle.dumps({"x": _Exploit(marker)})
    good = _good_state(regulator_fmu)
    old = b"rovshim1" + struct.pack("<dii", 0.0, 0, 0) + payload
    new = good[:HEADER] + payload
    assert "not a state this FMU serialized" in _refused(regulator_fmu, old)
    assert "not this format's document" in _refused(regulator_fmu, new)
    assert not marker.exists()


@pytest.mark.parametrize("damage,needle", [
    (lambda b: b[:40], "not a state this FMU serialized"),
    (lambda b: b[:-10], "not this format's document"),
    (lambda b: b[:HEADER] + bytes(range(256)) * 4, "not this format's document"),
    (lambda b: b[:HEADER] + b"[]", "its top level"),
    (lambda b: b[:HEADER] + b"null", "its top level"),
    (lambda b: b[:HEADER], "the state is empty"),
])
def test_damaged_bytes_are_refused_with_a_message(regulator_fmu, damage, needle):
    assert needle in _refused(regulator_fmu, damage(_good_state(regulator_fmu)))


def _body(blob: bytes) -> dict:
    return json.loads(blob[HEADER:])


def _with_body(blob: bytes, body: dict) -> bytes:
    return blob[:HEADER] + json.dumps(body).encode()


def test_a_state_of_another_fmu_is_refused(regulator_fmu, fmu_dir):
    """PidRegulator's or RovPlant's state given to Regulator: another GUID; with the GUID
    forged to Regulator's, another slave's document."""
    pid = _good_state(fmu_dir / "PidRegulator.fmu")
    plant = _good_state(fmu_dir / "RovPlant.fmu")
    for foreign in (pid, plant):
        assert "a state of another FMU (GUID" in _refused(regulator_fmu, foreign)
    forged = _good_state(regulator_fmu)[:HEADER] + pid[HEADER:]
    assert "the state is a 'PidRegulator' slave's, not a 'Regulator''s" in _refused(
        regulator_fmu, forged)


@pytest.mark.parametrize("edit,needle", [
    (lambda s: s["state"].__setitem__("k", "24.8"), "k is a str, not a float"),
    (lambda s: s["state"]["_law"]["attrs"].__setitem__("_ring", [0.0] * 3),
     "_law._ring has 3 items, not 500"),
    (lambda s: s["state"]["_law"].__setitem__("$object", "RovModel"),
     "names a class 'RovModel' that an FMU state may not hold"),
    (lambda s: s["state"]["_law"]["params"]["fields"].__setitem__("k", -1.0),
     "parameter k = -1.0 1/m is invalid"),
    (lambda s: s["state"].pop("y"), "missing ['y']"),
    (lambda s: s["state"].__setitem__("os", {"$data": "system", "fields": {}}),
     "names a class 'system'"),
    (lambda s: s.__setitem__("format", 0), "the state's format 0 is not 1"),
])
def test_a_tampered_document_is_refused_naming_what(regulator_fmu, edit, needle):
    """The document is checked against what a fresh instance holds: types, lengths, the
    classes allowed, the parameters' ranges (rebuilt by their own constructors)."""
    with open_slave(regulator_fmu, parameters={"exit_prediction": True}) as (slave, _):
        for k in range(20):
            slave.doStep(k * 0.001, 0.001)
        state = slave.getFMUstate()
        blob = bytes(slave.serializeFMUstate(state))
        slave.freeFMUstate(state)
    body = _body(blob)
    edit(body)
    assert needle in _refused(regulator_fmu, _with_body(blob, body))


def test_the_dynamic_tether_refuses_to_give_a_state(plant_fmu):
    """MoorDyn's line cannot be saved: fmi2GetFMUstate is fmi2Error with the reason, the
    model description says so, and the instance goes on."""
    from fmpy import read_model_description

    md = read_model_description(str(plant_fmu))
    doc = next(v for v in md.modelVariables if v.name == "tether_model").description
    assert "fmi2GetFMUstate is not supported with 1" in doc
    messages: list = []
    with open_slave(plant_fmu, parameters={"tether_model": 1}, messages=messages) as (slave, _):
        with pytest.raises(FMICallException, match="fmi2GetFMUstate failed with status 3"):
            slave.getFMUstate()
        assert "the dynamic tether's MoorDyn line cannot be saved" in messages[-1][3]
        slave.doStep(0.0, 0.001)


@pytest.mark.parametrize("name", ["Regulator", "RovPlant"])
def test_a_pointer_that_is_not_a_state_given_out_is_refused(fmu_dir, name):
    """What fmusim 0.0.39 does (the state itself passed to fmi2FreeFMUstate, not its
    address), a state used after it was freed, a state of another instance: each
    fmi2Error with a message, nothing dereferenced as a state (pythonfmu's binary alone
    segfaults on the first); the instance then takes and frees its states as before."""
    import ctypes

    path = fmu_dir / f"{name}.fmu"
    messages: list = []
    with open_slave(path, "a", messages=messages) as (a, _), open_slave(path, "b") as (b, _):
        state = a.getFMUstate()
        as_address = ctypes.cast(state, ctypes.POINTER(ctypes.c_void_p))
        with pytest.raises(FMICallException, match="status 3"):
            a.fmi2FreeFMUstate(a.component, as_address)
        assert "fmi2FreeFMUstate refused" in messages[-1][3], messages
        with pytest.raises(FMICallException, match="status 3"):
            b.setFMUstate(state)  # another instance's
        a.setFMUstate(state)
        a.freeFMUstate(state)
        with pytest.raises(FMICallException, match="status 3"):
            a.setFMUstate(state)  # freed
        assert "is not an FMU state this instance gave out" in messages[-1][3], messages
        again = a.getFMUstate()
        a.doStep(0.0, 0.001)
        a.setFMUstate(again)
        a.freeFMUstate(again)
