"""The benchmark runs (a quick version: no timing assertions, machines here are noisy)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from patience import hang_guard

from cosim.study.bench import DRIVERS


def test_quick_benchmark_reports_every_driver(tmp_path, fmu_dir):
    scratch = tmp_path / "tmp"  # ecos unpacks the SSP under $TMPDIR: the bench cleans up
    scratch.mkdir()
    out = subprocess.run([sys.executable, "-m", "cosim", "bench", "--steps", "2000", "--repeats",
                          "1", "--json", str(tmp_path / "bench.json"), "--fmu-dir", str(fmu_dir)],
                         capture_output=True, text=True, timeout=hang_guard(30),
                         env={**os.environ, "TMPDIR": str(scratch)})
    assert out.returncode == 0, out.stderr
    assert list(scratch.iterdir()) == []
    report = json.loads((tmp_path / "bench.json").read_text())
    assert set(report["us_per_step_median"]) == set(DRIVERS)
    assert all(v > 0 for v in report["us_per_step_median"].values())
    assert set(report["ratios"]) == {"master/floor-master", "master/floor-min",
                                     "master-10ms/floor-min", "master/plain", "master/ecospy",
                                     "master/libcosimpy", "cli-run/ecospy", "cli-run/libcosimpy"}
    assert report["peak_rss_mb"] > 0 and "master real-time factor" in out.stdout
    from cosim.study.startup import PHASES

    assert set(report["startup_s"]) == {"cold", "cached", "new-tether"}
    for phases in report["startup_s"].values():
        assert set(phases) == set(PHASES) and all(v > 0 for v in phases.values())
        parts = (phases["check"] + phases["loop"] + phases["extract"] + phases["regulator"]
                 + phases["plant"])
        assert phases["fixed"] == pytest.approx(parts, rel=1e-9)
    assert "a run's fixed cost" in out.stdout
    calls = report["us_per_call_median"]
    assert len(calls) == 8 and all(v > 0 for v in calls.values())  # 7, and an empty get
