"""Tether tables kept on disk between processes, keyed by the parameters and the code.

A table costs 0.1-0.3 s to build (:meth:`plant.tether.TetherTable.build`); every run of
every process needs one, so each is kept after its first build:

- **where**: ``$ROV_LFM_CACHE_DIR/tether/``, else ``$XDG_CACHE_HOME/rov-lfm-cosim/tether/``,
  else ``~/.cache/rov-lfm-cosim/tether/``; ``ROV_LFM_CACHE_DIR=""`` turns the cache off
  (nothing is read or written);
- **key**: SHA-256 of the tether's parameters and of the source of the code that builds
  the table (:data:`CODE_VERSION`), so a changed solver never reads an old table;
- **concurrent processes**: an entry is written to a temporary file in the same folder
  and renamed over the entry's name, so a reader sees no entry or a whole one, and two
  processes building the same table write the same bytes;
- **damaged entries**: an entry that is not a regular file (a symbolic link is never
  followed), does not parse, does not match the SHA-256 recorded in it, or whose
  parameters, version, lengths or numbers are not what a table needs, is ignored, rebuilt
  and replaced; a folder that cannot be written only costs the build.

:func:`read_entry` and :func:`write_entry` keep every cache of the project this way (the
tether tables, the dynamic tether's settled states, its damping, the criterion's gains).

Floats go through JSON as their shortest round-trip text, so a table read back is
bit-identical to the one built and a run gives the same numbers either way.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import stat
import tempfile
from dataclasses import asdict
from itertools import pairwise
from pathlib import Path

from plant import numerics, tether
from plant.tether import TetherConfig, TetherTable

__all__ = ["CODE_VERSION", "cache_dir", "cache_root", "cached_table", "entry_path", "load",
           "read_entry", "read_regular", "store", "write_atomically", "write_entry"]

#: In an FMU this module is ``<bundle>.plant.tether_cache`` (cosim.fmi.build moves the
#: FMU's imports under its own package): the bundle's prefix, "" in the source tree.
_BUNDLE = __name__.removesuffix("plant.tether_cache")
#: Hash of the sources that compute a table, as they are in the source tree: an FMU and
#: the source tree share entries.
CODE_VERSION = hashlib.sha256(b"".join(
    Path(m.__file__).read_bytes().replace(f"from {_BUNDLE}".encode(), b"from ")
    for m in (tether, numerics))).hexdigest()[:16]
_ENV = "ROV_LFM_CACHE_DIR"


def cache_root() -> Path | None:
    """The project's cache folder (tether entries in ``tether/``, the master's compiled
    loop in ``native/``), or ``None`` if caching is off."""
    root = os.environ.get(_ENV)
    if root is None:
        try:
            xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        except (RuntimeError, KeyError):  # a host process with no home: no cache
            return None
        root = str(Path(xdg) / "rov-lfm-cosim")
    return Path(root) if root else None


def cache_dir() -> Path | None:
    """The folder of the tether entries, or ``None`` if the cache is off."""
    root = cache_root()
    return root / "tether" if root is not None else None


def entry_path(cfg: TetherConfig, folder: Path) -> Path:
    """The entry of ``cfg`` in ``folder``."""
    key = json.dumps({"version": CODE_VERSION, "config": asdict(cfg)}, sort_keys=True)
    return folder / f"{hashlib.sha256(key.encode()).hexdigest()[:32]}.json"


def read_regular(path: Path) -> bytes | None:
    """The bytes of ``path`` if it is a regular file, opened without following a symbolic
    link; ``None`` otherwise (absent, a link, a folder, unreadable)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0))
    except OSError:
        return None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None
        with os.fdopen(fd, "rb", closefd=False) as f:
            return f.read()
    except OSError:
        return None
    finally:
        os.close(fd)


def _digest(record: dict) -> str:
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()


def read_entry(path: Path) -> dict | None:
    """The record :func:`write_entry` wrote at ``path``, or ``None`` if there is none
    that checks out (not a regular file, not JSON, its SHA-256 not that of its fields)."""
    data = read_regular(path)
    try:
        record = json.loads(data) if data is not None else None
    except (ValueError, RecursionError):  # not UTF-8, not JSON, nested beyond reason
        return None
    if not isinstance(record, dict):
        return None
    digest = record.pop("sha256", None)
    return record if digest == _digest(record) else None


def write_entry(path: Path, record: dict) -> None:
    """Write ``record`` (JSON-able) with its SHA-256 at ``path``, atomically; a failure
    is ignored (the cache only saves time)."""
    text = json.dumps({**record, "sha256": _digest(record)})
    with contextlib.suppress(OSError):
        write_atomically(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def load(cfg: TetherConfig, folder: Path) -> TetherTable | None:
    """The table of ``cfg`` from ``folder``, or ``None`` if absent or not usable."""
    try:
        record = read_entry(entry_path(cfg, folder))
        if record is None or record["version"] != CODE_VERSION or record["config"] != asdict(cfg):
            return None
        depths, forces, offsets, tensions, q0, dq = (
            record[k] for k in ("depths", "forces", "offsets", "tensions", "q0", "dq"))
        numbers = [q0, dq, *depths, *forces, *offsets, *tensions]
        if (len(depths) != len(forces) or len(offsets) != len(depths)
                or len(tensions) != len(depths) or len(depths) < 4
                or dq <= 0.0
                or not all(isinstance(x, float) and math.isfinite(x) for x in numbers)
                or any(b <= a for a, b in pairwise(depths))):
            return None
        return TetherTable(cfg, depths, forces, q0, dq, offsets, tensions)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def store(table: TetherTable, folder: Path) -> None:
    """Write ``table``'s entry into ``folder`` (atomically; any failure is ignored)."""
    write_entry(entry_path(table.cfg, folder), {
        "version": CODE_VERSION, "config": asdict(table.cfg), "q0": table.q0, "dq": table.dq,
        "depths": table.depths, "forces": table.forces, "offsets": table.offsets,
        "tensions": table.tensions})


def write_atomically(path: Path, write) -> None:
    """Make ``path`` by ``write(tmp)`` into a temporary file of its folder (created if
    missing), then a rename: a reader sees no file or a whole one. The temporary file
    goes if anything fails; the failure is raised."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=path.suffix)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def cached_table(cfg: TetherConfig) -> TetherTable:
    """The table of ``cfg``: from the cache if it holds a good one, else built (and kept).

    Raises
    ------
    plant.tether.TetherSolveError
        If the table cannot be built.
    """
    folder = cache_dir()
    table = load(cfg, folder) if folder is not None else None
    if table is None:
        table = TetherTable.build(cfg)
        if folder is not None:
            store(table, folder)
    return table
