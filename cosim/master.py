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
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cosim.fmi.instance import FmuInstance, InterfaceError, Port
from cosim.noise import MeasurementNoise
from cosim.results import SIGNALS, CsvStream, SimulationResult
from cosim.tasks import Task

__all__ = [
    "COUPLINGS",
    "PLANT_PORTS",
    "REGULATOR_PORTS",
    "OverrideError",
    "RunConfig",
    "run_cosimulation",
]

COUPLINGS = ("gauss-seidel", "jacobi")

REGULATOR_PORTS = [
    Port("y_g", "Real", "input"), Port("y", "Real", "input"), Port("u", "Real", "output"),
    # Inputs of regulators that need more than the LFM law (the inverse-dynamics
    # baseline): connected when present, from the plant's v and the task's derivatives.
    Port("v", "Real", "input", False), Port("y_g_dot", "Real", "input", False),
    Port("y_g_ddot", "Real", "input", False),
    Port("u_hat", "Real", "output", False), Port("e_i", "Real", "output", False),
    Port("chi_i", "Real", "output", False), Port("saturated", "Boolean", "output", False),
]
PLANT_PORTS = [
    Port("u", "Real", "input"), Port("y", "Real", "output"),
    Port("v", "Real", "output", False), Port("F_p", "Real", "output", False),
    Port("F_c", "Real", "output", False), Port("tether_overload", "Boolean", "output", False),
]

_BLOCK = 10_000  # rows per CSV flush


class OverrideError(ValueError):
    """A ``--set`` names an unknown FMU or parameter, or gives a malformed value."""


@dataclass(frozen=True)
class RunConfig:
    """What to run.

    Attributes
    ----------
    task : Task
        Task signal fed to the regulator's ``y_g``.
    duration : float
        Simulated time (s).
    dt : float
        Communication step, T_delta (s).
    t0 : float
        Start time (s).
    coupling : {"gauss-seidel", "jacobi"}
        Order of the data exchange.
    regulator_parameters, plant_parameters : dict
        Parameter values set in the FMUs before initialization ends.
    output_interval : float, optional
        Keep one sample every ``output_interval`` seconds (a whole multiple of ``dt``);
        default every step. The FMUs are still stepped at ``dt``.
    noise_std : float
        Standard deviation of white noise added to the regulator's measurement of ``y``
        (m); 0 for none. The plant's true ``y`` is recorded as ``y``, the measurement as
        ``y_m``.
    noise_seed : int
        Seed of the noise generator.
    """

    task: Task = field(default_factory=Task)
    duration: float = 100.0
    dt: float = 0.001
    t0: float = 0.0
    coupling: str = "gauss-seidel"
    regulator_parameters: dict = field(default_factory=dict)
    plant_parameters: dict = field(default_factory=dict)
    output_interval: float | None = None
    noise_std: float = 0.0
    noise_seed: int = 0

    @property
    def steps(self) -> int:
        """Number of communication steps, round(duration / dt)."""
        return round(self.duration / self.dt)

    @property
    def decimation(self) -> int:
        """Steps per kept sample."""
        if self.output_interval is None:
            return 1
        return max(1, round(self.output_interval / self.dt))

    def check(self) -> None:
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration = {self.duration!r} s is invalid: valid is (0, inf)")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt = {self.dt!r} s is invalid: valid is (0, inf)")
        if self.steps < 1:
            raise ValueError(f"duration {self.duration} s is shorter than one step dt = {self.dt} s")
        if self.coupling not in COUPLINGS:
            raise ValueError(f"coupling {self.coupling!r} is invalid: valid are {', '.join(COUPLINGS)}")
        if not (math.isfinite(self.noise_std) and self.noise_std >= 0.0):
            raise ValueError(f"noise_std = {self.noise_std!r} m is invalid: valid is [0, inf)")
        if self.output_interval is not None:
            m = round(self.output_interval / self.dt)
            if m < 1 or abs(m * self.dt - self.output_interval) > 1e-9 * self.output_interval:
                raise ValueError(f"output interval {self.output_interval!r} s is invalid: valid "
                                 f"are whole multiples of dt = {self.dt!r} s")


def parse_overrides(items: list[str]) -> dict[str, dict[str, str]]:
    """``["regulator.k=30", "plant.m_payload=40"]`` -> ``{"regulator": {"k": "30"}, ...}``."""
    out: dict[str, dict[str, str]] = {"regulator": {}, "plant": {}}
    for item in items:
        target, sep, value = item.partition("=")
        fmu, dot, name = target.strip().partition(".")
        if not sep or not dot or not name:
            raise OverrideError(f"--set {item!r} is malformed: expected FMU.NAME=VALUE, "
                                "e.g. regulator.k=30")
        if fmu not in out:
            raise OverrideError(f"--set {item!r}: unknown FMU {fmu!r}: valid are regulator, plant")
        out[fmu][name] = value.strip()
    return out


def _coerce(fmu: FmuInstance, role: str, values: dict[str, object]) -> dict[str, object]:
    params = fmu.parameters()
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
        out[name] = value
    return out


def _progress(total: int) -> Callable[[int], None] | None:
    if not sys.stderr.isatty():
        return None
    start = time.perf_counter()
    state = {"last": start}

    def report(k: int) -> None:
        now = time.perf_counter()
        if now - state["last"] > 0.5 and now - start > 1.0:
            state["last"] = now
            sys.stderr.write(f"\r  {100.0 * k / total:5.1f} % ({k}/{total} steps)")
            sys.stderr.flush()
    report.finish = lambda: sys.stderr.write("\r" + " " * 40 + "\r")  # type: ignore[attr-defined]
    return report


def run_cosimulation(
    regulator_fmu: Path,
    plant_fmu: Path,
    config: RunConfig,
    *,
    csv_path: Path | None = None,
    progress: bool = True,
) -> SimulationResult:
    """Run the closed loop and return what was computed.

    A failure part-way (an FMU error status, a tether overload, Ctrl-C) ends the run
    cleanly: the result holds the rows computed so far, ``metadata["status"]`` says
    ``"failed"`` or ``"interrupted"`` and ``metadata["stop_reason"]`` why and when.
    Errors before the first step (a missing file, a wrong interface, a bad parameter)
    raise :class:`cosim.fmi.instance.FmuError` or :class:`OverrideError`.
    """
    config.check()
    n = config.steps
    data = np.full((n // config.decimation + 1, len(SIGNALS)), np.nan)
    meta = {
        "task": vars(config.task) | {},
        "duration_s": config.duration,
        "dt_s": config.dt,
        "t0_s": config.t0,
        "coupling": config.coupling,
        "noise_std_m": config.noise_std,
        "noise_seed": config.noise_seed,
        "regulator_fmu": str(regulator_fmu),
        "plant_fmu": str(plant_fmu),
    }
    with FmuInstance(regulator_fmu, "regulator") as reg, FmuInstance(plant_fmu, "plant") as pl:
        reg_opt = reg.check_ports(REGULATOR_PORTS)
        pl_opt = pl.check_ports(PLANT_PORTS)
        if "v" in reg_opt and "v" not in pl_opt:
            raise InterfaceError(f"{regulator_fmu} needs the speed v, which {plant_fmu} "
                                 "does not output")
        reg_par = _coerce(reg, "regulator", config.regulator_parameters)
        pl_par = _coerce(pl, "plant", config.plant_parameters)
        meta["regulator_parameters"] = reg_par
        meta["plant_parameters"] = pl_par
        reg.instantiate(config.t0, reg_par)
        pl.instantiate(config.t0, pl_par)
        stream = CsvStream(csv_path, background=True) if csv_path is not None else None
        t_wall = time.perf_counter()
        rows, steps, status, reason = 0, 0, "failed", "not started"
        try:
            if stream is not None:
                stream.__enter__()
            rows, steps, status, reason = _loop(reg, pl, reg_opt, pl_opt, config, data, stream,
                                                _progress(n) if progress else None)
        finally:
            wall = time.perf_counter() - t_wall
            if stream is not None:
                stream.__exit__(None, None, None)
    meta.update(status=status, stop_reason=reason, steps=steps, wall_time_s=wall,
                t_end_s=config.t0 + steps * config.dt, output_interval_s=config.decimation * config.dt)
    return SimulationResult(data=data, n=rows, metadata=meta)


def _loop(reg, pl, reg_opt, pl_opt, config, data, stream, progress):
    """The hot path. Returns (valid rows, steps done, status, stop reason)."""
    c_double, c_uint, c_int = ctypes.c_double, ctypes.c_uint, ctypes.c_int

    def vrs(fmu, names):
        return (c_uint * len(names))(*[fmu.vr(x) for x in names])

    col = {name: i for i, name in enumerate(SIGNALS)}
    reg_in_names = ["y_g", "y"] + [x for x in ("v", "y_g_dot", "y_g_ddot") if x in reg_opt]
    n_in = len(reg_in_names)
    i_v, i_rate, i_acc = (reg_in_names.index(x) if x in reg_in_names else None
                          for x in ("v", "y_g_dot", "y_g_ddot"))
    reg_in = vrs(reg, reg_in_names)
    reg_in_val = (c_double * n_in)()
    reg_real = ["u"] + [x for x in ("u_hat", "e_i", "chi_i") if x in reg_opt]
    reg_out = vrs(reg, reg_real)
    reg_out_val = (c_double * len(reg_real))()
    has_sat = "saturated" in reg_opt
    sat_vr = vrs(reg, ["saturated"]) if has_sat else None
    sat_val = (c_int * 1)()
    pl_in = vrs(pl, ["u"])
    pl_in_val = (c_double * 1)()
    pl_state = ["y"] + [x for x in ("v", "F_c") if x in pl_opt]  # y, v first: see pl_y_vr
    pl_state_vr = vrs(pl, pl_state)
    pl_state_val = (c_double * len(pl_state))()
    has_fp = "F_p" in pl_opt
    fp_vr = vrs(pl, ["F_p"]) if has_fp else None
    fp_val = (c_double * 1)()
    has_ovl = "tether_overload" in pl_opt
    ovl_vr = vrs(pl, ["tether_overload"]) if has_ovl else None
    ovl_val = (c_int * 1)()

    # Views that let one numpy slice assignment copy a whole output array into a row.
    reg_view = np.frombuffer(reg_out_val, dtype=np.float64)
    pl_view = np.frombuffer(pl_state_val, dtype=np.float64)
    reg_cols = [col[x] for x in reg_real]
    pl_cols = [col[x] for x in pl_state]
    reg_slice = _as_slice(reg_cols)
    pl_slice = _as_slice(pl_cols)

    r, p = reg.raw, pl.raw
    r_set, r_get, r_getb, r_step = (r["fmi2SetReal"], r["fmi2GetReal"], r["fmi2GetBoolean"],
                                    r["fmi2DoStep"])
    p_set, p_get, p_getb, p_step = (p["fmi2SetReal"], p["fmi2GetReal"], p["fmi2GetBoolean"],
                                    p["fmi2DoStep"])
    rc, pc = reg.component, pl.component
    n_reg, n_pl = len(reg_real), len(pl_state)
    task = config.task.function()
    rates = config.task.derivatives()
    noise = MeasurementNoise(config.noise_std, config.noise_seed).sample if config.noise_std else None
    t0, dt, n = config.t0, config.dt, config.steps
    jacobi = config.coupling == "jacobi"
    c_time, c_yg, c_sat, c_fp, c_ym = (col["time"], col["y_g"], col["saturated"], col["F_p"],
                                       col["y_m"])
    flushed = 0
    m = config.decimation
    # On steps that are not kept (output interval coarser than dt) only the calls the
    # loop needs are made: u from the regulator, y from the plant.
    reg_u_vr = vrs(reg, ["u"])
    pl_y_vr = vrs(pl, ["y", "v"] if i_v is not None else ["y"])
    n_pl_y = len(pl_y_vr)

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

    def fail(fmu, what, status):
        return f"{fmu.failure(what, f'status {status}')}"

    if p_get(pc, pl_state_vr, n_pl, pl_state_val) > 1:
        return 0, 0, "failed", fail(pl, "fmi2GetReal", "error")
    if jacobi:
        fill_inputs(0, t0, task(t0))
        if r_set(rc, reg_in, n_in, reg_in_val) > 1:
            return 0, 0, "failed", fail(reg, "fmi2SetReal", "error")
    k = 0
    rows = 0  # rows complete so far; row k is complete once its doStep is reached
    # Ctrl-C sets a flag checked once a step: a KeyboardInterrupt raised at any point
    # could land inside an FMU's Python code (pythonfmu then destroys the instance) or
    # in the middle of a CSV write.
    interrupted = [False]
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGINT, lambda *_: interrupted.__setitem__(0, True))
    try:
        for k in range(n + 1):
            if interrupted[0]:
                return rows, k, "interrupted", f"interrupted by the user at t = {t0 + k * dt:.6g} s"
            t = t0 + k * dt
            keep = k % m == 0
            y_g = task(t)
            if not jacobi:
                if plain:
                    reg_in_val[0] = y_g
                    reg_in_val[1] = pl_state_val[0]
                else:
                    fill_inputs(k, t, y_g)
                if r_set(rc, reg_in, n_in, reg_in_val) > 1:
                    return rows, k, "failed", fail(reg, f"fmi2SetReal at t = {t:.6g} s", "error")
            if (r_get(rc, reg_out, n_reg, reg_out_val) if keep
                    else r_get(rc, reg_u_vr, 1, reg_out_val)) > 1:
                return rows, k, "failed", fail(reg, f"fmi2GetReal at t = {t:.6g} s", "error")
            pl_in_val[0] = reg_out_val[0]
            if p_set(pc, pl_in, 1, pl_in_val) > 1:
                return rows, k, "failed", fail(pl, f"fmi2SetReal at t = {t:.6g} s", "error")
            if keep:
                row = data[k // m]
                row[c_time] = t
                row[c_yg] = y_g
                if has_sat:
                    r_getb(rc, sat_vr, 1, sat_val)
                    row[c_sat] = sat_val[0]
                if has_fp:
                    p_get(pc, fp_vr, 1, fp_val)
                    row[c_fp] = fp_val[0]
                row[reg_slice] = reg_view
                row[pl_slice] = pl_view
                if not jacobi:
                    row[c_ym] = reg_in_val[1]
            if jacobi:
                fill_inputs(k, t, y_g)
                if keep:
                    row[c_ym] = reg_in_val[1]
                if r_set(rc, reg_in, n_in, reg_in_val) > 1:
                    return rows, k, "failed", fail(reg, f"fmi2SetReal at t = {t:.6g} s", "error")
            if keep:
                rows = k // m + 1
            if k == n:
                break
            st = p_step(pc, t, dt, 1)
            if st > 1:
                if has_ovl and p_getb(pc, ovl_vr, 1, ovl_val) <= 1 and ovl_val[0]:
                    return rows, k, "failed", pl.failure(f"fmi2DoStep at t = {t:.6g} s",
                                                      "tether overload")
                return rows, k, "failed", fail(pl, f"fmi2DoStep at t = {t:.6g} s", st)
            st = r_step(rc, t, dt, 1)
            if st > 1:
                return rows, k, "failed", fail(reg, f"fmi2DoStep at t = {t:.6g} s", st)
            if ((p_get(pc, pl_state_vr, n_pl, pl_state_val) if (k + 1) % m == 0
                    else p_get(pc, pl_y_vr, n_pl_y, pl_state_val)) > 1):
                return rows, k, "failed", fail(pl, f"fmi2GetReal at t = {t + dt:.6g} s", "error")
            if rows - flushed >= _BLOCK:
                if stream is not None:
                    stream.write(data[flushed:rows])
                flushed = rows
                if progress is not None:
                    progress(k)
        return rows, n, "completed", ""
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
        if stream is not None:
            stream.write(data[flushed:rows])
        if progress is not None:
            progress.finish()


def _as_slice(cols: list[int]):
    """A slice when columns are contiguous (faster assignment), else the index list."""
    if cols == list(range(cols[0], cols[0] + len(cols))):
        return slice(cols[0], cols[0] + len(cols))
    return cols
