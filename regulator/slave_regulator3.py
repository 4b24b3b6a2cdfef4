"""pythonfmu3 adapter: the discrete LFM law as ``Regulator3.fmu`` (FMI 3.0 Co-Simulation).

The FMI 3.0 twin of ``Regulator.fmu`` (:mod:`regulator.slave_regulator`): the same law,
parameters, inputs, outputs and units, in FMI 3.0's types (Float64, Int32, Boolean) with
the independent variable ``time``; see :func:`paramspec.slave_support3.regulator_adapter3`.
One ``fmi3DoStep`` of size H runs round(H / T_delta) periods of the law with the inputs
held.

The module's file name is unique to this FMU, as for the FMI 2.0 slaves.
"""

from pythonfmu3 import Fmi3Slave

from paramspec.slave_support3 import regulator_adapter3
from regulator.law import LfmRegulator
from regulator.lfm_spec import SLAVE


@regulator_adapter3(LfmRegulator, SLAVE)
class Regulator3(Fmi3Slave):
    author = "rov-lfm-cosim"
    description = (
        "Depth regulator by local-functional minimisation with conditional integration "
        "(FMI 3.0): needs only the task y_g and the measurement y"
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._setup_regulator()
