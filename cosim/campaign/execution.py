"""Running a campaign's runs on Dask: a local ``dask.distributed`` cluster (one
single-threaded worker process per core) or a running one (``--scheduler``).

Each run is a full FMU co-simulation through :func:`cosim.master.run_cosimulation`. The
FMUs travel as bytes, scattered to every worker once; a worker writes each to its own
folder once (by content hash) and keeps the instances between runs in an
:class:`~cosim.fmi.instance.InstancePool` (``fmi2Reset`` instead of a new extraction).
One Dask task runs every regulator of one sample in turn: they share the sample's
plant, so the worker builds its tether table (seconds, for a new tether length or
current) once, not once per regulator.
A run the FMU refuses or that fails part-way is a failed row, never the end of the
campaign; a run whose worker dies is retried once on another worker (the scheduler's
``allowed-failures = 1``), then recorded as failed.
"""

from __future__ import annotations

import atexit
import hashlib
import logging
import math
import os
import shutil
import socket
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

from cosim.campaign.spec import CampaignSpec, content_hash
from cosim.config import RunConfig
from cosim.errors import ConfigError

__all__ = ["FmuBlob", "RunTask", "execute", "execute_group", "local_client", "make_tasks",
           "run_config", "run_tasks"]


@dataclass(frozen=True)
class FmuBlob:
    """An FMU's bytes, as they travel to the workers."""

    name: str
    data: bytes

    @property
    def digest(self) -> str:
        """SHA-256 of the bytes (the worker's file name)."""
        return hashlib.sha256(self.data).hexdigest()

    @classmethod
    def read(cls, path: Path) -> FmuBlob:
        """The FMU file at ``path``."""
        return cls(Path(path).name, Path(path).read_bytes())


@dataclass(frozen=True)
class RunTask:
    """One run of a campaign: a sample, a scenario and a regulator.

    Attributes
    ----------
    run_id : str
        Content hash of everything that decides the run (the FMUs' GUIDs included).
    sample_index : int
        Index of the sample in the design.
    scenario, controller : str
        Names in :data:`cosim.study.scenarios.SCENARIOS` and :data:`cosim.regulators.REGULATORS`.
    values : dict
        ``FMU.NAME`` -> value of every varied and derived parameter.
    duration, dt : float
        Simulated time and communication step (s).
    gains : str
        How the LFM law's gains are chosen (:mod:`cosim.gains`).
    plant_preset : str or None
        The preset the scenario starts from (None: its own).
    """

    run_id: str
    sample_index: int
    scenario: str
    controller: str
    values: dict[str, float]
    duration: float
    dt: float
    gains: str = "criterion"
    plant_preset: str | None = None


def make_tasks(spec: CampaignSpec, samples: list[dict[str, float]],
               guids: dict[str, str]) -> list[RunTask]:
    """Every run: scenarios x samples x controllers, the controllers of one sample
    together (a paired comparison: each regulator sees the same parameters)."""
    tasks = []
    for scenario in spec.scenarios:
        for i, values in enumerate(samples):
            for controller in spec.controllers:
                key = {"scenario": scenario, "controller": controller, "values": values,
                       "duration": spec.duration, "dt": spec.dt, "fmus": guids,
                       "gains": spec.gains, "plant_preset": spec.plant_preset}
                run_id = content_hash(key, 20)
                tasks.append(RunTask(run_id, i, scenario, controller, values, spec.duration,
                                     spec.dt, spec.gains, spec.plant_preset))
    return tasks


def run_config(task: RunTask) -> RunConfig:
    """The master's configuration of ``task``: its scenario on its preset, its regulator's
    defining parameters and gains (chosen for the nominal plant), and the sampled values
    on top."""
    from cosim.study.scenarios import SCENARIOS

    by_fmu: dict[str, dict[str, float]] = {"plant": {}, "regulator": {}, "run": {}}
    for target, value in task.values.items():
        fmu, _, name = target.partition(".")
        by_fmu[fmu][name] = value
    planned = SCENARIOS[task.scenario].run(
        task.controller, gains=task.gains, preset=task.plant_preset,
        regulator_overrides=by_fmu["regulator"], duration=task.duration, dt=task.dt)
    config = replace(planned.config,
                     plant_parameters=planned.config.plant_parameters | by_fmu["plant"])
    if "zeta" in by_fmu["run"] and planned.gains is not None:  # h from criterion (14)
        k = float(config.regulator_parameters["k"])
        h = 2.0 * by_fmu["run"]["zeta"] * math.sqrt(k / planned.gains.tuning.alpha2_min)
        config = replace(config, regulator_parameters=config.regulator_parameters | {"h": h})
    if "noise_std" in by_fmu["run"]:
        config = replace(config, noise_std=by_fmu["run"]["noise_std"])
    return config


# -- on the worker -------------------------------------------------------------------------

_STATE: dict[str, Any] = {}


def _worker_state() -> tuple[Path, Any]:
    """This process's FMU folder and instance pool, made once, removed at its exit."""
    if "dir" not in _STATE:
        from cosim.fmi.instance import InstancePool

        # cosim_<pid>_ like the master's folders: removed by the next run if we are killed.
        folder = Path(tempfile.mkdtemp(prefix=f"cosim_{os.getpid()}_campaign_"))
        pool = InstancePool()
        _STATE.update(dir=folder, pool=pool)

        def cleanup() -> None:
            pool.close()
            shutil.rmtree(folder, ignore_errors=True)
        atexit.register(cleanup)
    return _STATE["dir"], _STATE["pool"]


def _local_file(folder: Path, blob: FmuBlob) -> Path:
    path = folder / blob.digest / blob.name
    if not path.is_file():
        path.parent.mkdir(exist_ok=True)
        tmp = path.with_suffix(".part")
        tmp.write_bytes(blob.data)
        tmp.rename(path)
    return path


def execute_group(tasks: list[RunTask], regulators: dict[str, FmuBlob],
                  plant: FmuBlob) -> list[dict[str, Any]]:
    """Run ``tasks`` (one sample's regulators) here, in turn; their rows."""
    from cosim.regulators import REGULATORS

    return [execute(t, regulators[REGULATORS[t.controller].fmu], plant) for t in tasks]


def _row(task: RunTask, status: str, error: str | None, **more: Any) -> dict[str, Any]:
    """A run's row: its identity and parameters, its outcome, ``more`` (metrics, times)."""
    return {"run_id": task.run_id, "sample_index": task.sample_index,
            "scenario": task.scenario, "controller": task.controller, **task.values,
            "status": status, "error": error, **more,
            "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S")}


def execute(task: RunTask, regulator: FmuBlob, plant: FmuBlob) -> dict[str, Any]:
    """Run ``task`` here and return its row (see :mod:`cosim.campaign.store`)."""
    from cosim.master import run_cosimulation
    from paramspec import RovError

    t0 = time.perf_counter()
    folder, pool = _worker_state()
    host = socket.gethostname()
    try:
        result = run_cosimulation(_local_file(folder, regulator), _local_file(folder, plant),
                                  run_config(task), keep_rows=0, pool=pool)
    except RovError as exc:  # refused before the first step (a parameter out of range)
        return _row(task, "failed", str(exc), host=host, wall_time_s=time.perf_counter() - t0)
    m = result.metrics.as_dict()
    m.pop("wall_time_s", None)
    m.pop("error_window", None)
    ends = m.get("segment_end_errors_m") or []
    m["max_segment_end_error_m"] = max((abs(e) for e in ends), default=None)
    m["energy_J"] = result.info.energy_J
    completed = result.completed
    return _row(task, "completed" if completed else "failed",
                None if completed else result.info.stop_reason, **m, host=host,
                wall_time_s=time.perf_counter() - t0)


class _DieWithParent(WorkerPlugin):
    """Worker plugin: the local cluster's workers die with the campaign's process,
    however it ends (PR_SET_PDEATHSIG), so none outlives it after a SIGKILL."""

    name = "cosim-die-with-parent"

    def setup(self, worker) -> None:
        from cosim.stopping import die_with_parent

        die_with_parent()


# -- on the client -------------------------------------------------------------------------

def connect(address: str, timeout_s: float = 20.0):
    """A client of the scheduler at ``address`` (``tcp://host:port`` or ``host:port``),
    or ConfigError within ``timeout_s`` (s) saying why not.

    Dask's client does not bound everything by its timeout: a server that sends nothing
    first (an HTTP server waits for a request) held it for minutes, and some bytes that
    are not Dask's handshake for ever. Dask's own handshake is tried first, under an
    asyncio deadline that cancels it.
    """
    import asyncio

    from dask.distributed import Client
    from distributed.comm import connect

    scheme, sep, location = address.partition("://")
    if not sep:
        scheme, location = "tcp", address
    if scheme != "tcp":
        raise ConfigError(f"--scheduler {address}: only tcp:// is supported (a scheduler started "
                          f"with `dask scheduler`); {scheme}:// needs a security configuration "
                          "that this command does not take")
    target = f"tcp://{location}"
    deadline = time.monotonic() + timeout_s
    why = f"--scheduler {address}: no Dask scheduler answered within {timeout_s:g} s"

    async def handshake() -> None:
        comm = await connect(target, timeout=timeout_s)
        await comm.close()

    try:
        asyncio.run(asyncio.wait_for(handshake(), timeout_s))
        return Client(target, timeout=f"{max(deadline - time.monotonic(), 1.0):.3g}s")
    except TimeoutError:
        raise ConfigError(f"{why} (no handshake: another kind of server, or none)") from None
    except Exception as exc:  # Dask's failures have many types (OSError, MemoryError...)
        raise ConfigError(f"{why} ({type(exc).__name__}: {exc})") from None


@contextmanager
def local_client(workers: int) -> Iterator[Any]:
    """A client of a cluster of ``workers`` processes on this machine, closed on exit:
    loopback only, its scratch space in a temporary folder of this process, each worker
    ending with this process, and no statistical profiler in the workers (it samples the
    running task's stack every 10 ms and keeps the last 1000 seconds of samples: measured,
    a worker grew by 25 kB a run over 500 runs with it, 3.3 kB without)."""
    import dask
    from dask.distributed import Client, LocalCluster

    with ExitStack() as stack:
        # cosim_<pid>_: a later run removes it if this process is killed.
        local = Path(stack.enter_context(tempfile.TemporaryDirectory(
            prefix=f"cosim_{os.getpid()}_dask_")))
        # The scheduler's scratch space too (else $TMPDIR/dask-scratch-space stays).
        stack.enter_context(dask.config.set({"temporary-directory": str(local),
                                             "distributed.worker.profile.enabled": False}))
        cluster = stack.enter_context(LocalCluster(
            # Loopback only; its HTTP server on a free port (8787 may be taken).
            n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            silence_logs=logging.ERROR, local_directory=str(local)))
        client = stack.enter_context(Client(cluster))
        client.register_plugin(_DieWithParent())
        yield client


def run_tasks(tasks: list[RunTask], regulator_blobs: dict[str, FmuBlob], plant: FmuBlob,
              on_result: Callable[[RunTask, dict[str, Any]], None], *,
              workers: int | None = None, client: Any = None,
              should_stop: Callable[[], bool] = lambda: False) -> dict[str, Any]:
    """Run ``tasks`` on Dask and hand each row to ``on_result`` as it arrives.

    ``regulator_blobs`` maps a controller's FMU name to its bytes; ``client`` is a
    client of a running scheduler (:func:`connect`), else a local cluster of
    ``workers`` processes is started. Returns what the execution measured: workers,
    wall time of the runs' part (s), rows, worker deaths.
    """
    import dask
    from dask.distributed import as_completed
    from distributed import KilledWorker

    info: dict[str, Any] = {"rows": 0, "killed": 0}
    with ExitStack() as stack:
        stack.enter_context(dask.config.set({"distributed.scheduler.allowed-failures": 1}))
        if client is None:
            client = stack.enter_context(local_client(workers or os.cpu_count() or 1))
        info["workers"] = len(client.scheduler_info().get("workers", {}))
        t0 = time.perf_counter()
        regs = client.scatter(regulator_blobs, broadcast=True)
        plant_f = client.scatter(plant, broadcast=True)
        groups: dict[tuple[str, int], list[RunTask]] = {}
        for task in tasks:
            groups.setdefault((task.scenario, task.sample_index), []).append(task)
        futures = {}
        for (scenario, index), group in groups.items():
            fut = client.submit(execute_group, group, regs, plant_f, pure=False,
                                key=f"sample-{scenario}-{index}-{group[0].run_id}")
            futures[fut] = group
        for fut in as_completed(futures):
            group = futures.pop(fut)
            try:
                rows = fut.result()
            except KilledWorker as exc:
                info["killed"] += 1
                rows = [_row(t, "failed", f"its worker died, twice ({exc})") for t in group]
            for task, row in zip(group, rows, strict=True):
                on_result(task, row)
                info["rows"] += 1
            if should_stop():
                client.cancel(list(futures))
                break
        info["wall_s"] = time.perf_counter() - t0
    return info

