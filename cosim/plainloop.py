"""The closed loop over the plain models, with no FMI: the reference for the master.

It performs the same operations in the same order as the FMUs driven by
:func:`cosim.master.run_cosimulation`, so both give the same numbers (to rounding).
"""

from __future__ import annotations

import numpy as np

from cosim.master import RunConfig
from cosim.results import SIGNALS, SimulationResult
from plant.rov import RovModel, RovParameters
from regulator.law import LfmParameters, LfmRegulator

__all__ = ["run_plain"]


def run_plain(config: RunConfig) -> SimulationResult:
    """Run ``config`` on :class:`LfmRegulator` and :class:`RovModel` directly.

    ``config.regulator_parameters`` and ``config.plant_parameters`` are keyword
    arguments of :class:`LfmParameters` and :class:`RovParameters`.
    """
    config.check()
    reg = LfmRegulator(LfmParameters(**{k: float(v) for k, v in
                                        config.regulator_parameters.items()}))
    plant = RovModel(RovParameters(**{k: float(v) for k, v in config.plant_parameters.items()}))
    plant.reset(config.t0)
    n = config.steps
    data = np.empty((n + 1, len(SIGNALS)))
    task, t0, dt = config.task.function(), config.t0, config.dt
    jacobi = config.coupling == "jacobi"
    sub = round(dt / reg.params.T_delta)
    y_prev = plant.y
    if jacobi:
        reg.evaluate(task(t0), y_prev)
    for k in range(n + 1):
        t = t0 + k * dt
        y_g = task(t)
        y = plant.y
        if not jacobi:
            reg.evaluate(y_g, y)
        u = reg.u
        plant.set_input(u)
        data[k] = (t, y_g, y, plant.v, u, reg.u_hat, reg.e_i, reg.chi_i, reg.saturated,
                   plant.F_p, plant.F_c)
        if jacobi:
            reg.evaluate(y_g, y)
        if k == n:
            break
        plant.advance(t, dt)
        for _ in range(sub):
            reg.advance()
            reg.evaluate(y_g, y)
    return SimulationResult(data=data, n=n + 1, metadata={"coupling": config.coupling,
                                                          "status": "completed"})
