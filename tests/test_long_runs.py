"""Load: many runs in one process, and an hour of simulated time at 1 ms."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

#: The campaign worker's loop, in a process of its own: this test's worker has run other
#: tests (Dask clients, hundreds of FMUs, threads), whose allocator state moves RSS by a
#: megabyte either way over 50 runs (seen: +1.4 MB in each half once, -0.9 MB another
#: time), which is not what a campaign's worker, running runs only, does.
_MANY_RUNS = """
import json, sys
import numpy as np
from cosim.config import RunConfig
from cosim.master import run_cosimulation
from task.signals import Task

def rss_mb():
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) / 1024 for line in fh if line.startswith("VmRSS:"))

cfg = RunConfig(task=Task.paper("step"), duration=1.0)
first, rss, same = None, {}, True
for i in range(150):
    res = run_cosimulation(sys.argv[1], sys.argv[2], cfg, progress=False)
    assert res.completed
    if first is None:
        first = res.data.copy()
    same = same and np.array_equal(res.data, first)
    if i == 49:  # after warm-up: imports, tether table, allocator pools
        path, finders = list(sys.path), len(sys.path_importer_cache)
    if i in (49, 99, 149):
        rss[i] = rss_mb()
print(json.dumps({"rss": rss, "same": bool(same), "path": sys.path == path,
                  "finders": len(sys.path_importer_cache) == finders}))
"""


def test_150_runs_in_one_process_without_memory_growth(regulator_fmu, plant_fmu):
    """A worker of a campaign runs thousands of FMU instances in one process: each run
    must leave nothing behind, in Python's import state or in memory."""
    out = subprocess.run([sys.executable, "-c", _MANY_RUNS, str(regulator_fmu),
                          str(plant_fmu)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.splitlines()[-1])
    assert got["same"]  # every run the same
    # pythonfmu's binary puts each instance's resources folder on sys.path (and the
    # import system caches a finder for it): the master takes them off with the folder.
    assert got["path"] and got["finders"]
    rss = {int(k): v for k, v in got["rss"].items()}
    # A leak grows both halves of the last 100 runs alike; a one-off allocation (a big
    # dict of the process doubling) lands in one of them. Measured (2026-12-23, this
    # process alone): 0.50 and 0.11 MB, pythonfmu's binary keeping about 1.7 kB of a
    # run's two instances (0.085 MB per 50 runs over 300); with the slave class made anew
    # at every instance (what the binary does to a class defined in the slave module)
    # 1.5 MB in each half; a planted leak of 30 kB an instance, 3.7 and 3.0 MB; keeping
    # a run's 1001 x 13 rows, 5 MB.
    assert min(rss[99] - rss[49], rss[149] - rss[99]) < 1.0, rss


def _peak_run(out, duration, regulator_fmu, plant_fmu):
    """A whole ``python -m cosim run`` of the harmonic task over ``duration`` seconds at
    1 ms, one sample a second kept: its peak RSS (MB)."""
    # A wrapper process waits for the run alone and reports its peak RSS: this worker's
    # own RUSAGE_CHILDREN holds the largest of every subprocess any earlier test started.
    wrapper = ("import resource, subprocess, sys; rc = subprocess.run(sys.argv[1:]).returncode; "
               "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); sys.exit(rc)")
    out = subprocess.run(
        [sys.executable, "-c", wrapper, sys.executable, "-m", "cosim", "run", "--scenario",
         "harmonic", "--duration", str(duration), "--output-interval", "1", "--no-plot",
         "--out", str(out), "--regulator", str(regulator_fmu), "--plant", str(plant_fmu)],
        capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return int(out.stdout.split()[-1]) / 1024


def test_a_run_ten_times_longer_takes_no_more_memory(tmp_path, regulator_fmu, plant_fmu):
    """30 s against 300 s of simulated time (300,000 steps), one sample a second kept: the
    same peak, so memory does not grow with the run's length (an hour, a day)."""
    short_mb = _peak_run(tmp_path / "short", 30, regulator_fmu, plant_fmu)
    long_mb = _peak_run(tmp_path / "long", 300, regulator_fmu, plant_fmu)
    # Kept per step, a row of 13 doubles would add 28 MB over the 270,000 more steps, and
    # one double per step 2.2 MB; measured: the same peak to 0.1 MB (2026-12-17).
    assert long_mb - short_mb < 1.0, (short_mb, long_mb)
    rows = np.loadtxt(tmp_path / "long" / "Regulator" / "harmonic.csv", delimiter=",",
                      skiprows=1)
    assert len(rows) == 301
    assert np.array_equal(rows[:, 0], np.arange(301) * 1.0)  # no drift of the time grid
    report = json.loads((tmp_path / "long" / "Regulator" / "harmonic.json").read_text())
    assert report["steps"] == 300_000 and report["run"]["status"] == "completed"
    # Still tracking at the end, periodically: the error one period (50 s) apart is the
    # same, once the start's transient has gone (measured on the plain models with these
    # gains: 3.6e-6 m from t = 100 s, 1.8e-13 m from t = 200 s); a drift would show.
    e = rows[:, 1] - rows[:, 2]
    late = rows[:, 0] > 200
    assert np.max(np.abs(e[late] - e[np.flatnonzero(late) - 50])) < 1e-9
