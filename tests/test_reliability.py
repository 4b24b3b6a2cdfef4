"""Killed, concurrent and failing runs from the command line, as an operator meets them:
nothing left behind, folders that never mix two runs, every error one line."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from cli_lines import PROGRESS
from fmpy_driver import fmu_variant
from patience import hang_guard


def _env(tmp_path: Path) -> dict[str, str]:
    """The child's own temp folder, so that what it leaves there can be seen exactly."""
    tmp = tmp_path / "tmp"
    tmp.mkdir(exist_ok=True)
    return {**os.environ, "TMPDIR": str(tmp)}


def _run_cmd(tmp_path, regulator_fmu, plant_fmu, *extra, out=None):
    """A run of the step task that writes every step (large files, written for long)."""
    return [sys.executable, "-m", "cosim", "run", "--scenario", "step", "--no-plot",
            "--out", str(out or tmp_path / "out"), "--regulator", str(regulator_fmu),
            "--plant", str(plant_fmu), "--output-interval", "0.001", *extra]


def _children(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        text = (task / "children").read_text().split()
        found += [int(x) for x in text]
    return found


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.split(") ")[1][0] != "Z"


def _start_long_run(tmp_path, regulator_fmu, plant_fmu):
    """A long run, returned once its CSV is being written (the writer child exists)."""
    proc = subprocess.Popen(
        _run_cmd(tmp_path, regulator_fmu, plant_fmu, "--duration", "3000",
                 "--output-interval", "0.01"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(tmp_path))
    staged = tmp_path / "out" / "Regulator" / f".part-{proc.pid}-step.csv"
    deadline = time.time() + hang_guard(6)
    while time.time() < deadline and (not staged.exists() or staged.stat().st_size < 50_000):
        time.sleep(0.1)
    assert staged.exists(), proc.stderr.read() if proc.poll() is not None else "no CSV"
    return proc, _children(proc.pid)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_stop_signal_ends_the_run_cleanly(tmp_path, regulator_fmu, plant_fmu, signum):
    proc, children = _start_long_run(tmp_path, regulator_fmu, plant_fmu)
    assert children, "the CSV writer child should exist"
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=hang_guard(3))
    assert proc.returncode == 128 + signum, err
    assert f"interrupted by {signal.Signals(signum).name}" in err and "Traceback" not in err
    lines = err.strip().splitlines()  # progress lines, then one error line
    assert lines[-1].startswith("error:") and all(PROGRESS.match(x) for x in lines[:-1]), err
    time.sleep(0.5)
    assert not [c for c in children if _alive(c)]
    assert not list((tmp_path / "tmp").iterdir())  # extraction folders removed
    folder = tmp_path / "out" / "Regulator"
    report = json.loads((folder / "step.json").read_text())
    assert report["run"]["status"] == "interrupted"
    assert report["run"]["signal"] == signal.Signals(signum).name
    rows = np.loadtxt(folder / "step.csv", delimiter=",", skiprows=1)
    # Every row of the steps taken (one kept every 10 steps), the first block's at least.
    assert len(rows) >= 1000 and len(rows) == math.ceil(report["run"]["steps"] / 10)
    assert np.all(np.diff(rows[:, 0]) > 0)
    # No .lock left; index.json names the run that wrote the files.
    assert sorted(p.name for p in folder.iterdir()) == ["index.json", "step.csv", "step.json"]
    index = json.loads((folder / "index.json").read_text())
    assert index["files"]["step"] == {**index["files"]["step"], "batch": report["batch"],
                                      "status": "interrupted"}


def test_a_killed_csv_writer_fails_the_run_and_its_json_says_what_the_csv_holds(
        tmp_path, regulator_fmu, plant_fmu):
    """Before, the CSV ended at 9.99 s while the JSON said t_end = 19.999 s."""
    proc, children = _start_long_run(tmp_path, regulator_fmu, plant_fmu)
    assert len(children) == 1
    os.kill(children[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=hang_guard(3))
    assert proc.returncode == 1 and "Traceback" not in err, err
    folder = tmp_path / "out" / "Regulator"
    report = json.loads((folder / "step.json").read_text())["run"]
    assert report["status"] == "failed" and "writer" in report["stop_reason"]
    text = (folder / "step.csv").read_text()
    assert text.endswith("\n")  # whole rows only: a line cut short is removed
    rows = np.loadtxt(folder / "step.csv", delimiter=",", skiprows=1, ndmin=2)
    assert report["csv_rows"] == len(rows) and report["csv_t_end_s"] == rows[-1, 0]
    assert report["csv_t_end_s"] < report["t_end_s"]  # the steps went further than the file


def test_sigkill_leaves_no_process_and_the_next_run_cleans_up(tmp_path, regulator_fmu,
                                                               plant_fmu):
    proc, children = _start_long_run(tmp_path, regulator_fmu, plant_fmu)
    proc.kill()
    proc.communicate(timeout=hang_guard(3))
    deadline = time.time() + hang_guard(0.5)
    while time.time() < deadline and any(_alive(c) for c in children):
        time.sleep(0.1)
    assert not [c for c in children if _alive(c)], "the writer child outlived its parent"
    left = list((tmp_path / "tmp").iterdir())
    assert left and all(p.name.startswith(f"cosim_{proc.pid}_") for p in left)
    assert list((tmp_path / "out" / "Regulator").glob(".part-*"))
    # A pipe reader sees the end of the output: nothing holds the pipe's write end.
    again = subprocess.run(_run_cmd(tmp_path, regulator_fmu, plant_fmu, "--duration", "0.1"),
                           capture_output=True, text=True, env=_env(tmp_path), timeout=hang_guard(6))
    assert again.returncode == 0, again.stderr
    assert not list((tmp_path / "tmp").iterdir())
    assert not list((tmp_path / "out" / "Regulator").glob(".part-*"))


def test_a_killed_run_piped_to_a_reader_lets_the_reader_finish(tmp_path, regulator_fmu, plant_fmu):
    cmd = " ".join(_run_cmd(tmp_path, regulator_fmu, plant_fmu, "--duration", "3000",
                            "--output-interval", "0.01"))
    pipeline = subprocess.Popen(["bash", "-c", f"{cmd} 2>&1 | cat > /dev/null & "
                                 "echo $!; wait"], stdout=subprocess.PIPE, text=True,
                                env=_env(tmp_path), start_new_session=True)
    staged = tmp_path / "out" / "Regulator"
    deadline = time.time() + hang_guard(6)
    while time.time() < deadline and not list(staged.glob(".part-*-step.csv")):
        time.sleep(0.1)
    pid = int(next(staged.glob(".part-*-step.csv")).name.split("-")[1])
    os.kill(pid, signal.SIGKILL)
    pipeline.communicate(timeout=hang_guard(1.5))  # cat ends: no orphan holds its input
    assert pipeline.returncode is not None


def test_a_second_run_into_a_busy_folder_is_refused_at_once(tmp_path, regulator_fmu, plant_fmu):
    proc, _ = _start_long_run(tmp_path, regulator_fmu, plant_fmu)
    try:
        second = subprocess.run(_run_cmd(tmp_path, regulator_fmu, plant_fmu, "--duration", "1"),
                                capture_output=True, text=True, env=_env(tmp_path), timeout=hang_guard(6))
        assert second.returncode == 2, second.stderr
        assert f"in use by process {proc.pid}" in second.stderr
        # At once: while the first run (3000 s simulated) still runs, not after it.
        assert second.stderr.count("\n") == 1 and proc.poll() is None
        # Another controller writes its own folder beside it, concurrently.
        other = subprocess.run(
            [sys.executable, "-m", "cosim", "run", "--scenario", "step", "--no-plot",
             "--duration", "1", "--out", str(tmp_path / "out"), "--plant", str(plant_fmu),
             "--regulator", str(regulator_fmu.parent / "PidRegulator.fmu")],
            capture_output=True, text=True, env=_env(tmp_path), timeout=hang_guard(6))
        assert other.returncode == 0, other.stderr
        assert (tmp_path / "out" / "PidRegulator" / "step.csv").is_file()
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=hang_guard(3))


def test_a_failed_run_replaces_every_file_of_the_earlier_one(tmp_path, regulator_fmu, plant_fmu):
    base = [sys.executable, "-m", "cosim", "run", "--scenario", "step", "--duration", "45",
            "--out", str(tmp_path / "out"), "--regulator", str(regulator_fmu),
            "--plant", str(plant_fmu)]
    first = subprocess.run(base, capture_output=True, text=True, env=_env(tmp_path))
    assert first.returncode == 0, first.stderr
    folder = tmp_path / "out" / "Regulator"
    assert (folder / "step.png").is_file()
    failed = subprocess.run([*base, "--no-plot", "--set", "plant.F_break=1962"],
                            capture_output=True, text=True, env=_env(tmp_path))
    assert failed.returncode == 1 and "tether overload" in failed.stderr
    assert not (folder / "step.png").exists()  # the earlier run's figure went with it
    report = json.loads((folder / "step.json").read_text())
    assert report["run"]["status"] == "failed" and "tether overload" in report["run"]["stop_reason"]
    rows = np.loadtxt(folder / "step.csv", delimiter=",", skiprows=1)
    # The CSV keeps a row every 10 ms up to the failure; the JSON says where it ends.
    assert rows[-1, 0] == pytest.approx(report["run"]["csv_t_end_s"])
    assert 0.0 <= report["run"]["t_end_s"] - rows[-1, 0] < 0.01


def test_the_record_names_the_fmu_that_ran(tmp_path, fmu_dir):
    ok = subprocess.run([sys.executable, "-m", "cosim", "run", "--scenario", "step",
                         "--controller", "pid", "--duration", "0.5", "--no-plot", "--out",
                         str(tmp_path), "--fmu-dir", str(fmu_dir)], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    report = json.loads((tmp_path / "pid" / "step.json").read_text())
    assert report["controller"] == "pid"
    assert report["run"]["regulator_fmu"]["model_identifier"] == "PidRegulator"
    assert report["run"]["regulator_fmu"]["path"] == str((fmu_dir / "PidRegulator.fmu").resolve())
    clash = subprocess.run([sys.executable, "-m", "cosim", "run", "--controller", "pid",
                            "--regulator", str(fmu_dir / "Regulator.fmu"), "--out", str(tmp_path),
                            "--fmu-dir", str(fmu_dir)], capture_output=True, text=True)
    assert clash.returncode == 2 and "is a Regulator FMU" in clash.stderr


def _one_line(out, code, *needles):
    """Exit ``code`` and one error line (progress lines may precede it)."""
    assert out.returncode == code, (out.returncode, out.stderr)
    assert "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert sum(line.startswith("error:") for line in lines) == 1, out.stderr
    assert all(line.startswith("error:") or PROGRESS.match(line) for line in lines), out.stderr
    for n in needles:
        assert n in out.stderr, out.stderr


def _cosim(*args, **kw):
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True, text=True,
                          timeout=hang_guard(15), **kw)


@pytest.mark.parametrize(("extra", "needle"), [
    (["--dt", "0.0015", "--duration", "3"], "valid are whole multiples of the regulator's T_delta"),
    (["--set", "regulator.T_delta=0.01"], "T_delta = 0.01 s"),
    (["--dt", "7"], "duration = 100.0 s is invalid"),
    (["--duration", "0.0015"], "duration = 0.0015 s is invalid"),
    (["--output-interval", "50", "--duration", "2"], "at most the duration"),
    (["--set", "plant.y0=5"], "plant.y0 = 5.0 m is invalid: valid is [-inf, 0]"),
    (["--set", "plant.dt_int=1e-10"], "plant.dt_int = 1e-10 s is invalid: valid is [1e-05, 1]"),
    (["--duration", "1e12"], "too many"),
    (["--dt", "1e-9"], "--dt 1e-09 s is invalid: valid are whole multiples of the regulator"),
    (["--duration", "1e7"], "too many"),
    (["--set", "regulator.k=-3"], "parameter k = -3.0"),
])
def test_bad_options_are_refused_before_anything_is_written(tmp_path, fmu_dir, extra, needle):
    out = _cosim("run", "--scenario", "step", "--no-plot", "--out", str(tmp_path / "o"),
                 "--fmu-dir", str(fmu_dir), *extra)
    _one_line(out, 2, needle)
    assert not list((tmp_path / "o").rglob("*.csv")) and not list((tmp_path / "o").rglob("*.json"))


def test_other_commands_refuse_their_bad_input_in_one_line(tmp_path, fmu_dir):
    fd = ["--fmu-dir", str(fmu_dir)]
    _one_line(_cosim("tune", "--plant", "--set", "regulator.k=3"), 2, "unknown FMU 'regulator'")
    _one_line(_cosim("tune", "--alpha2", "0.2", "0.9", "--set", "plant.m=3"), 2, "only with --plant")
    _one_line(_cosim("tune", "--alpha2", "0.22", "0.99", "--dt", "1e-300"), 2)
    _one_line(_cosim("bench", "--steps", "0", *fd), 2, "--steps")
    _one_line(_cosim("bench", "--repeats", "0", *fd), 2, "--repeats")
    _one_line(_cosim("bench", "--json", str(tmp_path), *fd), 2, "is a directory")
    _one_line(_cosim("compare", "--docs", str(tmp_path / "nowhere" / "r.md"), *fd), 2, "--docs")
    _one_line(_cosim("run", "--regulator", str(tmp_path), *fd), 2, "is a directory")
    bad_md = tmp_path / "bad.fmu"
    with zipfile.ZipFile(bad_md, "w") as z:
        z.writestr("modelDescription.xml", "<fmiModelDescription fmiVersion='2.0'")
    val = _cosim("validate", str(bad_md))
    assert val.returncode == 1 and "Traceback" not in val.stderr + val.stdout
    assert val.stdout.startswith("FAIL")


def test_fmus_without_a_usable_binary_are_one_line(tmp_path, fmu_dir, plant_fmu):
    reg = fmu_dir / "Regulator.fmu"
    so = "binaries/linux64/Regulator.so"
    no_bin = fmu_variant(reg, tmp_path / "nobin.fmu", drop=["binaries/"])
    garbage = fmu_variant(reg, tmp_path / "garbage.fmu", drop=[so], add={so: b"not an ELF file"})
    for fmu in (no_bin, garbage):
        out = _cosim("run", "--scenario", "step", "--duration", "0.01", "--no-plot", "--out",
                     str(tmp_path / "o"), "--regulator", str(fmu), "--plant", str(plant_fmu))
        _one_line(out, 2, "cannot be loaded" if fmu is garbage else "has no binary")


def test_an_oversized_archive_is_refused_before_extraction(tmp_path, fmu_dir, plant_fmu):
    big = fmu_variant(fmu_dir / "Regulator.fmu", tmp_path / "big.fmu",
                   add={"resources/zeros.bin": bytes(3 * 2**20)})
    env = {**_env(tmp_path), "ROV_COSIM_MAX_FMU_MB": "2"}
    out = _cosim("run", "--scenario", "step", "--duration", "0.01", "--no-plot", "--out",
                 str(tmp_path / "o"), "--regulator", str(big), "--plant", str(plant_fmu), env=env)
    _one_line(out, 2, "refusing more than 2 MB")
    assert not list((tmp_path / "tmp").iterdir())


def test_a_diverging_plant_is_reported_as_such(tmp_path, regulator_fmu, plant_fmu):
    out = subprocess.run(_run_cmd(tmp_path, regulator_fmu, plant_fmu, "--duration", "1",
                                  "--set", "plant.m=1e-12"), capture_output=True, text=True)
    assert out.returncode == 1, out.stderr
    assert "diverged" in out.stderr and "tether overload" not in out.stderr


def test_stdout_closed_early_is_one_line(tmp_path, fmu_dir):
    out = subprocess.run(f"{sys.executable} -m cosim tune --alpha2 0.22 0.99 --k 24.8 | head -c 0",
                         shell=True, capture_output=True, text=True)
    assert "Traceback" not in out.stderr and out.stderr.count("\n") <= 1


@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a small tmpfs needs root")
def test_a_full_disk_keeps_what_was_written_and_says_so(tmp_path, regulator_fmu, plant_fmu):
    disk = tmp_path / "disk"
    disk.mkdir()
    script = (f"mount -t tmpfs -o size=1m tmpfs {disk} && "
              + " ".join(_run_cmd(tmp_path, regulator_fmu, plant_fmu, "--duration", "20",
                                  out=disk)))
    out = subprocess.run(["unshare", "-m", "bash", "-c", f"{script}; echo exit=$?; ls -a {disk}/*"],
                         capture_output=True, text=True, timeout=hang_guard(15))
    assert "exit=1" in out.stdout, out.stdout + out.stderr
    assert "No space left on device" in out.stderr and "Traceback" not in out.stderr
    assert out.stderr.count("error:") == 1, out.stderr


def test_a_command_removes_its_own_temporary_folders_and_only_those(tmp_path):
    """What a command does last: this process's cosim_<pid>_* folders go, but those that
    were there before it (kept by a process that embeds the command) and those of other
    processes stay."""
    from cosim.fmi.instance import own_folders, remove_own_folders

    pid = os.getpid()
    before, made = tmp_path / f"cosim_{pid}_held_x", tmp_path / f"cosim_{pid}_orphan_y"
    other = tmp_path / f"cosim_{pid + 1}_other_z"
    for d in (before, made, other):
        d.mkdir()
    keep = {before}
    assert own_folders(tmp_path) == {before, made}
    remove_own_folders(keep, tmp_path)
    assert before.is_dir() and other.is_dir() and not made.exists()
