"""pythonfmu adapter: the ROV + tether model as ``RovPlant.fmu`` (FMI 2.0 Co-Simulation).

A thin shell over :class:`plant.rov.RovModel`. The tether table is built when
initialization ends (parameters are then known); outputs are valid from then on and
before the first step. One ``doStep`` of any size integrates with RK4 sub-steps of at
most ``dt_int`` with ``u`` held. ``u`` outside [-1, 1] is clamped and reported once in the
log; a non-finite ``u`` is an error. A state that diverges (non-finite or absurd) fails
the step with a message saying so; exceeding ``F_break`` sets ``tether_overload`` and
fails the step.

The module's file name is unique to this FMU (see slave_regulator.py).
"""

import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Boolean

from paramspec import slave_support as support
from paramspec.slave_support import (
    AccessTables,
    ParameterError,
    log_error,
    params_from,
    register_parameters,
)
from plant.rov import RovModel, RovParameters

UNITS = {"u": "1", "y": "m", "v": "m/s", "a": "m/s2", "F_p": "N", "F_h": "N", "F_c": "N"}


@support.fast_access
class RovPlant(Fmi2Slave):
    author = "rov-lfm-cosim"
    description = (
        "Vertical motion of a tethered ROV (paper eq. 21): DC-motor thruster, body drag and a "
        "quasi-static towed tether"
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        register_parameters(self, RovParameters)
        self.u = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    description="control signal, [-1, 1]"))
        self._model = None
        for name, text in (
            ("y", "vertical position relative to the vessel, positive up"),
            ("v", "vertical speed, positive up"),
            ("a", "vertical acceleration"),
            ("F_p", "propulsion force (vertical, positive up)"),
            ("F_h", "hydrodynamic drag of the body"),
            ("F_c", "tether force on the ROV (vertical, positive up)"),
        ):
            self.register_variable(Real(
                name, causality=Fmi2Causality.output, description=text,
                getter=(lambda n=name: self._output(n)),
            ))
        self.register_variable(Boolean(
            "tether_overload", causality=Fmi2Causality.output,
            variability=Fmi2Variability.discrete,
            description="tether force beyond F_break (emergency)",
            getter=lambda: self._model is not None and self._model.overload,
        ))
        self._tables = AccessTables(self)
        self._failed = None
        self._initialized = False
        self._clamp_reported = False

    def _output(self, name):
        if self._model is None:
            # Before initialization ends: the state is the initial one and forces are unknown.
            return {"y": self.y0, "v": self.v0}.get(name, 0.0)
        return getattr(self._model, name)

    def exit_initialization_mode(self):
        try:
            self._model = RovModel(params_from(self, RovParameters))
        except (ParameterError, RuntimeError) as exc:
            self._failed = str(exc)
            log_error(self, self._failed)
            return
        self._initialized = True
        self._set_u(self.u)

    def _set_u(self, u):
        if not math.isfinite(u):
            self._failed = f"non-finite input u = {u!r}"
            log_error(self, self._failed)
            return
        if self._model.set_input(u) and not self._clamp_reported:
            self._clamp_reported = True
            self.log(f"input u = {u!r} outside [-1, 1] clamped (reported once)",
                     Fmi2Status.warning)

    def do_step(self, current_time, step_size):
        if self._failed is not None:
            log_error(self, f"doStep refused: {self._failed}")
            return False
        if self._model is None:
            log_error(self, "doStep called before fmi2ExitInitializationMode")
            return False
        if not (math.isfinite(step_size) and step_size > 0.0):
            log_error(self, f"communication step size {step_size!r} s is invalid: valid is (0, inf)")
            return False
        model = self._model
        model.advance(current_time, step_size)
        diverged = model.divergence()
        if diverged is not None:
            self._failed = diverged
            log_error(self, self._failed)
            return False
        if model.overload:
            p = model.params
            self._failed = (f"tether overload at t = {model.t:.6g} s: |F_c| = {abs(model.F_c):.6g} N "
                            f"exceeds F_break = {p.F_break:g} N (depth {-model.y:.4g} m)")
            log_error(self, self._failed)
            return False
        return True

    def _inputs_changed(self):
        if self._initialized:
            self._set_u(self.u)


PARAMETERS = RovParameters
RANGES = {"u": (-1.0, 1.0)}
