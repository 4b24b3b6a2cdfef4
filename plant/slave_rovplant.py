"""pythonfmu adapter: the ROV + tether model as ``RovPlant.fmu`` (FMI 2.0 Co-Simulation).

A thin shell over :class:`plant.rov.RovModel`. The tether table is built when
initialization ends (parameters are then known); outputs are valid from then on and
before the first step. One ``doStep`` of any size integrates with RK4 sub-steps of at
most ``dt_int`` with ``u`` held. ``u`` outside [-1, 1] is clamped and reported once in the
log; a non-finite ``u`` is an error. A state that diverges (non-finite or absurd) fails
the step with a message saying so; a tension beyond ``F_break`` anywhere along the
tether sets ``tether_overload`` and fails the step, naming where. With
``tether_model = 1`` the tether is MoorDyn's lumped-mass line (:mod:`plant.tether_dynamic`):
a setting it cannot run stably is refused when initialization ends, a line that goes
unstable fails the step with a message saying so, and a Python without a working
``moordyn`` says so at instantiation (``tether_model = 0`` needs nothing of it;
``tether_model = 2`` needs it once per parameter set, to measure its damping).

The module's file name is unique to this FMU (see slave_regulator.py).
"""

import math
import operator

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status

from paramspec import SlaveSpec, fmu_state
from paramspec import slave_support as support
from paramspec.slave_support import (
    AccessTables,
    ParameterError,
    log_error,
    params_from,
    register_parameters,
    register_signals,
)
from plant.rov import RovModel, RovParameters
from plant.signals import SIGNALS
from plant.tether import TetherSolveError
from plant.tether_dynamic import DynamicTetherError, moordyn_problem

#: What the FMU declares; read by the adapter and by the build. Setting ``u`` changes
#: the thrust, the acceleration and the thruster's operating point at once; the state,
#: the other forces and the energy drawn only in doStep
#: (so a regulator whose ``u`` depends on ``y`` forms no algebraic loop with the plant).
SLAVE = SlaveSpec(RovParameters, SIGNALS, feedthrough={
                      name: ("u",) for name in ("F_p", "a", "n_p", "I_a", "P_el", "P_shaft")},
                  requires={"scipy": "only for a heavy tether, w_c > 0, whose shallow nodes "
                                     "are shot",
                            "moordyn": "only for the dynamic tether, tether_model = 1, and "
                                       "once per parameter set to measure the damping of "
                                       "tether_model = 2"})


fmu_state.allow(RovModel, RovParameters)


@support.fast_access
class RovPlant(Fmi2Slave):
    author = "rov-lfm-cosim"
    description = (
        "Vertical motion of a tethered ROV (paper eq. 21): DC-motor thruster, body drag and a "
        "towed tether, quasi-static or dynamic (MoorDyn)"
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        register_parameters(self, RovParameters)
        self._model = None
        register_signals(self, SLAVE.signals, lambda n: (lambda: self._output(n)))
        self._tables = AccessTables(self)
        self._failed = None
        self._initialized = False
        self._clamp_reported = False
        self._moordyn = moordyn_problem(full=False)
        self._moordyn_warned = False
        if self._moordyn is not None:  # the default tether needs nothing of it: a note
            self.log(f"moordyn is not importable in this Python: the dynamic tether "
                     f"(tether_model = 1) is unavailable here; {support.running_python()}",
                     Fmi2Status.ok)

    #: The model's attributes behind the outputs, in their registration order.
    _model_outputs = operator.attrgetter(*(
        "overload" if s.name == "tether_overload" else s.name
        for s in SIGNALS if s.causality == "output"))

    def _fast_outputs(self):
        if self._model is None:
            return tuple(self._output(s.name) for s in SIGNALS if s.causality == "output")
        return self._model_outputs(self._model)

    def _fast_inputs_changed(self, values):
        if self._initialized:  # u finite and in [-1, 1]: the shim checked
            self._model.set_input(values[0])

    def _state_refusal(self):
        """Why this instance's state cannot be taken, or None."""
        if self._model is not None and self._model._dyn is not None:
            return ("with tether_model = 1 the dynamic tether's MoorDyn line cannot be saved "
                    "in an FMU state: fmi2GetFMUstate is not supported with it")
        return None

    def _output(self, name):
        if self._model is None:
            # Before initialization ends: the state is the initial one, forces are unknown.
            return {"y": self.y0, "v": self.v0, "tether_overload": False}.get(name, 0.0)
        return getattr(self._model, name if name != "tether_overload" else "overload")

    def exit_initialization_mode(self):
        try:
            params = params_from(self, RovParameters)
            if params.tether_model == 1 and self._moordyn is not None:
                raise DynamicTetherError(f"{self._moordyn}. {support.running_python()}")
            self._model = RovModel(params)
        except (ParameterError, TetherSolveError, DynamicTetherError) as exc:
            self._failed = str(exc)
            if isinstance(exc.__cause__, ImportError):
                self._failed += f". {support.running_python()}"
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
        try:
            model.advance(current_time, step_size)
        except DynamicTetherError as exc:
            self._failed = str(exc)
            log_error(self, self._failed)
            return False
        diverged = model.divergence()
        if diverged is not None:
            self._failed = diverged
            log_error(self, self._failed)
            return False
        if model.overload:
            self._failed = model.overload_message()
            log_error(self, self._failed)
            return False
        return True

    def _inputs_changed(self):
        if self._initialized:
            self._set_u(self.u)
        elif (self._moordyn is not None and self.tether_model in (1, 2)
              and not self._moordyn_warned):
            self._moordyn_warned = True  # once: initialization fails for 1, may for 2
            self.log(f"tether_model = {self.tether_model} set, but {self._moordyn}; "
                     f"{support.running_python()}", Fmi2Status.warning)

