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
    return {name: run_cosimulation(regulator_fmu, plant_fmu, SCENARIOS[name].run("lfm").config,
                                   keep_rows=0).metrics
            for name in ("step", "harmonic")}


def _g4(x: float | None) -> str:
    return "never" if x is None else f"{x:.4g}"


def test_the_readme_table_is_what_the_runs_give(paper_runs):
    """The README's copy of the main job's table, as ``run`` prints it: every metric
    cell (the wall time is the machine's) and the status."""
    text = (ROOT / "README.md").read_text()
    for name, m in paper_runs.items():
        row = re.search(rf"^{name} +(.+)$", text, re.M).group(1).split()
        want = [_g4(m.overshoot_m), _g4(m.settling_time_s), _g4(m.rms_error_m),
                _g4(m.max_abs_error_m), _g4(m.saturation_fraction)]
        assert row[:5] == want and row[-1] == "completed", name


def _ends(m) -> str:
    return " / ".join(f"{1000 * x:.1f}" for x in m.segment_end_errors_m)


#: The scenarios of docs/results.md's main table, run with both gains.
MAIN_TABLE = ("step", "harmonic", "step-held", "harmonic-held")


def _check_main_table_row(scenario: str, gains: str, m) -> None:
    """docs/results.md's row of the main table for ``scenario`` and ``gains``, as
    printed there, against the metrics ``m`` of a fresh run."""
    text = (ROOT / "docs" / "results.md").read_text()
    label = "step-held (paper's configuration)" if (scenario, gains) == (
        "step-held", "criterion") else scenario
    row = re.search(rf"^\| {re.escape(label)} \| {gains} \| (.+) \|$", text, re.M)
    assert row is not None, (scenario, gains)
    cells = [c.strip() for c in row.group(1).split("|")]
    assert cells == [f"{m.overshoot_m:.3f}", f"{m.rms_error_m:.3f}",
                     f"{m.max_abs_error_m:.3f}", _ends(m),
                     f"{100 * m.saturation_fraction:.1f} %"], (scenario, gains)


@pytest.mark.parametrize("scenario", MAIN_TABLE)
def test_the_results_page_main_table_with_the_papers_gains_is_what_the_runs_give(scenario):
    """docs/results.md's table of the main job with the paper's gains, through the plain
    models (which equal the FMUs to 1e-12, tests/test_closed_loop.py); the criterion's
    rows are the comparison's LFM runs, checked below."""
    from cosim.metrics import compute_metrics
    from cosim.plainloop import run_plain

    m = compute_metrics(run_plain(SCENARIOS[scenario].run("lfm", gains="paper").config))
    _check_main_table_row(scenario, "paper", m)


def _marked(text: str) -> str:
    begin = text.index("<!-- compare:begin")
    return text[begin:text.index("<!-- compare:end -->")]


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_the_compare_tables_are_what_a_fresh_comparison_gives(scenario):
    """Each scenario with every regulator (4 runs of 100 s; one test a scenario, so that
    the workers share the 44) through the plain models, which equal the FMUs to 1e-12
    (tests/test_closed_loop.py, tests/test_baselines_fmu.py), made into rows and Markdown
    by ``cosim.study.compare``'s own functions: the rows must be those committed in
    docs/results.md, in its order, and docs/overshoot.md's table (the same runs, fewer
    columns) must agree with them, and so must the main table's criterion row of the
    four scenarios it holds. (``python -m cosim compare`` itself is exercised by
    tests/test_compare.py.)"""
    from cosim.metrics import compute_metrics
    from cosim.plainloop import run_plain
    from cosim.regulators import REGULATORS
    from cosim.study.compare import ComparisonRow, effort, markdown_table

    rows = []
    for r_name in REGULATORS:
        result = run_plain(SCENARIOS[scenario].run(r_name).config, r_name)
        m = compute_metrics(result)
        if r_name == "lfm" and scenario in MAIN_TABLE:  # the main table's criterion row
            _check_main_table_row(scenario, "criterion", m)
        rows.append(ComparisonRow(scenario, r_name, str(result.info.status), m.overshoot_m,
                                  m.settling_time_s, m.rms_error_m, m.max_abs_error_m,
                                  *effort(result), m.saturation_fraction))
    fresh = markdown_table(rows).split("\n", 2)[2]  # the rows, without the header
    assert fresh in _marked((ROOT / "docs" / "results.md").read_text())
    label = {"paper law": "LFM, paper", "exit prediction": "LFM + exit prediction"}
    overshoot = (ROOT / "docs" / "overshoot.md").read_text()
    found = re.findall(rf"^\| ({re.escape(scenario)}) \| (paper law|exit prediction) \| (.+) \|$",
                       overshoot, re.M)
    assert len(found) == (2 if scenario in ("step", "payload", "step-held") else 0)
    for _, regulator, cells in found:
        o, s, rms, _, sat = (c.strip() for c in cells.split("|"))
        line = re.search(rf"^\| {scenario} \| {re.escape(label[regulator])} \| (.+) \|$",
                         fresh, re.M).group(1).split("|")
        assert [o, s, rms, sat] == [line[0].strip(), line[1].strip(), line[2].strip(),
                                    line[6].strip()], (scenario, regulator)
