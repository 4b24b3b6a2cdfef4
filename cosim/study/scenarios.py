"""Named experiments: the paper's two (nominal), the uncertainty study, the dynamic
tether and the paper's own configuration.

In every scenario the regulator's gains are chosen for the plant the scenario starts
from, its preset (:mod:`plant.presets`), by criteria (13), (14) or as the paper's
(:mod:`cosim.gains`); the scenario's own changes (a payload, a current, a thrust loss,
noise...) are what the regulator is not told. ``python -m cosim run --scenario NAME``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cosim.config import RunConfig
from cosim.gains import Gains, gains_for
from cosim.regulators import REGULATORS
from plant.presets import preset as preset_values
from task.signals import Task

__all__ = ["LFM", "SCENARIOS", "Scenario", "ScenarioRun"]

#: The controllers whose gains ``--gains`` chooses: the LFM law's.
LFM = ("lfm", "lfm-exit")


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
    preset : str
        The plant preset it starts from (:data:`plant.presets.PRESETS`): the plant the
        gains are chosen for.
    """

    name: str
    description: str
    task: Task
    plant_parameters: dict = field(default_factory=dict)
    noise_std: float = 0.0
    noise_seed: int = 0
    preset: str = "default"

    def config(self, regulator_parameters: dict | None = None,
               plant_parameters: dict | None = None, **run) -> RunConfig:
        """The :class:`RunConfig` of this scenario; ``plant_parameters`` override the
        scenario's own, ``run`` sets the other fields (duration, dt, coupling, ...)."""
        return RunConfig(task=self.task, regulator_parameters=dict(regulator_parameters or {}),
                         plant_parameters=self.plant_parameters | (plant_parameters or {}),
                         noise_std=self.noise_std, noise_seed=self.noise_seed, **run)

    def run(self, controller: str | None, *, gains: str = "criterion", preset: str | None = None,
            regulator_overrides: dict | None = None, plant_overrides: dict | None = None,
            **run: Any) -> ScenarioRun:
        """What ``controller`` runs on this scenario: the plant of ``preset`` (default the
        scenario's own) with the scenario's changes and ``plant_overrides`` on top; for
        the LFM law, the gains of ``gains`` for that preset with ``plant_overrides`` (not
        the scenario's changes: the regulator is not told of them), for a controller
        with a model of the plant (inverse dynamics), that nominal plant as its model;
        then the controller's own parameters and ``regulator_overrides``. ``run`` sets the
        other :class:`RunConfig` fields. ``controller`` None (a regulator FMU of
        another kind): no parameters of its own, no gains.

        Raises
        ------
        paramspec.ParameterError
            For an unknown preset (or a plant value the criterion refuses).
        regulator.tuning.InfeasibleTuningError
            If criterion (13) has no solution for that plant.
        """
        name = preset if preset is not None else self.preset
        base = preset_values(name)
        plant_overrides = dict(plant_overrides or {})
        regulator_overrides = dict(regulator_overrides or {})
        chosen = None
        if controller in LFM:
            chosen = gains_for(gains, base | plant_overrides, regulator_overrides,
                               noise_std=self.noise_std)
        choice = REGULATORS.get(controller)
        own = dict(choice.parameters) if choice is not None else {}
        if choice is not None and choice.model is not None:  # told the nominal plant
            own |= choice.model(base | plant_overrides)
        reg = own | (chosen.parameters() if chosen is not None else {}) | regulator_overrides
        config = RunConfig(task=self.task, regulator_parameters=reg,
                           plant_parameters=base | self.plant_parameters | plant_overrides,
                           noise_std=self.noise_std, noise_seed=self.noise_seed, **run)
        return ScenarioRun(self, config, name, chosen)


@dataclass(frozen=True)
class ScenarioRun:
    """A scenario made into one run.

    Attributes
    ----------
    scenario : Scenario
        The scenario.
    config : RunConfig
        What the master runs.
    preset : str
        The plant preset used.
    gains : Gains or None
        The LFM law's gains and their source (None for another controller).
    """

    scenario: Scenario
    config: RunConfig
    preset: str
    gains: Gains | None

    @property
    def kind(self) -> str:
        """What sets the run's cost per step, for a command's ETA: its tether."""
        model = self.config.plant_parameters.get("tether_model", 0)
        try:
            model = int(float(model))
        except (TypeError, ValueError):  # refused later, by the FMU, with its range
            pass
        return {0: "quasi-static", 1: "dynamic-tether", 2: "damped-tether"}.get(
            model, f"tether_model={model}")

    def record(self) -> dict[str, Any]:
        """What a run's JSON says of its choices: the preset and the gains."""
        return {"preset": self.preset,
                "gains": self.gains.as_dict() if self.gains is not None else None}


_STEP = Task.paper("step")

#: Wet weight of the ``payload`` scenario's 40 kg (N): an instrument package of mean
#: density 1500 kg/m3 in sea water of 1025 kg/m3, 40 x 9.81 x (1 - 1025/1500) = 124.3 N;
#: the towed vehicle carries it at 10 m, but its climb to 7.5 m would take 243.9 N of the
#: thruster's 205 N (docs/results.md: the limit shows as it should).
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
        Scenario("step-held", "paper's step-like task (22) in the paper's configuration "
                 "(preset paper: held 45 m aft, no ballast)", _STEP, preset="paper"),
        Scenario("harmonic-held", "paper's harmonic task (23) in the paper's configuration "
                 "(preset paper)", Task.paper("harmonic"), preset="paper"),
    )
}
