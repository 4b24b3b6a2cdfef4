"""The hot path: both FMUs stepped over the whole run, block by block, in C.

At each communication point ``t_k = t_0 + k dt`` (gauss-seidel, the default):

1. the regulator gets ``y_g(t_k)`` and ``y(t_k)`` (plus measurement noise, and ``v``,
   ``y_g'``, ``y_g''`` if it takes them) and gives ``u`` (with ``u_hat``, ``e_i``,
   ``chi_i`` on recorded steps) and ``saturated``;
2. the plant gets ``u``; the step's ``y_g``, ``y`` and flag go to the metrics and, on a
   recorded step (every ``m``-th and the last), a row (with ``F_p``) to the recorder;
3. the plant, then the regulator, advance by ``dt``; the plant's ``y`` (all its state
   outputs before a recorded step) is read.

With ``jacobi`` the regulator's inputs are set after step 2, for the next point. A status
above fmi2Warning ends the run at that step with a message naming the call.

``steploop.c`` runs these steps for a block of :data:`BLOCK` points through the
function pointers fmpy loaded; Python evaluates the task and the noise for the block
first, and after it hands the recorded block to the recorder, reports the progress and
checks for a stop signal (which the C loop also reads at every step).
"""

from __future__ import annotations

import ctypes
from enum import IntEnum
from typing import Any, NamedTuple, Protocol

import numpy as np

from cosim import stopping
from cosim.config import RunConfig
from cosim.fmi.instance import FmuInstance
from cosim.master.native import library
from cosim.noise import MeasurementNoise
from cosim.outcome import RunStatus
from cosim.progress import Progress
from cosim.results import SIGNALS

__all__ = ["BLOCK", "Recorder", "Stop", "Wiring", "run_loop", "wire"]

BLOCK = 10_000  # steps per block: per CSV flush, per progress report
_COLUMN = {name: i for i, name in enumerate(SIGNALS)}  # a result row's column of each signal


class Recorder(Protocol):
    """Where the blocks go (``cosim.master.run``'s recorder: CSV, metrics, kept rows)."""

    def flush(self, rows: np.ndarray, y_g: np.ndarray, y: np.ndarray,
              sat: np.ndarray, u: np.ndarray) -> None: ...


class Stop(NamedTuple):
    """How the loop ended: steps taken, status, reason ("" when completed)."""

    steps: int
    status: RunStatus
    reason: str


class Wiring(NamedTuple):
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
    reg_cols: list[int]  # columns of the regulator's Real outputs in a row
    pl_cols: list[int]  # columns of the plant's state outputs in a row


def wire(reg: FmuInstance, pl: FmuInstance, reg_opt: list[str], pl_opt: list[str]) -> Wiring:
    """Look every wired variable up by name (``*_opt``: the optional ports each FMU has)
    and allocate its buffer."""
    c_double, c_uint, c_int = ctypes.c_double, ctypes.c_uint, ctypes.c_int

    def vrs(fmu, names):
        return (c_uint * len(names))(*[fmu.vr(x) for x in names])

    def optional(fmu, name, present, ctype):
        return (vrs(fmu, [name]) if present else None), (ctype * 1)()

    reg_in_names = ["y_g", "y"] + [x for x in ("v", "y_g_dot", "y_g_ddot") if x in reg_opt]
    i_v, i_rate, i_acc = (reg_in_names.index(x) if x in reg_in_names else None
                          for x in ("v", "y_g_dot", "y_g_ddot"))
    reg_real = ["u"] + [x for x in ("u_hat", "e_i", "chi_i") if x in reg_opt]
    pl_state = ["y"] + [x for x in ("v", "F_c") if x in pl_opt]  # y, v first: see pl_y_vr
    return Wiring(
        vrs(reg, reg_in_names), (c_double * len(reg_in_names))(), i_v, i_rate, i_acc,
        vrs(reg, reg_real), (c_double * len(reg_real))(), vrs(reg, ["u"]),
        *optional(reg, "saturated", "saturated" in reg_opt, c_int),
        vrs(pl, ["u"]), (c_double * 1)(),
        vrs(pl, pl_state), (c_double * len(pl_state))(),
        vrs(pl, ["y", "v"] if i_v is not None else ["y"]),
        *optional(pl, "F_p", "F_p" in pl_opt, c_double),
        *optional(pl, "tether_overload", "tether_overload" in pl_opt, c_int),
        [_COLUMN[x] for x in reg_real], [_COLUMN[x] for x in pl_state])


# The C structures of steploop.c, field for field.
_P, _D, _L = ctypes.c_void_p, ctypes.c_double, ctypes.c_long


class _Spec(ctypes.Structure):
    _fields_ = [(name, _P) for name in ("rc", "pc", "r_set", "p_set", "r_get", "p_get",
                                         "r_getb", "p_getb", "r_step", "p_step", "reg_in",
                                         "reg_in_val")] + \
        [(name, _L) for name in ("n_in", "i_v", "i_rate", "i_acc")] + \
        [(name, _P) for name in ("reg_out", "reg_u_vr", "reg_out_val")] + [("n_reg", _L)] + \
        [(name, _P) for name in ("sat_vr", "sat_val", "pl_in", "pl_in_val", "pl_state_vr",
                                 "pl_y_vr", "pl_state_val")] + \
        [(name, _L) for name in ("n_pl", "n_pl_y")] + \
        [(name, _P) for name in ("fp_vr", "fp_val", "ovl_vr", "ovl_val", "reg_cols",
                                 "pl_cols")] + \
        [(name, _L) for name in ("n_cols", "c_time", "c_yg", "c_sat", "c_fp", "c_ym")] + \
        [("t0", _D), ("dt", _D)] + [(name, _L) for name in ("n", "m", "jacobi")] + \
        [("stop", _P)]


class _Block(ctypes.Structure):
    _fields_ = [("k0", _L), ("k_end", _L)] + \
        [(name, _P) for name in ("y_g", "noise", "rate", "acc", "rows", "step_yg", "step_y",
                                 "step_sat", "step_u")] + \
        [(name, _L) for name in ("k", "i", "j", "failed", "status")]


class _Failure(IntEnum):
    """``Block.failed``: which call ended the block (steploop.c's enum)."""

    (NONE, R_SET, R_GET, R_GETB, P_SET, P_GET_FP, P_STEP, P_OVERLOAD, R_STEP, P_GET, STOPPED,
     P_GET_0, R_SET_0) = range(13)


def _address(buffer) -> int | None:
    if buffer is None:
        return None
    return buffer.ctypes.data if isinstance(buffer, np.ndarray) else ctypes.addressof(buffer)


def _spec(reg: FmuInstance, pl: FmuInstance, w: Wiring, config: RunConfig,
          keep: list) -> _Spec:
    """The C loop's view of the run; ``keep`` holds what it points into."""
    r_set, r_get, r_getb, r_step, rc = reg.raw
    p_set, p_get, p_getb, p_step, pc = pl.raw
    reg_cols, pl_cols = (np.array(c, dtype=np.int_) for c in (w.reg_cols, w.pl_cols))
    keep += [reg_cols, pl_cols]

    def fn(pointer):
        return ctypes.cast(pointer, ctypes.c_void_p).value

    none = -1
    return _Spec(
        rc, pc, fn(r_set), fn(p_set), fn(r_get), fn(p_get), fn(r_getb), fn(p_getb),
        fn(r_step), fn(p_step), _address(w.reg_in), _address(w.reg_in_val),
        len(w.reg_in), *(none if i is None else i for i in (w.i_v, w.i_rate, w.i_acc)),
        _address(w.reg_out), _address(w.reg_u_vr), _address(w.reg_out_val), len(w.reg_out),
        _address(w.sat_vr), _address(w.sat_val), _address(w.pl_in), _address(w.pl_in_val),
        _address(w.pl_state_vr), _address(w.pl_y_vr), _address(w.pl_state_val),
        len(w.pl_state_vr), len(w.pl_y_vr), _address(w.fp_vr), _address(w.fp_val),
        _address(w.ovl_vr), _address(w.ovl_val), _address(reg_cols), _address(pl_cols),
        len(SIGNALS), *(_COLUMN[x] for x in ("time", "y_g", "saturated", "F_p", "y_m")),
        config.t0, config.dt, config.steps, config.decimation,
        int(config.coupling == "jacobi"), ctypes.addressof(stopping.flag()))


def _failure(failure: _Failure, block: _Block, t: float, dt: float) -> tuple[str, str, str]:
    """(which FMU, what, why) of a failed call at time t (of its step)."""
    what, fmu = {
        _Failure.P_GET_0: ("fmi2GetReal", "plant"), _Failure.R_SET_0: ("fmi2SetReal", "regulator"),
        _Failure.R_SET: (f"fmi2SetReal at t = {t:.6g} s", "regulator"),
        _Failure.R_GET: (f"fmi2GetReal at t = {t:.6g} s", "regulator"),
        _Failure.R_GETB: (f"fmi2GetBoolean at t = {t:.6g} s", "regulator"),
        _Failure.P_SET: (f"fmi2SetReal at t = {t:.6g} s", "plant"),
        _Failure.P_GET_FP: (f"fmi2GetReal at t = {t:.6g} s", "plant"),
        _Failure.P_STEP: (f"fmi2DoStep at t = {t:.6g} s", "plant"),
        _Failure.P_OVERLOAD: (f"fmi2DoStep at t = {t:.6g} s", "plant"),
        _Failure.R_STEP: (f"fmi2DoStep at t = {t:.6g} s", "regulator"),
        _Failure.P_GET: (f"fmi2GetReal at t = {t + dt:.6g} s", "plant"),
    }[failure]
    if failure is _Failure.P_OVERLOAD:
        why = "tether overload"
    elif failure in (_Failure.P_STEP, _Failure.R_STEP):
        why = f"status {block.status}"
    else:
        why = "status error"
    return fmu, what, why


def run_loop(reg: FmuInstance, pl: FmuInstance, w: Wiring, config: RunConfig, rec: Recorder,
             progress: Progress | None) -> Stop:
    """Step both FMUs over the whole run, handing every block to ``rec.flush``."""
    run_block = library().run_block
    keep: list = []
    spec = _spec(reg, pl, w, config, keep)
    task = config.task.function()
    rates = config.task.derivatives()
    noise = MeasurementNoise(config.noise_std, config.noise_seed).sample if config.noise_std else None
    t0, dt, n, m = config.t0, config.dt, config.steps, config.decimation
    rows = np.full((BLOCK // m + 2, len(SIGNALS)), np.nan)
    step_yg, step_y, step_sat, step_u = (np.empty(BLOCK), np.empty(BLOCK), np.zeros(BLOCK),
                                         np.empty(BLOCK))
    needs_rates = w.i_rate is not None or w.i_acc is not None
    if progress is not None:
        progress(0)
    k = 0
    try:
        while True:
            k_end = min(k + BLOCK, n + 1)
            times = (t0 + np.arange(k, k_end) * dt).tolist()  # t0 + k dt, as in C
            y_g = np.array([task(t) for t in times])
            inputs = [y_g, np.array([noise(j) for j in range(k, k_end)]) if noise else None]
            if needs_rates:
                inputs += list(np.array([rates(t) for t in times]).T.copy())
            else:
                inputs += [None, None]
            block = _Block(k, k_end, *(_address(a) for a in inputs), _address(rows),
                           _address(step_yg), _address(step_y), _address(step_sat),
                           _address(step_u))
            run_block(ctypes.byref(spec), ctypes.byref(block))
            k = block.k
            rec.flush(rows[:block.j], step_yg[:block.i], step_y[:block.i], step_sat[:block.i],
                      step_u[:block.i])
            failure = _Failure(block.failed)
            if failure is _Failure.STOPPED:
                return Stop(k, RunStatus.INTERRUPTED,
                            f"interrupted by {stopping.signal_name(stopping.received())}")
            if failure is not _Failure.NONE:
                fmu, what, why = _failure(failure, block, t0 + k * dt, dt)
                return Stop(k, RunStatus.FAILED,
                            (reg if fmu == "regulator" else pl).failure(what, why))
            if k_end == n + 1:
                return Stop(n, RunStatus.COMPLETED, "")
            if progress is not None:
                progress(k)  # steps done
    finally:
        if progress is not None:
            progress.finish(min(k, n))
