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


def test_an_hour_at_1_ms_with_bounded_memory(tmp_path, regulator_fmu, plant_fmu):
    """3.6 million steps; one sample a second kept, so memory does not grow with length."""
    # A wrapper process waits for the run alone and reports its peak RSS: this worker's
    # own RUSAGE_CHILDREN holds the largest of every subprocess any earlier test started.
    wrapper = ("import resource, subprocess, sys; rc = subprocess.run(sys.argv[1:]).returncode; "
               "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); sys.exit(rc)")
    out = subprocess.run(
        [sys.executable, "-c", wrapper, sys.executable, "-m", "cosim", "run", "--scenario",
         "harmonic", "--duration", "3600", "--output-interval", "1", "--no-plot", "--out",
         str(tmp_path), "--regulator", str(regulator_fmu), "--plant", str(plant_fmu)],
        capture_output=True, text=True, timeout=1200)
    assert out.returncode == 0, out.stderr
    peak_mb = int(out.stdout.split()[-1]) / 1024
    assert peak_mb < 150.0  # issue 15's bound for an hour at 1 ms (measured 52 MB recording every step)
    rows = np.loadtxt(tmp_path / "Regulator" / "harmonic.csv", delimiter=",", skiprows=1)
    assert len(rows) == 3601
    assert np.array_equal(rows[:, 0], np.arange(3601) * 1.0)  # no drift of the time grid
    report = json.loads((tmp_path / "Regulator" / "harmonic.json").read_text())
    assert report["steps"] == 3_600_000 and report["run"]["status"] == "completed"
    # Still tracking after an hour: the error stays at its periodic level, which in the
    # 100 s run is 0.423409 m after t = 30 s (the same from t = 50 or 80 s on);
    # sampled once a second the hour's last 100 s can show no more, unless it drifts.
    late = rows[:, 0] > 3500
    assert np.max(np.abs(rows[late, 1] - rows[late, 2])) < 0.42341
