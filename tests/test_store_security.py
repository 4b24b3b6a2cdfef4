"""The campaign's results file and scheduler when things are not as they should be: an
I/O failure is exit 1 with one line and keeps the rows before it; a file that cannot
serve is refused before any run is spent; a scheduler address that is not one is
refused within its bound; an Integer parameter is varied over whole values only."""

from __future__ import annotations

import shutil
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from patience import hang_guard

from cosim.campaign.execution import connect
from cosim.campaign.store import ResultStore, StoreError
from cosim.errors import ConfigError

ROOT = Path(__file__).resolve().parent.parent
TINY = ["--controller", "lfm", "--vary", "plant.eta_T=uniform:0.7:1.0", "--duration", "0.3",
        "--seed", "3", "--workers", "2"]


def _campaign(*args, timeout=30.0, prefix=()):
    return subprocess.run([*prefix, sys.executable, "-m", "cosim", "campaign", *args],
                          capture_output=True, text=True, timeout=hang_guard(timeout), cwd=ROOT)


def _unshare(script: str, timeout: float) -> subprocess.CompletedProcess:
    if shutil.which("unshare") is None:
        pytest.skip("unshare (util-linux) is needed to mount a full or read-only file system")
    done = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True,
                          text=True, timeout=hang_guard(timeout), cwd=ROOT)
    if "mount:" in done.stderr:
        pytest.skip(f"cannot mount here: {done.stderr.strip()}")
    return done


def _store(path: Path) -> ResultStore:
    return ResultStore(path, "c1", {"x": 1}, ("plant.eta_T",))


def test_a_runs_table_missing_a_column_is_refused_before_any_run(tmp_path):
    db = tmp_path / "results.sqlite"
    _store(db).close()
    with sqlite3.connect(db) as c:
        c.execute("ALTER TABLE runs DROP COLUMN energy_J")
    with pytest.raises(ConfigError, match="runs table has no column energy_J"):
        _store(db)


def test_a_file_that_is_not_a_database_is_bad_input(tmp_path):
    db = tmp_path / "results.sqlite"
    db.write_bytes(b"not sqlite at all " * 100)
    with pytest.raises(ConfigError, match="damaged or not a campaign database"):
        _store(db)


def test_a_read_only_results_file_is_refused_before_any_run(tmp_path, fmu_dir):
    out = tmp_path / "c"
    made = _campaign(*TINY, "--samples", "2", "--fmu-dir", str(fmu_dir), "--out", str(out))
    assert made.returncode == 0, made.stderr
    db = out / "results.sqlite"
    # The file alone bound read-only over itself (root ignores file modes).
    script = (f"mount --bind {db} {db} && mount -o remount,bind,ro {db} && "
              f"{sys.executable} -m cosim campaign {' '.join(TINY)} --samples 2 --fmu-dir "
              f"{fmu_dir} --out {out}; echo rc=$?")
    done = _unshare(script, 30)
    assert "rc=1" in done.stdout, done.stderr
    errors = [x for x in done.stderr.splitlines() if x.startswith("error:")]
    assert len(errors) == 1 and "readonly" in errors[0] and str(db) in errors[0], done.stderr
    assert "to run" not in done.stderr  # refused before the runs
    assert "Traceback" not in done.stderr


@pytest.mark.parametrize("size", ["1k", "200k"])
def test_a_full_disk_is_an_io_error_that_keeps_the_rows_before(tmp_path, fmu_dir, size):
    """1 KiB: the results file cannot be created (before: "damaged", exit 2). 200 KiB:
    created, then full while rows arrive (before: an OperationalError traceback)."""
    out = tmp_path / "c"
    out.mkdir()
    script = (f"mount -t tmpfs -o size={size} tmpfs {out} && {sys.executable} -m cosim "
              f"campaign {' '.join(TINY)} --samples 60 --fmu-dir {fmu_dir} --out {out}; "
              "echo rc=$?")
    if size == "200k":  # the rows in the file, read inside the namespace
        script += (f"; {sys.executable} -c \"import sqlite3; print('rows', sqlite3.connect("
                   f"'{out}/results.sqlite').execute('SELECT count(*) FROM runs')"
                   ".fetchone()[0])\"")
    done = _unshare(script, 60)
    assert "rc=1" in done.stdout, done.stdout + done.stderr
    errors = [x for x in done.stderr.splitlines() if x.startswith("error:")]
    assert len(errors) == 1 and "full" in errors[0], done.stderr
    assert "Traceback" not in done.stderr
    if size == "200k":
        rows = int(done.stdout.split("rows ")[1].split()[0])
        assert 0 < rows < 60, done.stdout  # those before the disk filled are kept


def _serve(first: bytes | None) -> int:
    """A TCP server on a free port that sends ``first`` (or nothing) and then waits."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)

    def loop():
        while True:
            conn, _ = srv.accept()
            if first:
                conn.sendall(first)

    threading.Thread(target=loop, daemon=True).start()
    return srv.getsockname()[1]


@pytest.mark.parametrize("first", [None, b"HTTP/1.0 400 Bad request\r\n\r\n",
                                   b"SSH-2.0-OpenSSH_9.2\r\n", b"\x07garbage\x00\x01binary"])
def test_a_server_that_is_not_a_scheduler_is_refused_within_the_bound(first):
    """A silent server (as HTTP is, until asked) held Dask's client over 200 s; garbage
    held it for ever or raised MemoryError. Bound here 2 s instead of the CLI's 20."""
    port = _serve(first)
    t0 = time.monotonic()
    with pytest.raises(ConfigError, match=f"127.0.0.1:{port}: no Dask scheduler answered "
                                          "within 2 s"):
        connect(f"tcp://127.0.0.1:{port}", timeout_s=2.0)
    assert time.monotonic() - t0 < 2.0 + hang_guard(0.1)


def test_a_tls_scheduler_is_refused_with_a_message(tmp_path, fmu_dir):
    done = _campaign(*TINY[:-2], "--samples", "2", "--scheduler", "tls://127.0.0.1:8786", "--fmu-dir",
                     str(fmu_dir), "--out", str(tmp_path / "c"))
    assert done.returncode == 2 and "only tcp:// is supported" in done.stderr, done.stderr
    assert "Traceback" not in done.stderr


@pytest.mark.parametrize(("vary", "ok"), [
    ("plant.drive=uniform:0:1", False),
    ("plant.drive=normal:0.5:0.1", False),
    ("plant.drive=choice:0.5,1", False),
    ("plant.drive=choice:0,1", True),
])
def test_an_integer_parameter_is_varied_over_whole_values_only(tmp_path, fmu_dir, vary, ok):
    """Before, uniform:20:30 recorded 26.36 where the FMU ran 26."""
    done = _campaign("--controller", "lfm", "--vary", vary, "--samples", "2", "--duration",
                     "0.2", "--workers", "1", "--fmu-dir", str(fmu_dir), "--out",
                     str(tmp_path / "c"), timeout=60)
    if ok:
        assert done.returncode == 0, done.stderr
        rows = sqlite3.connect(tmp_path / "c" / "results.sqlite").execute(
            'SELECT "plant.drive" FROM runs').fetchall()
        assert sorted(r[0] for r in rows) == [0.0, 1.0]
    else:
        assert done.returncode == 2, done.stderr
        assert "plant.drive is an Integer parameter: vary it over whole values" in done.stderr


def test_a_store_error_is_not_bad_input():
    assert not issubclass(StoreError, ValueError)  # the CLI's exit 1, not 2
