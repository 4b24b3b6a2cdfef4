"""Typed simulation results: time plus named signals with units, streamed to CSV."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np

__all__ = ["SIGNALS", "CsvStream", "SimulationResult"]

#: Recorded signals, in CSV column order, with their SI units.
SIGNALS: dict[str, str] = {
    "time": "s",
    "y_g": "m",
    "y": "m",
    "v": "m/s",
    "u": "1",
    "u_hat": "1",
    "e_i": "m.s",
    "chi_i": "1",
    "saturated": "1",
    "F_p": "N",
    "F_c": "N",
}


@dataclass
class SimulationResult:
    """Outcome of one co-simulation run.

    Attributes
    ----------
    data : numpy.ndarray
        Rows of recorded samples, one column per :data:`SIGNALS` entry.
    n : int
        Number of valid rows (fewer than ``len(data)`` if the run stopped early).
    metadata : dict
        Scenario, coupling, step, status and the reason of an early stop.
    """

    data: np.ndarray
    n: int
    metadata: dict = field(default_factory=dict)

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(SIGNALS)

    @property
    def units(self) -> dict[str, str]:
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
        return self.metadata.get("status") == "completed"

    def to_csv(self, path: Path) -> None:
        """Write all valid rows to ``path`` (header row of signal names)."""
        with CsvStream(path) as stream:
            stream.write(self.data[: self.n])

    def save_metadata(self, path: Path) -> None:
        Path(path).write_text(json.dumps(self.metadata, indent=2) + "\n")


class CsvStream:
    """Append rows of samples to a CSV file as the run goes, flushing every block.

    Values are written with 17 significant digits so the file round-trips exactly and
    two identical runs give byte-identical files.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._fh: IO[str] | None = None

    def __enter__(self) -> CsvStream:
        self._fh = self.path.open("w", newline="\n")
        self._fh.write(",".join(SIGNALS) + "\n")
        return self

    def write(self, rows: np.ndarray) -> None:
        if len(rows):
            np.savetxt(self._fh, rows, fmt="%.17g", delimiter=",")
            self._fh.flush()

    def __exit__(self, *exc) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
