"""pythonfmu adapter: the baseline PID regulator as ``PidRegulator.fmu``.

Same interface as ``Regulator.fmu`` (inputs ``y_g``, ``y``; output ``u`` and the
saturation flag), so a master swaps one for the other by file name. A thin shell over
:class:`regulator.pid.PidRegulator`; the module's file name is unique to this FMU.
"""

from pythonfmu import Fmi2Slave

from paramspec.slave_support import regulator_adapter
from regulator.pid import PidParameters, PidRegulator

INPUTS = {"y_g": "task (set-point) of the controlled variable",
          "y": "measured controlled variable"}
OUTPUTS = {"u": "limited control signal", "u_hat": "unlimited control signal",
           "e": "control error y_g - y", "e_i": "integral of the control error"}
UNITS = {"y_g": "m", "y": "m", "u": "1", "u_hat": "1", "e": "m", "e_i": "m.s"}


@regulator_adapter(PidRegulator, PidParameters, INPUTS, OUTPUTS, flag=(
    "saturated", "saturation flag: u_hat outside [u_min, u_max], the integral holds"))
class PidRegulator(Fmi2Slave):
    author = "rov-lfm-cosim"
    description = ("Baseline depth regulator: PID with derivative on the filtered measurement "
                   "and conditional-integration anti-windup")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._setup_regulator()


PARAMETERS = PidParameters
RANGES: dict[str, tuple[float, float]] = {}
