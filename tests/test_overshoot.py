"""Overshoot removal (docs/overshoot.md), through the built FMUs as a user runs them.

Target of the issue: with ``exit_prediction`` the overshoot after saturated steps is
below 0.05 m on the ``step`` and ``payload`` scenarios, with a settling time at most 10 %
longer than the paper's law.
"""

from __future__ import annotations

import numpy as np
import pytest
from reference_metrics import segments

from cosim.master import run_cosimulation
from cosim.metrics import compute_metrics
from cosim.study.scenarios import SCENARIOS


def _peak_past_task(result) -> float:
    """Largest excursion beyond the task after each step, over the whole segment."""
    e = result["y_g"] - result["y"]
    worst = 0.0
    for a, b in segments(result["y_g"]):
        seg = e[a:b]
        s = np.sign(seg[0] if seg[0] != 0 else seg[1])
        worst = max(worst, float(np.max(-s * seg)))
    return worst


@pytest.mark.parametrize("scenario", ["step", "payload"])
def test_exit_prediction_removes_the_overshoot(regulator_fmu, plant_fmu, scenario):
    sc = SCENARIOS[scenario]

    def run(on: bool):
        cfg = sc.config({"exit_prediction": on})
        res = run_cosimulation(regulator_fmu, plant_fmu, cfg, progress=False)
        assert res.completed
        return res, compute_metrics(res)

    _, m_paper = run(False)
    fixed, m_fixed = run(True)
    # Issue 8's acceptance targets (docs/overshoot.md), on the towed plant with the
    # refitted thruster (issue 13): the paper's overshoot is there, smaller than on the
    # plant before (measured 0.0426 m against 0.219 m), exit prediction removes it
    # (measured 0.000 m; the target was below 5 cm) with settling at most 10 % longer
    # (measured 20.7 s against 22.5 s: shorter).
    assert m_paper.overshoot_m > 0.03
    assert _peak_past_task(fixed) < 0.01
    assert m_fixed.overshoot_m < 0.01
    assert m_fixed.settling_time_s <= 1.10 * m_paper.settling_time_s
    # Each end of a half-period is reached as precisely as with the paper's law (measured
    # 23.1 mm at worst against 43.2 mm).
    assert max(m_fixed.segment_end_errors_m) <= max(m_paper.segment_end_errors_m)
