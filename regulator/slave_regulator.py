"""pythonfmu adapter: the discrete LFM law as ``Regulator.fmu`` (FMI 2.0 Co-Simulation).

A thin shell over :class:`regulator.law.LfmRegulator` (see
:func:`paramspec.slave_support.regulator_adapter`). Outputs are functions of the inputs
and the integrator state at the current communication point, recomputed when an input
is set, so they are valid after initialization and before the first step. One
``doStep`` of size H runs round(H / T_delta) periods of the law with the inputs held.
The Boolean parameter ``exit_prediction`` switches on the overshoot removal of
docs/overshoot.md (default off: the paper's law).

The module's file name is unique to this FMU: pythonfmu cannot load two FMUs whose
slave scripts share a name in one process.
"""

from pythonfmu import Fmi2Slave

from paramspec import SlaveSpec
from paramspec.slave_support import regulator_adapter
from regulator.law import LfmParameters, LfmRegulator
from regulator.signals import CHI_I, E_I, U_HAT, U_HOLD, Y_G, E, U, Y, saturation_flag

#: What the FMU declares; read by the adapter and by the build. Every output but
#: ``u_hold`` is recomputed from the inputs when one is set; ``e_i`` and ``chi_i`` only
#: change then when exit prediction re-initialises them.
SLAVE = SlaveSpec(LfmParameters, (Y_G, Y, U, U_HAT, E, E_I, CHI_I, U_HOLD,
                                  saturation_flag("integrators hold")),
                  feedthrough=dict.fromkeys(("u", "u_hat", "e", "e_i", "chi_i", "saturated"),
                                            ("y_g", "y")))


@regulator_adapter(LfmRegulator, SLAVE)
class Regulator(Fmi2Slave):
    author = "rov-lfm-cosim"
    description = (
        "Depth regulator by local-functional minimisation with conditional integration: "
        "needs only the task y_g and the measurement y"
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._setup_regulator()

