"""The headline numbers of README.md and docs/results.md, regenerated from full-length
runs through the built FMUs: a regression guard, so that the docs cannot drift from the
code (the numbers themselves are checked against references elsewhere)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from cosim.master import run_cosimulation
from cosim.study.scenarios import SCENARIOS

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def paper_runs(regulator_fmu, plant_fmu):
    """The paper's two experiments, 100 s at 1 ms, as ``python -m cosim run`` runs them."""
    return {name: run_cosimulation(regulator_fmu, plant_fmu, SCENARIOS[name].config(),
                                   keep_rows=0).metrics
            for name in ("step", "harmonic")}


def _g4(x: float | None) -> str:
    return "never" if x is None else f"{x:.4g}"


def test_the_readme_table_is_what_the_runs_give(paper_runs):
    text = (ROOT / "README.md").read_text()
    for name, m in paper_runs.items():
        row = re.search(rf"^{name} +(.+)$", text, re.M).group(1).split()
        want = [_g4(m.overshoot_m), _g4(m.settling_time_s), _g4(m.rms_error_m),
                _g4(m.max_abs_error_m), _g4(m.saturation_fraction), str(m.steps)]
        assert row == want, name


def test_the_results_page_metrics_are_what_the_runs_give(paper_runs):
    text = (ROOT / "docs" / "results.md").read_text()
    step = re.search(r"^\| step \| ([^|]+) \| ([^|]+) \| ([^|]+) \| ([^|]+) \| ([^|]+) % \| "
                     r"([^|]+) \|", text, re.M).groups()
    m = paper_runs["step"]
    assert [x.strip() for x in step[:5]] == [
        f"{m.overshoot_m:.3f}", f"{m.settling_time_s:.1f}", f"{m.rms_error_m:.3f}",
        f"{m.max_abs_error_m:.3f}", f"{100 * m.saturation_fraction:.1f}"]
    ends = [float(x) for x in step[5].split(",")]
    assert ends == pytest.approx(m.segment_end_errors_m, abs=5e-5, rel=0.03)  # as printed
    harm = re.search(r"^\| harmonic \| ([^|]+) \| [^|]+ \| ([^|]+) \| ([^|]+) \| ([^|]+) % \|",
                     text, re.M).groups()
    h = paper_runs["harmonic"]
    assert h.settling_time_s is None
    assert [x.strip() for x in harm] == [f"{h.overshoot_m:.3f}", f"{h.rms_error_m:.3f}",
                                         f"{h.max_abs_error_m:.3f}",
                                         f"{100 * h.saturation_fraction:.1f}"]


def _marked(text: str) -> str:
    begin = text.index("<!-- compare:begin")
    return text[begin:text.index("<!-- compare:end -->")]


def test_the_compare_tables_are_what_a_fresh_comparison_gives():
    """Every scenario and regulator (40 runs of 100 s) through the plain models, which
    equal the FMUs to 1e-12 (tests/test_closed_loop.py, tests/test_baselines_fmu.py),
    made into rows and the Markdown table by ``cosim.study.compare``'s own functions:
    the table must be identical to the one committed in docs/results.md, and
    docs/overshoot.md's table (the same runs, fewer columns) must agree with it.
    (``python -m cosim compare`` itself is exercised by tests/test_compare.py.)"""
    from cosim.metrics import compute_metrics
    from cosim.plainloop import run_plain
    from cosim.regulators import REGULATORS
    from cosim.study.compare import ComparisonRow, effort, markdown_table

    rows = []
    for s_name in SCENARIOS:
        for r_name, choice in REGULATORS.items():
            result = run_plain(SCENARIOS[s_name].config(choice.parameters), r_name)
            m = compute_metrics(result)
            rows.append(ComparisonRow(s_name, r_name, str(result.info.status), m.overshoot_m,
                                      m.settling_time_s, m.rms_error_m, m.max_abs_error_m,
                                      *effort(result), m.saturation_fraction))
    fresh = markdown_table(rows)
    assert fresh in _marked((ROOT / "docs" / "results.md").read_text())
    label = {"paper law": "LFM, paper", "exit prediction": "LFM + exit prediction"}
    overshoot = (ROOT / "docs" / "overshoot.md").read_text()
    found = re.findall(r"^\| (step|payload) \| (paper law|exit prediction) \| (.+) \|$",
                       overshoot, re.M)
    assert len(found) == 4
    for scenario, regulator, cells in found:
        o, s, rms, sat = (c.strip() for c in cells.split("|"))
        line = re.search(rf"^\| {scenario} \| {re.escape(label[regulator])} \| (.+) \|$",
                         fresh, re.M).group(1).split("|")
        assert [o, s, rms, sat] == [line[0].strip(), line[1].strip(), line[2].strip(),
                                    line[6].strip()], (scenario, regulator)
