"""pythonfmu adapter: the discrete LFM law as ``Regulator.fmu`` (FMI 2.0 Co-Simulation).

A thin shell over :class:`regulator.law.LfmRegulator`. Outputs are functions of the
inputs and the integrator state at the current communication point, recomputed when an
input is set, so they are valid after initialization and before the first step. One
``doStep`` of size H runs round(H / T_delta) periods of the law with the inputs held.

The module's file name is unique to this FMU: pythonfmu cannot load two FMUs whose
slave scripts share a name in one process.
"""

import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.variables import Boolean

from paramspec import slave_support as support
from paramspec.slave_support import (
    AccessTables,
    ParameterError,
    check_step,
    log_error,
    params_from,
    register_parameters,
)
from regulator.law import LfmParameters, LfmRegulator

#: Units of the non-parameter variables (parameters take theirs from LfmParameters).
UNITS = {
    "y_g": "m", "y": "m", "u": "1", "u_hat": "1", "e": "m", "e_i": "m.s", "chi_i": "1",
}


@support.fast_access
class Regulator(Fmi2Slave):
    author = "rov-lfm-cosim"
    description = (
        "Depth regulator by local-functional minimisation with conditional integration: "
        "needs only the task y_g and the measurement y"
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        register_parameters(self, LfmParameters)
        self.y_g = 0.0
        self.y = 0.0
        self.register_variable(Real("y_g", causality=Fmi2Causality.input,
                                    description="task (set-point) of the controlled variable"))
        self.register_variable(Real("y", causality=Fmi2Causality.input,
                                    description="measured controlled variable"))
        self._law = LfmRegulator(LfmParameters())
        for name, text in (
            ("u", "limited control signal"),
            ("u_hat", "unlimited control signal"),
            ("e", "control error y_g - y"),
            ("e_i", "integral of the control error"),
            ("chi_i", "integral of chi"),
        ):
            self.register_variable(Real(
                name, causality=Fmi2Causality.output, description=text,
                getter=(lambda n=name: getattr(self._law, n)),
            ))
        self.register_variable(Boolean(
            "saturated", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
            description="saturation flag: u_hat outside [u_min, u_max], integrators hold",
            getter=lambda: self._law.saturated,
        ))
        self._tables = AccessTables(self)
        self._initialized = False
        self._failed = None  # message of the error that stops this instance
        self._law.evaluate(self.y_g, self.y)

    def exit_initialization_mode(self):
        try:
            self._law = LfmRegulator(params_from(self, LfmParameters))
        except ParameterError as exc:
            self._failed = str(exc)
            log_error(self, self._failed)
            return
        self._initialized = True
        self._law.evaluate(self.y_g, self.y)

    def do_step(self, current_time, step_size):
        if self._failed is not None:
            log_error(self, f"doStep refused: {self._failed}")
            return False
        if not self._initialized:
            log_error(self, "doStep called before fmi2ExitInitializationMode")
            return False
        n = check_step(step_size, self._law.params.T_delta)
        if isinstance(n, str):
            log_error(self, n)
            return False
        y_g, y = self.y_g, self.y
        if not (math.isfinite(y_g) and math.isfinite(y)):
            log_error(self, f"non-finite input at t = {current_time!r} s: y_g = {y_g!r}, y = {y!r}")
            return False
        law = self._law
        for _ in range(n):
            law.advance()
            law.evaluate(y_g, y)
        return True

    def _inputs_changed(self):
        if not (math.isfinite(self.y_g) and math.isfinite(self.y)):
            log_error(self, f"non-finite input: y_g = {self.y_g!r}, y = {self.y!r}")
            return
        self._law.evaluate(self.y_g, self.y)


#: Read by the build step to complete the model description (units, ranges).
PARAMETERS = LfmParameters
RANGES: dict[str, tuple[float, float]] = {}
