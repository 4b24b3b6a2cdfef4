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

from paramspec.slave_support import regulator_adapter
from regulator.law import LfmParameters, LfmRegulator

INPUTS = {"y_g": "task (set-point) of the controlled variable",
          "y": "measured controlled variable"}
OUTPUTS = {
    "u": "limited control signal",
    "u_hat": "unlimited control signal",
    "e": "control error y_g - y",
    "e_i": "integral of the control error",
    "chi_i": "integral of chi",
    "u_hold": "mean of u over the unsaturated time (exit_prediction's held-effort guess)",
}

#: Units of the non-parameter variables (parameters take theirs from LfmParameters).
UNITS = {"y_g": "m", "y": "m", "u": "1", "u_hat": "1", "e": "m", "e_i": "m.s", "chi_i": "1",
         "u_hold": "1"}


@regulator_adapter(LfmRegulator, LfmParameters, INPUTS, OUTPUTS, flag=(
    "saturated", "saturation flag: u_hat outside [u_min, u_max], integrators hold"))
class Regulator(Fmi2Slave):
    author = "rov-lfm-cosim"
    description = (
        "Depth regulator by local-functional minimisation with conditional integration: "
        "needs only the task y_g and the measurement y"
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._setup_regulator()


#: Read by the build step to complete the model description (units, ranges).
PARAMETERS = LfmParameters
RANGES: dict[str, tuple[float, float]] = {}
