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
