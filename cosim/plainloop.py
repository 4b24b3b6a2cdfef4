"""The closed loop over the plain models, with no FMI: the reference for the master.

It performs the same operations in the same order as the FMUs driven by
:func:`cosim.master.run_cosimulation`, so both give the same numbers (to rounding).
"""

from __future__ import annotations

import numpy as np

from cosim.config import RunConfig
from cosim.noise import MeasurementNoise
from cosim.outcome import RunInfo, RunStatus
from cosim.regulators import REGULATORS, plain_parameters
from cosim.results import SIGNALS, SimulationResult
from plant.rov import RovModel, RovParameters

__all__ = ["run_plain"]


def run_plain(config: RunConfig, regulator: str = "lfm") -> SimulationResult:
    """Run ``config`` on the plain regulator named ``regulator`` and :class:`RovModel`.

    ``regulator`` is a key of :data:`cosim.regulators.REGULATORS`;
    ``config.regulator_parameters`` and ``config.plant_parameters`` are keyword
    arguments of its parameter class and of :class:`plant.rov.RovParameters`.
    """
    config.validate()
    choice = REGULATORS[regulator]
    reg = choice.law(plain_parameters(choice.params,
                                      choice.parameters | dict(config.regulator_parameters)))
    plant = RovModel(plain_parameters(RovParameters, config.plant_parameters))
    plant.reset(config.t0)
    n = config.steps
    data = np.full((n + 1, len(SIGNALS)), np.nan)
    task, rates, t0, dt = config.task.function(), config.task.derivatives(), config.t0, config.dt
    noise = MeasurementNoise(config.noise_std, config.noise_seed).sample if config.noise_std else None
    jacobi = config.coupling == "jacobi"
    sub = round(dt / reg.params.T_delta)
    wants = reg.INPUTS

    def inputs(k, t, y_g):
        y_m = plant.y + noise(k) if noise is not None else plant.y
        values = {"y_g": y_g, "y": y_m}
        if len(wants) > 2:
            values["v"] = plant.v
            values["y_g_dot"], values["y_g_ddot"] = rates(t)
        return [values[x] for x in wants]

    nan = float("nan")
    if jacobi:  # the first step's regulator output comes from the initial inputs
        held = inputs(0, t0, task(t0))
        reg.evaluate(*held)
    for k in range(n + 1):
        t = t0 + k * dt
        y_g = task(t)
        current = inputs(k, t, y_g)
        if not jacobi:
            held = current
            reg.evaluate(*held)
        u = reg.u
        plant.set_input(u)
        data[k] = (t, y_g, plant.y, plant.v, u, getattr(reg, "u_hat", nan),
                   getattr(reg, "e_i", nan), getattr(reg, "chi_i", nan), reg.saturated,
                   plant.F_p, plant.F_c, current[1])
        if jacobi:
            held = current
            reg.evaluate(*held)
        if k == n:
            break
        plant.advance(t, dt)
        for _ in range(sub):
            reg.advance()
            reg.evaluate(*held)
    info = RunInfo.of(config, status=RunStatus.COMPLETED, stop_reason="", steps=n,
                      wall_time_s=None)
    return SimulationResult(data=data, n=n + 1, info=info)
