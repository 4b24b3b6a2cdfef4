"""What to run: :class:`RunConfig`, its checks, and ``--set`` overrides.

No FMI here: the scenarios, the plain reference loop and the CLI's ``--help`` import this
without loading fmpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from cosim.errors import ConfigError, OverrideError
from task.signals import Task

__all__ = [
    "COUPLINGS",
    "MAX_STEPS",
    "ConfigError",
    "OverrideError",
    "RunConfig",
    "is_multiple",
    "parse_overrides",
]

COUPLINGS = ("gauss-seidel", "jacobi")

#: Most communication steps one run may take: about 11 h of wall time at 40 us a step.
MAX_STEPS = 1_000_000_000


def is_multiple(x: float, step: float, rtol: float = 1e-9) -> bool:
    """Whether ``x`` is a whole, positive multiple of ``step`` within ``rtol`` of ``x``."""
    q = x / step
    if not math.isfinite(q):  # overflowed (1e306 / 1e-3): no whole number of steps
        return False
    m = round(q)
    return m >= 1 and abs(m * step - x) <= rtol * abs(x)


@dataclass(frozen=True)
class RunConfig:
    """What to run.

    Attributes
    ----------
    task : Task
        Task signal fed to the regulator's ``y_g``.
    duration : float
        Simulated time (s): a whole multiple of ``dt``.
    dt : float
        Communication step (s): a whole multiple of the regulator's T_delta.
    t0 : float
        Start time (s).
    coupling : {"gauss-seidel", "jacobi"}
        Order of the data exchange.
    regulator_parameters, plant_parameters : dict
        Parameter values set in the FMUs before initialization ends.
    output_interval : float, optional
        Keep one sample every ``output_interval`` seconds (a whole multiple of ``dt``, at
        most ``duration``); default every step. The FMUs are still stepped at ``dt``, the
        metrics still see every step, and the last step is always kept.
    noise_std : float
        Standard deviation of white noise added to the regulator's measurement of ``y``
        (m); 0 for none. The plant's true ``y`` is recorded as ``y``, the measurement as
        ``y_m``.
    noise_seed : int
        Seed of the noise generator.
    """

    task: Task = field(default_factory=Task)
    duration: float = 100.0
    dt: float = 0.001
    t0: float = 0.0
    coupling: str = "gauss-seidel"
    regulator_parameters: dict[str, float | bool | str] = field(default_factory=dict)
    plant_parameters: dict[str, float | bool | str] = field(default_factory=dict)
    output_interval: float | None = None
    noise_std: float = 0.0
    noise_seed: int = 0

    @property
    def steps(self) -> int:
        """Number of communication steps, round(duration / dt)."""
        return round(self.duration / self.dt)

    @property
    def decimation(self) -> int:
        """Steps per kept sample."""
        if self.output_interval is None:
            return 1
        return max(1, round(self.output_interval / self.dt))

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid field and its valid range."""
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ConfigError(f"duration = {self.duration!r} s is invalid: valid is (0, inf)")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ConfigError(f"dt = {self.dt!r} s is invalid: valid is (0, inf)")
        if not math.isfinite(self.t0):
            raise ConfigError(f"t0 = {self.t0!r} s is invalid: must be finite")
        steps = self.duration / self.dt  # inf when it overflows: too many as well
        if not steps <= MAX_STEPS * (1 + 1e-9):
            raise ConfigError(f"duration / dt = {steps:.3g} steps is too many: valid is at "
                              f"most {MAX_STEPS:.0e} steps a run")
        if not is_multiple(self.duration, self.dt):
            raise ConfigError(f"duration = {self.duration!r} s is invalid: valid are whole "
                              f"multiples of dt = {self.dt!r} s")
        if self.coupling not in COUPLINGS:
            raise ConfigError(f"coupling {self.coupling!r} is invalid: valid are "
                              f"{', '.join(COUPLINGS)}")
        if not (math.isfinite(self.noise_std) and self.noise_std >= 0.0):
            raise ConfigError(f"noise_std = {self.noise_std!r} m is invalid: valid is [0, inf)")
        if not (isinstance(self.noise_seed, int) and self.noise_seed >= 0):
            raise ConfigError(f"noise_seed = {self.noise_seed!r} is invalid: valid are integers >= 0")
        if self.output_interval is not None:
            oi = self.output_interval
            if math.isfinite(oi) and oi > self.duration * (1 + 1e-9):
                raise ConfigError(f"output interval {oi!r} s is invalid: valid is at most the "
                                  f"duration {self.duration!r} s")
            if not (math.isfinite(oi) and oi > 0 and is_multiple(oi, self.dt)):
                raise ConfigError(f"output interval {oi!r} s is invalid: valid are whole "
                                  f"multiples of dt = {self.dt!r} s")


def parse_overrides(items: list[str], fmus: tuple[str, ...] = ("regulator", "plant"),
                    ) -> dict[str, dict[str, str]]:
    """``["regulator.k=30", "plant.m_payload=40"]`` -> ``{"regulator": {"k": "30"}, ...}``.

    ``fmus`` are the FMU roles the command uses; any other is refused.
    """
    out: dict[str, dict[str, str]] = {role: {} for role in fmus}
    for item in items:
        target, sep, value = item.partition("=")
        fmu, dot, name = target.strip().partition(".")
        if not sep or not dot or not name:
            raise OverrideError(f"--set {item!r} is malformed: expected FMU.NAME=VALUE, "
                                f"e.g. {fmus[0]}.NAME=VALUE")
        if fmu not in out:
            raise OverrideError(f"--set {item!r}: unknown FMU {fmu!r} here: valid are "
                                f"{', '.join(fmus)}")
        out[fmu][name.strip()] = value.strip()
    return out
