"""Progress on stderr: in place on a terminal, occasional whole lines otherwise, nothing
with --quiet; the numbers it shows from a clock we drive by hand."""

from __future__ import annotations

import io
import subprocess
import sys

from cosim.progress import Tracker, format_seconds


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_a_terminal_gets_the_line_redrawn_with_rate_and_eta():
    clock, out = Clock(), io.StringIO()
    tr = Tracker([(1000, "a"), (1200, "a")], stream=out, tty=True, clock=clock)
    p = tr.item("step", 1000, 0.001)
    clock.t += 5.0  # start-up: not counted in the rate
    p(0)
    clock.t += 0.5
    p(250)  # 0.25 s simulated in 0.5 s of stepping: 0.5x, 750 steps left at 500 steps/s
    text = out.getvalue()
    assert text.count("\r\x1b[K") == 2 and "\n" not in text
    # The command: this run's 1.5 s, and the next run of its kind at this one's 5.5 s per
    # 250 steps, start-up included: 1200 x 0.022 = 26.4 s.
    assert text.endswith("[1/2] step:  25 % (0.2 of 1.0 s), 0.5x real time, ETA 1.5 s "
                         "(all: 28 s)")
    clock.t += 1.5
    p.finish(1000)
    assert out.getvalue().endswith("\r\x1b[K[1/2] step: 1 s simulated in 2.0 s (0.5x real "
                                   "time; 7.0 s with start-up)\n")


def test_the_commands_eta_counts_each_kind_at_its_measured_rate_and_names_the_rest():
    clock, out = Clock(), io.StringIO()
    tr = Tracker([(1000, "quasi-static"), (1000, "dynamic"), (1000, "quasi-static"),
                  (2000, "dynamic")], stream=out, tty=True, clock=clock)
    first = tr.item("a", 1000, 0.001)
    clock.t += 1.0  # start-up
    first(0)
    clock.t += 1.0
    first(500)  # its kind at 2 s per 500 steps: the third run 4 s; the dynamic ones unknown
    assert out.getvalue().endswith(
        "ETA 1.0 s (all: 5.0 s + 2 dynamic runs not yet timed)")
    clock.t += 1.0
    first(1000)
    first.finish()
    clock.t += 2.0  # what the command does after the run (its figure) counts to it: 5 s
    second = tr.item("b", 1000, 0.001)
    clock.t += 1.0
    second(0)
    clock.t += 2.0
    second(500)  # 2 s for itself, the third run at 5 ms a step, the fourth at 6 ms a step
    assert out.getvalue().endswith("ETA 2.0 s (all: 19 s)")


def test_a_pipe_gets_whole_lines_at_most_every_interval():
    clock, out = Clock(), io.StringIO()
    tr = Tracker([(100_000, "")], stream=out, tty=False, plain_every=10.0, clock=clock)
    p = tr.item("run", 100_000, 0.001)
    p(0)
    for k in range(1, 11):  # one call a second for 10 s
        clock.t += 1.0
        p(k * 1000)
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue() and len(lines) == 1
    assert lines[0] == "[1/1] run:  10 % (10 of 100 s), 1.0x real time, ETA 1 min 30 s"


def test_quiet_writes_nothing():
    out = io.StringIO()
    tr = Tracker([(10, "")], stream=out, tty=True, quiet=True)
    p = tr.item("run", 10, 0.1)
    tr.say("hello")
    p(0)
    p(5)
    p.finish(10)
    assert out.getvalue() == ""


def test_format_seconds():
    assert [format_seconds(s) for s in (0.04, 9.95, 42.4, 185, 7380)] == [
        "0.0 s", "9.9 s", "42 s", "3 min 05 s", "2 h 03 min"]


def test_run_shows_progress_in_a_pipe_and_none_with_quiet(fmu_dir, tmp_path):
    cmd = [sys.executable, "-m", "cosim", "run", "--scenario", "step", "--duration", "2",
           "--no-plot", "--fmu-dir", str(fmu_dir)]
    shown = subprocess.run([*cmd, "--out", str(tmp_path / "a")], capture_output=True,
                           text=True)
    assert shown.returncode == 0, shown.stderr
    lines = shown.stderr.splitlines()
    assert lines[0] == "[1/1] step: 2 s at dt = 0.001 s (2000 steps), lfm regulator"
    assert lines[-1].startswith("[1/1] step: 2 s simulated in ") and "real time" in lines[-1]
    quiet = subprocess.run([*cmd, "--out", str(tmp_path / "b"), "--quiet"],
                           capture_output=True, text=True)
    assert quiet.returncode == 0 and quiet.stderr == ""
    assert quiet.stdout.splitlines()[1].split()[:2] == shown.stdout.splitlines()[1].split()[:2]
