"""Speed benchmark: the step experiment through five drivers, interleaved, in one process.

1. ``plain``: the plain models in a Python loop, no FMI (:func:`cosim.plainloop.run_plain`);
2. ``floor-min``: the two FMUs through raw ctypes function pointers from a Python loop,
   with preallocated arrays and nothing else: set, step, get for each FMU (6 calls a step);
   ``floor-master``: the master's own C loop (:mod:`cosim.master.loop`), exactly the FMI
   calls it makes and its recording into the block buffers, the task evaluated per block,
   but nothing done with the blocks (no CSV, no metrics);
3. ``master``: :func:`cosim.master.run_cosimulation` as ``python -m cosim run`` runs it,
   every signal of every step recorded and streamed to CSV; ``master-10ms`` the same
   with one sample kept every 10 ms (``--output-interval 0.01``);
4. ``ecospy`` and 5. ``libcosimpy``: those masters driven as their users drive them:
   the SSP (``RovDepthControl.ssp``: Task.fmu, Regulator.fmu, RovPlant.fmu, the
   ``paper`` parameter set) loaded and run to the end by one call (``step(n)`` in
   both), no Python per step; ``ecospy-py`` and ``libcosimpy-py`` the two FMUs
   alone, the task fed to the regulator from Python at every step (libcosim logging at
   warnings);
6. ``cli-run``: ``python -m cosim run --scenario step --no-plot`` in a fresh process,
   process start to files written, as a user waits for it.

Each repetition runs every driver once, in turn, so that the machine's drift affects all
alike; the report gives the median microseconds per step and ratios within the run.
Setup (extraction, instantiation, the tether table) is outside the timed part, except
for ``master``, which is timed whole as a call, and ``cli-run``, timed whole as a process.

Then the cost of each FMI call the hot loop makes, alone (``us_per_call_median``), and
each repetition also measures a run's fixed cost in fresh processes
(:mod:`cosim.study.startup`): ``cold`` with no tether cache, ``cached`` with the default
table in the cache, ``new-tether`` a tether parameter set not seen before.
"""

from __future__ import annotations

import ctypes
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

from cosim import stopping
from cosim.config import RunConfig
from cosim.fmi.build import SSP_NAME
from cosim.fmi.instance import TEMP_PREFIX, FmuInstance
from cosim.master import check_run, run_cosimulation
from cosim.master.loop import run_loop, wire
from cosim.outcome import RunStatus
from cosim.plainloop import run_plain
from cosim.study import startup
from paramspec import RovError
from task.signals import Task

__all__ = ["DRIVERS", "DriverError", "run_benchmark"]

DRIVERS = ("plain", "floor-min", "floor-master", "master", "master-10ms", "ecospy",
           "libcosimpy", "ecospy-py", "libcosimpy-py", "cli-run")


class DriverError(RovError, RuntimeError):
    """A driver cannot run here (its package is missing or cannot load its library), or
    its run failed."""


@contextmanager
def _raw_pair(reg_path: Path, plant_path: Path) -> Iterator[tuple[FmuInstance, FmuInstance]]:
    """Both FMUs instantiated; both closed on exit, also when the second fails to load."""
    with ExitStack() as stack:
        reg = stack.enter_context(FmuInstance(reg_path, "regulator"))
        pl = stack.enter_context(FmuInstance(plant_path, "plant"))
        reg.instantiate(0.0, {})
        pl.instantiate(0.0, {})
        yield reg, pl


def _value_references(fmu: FmuInstance, names: list[str]):
    """A ctypes array of the value references of ``names`` in ``fmu``."""
    return (ctypes.c_uint * len(names))(*[fmu.vr(x) for x in names])


class _Discard:
    """A recorder that drops the blocks."""

    def flush(self, rows, y_g, y, sat, u) -> None:
        pass


def _floor_master(reg_path: Path, plant_path: Path, n: int) -> float:
    cfg = RunConfig(task=Task.paper("step"), duration=n * 0.001)
    plan = check_run(reg_path, plant_path, cfg)
    with _raw_pair(reg_path, plant_path) as (reg, pl):
        w = wire(reg, pl, plan.regulator_optional, plan.plant_optional)
        t0 = time.perf_counter()
        stop = run_loop(reg, pl, w, cfg, _Discard(), None)
        wall = time.perf_counter() - t0
    if stop.status is not RunStatus.COMPLETED:
        raise DriverError(f"the floor run failed: {stop.reason}")
    return wall


def _floor(reg_path: Path, plant_path: Path, n: int, y_g: list[float]) -> float:
    """Raw ctypes loop: set, get, step of each FMU."""
    c_double = ctypes.c_double
    with _raw_pair(reg_path, plant_path) as (reg, pl):
        vr = _value_references
        r_in, r_out, p_in, p_out = vr(reg, ["y_g", "y"]), vr(reg, ["u"]), vr(pl, ["u"]), vr(pl, ["y"])
        in2, out_r, out_p, u1 = (c_double * 2)(), (c_double * 1)(), (c_double * 1)(), (c_double * 1)()
        rs, rg, _, rd, rc = reg.raw
        ps, pg, _, pd, pc = pl.raw
        pg(pc, p_out, 1, out_p)
        t0 = time.perf_counter()
        for k in range(n):
            t = k * 0.001
            in2[0] = y_g[k]
            in2[1] = out_p[0]
            rs(rc, r_in, 2, in2)
            rg(rc, r_out, 1, out_r)
            u1[0] = out_r[0]
            ps(pc, p_in, 1, u1)
            pd(pc, t, 0.001, 1)
            rd(rc, t, 0.001, 1)
            pg(pc, p_out, 1, out_p)
        return time.perf_counter() - t0


def _call_costs(reg_path: Path, plant_path: Path, n: int) -> dict[str, float]:
    """Microseconds per call of each FMI function the master's hot loop makes, through
    the raw ctypes pointers (what the loop itself pays), with the arguments it passes:
    ``n`` calls each, less the same loop with no call. ``doStep`` advances 1 ms."""
    c_double, c_int = ctypes.c_double, ctypes.c_int
    with _raw_pair(reg_path, plant_path) as (reg, pl):
        vr = _value_references
        r_in, r_out = vr(reg, ["y_g", "y"]), vr(reg, ["u", "u_hat", "e_i", "chi_i"])
        r_sat, p_in, p_out = vr(reg, ["saturated"]), vr(pl, ["u"]), vr(pl, ["y", "v", "F_c"])
        in2, out4, out3 = (c_double * 2)(-10.0, -10.0), (c_double * 4)(), (c_double * 3)()
        u1, sat = (c_double * 1)(0.0), (c_int * 1)()
        rs, rg, rb, rd, rc = reg.raw
        ps, pg, _, pd, pc = pl.raw
        calls = {
            # The least a call from Python costs: ctypes, and the shim's instance check.
            "regulator fmi2GetReal (0)": lambda: rg(rc, r_out, 0, out4),
            "regulator fmi2SetReal (2)": lambda: rs(rc, r_in, 2, in2),
            "regulator fmi2GetReal (4)": lambda: rg(rc, r_out, 4, out4),
            "regulator fmi2GetBoolean (1)": lambda: rb(rc, r_sat, 1, sat),
            "regulator fmi2DoStep": lambda: rd(rc, next(clock) * 0.001, 0.001, 1),
            "plant fmi2SetReal (1)": lambda: ps(pc, p_in, 1, u1),
            "plant fmi2GetReal (3)": lambda: pg(pc, p_out, 3, out3),
            "plant fmi2DoStep": lambda: pd(pc, next(clock) * 0.001, 0.001, 1),
        }
        costs = {}
        for name, call in calls.items():
            if name.endswith("fmi2DoStep"):
                clock = iter(range(10**9))  # each FMU's own time runs from 0
            if call() != 0:  # a call that fails would time its error path
                raise DriverError(f"{name} did not return fmi2OK")
            t0 = time.perf_counter()
            for _ in range(n):
                call()
            costs[name] = time.perf_counter() - t0
        nothing = lambda: None  # noqa: E731
        t0 = time.perf_counter()
        for _ in range(n):
            nothing()
        empty = time.perf_counter() - t0
    return {k: (v - empty) / n * 1e6 for k, v in costs.items()}


def _master(reg_path: Path, plant_path: Path, n: int, out_dir: Path,
            output_interval: float | None = None) -> float:
    cfg = RunConfig(task=Task.paper("step"), duration=n * 0.001, output_interval=output_interval)
    t0 = time.perf_counter()
    res = run_cosimulation(reg_path, plant_path, cfg, csv_path=out_dir / "bench.csv",
                           progress=False)
    wall = time.perf_counter() - t0
    if not res.completed:
        raise DriverError(f"the master's run failed: {res.info.stop_reason}")
    return wall


def _plain(n: int) -> float:
    t0 = time.perf_counter()
    run_plain(RunConfig(task=Task.paper("step"), duration=n * 0.001))
    return time.perf_counter() - t0


@contextmanager
def _tmpdir(folder: Path) -> Iterator[None]:
    """TMPDIR set to ``folder``: ecos unpacks an SSP into $TMPDIR/ecos_ssp_<uuid> and
    leaves it there."""
    old = os.environ.get("TMPDIR")
    os.environ["TMPDIR"] = str(folder)
    try:
        yield
    finally:
        if old is None:
            del os.environ["TMPDIR"]
        else:
            os.environ["TMPDIR"] = old


def _ecospy_ssp(ssp_path: Path, n: int, tmp: Path) -> float:
    from ecospy import EcosSimulation

    with _tmpdir(tmp):
        sim = EcosSimulation(step_size=0.001, ssp_path=str(ssp_path))
    try:
        sim.init(parameter_set="paper")
        t0 = time.perf_counter()
        sim.step(n)  # one call (step_until(100.0) stops a step short: its clock is summed)
        elapsed = time.perf_counter() - t0
        if abs(sim.get_time() - n * 0.001) > 1e-9:
            raise DriverError(f"ecospy stopped at {sim.get_time()} s, not {n * 0.001} s")
        return elapsed
    finally:
        sim.terminate()
        sim.free()


def _libcosimpy_ssp(ssp_path: Path, n: int) -> float:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_ssp_file(str(ssp_path), step_size=1_000_000)  # ns
    t0 = time.perf_counter()
    if not ex.step(n):
        raise DriverError("libcosimpy failed to run the SSP")
    return time.perf_counter() - t0


def _cli_run(fmu_dir: Path, n: int, out: Path) -> float:
    cmd = [sys.executable, "-m", "cosim", "run", "--scenario", "step", "--no-plot", "--quiet",
           "--duration", f"{n * 0.001:.12g}", "--fmu-dir", str(fmu_dir), "--out", str(out)]
    # As in startup.measure: the child's temporary folders inside one of ours, the child
    # killed with this process.
    with tempfile.TemporaryDirectory(prefix=f"{TEMP_PREFIX}{os.getpid()}_cli_run_") as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True,
                              env=os.environ | {"TMPDIR": tmp},
                              preexec_fn=stopping.die_with_parent)
        elapsed = time.perf_counter() - t0
    shutil.rmtree(out, ignore_errors=True)
    if proc.returncode != 0:
        raise DriverError(f"python -m cosim run failed: {proc.stderr.strip()}")
    return elapsed


def _ecospy(reg_path: Path, plant_path: Path, n: int, y_g: list[float]) -> float:
    from ecospy import EcosSimulation, EcosSimulationStructure

    with EcosSimulationStructure() as ss:
        ss.add_model("regulator", str(reg_path))
        ss.add_model("plant", str(plant_path))
        ss.make_real_connection("plant::y", "regulator::y")
        ss.make_real_connection("regulator::u", "plant::u")
        sim = EcosSimulation(structure=ss, step_size=0.001)
    try:
        sim.init()
        t0 = time.perf_counter()
        for k in range(n):
            sim.set_real("regulator::y_g", y_g[k])
            sim.step(1)
        return time.perf_counter() - t0
    finally:
        sim.terminate()
        sim.free()


def _libcosimpy(reg_path: Path, plant_path: Path, n: int, y_g: list[float]) -> float:
    from fmpy import read_model_description
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    rv = {v.name: v.valueReference for v in read_model_description(str(reg_path)).modelVariables}
    pv = {v.name: v.valueReference for v in read_model_description(str(plant_path)).modelVariables}
    ex = CosimExecution.from_step_size(step_size=1_000_000)  # ns
    reg = ex.add_local_slave(CosimLocalSlave(fmu_path=str(reg_path), instance_name="regulator"))
    pl = ex.add_local_slave(CosimLocalSlave(fmu_path=str(plant_path), instance_name="plant"))
    ex.connect_real_variables(pl, pv["y"], reg, rv["y"])
    ex.connect_real_variables(reg, rv["u"], pl, pv["u"])
    manipulator = CosimManipulator.create_override()
    ex.add_manipulator(manipulator)
    yg_vr = [rv["y_g"]]
    t0 = time.perf_counter()
    for k in range(n):
        manipulator.slave_real_values(reg, yg_vr, [y_g[k]])
        ex.step(1)
    return time.perf_counter() - t0


def run_benchmark(reg_path: Path, plant_path: Path, *, steps: int = 100_000, repeats: int = 3,
                  drivers: tuple[str, ...] = DRIVERS,
                  report: Callable[[str], None] | None = None) -> dict:
    """Time every driver ``repeats`` times, interleaved; return the report as a dict.

    The SSP and Task.fmu (for ``ecospy``, ``libcosimpy``) and the folder ``cli-run``
    runs on are those beside ``reg_path`` (``python -m cosim build`` writes them there).
    """
    ssp = reg_path.parent / SSP_NAME
    task = Task.paper("step")
    y_g = [task.value(k * 0.001) for k in range(steps + 1)]
    runs: dict[str, list[float]] = {d: [] for d in drivers}
    starts: dict[str, list[dict]] = {"cold": [], "cached": [], "new-tether": []}
    with tempfile.TemporaryDirectory(prefix="cosim_bench_") as tmp:
        cache = str(Path(tmp) / "tether-cache")
        starts_of = {
            "cold": lambda r: startup.measure(reg_path, plant_path, ""),
            "cached": lambda r: startup.measure(reg_path, plant_path, cache),
            "new-tether": lambda r: startup.measure(reg_path, plant_path, cache,
                                                    plant_parameters={"L_c": 60.0 + r}),
        }
        starts_of["cached"](0)  # fills the cache with the default table
        jobs = {
            "plain": lambda: _plain(steps),
            "floor-min": lambda: _floor(reg_path, plant_path, steps, y_g),
            "floor-master": lambda: _floor_master(reg_path, plant_path, steps),
            "master": lambda: _master(reg_path, plant_path, steps, Path(tmp)),
            "master-10ms": lambda: _master(reg_path, plant_path, steps, Path(tmp), 0.01),
            "ecospy": lambda: _ecospy_ssp(ssp, steps, Path(tmp)),
            "libcosimpy": lambda: _libcosimpy_ssp(ssp, steps),
            "ecospy-py": lambda: _ecospy(reg_path, plant_path, steps, y_g),
            "libcosimpy-py": lambda: _libcosimpy(reg_path, plant_path, steps, y_g),
            "cli-run": lambda: _cli_run(reg_path.parent, steps, Path(tmp) / "cli-run"),
        }
        jobs["plain"]()  # warm-up: imports and the tether table of this process
        for r in range(repeats):
            for d in drivers:
                # The drivers run their FMUs with the signals live: one may land in an
                # FMU's Python code and fail its call.
                try:
                    with stopping.interruption_of(RovError):
                        runs[d].append(jobs[d]())
                except (ImportError, OSError) as exc:
                    raise DriverError(f"driver {d} cannot run here: {exc}; leave it out with "
                                      "--drivers") from None
                if report is not None:
                    us_step = runs[d][-1] / steps * 1e6
                    report(f"  repetition {r + 1}/{repeats}: {d:<13} {us_step:8.2f} us/step")
            for kind, job in starts_of.items():
                try:
                    with stopping.interruption_of(RovError):
                        starts[kind].append(job(r))
                except startup.StartupError as exc:
                    raise DriverError(str(exc)) from None
                if report is not None:
                    report(f"  repetition {r + 1}/{repeats}: start-up {kind:<10} "
                           f"{starts[kind][-1]['fixed']:6.3f} s")
        calls = [_call_costs(reg_path, plant_path, min(steps, 20_000)) for _ in range(repeats)]
    us = {d: statistics.median(v) / steps * 1e6 for d, v in runs.items()}
    call_us = {k: statistics.median(c[k] for c in calls) for k in calls[0]}
    startup_s = {kind: {ph: statistics.median(m[ph] for m in v) for ph in startup.PHASES}
                 for kind, v in starts.items()}
    ratios = {}
    for a, b in (("master", "floor-master"), ("master", "floor-min"), ("master-10ms", "floor-min"),
                 ("master", "plain"), ("master", "ecospy"), ("master", "libcosimpy"),
                 ("cli-run", "ecospy"), ("cli-run", "libcosimpy")):
        if a in us and b in us:
            ratios[f"{a}/{b}"] = us[a] / us[b]
    return {
        "steps": steps,
        "repeats": repeats,
        "us_per_step_median": us,
        "ratios": ratios,
        "startup_s": startup_s,
        "us_per_call_median": call_us,
        "real_time_factor_master": 1e3 / us["master"] if "master" in us else None,
        "wall_100s_master_s": us["master"] * 1e-1 if "master" in us else None,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "machine": {"python": platform.python_version(), "processor": platform.processor(),
                    "cores": os.cpu_count()},
        "all_runs_s": runs,
    }
