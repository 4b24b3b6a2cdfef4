"""A run's fixed cost, measured in a fresh process: what a user waits for before step one.

``python -m cosim.study.startup REGULATOR PLANT [NAME=VALUE ...]`` checks the run, loads
the master's C loop, extracts both FMUs, instantiates and initializes them (the plant's
initialization builds or reads its tether table) with the plant parameters given, and
prints the seconds of
each phase as JSON. :func:`measure` runs it in a child process with the tether cache
off, warm, or pointing at a given folder, so that nothing of this process (modules
imported, tables built) is reused.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from paramspec import RovError

__all__ = ["PHASES", "StartupError", "measure"]

PHASES = ("imports", "check", "loop", "extract", "regulator", "plant", "fixed")


class StartupError(RovError, RuntimeError):
    """The measuring child process failed."""


def _phases(reg_path: Path, plant_path: Path, plant_parameters: dict[str, float]) -> dict:
    t0 = time.perf_counter()
    from cosim.config import RunConfig
    from cosim.fmi.instance import FmuInstance
    from cosim.master import check_run
    from cosim.master.native import library

    t1 = time.perf_counter()
    plan = check_run(reg_path, plant_path,
                     RunConfig(duration=0.001, plant_parameters=plant_parameters))
    t2 = time.perf_counter()
    library()  # the master's C loop: compiled when no cached copy (cold: cache off)
    t3 = time.perf_counter()
    with FmuInstance(reg_path, "regulator", plan.regulator_md) as reg, \
            FmuInstance(plant_path, "plant", plan.plant_md) as pl:
        t4 = time.perf_counter()
        reg.instantiate(0.0, plan.regulator_parameters)
        t5 = time.perf_counter()
        pl.instantiate(0.0, plan.plant_parameters)
        t6 = time.perf_counter()
    return dict(zip(PHASES, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5, t6 - t1),
                    strict=True))


def measure(reg_path: Path, plant_path: Path, cache: str, *,
            plant_parameters: dict[str, float] | None = None) -> dict:
    """Seconds of each phase in a child process whose tether cache is ``cache`` (a
    folder, or ``""`` for none); ``fixed`` is everything after the imports."""
    from cosim import stopping
    from cosim.fmi.instance import TEMP_PREFIX

    args = [f"{k}={v!r}" for k, v in (plant_parameters or {}).items()]
    # The child's temporary folders (its FMUs' extractions) inside one of ours, and the
    # child killed with this process: a stop here kills it before it can remove them.
    with tempfile.TemporaryDirectory(prefix=f"{TEMP_PREFIX}{os.getpid()}_startup_") as tmp:
        out = subprocess.run(
            [sys.executable, "-m", "cosim.study.startup", str(reg_path), str(plant_path),
             *args], env=os.environ | {"ROV_LFM_CACHE_DIR": cache, "TMPDIR": tmp},
            capture_output=True, text=True, timeout=300,
            cwd=Path(__file__).resolve().parents[2], preexec_fn=stopping.die_with_parent)
    if out.returncode != 0:
        raise StartupError(f"start-up measurement failed: {out.stderr.strip()[-500:]}")
    return json.loads(out.stdout)


if __name__ == "__main__":
    params = {k: float(v) for k, v in (a.split("=", 1) for a in sys.argv[3:])}
    print(json.dumps(_phases(Path(sys.argv[1]), Path(sys.argv[2]), params)))
