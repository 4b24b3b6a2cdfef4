"""``python -m cosim compare`` and the named scenarios, from the command line."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

from cosim.regulators import REGULATORS
from cosim.study.compare import DOCS_BEGIN, DOCS_END
from cosim.study.scenarios import SCENARIOS


def _cli(*args, fmu_dir):
    return subprocess.run([sys.executable, "-m", "cosim", *args, "--fmu-dir", str(fmu_dir)],
                          capture_output=True, text=True)


def test_compare_writes_table_figures_and_docs_section(tmp_path, fmu_dir):
    docs = tmp_path / "results.md"
    docs.write_text("# Results\n\nText before.\n")
    out = tmp_path / "compare"
    args = ("compare", "--duration", "12", "--scenario", "step", "--scenario", "noise",
            "--out", str(out), "--docs", str(docs))
    run = _cli(*args, fmu_dir=fmu_dir)
    assert run.returncode == 0, run.stderr
    with (out / "table.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["scenario"], r["regulator"]) for r in rows] == [
        (s, r) for s in ("step", "noise") for r in REGULATORS]
    for r in rows:
        assert r["status"] == "completed"
        assert 0.0 < float(r["effort_rms_u"]) <= 1.0  # |u| <= 1, the regulators' limits
    # Noise on y makes the regulators that amplify it (LFM's k e, PID's derivative) move u
    # far more than the inverse-dynamics one, which is given the true speed.
    tv = {(r["scenario"], r["regulator"]): float(r["u_variation_per_s"]) for r in rows}
    # Regression guard: 2000-fold over 100 s (docs/results.md: 301 against 0.15 per s).
    assert tv["noise", "lfm"] > 20 * tv["step", "lfm"]
    assert (out / "step.png").stat().st_size > 10_000 and (out / "noise.png").is_file()
    assert json.loads((out / "compare.json").read_text())["duration_s"] == 12.0
    text = docs.read_text()
    assert text.startswith("# Results\n\nText before.\n")
    assert text.count(DOCS_BEGIN) == 1 and "| step | LFM + exit prediction |" in text
    # A second run replaces the section instead of adding one.
    assert _cli(*args, fmu_dir=fmu_dir).returncode == 0
    assert docs.read_text().count(DOCS_BEGIN) == 1 and docs.read_text().count(DOCS_END) == 1


def test_every_scenario_runs_by_name_with_every_controller(tmp_path, fmu_dir):
    for i, name in enumerate(SCENARIOS):
        controller = list(REGULATORS)[i % len(REGULATORS)]
        run = _cli("run", "--scenario", name, "--controller", controller, "--duration", "2",
                   "--no-plot", "--out", str(tmp_path), fmu_dir=fmu_dir)
        assert run.returncode == 0, (name, run.stderr)
        report = json.loads((tmp_path / controller / f"{name}.json").read_text())
        assert report["controller"] == controller
        assert report["run"]["plant_parameters"] == {
            k: v for k, v in SCENARIOS[name].plant_parameters.items()}
        assert report["run"]["noise_std_m"] == SCENARIOS[name].noise_std


def test_unknown_controller_is_a_usage_error(tmp_path, fmu_dir):
    run = _cli("compare", "--controller", "fuzzy", "--out", str(tmp_path), fmu_dir=fmu_dir)
    assert run.returncode == 2 and "fuzzy" in run.stderr and "Traceback" not in run.stderr
