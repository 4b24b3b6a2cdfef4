"""Fixed-step co-simulation master for a regulator FMU and a plant FMU.

At communication points ``t_k = t_0 + k T_delta`` (computed, never accumulated):

* ``gauss-seidel`` (default), regulator first: the regulator gets ``y_g(t_k)`` and the
  plant's ``y(t_k)`` and gives ``u_k``; the plant then advances over ``[t_k, t_k+1]`` with
  ``u_k`` held, and so does the regulator's state. This is the discrete law as written.
* ``jacobi``: both FMUs' outputs at ``t_k`` are read first, then all inputs are set and
  both advance. The regulator's ``u_k`` was computed from ``y(t_k-1)``: one extra period of
  delay in the loop, as in parallel masters (libcosim's fixed-step algorithm).

Value references are looked up by name; the per-step loop calls the FMUs' C functions
directly with preallocated ctypes arrays and writes into a preallocated result array.
"""

from __future__ import annotations

import ctypes
import math
import time
from contextlib import ExitStack, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from fmpy.fmi2 import fmi2Warning
from fmpy.model_description import ModelDescription

import plant.signals as ps
import regulator.signals as rs
from cosim import stopping
from cosim.config import RunConfig, is_multiple
from cosim.errors import ConfigError, InterfaceError, OverrideError
from cosim.fmi.instance import FmuInstance, InstancePool, Port, check_ports, describe
from cosim.metrics import MetricsAccumulator
from cosim.noise import MeasurementNoise
from cosim.progress import Progress, Tracker
from cosim.results import SIGNALS, CsvStream, RunInfo, RunStatus, SimulationResult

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
    *(Port.of(s, required=False) for s in (ps.V, ps.F_P, ps.F_C, ps.TETHER_OVERLOAD)),
]

_BLOCK = 10_000  # rows per CSV flush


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
            raise OverrideError(
                f"{role}.{name} = {raw!r} is not a valid {var.type} value") from None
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
    t_delta = reg_par.get("T_delta", reg_vars["T_delta"].start if "T_delta" in reg_vars else None)
    if t_delta is not None:
        t_delta = float(t_delta)
        if t_delta > 0 and math.isfinite(t_delta) and not is_multiple(config.dt, t_delta):
            raise ConfigError(f"dt = {config.dt!r} s is invalid: valid are whole multiples of "
                              f"the regulator's T_delta = {t_delta:g} s")
    return RunPlan(reg_md, pl_md, reg_opt, pl_opt, reg_par, pl_par)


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
        self.steps = 0  # steps given to the metrics so far
        self.metrics = MetricsAccumulator(piecewise_constant=config.task.kind == "step")
        self.t0, self.dt = config.t0, config.dt

    def flush(self, rows: np.ndarray, y_g: np.ndarray, y: np.ndarray, sat: np.ndarray) -> None:
        """Rows recorded since the last flush, and every step's ``y_g``, ``y``, flag."""
        k = np.arange(self.steps, self.steps + len(y_g))
        self.metrics.update(self.t0 + k * self.dt, y_g, y, sat if self.has_sat else None)
        self.steps += len(y_g)
        if len(rows) and self.stride:
            if self.stride == 1:
                self.kept.append(rows.copy())
            else:
                idx = np.arange(self.rows, self.rows + len(rows))
                pick = (idx % self.stride == 0) | (idx == self.total - 1)
                self.kept.append(rows[pick])
        self.rows += len(rows)
        if self.stream is not None:
            self.stream.write(rows)

    def data(self) -> np.ndarray:
        """The rows kept in memory."""
        if not self.kept:
            return np.empty((0, len(SIGNALS)))
        return np.concatenate(self.kept)


class _Stop(NamedTuple):
    """How the loop ended: steps taken, status, reason ("" when completed)."""

    steps: int
    status: RunStatus
    reason: str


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
    stop: _Stop | None = None
    with stopping.deferred(), ExitStack() as stack:
        if pool is None:
            reg = stack.enter_context(FmuInstance(regulator_fmu, "regulator", plan.regulator_md))
            pl = stack.enter_context(FmuInstance(plant_fmu, "plant", plan.plant_md))
            reg.instantiate(config.t0, plan.regulator_parameters)
            pl.instantiate(config.t0, plan.plant_parameters)
        else:
            def give_back(inst: FmuInstance) -> None:
                pool.release(inst, healthy=stop is not None and stop.status is RunStatus.COMPLETED)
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
                stop = _loop(reg, pl, _wire(reg, pl, plan), config, rec, _reporter(progress, config))
        except OSError as exc:  # the CSV could not be opened, written or closed
            if stop is None:  # raised by the stream's opening or by the loop's writes
                stop = _Stop(max(rec.steps - 1, 0), RunStatus.FAILED,
                             f"{exc.strerror or exc} (at t = "
                             f"{config.t0 + rec.steps * config.dt:.6g} s)")
            elif stop.status is RunStatus.COMPLETED:  # closing it failed: the file is short
                stop = _Stop(stop.steps, RunStatus.FAILED, str(exc))
        wall = time.perf_counter() - t_wall
    signum = stopping.received()
    info = RunInfo.of(
        config, status=stop.status, stop_reason=stop.reason, steps=stop.steps,
        wall_time_s=wall, regulator_fmu=_identity(regulator_fmu, plan.regulator_md),
        plant_fmu=_identity(plant_fmu, plan.plant_md),
        regulator_parameters=plan.regulator_parameters, plant_parameters=plan.plant_parameters,
        signal=stopping.signal_name(signum) if stop.status is RunStatus.INTERRUPTED and signum
        else None)
    metrics = rec.metrics.finish(steps=stop.steps, wall_time_s=wall,
                                 ended_at_switch=stop.status is RunStatus.COMPLETED
                                 and config.task.ends_segment(info.t_end_s))
    data = rec.data()
    return SimulationResult(data=data, n=len(data), info=info, metrics=metrics)


def _every_parameter(md: ModelDescription, role: str,
                     overrides: dict[str, Any]) -> dict[str, Any]:
    """Every parameter's start value (converted to its type), with ``overrides`` on top."""
    variables = {v.name: v for v in md.modelVariables}
    starts = {n: v.start for n, v in variables.items()
              if v.causality == "parameter" and v.start is not None}
    return _coerce(variables, role, starts) | overrides


def _reporter(progress: Progress | bool, config: RunConfig) -> Progress | None:
    if progress is True:
        return Tracker(1, config.steps).item("run", config.steps, config.dt)
    return progress or None


def _identity(path: Path, md: ModelDescription) -> dict[str, str]:
    """What ran: the file and the FMU's own identity."""
    return {"path": str(Path(path).resolve()), "model_name": md.modelName,
            "model_identifier": md.coSimulation.modelIdentifier, "guid": md.guid}


@dataclass(frozen=True)
class _Wiring:
    """The value references and value buffers of one run (ctypes arrays), built once.

    Regulator inputs are ``y_g, y`` then the optional ``v, y_g_dot, y_g_ddot`` present
    (``i_v``, ``i_rate``, ``i_acc`` their positions, or None); its Real outputs ``u`` then
    the optional ``u_hat, e_i, chi_i``; the plant's state outputs ``y`` (and ``v``,
    ``F_c``). ``*_vr`` are value-reference arrays, ``*_val`` their value buffers;
    ``None`` stands for an optional port the FMU lacks. On steps whose row is not kept,
    the loop reads only ``reg_u_vr`` and ``pl_y_vr``.
    """

    reg_in: Any
    reg_in_val: Any
    i_v: int | None
    i_rate: int | None
    i_acc: int | None
    reg_out: Any
    reg_out_val: Any
    reg_u_vr: Any
    sat_vr: Any
    sat_val: Any
    pl_in: Any
    pl_in_val: Any
    pl_state_vr: Any
    pl_state_val: Any
    pl_y_vr: Any
    fp_vr: Any
    fp_val: Any
    ovl_vr: Any
    ovl_val: Any
    reg_slice: Any  # columns of the regulator's Real outputs in a row
    pl_slice: Any  # columns of the plant's state outputs in a row


def _wire(reg: FmuInstance, pl: FmuInstance, plan: RunPlan) -> _Wiring:
    """Look every wired variable up by name and allocate its buffer."""
    c_double, c_uint, c_int = ctypes.c_double, ctypes.c_uint, ctypes.c_int
    reg_opt, pl_opt = plan.regulator_optional, plan.plant_optional

    def vrs(fmu, names):
        return (c_uint * len(names))(*[fmu.vr(x) for x in names])

    def optional(fmu, name, present, ctype):
        return (vrs(fmu, [name]) if present else None), (ctype * 1)()

    col = {name: i for i, name in enumerate(SIGNALS)}
    reg_in_names = ["y_g", "y"] + [x for x in ("v", "y_g_dot", "y_g_ddot") if x in reg_opt]
    i_v, i_rate, i_acc = (reg_in_names.index(x) if x in reg_in_names else None
                          for x in ("v", "y_g_dot", "y_g_ddot"))
    reg_real = ["u"] + [x for x in ("u_hat", "e_i", "chi_i") if x in reg_opt]
    pl_state = ["y"] + [x for x in ("v", "F_c") if x in pl_opt]  # y, v first: see pl_y_vr
    return _Wiring(
        vrs(reg, reg_in_names), (c_double * len(reg_in_names))(), i_v, i_rate, i_acc,
        vrs(reg, reg_real), (c_double * len(reg_real))(), vrs(reg, ["u"]),
        *optional(reg, "saturated", "saturated" in reg_opt, c_int),
        vrs(pl, ["u"]), (c_double * 1)(),
        vrs(pl, pl_state), (c_double * len(pl_state))(),
        vrs(pl, ["y", "v"] if i_v is not None else ["y"]),
        *optional(pl, "F_p", "F_p" in pl_opt, c_double),
        *optional(pl, "tether_overload", "tether_overload" in pl_opt, c_int),
        _as_slice([col[x] for x in reg_real]), _as_slice([col[x] for x in pl_state]))


def _loop(reg: FmuInstance, pl: FmuInstance, w: _Wiring, config: RunConfig, rec: _Recorder,
          progress: Progress | None) -> _Stop:
    """The hot path: step both FMUs over the whole run, recording into ``rec``."""
    reg_in, reg_in_val, reg_out, reg_out_val = w.reg_in, w.reg_in_val, w.reg_out, w.reg_out_val
    pl_in, pl_in_val, pl_state_vr, pl_state_val = w.pl_in, w.pl_in_val, w.pl_state_vr, w.pl_state_val
    sat_vr, sat_val, fp_vr, fp_val, ovl_vr, ovl_val = (w.sat_vr, w.sat_val, w.fp_vr, w.fp_val,
                                                       w.ovl_vr, w.ovl_val)
    reg_u_vr, pl_y_vr, reg_slice, pl_slice = w.reg_u_vr, w.pl_y_vr, w.reg_slice, w.pl_slice
    i_v, i_rate, i_acc = w.i_v, w.i_rate, w.i_acc
    n_in, n_reg, n_pl, n_pl_y = len(reg_in), len(reg_out), len(pl_state_vr), len(pl_y_vr)
    has_sat, has_fp, has_ovl = sat_vr is not None, fp_vr is not None, ovl_vr is not None
    # Views that let one numpy slice assignment copy a whole output array into a row.
    reg_view = np.frombuffer(reg_out_val, dtype=np.float64)
    pl_view = np.frombuffer(pl_state_val, dtype=np.float64)
    r_set, r_get, r_getb, r_step, rc = reg.raw
    p_set, p_get, p_getb, p_step, pc = pl.raw
    task = config.task.function()
    rates = config.task.derivatives()
    noise = MeasurementNoise(config.noise_std, config.noise_seed).sample if config.noise_std else None
    t0, dt, n, m = config.t0, config.dt, config.steps, config.decimation
    jacobi = config.coupling == "jacobi"
    col = {name: i for i, name in enumerate(SIGNALS)}
    c_time, c_yg, c_sat, c_fp, c_ym = (col["time"], col["y_g"], col["saturated"], col["F_p"],
                                       col["y_m"])
    # One block of rows and of every step's (y_g, y, saturated) for the metrics; both are
    # handed to the recorder every _BLOCK steps, so memory does not grow with duration.
    rows_buf = np.full((_BLOCK // m + 2, len(SIGNALS)), np.nan)
    step_yg, step_y, step_sat = np.empty(_BLOCK), np.empty(_BLOCK), np.zeros(_BLOCK)
    j = i = 0  # rows and steps in the current block
    warn = fmi2Warning
    failed = RunStatus.FAILED

    def fill_inputs(k: int, t: float, y_g: float) -> None:
        """The regulator's input values at step k (measurement noise, optional inputs)."""
        reg_in_val[0] = y_g
        reg_in_val[1] = pl_state_val[0] + noise(k) if noise is not None else pl_state_val[0]
        if i_v is not None:
            reg_in_val[i_v] = pl_state_val[1]
        if i_rate is not None or i_acc is not None:
            rate, acc = rates(t)
            if i_rate is not None:
                reg_in_val[i_rate] = rate
            if i_acc is not None:
                reg_in_val[i_acc] = acc
    plain = noise is None and n_in == 2  # the LFM path: two inputs, no noise, inlined

    def fail(k, fmu, what, status="error"):
        return _Stop(k, failed, fmu.failure(what, f"status {status}"))

    def flush():
        nonlocal i, j
        ni, nj, i, j = i, j, 0, 0  # reset first: a failed write must not resend the block
        rec.flush(rows_buf[:nj], step_yg[:ni], step_y[:ni], step_sat[:ni])

    if p_get(pc, pl_state_vr, n_pl, pl_state_val) > warn:
        return fail(0, pl, "fmi2GetReal")
    if jacobi:
        fill_inputs(0, t0, task(t0))
        if r_set(rc, reg_in, n_in, reg_in_val) > warn:
            return fail(0, reg, "fmi2SetReal")
    k = 0
    if progress is not None:
        progress(0)
    try:
        for k in range(n + 1):
            if stopping.received() is not None:
                return _Stop(k, RunStatus.INTERRUPTED,
                             f"interrupted by {stopping.signal_name(stopping.received())}")
            t = t0 + k * dt
            keep = k % m == 0 or k == n
            y_g = task(t)
            if not jacobi:
                if plain:
                    reg_in_val[0] = y_g
                    reg_in_val[1] = pl_state_val[0]
                else:
                    fill_inputs(k, t, y_g)
                if r_set(rc, reg_in, n_in, reg_in_val) > warn:
                    return fail(k, reg, f"fmi2SetReal at t = {t:.6g} s")
            if (r_get(rc, reg_out, n_reg, reg_out_val) if keep
                    else r_get(rc, reg_u_vr, 1, reg_out_val)) > warn:
                return fail(k, reg, f"fmi2GetReal at t = {t:.6g} s")
            if has_sat and r_getb(rc, sat_vr, 1, sat_val) > warn:
                return fail(k, reg, f"fmi2GetBoolean at t = {t:.6g} s")
            pl_in_val[0] = reg_out_val[0]
            if p_set(pc, pl_in, 1, pl_in_val) > warn:
                return fail(k, pl, f"fmi2SetReal at t = {t:.6g} s")
            step_yg[i] = y_g
            step_y[i] = pl_state_val[0]
            step_sat[i] = sat_val[0]
            i += 1
            if keep:
                row = rows_buf[j]
                j += 1
                row[c_time] = t
                row[c_yg] = y_g
                row[c_sat] = sat_val[0] if has_sat else np.nan
                if has_fp:
                    if p_get(pc, fp_vr, 1, fp_val) > warn:
                        return fail(k, pl, f"fmi2GetReal at t = {t:.6g} s")
                    row[c_fp] = fp_val[0]
                row[reg_slice] = reg_view
                row[pl_slice] = pl_view
                if not jacobi:
                    row[c_ym] = reg_in_val[1]
            if jacobi:
                fill_inputs(k, t, y_g)
                if keep:
                    row[c_ym] = reg_in_val[1]
                if r_set(rc, reg_in, n_in, reg_in_val) > warn:
                    return fail(k, reg, f"fmi2SetReal at t = {t:.6g} s")
            if k == n:
                break
            st = p_step(pc, t, dt, 1)
            if st > warn:
                if has_ovl and p_getb(pc, ovl_vr, 1, ovl_val) <= warn and ovl_val[0]:
                    return _Stop(k, failed, pl.failure(f"fmi2DoStep at t = {t:.6g} s",
                                                       "tether overload"))
                return fail(k, pl, f"fmi2DoStep at t = {t:.6g} s", st)
            st = r_step(rc, t, dt, 1)
            if st > warn:
                return fail(k, reg, f"fmi2DoStep at t = {t:.6g} s", st)
            if ((p_get(pc, pl_state_vr, n_pl, pl_state_val) if (k + 1) % m == 0 or k + 1 == n
                    else p_get(pc, pl_y_vr, n_pl_y, pl_state_val)) > warn):
                return fail(k, pl, f"fmi2GetReal at t = {t + dt:.6g} s")
            if i == _BLOCK:
                flush()
                if progress is not None:
                    progress(k + 1)  # steps done
        return _Stop(n, RunStatus.COMPLETED, "")
    finally:
        flush()
        if progress is not None:
            progress.finish(k)


def _as_slice(cols: list[int]):
    """A slice when columns are contiguous (faster assignment), else the index list."""
    if cols == list(range(cols[0], cols[0] + len(cols))):
        return slice(cols[0], cols[0] + len(cols))
    return cols
