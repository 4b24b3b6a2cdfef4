"""Fixed-step co-simulation master for a regulator FMU and a plant FMU: one run.

At communication points ``t_k = t_0 + k T_delta`` (computed, never accumulated):

* ``gauss-seidel`` (default), regulator first: the regulator gets ``y_g(t_k)`` and the
  plant's ``y(t_k)`` and gives ``u_k``; the plant then advances over ``[t_k, t_k+1]`` with
  ``u_k`` held, and so does the regulator's state. This is the discrete law as written.
* ``jacobi``: both FMUs' outputs at ``t_k`` are read first, then all inputs are set and
  both advance. The regulator's ``u_k`` was computed from ``y(t_k-1)``: one extra period of
  delay in the loop, as in parallel masters (libcosim's fixed-step algorithm).

Value references are looked up by name; the per-step loop (:mod:`cosim.master.loop`)
runs in C over the FMUs' function pointers and hands its blocks to the recorder here.
"""

from __future__ import annotations

import ctypes
import math
import time
from contextlib import ExitStack, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from fmpy.fmi2 import fmi2Warning
from fmpy.model_description import ModelDescription

import plant.signals as ps
import regulator.signals as rs
from cosim import stopping
from cosim.config import RunConfig, is_multiple
from cosim.errors import ConfigError, FmuError, InterfaceError, OverrideError
from cosim.fmi.instance import FmuInstance, InstancePool, Port, check_ports, describe
from cosim.master.loop import Stop, run_loop, wire
from cosim.metrics import MetricsAccumulator
from cosim.outcome import RunInfo, RunStatus
from cosim.progress import Progress, Tracker
from cosim.results import SIGNALS, CsvStream, SimulationResult, csv_holdings

__all__ = ["PLANT_PORTS", "REGULATOR_PORTS", "RunPlan", "check_run", "run_cosimulation"]

REGULATOR_PORTS = [
    Port.of(rs.Y_G), Port.of(rs.Y), Port.of(rs.U),
    # Inputs of regulators that need more than the LFM law (the inverse-dynamics
    # baseline): connected when present, from the plant's v and the task's derivatives.
    *(Port.of(s, required=False) for s in (rs.V, rs.Y_G_DOT, rs.Y_G_DDOT, rs.U_HAT, rs.E_I,
                                           rs.CHI_I, rs.SATURATED)),
]
PLANT_PORTS = [
    Port.of(ps.U), Port.of(ps.Y),
    *(Port.of(s, required=False) for s in (ps.V, ps.F_P, ps.F_C, ps.TETHER_OVERLOAD, ps.E_EL)),
]

@dataclass(frozen=True)
class RunPlan:
    """A run's inputs, checked against both FMUs' model descriptions.

    Attributes
    ----------
    regulator_md, plant_md : fmpy.model_description.ModelDescription
        The FMUs' model descriptions.
    regulator_optional, plant_optional : list of str
        Optional ports each FMU has.
    regulator_parameters, plant_parameters : dict
        Override values converted to each parameter's FMI type.
    """

    regulator_md: ModelDescription
    plant_md: ModelDescription
    regulator_optional: list[str]
    plant_optional: list[str]
    regulator_parameters: dict[str, float | bool | int | str]
    plant_parameters: dict[str, float | bool | int | str]


def _bounds_text(var) -> str:
    lo = "-inf" if var.min is None else f"{float(var.min):g}"
    hi = "inf" if var.max is None else f"{float(var.max):g}"
    return f"[{lo}, {hi}]"


def _coerce(variables: dict, role: str, values: dict[str, object]) -> dict[str, object]:
    """``values`` converted to the FMI type of each parameter and checked against its
    declared ``min``/``max``; the FMU checks the rest when initialization ends."""
    params = {n: v for n, v in variables.items() if v.causality == "parameter"}
    out = {}
    for name, raw in values.items():
        var = params.get(name)
        if var is None:
            raise OverrideError(
                f"{role} has no parameter {name!r}; valid names: {', '.join(sorted(params))}")
        try:
            if var.type == "Real":
                value = float(raw)
                if not math.isfinite(value):
                    raise ValueError
            elif var.type == "Boolean":
                text = str(raw).lower()
                if text not in ("true", "false", "1", "0"):
                    raise ValueError
                value = text in ("true", "1")
            elif var.type in ("Integer", "Enumeration"):
                value = int(raw)
            else:
                value = str(raw)
        except ValueError:
            accepted = {"Boolean": ": use true, false, 1 or 0 (any case)",
                        "Integer": ": a whole number", "Real": ": a finite number"}
            raise OverrideError(f"{role}.{name} = {raw!r} is not a valid {var.type} value"
                                f"{accepted.get(var.type, '')}") from None
        if var.type in ("Real", "Integer") and (
                (var.min is not None and value < float(var.min))
                or (var.max is not None and value > float(var.max))):
            unit = f" {var.unit}" if getattr(var, "unit", None) not in (None, "1") else ""
            raise OverrideError(f"{role}.{name} = {value!r}{unit} is invalid: valid is "
                                f"{_bounds_text(var)}")
        out[name] = value
    return out


def check_run(regulator_fmu: Path, plant_fmu: Path, config: RunConfig) -> RunPlan:
    """Check everything about a run that can be checked before it starts.

    The configuration's own ranges, both FMU files (without extracting them), the
    variables the master wires, every override's name, type and declared range, and the
    communication step against the regulator's ``T_delta``.

    Raises
    ------
    ConfigError
        A configuration value or an override is invalid (:class:`OverrideError`).
    cosim.fmi.instance.FmuError
        A file is not a usable FMU, or lacks a variable (:class:`InterfaceError`).
    """
    config.validate()
    reg_md, pl_md = describe(regulator_fmu), describe(plant_fmu)
    reg_vars = {v.name: v for v in reg_md.modelVariables}
    pl_vars = {v.name: v for v in pl_md.modelVariables}
    reg_opt = check_ports(reg_vars, REGULATOR_PORTS, f"{regulator_fmu} (regulator)")
    pl_opt = check_ports(pl_vars, PLANT_PORTS, f"{plant_fmu} (plant)")
    if "v" in reg_opt and "v" not in pl_opt:
        raise InterfaceError(f"{regulator_fmu} needs the speed v, which {plant_fmu} "
                             "does not output")
    reg_par = _coerce(reg_vars, "regulator", config.regulator_parameters)
    pl_par = _coerce(pl_vars, "plant", config.plant_parameters)
    t_delta = regulator_t_delta(reg_vars, reg_par)
    if t_delta is not None and not is_multiple(config.dt, t_delta):
        raise ConfigError(f"dt = {config.dt!r} s is invalid: valid are whole multiples of "
                          f"the regulator's T_delta = {t_delta:g} s")
    return RunPlan(reg_md, pl_md, reg_opt, pl_opt, reg_par, pl_par)


def regulator_t_delta(variables: dict, overrides: dict) -> float | None:
    """The regulator's control period ``T_delta`` (s): its override, else its start value;
    None when it has none, or none that is a positive finite number (the override's own
    check names a bad one)."""
    raw = overrides.get("T_delta", variables["T_delta"].start if "T_delta" in variables else None)
    try:
        t_delta = float(raw)
    except (TypeError, ValueError):
        return None
    return t_delta if t_delta > 0 and math.isfinite(t_delta) else None


class _Recorder:
    """Where the loop's blocks go: the CSV stream, the online metrics, and the rows kept
    in memory (all, at most about ``keep_rows`` evenly spaced, or none)."""

    def __init__(self, config: RunConfig, keep_rows: int | None, has_sat: bool) -> None:
        n, m = config.steps, config.decimation
        total = n // m + 1 + (1 if n % m else 0)
        self.stride = 1 if keep_rows is None else (
            0 if keep_rows <= 0 else max(1, math.ceil(total / keep_rows)))
        self.total, self.has_sat = total, has_sat
        self.stream: CsvStream | None = None
        self.kept: list[np.ndarray] = []
        self.rows = 0  # rows flushed so far
        self.last_time = math.nan  # s, the last flushed row's
        self.steps = 0  # steps given to the metrics so far
        self.metrics = MetricsAccumulator(piecewise_constant=config.task.kind == "step")
        self.t0, self.dt = config.t0, config.dt

    def flush(self, rows: np.ndarray, y_g: np.ndarray, y: np.ndarray, sat: np.ndarray,
              u: np.ndarray) -> None:
        """Rows recorded since the last flush, and every step's ``y_g``, ``y``, flag and
        ``u``."""
        k = np.arange(self.steps, self.steps + len(y_g))
        self.metrics.update(self.t0 + k * self.dt, y_g, y, sat if self.has_sat else None, u)
        self.steps += len(y_g)
        if len(rows) and self.stride:
            if self.stride == 1:
                self.kept.append(rows.copy())
            else:
                idx = np.arange(self.rows, self.rows + len(rows))
                pick = (idx % self.stride == 0) | (idx == self.total - 1)
                self.kept.append(rows[pick])
        self.rows += len(rows)
        if len(rows):
            self.last_time = rows[-1, 0]
        if self.stream is not None:
            self.stream.write(rows)

    def data(self) -> np.ndarray:
        """The rows kept in memory."""
        if not self.kept:
            return np.empty((0, len(SIGNALS)))
        return np.concatenate(self.kept)


def run_cosimulation(
    regulator_fmu: Path,
    plant_fmu: Path,
    config: RunConfig,
    *,
    csv_path: Path | None = None,
    progress: Progress | bool = False,
    keep_rows: int | None = None,
    pool: InstancePool | None = None,
) -> SimulationResult:
    """Run the closed loop and return what was computed.

    Parameters
    ----------
    regulator_fmu, plant_fmu : Path
        The two FMUs.
    config : RunConfig
        What to run.
    csv_path : Path, optional
        Stream the recorded rows to this CSV file as the run goes.
    progress : Progress or bool
        Report the progress to this :class:`cosim.progress.Progress` (the CLI's), or
        with ``True`` to a default one on stderr; ``False``: silent.
    keep_rows : int, optional
        Rows kept in memory in ``result.data``: all recorded rows (default), at most
        about this many evenly spaced ones (for figures of long runs), or none (0). The
        metrics see every step in any case.
    pool : InstancePool, optional
        Take the instances from this pool and give them back after the run (a campaign
        worker's many runs): every parameter is then set, its start value unless
        ``config`` overrides it, so that nothing of an earlier run carries over.

    Returns
    -------
    SimulationResult
        A failure part-way (an FMU error status, a diverged plant, a tether overload, a
        stop signal, a failed write) ends the run cleanly: the result holds the rows
        computed so far, ``info.status`` is failed or interrupted and ``info.stop_reason``
        says why and when.

    Raises
    ------
    ConfigError, cosim.errors.FmuError
        Errors before the first step (see :func:`check_run`; a parameter the FMU refuses
        when initialization ends). No file is written then.
    """
    plan = check_run(regulator_fmu, plant_fmu, config)
    stop: Stop | None = None
    energy: float | None = None
    stopping.reset()
    with stopping.deferred(), ExitStack() as stack:
        # Instantiated and initialized with the stop signals live (a long initialization,
        # a dynamic tether settling, ends at once); stepped with them deferred.
        with stopping.live(), stopping.interruption_of(FmuError):
            if pool is None:
                reg = stack.enter_context(FmuInstance(regulator_fmu, "regulator",
                                                      plan.regulator_md))
                pl = stack.enter_context(FmuInstance(plant_fmu, "plant", plan.plant_md))
                reg.instantiate(config.t0, plan.regulator_parameters)
                pl.instantiate(config.t0, plan.plant_parameters)
            else:
                def give_back(inst: FmuInstance) -> None:
                    pool.release(inst, healthy=stop is not None
                                 and stop.status is RunStatus.COMPLETED)
                reg = pool.acquire(regulator_fmu, "regulator", plan.regulator_md, config.t0,
                                   _every_parameter(plan.regulator_md, "regulator",
                                                    plan.regulator_parameters))
                stack.callback(give_back, reg)
                pl = pool.acquire(plant_fmu, "plant", plan.plant_md, config.t0,
                                  _every_parameter(plan.plant_md, "plant", plan.plant_parameters))
                stack.callback(give_back, pl)
        rec = _Recorder(config, keep_rows, "saturated" in plan.regulator_optional)
        t_wall = time.perf_counter()
        try:
            with (CsvStream(csv_path, background=True) if csv_path is not None
                  else nullcontext()) as stream:
                rec.stream = stream
                wiring = wire(reg, pl, plan.regulator_optional, plan.plant_optional)
                stop = run_loop(reg, pl, wiring, config, rec, _reporter(progress, config))
                energy = _energy(pl) if "E_el" in plan.plant_optional else None
        except OSError as exc:  # the CSV could not be opened, written or closed
            if stop is None:  # raised by the stream's opening or by the loop's writes
                stop = Stop(max(rec.steps - 1, 0), RunStatus.FAILED,
                             f"{exc.strerror or exc} (at t = "
                             f"{config.t0 + rec.steps * config.dt:.6g} s)")
            elif stop.status is RunStatus.COMPLETED:  # closing it failed: the file is short
                stop = Stop(stop.steps, RunStatus.FAILED, str(exc))
            holds = _csv_holdings(csv_path)
        else:  # every row sent was written (the writer closed cleanly)
            holds = (rec.rows, float(rec.last_time)) if rec.rows else (0, None)
        wall = time.perf_counter() - t_wall
    signum = stopping.received()
    info = RunInfo.of(
        config, status=stop.status, stop_reason=stop.reason, steps=stop.steps,
        wall_time_s=wall, regulator_fmu=_identity(regulator_fmu, plan.regulator_md),
        plant_fmu=_identity(plant_fmu, plan.plant_md),
        regulator_parameters=plan.regulator_parameters, plant_parameters=plan.plant_parameters,
        energy_J=energy,
        signal=stopping.signal_name(signum) if stop.status is RunStatus.INTERRUPTED and signum
        else None,
        csv_rows=holds[0] if csv_path is not None else None,
        csv_t_end_s=holds[1] if csv_path is not None else None)
    metrics = rec.metrics.finish(steps=stop.steps, wall_time_s=wall,
                                 ended_at_switch=stop.status is RunStatus.COMPLETED
                                 and config.task.ends_segment(info.t_end_s))
    data = rec.data()
    return SimulationResult(data=data, n=len(data), info=info, metrics=metrics)


def _csv_holdings(path: Path | None) -> tuple[int | None, float | None]:
    """What the CSV file holds after its writing failed (None, None if it cannot be read)."""
    if path is None:
        return None, None
    try:
        return csv_holdings(path)
    except OSError:
        return None, None


def _energy(pl: FmuInstance) -> float | None:
    """The electrical energy the plant's thruster drew (J, its output ``E_el``), or None if
    the plant cannot say (a call refused after a failure)."""
    vr, value = (ctypes.c_uint * 1)(pl.vr("E_el")), (ctypes.c_double * 1)()
    if pl.raw[1](pl.raw[4], vr, 1, value) > fmi2Warning:
        return None
    return value[0]


def _every_parameter(md: ModelDescription, role: str,
                     overrides: dict[str, Any]) -> dict[str, Any]:
    """Every parameter's start value (converted to its type), with ``overrides`` on top."""
    variables = {v.name: v for v in md.modelVariables}
    starts = {n: v.start for n, v in variables.items()
              if v.causality == "parameter" and v.start is not None}
    return _coerce(variables, role, starts) | overrides


def _reporter(progress: Progress | bool, config: RunConfig) -> Progress | None:
    if progress is True:
        return Tracker([(config.steps, "")]).item("run", config.steps, config.dt)
    return progress or None


def _identity(path: Path, md: ModelDescription) -> dict[str, str]:
    """What ran: the file and the FMU's own identity."""
    return {"path": str(Path(path).resolve()), "model_name": md.modelName,
            "model_identifier": md.coSimulation.modelIdentifier, "guid": md.guid}
