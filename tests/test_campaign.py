"""Campaigns: the specification and its checks, the designs, small real campaigns on a
local Dask cluster and on a cluster of separate ``dask scheduler`` / ``dask worker``
processes, resuming, killing, refused samples and the report."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cli_lines import PROGRESS
from patience import hang_guard

from cosim.campaign.sampling import design_points, samples
from cosim.campaign.spec import CampaignSpec, parse_derive, parse_vary
from cosim.config import RunConfig
from cosim.errors import ConfigError
from cosim.master import run_cosimulation
from cosim.outputs import OutputFolder
from cosim.regulators import REGULATORS

#: The small campaign of the tests: 2 regulators x 6 samples x 5 s (12 runs). Payload,
#: thrust and noise only: none changes the tether, so no run waits for a tether table.
SMALL = ["--controller", "lfm", "--controller", "pid",
         "--vary", "plant.m_payload=uniform:0:60", "--vary", "plant.eta_T=uniform:0.7:1.0",
         "--vary", "run.noise_std=choice:0,0.01,0.02",
         "--derive", "plant.W_payload=3.107*plant.m_payload",
         "--samples", "6", "--duration", "5", "--seed", "7"]
METRIC_COLUMNS = ("overshoot_m", "settling_time_s", "rms_error_m", "max_abs_error_m",
                  "saturation_fraction", "segment_end_errors_m", "steps", "status")


def _cli(*args, timeout=30.0, **kw):
    """``python -m cosim campaign ARGS``; ``timeout`` is the wait's quiet cost (s), a
    hang guard scales it."""
    return subprocess.run([sys.executable, "-m", "cosim", "campaign", *args],
                          capture_output=True, text=True, timeout=hang_guard(timeout), **kw)


def _rows(db: Path) -> dict[str, dict]:
    with sqlite3.connect(db) as c:
        c.row_factory = sqlite3.Row
        return {r["run_id"]: dict(r) for r in c.execute("SELECT * FROM runs")}


def _small_spec() -> CampaignSpec:
    return CampaignSpec(controllers=("lfm", "pid"),
                        vary=tuple(map(parse_vary, ("plant.m_payload=uniform:0:60",
                                                    "plant.eta_T=uniform:0.7:1.0",
                                                    "run.noise_std=choice:0,0.01,0.02"))),
                        derive=(parse_derive("plant.W_payload=3.107*plant.m_payload"),),
                        samples=6, duration=5.0, seed=7)


# -- specification and designs -------------------------------------------------------------

@pytest.mark.parametrize("item, needle", [
    ("plant.m_payload", "expected FMU.NAME=KIND:ARGS"),
    ("m_payload=uniform:0:1", "is not FMU.NAME"),
    ("plant.m_payload=beta:1:2", "unknown distribution 'beta'"),
    ("plant.m_payload=uniform:5:1", "empty or inverted"),
    ("plant.m_payload=uniform:1:1", "empty or inverted"),
    ("plant.m_payload=uniform:0", "expected uniform:LO:HI"),
    ("plant.m_payload=normal:1:0", "SD = 0 is invalid"),
    ("plant.m_payload=choice:3", "at least two values"),
    ("plant.m_payload=uniform:0:nan", "not a finite number"),
    ("run.seed=fixed:1", "run has no parameter 'seed'"),
])
def test_malformed_vary_is_refused_naming_it(item, needle):
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(")):
        parse_vary(item)


def test_latin_hypercube_puts_one_point_in_each_stratum_and_repeats_with_its_seed():
    p = design_points(20, 3, "lhs", seed=3)
    for j in range(3):  # the defining property of a Latin hypercube
        assert sorted(np.floor(p[:, j] * 20).astype(int)) == list(range(20))
    assert np.array_equal(p, design_points(20, 3, "lhs", seed=3))
    assert not np.array_equal(p, design_points(20, 3, "lhs", seed=4))
    for design in ("sobol", "random"):
        q = design_points(16, 2, design, seed=1)
        assert q.shape == (16, 2) and np.all((q >= 0) & (q < 1))
        assert np.array_equal(q, design_points(16, 2, design, seed=1))


def test_samples_map_the_design_through_each_distribution():
    spec = CampaignSpec(vary=tuple(map(parse_vary, (
        "plant.m_payload=uniform:10:20", "plant.L_c=choice:50,60,70", "plant.eta_T=fixed:0.8",
        "plant.v0=normal:0:0.1"))), derive=(parse_derive("plant.W_payload=2*plant.m_payload"),),
        samples=30, seed=1)
    s = samples(spec)
    assert len(s) == 30 and len(spec.dimensions) == 3  # fixed takes no coordinate
    m = np.array([x["plant.m_payload"] for x in s])
    assert sorted(np.floor((m - 10) / 10 * 30).astype(int)) == list(range(30))  # one a stratum
    assert {x["plant.L_c"] for x in s} == {50.0, 60.0, 70.0}
    assert {x["plant.eta_T"] for x in s} == {0.8}
    assert all(x["plant.W_payload"] == 2 * x["plant.m_payload"] for x in s)
    # LHS on the normal: 30 strata of its CDF, so its sample quantiles are the design's.
    v = np.sort([x["plant.v0"] for x in s])
    assert abs(np.median(v)) < 0.02 and 0.07 < np.std(v) < 0.13


@pytest.mark.parametrize("args, needle", [
    (["--vary", "plant.nope=uniform:0:1"], "plant has no parameter 'nope'; valid names:"),
    (["--vary", "regulator.k=uniform:0:1", "--controller", "pid"],
     "regulator has no parameter 'k'"),
    (["--vary", "plant.eta_T=uniform:0.5:2.5"], "outside plant.eta_T's valid range (0, 2]"),
    (["--vary", "plant.m_payload=uniform:-5:5"], "outside plant.m_payload's valid range [0, inf)"),
    (["--vary", "plant.m_payload=uniform:9:1"], "empty or inverted"),
    (["--samples", "0"], "must be >= 1"),
    (["--derive", "plant.W_payload=2*plant.m_payload"], "plant.m_payload is not varied"),
    (["--scheduler", "tcp://127.0.0.1:9", "--workers", "2"], "not allowed with argument"),
])
def test_bad_campaigns_are_one_line_exit_2_before_any_run(args, needle, fmu_dir, tmp_path):
    out = _cli(*args, "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "c"))
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len([x for x in lines if x.startswith("error:")]) == 1 and needle in out.stderr
    assert all(x.startswith("error:") or PROGRESS.match(x) for x in lines), out.stderr
    assert not (tmp_path / "c").exists()


def test_a_normal_that_can_leave_the_range_is_a_warning(fmu_dir):
    from cosim.campaign.run import prepare

    spec = CampaignSpec(vary=(parse_vary("plant.eta_T=normal:0.9:0.5"),), samples=2)
    warnings = prepare(spec, fmu_dir).warnings
    assert len(warnings) == 1 and "recorded as failed" in warnings[0]


def test_a_bad_spec_file_is_refused_naming_it(fmu_dir, tmp_path):
    bad = tmp_path / "bad.toml"
    for text, needle in (("[campaign\n", "not valid TOML"), ("x = 1\n", "no [campaign] table"),
                         ("[campaign]\nsample = 3\n", "unknown key(s) ['sample']")):
        bad.write_text(text)
        out = _cli("--spec", str(bad), "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "c"))
        assert out.returncode == 2 and str(bad) in out.stderr and needle in out.stderr, out.stderr


def test_an_unreachable_scheduler_is_exit_2_after_the_connect_timeout(fmu_dir, tmp_path):
    def timed(address: str, out: str) -> tuple[subprocess.CompletedProcess, float]:
        t0 = time.monotonic()
        res = _cli(*SMALL, "--scheduler", address, "--connect-timeout", "3",
                   "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / out), timeout=6)
        return res, time.monotonic() - t0

    # An address of an unknown scheme fails at the same point without waiting: its wall
    # time is the command's own start-up, measured here because a loaded machine
    # stretches it (2 s quiet, 14 s seen beside a mutation run).
    fast, startup_s = timed("bogus://x", "a")
    assert fast.returncode == 2 and "only tcp:// is supported" in fast.stderr, fast.stderr
    out, wall_s = timed("tcp://127.0.0.1:9", "b")  # nothing listens on port 9
    assert out.returncode == 2 and "no Dask scheduler answered within 3 s" in out.stderr, \
        out.stderr
    # 3 s of retries, plus up to half a start-up more: two start-ups on one loaded machine
    # differ that much (a guard); never less than the 3 s given.
    assert wall_s >= 3.0
    assert wall_s - startup_s < 3.0 + 0.5 * startup_s + 2.0
    # Checked before anything is written: no output folder, no results file, no lock.
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_the_connect_timeout_is_checked_like_every_number(tmp_path):
    res = _cli(*SMALL, "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "0",
               "--out", str(tmp_path / "c"), timeout=6)
    assert res.returncode == 2 and "--connect-timeout" in res.stderr and "> 0" in res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "c").exists()


# -- real campaigns --------------------------------------------------------------------------

@pytest.fixture(scope="session")  # once a worker: its tests may not run together
def small_campaign(fmu_dir, tmp_path_factory):
    """The small campaign run once, uninterrupted, on a local cluster of 2 workers, with
    a temp folder of its own beside ``out`` (``tmp``)."""
    out = tmp_path_factory.mktemp("campaign") / "small"
    (out.parent / "tmp").mkdir()
    res = _cli(*SMALL, "--workers", "2", "--fmu-dir", str(fmu_dir), "--out", str(out),
               env=os.environ | {"TMPDIR": str(out.parent / "tmp")})
    assert res.returncode == 0, res.stderr
    return out, res


def test_a_campaign_leaves_nothing_in_the_temp_folder(small_campaign):
    # Dask's scheduler made $TMPDIR/dask-scratch-space and left it, until it was given
    # the campaign's own temporary folder.
    out, _ = small_campaign
    assert list((out.parent / "tmp").iterdir()) == []


def test_a_small_campaign_has_a_row_per_run_with_the_sampled_values(small_campaign, fmu_dir):
    out, res = small_campaign
    rows = _rows(out / "results.sqlite")
    assert len(rows) == 12 and {r["status"] for r in rows.values()} == {"completed"}
    expected = samples(_small_spec())
    for r in rows.values():
        want = expected[r["sample_index"]]
        for name, value in want.items():
            assert r[name] == value, (name, r["sample_index"])
    pairs = {}
    for r in rows.values():  # paired: each sample's regulators saw the same parameters
        pairs.setdefault(r["sample_index"], set()).add(r["controller"])
    assert all(v == {"lfm", "pid"} for v in pairs.values())
    assert "12 to run" in res.stderr and (out / "runs.csv").is_file()


def test_a_campaign_row_equals_the_same_run_through_the_master(small_campaign, fmu_dir):
    """Independent of Dask, the store and the pool: one sample rerun by hand."""
    out, _ = small_campaign
    row = next(r for r in _rows(out / "results.sqlite").values()
               if r["sample_index"] == 3 and r["controller"] == "pid")
    from cosim.study.scenarios import SCENARIOS

    plant = {n: row[f"plant.{n}"] for n in ("m_payload", "eta_T", "W_payload")}
    config = SCENARIOS["step"].config(REGULATORS["pid"].parameters, plant, duration=5.0)
    config = RunConfig(**{**config.__dict__, "noise_std": row["run.noise_std"]})
    m = run_cosimulation(fmu_dir / "PidRegulator.fmu", fmu_dir / "RovPlant.fmu", config,
                         keep_rows=0).metrics
    assert row["overshoot_m"] == m.overshoot_m and row["rms_error_m"] == m.rms_error_m
    assert json.loads(row["segment_end_errors_m"]) == m.segment_end_errors_m


def test_a_second_invocation_runs_nothing(small_campaign, fmu_dir):
    out, _ = small_campaign
    before = _rows(out / "results.sqlite")
    again = _cli(*SMALL, "--workers", "2", "--fmu-dir", str(fmu_dir), "--out", str(out))
    assert again.returncode == 0 and "12 already in" in again.stderr and "0 to run" in again.stderr
    assert _rows(out / "results.sqlite") == before


def test_the_report_agrees_with_the_database(small_campaign):
    out, _ = small_campaign
    rows = list(_rows(out / "results.sqlite").values())
    report = json.loads((out / "report.json").read_text())
    for ctrl in ("lfm", "pid"):
        g = report["groups"]["step"][ctrl]
        over = sorted(r["overshoot_m"] for r in rows if r["controller"] == ctrl)
        # Inverted-CDF percentiles of 6 values: p50 is the 3rd, p5 the 1st, p95 the 6th.
        assert g["percentiles"]["overshoot_m"] == {"p5": over[0], "p50": over[2], "p95": over[5]}
        assert g["runs"] == 6 and g["failed"] == 0
        meets = sum(r["overshoot_m"] <= 0.05 and r["settling_time_s"] is not None
                    and r["settling_time_s"] <= 20 for r in rows if r["controller"] == ctrl)
        assert g["p_spec"] == meets / 6
    text = (out / "report.md").read_text()
    assert "## step" in text and "| lfm | 6 | 0 |" in text
    for fig in ("report.ecdf-step.png", "report.scatter-step.png"):
        assert (out / fig).stat().st_size > 10_000 and fig in text


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out += [int(x) for x in text]
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}").exists() and "Z" not in Path(f"/proc/{pid}/stat").read_text().split()[2]


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGKILL])
def test_a_killed_campaign_resumes_to_the_uninterrupted_results(small_campaign, fmu_dir,
                                                                  tmp_path, signum):
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "campaign", *SMALL, "--workers", "1",
                             "--fmu-dir", str(fmu_dir), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    db = out / "results.sqlite"
    deadline = time.monotonic() + hang_guard(6)
    while time.monotonic() < deadline:  # until the first rows are in
        if db.exists():
            try:
                if len(_rows(db)) >= 2:
                    break
            except sqlite3.OperationalError:
                pass
        time.sleep(0.2)
    workers = _children(proc.pid)
    proc.send_signal(signum)
    proc.communicate(timeout=hang_guard(3))
    assert proc.returncode == (128 + signum if signum != signal.SIGKILL else -signum)
    gone = time.monotonic() + hang_guard(2.0)  # the workers' own death watch
    while any(_alive(w) for w in workers) and time.monotonic() < gone:
        time.sleep(0.05)
    assert not [w for w in workers if _alive(w)], "a worker outlived the campaign"
    partial = _rows(db)
    assert 2 <= len(partial) < 12  # the 2 waited for, and not all 12: stopped part-way
    again = _cli(*SMALL, "--workers", "1", "--fmu-dir", str(fmu_dir), "--out", str(out))
    assert again.returncode == 0, again.stderr
    assert f"{len(partial)} already in" in again.stderr
    whole = _rows(small_campaign[0] / "results.sqlite")
    resumed = _rows(db)
    assert resumed.keys() == whole.keys()
    for run_id, r in resumed.items():
        assert {c: r[c] for c in METRIC_COLUMNS} == {c: whole[run_id][c] for c in METRIC_COLUMNS}


def test_a_resume_runs_exactly_the_missing_runs(small_campaign, fmu_dir, tmp_path):
    """Counted: the runs a resume executes (each arriving row) are none on a complete
    campaign, and exactly the deleted ones after three rows are removed; the rows that
    stayed are not written again (their SQLite rowids unchanged)."""
    import shutil

    from cosim.campaign.run import prepare, run_campaign

    out = tmp_path / "resumed"
    shutil.copytree(small_campaign[0], out)
    prepared = prepare(_small_spec(), fmu_dir)
    ran, started = [], []

    def resume():
        ran.clear()
        started.clear()
        run_campaign(prepared, out, workers=1, on_row=lambda row: ran.append(row["run_id"]),
                     on_start=lambda todo, skipped: started.append((todo, skipped)))

    resume()
    assert ran == [] and started == [(0, 12)]
    db = out / "results.sqlite"
    with sqlite3.connect(db) as c:
        ids = [r[0] for r in c.execute("SELECT run_id FROM runs ORDER BY run_id")]
        gone = ids[1:4]
        c.executemany("DELETE FROM runs WHERE run_id = ?", [(i,) for i in gone])
        kept = dict(c.execute("SELECT run_id, rowid FROM runs"))
    resume()
    assert sorted(ran) == sorted(gone) and started == [(3, 9)]
    with sqlite3.connect(db) as c:
        after = dict(c.execute("SELECT run_id, rowid FROM runs"))
    assert {i: after[i] for i in kept} == kept and len(after) == 12


def test_a_sample_the_fmu_refuses_is_a_failed_row_and_the_campaign_completes(fmu_dir, tmp_path):
    out = tmp_path / "refused"
    # L_c = 9 m is shorter than the 10 m trim depth of the towed ROV: the plant refuses
    # it when initialization ends. 60 m runs.
    res = _cli("--controller", "lfm", "--vary", "plant.L_c=choice:9,60", "--samples", "2",
               "--duration", "2", "--workers", "1", "--fmu-dir", str(fmu_dir), "--out", str(out))
    assert res.returncode == 0, res.stderr
    rows = sorted(_rows(out / "results.sqlite").values(), key=lambda r: r["plant.L_c"])
    assert [r["status"] for r in rows] == ["failed", "completed"]
    assert "trim_depth = 10.0 m is invalid: valid is [0, L_c = 9)" in rows[0]["error"]
    assert rows[0]["overshoot_m"] is None
    # Its wall time is the refusal's own: under a second here, never a clock reading.
    assert 0.0 <= rows[0]["wall_time_s"] < 60.0
    assert "| lfm | 2 | 1 |" in (out / "report.md").read_text()


def test_a_busy_or_damaged_results_folder_is_refused_untouched(fmu_dir, tmp_path):
    out = tmp_path / "busy"
    with OutputFolder(out):
        res = _cli(*SMALL, "--workers", "1", "--fmu-dir", str(fmu_dir), "--out", str(out))
    assert res.returncode == 2 and "is in use by process" in res.stderr, res.stderr
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    (damaged / "results.sqlite").write_bytes(b"not a database" * 100)
    res = _cli(*SMALL, "--workers", "1", "--fmu-dir", str(fmu_dir), "--out", str(damaged))
    assert res.returncode == 2 and str(damaged / "results.sqlite") in res.stderr, res.stderr
    assert (damaged / "results.sqlite").read_bytes() == b"not a database" * 100


def test_a_folder_of_another_campaign_is_refused(small_campaign, fmu_dir):
    out, _ = small_campaign
    before = _rows(out / "results.sqlite")
    other = _cli(*SMALL[:-2], "--seed", "8", "--workers", "1", "--fmu-dir", str(fmu_dir),
                 "--out", str(out))
    assert other.returncode == 2 and "holds campaign" in other.stderr, other.stderr
    assert _rows(out / "results.sqlite") == before


@pytest.fixture
def dask_cluster(tmp_path):
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, stopped after."""
    sched_file = tmp_path / "scheduler.json"
    # DASK_TEMPORARY_DIRECTORY: else a dask-scratch-space folder is left in /tmp.
    env = os.environ | {"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "1",
                        "DASK_TEMPORARY_DIRECTORY": str(tmp_path),
                        "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}
    bindir = Path(sys.executable).parent
    procs = [subprocess.Popen([str(bindir / "dask"), "scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--no-dashboard", "--scheduler-file",
                               str(sched_file)], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)]
    try:
        deadline = time.monotonic() + hang_guard(3)
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        for _ in range(2):
            procs.append(subprocess.Popen(
                [str(bindir / "dask"), "worker", address, "--nthreads", "1", "--nworkers", "1",
                 "--no-dashboard", "--host", "127.0.0.1", "--local-directory", str(tmp_path)],
                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                start_new_session=True))
        from dask.distributed import Client

        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=hang_guard(3))
        yield address, procs
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=hang_guard(1.5))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def test_the_same_campaign_on_a_real_cluster_gives_the_same_rows(small_campaign, fmu_dir,
                                                                 tmp_path, dask_cluster):
    address, _ = dask_cluster
    out = tmp_path / "cluster"
    res = _cli(*SMALL, "--scheduler", address, "--fmu-dir", str(fmu_dir), "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert "on 2 workers" in res.stdout
    local, remote = _rows(small_campaign[0] / "results.sqlite"), _rows(out / "results.sqlite")
    assert remote.keys() == local.keys()
    for run_id, r in remote.items():
        assert {c: r[c] for c in METRIC_COLUMNS} == {c: local[run_id][c] for c in METRIC_COLUMNS}


def test_a_worker_that_dies_mid_campaign_does_not_end_it(fmu_dir, tmp_path, dask_cluster):
    address, procs = dask_cluster
    out = tmp_path / "dying"
    args = [*SMALL[:-6], "--samples", "8", "--duration", "20", "--seed", "7"]
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "campaign", *args, "--scheduler",
                             address, "--fmu-dir", str(fmu_dir), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    db = out / "results.sqlite"
    deadline = time.monotonic() + hang_guard(6)
    while time.monotonic() < deadline:
        try:
            if db.exists() and len(_rows(db)) >= 2:
                break
        except sqlite3.OperationalError:
            pass
        time.sleep(0.2)
    os.killpg(procs[1].pid, signal.SIGKILL)  # one worker, nanny and all, mid-campaign
    _, stderr = proc.communicate(timeout=hang_guard(15))
    assert proc.returncode == 0, stderr
    rows = _rows(db)
    assert len(rows) == 16
    # Its sample in flight was retried on the other worker (or, had that died too,
    # recorded as failed): no run is missing.
    assert all(r["status"] == "completed" or "worker died" in (r["error"] or "")
               for r in rows.values())


def test_a_varied_k_on_the_criterions_own_bounds_is_accepted(fmu_dir):
    """regulator.k varied exactly over criterion (13)'s range (its bounds as Python prints
    them) is inside it; 1 % below k_min is refused, naming the range."""
    from cosim.campaign.run import prepare
    from cosim.gains import gains_for
    from cosim.study.scenarios import SCENARIOS
    from plant.presets import preset

    t = gains_for("criterion", preset(SCENARIOS["step"].preset)).tuning

    def spec(lo: float, hi: float) -> CampaignSpec:
        return CampaignSpec(controllers=("lfm",), samples=2, duration=1.0,
                            vary=(parse_vary(f"regulator.k=uniform:{lo!r}:{hi!r}"),))

    prepare(spec(t.k_min, t.k_max), fmu_dir)
    with pytest.raises(ConfigError, match=r"outside criterion \(13\)'s range"):
        prepare(spec(0.99 * t.k_min, t.k_max), fmu_dir)


def test_the_end_of_half_period_chances_are_undefined_on_the_harmonic_task():
    """The harmonic task has no half-periods: its one segment ends with the run, at no
    particular point of the wave, so P(within 5 cm) and P(within 1 cm) are null there
    (and defined on the step task), while P(RMS <= 2 cm) is defined on both."""
    from cosim.campaign.report import summarize

    def row(scenario: str, end: float, rms: float) -> dict:
        return {"scenario": scenario, "controller": "lfm", "status": "completed",
                "overshoot_m": 0.01, "settling_time_s": 10.0, "rms_error_m": rms,
                "max_abs_error_m": 0.1, "max_segment_end_error_m": end,
                "saturation_fraction": 0.3}

    rows = [row("harmonic", 0.004, 0.015), row("step", 0.004, 0.03)]
    groups = summarize(rows, (), 0.05, 20.0)["groups"]
    h, s = groups["harmonic"]["lfm"], groups["step"]["lfm"]
    assert h["p_end_error_within_5cm"] is None and h["p_end_error_within_1cm"] is None
    assert s["p_end_error_within_5cm"] == 1.0 and s["p_end_error_within_1cm"] == 1.0
    assert h["p_rms_within_2cm"] == 1.0 and s["p_rms_within_2cm"] == 0.0


def test_rows_of_reads_a_campaigns_rows_and_refuses_a_missing_file(small_campaign, fmu_dir,
                                                                   tmp_path):
    """What the precision study reads back: every row of the results file, the same as
    SQLite gives them; a folder without one is a ConfigError naming the file."""
    from cosim.campaign.run import prepare, rows_of

    prepared = prepare(_small_spec(), fmu_dir)
    rows = rows_of(prepared, small_campaign[0])
    assert {r["run_id"] for r in rows} == set(_rows(small_campaign[0] / "results.sqlite"))
    with pytest.raises(ConfigError, match=r"results\.sqlite does not exist"):
        rows_of(prepared, tmp_path / "none")


def test_a_worker_writes_an_fmu_whose_folder_a_killed_write_left_behind(tmp_path):
    """A worker killed while writing an FMU leaves its digest folder with a part file and
    no FMU: the next write completes it (and a complete one is reused as it is)."""
    from cosim.campaign.execution import FmuBlob, _local_file

    blob = FmuBlob("X.fmu", b"not really an FMU, bytes are bytes")
    left = tmp_path / blob.digest
    left.mkdir()
    (left / "X.part").write_bytes(b"not")
    path = _local_file(tmp_path, blob)
    assert path == left / "X.fmu" and path.read_bytes() == blob.data
    assert _local_file(tmp_path, blob) == path


def _busy(seconds: float) -> bool:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass
    return True


def test_the_local_workers_keep_no_stack_samples():
    """A campaign's worker runs thousands of runs: Dask's statistical profiler, on by
    default, samples the running task's stack every 10 ms and keeps 1000 s of samples
    (measured: a worker grew by 25 kB a run over 500 runs, 3.3 kB without it). The local
    cluster's workers run with it off: busy for 1.5 s, they hold no sample (with it on,
    66 to 81 samples)."""
    from cosim.campaign.execution import local_client

    with local_client(1) as client:
        assert client.submit(_busy, 1.5, pure=False).result()
        assert client.profile()["count"] == 0
