"""pythonfmu adapter: the baseline PID regulator as ``PidRegulator.fmu``.

Same interface as ``Regulator.fmu`` (inputs ``y_g``, ``y``; output ``u`` and the
saturation flag), so a master swaps one for the other by file name. A thin shell over
:class:`regulator.pid.PidRegulator`; the module's file name is unique to this FMU.
"""

from pythonfmu import Fmi2Slave

from paramspec import SlaveSpec
from paramspec.slave_support import regulator_adapter
from regulator.pid import PidParameters, PidRegulator
from regulator.signals import E_I, U_HAT, Y_G, E, U, Y, saturation_flag

SLAVE = SlaveSpec(PidParameters, (Y_G, Y, U, U_HAT, E, E_I,
                                  saturation_flag("the integral holds")),
                  feedthrough=dict.fromkeys(("u", "u_hat", "e", "saturated"), ("y_g", "y")))


@regulator_adapter(PidRegulator, SLAVE)
class PidRegulator(Fmi2Slave):
    author = "rov-lfm-cosim"
    description = ("Baseline depth regulator: PID with derivative on the filtered measurement "
                   "and conditional-integration anti-windup")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._setup_regulator()

