"""pythonfmu adapter: the inverse-dynamics baseline (paper section 4.3) as
``InverseDynamics.fmu``.

Inputs ``y_g`` and ``y`` as ``Regulator.fmu``, plus what the method needs and the LFM law
does not: the measured speed ``v`` and the task's rate and acceleration (zero when not
connected, right for a piecewise-constant task). A thin shell over
:class:`regulator.inverse.InverseDynamics`; the module's file name is unique to this FMU.
"""

from dataclasses import replace

from pythonfmu import Fmi2Slave

from paramspec import SlaveSpec
from paramspec.slave_support import regulator_adapter
from regulator.inverse import InverseDynamics as Controller
from regulator.inverse import InverseParameters
from regulator.signals import A_D, SATURATED, U_HAT, Y_G, Y_G_DDOT, Y_G_DOT, E, U, V, Y

SLAVE = SlaveSpec(InverseParameters, (
    Y_G, Y, V, Y_G_DOT, Y_G_DDOT, U,
    replace(U_HAT, description=f"{U_HAT.description} (model inverse)"), E, A_D,
    replace(SATURATED, description="saturation flag: the model inverse is outside "
                                   "[u_min, u_max]")),
    feedthrough={"e": ("y_g", "y")} | dict.fromkeys(
        ("u", "u_hat", "a_d", "saturated"), ("y_g", "y", "v", "y_g_dot", "y_g_ddot")))


@regulator_adapter(Controller, SLAVE)
class InverseDynamics(Fmi2Slave):
    author = "rov-lfm-cosim"
    description = ("Baseline depth regulator: classical inverse dynamics u_opt on the nominal "
                   "ROV model, with measured speed")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._setup_regulator()

