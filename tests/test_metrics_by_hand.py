"""The metrics of cosim/metrics.py on short synthetic traces whose values are worked out
by hand in the comments (definitions: the module's docstring and docs/results.md)."""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest

from cosim.metrics import MetricsAccumulator


def _metrics(e, *, y_g=None, dt=1.0, piecewise=True, sat=None, ended=True, blocks=(None,)):
    """Metrics of the error trace ``e`` (task ``y_g``, default 1 m constant), fed in the
    given block sizes (None: one block)."""
    e = np.asarray(e, dtype=float)
    y_g = np.ones_like(e) if y_g is None else np.asarray(y_g, dtype=float)
    t = np.arange(len(e)) * dt
    sat = None if sat is None else np.asarray(sat, dtype=float)
    acc = MetricsAccumulator(piecewise_constant=piecewise)
    edges = [0]
    for b in blocks:
        edges.append(len(e) if b is None else edges[-1] + b)
    if edges[-1] < len(e):
        edges.append(len(e))
    for a, b in pairwise(edges):
        acc.update(t[a:b], y_g[a:b], (y_g - e)[a:b], None if sat is None else sat[a:b])
    return acc.finish(steps=len(e) - 1, wall_time_s=None, ended_at_switch=ended)


# One step segment, dt = 1 s, initial error 1 m: band 2 % = 0.02 m.
#   e = 1, 0.5, -0.1, -0.05, 0.03, 0.01, -0.015, 0.005, 0, 0
# overshoot: the error first crosses zero at t = 2; the largest -e from there is 0.1.
# settling: the last sample outside the band is t = 4 (0.03): settled at t = 5 s.
# window t = 5..9: 0.01, -0.015, 0.005, 0, 0: RMS sqrt(3.5e-4 / 5), max 0.015.
STEP = [1.0, 0.5, -0.1, -0.05, 0.03, 0.01, -0.015, 0.005, 0.0, 0.0]


@pytest.mark.parametrize("blocks", [(None,), (3,), (1, 1, 1, 1, 1), (4, 5)])
def test_a_settled_step(blocks):
    m = _metrics(STEP, blocks=blocks)
    assert m.overshoot_m == pytest.approx(0.1, abs=1e-12)
    assert m.settling_time_s == pytest.approx(5.0, abs=1e-12)
    assert m.rms_error_m == pytest.approx(math.sqrt(3.5e-4 / 5), rel=1e-12)
    assert m.max_abs_error_m == pytest.approx(0.015, rel=1e-12)
    assert m.segment_end_errors_m == [0.0]


def test_an_overshoot_inside_the_settling_band_counts():
    # The error crosses zero at t = 3 and goes to -0.015, inside the 0.02 band: that is
    # the overshoot (counting only excursions beyond the band would say 0).
    m = _metrics([1.0, 0.3, 0.05, -0.015, -0.005, 0.0, 0.0])
    assert m.overshoot_m == pytest.approx(0.015, abs=1e-12)
    assert m.settling_time_s == pytest.approx(3.0, abs=1e-12)  # last outside: 0.05 at t = 2


def test_no_crossing_is_no_overshoot():
    m = _metrics([1.0, 0.5, 0.2, 0.01, 0.005, 0.001])
    assert m.overshoot_m == 0.0 and m.settling_time_s == pytest.approx(3.0)


def test_a_segment_still_outside_the_band_at_its_end_never_settles():
    m = _metrics([1.0, 0.5, 0.3, 0.2, 0.1])
    assert m.settling_time_s is None
    # Never settled, and the error never changed sign twice: no tracking window.
    assert m.rms_error_m is None and m.max_abs_error_m is None
    assert m.segment_end_errors_m == [pytest.approx(0.1)]


def test_a_task_without_jumps_tracks_from_the_end_of_the_first_lobe():
    # Harmonic-like, one segment: e = 1, 0.5, -0.2, -0.1, 0.1, 0.2, -0.05, 0.3. Sign
    # changes at t = 2, 4, 6, 7; the window starts at the second, t = 4:
    # 0.1, 0.2, -0.05, 0.3 -> RMS sqrt(0.1425 / 4), max 0.3; overshoot from t = 2: 0.2.
    e = [1.0, 0.5, -0.2, -0.1, 0.1, 0.2, -0.05, 0.3]
    m = _metrics(e, y_g=np.linspace(1.0, 2.0, len(e)), piecewise=False)
    assert m.settling_time_s is None
    assert m.rms_error_m == pytest.approx(math.sqrt(0.1425 / 4), rel=1e-12)
    assert m.max_abs_error_m == pytest.approx(0.3, rel=1e-12)
    assert m.overshoot_m == pytest.approx(0.2, abs=1e-12)


def test_a_moving_task_never_settles_even_if_its_error_ends_in_the_band():
    # e = 1, 0.5, -0.3, -0.1, 0.2, 0.01, 0.005: inside the 0.02 band for its last two
    # samples. A constant task settles there (t = 5); a moving one (harmonic) is tracked:
    # no settling, window from the second sign change (t = 4): 0.2, 0.01, 0.005.
    e = [1.0, 0.5, -0.3, -0.1, 0.2, 0.01, 0.005]
    assert _metrics(e, y_g=[0.0] * len(e), piecewise=False).settling_time_s == 5.0
    m = _metrics(e, y_g=np.linspace(0.0, 1.0, len(e)), piecewise=False)
    assert m.settling_time_s is None
    assert m.max_abs_error_m == pytest.approx(0.2, rel=1e-12)
    assert m.rms_error_m == pytest.approx(math.sqrt((0.04 + 1e-4 + 2.5e-5) / 3), rel=1e-12)


def test_the_switching_sample_is_its_own_segment_and_left_out():
    # Step task 7.5 -> 12.5 m through the one sample at y_g0 = 10 m (sign(0) in eq. 22).
    # Segment 1 (t = 0..3), y_g = -7.5: e = 1, 0.1, 0.01, 0.0 -> settles at t = 2.
    # The sample at t = 4, y_g = -10, is a segment of one sample: ignored.
    # Segment 2 (t = 5..9), y_g = -12.5, initial error -2 (band 0.04):
    # e = -2, -0.5, 0.05, 0.03, 0.01 -> overshoot 0.05, last outside t = 7 (0.05): 3 s.
    y_g = [-7.5] * 4 + [-10.0] + [-12.5] * 5
    e = [1.0, 0.1, 0.01, 0.0, 123.0, -2.0, -0.5, 0.05, 0.03, 0.01]
    m = _metrics(e, y_g=y_g)
    assert m.segment_end_errors_m == [pytest.approx(0.0), pytest.approx(0.01)]
    assert m.overshoot_m == pytest.approx(0.05, abs=1e-12)
    assert m.settling_time_s == pytest.approx(3.0, abs=1e-12)  # the slower segment, 7 - 5 + 1


def test_coarse_sampling_sees_only_its_samples():
    # The STEP trace at dt = 1 s kept every other sample: 1, -0.1, 0.03, -0.015, 0.
    # Crossing at the 2nd sample: overshoot 0.1; last outside 0.03 at t = 4: settled at
    # t = 6; window -0.015, 0 -> RMS 0.015 / sqrt(2), max 0.015.
    e = STEP[::2]
    m = _metrics(e, dt=2.0)
    assert m.overshoot_m == pytest.approx(0.1, abs=1e-12)
    assert m.settling_time_s == pytest.approx(6.0, abs=1e-12)
    assert m.rms_error_m == pytest.approx(0.015 / math.sqrt(2), rel=1e-12)


def test_saturation_fraction_and_an_unfinished_last_segment():
    m = _metrics(STEP, sat=[1, 1, 1, 0, 0, 0, 0, 0, 0, 0], ended=False)
    assert m.saturation_fraction == pytest.approx(0.3, abs=1e-12)
    assert m.last_segment_unfinished is True
    assert _metrics(STEP).saturation_fraction is None  # a regulator without the flag


def test_the_tracking_window_is_the_union_of_the_segments_windows():
    # The two segments of the switching-sample trace: windows 0.01, 0 (segment 1, from
    # t = 2) and 0.03, 0.01 (segment 2, from t = 8): RMS sqrt(1.1e-3 / 4), max 0.03.
    y_g = [-7.5] * 4 + [-10.0] + [-12.5] * 5
    e = [1.0, 0.1, 0.01, 0.0, 123.0, -2.0, -0.5, 0.05, 0.03, 0.01]
    m = _metrics(e, y_g=y_g, blocks=(3, 4))
    assert m.rms_error_m == pytest.approx(math.sqrt(1.1e-3 / 4), rel=1e-12)
    assert m.max_abs_error_m == pytest.approx(0.03, rel=1e-12)
    assert (m.steps, m.samples) == (9, 10)


def test_which_last_segments_count_as_unfinished():
    # Ending between switches: flagged when the last segment has two samples or more;
    # a run that ends one sample after a jump has only the jump's sample: not flagged.
    y_g = [1.0] * 5 + [2.0] * 2
    e = [1.0, 0.5, 0.01, 0.0, 0.0, 1.0, 0.5]
    assert _metrics(e, y_g=y_g, ended=False).last_segment_unfinished is True
    assert _metrics(e[:6], y_g=y_g[:6], ended=False).last_segment_unfinished is False
    assert _metrics(e, y_g=y_g, ended=True).last_segment_unfinished is False


def test_a_run_of_one_sample_has_no_segment():
    m = _metrics([0.3])
    assert (m.overshoot_m, m.settling_time_s, m.segment_end_errors_m) == (0.0, 0.0, [])
    assert m.rms_error_m is None and m.samples == 1


# --- the online metrics against the offline reference, on synthetic runs -----------------

KEYS = ("overshoot_m", "settling_time_s", "rms_error_m", "max_abs_error_m",
        "saturation_fraction", "segment_end_errors_m")


def _assert_same(got: dict, ref: dict) -> None:
    """Same definitions, same samples: equal to the rounding of the sums."""
    for key in KEYS:
        if ref[key] is None:
            assert got[key] is None, key
        else:
            assert got[key] == pytest.approx(ref[key], rel=1e-12, abs=1e-15), key


def _trace(task, seconds: float, noise: float, a_max: float, seed: int = 0):
    """``(t, y_g, y, saturated)`` at 1 ms of a vehicle following the task's ``y_g``
    through an underdamped second-order filter (natural frequency 1.5 rad/s, damping
    0.45) whose acceleration is limited to ``a_max`` (m/s^2; ``saturated`` where the
    limit acts), plus white measurement noise: overshoot, settling, unsettled segments
    and the sign(0) samples of a real step task, with neither the law nor the plant."""
    rng = np.random.default_rng(seed)
    dt, n = 0.001, round(seconds / 0.001) + 1
    t = np.arange(n) * dt
    goal = [task.value(x) for x in t.tolist()]
    y, sat = [0.0] * n, [0.0] * n
    pos, vel = goal[0], 0.0
    for j, g in enumerate(goal):
        y[j] = pos
        a = 2.25 * (g - pos) - 1.35 * vel  # wn^2 (y_g - y) - 2 zeta wn y'
        if abs(a) > a_max:
            a, sat[j] = math.copysign(a_max, a), 1.0
        pos, vel = pos + vel * dt, vel + a * dt
    return t, np.array(goal), np.array(y) + noise * rng.standard_normal(n), np.array(sat)


def _plain_runs():
    from task.signals import Task

    step, harmonic = Task.paper("step"), Task.paper("harmonic")
    return {
        "step": _trace(step, 100.0, 0.0, 1.0),  # four segments that settle
        "noise": _trace(step, 100.0, 0.004, 0.5, seed=3),  # settles, barely, in noise
        "cut": _trace(step, 90.0, 0.0, 1.0),  # cut off part-way through its last segment
        "harmonic": _trace(harmonic, 40.0, 0.0, 0.3),  # followed with a lag, never settles
    }


@pytest.fixture(scope="module")
def plain_runs():
    return _plain_runs()


@pytest.mark.parametrize("name", ["step", "noise", "cut", "harmonic"])
@pytest.mark.parametrize("blocks", [(None,), (1,) * 40 + (None,), (2, 3, 5, 7, 11) * 300,
                                    (999, 1, 1000, 1, 1)])
def test_the_online_metrics_are_the_offline_references(plain_runs, name, blocks):
    """``tests/reference_metrics.py`` (whole arrays, segments found from the task's jumps;
    no shared code) on the same samples, fed to the accumulator in blocks of every size,
    some cutting at a switch: equal to the rounding of the sums."""
    from reference_metrics import reference_metrics

    t, y_g, y, sat = plain_runs[name]
    n = len(t)
    ref = reference_metrics(t, y_g, y, sat)
    acc = MetricsAccumulator(piecewise_constant=name != "harmonic")
    edges = [0]
    for b in blocks:
        edges.append(n if b is None else min(n, edges[-1] + b))
    if edges[-1] < n:
        edges.append(n)
    for a, b in pairwise(edges):
        if b > a:
            acc.update(t[a:b], y_g[a:b], y[a:b], sat[a:b])
    got = acc.finish(steps=n - 1, wall_time_s=None,
                     ended_at_switch=name not in ("cut", "harmonic")).as_dict()
    _assert_same(got, ref)


# --- edge cases of the definitions (each found by mutation testing) -------------------

def test_a_sample_exactly_on_the_band_is_inside():
    # y_g = 0 so that e = -y is exact: e0 = 1, band 0.02; 0.02 is inside (outside: > band).
    # Last outside sample t = 1 s: settled at t = 2 s.
    m = _metrics([1.0, 0.5, 0.02, 0.01, 0.0], y_g=[0.0] * 5)
    assert m.settling_time_s == 2.0


def test_a_segment_never_outside_its_band_settles_at_once():
    # e0 = 0.5 mm: band max(2 % e0, 1 mm) = 1 mm, no sample outside: settling 0, window all
    # three samples; the error crosses zero at t = 1: overshoot 0.3 mm.
    m = _metrics([0.0005, -0.0003, 0.0002], y_g=[0.0] * 3)
    assert m.settling_time_s == 0.0 and m.overshoot_m == pytest.approx(0.0003, rel=1e-12)
    assert m.rms_error_m == pytest.approx(math.sqrt((0.25e-6 + 0.09e-6 + 0.04e-6) / 3),
                                          rel=1e-12)


def test_a_segment_starting_with_two_zero_errors_takes_the_positive_sign():
    # e0 = e[1] = 0: s = +1 by convention, band 1 mm; s e <= 0 at once, so the overshoot is
    # the largest -e: 0.05 (not 0, as s = 0 would give, nor 0.1, as s = 2 would).
    m = _metrics([0.0, 0.0, 0.1, -0.05, 0.01, 0.0], y_g=[0.0] * 6)
    assert m.overshoot_m == pytest.approx(0.05, rel=1e-12)


def test_settling_when_the_last_outside_sample_ends_the_block_but_one():
    # Last sample outside the band (0.3) at t = 2, in a block of 4: settled at t = 3.
    m = _metrics([1.0, 0.5, 0.3, 0.01, 0.0, 0.0], y_g=[0.0] * 6, blocks=(4, None))
    assert m.settling_time_s == 3.0


def test_outside_on_the_last_sample_but_one_is_not_settled():
    # The last outside sample is the last but one: nothing after it but one sample, which
    # is not "staying inside": the segment never settles.
    m = _metrics([1.0, 0.5, 0.3, 0.01], y_g=[0.0] * 4)
    assert m.settling_time_s is None


def test_a_two_sample_last_segment_counts():
    # y_g jumps 0 -> 1 at t = 4: the second segment has two samples (e = 1, 0.5), its end
    # error 0.5 m is reported.
    e = [1.0, 0.5, 0.01, 0.0, 1.0, 0.5]
    y_g = [0.0, 0.0, 0.0, 0.0, 1.0, 1.0]
    m = _metrics(e, y_g=y_g)
    assert m.segment_end_errors_m == pytest.approx([0.0, 0.5])
    # ... also when its first error is 0 (its sign is then the next sample's): 0.3 m.
    m = _metrics([1.0, 0.5, 0.01, 0.0, 0.0, 0.3], y_g=y_g)
    assert m.segment_end_errors_m == pytest.approx([0.0, 0.3])


def test_the_first_lobe_window_over_blocks_cut_at_sign_changes():
    # One segment that never settles (last sample 0.25 > 2 % band): its window starts at
    # the second sign change of e (t = 4 s) and runs to the end: 0.3, 0.1, 0.2, 0.25, so
    # RMS sqrt(0.2025 / 4) = 0.225, max 0.3. Blocks of 2 cut exactly at both changes, and
    # the last block has none while two changes are behind.
    e = [1.0, 0.5, -0.2, -0.4, 0.3, 0.1, 0.2, 0.25]
    for blocks in ((None,), (2, 2, 2, 2)):
        m = _metrics(e, y_g=[0.0] * 8, piecewise=False, blocks=blocks)
        assert m.settling_time_s is None
        assert m.rms_error_m == pytest.approx(0.225, rel=1e-12), blocks
        assert m.max_abs_error_m == pytest.approx(0.3, rel=1e-12), blocks


def test_wall_time_and_steps_are_passed_through():
    acc = MetricsAccumulator(piecewise_constant=True)
    acc.update(np.array([0.0, 1.0]), np.zeros(2), np.array([-1.0, -0.5]), None)
    m = acc.finish(steps=7, wall_time_s=1.5, ended_at_switch=False)
    assert (m.steps, m.wall_time_s, m.samples, m.saturation_fraction) == (7, 1.5, 2, None)


def test_compute_metrics_reads_the_run_it_is_given():
    """On short plain runs: the offline reference on the same arrays. The step task's
    run of 20 s ends inside a segment (unfinished), one of 25 s on a switch (its last
    segment is the switch's one sample); a harmonic run has no switch to wait for."""
    from dataclasses import replace

    from reference_metrics import reference_metrics

    from cosim.metrics import compute_metrics
    from cosim.plainloop import run_plain
    from cosim.study.scenarios import SCENARIOS

    for name, duration, unfinished in (("step", 20.0, True), ("step", 25.0, False),
                                       ("harmonic", 10.0, False)):
        r = run_plain(replace(SCENARIOS[name].config(), duration=duration))
        got = compute_metrics(r).as_dict()
        ref = reference_metrics(r.time, r["y_g"], r["y"], r["saturated"])
        _assert_same(got, ref)
        assert got["steps"] == round(duration * 1000)
        assert got["last_segment_unfinished"] is unfinished
        assert got["wall_time_s"] == r.info.wall_time_s


def test_control_activity_by_hand():
    """u = 0, 1, -1, -1, 0.5 at dt = 1 s, fed in two blocks: total variation 1 + 2 + 0 +
    1.5 = 4.5 over 4 s, 1.125 1/s; rates 1, -2, 0, 1.5 1/s: RMS sqrt(7.25 / 4)."""
    u = np.array([0.0, 1.0, -1.0, -1.0, 0.5])
    t = np.arange(5.0)
    acc = MetricsAccumulator(piecewise_constant=True)
    for a, b in ((0, 2), (2, 5)):
        acc.update(t[a:b], np.ones(b - a), np.ones(b - a), None, u[a:b])
    m = acc.finish(steps=4, wall_time_s=None, ended_at_switch=True)
    assert m.u_variation_per_s == pytest.approx(1.125, rel=1e-15)
    assert m.u_rate_rms_per_s == pytest.approx(math.sqrt(7.25 / 4), rel=1e-15)
    none = _metrics(STEP)  # no u given: no activity, not a zero that looks real
    assert none.u_variation_per_s is None and none.u_rate_rms_per_s is None


def test_the_rms_over_unsaturated_samples_leaves_the_saturated_ones_out():
    """STEP's window t = 5..9 (0.01, -0.015, 0.005, 0, 0) with t = 6 saturated: the
    unsaturated RMS is over 0.01, 0.005, 0, 0: sqrt(1.25e-4 / 4); the plain RMS keeps
    all five; without the flag there is none."""
    sat = [1, 1, 0, 0, 0, 0, 1, 0, 0, 0]
    m = _metrics(STEP, sat=sat, blocks=(3,))
    assert m.rms_error_m == pytest.approx(math.sqrt(3.5e-4 / 5), rel=1e-12)
    assert m.rms_error_unsaturated_m == pytest.approx(math.sqrt(1.25e-4 / 4), rel=1e-12)
    assert _metrics(STEP).rms_error_unsaturated_m is None
