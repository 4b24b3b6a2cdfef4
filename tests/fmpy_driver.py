"""Minimal fmpy ``FMU2Slave`` and ``FMU3Slave`` drivers for tests: the way a user's script
would drive an FMU."""

from __future__ import annotations

import shutil
import zipfile
from contextlib import contextmanager
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi3 import FMU3Slave


@contextmanager
def open_slave(path, name="instance", parameters=None, start=0.0, messages=None,
               logging_on=False):
    """Yield ``(slave, vr)``: an initialized FMU2Slave and a name -> value reference map.

    With a list ``messages``, the FMU's log goes there as ``(instance name, status,
    category, message)`` tuples of str and int instead of fmpy's printing; ``logging_on`` is
    fmi2Instantiate's loggingOn."""
    md = read_model_description(str(path))
    folder = extract(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    kind = {v.name: v.type for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    callbacks = None
    if messages is not None:
        @fmi2CallbackLoggerTYPE
        def logger(env, instance, status, category, message):
            messages.append((instance.decode(), status, category.decode(), message.decode()))

        callbacks = fmi2CallbackFunctions(
            logger=logger, allocateMemory=defaultCallbacks.allocateMemory,
            freeMemory=defaultCallbacks.freeMemory, stepFinished=defaultCallbacks.stepFinished,
            componentEnvironment=None)
    try:
        slave.instantiate(callbacks=callbacks, loggingOn=logging_on)
        slave.setupExperiment(startTime=start)
        slave.enterInitializationMode()
        for key, value in (parameters or {}).items():
            if kind[key] == "Integer":
                slave.setInteger([vr[key]], [int(value)])
            elif kind[key] == "Boolean":
                slave.setBoolean([vr[key]], [bool(value)])
            else:
                slave.setReal([vr[key]], [float(value)])
        slave.exitInitializationMode()
        yield slave, vr
        slave.terminate()
    finally:
        slave.freeInstance()
        shutil.rmtree(folder, ignore_errors=True)


@contextmanager
def open_slave3(path, name="instance", parameters=None, start=0.0, messages=None,
                logging_on=False):
    """:func:`open_slave` for an FMI 3.0 FMU: ``(slave, vr)``, an initialized FMU3Slave;
    ``messages`` gets ``(status, category, message)`` tuples."""
    md = read_model_description(str(path))
    folder = extract(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    kind = {v.name: v.type for v in md.modelVariables}
    slave = FMU3Slave(guid=md.guid, unzipDirectory=folder,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    log = None
    if messages is not None:
        def log(env, status, category, message):
            messages.append((status, category.decode(), message.decode()))
    try:
        slave.instantiate(loggingOn=logging_on, logMessage=log)
        slave.enterInitializationMode(startTime=start)
        for key, value in (parameters or {}).items():
            if kind[key] == "Int32":
                slave.setInt32([vr[key]], [int(value)])
            elif kind[key] == "Boolean":
                slave.setBoolean([vr[key]], [bool(value)])
            else:
                slave.setFloat64([vr[key]], [float(value)])
        slave.exitInitializationMode()
        yield slave, vr
        slave.terminate()
    finally:
        slave.freeInstance()
        shutil.rmtree(folder, ignore_errors=True)


def fmu_variant(src: Path, dest: Path, drop=(), add=None) -> Path:
    """A copy of the FMU ``src`` without the members ``drop`` and with ``add`` (name -> bytes)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            if not any(info.filename.startswith(d) for d in drop):
                zout.writestr(info, zin.read(info))
        for name, data in (add or {}).items():
            zout.writestr(name, data)
    return dest
