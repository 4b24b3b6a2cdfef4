"""pythonfmu adapter: the inverse-dynamics baseline (paper section 4.3) as
``InverseDynamics.fmu``.

Inputs ``y_g`` and ``y`` as ``Regulator.fmu``, plus what the method needs and the LFM law
does not: the measured speed ``v`` and the task's rate and acceleration (zero when not
connected, right for a piecewise-constant task). A thin shell over
:class:`regulator.inverse.InverseDynamics`; the module's file name is unique to this FMU.
"""

from pythonfmu import Fmi2Slave

from paramspec.slave_support import regulator_adapter
from regulator.inverse import InverseDynamics as Controller
from regulator.inverse import InverseParameters

INPUTS = {"y_g": "task (set-point) of the controlled variable",
          "y": "measured controlled variable",
          "v": "measured speed of the controlled variable, y'",
          "y_g_dot": "rate of the task, y_g'",
          "y_g_ddot": "acceleration of the task, y_g''"}
OUTPUTS = {"u": "limited control signal", "u_hat": "unlimited control signal (model inverse)",
           "e": "control error y_g - y", "a_d": "desired acceleration of the reference model"}
UNITS = {"y_g": "m", "y": "m", "v": "m/s", "y_g_dot": "m/s", "y_g_ddot": "m/s2", "u": "1",
         "u_hat": "1", "e": "m", "a_d": "m/s2"}


@regulator_adapter(Controller, InverseParameters, INPUTS, OUTPUTS, flag=(
    "saturated", "saturation flag: the model inverse is outside [u_min, u_max]"))
class InverseDynamics(Fmi2Slave):
    author = "rov-lfm-cosim"
    description = ("Baseline depth regulator: classical inverse dynamics u_opt on the nominal "
                   "ROV model, with measured speed")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._setup_regulator()


PARAMETERS = InverseParameters
RANGES: dict[str, tuple[float, float]] = {}
