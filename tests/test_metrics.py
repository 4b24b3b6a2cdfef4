"""The online metrics against an independent offline computation, on real runs."""

from __future__ import annotations

import pytest
from reference_metrics import reference_metrics

from cosim.config import RunConfig
from cosim.master import run_cosimulation
from cosim.metrics import MetricsAccumulator
from cosim.study.scenarios import SCENARIOS
from task.signals import Task

KEYS = ("overshoot_m", "settling_time_s", "rms_error_m", "max_abs_error_m",
        "saturation_fraction", "segment_end_errors_m")


@pytest.fixture(scope="session")  # once a worker: its tests may not run together
def runs(regulator_fmu, plant_fmu):
    return {name: run_cosimulation(regulator_fmu, plant_fmu, SCENARIOS[name].config(),
                                   progress=False) for name in ("step", "harmonic", "noise")}


@pytest.mark.parametrize("name", ["step", "harmonic", "noise"])
def test_the_master_measures_what_the_offline_reference_measures(runs, name):
    r = runs[name]
    ref = reference_metrics(r.time, r["y_g"], r["y"], r["saturated"])
    got = r.metrics.as_dict()
    for key in KEYS:  # same definitions, same samples: equal to rounding of the sums
        if ref[key] is None:
            assert got[key] is None, key
        else:
            assert got[key] == pytest.approx(ref[key], rel=1e-12, abs=1e-15), key
    assert got["samples"] == r.n == 100_001 and not got["last_segment_unfinished"]


@pytest.mark.parametrize("block", [1, 2, 7, 9_999, 25_000])
def test_blocks_cut_anywhere_give_the_same_metrics(runs, block):
    r = runs["step"]
    acc = MetricsAccumulator(piecewise_constant=True)
    for a in range(0, r.n, block):
        sl = slice(a, a + block)
        acc.update(r.time[sl], r["y_g"][sl], r["y"][sl], r["saturated"][sl])
    m = acc.finish(steps=100_000, wall_time_s=None, ended_at_switch=True).as_dict()
    for key in KEYS:
        assert m[key] == pytest.approx(r.metrics.as_dict()[key], rel=1e-12, abs=1e-15), key


def test_metrics_use_every_step_when_the_csv_keeps_fewer(regulator_fmu, plant_fmu, runs):
    coarse = run_cosimulation(regulator_fmu, plant_fmu,
                              RunConfig(task=Task.paper("step"), output_interval=1.0),
                              progress=False)
    assert coarse.n == 101
    assert coarse.metrics.as_dict() | {"wall_time_s": 0} == \
        runs["step"].metrics.as_dict() | {"wall_time_s": 0}


def test_a_run_cut_before_the_next_switch_flags_its_last_segment(regulator_fmu, plant_fmu):
    r = run_cosimulation(regulator_fmu, plant_fmu, RunConfig(task=Task.paper("step"), duration=30),
                         progress=False)
    m = r.metrics
    assert m.last_segment_unfinished and m.settling_time_s is None
    assert len(m.segment_end_errors_m) == 2 and m.segment_end_errors_m[1] > 2.0
