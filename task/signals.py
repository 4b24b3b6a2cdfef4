"""Task signals of the paper's experiments (section 5 of the paper).

Step-like (22): ``y_g = y_g0 + A sign(sin(2 pi f t + phi))``;
harmonic (23):  ``y_g = y_g0 + A sin(2 pi f t + phi)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from paramspec import ParameterError, Signal

__all__ = ["SIGNALS", "TASK_KINDS", "Task"]

TASK_KINDS = ("step", "harmonic")

#: The variables of ``Task.fmu``, in registration order: its parameters (hand-declared:
#: ``kind`` is an Integer) and the output.
SIGNALS = (
    Signal("kind", "", "0: step-like y_g0 + A sign(sin(2 pi f t + phi)) (22); "
                       "1: harmonic y_g0 + A sin(2 pi f t + phi) (23)", "parameter",
           type="Integer", lo=0, hi=len(TASK_KINDS) - 1),
    Signal("y_g0", "m", "offset", "parameter"),
    Signal("A", "m", "amplitude", "parameter"),
    Signal("f", "Hz", "frequency", "parameter", lo=0.0),
    Signal("phi", "rad", "phase", "parameter"),
    Signal("y_g", "m", "task (set-point) of the depth controller", "output"),
)


@dataclass(frozen=True)
class Task:
    """A task signal.

    Attributes
    ----------
    kind : {"step", "harmonic"}
        Eq. (22) or eq. (23).
    y_g0 : float
        Offset (m).
    A : float
        Amplitude (m).
    f : float
        Frequency (Hz).
    phi : float
        Phase (rad).
    """

    kind: str = "step"
    y_g0: float = -10.0
    A: float = 2.5
    f: float = 0.02
    phi: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in TASK_KINDS:
            raise ParameterError("kind", self.kind, ", ".join(TASK_KINDS), kind="task")
        for name in ("y_g0", "A", "f", "phi"):
            if not math.isfinite(getattr(self, name)):
                raise ParameterError(name, getattr(self, name), "finite", kind="task")
        if self.f < 0:
            raise ParameterError("f", self.f, "[0, inf)", "Hz", kind="task")

    @classmethod
    def paper(cls, kind: str) -> Task:
        """The paper's task: phi = 0 for the step, pi/2 for the harmonic."""
        return cls(kind=kind, phi=0.0 if kind == "step" else math.pi / 2)

    def value(self, t: float) -> float:
        """Task at time ``t`` (s), in m."""
        return self.function()(t)

    def function(self):
        """``value`` as a closure over the constants: the master calls it every step."""
        y_g0, A, f, phi = self.y_g0, self.A, self.f, self.phi
        floor, sin = math.floor, math.sin
        if self.kind == "step":
            offset = phi / (2.0 * math.pi)

            def step(t: float) -> float:
                # sign(sin(.)) from the phase in cycles, rounded so that the switching
                # instants t = (j/2 - phi/2pi)/f fall exactly on sign(0) = 0 instead of
                # on whichever side sin's rounding error lands.
                cycles = round(f * t + offset, 12)
                frac = cycles - floor(cycles)
                if frac == 0.0 or frac == 0.5:
                    return y_g0
                return y_g0 + A if frac < 0.5 else y_g0 - A
            return step
        w = 2.0 * math.pi * f

        def harmonic(t: float) -> float:
            return y_g0 + A * sin(w * t + phi)
        return harmonic

    def ends_segment(self, t: float) -> bool:
        """Whether a run ending at ``t`` (s) ends a whole segment of the task: always for
        the harmonic task (one segment), at a switching instant for the step task."""
        # The step task is exactly y_g0 (sign(0)) at its switching instants only.
        return self.kind != "step" or self.value(t) == self.y_g0

    def derivatives(self):
        """Closure ``t -> (y_g', y_g'')`` (m/s, m/s^2), for regulators that take them.

        The step task's derivatives are zero between its jumps (and taken as zero at them).
        """
        if self.kind == "step":
            return lambda t: (0.0, 0.0)
        A, phi, w = self.A, self.phi, 2.0 * math.pi * self.f
        sin, cos = math.sin, math.cos
        return lambda t: (A * w * cos(w * t + phi), -A * w * w * sin(w * t + phi))
