"""Reference for the metrics: the earlier offline computation over whole arrays.

It finds the segments by the size of the task's jumps (not from the task) and works on
complete arrays, so it shares no code with the online accumulator of ``cosim.metrics``;
the tests compare both on real runs recorded at every step. Definitions:

The run is cut into segments at every jump of the task (a step task); a run without
jumps (harmonic) is one segment. In each segment, with ``s`` the sign of the error at
its start:

* overshoot: the largest excursion past the task, ``max(-s e)``, once the error has
  first crossed zero, to the end of the segment (the usual definition: an excursion
  inside the settling band counts too);
* settling: the last instant ``|e|`` exceeds the band, 2 % of the initial error of the
  segment (at least 1 mm), measured from the segment start; a segment whose task is not
  one constant value (harmonic) never settles;
* tracking window: from the settling instant to the end of the segment; a segment whose
  error never stays inside the band (a task the loop follows with a persistent lag)
  starts its window where the first overshoot lobe ends, at the second zero crossing of
  the error. RMS and max errors are taken over the union of the tracking windows, i.e.
  over every part of the run after a transient.
"""

from __future__ import annotations

import numpy as np

__all__ = ["reference_metrics", "segments"]


def segments(y_g: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index ranges of constant-law parts, split at task jumps.

    A jump through sign(0) = 0 takes two samples; the sample in between belongs to no
    segment.
    """
    if len(y_g) < 2:
        return [(0, len(y_g))]
    d = np.abs(np.diff(y_g))
    # A jump stands out of the task's own sample-to-sample change (a coarsely sampled
    # harmonic task changes by a good part of its range every sample, without jumps).
    jumps = np.flatnonzero((d > 1e-6 + 0.05 * np.ptp(y_g)) & (d > 10.0 * np.median(d))) + 1
    groups: list[list[int]] = []
    for j in jumps:
        if groups and j - groups[-1][-1] <= 1:
            groups[-1].append(int(j))
        else:
            groups.append([int(j)])
    bounds, start = [], 0
    for g in groups:
        bounds.append((start, g[0]))
        start = g[-1]
    if start < len(y_g) - 1 or not groups:
        bounds.append((start, len(y_g)))
    return [(a, b) for a, b in bounds if b - a > 1]


def reference_metrics(t: np.ndarray, y_g: np.ndarray, y: np.ndarray, saturated: np.ndarray) -> dict:
    """Metrics as defined in the module docstring; settling ``None`` if a segment never settles."""
    e = y_g - y
    overshoot, settling, window = 0.0, 0.0, np.zeros(len(t), dtype=bool)
    end_errors = []
    all_settled = True
    for a, b in segments(y_g):
        seg = e[a:b]
        e0 = seg[0] if abs(seg[0]) > 0 else (seg[1] if len(seg) > 1 else 0.0)
        s = np.sign(e0) if e0 != 0 else 1.0
        band = max(0.02 * abs(e0), 1e-3)
        outside = np.flatnonzero(np.abs(seg) > band)
        i_settle = (outside[-1] + 1) if len(outside) else 0
        settling = max(settling, float(t[min(a + i_settle, b - 1)] - t[a]))
        crossed = np.flatnonzero(s * seg <= 0)
        if len(crossed):
            overshoot = max(overshoot, float(np.max(-s * seg[crossed[0]:])))
        settled = i_settle < len(seg) - 1 and bool(np.all(y_g[a:b] == y_g[a]))
        all_settled = all_settled and settled
        if settled:
            start = i_settle
        else:
            crossings = np.flatnonzero(np.diff(np.sign(seg)) != 0)
            start = crossings[1] + 1 if len(crossings) > 1 else len(seg)
        window[a + start:b] = True
        end_errors.append(float(abs(seg[-1])))
    tracked = e[window]
    return {
        "overshoot_m": max(overshoot, 0.0),
        "settling_time_s": settling if all_settled else None,
        "rms_error_m": float(np.sqrt(np.mean(tracked**2))) if len(tracked) else None,
        "max_abs_error_m": float(np.max(np.abs(tracked))) if len(tracked) else None,
        "saturation_fraction": float(np.mean(saturated)),
        "segment_end_errors_m": end_errors,
    }
