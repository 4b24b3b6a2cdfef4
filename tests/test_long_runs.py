"""Load: many runs in one process, and an hour of simulated time at 1 ms."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from cosim.config import RunConfig
from cosim.master import run_cosimulation
from task.signals import Task


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


def test_200_runs_in_one_process_without_memory_growth(regulator_fmu, plant_fmu):
    cfg = RunConfig(task=Task.paper("step"), duration=1.0)
    first = None
    for i in range(200):
        res = run_cosimulation(regulator_fmu, plant_fmu, cfg, progress=False)
        assert res.completed
        if first is None:
            first = res.data.copy()
        else:
            assert np.array_equal(res.data, first)  # every run the same
        if i == 9:
            base = _rss_mb()  # after warm-up: imports, tether table, allocator pools
    # Keeping one run's 1001 x 13 rows (104 kB) per run would add 20 MB over 190 runs.
    assert _rss_mb() - base < 20.0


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
    """60 s against 600 s of simulated time (600,000 steps), one sample a second kept: the
    same peak, so memory does not grow with the run's length (an hour, a day)."""
    short_mb = _peak_run(tmp_path / "short", 60, regulator_fmu, plant_fmu)
    long_mb = _peak_run(tmp_path / "long", 600, regulator_fmu, plant_fmu)
    # Kept per step, a row of 13 doubles would add 56 MB over the 540,000 more steps, and
    # one double per step 4.3 MB; measured: the same peak to 0.1 MB (2026-12-17).
    assert long_mb - short_mb < 2.0, (short_mb, long_mb)
    rows = np.loadtxt(tmp_path / "long" / "Regulator" / "harmonic.csv", delimiter=",",
                      skiprows=1)
    assert len(rows) == 601
    assert np.array_equal(rows[:, 0], np.arange(601) * 1.0)  # no drift of the time grid
    report = json.loads((tmp_path / "long" / "Regulator" / "harmonic.json").read_text())
    assert report["steps"] == 600_000 and report["run"]["status"] == "completed"
    # Still tracking at the end: the error stays at its periodic level, which in the
    # 100 s run is 0.423409 m after t = 30 s (the same from t = 50 or 80 s on);
    # sampled once a second the last 100 s can show no more, unless it drifts.
    late = rows[:, 0] > 500
    assert np.max(np.abs(rows[late, 1] - rows[late, 2])) < 0.42341
