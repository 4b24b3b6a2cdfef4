"""The master's compiled hot loop (``steploop.c``): compiled on first use, cached, loaded.

The library is compiled with the C compiler the FMU build needs (``gcc``) into
``$ROV_LFM_CACHE_DIR/native/`` (else ``$XDG_CACHE_HOME/rov-lfm-cosim/native/``, else
``~/.cache/rov-lfm-cosim/native/``), named by the hash of its source and compiler flags,
so an edited source is recompiled and concurrent processes share one file (each compiles
to a file of its own and renames it into place). With the cache off
(``ROV_LFM_CACHE_DIR=""``) each process compiles it into a temporary folder, removed once
the library is loaded.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from cosim.errors import ConfigError
from plant.tether_cache import cache_root

__all__ = ["SOURCE", "library"]

SOURCE = Path(__file__).resolve().parent / "steploop.c"
#: No contraction into fused multiply-adds: t = t0 + k dt rounds as in Python.
_FLAGS = ("-shared", "-fPIC", "-O2", "-Wall", "-std=c11", "-ffp-contract=off")


def _compile(cc: str, dest: Path) -> None:
    out = subprocess.run([cc, *_FLAGS, "-o", str(dest), str(SOURCE), "-lm"],
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise ConfigError(f"compiling the master's loop {SOURCE.name} failed:\n{out.stderr}")


@functools.cache
def library() -> ctypes.PyDLL:
    """The loaded library (compiled now if no cached copy matches the source).

    Loaded as a ``PyDLL``: its calls keep the interpreter's lock, so that each call into
    an FMU whose slave is Python (through our shim's fast path) finds the lock held by its
    thread instead of taking it and handing it back: about 0.3 us a call, 3 calls a step.
    No other thread of the master runs Python meanwhile (the CSV writer is a process).
    """
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        raise ConfigError("the master needs a C compiler (gcc) for its loop: "
                          "apt-get install gcc")
    key = hashlib.sha256(SOURCE.read_bytes() + " ".join(_FLAGS).encode()).hexdigest()[:16]
    root = cache_root()
    if root is not None:
        folder = root / "native"
        path = folder / f"steploop-{key}.so"
        for attempt in (1, 2):
            if attempt == 2 or not path.is_file():
                folder.mkdir(parents=True, exist_ok=True)
                fd, tmp = tempfile.mkstemp(suffix=".so", dir=folder)
                os.close(fd)
                try:
                    _compile(cc, Path(tmp))
                    os.replace(tmp, path)  # atomic: another process sees all of it or none
                finally:
                    Path(tmp).unlink(missing_ok=True)
            try:
                return ctypes.PyDLL(str(path))
            except OSError:  # a damaged cached copy: compiled again, once
                if attempt == 2:
                    raise
    with tempfile.TemporaryDirectory(prefix="rov-steploop-") as tmp:
        path = Path(tmp) / "steploop.so"
        _compile(cc, path)
        return ctypes.PyDLL(str(path))  # mapped: the file may go
