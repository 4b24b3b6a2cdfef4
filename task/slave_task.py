"""pythonfmu adapter: the task signals (22), (23) as ``Task.fmu``, so that a whole
experiment runs in a tool that knows nothing of our scenarios.

Parameter ``kind``: 0 for the step-like task (22), 1 for the harmonic task (23).
The output ``y_g`` is the task at the current communication point.
"""

import math

from pythonfmu import Fmi2Slave

from paramspec import ParameterError, SlaveSpec, fmu_state
from paramspec import slave_support as support
from paramspec.slave_support import AccessTables, log_error, register_signals
from task.signals import SIGNALS, TASK_KINDS
from task.signals import Task as TaskSignal

#: What the FMU declares; read by the adapter and by the build.
SLAVE = SlaveSpec(None, SIGNALS)
fmu_state.allow(TaskSignal)


@support.fast_access
class Task(Fmi2Slave):
    author = "rov-lfm-cosim"
    description = "Task signal of the ROV depth experiments: step-like (22) or harmonic (23)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        paper = TaskSignal.paper("step")
        self.kind = 0
        self.y_g0, self.A, self.f, self.phi = paper.y_g0, paper.A, paper.f, paper.phi
        register_signals(self, SLAVE.signals, lambda name: (lambda: self._y_g))
        self._tables = AccessTables(self)
        self._initialized = False
        self._failed = None
        self._signal = paper
        self._t = 0.0
        self._y_g = paper.value(0.0)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._t = float(start_time)

    def exit_initialization_mode(self):
        if self.kind not in (0, 1):
            self._failed = f"parameter kind = {self.kind!r} is invalid: valid is 0 (step) or 1 (harmonic)"
            log_error(self, self._failed)
            return
        try:
            self._signal = TaskSignal(kind=TASK_KINDS[self.kind], y_g0=float(self.y_g0),
                                      A=float(self.A), f=float(self.f), phi=float(self.phi))
        except ParameterError as exc:
            self._failed = str(exc)
            log_error(self, self._failed)
            return
        self._initialized = True
        self._y_g = self._signal.value(self._t)

    def do_step(self, current_time, step_size):
        if self._failed is not None or not self._initialized:
            log_error(self, f"doStep refused: {self._failed or 'not initialized'}")
            return False
        if not (math.isfinite(step_size) and step_size > 0.0):
            log_error(self, f"communication step size {step_size!r} s is invalid: valid is (0, inf)")
            return False
        # Hosts that accumulate their clock (t += h) drift by ~1e-11 s over 100 s; on the
        # 1 ns grid they still switch the step task at the same sample as exact clocks.
        self._t = round(current_time + step_size, 9)
        self._y_g = self._signal.value(self._t)
        return True

    def _inputs_changed(self):
        pass

