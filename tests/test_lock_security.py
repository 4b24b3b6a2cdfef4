"""An output folder's lock is ours or nothing: a planted ``.lock`` (a symlink, a hard
link, a directory) is refused before anything is written and its target is left as it
was; the lock is gone when a run ends (cosim/outputs.py)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from cosim.outputs import FolderBusyError, OutputFolder


def _run(tmp_path, fmu_dir, out):
    return subprocess.run([sys.executable, "-m", "cosim", "run", "--scenario", "step",
                           "--duration", "0.1", "--no-plot", "--out", str(out),
                           "--fmu-dir", str(fmu_dir)], capture_output=True, text=True)


@pytest.mark.parametrize("plant", ["symlink", "hardlink", "directory"])
def test_a_planted_lock_is_refused_and_its_target_untouched(tmp_path, fmu_dir, plant):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    folder = tmp_path / "out" / "lfm"
    folder.mkdir(parents=True)
    lock = folder / ".lock"
    if plant == "symlink":
        lock.symlink_to(victim)
    elif plant == "hardlink":
        os.link(victim, lock)
    else:
        lock.mkdir()
    out = _run(tmp_path, fmu_dir, tmp_path / "out")
    assert out.returncode == 2 and out.stderr.count("\n") == 1, out.stderr
    assert ".lock" in out.stderr and "Traceback" not in out.stderr
    assert victim.read_text() == "precious\n"
    assert sorted(p.name for p in folder.iterdir()) == [".lock"]  # nothing written


def test_the_lock_goes_when_the_run_ends_and_a_held_folder_is_refused(tmp_path):
    with OutputFolder(tmp_path / "o") as folder:
        assert (folder.path / ".lock").is_file()
        with pytest.raises(FolderBusyError, match="is in use by process"), \
                OutputFolder(tmp_path / "o"):
            pass
    assert not (tmp_path / "o" / ".lock").exists()
    with OutputFolder(tmp_path / "o"):  # and it can be taken again
        pass


def test_a_campaign_folder_with_a_planted_lock_is_refused(tmp_path, fmu_dir):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    out = tmp_path / "c"
    out.mkdir()
    (out / ".lock").symlink_to(victim)
    res = subprocess.run([sys.executable, "-m", "cosim", "campaign", "--samples", "1",
                          "--duration", "0.1", "--controller", "lfm", "--workers", "1",
                          "--out", str(out), "--fmu-dir", str(fmu_dir)],
                         capture_output=True, text=True)
    assert res.returncode == 2 and "its .lock is a symlink" in res.stderr, res.stderr
    assert victim.read_text() == "precious\n" and sorted(p.name for p in out.iterdir()) == [".lock"]


def test_a_lock_file_removed_by_its_holder_between_open_and_lock_is_taken_anew(
        tmp_path, monkeypatch):
    """The holder before ends (and removes its lock file) between our open and our flock:
    the lock we got is on a file no longer there, so the folder takes the file that is
    there (it creates it again) and holds that."""
    import fcntl

    import cosim.outputs as outputs

    real, calls = fcntl.flock, []

    def flock(fd, op):
        calls.append(fd)
        if len(calls) == 1:
            os.unlink(tmp_path / "o" / ".lock")  # the holder before ends now
        return real(fd, op)

    monkeypatch.setattr(outputs.fcntl, "flock", flock)
    with OutputFolder(tmp_path / "o") as folder:
        lock = tmp_path / "o" / ".lock"
        assert len(calls) == 2 and lock.exists()
        assert os.stat(lock).st_ino == os.fstat(folder._fd).st_ino
