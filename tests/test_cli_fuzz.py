"""Every numeric option of every subcommand at its edges: a documented exit code, one
line of error at most, never a traceback, nothing left behind."""

from __future__ import annotations

import multiprocessing
import os
import signal
import tempfile
from pathlib import Path

import pytest

from cosim.cli import main

VALUES = ["0", "-1", "1e-300", "1e300", "nan", "inf", "abc"]
OPTIONS = {
    "bench": ["--steps", "--repeats"],
    "tune": ["--Tr", "--c", "--n", "--dt", "--zeta", "--k", "--alpha2"],
    "run": ["--duration", "--dt", "--output-interval"],
    "compare": ["--duration", "--dt"],
}
CASES = [(cmd, opt, v) for cmd, opts in OPTIONS.items() for opt in opts for v in VALUES]


def _temp_folders() -> set[str]:
    """This process's extraction folders (other test workers make theirs meanwhile)."""
    return {p.name for p in Path(tempfile.gettempdir()).glob(f"cosim_{os.getpid()}_*")}


@pytest.fixture
def restore_signals():
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


@pytest.mark.parametrize(("command", "option", "value"), CASES)
def test_numeric_option_edges(command, option, value, tmp_path, fmu_dir, capsys, restore_signals):
    args = [command, option, value] + ([value] if option == "--alpha2" else [])
    if command == "tune" and option != "--alpha2":
        args += ["--alpha2", "0.22", "0.99"]
    if command in ("run", "compare", "bench"):
        args += ["--fmu-dir", str(fmu_dir), "--out" if command != "bench" else "--json",
                 str(tmp_path / "o")]
    if command in ("run", "compare"):
        args += ["--no-plot"]
    before = _temp_folders()
    try:
        code = main(args)
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code
    err = capsys.readouterr().err
    assert code in (0, 1, 2), (args, code, err)
    assert "Traceback" not in err
    assert err.count("error:") <= 1, err
    assert not multiprocessing.active_children()
    assert _temp_folders() <= before
