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


def test_the_compare_tables_are_what_a_fresh_comparison_gives(fmu_dir, tmp_path):
    """``python -m cosim compare --docs`` over every scenario and regulator (28 runs of
    100 s, about 2 minutes alone here) on a copy of docs/results.md: its marked table
    must come out identical to the committed one, and docs/overshoot.md's table (the
    same runs, fewer columns) must agree with it."""
    import subprocess
    import sys

    docs = tmp_path / "results.md"
    docs.write_text((ROOT / "docs" / "results.md").read_text())
    out = subprocess.run(
        [sys.executable, "-m", "cosim", "compare", "--out", str(tmp_path / "cmp"), "--docs",
         str(docs), "--no-plot", "--quiet", "--fmu-dir", str(fmu_dir)],
        capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr
    fresh = _marked(docs.read_text())
    assert fresh == _marked((ROOT / "docs" / "results.md").read_text())
    label = {"paper law": "LFM, paper", "exit prediction": "LFM + exit prediction"}
    overshoot = (ROOT / "docs" / "overshoot.md").read_text()
    rows = re.findall(r"^\| (step|payload) \| (paper law|exit prediction) \| (.+) \|$",
                      overshoot, re.M)
    assert len(rows) == 4
    for scenario, regulator, cells in rows:
        o, s, rms, sat = (c.strip() for c in cells.split("|"))
        line = re.search(rf"^\| {scenario} \| {re.escape(label[regulator])} \| (.+) \|$",
                         fresh, re.M).group(1).split("|")
        assert [o, s, rms, sat] == [line[0].strip(), line[1].strip(), line[2].strip(),
                                    line[6].strip()], (scenario, regulator)
