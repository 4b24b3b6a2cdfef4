"""Named plant configurations: sets of :class:`plant.rov.RovParameters` values.

``default`` is the nominal plant of docs/model.md (towed, ballasted to hover at 10 m on
40 N of thrust, the thrust-linearised drive). ``paper`` is the paper's configuration as
near as a plausible thruster allows: the ROV held 45 m behind the stern (not towed, no
ballast, as in the paper's simulation), on the shipped thruster (51-60 % efficient at
full command), with the thrust-linearised drive's exponent that brings alpha_2 over the
paper's domain closest to the paper's [0.22, 0.98] s^2/m in the log-square sense
(``python -m cosim.study.paper_preset`` scans it: the linear request, exponent 0, gives
[0.2764, 1.484]; docs/model.md gives the miss at each end and its cause).
"""

from __future__ import annotations

from paramspec import ParameterError

__all__ = ["PRESETS", "preset"]

PRESETS: dict[str, dict[str, float | bool | int]] = {
    "default": {},
    "paper": {"towed": False, "drive": 1, "thrust_expo": 0.0},
}


def preset(name: str) -> dict[str, float | bool | int]:
    """The parameter values of preset ``name`` (a copy).

    Raises
    ------
    paramspec.ParameterError
        If there is no preset of that name.
    """
    if name not in PRESETS:
        raise ParameterError("preset", name, "one of " + ", ".join(PRESETS), kind="plant")
    return dict(PRESETS[name])
