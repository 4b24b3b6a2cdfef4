"""The regulators the master can run, by name: the FMU each is built as, the plain law
it wraps (for the FMI-free reference loop) and the parameters that make the choice."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields

from paramspec import specs
from plant.rov import RovParameters
from regulator.inverse import InverseDynamics, InverseParameters
from regulator.law import LfmParameters, LfmRegulator
from regulator.pid import PidParameters, PidRegulator

__all__ = ["REGULATORS", "RegulatorChoice", "plain_parameters"]


@dataclass(frozen=True)
class RegulatorChoice:
    """One regulator of a comparison.

    Attributes
    ----------
    name : str
        Short name used on the command line.
    label : str
        Legend text.
    fmu : str
        FMU name (``fmus/<fmu>.fmu``).
    law, params : type
        The plain regulator class and its parameter dataclass.
    parameters : dict
        Parameter values that distinguish this choice (set in the FMU).
    model : callable, optional
        For a controller that carries a model of the plant: the plant values it is told
        (those of the nominal plant a run designs for, as its own parameters).
    """

    name: str
    label: str
    fmu: str
    law: type
    params: type
    parameters: dict = field(default_factory=dict)
    model: Callable[[dict], dict] | None = None


def _inverse_model(plant: dict) -> dict:
    """The nominal plant's values that the inverse-dynamics controller's model takes
    (its parameters named as the plant's)."""
    names = {f.name for f in fields(InverseParameters)} & {f.name for f in fields(RovParameters)}
    return {k: v for k, v in plant.items() if k in names}


REGULATORS: dict[str, RegulatorChoice] = {
    c.name: c for c in (
        RegulatorChoice("lfm", "LFM, paper", "Regulator", LfmRegulator, LfmParameters),
        RegulatorChoice("lfm-exit", "LFM + exit prediction", "Regulator", LfmRegulator,
                        LfmParameters, {"exit_prediction": True}),
        RegulatorChoice("pid", "PID", "PidRegulator", PidRegulator, PidParameters),
        RegulatorChoice("inverse", "inverse dynamics", "InverseDynamics", InverseDynamics,
                        InverseParameters, model=_inverse_model),
    )
}


def plain_parameters(params_cls: type, values: dict) -> object:
    """``params_cls`` from ``values`` given as numbers, bools or text (as ``--set`` gives)."""
    declared = specs(params_cls)
    out = {}
    for name, raw in values.items():
        spec = declared[name][0] if name in declared else None
        if spec is not None and spec.boolean:
            out[name] = raw if isinstance(raw, bool) else str(raw).lower() in ("true", "1")
        elif spec is not None and spec.integer:
            number = float(raw)
            out[name] = int(number) if number.is_integer() else number  # refused later
        else:
            out[name] = float(raw)
    return params_cls(**out)
