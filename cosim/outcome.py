"""How a run ended and what ran: :class:`RunStatus` and :class:`RunInfo`.

The vocabulary the master, the metrics and the results share, kept apart from all three
so that none of them imports another for it.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from cosim.config import RunConfig
from task.signals import Task

__all__ = ["RunInfo", "RunStatus"]


class RunStatus(StrEnum):
    """How a run ended."""

    COMPLETED = "completed"
    FAILED = "failed"
    INTERRUPTED = "interrupted"


@dataclass(frozen=True, kw_only=True)
class RunInfo:
    """What ran and how it ended (the ``"run"`` object of a run's JSON).

    Attributes
    ----------
    task : Task
        The task signal.
    duration_s, dt_s, t0_s : float
        Requested duration, communication step and start time (s).
    coupling : str
        Data-exchange order.
    noise_std_m : float
        Measurement noise (m).
    noise_seed : int
        Its seed.
    regulator_fmu, plant_fmu : dict or None
        The FMUs that ran (path, model name, identifier, GUID); None for plain models.
    regulator_parameters, plant_parameters : dict
        The overrides set in the FMUs.
    status : RunStatus
        Completed, failed or interrupted.
    stop_reason : str
        Why and when it stopped early ("" when completed).
    steps : int
        Communication steps taken.
    wall_time_s : float or None
        Wall time of the stepping loop (s).
    t_end_s : float
        Time reached (s).
    output_interval_s : float
        Interval of the recorded rows (s).
    signal : str or None
        The stop signal's name when interrupted by one.
    energy_J : float or None
        Electrical energy the thruster drew over the run (J; the plant's ``E_el`` at the
        end), None when the plant does not report it (plain models, another plant FMU).
    csv_rows, csv_t_end_s : int or None, float or None
        What the run's CSV file holds: its rows of samples and the last one's time (s),
        read back from the file when its writing failed (fewer than the steps taken);
        None without a CSV file (and the time None for a file of no rows).
    """

    task: Task
    duration_s: float
    dt_s: float
    t0_s: float
    coupling: str
    noise_std_m: float
    noise_seed: int
    regulator_fmu: dict[str, str] | None = None
    plant_fmu: dict[str, str] | None = None
    regulator_parameters: dict[str, Any]
    plant_parameters: dict[str, Any]
    status: RunStatus
    stop_reason: str
    steps: int
    wall_time_s: float | None
    t_end_s: float
    output_interval_s: float
    signal: str | None = None
    energy_J: float | None = None
    csv_rows: int | None = None
    csv_t_end_s: float | None = None

    @classmethod
    def of(cls, config: RunConfig, *, status: RunStatus, stop_reason: str, steps: int,
           wall_time_s: float | None, **fmus: Any) -> RunInfo:
        """The record of a run of ``config`` that took ``steps`` steps and ended so;
        ``fmus`` are the FMU fields (identities and converted parameters)."""
        return cls(task=config.task, duration_s=config.duration, dt_s=config.dt,
                   t0_s=config.t0, coupling=config.coupling, noise_std_m=config.noise_std,
                   noise_seed=config.noise_seed,
                   regulator_parameters=fmus.pop("regulator_parameters",
                                                 dict(config.regulator_parameters)),
                   plant_parameters=fmus.pop("plant_parameters", dict(config.plant_parameters)),
                   status=status, stop_reason=stop_reason, steps=steps, wall_time_s=wall_time_s,
                   t_end_s=config.t0 + steps * config.dt,
                   output_interval_s=config.decimation * config.dt, **fmus)

    def as_dict(self) -> dict[str, Any]:
        """The JSON object, keys in declaration order (``task`` as a dict)."""
        out = {name: getattr(self, name) for name in self.__dataclass_fields__}
        out["task"] = vars(self.task) | {}
        out["status"] = str(self.status)
        return out
