"""The variables a depth regulator exchanges, each declared once.

The FMU adapters register them, the build writes their units and bounds into the model
descriptions, the master wires its ports from them and names its result columns after
them. A regulator that describes one differently (the inverse-dynamics ``u_hat``) says
so with :func:`dataclasses.replace`.
"""

from __future__ import annotations

from dataclasses import replace

from paramspec import Signal

__all__ = [
    "A_D",
    "CHI_I",
    "E_I",
    "SATURATED",
    "U_HAT",
    "U_HOLD",
    "Y_G",
    "Y_G_DDOT",
    "Y_G_DOT",
    "E",
    "U",
    "V",
    "Y",
    "saturation_flag",
]

# Inputs
Y_G = Signal("y_g", "m", "task (set-point) of the controlled variable", "input")
Y = Signal("y", "m", "measured controlled variable", "input")
V = Signal("v", "m/s", "measured speed of the controlled variable, y'", "input")
Y_G_DOT = Signal("y_g_dot", "m/s", "rate of the task, y_g'", "input")
Y_G_DDOT = Signal("y_g_ddot", "m/s2", "acceleration of the task, y_g''", "input")

# Outputs
U = Signal("u", "1", "limited control signal", "output")
U_HAT = Signal("u_hat", "1", "unlimited control signal", "output")
E = Signal("e", "m", "control error y_g - y", "output")
E_I = Signal("e_i", "m.s", "integral of the control error", "output")
CHI_I = Signal("chi_i", "1", "integral of chi", "output")
U_HOLD = Signal("u_hold", "1", "mean of u over the unsaturated time (exit_prediction's "
                "held-effort guess)", "output")
A_D = Signal("a_d", "m/s2", "desired acceleration of the reference model", "output")
SATURATED = Signal("saturated", "", "saturation flag: u_hat outside [u_min, u_max]", "output",
                   type="Boolean")


def saturation_flag(what_holds: str) -> Signal:
    """:data:`SATURATED` with the regulator's consequence added, e.g. "integrators hold"."""
    return replace(SATURATED, description=f"{SATURATED.description}, {what_holds}")
