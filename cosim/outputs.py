"""Output folders that never mix two runs: locked while a run writes, files staged under
temporary names and renamed into place when each is complete.

A second run into a folder that a live run holds is refused at once, naming the holder;
the lock (``flock`` on ``.lock``) goes with its process however that ends, and staged
files that a killed run left are removed by the next run that takes the folder. The
lock file is opened without following a symlink and must be a regular file of one
link, so a planted ``.lock`` never makes a run write into another file; it is removed
when the run ends.
"""

from __future__ import annotations

import errno
import fcntl
import os
import stat
import sys
import time
from pathlib import Path

from paramspec import RovError

__all__ = ["FolderBusyError", "OutputFolder"]

_LOCK = ".lock"
_PART = ".part-"


class FolderBusyError(RovError, OSError):
    """Another live process holds the output folder."""


class OutputFolder:
    """An output folder held by this process for one run.

    Use as a context manager. :meth:`stage` gives a temporary path for a file;
    :meth:`commit` renames the staged files of one result into place together and removes
    the files an earlier run left under the same name with other extensions (a stale
    figure beside a new CSV). Staged files not committed are removed on exit.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._fd: int | None = None
        self._staged: dict[str, Path] = {}
        self._committed: set[str] = set()  # names this run put in place

    def _open_lock(self) -> int:
        """The lock file's descriptor: created if missing, never through a symlink, and
        only a regular file with no other name (not someone else's file planted there)."""
        lock = self.path / _LOCK
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o644)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise FolderBusyError(f"output folder {self.path}: its {_LOCK} is a symlink; "
                                      "remove it (nothing was written)") from None
            if exc.errno == errno.EISDIR:
                raise FolderBusyError(f"output folder {self.path}: its {_LOCK} is a "
                                      "directory; remove it (nothing was written)") from None
            raise
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode) or info.st_nlink != 1:
            os.close(fd)
            raise FolderBusyError(f"output folder {self.path}: its {_LOCK} is not a lock file "
                                  "of its own (not a regular file, or a link to another "
                                  "name); remove it (nothing was written)")
        return fd

    def __enter__(self) -> OutputFolder:
        self.path.mkdir(parents=True, exist_ok=True)
        while True:
            fd = self._open_lock()
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = (os.pread(fd, 4096, 0).decode("utf-8", "replace").strip()
                          or "another process")
                os.close(fd)
                raise FolderBusyError(f"output folder {self.path} is in use by {holder}; wait "
                                      "for it or choose another --out") from None
            # The holder before removes the file when it ends: a lock on a file no longer
            # there holds nothing, so take the one that is there.
            try:
                same = os.lstat(self.path / _LOCK).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.pwrite(fd, (f"process {os.getpid()} ({' '.join(sys.argv) or 'python'}, since "
                       f"{time.strftime('%Y-%m-%d %H:%M:%S')})\n").encode(), 0)
        self._fd = fd
        for stale in self.path.glob(f"{_PART}*"):  # left by a killed run: we hold the lock
            stale.unlink(missing_ok=True)
        return self

    def stage(self, name: str) -> Path:
        """A temporary path in the folder for the file ``name``."""
        part = self.path / f"{_PART}{os.getpid()}-{name}"  # keeps the extension (matplotlib)
        self._staged[name] = part
        return part

    def commit(self, stem: str) -> list[Path]:
        """Rename the staged files whose name starts with ``stem.`` into place; remove
        files ``stem.*`` of an earlier run that this one did not write (those this run
        committed before stay: a figure committed after its data)."""
        done = []
        names = [n for n in self._staged if n.startswith(f"{stem}.")]
        for name in names:
            part = self._staged.pop(name)
            if part.exists():
                part.replace(self.path / name)
                done.append(self.path / name)
                self._committed.add(name)
        for old in self.path.glob(f"{stem}.*"):
            if old.name not in self._committed and old.is_file():
                old.unlink()
        return done

    def __exit__(self, *exc) -> None:
        for part in self._staged.values():
            part.unlink(missing_ok=True)
        self._staged.clear()
        if self._fd is not None:
            fd, self._fd = self._fd, None
            try:  # ours (held): gone before it is released, so no run is left without one
                if os.lstat(self.path / _LOCK).st_ino == os.fstat(fd).st_ino:
                    os.unlink(self.path / _LOCK)
            except OSError:
                os.ftruncate(fd, 0)
            os.close(fd)
