"""``python -m cosim compare`` and the named scenarios, from the command line."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

from cosim.gains import gains_for
from cosim.regulators import REGULATORS
from cosim.study.compare import DOCS_BEGIN, DOCS_END
from cosim.study.scenarios import LFM, SCENARIOS
from plant.presets import preset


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
        assert report["controller"] == controller and report["preset"] == SCENARIOS[name].preset
        assert report["run"]["plant_parameters"] == (
            preset(SCENARIOS[name].preset) | SCENARIOS[name].plant_parameters)
        assert report["run"]["noise_std_m"] == SCENARIOS[name].noise_std
        if controller in LFM:  # the criterion's gains, for the scenario's preset
            gains = gains_for("criterion", preset(SCENARIOS[name].preset))
            assert report["gains"]["source"] == "criterion"
            assert (report["gains"]["k"], report["gains"]["h"]) == (gains.k, gains.h)
            assert report["run"]["regulator_parameters"]["k"] == gains.k
        else:
            assert report["gains"] is None


def test_unknown_controller_is_a_usage_error(tmp_path, fmu_dir):
    run = _cli("compare", "--controller", "fuzzy", "--out", str(tmp_path), fmu_dir=fmu_dir)
    assert run.returncode == 2 and "fuzzy" in run.stderr and "Traceback" not in run.stderr


def _docs_with(tmp_path, note: str):
    """A docs file whose marked table holds made-up rows (``x`` cells) under ``note``."""
    docs = tmp_path / "results.md"
    head = ("| scenario | regulator | overshoot (m) | settling (s) | RMS error (m) | "
            "max error (m) | RMS u | u variation (1/s) | saturated | status |\n"
            "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |\n")
    made_up = [f"| {s} | {REGULATORS[r].label} | x | x | x | x | x | x | x | made up |"
               for s in ("step", "harmonic") for r in ("lfm", "pid")]
    docs.write_text(f"# Results\n\n{DOCS_BEGIN}\n{note}\n\n{head}" + "\n".join(made_up)
                    + f"\n{DOCS_END}\n\nText after.\n")
    return docs, made_up


NOTE_3S = ("Measured by `python -m cosim compare` (3 s per run at T_delta = 1 ms; figures in "
           "`results/compare/`).")


def test_compare_docs_for_a_subset_updates_only_its_rows(tmp_path, fmu_dir):
    docs, made_up = _docs_with(tmp_path, NOTE_3S)
    run = _cli("compare", "--duration", "3", "--scenario", "step", "--controller", "pid",
               "--no-plot", "--out", str(tmp_path / "c"), "--docs", str(docs), fmu_dir=fmu_dir)
    assert run.returncode == 0, run.stderr
    text = docs.read_text()
    lines = [x for x in text.splitlines() if x.startswith("| step") or x.startswith("| harm")]
    assert lines[0] == made_up[0] and lines[2:] == made_up[2:]  # step/LFM, harmonic kept
    assert lines[1].startswith("| step | PID | ") and lines[1].endswith("| completed |")
    assert text.endswith(f"{DOCS_END}\n\nText after.\n") and text.count(DOCS_BEGIN) == 1


def test_compare_docs_refused_before_running(tmp_path, fmu_dir):
    """A table measured otherwise that a subset would leave beside new rows, and a file
    that is not UTF-8 (before: found after all the runs): exit 2, nothing run."""
    docs, _ = _docs_with(tmp_path, NOTE_3S.replace("3 s", "100 s"))
    out = tmp_path / "c"
    run = _cli("compare", "--duration", "3", "--scenario", "step", "--controller", "pid",
               "--out", str(out), "--docs", str(docs), fmu_dir=fmu_dir)
    assert run.returncode == 2 and "its table was measured otherwise" in run.stderr, run.stderr
    assert not out.exists()
    docs.write_bytes(b"# R\xe9sultats\n")
    run = _cli("compare", "--duration", "3", "--out", str(out), "--docs", str(docs),
               fmu_dir=fmu_dir)
    assert run.returncode == 2 and "not UTF-8 text" in run.stderr, run.stderr
    assert not out.exists()
