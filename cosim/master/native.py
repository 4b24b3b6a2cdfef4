"""The master's compiled hot loop (``steploop.c``): compiled on first use, cached, loaded.

The library is compiled with the C compiler the FMU build needs (``gcc``) into
``$ROV_LFM_CACHE_DIR/native/`` (else ``$XDG_CACHE_HOME/rov-lfm-cosim/native/``, else
``~/.cache/rov-lfm-cosim/native/``), named by the hash of its source and compiler flags,
so an edited source is recompiled and concurrent processes share one file (each compiles
in a folder of its own and renames the result into place). Beside it a small JSON
records its size and SHA-256: a cached file is loaded only if it is a regular file that
matches them (a truncated, replaced or foreign library is compiled again). Whatever is
wrong with the cache (off, a file where its folder should be, read-only, full), the
library is compiled into a temporary folder of the process instead, removed once it is
loaded: a cache problem never fails a run. gcc's own temporary files go into the folder
it compiles in, and gcc dies with the process that started it.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import json
import os
import shutil
import stat
import subprocess
import tempfile
from pathlib import Path

from cosim import stopping
from cosim.errors import ConfigError
from cosim.fmi.instance import TEMP_PREFIX
from plant.tether_cache import cache_root

__all__ = ["SOURCE", "library"]

SOURCE = Path(__file__).resolve().parent / "steploop.c"
#: No contraction into fused multiply-adds: t = t0 + k dt rounds as in Python.
_FLAGS = ("-shared", "-fPIC", "-O2", "-Wall", "-std=c11", "-ffp-contract=off")
_ENTRY = "run_block"  # the function the master calls
_WORK = ".build-"  # a compilation's own folder in the cache: .build-<pid>-<random>


def _compile(cc: str, folder: Path) -> Path:
    """Compile into ``folder`` (gcc's temporary files there too); the library's path."""
    dest = folder / "steploop.so"
    env = {**os.environ, "TMPDIR": str(folder)}
    out = subprocess.run([cc, *_FLAGS, "-o", str(dest), str(SOURCE), "-lm"],
                         capture_output=True, text=True, env=env,
                         preexec_fn=stopping.die_with_parent)
    if out.returncode != 0:
        raise ConfigError(f"compiling the master's loop {SOURCE.name} failed:\n{out.stderr}")
    return dest


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _matches(path: Path, record: Path) -> bool:
    """``path`` is a regular file (not a link) with the size and hash ``record`` holds."""
    try:
        st = os.lstat(path)
        if not stat.S_ISREG(st.st_mode) or os.path.islink(record):
            return False
        meta = json.loads(record.read_text(encoding="utf-8"))
        return (isinstance(meta, dict) and meta.get("size") == st.st_size
                and meta.get("sha256") == _digest(path))
    except (OSError, ValueError):
        return False


def _load(path: Path) -> ctypes.PyDLL | None:
    try:
        lib = ctypes.PyDLL(str(path))
        getattr(lib, _ENTRY)
    except (OSError, AttributeError):
        return None
    return lib


def _remove_stale_work(folder: Path) -> None:
    """Compilation folders left by a process that was killed (SIGKILL)."""
    for d in folder.glob(f"{_WORK}*"):
        parts = d.name[len(_WORK):].split("-")
        if not parts[0].isdigit() or int(parts[0]) == os.getpid():
            continue
        try:
            os.kill(int(parts[0]), 0)
        except ProcessLookupError:
            shutil.rmtree(d, ignore_errors=True)
        except OSError:
            pass


def _cached(cc: str, folder: Path, key: str) -> ctypes.PyDLL | None:
    """The library from the cache, compiled into it if missing or not matching its
    record; ``None`` if the cache cannot serve (the caller compiles elsewhere)."""
    path, record = folder / f"steploop-{key}.so", folder / f"steploop-{key}.json"
    try:
        if _matches(path, record):
            lib = _load(path)
            if lib is not None:
                return lib
        folder.mkdir(parents=True, exist_ok=True)
        _remove_stale_work(folder)
        work = Path(tempfile.mkdtemp(prefix=f"{_WORK}{os.getpid()}-", dir=folder))
        try:
            built = _compile(cc, work)
            meta = work / "record.json"
            meta.write_text(json.dumps({"size": built.stat().st_size,
                                        "sha256": _digest(built)}), encoding="utf-8")
            # The library first, then its record: a reader that finds the record of the
            # library before has a mismatch and compiles; never a library it trusts wrongly.
            os.replace(built, path)
            os.replace(meta, record)
        finally:
            shutil.rmtree(work, ignore_errors=True)
        return _load(path) if _matches(path, record) else None
    except (OSError, ConfigError):
        return None  # full, read-only, not a folder...: compiled privately instead


@functools.cache
def library() -> ctypes.PyDLL:
    """The loaded library (compiled now if no cached copy matches the source).

    Loaded as a ``PyDLL``: its calls keep the interpreter's lock, so that each call into
    an FMU whose slave is Python (through our shim's fast path) finds the lock held by its
    thread instead of taking it and handing it back: about 0.3 us a call, 3 calls a step.
    No other thread of the master runs Python meanwhile (the CSV writer is a process).

    Raises
    ------
    ConfigError
        If there is no C compiler, or the source does not compile.
    """
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        raise ConfigError("the master needs a C compiler (gcc) for its loop: "
                          "apt-get install gcc")
    key = hashlib.sha256(SOURCE.read_bytes() + " ".join(_FLAGS).encode()).hexdigest()[:16]
    root = cache_root()
    if root is not None:
        lib = _cached(cc, root / "native", key)
        if lib is not None:
            return lib
    with tempfile.TemporaryDirectory(prefix=f"{TEMP_PREFIX}{os.getpid()}_steploop_") as tmp:
        lib = _load(_compile(cc, Path(tmp)))  # mapped: the file may go
        if lib is None:
            raise ConfigError(f"the master's loop compiled from {SOURCE.name} does not load")
        return lib
