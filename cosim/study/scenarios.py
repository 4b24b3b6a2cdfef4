"""Named experiments: the paper's two (nominal) and the uncertainty study.

In every scenario the regulator's parameters are the same; only the plant, the task or
the measurement changes. ``python -m cosim run --scenario NAME``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from cosim.config import RunConfig
from task.signals import Task

__all__ = ["SCENARIOS", "Scenario"]


@dataclass(frozen=True)
class Scenario:
    """A task, plant parameters and measurement noise.

    Attributes
    ----------
    name : str
        Name on the command line.
    description : str
        One line for tables.
    task : Task
        The task signal.
    plant_parameters : dict
        :class:`plant.rov.RovParameters` values differing from the nominal plant.
    noise_std : float
        White noise on the measured ``y`` (m).
    noise_seed : int
        Seed of the noise.
    """

    name: str
    description: str
    task: Task
    plant_parameters: dict = field(default_factory=dict)
    noise_std: float = 0.0
    noise_seed: int = 0

    def config(self, regulator_parameters: dict | None = None,
               plant_parameters: dict | None = None, **run) -> RunConfig:
        """The :class:`RunConfig` of this scenario; ``plant_parameters`` override the
        scenario's own, ``run`` sets the other fields (duration, dt, coupling, ...)."""
        return RunConfig(task=self.task, regulator_parameters=dict(regulator_parameters or {}),
                         plant_parameters=self.plant_parameters | (plant_parameters or {}),
                         noise_std=self.noise_std, noise_seed=self.noise_seed, **run)


_STEP = Task.paper("step")

#: Wet weight of the ``payload`` scenario's 40 kg (N): an instrument package of mean
#: density 1500 kg/m3 in sea water of 1025 kg/m3, 40 x 9.81 x (1 - 1025/1500) = 124.3 N;
#: the vehicle can still carry it (205.7 N of upward thrust plus the tether's 18-91 N).
PAYLOAD_WET_WEIGHT_N = round(40.0 * 9.81 * (1.0 - 1025.0 / 1500.0), 1)

SCENARIOS: dict[str, Scenario] = {
    s.name: s for s in (
        Scenario("step", "paper's step-like task (22), nominal plant", _STEP),
        Scenario("harmonic", "paper's harmonic task (23), nominal plant", Task.paper("harmonic")),
        Scenario("payload", f"step task; a payload of 40 kg, {PAYLOAD_WET_WEIGHT_N:g} N wet "
                 "weight, captured at t = 60 s", _STEP,
                 {"m_payload": 40.0, "W_payload": PAYLOAD_WET_WEIGHT_N, "t_payload": 60.0}),
        Scenario("current", "step task; the current drops from 1 m/s to 0 at t = 40 s", _STEP,
                 {"dv_wg": 1.0, "t_current": 40.0}),
        Scenario("thrust-loss", "step task; thruster efficiency 70 % from t = 0", _STEP,
                 {"eta_T": 0.7}),
        Scenario("tether-long", "step task; 70 m of tether released instead of 50 m", _STEP,
                 {"L_c": 70.0}),
        Scenario("noise", "step task; white noise of 2 cm std on the measured y (seed 1)",
                 _STEP, noise_std=0.02, noise_seed=1),
        Scenario("step-dynamic", "step task on the dynamic tether (MoorDyn, 50 segments)",
                 _STEP, {"tether_model": 1}),
        Scenario("harmonic-dynamic", "harmonic task on the dynamic tether (MoorDyn, 50 "
                 "segments)", Task.paper("harmonic"), {"tether_model": 1}),
        Scenario("step-held", "step task, the ROV held at x_c = 45 m with no ballast (the "
                 "configuration before issue 13: not an equilibrium)", _STEP, {"towed": False}),
    )
}
