"""What a newcomer meets in the first hour, as they meet it: the default run's output and
its table, the messages of wrong input, a campaign parameter that cannot act, where the
FMUs are built, the campaign's progress and its ETA."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys

from patience import hang_guard

from cosim.progress import Counter


def _cli(*args, cwd=None, timeout=60.0):
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=hang_guard(timeout))


def test_a_default_run_keeps_a_row_every_10_ms_and_says_so(tmp_path, fmu_dir):
    """100 rows a second (what the figures need) unless --output-interval says otherwise;
    the metrics still come from every step (their "steps"); the table fits 100 columns
    and carries each scenario's status, the JSON its status at the top level."""
    out = _cli("run", "--scenario", "step", "--duration", "2", "--no-plot", "--out",
               str(tmp_path / "a"), "--fmu-dir", str(fmu_dir))
    assert out.returncode == 0, out.stderr
    rows = (tmp_path / "a" / "lfm" / "step.csv").read_text().splitlines()
    assert len(rows) == 1 + 201 and rows[3].startswith("0.02,")
    assert "CSV: a row every 10 ms; metrics from every step" in out.stdout.splitlines()[-1]
    report = json.loads((tmp_path / "a" / "lfm" / "step.json").read_text())
    assert report["status"] == "completed" and report["steps"] == 2000
    assert report["run"]["output_interval_s"] == 0.01
    head, row = out.stdout.splitlines()[:2]
    assert head.split()[0] == "scenario" and head.split()[-1] == "status"
    assert row.split()[0] == "step" and row.split()[-1] == "completed"
    assert max(len(line) for line in out.stdout.splitlines()[:-1]) <= 100, out.stdout

    every = _cli("run", "--scenario", "step", "--duration", "0.005", "--no-plot", "--out",
                 str(tmp_path / "b"), "--fmu-dir", str(fmu_dir))
    assert every.returncode == 0, every.stderr
    assert len((tmp_path / "b" / "lfm" / "step.csv").read_text().splitlines()) == 1 + 6
    assert "CSV: every step" in every.stdout


def test_wrong_input_is_named_as_what_it_is(tmp_path, fmu_dir):
    """--dt that is not a whole number of control periods blames --dt, not the duration;
    a Boolean's accepted spellings are listed; an open bound is shown open."""
    dt = _cli("run", "--dt", "0.0015", "--out", str(tmp_path), "--fmu-dir", str(fmu_dir))
    assert dt.returncode == 2
    assert dt.stderr.strip() == ("error: --dt 0.0015 s is invalid: valid are whole multiples "
                                 "of the regulator's T_delta = 0.001 s"), dt.stderr
    boolean = _cli("run", "--set", "plant.towed=maybe", "--out", str(tmp_path), "--fmu-dir",
                   str(fmu_dir))
    assert boolean.returncode == 2 and "use true, false, 1 or 0" in boolean.stderr
    eta = _cli("campaign", "--vary", "plant.eta_T=uniform:-1:1", "--out", str(tmp_path / "c"),
               "--fmu-dir", str(fmu_dir))
    assert eta.returncode == 2 and "plant.eta_T's valid range (0, 2]" in eta.stderr, eta.stderr
    assert not (tmp_path / "c").exists()


def test_a_varied_parameter_that_cannot_act_is_said_in_the_output_and_the_report(
        tmp_path, fmu_dir):
    """The payload is captured at 60 s: in 1 s runs its mass cannot change anything. The
    command warns and the report opens with the same warning; the phases without runs
    (the workers' start, the report) are announced."""
    out = _cli("campaign", "--controller", "lfm", "--vary", "plant.m_payload=uniform:0:60",
               "--samples", "2", "--duration", "1", "--workers", "1", "--out",
               str(tmp_path / "c"), "--fmu-dir", str(fmu_dir), timeout=90)
    assert out.returncode == 0, out.stderr
    warning = ("plant.m_payload acts from plant.t_payload = 60 s, not within scenario "
               "step's 1 s runs: it cannot change them")
    assert f"warning: {warning}" in out.stderr
    assert "campaign: starting 1 local Dask workers" in out.stderr
    assert "campaign: writing runs.csv and the report" in out.stderr
    assert f"**Warning:** {warning}" in (tmp_path / "c" / "report.md").read_text()
    assert any(warning in w for w in
               json.loads((tmp_path / "c" / "report.json").read_text())["warnings"])


def test_a_run_from_another_folder_says_where_it_builds_the_fmus(tmp_path):
    """From a folder without fmus/ (and no $ROV_COSIM_FMUS), run builds into ./fmus there:
    its first line names that folder whole, and how to choose another."""
    env = {k: v for k, v in os.environ.items() if k != "ROV_COSIM_FMUS"}
    out = subprocess.run([sys.executable, "-m", "cosim", "run", "--scenario", "step",
                          "--duration", "0.01", "--no-plot"], capture_output=True, text=True,
                         cwd=tmp_path, env=env, timeout=hang_guard(120))
    assert out.returncode == 0, out.stderr
    first = out.stderr.splitlines()[0]
    assert first == (f"building the project's FMUs into {tmp_path / 'fmus'} (--fmu-dir DIR "
                     "or $ROV_COSIM_FMUS chooses another folder)"), first
    assert (tmp_path / "fmus" / "RovPlant.fmu").is_file()


def test_the_campaign_eta_counts_from_the_first_finished_run():
    """Workers take 30 s to start, then a run ends every 2 s: after the first run no
    rate is claimed; after the third the ETA is 2 s a run for the 7 left (14 s), not
    the 50 s a run that counting from the start would give."""
    now = [0.0]
    stream = io.StringIO()
    counter = Counter("campaign", 10, stream=stream, tty=False, plain_every=0.0,
                      clock=lambda: now[0])
    counter.begin(10)
    for t in (30.0, 32.0, 34.0):
        now[0] = t
        counter()
    lines = stream.getvalue().splitlines()
    assert lines[0] == "campaign: 1/10 runs"
    assert lines[2] == "campaign: 3/10 runs, 30 runs/min, ETA 14 s", lines
