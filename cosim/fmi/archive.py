"""Reproducible zip archives (the FMUs, the SSP), published whole or not at all.

An archive is written to ``.<name>.<pid>.part`` beside its destination, flushed to disk
and renamed over it: a full disk, a signal or a kill leaves the previous file or none,
never a truncated one that a later build would take as current. A part left by a
process that no longer runs (SIGKILL) is removed by the next publish into that folder.
"""

from __future__ import annotations

import contextlib
import io
import os
import zipfile
from collections.abc import Callable
from pathlib import Path

__all__ = ["is_whole", "publish", "zip_bytes"]

ZIP_TIME = (1980, 1, 1, 0, 0, 0)  # every member's date: the bytes depend on content only
_PART = ".part"


def zip_bytes(entries: dict[str, bytes],
              executable: Callable[[str], bool] = lambda name: False) -> bytes:
    """The deflated archive of ``entries`` (name -> bytes) in name order, fixed dates,
    mode 0755 for the names ``executable`` picks and 0644 for the rest."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name in sorted(entries):
            info = zipfile.ZipInfo(name, date_time=ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o755 if executable(name) else 0o644) << 16
            z.writestr(info, entries[name])
    return buf.getvalue()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True  # someone else's process
    return True


def _remove_stale_parts(folder: Path) -> None:
    for part in folder.glob(f".*{_PART}"):
        pid = part.name.removesuffix(_PART).rsplit(".", 1)[-1]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            with contextlib.suppress(OSError):
                part.unlink()


def publish(dest: Path, data: bytes) -> Path:
    """Write ``data`` at ``dest`` atomically (see the module's docstring); the failure,
    an ``OSError``, is raised with nothing left behind."""
    dest = Path(dest)
    _remove_stale_parts(dest.parent)
    part = dest.with_name(f".{dest.name}.{os.getpid()}{_PART}")
    try:
        with open(part, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(part, dest)
    except BaseException:
        with contextlib.suppress(OSError):
            part.unlink()
        raise
    return dest


def is_whole(path: Path) -> bool:
    """Whether ``path`` is a regular file and a zip archive whose every member reads
    back with its recorded CRC."""
    try:
        if not Path(path).is_file() or Path(path).is_symlink():
            return False
        with zipfile.ZipFile(path) as z:
            return z.testzip() is None
    except (OSError, zipfile.BadZipFile, EOFError, ValueError):
        return False
