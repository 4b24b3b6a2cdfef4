"""Typed simulation results: time plus named signals with units, streamed to CSV."""

from __future__ import annotations

import math
import os
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np

import plant.signals as plant_sig
import regulator.signals as reg_sig
from cosim.metrics import Metrics
from cosim.outcome import RunInfo, RunStatus

__all__ = ["SIGNALS", "CsvStream", "SimulationResult", "json_safe"]

#: Recorded signals, in CSV column order, with their SI units (from the FMUs'
#: declarations). ``y`` is the true position, ``y_m`` the measurement the regulator got
#: (``y`` plus the scenario's noise); ``saturated`` is recorded as 0/1.
SIGNALS: dict[str, str] = {
    "time": "s",
    **{s.name: s.unit for s in (reg_sig.Y_G, plant_sig.Y, plant_sig.V, reg_sig.U,
                                reg_sig.U_HAT, reg_sig.E_I, reg_sig.CHI_I)},
    reg_sig.SATURATED.name: "1",
    **{s.name: s.unit for s in (plant_sig.F_P, plant_sig.F_C)},
    "y_m": reg_sig.Y.unit,
}


def json_safe(obj):
    """``obj`` with NaN and infinities as ``None`` (JSON null): a metric a run left undefined."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj


@dataclass
class SimulationResult:
    """Outcome of one co-simulation run.

    Attributes
    ----------
    data : numpy.ndarray
        Rows of recorded samples, one column per :data:`SIGNALS` entry.
    n : int
        Number of valid rows (fewer than ``len(data)`` if the run stopped early).
    info : RunInfo
        What ran, its status and the reason of an early stop.
    metrics : Metrics, optional
        Figures of merit computed by the master from every step (also when ``data``
        keeps fewer rows).
    """

    data: np.ndarray
    n: int
    info: RunInfo
    metrics: Metrics | None = None

    @property
    def columns(self) -> tuple[str, ...]:
        """Signal names, in column order."""
        return tuple(SIGNALS)

    @property
    def units(self) -> dict[str, str]:
        """Signal name -> SI unit."""
        return dict(SIGNALS)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[: self.n, self.columns.index(name)]

    @property
    def time(self) -> np.ndarray:
        """Sample times (s)."""
        return self["time"]

    @property
    def completed(self) -> bool:
        """Whether the run reached its stop time."""
        return self.info.status is RunStatus.COMPLETED

    def to_csv(self, path: Path) -> None:
        """Write all valid rows to ``path`` (header row of signal names)."""
        with CsvStream(path) as stream:
            stream.write(self.data[: self.n])



def csv_holdings(path: Path) -> tuple[int, float | None]:
    """The rows of samples a CSV file written by :class:`CsvStream` holds and the last
    one's time (s; None for no rows). A last line cut short (its writer killed) is
    removed first, so that the file is whole rows only."""
    with open(path, "rb+") as fh:
        if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):  # /dev/full reads zeros forever
            raise OSError(f"{path} is not a regular file")
        newlines = sum(block.count(b"\n") for block in iter(lambda: fh.read(1 << 20), b""))
        size = fh.tell()
        fh.seek(max(size - 4096, 0))
        tail = fh.read()
        cut = len(tail) - (tail.rfind(b"\n") + 1)  # bytes after the last newline
        if cut:
            fh.truncate(size - cut)
            tail = tail[:-cut]
    rows = max(newlines - 1, 0)  # less the header's line
    last = tail.rstrip(b"\n").rsplit(b"\n", 1)[-1]
    try:
        return rows, (float(last.split(b",", 1)[0]) if rows else None)
    except ValueError:
        return rows, None


def _write_rows(fh: IO[str], rows: np.ndarray) -> None:
    np.savetxt(fh, rows, fmt="%.17g", delimiter=",")
    fh.flush()


def _writer_process(path: str, conn, parent_end) -> None:
    """Child process: append the blocks it receives to ``path`` until ``None``.

    It closes the parent's end of the pipe it inherited, so that the parent's death
    (whatever kills it) is an end-of-file here, and asks the kernel to kill it with its
    parent as well. A write error goes back to the parent as one line of text.
    """
    import os
    import signal

    from cosim.stopping import STOP_SIGNALS, die_with_parent

    parent_end.close()
    for s in STOP_SIGNALS:
        signal.signal(s, signal.SIG_IGN)  # the parent's to handle; it then closes us
    die_with_parent()
    if os.getppid() == 1:
        os._exit(1)  # the parent died before the line above
    try:
        with open(path, "a", newline="\n") as fh:
            while (rows := conn.recv()) is not None:
                _write_rows(fh, rows)
    except EOFError:
        os._exit(1)  # the parent is gone
    except OSError as exc:
        conn.send(f"writing {path} failed: {exc.strerror or exc}")
        os._exit(1)


class CsvStream:
    """Append rows of samples to a CSV file as the run goes, one block at a time.

    Values are written with 17 significant digits so the file round-trips exactly and
    two identical runs give byte-identical files. Formatting text costs about as much as
    a co-simulation step, so with ``background=True`` a child process on the other core
    formats and writes the blocks; closing the stream waits until all are on disk.
    """

    def __init__(self, path: Path, background: bool = False) -> None:
        self.path = Path(path)
        self.background = background
        self._fh: IO[str] | None = None
        self._conn = None
        self._proc = None

    def __enter__(self) -> CsvStream:
        with self.path.open("w", newline="\n") as fh:
            fh.write(",".join(SIGNALS) + "\n")
        if self.background:
            import multiprocessing as mp

            # fork: the child needs nothing but numpy and the pipe; it never touches
            # the FMUs loaded in this process.
            ctx = mp.get_context("fork")
            child_end, self._conn = ctx.Pipe(duplex=True)
            self._proc = ctx.Process(target=_writer_process,
                                     args=(str(self.path), child_end, self._conn), daemon=True)
            self._proc.start()
            child_end.close()  # if the child dies, sending fails instead of blocking
        else:
            self._fh = self.path.open("a", newline="\n")
        return self

    def _child_error(self) -> str:
        try:
            if self._conn.poll(1.0):
                return self._conn.recv()
        except (OSError, EOFError):
            pass
        return f"writing {self.path} failed in the writer process"

    def write(self, rows: np.ndarray) -> None:
        """Append ``rows`` (one column per :data:`SIGNALS` entry); raises ``OSError``."""
        if not len(rows):
            return
        if self._conn is not None:
            try:
                self._conn.send(np.array(rows, copy=True))
            except OSError:
                raise OSError(self._child_error()) from None
        else:
            _write_rows(self._fh, rows)

    def __exit__(self, exc_type, *_) -> None:
        if self._conn is not None:
            try:
                self._conn.send(None)
            except OSError:
                pass  # already gone: the exit code below tells
            self._proc.join()
            code = self._proc.exitcode
            message = self._child_error() if code != 0 else ""
            self._conn.close()
            self._conn = self._proc = None
            if code != 0 and exc_type is None:
                raise OSError(message)
        if self._fh is not None:
            fh, self._fh = self._fh, None
            fh.close()
