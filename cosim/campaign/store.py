"""A campaign's results: one SQLite file (stdlib ``sqlite3``, WAL), a row per run, written
as each run finishes; exports to CSV (and Parquet when pyarrow is there).

Table ``campaign``: the one campaign this file holds (its id and specification). Table
``runs``: ``run_id`` (content hash of the run's whole specification), ``campaign_id``,
``sample_index``, ``scenario``, ``controller``, one column per varied or derived
parameter named ``FMU.NAME``, one per metric named as in a run's JSON, ``status``
(completed / failed), ``error``, ``wall_time_s``, ``host``, ``finished_at``.
"""

from __future__ import annotations

import csv
import json
import sqlite3
import time
from pathlib import Path
from typing import Any

from cosim.errors import ConfigError, RovError

__all__ = ["METRICS", "STATUSES", "ResultStore", "StoreError"]

#: Metric columns: name -> SQLite type. ``segment_end_errors_m`` is a JSON list.
METRICS: dict[str, str] = {
    "overshoot_m": "REAL",
    "settling_time_s": "REAL",
    "rms_error_m": "REAL",
    "max_abs_error_m": "REAL",
    "saturation_fraction": "REAL",
    "max_segment_end_error_m": "REAL",
    "segment_end_errors_m": "TEXT",
    "last_segment_unfinished": "INTEGER",
    "steps": "INTEGER",
    "samples": "INTEGER",
    "rms_error_unsaturated_m": "REAL",
    "u_variation_per_s": "REAL",
    "u_rate_rms_per_s": "REAL",
    "energy_J": "REAL",
}
STATUSES = ("completed", "failed")
_FIXED = {"run_id": "TEXT PRIMARY KEY", "campaign_id": "TEXT NOT NULL",
          "sample_index": "INTEGER NOT NULL", "scenario": "TEXT NOT NULL",
          "controller": "TEXT NOT NULL"}
_TAIL = {"status": "TEXT NOT NULL", "error": "TEXT", "wall_time_s": "REAL", "host": "TEXT",
         "finished_at": "TEXT"}


def _quote(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


class StoreError(RovError, RuntimeError):
    """The results file cannot be written or read: an I/O failure (a full disk, a
    read-only file), not bad input. The rows written before it stay in the file."""


#: SQLite's result codes (``sqlite3.Error.sqlite_errorname``) for a file that is not a
#: sound database: the user's file to move away. Any other is the disk's or the system's.
_DAMAGED = ("SQLITE_NOTADB", "SQLITE_CORRUPT")


def _failure(path: Path, exc: sqlite3.Error, doing: str) -> RovError:
    name = getattr(exc, "sqlite_errorname", "") or ""
    if name.startswith(_DAMAGED):
        return ConfigError(f"results file {path} is damaged or not a campaign database "
                           f"({exc}); move it away or use another --out")
    return StoreError(f"results file {path}: {doing} failed: {exc}"
                      + (f" ({name})" if name else ""))


class ResultStore:
    """The results file of one campaign, opened for it.

    Raises :class:`ConfigError` (naming the file) when it is not a SQLite database, is
    damaged, holds another campaign or lacks a column this campaign writes, and
    :class:`StoreError` when it cannot be created or written (checked here, before any
    run): nothing is overwritten then.
    """

    def __init__(self, path: Path, campaign_id: str, spec: dict, parameters: tuple[str, ...]):
        self.path = Path(path)
        self.campaign_id = campaign_id
        self.parameters = parameters
        self.columns = (*_FIXED, *parameters, *METRICS, *_TAIL)
        self._written = 0
        try:
            self._db = sqlite3.connect(self.path, timeout=5.0, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            ok = self._db.execute("PRAGMA quick_check").fetchone()[0]
            if ok != "ok":
                self.close()
                raise ConfigError(f"results file {self.path} is damaged ({ok}); move it away "
                                  "or use another --out")
            self._prepare(spec)
            self._probe_write()
        except sqlite3.Error as exc:
            self.close()
            raise _failure(self.path, exc, "opening it") from None
        except BaseException:
            self.close()
            raise

    def _prepare(self, spec: dict) -> None:
        db = self._db
        db.execute("CREATE TABLE IF NOT EXISTS campaign (id TEXT PRIMARY KEY, spec TEXT, "
                   "created TEXT)")
        held = db.execute("SELECT id FROM campaign").fetchall()
        if held and held[0][0] != self.campaign_id:
            raise ConfigError(f"{self.path} holds campaign {held[0][0]}, not this one "
                              f"({self.campaign_id}: another specification or other FMUs); "
                              "use another --out")
        if not held:
            db.execute("INSERT INTO campaign VALUES (?, ?, ?)",
                       (self.campaign_id, json.dumps(spec, sort_keys=True),
                        time.strftime("%Y-%m-%dT%H:%M:%S")))
        types = {**_FIXED, **{p: "REAL" for p in self.parameters}, **METRICS, **_TAIL}
        db.execute("CREATE TABLE IF NOT EXISTS runs ("
                   + ", ".join(f"{_quote(c)} {types[c]}" for c in self.columns) + ")")
        have = {r[1] for r in db.execute("PRAGMA table_info(runs)")}
        missing = [c for c in self.columns if c not in have]
        if missing:
            raise ConfigError(f"results file {self.path}: its runs table has no column "
                              f"{', '.join(missing)} (written by another version); move it "
                              "away or use another --out")

    def _probe_write(self) -> None:
        """A write that is rolled back: a read-only file or a full disk shows now, before
        any run is spent, not at the first row."""
        db = self._db
        db.execute("BEGIN IMMEDIATE")
        try:
            db.execute("CREATE TABLE _write_probe (x)")
        finally:
            db.execute("ROLLBACK")

    def done(self) -> set[str]:
        """The run ids that have a row (completed or failed): a resumed campaign skips them."""
        return {r[0] for r in self._db.execute("SELECT run_id FROM runs")}

    def add(self, record: dict[str, Any]) -> None:
        """Write one run's row (its own transaction: a killed campaign keeps it)."""
        row = dict(record)
        if isinstance(row.get("segment_end_errors_m"), list):
            row["segment_end_errors_m"] = json.dumps(row["segment_end_errors_m"])
        if isinstance(row.get("last_segment_unfinished"), bool):
            row["last_segment_unfinished"] = int(row["last_segment_unfinished"])
        values = [row.get(c) for c in self.columns]
        try:
            self._db.execute(f"INSERT OR REPLACE INTO runs ({', '.join(map(_quote, self.columns))}) "
                             f"VALUES ({', '.join('?' * len(self.columns))})", values)
        except sqlite3.Error as exc:
            raise _failure(self.path, exc, f"writing a run's row (the {self._written} written "
                                           "before it are kept)") from None
        self._written += 1

    def rows(self) -> list[dict[str, Any]]:
        """Every row, ordered by scenario, controller and sample."""
        cur = self._db.execute("SELECT * FROM runs ORDER BY scenario, controller, sample_index")
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r, strict=True)) for r in cur.fetchall()]

    def export_csv(self, path: Path) -> None:
        """All rows as CSV, one header line of the column names."""
        rows = self.rows()
        with Path(path).open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.columns)
            for r in rows:
                w.writerow(["" if r.get(c) is None else r.get(c) for c in self.columns])

    def export_parquet(self, path: Path) -> bool:
        """All rows as Parquet if pyarrow is importable; returns whether it wrote."""
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            return False
        rows = self.rows()
        pq.write_table(pa.table({c: [r.get(c) for r in rows] for c in self.columns}), path)
        return True

    def close(self) -> None:
        """Close the connection (idempotent)."""
        db = getattr(self, "_db", None)
        if db is not None:
            self._db = None
            db.close()

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
