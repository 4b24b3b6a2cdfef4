"""A minimal fmpy ``FMU2Slave`` driver for tests: the way a user's script would drive an FMU."""

from __future__ import annotations

import shutil
from contextlib import contextmanager

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


@contextmanager
def open_slave(path, name="instance", parameters=None, start=0.0):
    """Yield ``(slave, vr)``: an initialized FMU2Slave and a name -> value reference map."""
    md = read_model_description(str(path))
    folder = extract(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    try:
        slave.instantiate()
        slave.setupExperiment(startTime=start)
        slave.enterInitializationMode()
        for key, value in (parameters or {}).items():
            slave.setReal([vr[key]], [float(value)])
        slave.exitInitializationMode()
        yield slave, vr
        slave.terminate()
    finally:
        slave.freeInstance()
        shutil.rmtree(folder, ignore_errors=True)
