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
from regulator.law import LfmRegulator
from regulator.lfm_spec import SLAVE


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

