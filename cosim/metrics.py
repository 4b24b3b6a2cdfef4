"""Figures of merit of a run, computed online from every step: overshoot, settling,
tracking error, saturation, control activity.

The run is cut into segments where a piecewise-constant task (the step task) changes its
value; a task without jumps (harmonic) gives one segment. The one sample a jump of
eq. (22) spends at sign(0) = 0 forms a segment of its own and is left out, as is any
segment of one sample. In each segment, with ``s`` the sign of the error at its start:

* overshoot: the largest excursion past the task, ``max(-s e)``, once the error has
  first crossed zero, to the end of the segment (an excursion inside the settling band
  counts too);
* settling: the last instant ``|e|`` exceeds the band, 2 % of the initial error of the
  segment (at least 1 mm), measured from the segment start. A segment whose error is
  still outside the band at its last two samples has not settled, nor has one whose task
  moves (harmonic: a tracked task has no settled value; its error may pass through the
  band just before the run ends): the run's settling time is then ``None`` (JSON null,
  "never" in tables);
* tracking window: from the settling instant to the end of the segment; a segment that
  never settles (a task the loop follows with a persistent lag) starts its window where
  the first overshoot lobe ends, at the second sign change of the error. RMS and max
  errors are taken over the union of the windows (``None`` if it is empty), and the RMS
  once more over those of the windows' samples where the regulator was not saturated
  (the tracking the law can do, its limits apart; the saturated time is reported too).

Control activity, over the whole run from every step of ``u``: its total variation per
second, ``sum |u_k - u_k-1| / (t_end - t_0)`` (1/s), a measure of actuator wear, and the
RMS of its rate, ``sqrt(mean(((u_k - u_k-1) / dt)^2))`` (1/s).

:class:`MetricsAccumulator` takes the samples block by block in O(1) memory, so a run
of any length is measured at every step whatever its CSV keeps. The last segment of a
run that does not end at a switching instant of the task is counted and flagged
(``last_segment_unfinished``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from cosim.outcome import RunStatus

__all__ = ["Metrics", "MetricsAccumulator", "compute_metrics"]

ERROR_WINDOW = ("after each transient: from each segment's settling instant (|e| within 2 % of "
                "the segment's initial error) to the segment's end; for a segment that never "
                "settles, from the end of its first overshoot lobe")


@dataclass(frozen=True)
class Metrics:
    """Metrics of one run (SI units); ``None`` where a metric is undefined.

    Attributes
    ----------
    overshoot_m : float
        Largest excursion past the task after the error first crossed zero (m).
    settling_time_s : float or None
        Longest settling time of the segments (s); ``None``: some segment never settled.
    rms_error_m, max_abs_error_m : float or None
        RMS and largest ``|e|`` over the tracking windows (m); ``None``: no window.
    saturation_fraction : float or None
        Fraction of the steps with the regulator saturated; ``None``: not reported.
    steps : int
        Communication steps of the run.
    wall_time_s : float or None
        Wall time of the run's loop (s).
    segment_end_errors_m : list of float
        ``|e|`` at the last sample of each segment (m).
    last_segment_unfinished : bool
        The run ended before the task's next switching instant.
    samples : int
        Samples the metrics were computed from (every communication point).
    error_window : str
        How the tracking window is defined.
    rms_error_unsaturated_m : float or None
        RMS ``|e|`` over the tracking windows' samples where the regulator was not
        saturated (m); ``None``: none, or saturation not reported.
    u_variation_per_s : float or None
        Total variation of ``u`` per second over the run (1/s); ``None`` if ``u`` was not
        given or the run has fewer than two samples.
    u_rate_rms_per_s : float or None
        RMS of ``u``'s rate from step to step (1/s); ``None`` as above.
    """

    overshoot_m: float
    settling_time_s: float | None
    rms_error_m: float | None
    max_abs_error_m: float | None
    saturation_fraction: float | None
    steps: int
    wall_time_s: float | None
    segment_end_errors_m: list[float]
    last_segment_unfinished: bool
    samples: int
    error_window: str = ERROR_WINDOW
    rms_error_unsaturated_m: float | None = None
    u_variation_per_s: float | None = None
    u_rate_rms_per_s: float | None = None

    def as_dict(self) -> dict:
        """Field name -> value, JSON-ready (``None`` for undefined metrics)."""
        return asdict(self)


class _Window:
    """Running sum of squares, largest magnitude and count of an error window."""

    __slots__ = ("count", "peak", "sumsq")

    def __init__(self) -> None:
        self.sumsq, self.peak, self.count = 0.0, 0.0, 0

    def add(self, e: np.ndarray, free: np.ndarray | None = None) -> None:
        """Add the samples ``e`` (m), only those where ``free`` holds if it is given."""
        if free is not None:
            e = e[free]
        if len(e):
            self.sumsq += float(np.dot(e, e))
            self.peak = max(self.peak, float(np.max(np.abs(e))))
            self.count += len(e)


class _Segment:
    """State of the current segment, fed in pieces (block boundaries may cut it)."""

    def __init__(self, t_start: float) -> None:
        self.t_start = t_start
        self.n = 0
        self.s = 0.0  # sign of the initial error; 0 until decided
        self.band = 0.0
        self.pending: tuple[np.ndarray, np.ndarray] | None = None
        self.t_settle = t_start  # time of the sample after the last one outside the band
        self.need_t_settle = False  # that sample is not fed yet
        self.last_out = -1  # index of the last sample outside the band
        self.crossed = False
        self.overshoot = -math.inf
        self.sign_prev = None
        self.changes = 0
        self.after_out = _Window()  # window of a settled segment
        self.after_lobe = _Window()  # window of a segment that never settles
        self.after_out_free = _Window()  # the same, unsaturated samples only
        self.after_lobe_free = _Window()
        self.t_last = t_start
        self.e_last = 0.0
        self.y_g0: float | None = None  # the task's first value in the segment
        self.moving = False  # the task changed within the segment

    def feed(self, t: np.ndarray, e: np.ndarray, y_g: np.ndarray, free: np.ndarray) -> None:
        if self.y_g0 is None:
            self.y_g0 = float(y_g[0])
        if not self.moving and bool(np.any(y_g != self.y_g0)):
            self.moving = True
        if self.s == 0.0:
            if self.pending is not None:
                t, e, free = (np.concatenate((a, b)) for a, b in zip(self.pending, (t, e, free),
                                                                    strict=True))
                self.pending = None
            if e[0] == 0.0 and len(e) < 2:
                self.pending = (t, e, free)  # the initial error is the next sample's
                return
            e0 = e[0] if e[0] != 0.0 else e[1]
            self.s = float(np.sign(e0)) if e0 != 0.0 else 1.0
            self.band = max(0.02 * abs(float(e0)), 1e-3)
        base = self.n
        if self.need_t_settle:
            self.t_settle, self.need_t_settle = float(t[0]), False
        outside = np.flatnonzero(np.abs(e) > self.band)
        if len(outside):
            j = int(outside[-1])
            self.last_out = base + j
            if j + 1 < len(e):
                self.t_settle = float(t[j + 1])
            else:
                self.need_t_settle = True
            self.after_out, self.after_out_free = _Window(), _Window()
            self.after_out.add(e[j + 1:])
            self.after_out_free.add(e[j + 1:], free[j + 1:])
        else:
            self.after_out.add(e)
            self.after_out_free.add(e, free)
        se = self.s * e
        if not self.crossed:
            hit = np.flatnonzero(se <= 0.0)
            if len(hit):
                self.crossed = True
                self.overshoot = float(np.max(-se[hit[0]:]))
        else:
            self.overshoot = max(self.overshoot, float(np.max(-se)))
        signs = np.sign(e)
        prev = signs[0] if self.sign_prev is None else self.sign_prev
        change = np.flatnonzero(np.diff(signs, prepend=prev) != 0)
        if self.changes < 2 and len(change) >= 2 - self.changes:
            i = change[1 - self.changes]
            self.after_lobe.add(e[i:])
            self.after_lobe_free.add(e[i:], free[i:])
        elif self.changes >= 2:
            self.after_lobe.add(e)
            self.after_lobe_free.add(e, free)
        self.changes += len(change)
        self.sign_prev = signs[-1]
        self.n += len(e)
        self.t_last, self.e_last = float(t[-1]), float(e[-1])

    def close(self) -> dict | None:
        """The segment's contributions, or None for a segment of fewer than two samples."""
        if self.pending is not None:
            self.n += len(self.pending[1])
        if self.n < 2:
            return None
        i_settle = self.last_out + 1
        settled = i_settle < self.n - 1 and not self.moving
        t_settle = self.t_last if self.need_t_settle else self.t_settle
        return {
            "settling": t_settle - self.t_start,
            "settled": settled,
            "overshoot": self.overshoot,
            "window": self.after_out if settled else self.after_lobe,
            "free": self.after_out_free if settled else self.after_lobe_free,
            "end_error": abs(self.e_last),
        }


class MetricsAccumulator:
    """Metrics of a run from its samples, fed block by block in time order.

    Parameters
    ----------
    piecewise_constant : bool
        The task is piecewise constant (the step task): segments split where it changes.
    """

    def __init__(self, piecewise_constant: bool) -> None:
        self.piecewise = piecewise_constant
        self._seg: _Segment | None = None
        self._y_g_last: float | None = None
        self._closed: list[dict] = []
        self._samples = 0
        self._sat_sum = 0.0
        self._sat_known = True
        self._u_known = True
        self._u_last: tuple[float, float] | None = None  # (t, u) of the last sample
        self._u_t0: float | None = None
        self._tv = self._rate_sq = 0.0
        self._rates = 0

    def update(self, t: np.ndarray, y_g: np.ndarray, y: np.ndarray,
               saturated: np.ndarray | None, u: np.ndarray | None = None) -> None:
        """Add samples at times ``t`` (s): task ``y_g`` and position ``y`` (m), the
        regulator's saturation flag (1/0; ``None`` if it reports none) and its output
        ``u`` (1; ``None``: no control activity)."""
        if not len(t):
            return
        self._samples += len(t)
        if u is None:
            self._u_known = False
        elif self._u_known:
            self._activity(np.asarray(t, dtype=float), np.asarray(u, dtype=float))
        if saturated is None:
            self._sat_known = False
        else:
            self._sat_sum += float(np.sum(saturated))
        e = y_g - y
        free = (np.asarray(saturated) == 0) if saturated is not None else np.ones(len(t), bool)
        cuts = []
        if self.piecewise:
            prev = y_g[0] if self._y_g_last is None else self._y_g_last
            cuts = np.flatnonzero(np.diff(y_g, prepend=prev) != 0).tolist()
        self._y_g_last = float(y_g[-1])
        start = 0
        for c in [*cuts, len(t)]:
            if c > start:
                if self._seg is None:
                    self._seg = _Segment(float(t[start]))
                self._seg.feed(t[start:c], e[start:c], y_g[start:c], free[start:c])
            if c < len(t):
                self._close_segment()
                self._seg = _Segment(float(t[c]))
            start = c

    def _activity(self, t: np.ndarray, u: np.ndarray) -> None:
        if self._u_last is not None:
            t = np.concatenate(([self._u_last[0]], t))
            u = np.concatenate(([self._u_last[1]], u))
        else:
            self._u_t0 = float(t[0])
        du = np.diff(u)
        if len(du):
            self._tv += float(np.sum(np.abs(du)))
            rate = du / np.diff(t)
            self._rate_sq += float(np.dot(rate, rate))
            self._rates += len(du)
        self._u_last = (float(t[-1]), float(u[-1]))

    def _close_segment(self) -> None:
        if self._seg is not None:
            done = self._seg.close()
            if done is not None:
                self._closed.append(done)
            self._seg = None

    def finish(self, *, steps: int, wall_time_s: float | None,
               ended_at_switch: bool) -> Metrics:
        """The metrics; ``ended_at_switch``: the run's last sample is a switching instant
        of the task (or the task has none), so its last segment is complete."""
        last_open = self._seg is not None and self._seg.n + (
            len(self._seg.pending[1]) if self._seg.pending is not None else 0) >= 2
        self._close_segment()
        segs = self._closed
        window, free = _Window(), _Window()
        for s in segs:
            for total, w in ((window, s["window"]), (free, s["free"])):
                total.sumsq += w.sumsq
                total.peak = max(total.peak, w.peak)
                total.count += w.count
        overshoot = max([0.0, *(s["overshoot"] for s in segs)])
        settled = all(s["settled"] for s in segs)
        return Metrics(
            overshoot_m=overshoot,
            settling_time_s=max((s["settling"] for s in segs), default=0.0) if settled else None,
            rms_error_m=math.sqrt(window.sumsq / window.count) if window.count else None,
            max_abs_error_m=window.peak if window.count else None,
            saturation_fraction=(self._sat_sum / self._samples
                                 if self._sat_known and self._samples else None),
            steps=steps,
            wall_time_s=wall_time_s,
            segment_end_errors_m=[s["end_error"] for s in segs],
            last_segment_unfinished=bool(last_open and not ended_at_switch),
            samples=self._samples,
            rms_error_unsaturated_m=(math.sqrt(free.sumsq / free.count)
                                     if self._sat_known and free.count else None),
            u_variation_per_s=(self._tv / (self._u_last[0] - self._u_t0)
                               if self._u_known and self._rates else None),
            u_rate_rms_per_s=(math.sqrt(self._rate_sq / self._rates)
                              if self._u_known and self._rates else None),
        )


def compute_metrics(result) -> Metrics:
    """Metrics of a :class:`cosim.results.SimulationResult` holding every step.

    The master computes them while it runs (``result.metrics``); this serves results
    made otherwise, e.g. by the plain reference loop.
    """
    info = result.info
    acc = MetricsAccumulator(piecewise_constant=info.task.kind == "step")
    acc.update(result.time, result["y_g"], result["y"], result["saturated"], result["u"])
    t_end = float(result.time[-1]) if result.n else 0.0
    return acc.finish(steps=info.steps, wall_time_s=info.wall_time_s,
                      ended_at_switch=info.status is RunStatus.COMPLETED
                      and info.task.ends_segment(t_end))
