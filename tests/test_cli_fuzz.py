"""Every numeric option of every subcommand at its edges: a documented exit code, one
line of error at most, never a traceback, nothing left behind."""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from patience import hang_guard

from cosim.cli import main

#: 1e306, 1e-310 and 5e-324 (the smallest subnormal) overflowed a product inside the
#: checks (OverflowError tracebacks).
VALUES = ["0", "-1", "1e-300", "1e300", "1e306", "1e-310", "5e-324", "nan", "inf", "abc"]
OPTIONS = {
    "bench": ["--steps", "--repeats"],
    "tune": ["--Tr", "--c", "--n", "--dt", "--zeta", "--k", "--alpha2"],
    "run": ["--duration", "--dt", "--output-interval"],
    "compare": ["--duration", "--dt"],
    "campaign": ["--duration", "--dt", "--samples", "--seed", "--workers"],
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
    if command in ("run", "compare", "bench", "campaign"):
        args += ["--fmu-dir", str(fmu_dir), "--out" if command != "bench" else "--json",
                 str(tmp_path / "o")]
    if command == "campaign":  # small, but for the option under test
        small = {"--samples": "2", "--duration": "0.2", "--workers": "1"}
        args += [a for o, d in small.items() if o != option for a in (o, d)]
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


@pytest.mark.parametrize(("name", "value"), [
    ("ROV_COSIM_MAX_FMU_MB", "abc"), ("ROV_COSIM_MAX_FMU_MB", "inf"),
    ("ROV_COSIM_MAX_FMU_MB", "nan"), ("ROV_COSIM_MAX_FMU_MB", "-1"),
    ("ROV_COSIM_MAX_FMU_MEMBERS", "1.5"), ("ROV_COSIM_MAX_FMU_MEMBERS", "0"),
    ("ROV_COSIM_MAX_FMU_MEMBERS", "many"),
])
def test_a_bad_environment_value_is_an_error_naming_it(name, value, tmp_path, fmu_dir):
    """Before: a traceback at import (int("1.5"), float("abc")) or an inf cap."""
    out = subprocess.run([sys.executable, "-m", "cosim", "run", "--duration", "0.1",
                          "--no-plot", "--out", str(tmp_path), "--fmu-dir", str(fmu_dir)],
                         capture_output=True, text=True, env={**os.environ, name: value})
    assert out.returncode == 2, out.stderr
    assert out.stderr.startswith(f"error: environment variable {name}={value!r} is invalid")
    assert "Traceback" not in out.stderr and out.stderr.count("\n") == 1


@pytest.mark.parametrize(("content", "needle"), [
    (b"[campaign]\nsamples = true\n", "samples = True is invalid"),
    (b"[campaign]\nsamples = 3\n# \xff\xfe\n", "not UTF-8 text"),
    (None, "not a regular file"),  # /dev/zero: read for ever before
])
def test_a_bad_campaign_file_is_refused_at_once(content, needle, tmp_path, fmu_dir):
    spec = tmp_path / "spec.toml"
    if content is None:
        spec = Path("/dev/zero")
    else:
        spec.write_bytes(content)
    out = subprocess.run([sys.executable, "-m", "cosim", "campaign", "--spec", str(spec),
                          "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "c")],
                         capture_output=True, text=True, timeout=hang_guard(2))
    assert out.returncode == 2 and needle in out.stderr, out.stderr
    assert not (tmp_path / "c").exists()


def test_samples_are_bounded(tmp_path, fmu_dir):
    out = subprocess.run([sys.executable, "-m", "cosim", "campaign", "--samples", "1000000000",
                          "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "c")],
                         capture_output=True, text=True, timeout=hang_guard(2))
    assert out.returncode == 2 and "valid are integers in [1, 100000]" in out.stderr


def test_a_run_with_stderr_closed_completes(tmp_path, fmu_dir):
    """Before: exit 1 and nothing said (sys.stderr is None then)."""
    out = subprocess.run(f"{sys.executable} -m cosim run --duration 0.2 --no-plot --out "
                         f"{tmp_path} --fmu-dir {fmu_dir} 2>&-", shell=True,
                         capture_output=False, stdout=subprocess.PIPE, text=True)
    assert out.returncode == 0 and f"results in {tmp_path}/lfm/" in out.stdout
