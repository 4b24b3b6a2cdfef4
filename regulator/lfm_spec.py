"""What the LFM regulator FMUs declare, FMI 2.0 (``Regulator.fmu``) and FMI 3.0
(``Regulator3.fmu``) alike: read by their adapters and by the build."""

from paramspec import SlaveSpec
from regulator.law import LfmParameters
from regulator.signals import CHI_I, E_I, U_HAT, U_HOLD, Y_G, E, U, Y, saturation_flag

__all__ = ["SLAVE"]

#: Every output but ``u_hold`` is recomputed from the inputs when one is set; ``e_i`` and
#: ``chi_i`` only change then when exit prediction re-initialises them.
SLAVE = SlaveSpec(LfmParameters, (Y_G, Y, U, U_HAT, E, E_I, CHI_I, U_HOLD,
                                  saturation_flag("integrators hold")),
                  feedthrough=dict.fromkeys(("u", "u_hat", "e", "e_i", "chi_i", "saturated"),
                                            ("y_g", "y")))
