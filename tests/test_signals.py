"""A stop signal is not an error (cosim/stopping.py): wherever it lands, the command ends
with 128 + N and one ``error:`` line naming it; a simulation that completed keeps its
files, marked completed; an FMU's initialization ends at once."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from patience import hang_guard


def _start(*args, env=None):
    return subprocess.Popen([sys.executable, "-m", "cosim", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def _wait_for(proc, needle: str, quiet_s: float) -> list[str]:
    """stderr lines up to the first that holds ``needle`` (the child stops otherwise)."""
    lines, deadline = [], time.monotonic() + hang_guard(quiet_s)
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        if needle in line:
            return lines
    proc.kill()
    pytest.fail(f"{needle!r} never came: {''.join(lines)}")


def _error_lines(err: str) -> list[str]:
    return [x for x in err.splitlines() if x.startswith("error:")]


def test_a_signal_while_the_figure_is_drawn_keeps_the_completed_run(tmp_path, fmu_dir):
    """SIGTERM right after "simulated in" (the JSON and the figure come next): the run is
    kept, marked completed, with every row; the command ends 143 with one error line and
    runs no further scenario."""
    proc = _start("run", "--scenario", "all", "--duration", "20", "--out", str(tmp_path),
                  "--fmu-dir", str(fmu_dir))
    _wait_for(proc, "simulated in", 30)
    proc.send_signal(signal.SIGTERM)
    table, rest = proc.communicate(timeout=hang_guard(3))
    assert proc.returncode == 143, rest
    errors = _error_lines(rest)
    assert len(errors) == 1 and "interrupted by SIGTERM" in errors[0], rest
    folder = tmp_path / "lfm"
    report = json.loads((folder / "step.json").read_text())
    assert report["status"] == report["run"]["status"] == "completed"
    assert report["steps"] == 20_000
    lines = (folder / "step.csv").read_text().splitlines()
    assert len(lines) == 1 + 2_001  # the default 10 ms rows
    # The table says what became of each scenario: step completed, the rest not run.
    rows = {line.split()[0]: line.split()[-2:] for line in table.splitlines()[1:]
            if line and not line.startswith("results in")}
    assert rows["step"][-1] == "completed" and rows["harmonic"] == ["not", "run"], table
    assert max(map(len, table.splitlines()[:-1])) <= 100, table
    assert not (folder / "harmonic.json").exists()  # nothing more was run
    index = json.loads((folder / "index.json").read_text())
    assert list(index["files"]) == ["step"] and index["files"]["step"]["status"] == "completed"


def test_a_long_initialization_ends_at_once_on_a_signal(tmp_path, fmu_dir):
    """The dynamic tether settling at a tenth of its step (10 times the work, 10-30 s
    quiet, nothing cached): SIGINT while it settles ends the command within a few
    seconds, 130, one error line, no file but the lock's folder."""
    env = {**os.environ, "ROV_LFM_CACHE_DIR": ""}
    proc = _start("run", "--scenario", "step-dynamic", "--duration", "1", "--no-plot",
                  "--set", "plant.tether_dt=2.5e-5", "--out", str(tmp_path),
                  "--fmu-dir", str(fmu_dir), env=env)
    _wait_for(proc, "[1/1] step-dynamic", 30)
    time.sleep(1.0)  # into the settling
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, rest = proc.communicate(timeout=hang_guard(3))
    assert time.monotonic() - t0 < hang_guard(0.25)  # 5 s quiet: not the settling's 10-30
    assert proc.returncode == 130, rest
    errors = _error_lines(rest)
    assert len(errors) == 1 and "interrupted by SIGINT" in errors[0], rest
    assert "invalid" not in rest and "Traceback" not in rest
    assert not list((tmp_path / "lfm").glob("step-dynamic.*"))


def test_compare_ends_128_plus_n_with_one_error_line(tmp_path, fmu_dir):
    proc = _start("compare", "--scenario", "step", "--scenario", "harmonic", "--controller",
                  "lfm", "--controller", "pid", "--duration", "100", "--no-plot", "--out",
                  str(tmp_path / "c"), "--fmu-dir", str(fmu_dir))
    _wait_for(proc, "step/lfm: overshoot", 60)
    proc.send_signal(signal.SIGHUP)
    _, rest = proc.communicate(timeout=hang_guard(3))
    assert proc.returncode == 129, rest
    errors = _error_lines(rest)
    assert len(errors) == 1 and "SIGHUP" in errors[0], rest


def test_bench_ends_128_plus_n_with_one_error_line(tmp_path, fmu_dir):
    """The signal lands in the floor-master driver (its FMUs' instantiation or its C
    loop, which ends the run as interrupted): the bench's interruption, not a failed
    driver (exit 2) nor an FMU that cannot run (exit 1)."""
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "bench", "--steps", "100000",
                             "--repeats", "1", "--json", str(tmp_path / "b.json"),
                             "--fmu-dir", str(fmu_dir)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "TMPDIR": str(scratch)})
    _wait_for(proc, "floor-min", 60)  # the driver before floor-master has its number
    time.sleep(0.7)  # floor-master instantiated (0.2 s here), in its 1 s loop
    proc.send_signal(signal.SIGTERM)
    _, rest = proc.communicate(timeout=hang_guard(3))
    assert proc.returncode == 143, rest
    errors = _error_lines(rest)
    assert len(errors) == 1 and "interrupted by SIGTERM" in errors[0], rest
    assert "Traceback" not in rest and not (tmp_path / "b.json").exists()
    time.sleep(0.5)
    assert list(scratch.iterdir()) == []  # the drivers' scratch folders went too


def _extracted_by(scratch, marker: str) -> bool:
    """Whether a live process whose command line holds ``marker`` has extracted a
    regulator under ``scratch`` (its pid is in the folder's name)."""
    for _, names, _ in os.walk(scratch):  # unlike rglob, unbothered by folders going
        for name in names:
            if not (name.startswith("cosim_") and "_regulator_" in name):
                continue
            try:
                cmdline = (Path("/proc") / name.split("_")[1] / "cmdline").read_bytes()
            except OSError:
                continue
            if marker.encode() in cmdline:
                return True
    return False


@pytest.mark.parametrize("drivers, marker", [((), "cosim.study.startup"),
                                             (("cli-run",), "run\0--scenario")])
def test_a_stop_while_a_child_process_measures_leaves_no_extraction(tmp_path, fmu_dir,
                                                                     drivers, marker):
    """The start-up phases and the ``cli-run`` driver are measured in child processes,
    which a stop of the bench kills: the FMUs they had extracted go with the bench's own
    folders. The signal is sent once the child's regulator folder exists."""
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "bench", "--steps", "100000",
                             "--repeats", "1", "--fmu-dir", str(fmu_dir),
                             *(("--drivers", *drivers) if drivers else ())],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "TMPDIR": str(scratch)})
    deadline = time.monotonic() + hang_guard(30)
    while not _extracted_by(scratch, marker):
        if time.monotonic() > deadline or proc.poll() is not None:
            proc.kill()
            pytest.fail(f"the child never extracted its regulator: {proc.communicate()}")
        time.sleep(0.005)
    proc.send_signal(signal.SIGTERM)
    _, rest = proc.communicate(timeout=hang_guard(3))
    assert proc.returncode == 143, rest
    time.sleep(0.5)
    assert list(scratch.rglob("*")) == []


def test_outside_a_deferred_block_a_signal_raises_at_once():
    """After deferred blocks, nested or not, have ended, the handler raises again (the
    block's depth count back at zero); inside one it only records the signal."""
    from cosim import stopping

    try:
        with stopping.deferred():
            with stopping.deferred():
                pass
            stopping._handler(signal.SIGTERM, None)  # inside: recorded, not raised
            assert stopping.received() == signal.SIGTERM
        stopping.reset()
        with pytest.raises(stopping.Interrupted):
            stopping._handler(signal.SIGTERM, None)
    finally:
        stopping.reset()



def test_an_error_after_a_signal_is_the_interruption_only_then():
    """interruption_of: the kinds named, once a signal came, become Interrupted; without
    a signal, or another kind, the error stays what it is."""
    from cosim import stopping

    try:
        with pytest.raises(ValueError), stopping.interruption_of(ValueError):
            raise ValueError("no signal yet")
        with stopping.deferred():
            stopping._handler(signal.SIGHUP, None)  # recorded
            with pytest.raises(KeyError), stopping.interruption_of(ValueError):
                raise KeyError("another kind")
            with pytest.raises(stopping.Interrupted) as caught, \
                    stopping.interruption_of(ValueError):
                raise ValueError("after the signal")
        assert caught.value.exit_code == 128 + signal.SIGHUP
    finally:
        stopping.reset()

_SIGNAL_IN_THE_IMPORT = """
import os, signal, sys
from cosim import stopping
from cosim.errors import FmuError
from cosim.fmi.instance import FmuInstance

class SignalInTheSlavesImport:
    # The signal arrives while the FMU's slave module is being imported (by the FMU's
    # binary, inside fmi2Instantiate): the handler's exception is raised in that import.
    def find_spec(self, name, path=None, target=None):
        if name.startswith("slave_rovplant_"):
            os.kill(os.getpid(), signal.SIGTERM)
        return None

stopping.install()
sys.meta_path.insert(0, SignalInTheSlavesImport())
with FmuInstance(sys.argv[1], "plant") as inst:
    try:
        inst.instantiate(0.0, {})
    except stopping.Interrupted as exc:
        print("interrupted", exc.exit_code)
    except FmuError as exc:
        print("FmuError", exc)
"""


def test_a_signal_inside_an_fmus_instantiation_is_the_interruption(plant_fmu, tmp_path):
    """The FMU reports the import its Python could not finish as a failed fmi2Instantiate;
    the master knows a stop signal came and says the run was interrupted (exit 143), not
    that the FMU cannot run on this Python (seen from ``bench`` on a fast machine, its
    signal landing in the plant's instantiation)."""
    proc = subprocess.run([sys.executable, "-c", _SIGNAL_IN_THE_IMPORT, str(plant_fmu)],
                          capture_output=True, text=True, timeout=hang_guard(20),
                          env={**os.environ, "TMPDIR": str(tmp_path)})
    assert proc.stdout.strip() == "interrupted 143", proc.stdout + proc.stderr
    assert list(tmp_path.iterdir()) == []  # its extraction went with it
