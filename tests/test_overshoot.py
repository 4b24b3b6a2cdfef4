"""Overshoot removal (docs/overshoot.md), through the built FMUs as a user runs them.

The target: with ``exit_prediction`` the overshoot after saturated steps is below
0.05 m on the ``step`` and ``payload`` scenarios and in the paper's configuration, with a
settling time at most 10 % longer than the paper's law.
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


@pytest.mark.parametrize("scenario", ["step", "payload", "step-held"])
def test_exit_prediction_removes_the_overshoot(regulator_fmu, plant_fmu, scenario):
    sc = SCENARIOS[scenario]

    def run(controller: str):
        res = run_cosimulation(regulator_fmu, plant_fmu, sc.run(controller).config,
                               progress=False)
        assert res.completed
        return res, compute_metrics(res)

    _, m_paper = run("lfm")
    fixed, m_fixed = run("lfm-exit")
    # The targets (docs/overshoot.md), with the criterion's gains: the paper's law
    # overshoots (measured 0.0219 m on step, 0.447 m on payload after the climb it cannot
    # finish, 0.134 m in the paper's configuration), exit prediction removes it (the
    # target is below 5 cm; measured 0.000 / 0.000 / 0.008 m), settling no longer than
    # 10 % more (measured 16.2 s against 17.6 s on step; payload never settles, with
    # either, out of thrust for its climb).
    assert m_paper.overshoot_m > 0.015
    assert _peak_past_task(fixed) < 0.01
    assert m_fixed.overshoot_m < 0.01
    if scenario == "payload":
        assert m_paper.settling_time_s is None and m_fixed.settling_time_s is None
    else:
        assert m_fixed.settling_time_s <= 1.10 * m_paper.settling_time_s
    # Each end of a half-period is reached at least as precisely as with the paper's law
    # (measured 6.1 mm at worst against 9.0 mm on step; payload's unreachable climb
    # aside).
    ends = [(a, b) for a, b in zip(m_fixed.segment_end_errors_m, m_paper.segment_end_errors_m,
                                   strict=True) if b < 1.0]
    assert all(a <= b + 1e-4 for a, b in ends)
