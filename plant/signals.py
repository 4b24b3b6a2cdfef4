"""The variables the ROV plant exchanges, each declared once (see regulator/signals.py)."""

from __future__ import annotations

from paramspec import Signal

__all__ = ["E_EL", "F_C", "F_H", "F_P", "I_A", "N_P", "P_EL", "P_SHAFT", "SIGNALS",
           "TETHER_OVERLOAD", "T_MAX", "A", "U", "V", "Y"]

U = Signal("u", "1", "control signal, [-1, 1]", "input", lo=-1.0, hi=1.0)
Y = Signal("y", "m", "vertical position relative to the vessel, positive up", "output")
V = Signal("v", "m/s", "vertical speed, positive up", "output")
A = Signal("a", "m/s2", "vertical acceleration", "output")
F_P = Signal("F_p", "N", "propulsion force (vertical, positive up)", "output")
F_H = Signal("F_h", "N", "hydrodynamic drag of the body", "output")
F_C = Signal("F_c", "N", "tether force on the ROV (vertical, positive up)", "output")
TETHER_OVERLOAD = Signal("tether_overload", "", "tether force beyond F_break (emergency)",
                         "output", type="Boolean")
N_P = Signal("n_p", "1/s", "propeller speed, revolutions per second (sign of the thrust)",
             "output")
I_A = Signal("I_a", "A", "armature current of the thruster motor", "output")
P_EL = Signal("P_el", "W", "electrical power drawn by the thruster motor", "output")
P_SHAFT = Signal("P_shaft", "W", "mechanical power at the propeller shaft", "output")
E_EL = Signal("E_el", "J", "electrical energy drawn since the start", "output")
T_MAX = Signal("T_max", "N", "largest tension along the tether (at the stern when "
               "quasi-static; the dynamic line's largest segment tension)", "output")

#: In the FMU's registration order (after the parameters); those added later come last,
#: so that the earlier ones keep their value references.
SIGNALS = (U, Y, V, A, F_P, F_H, F_C, TETHER_OVERLOAD, N_P, I_A, P_EL, P_SHAFT, E_EL, T_MAX)
