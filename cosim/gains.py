"""The LFM law's gains for a run: the paper's, criteria (13), (14) for the plant, or the
precision rule for its noise.

``criterion`` applies the paper's method to the plant the run designs for: alpha_2's
extremes over the paper's domain on the continuum (:func:`regulator.tuning.alpha2_over`,
through the plant's driver, the overrun propeller left out), then ``k = k_min`` (rounded
up to three figures, as the paper rounds 24.76 to 24.8) with ``c = n = 10`` and ``h``
from (14) with ``zeta = 1``. ``precise`` takes, inside that same range, the largest k
whose noise activity fits :data:`ACTIVITY_BUDGET` for the run's measurement noise
(:func:`regulator.tuning.precise_gains`, docs/precision.md). ``paper`` is the paper's
k = 24.8 1/m, h = 21.2 1/s (the Regulator FMU's own defaults). The criterion's result is
kept on disk beside the tether tables (``gains/``), keyed by the plant's parameters, the
criterion's inputs and the code that computes it, with a checksum of the result: the
continuum search costs 0.1-1 s.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from cosim.errors import ConfigError
from regulator.law import LfmParameters
from regulator.tuning import PreciseGains, TuningResult, precise_gains

__all__ = ["CRITERION", "GAINS", "Gains", "gains_for"]

GAINS = ("criterion", "precise", "paper")
#: The criterion's ratios and damping, as the paper chooses them (section 4.6.2).
CRITERION = {"c": 10.0, "n": 10.0, "zeta": 1.0}
#: The total variation of u per second ``precise`` allows the noise (1/s): a thruster
#: driven through its full range once a tenth of a second.
ACTIVITY_BUDGET = 20.0


@dataclass(frozen=True)
class Gains:
    """The gains a run's LFM law uses and where they come from.

    Attributes
    ----------
    source : {"criterion", "precise", "paper"}
        How they were chosen.
    k : float
        Gain of the control-function contour (1/m).
    h : float
        Damping of the gradient search (1/s).
    tuning : TuningResult or None
        The criterion's whole result (the alpha_2 range and where its ends are, k_min,
        k_max, T_u); None for the paper's gains.
    plant : dict
        The plant parameters the criterion was applied to, where they differ from the
        nominal plant's (empty for the paper's gains).
    rule : PreciseGains or None
        The precision rule's choice and why (``precise`` only).
    """

    source: str
    k: float
    h: float
    tuning: TuningResult | None = None
    plant: dict[str, Any] | None = None
    rule: PreciseGains | None = None

    def parameters(self) -> dict[str, float]:
        """The regulator parameters they set."""
        return {"k": self.k, "h": self.h}

    def as_dict(self) -> dict[str, Any]:
        """For a run's JSON."""
        out: dict[str, Any] = {"source": self.source, "k": self.k, "h": self.h}
        if self.tuning is not None:
            out["criterion"] = self.tuning.as_dict()
            out["plant"] = dict(self.plant or {})
        if self.rule is not None:
            out["rule"] = {k: v for k, v in self.rule.as_dict().items() if k != "criterion"}
        return out


def _paper() -> Gains:
    d = LfmParameters()
    return Gains("paper", d.k, d.h)


def gains_for(source: str, plant_parameters: dict[str, Any] | None = None,
              regulator_parameters: dict[str, Any] | None = None,
              noise_std: float = 0.0) -> Gains:
    """The gains of ``source`` for the plant ``plant_parameters`` (values as ``--set``
    gives them, over the nominal plant); ``regulator_parameters`` may set the criterion's
    ``T_r`` and ``T_delta`` (the law's); ``noise_std`` (m) is the run's measurement noise,
    which ``precise`` chooses for.

    Raises
    ------
    ConfigError
        For an unknown source, or a plant value that is not a number.
    regulator.tuning.InfeasibleTuningError
        If criterion (13) has no solution for this plant (k_min > k_max).
    paramspec.ParameterError
        For a plant parameter outside its range.
    """
    if source not in GAINS:
        raise ConfigError(f"gains {source!r} is invalid: valid are {', '.join(GAINS)}")
    if source == "paper":
        return _paper()
    from cosim.regulators import plain_parameters
    from plant.rov import RovParameters

    plant = dict(plant_parameters or {})
    reg = dict(regulator_parameters or {})
    try:
        params = plain_parameters(RovParameters, plant)
        law = plain_parameters(LfmParameters, {k: v for k, v in reg.items()
                                               if k in ("T_r", "T_delta")})
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"the criterion's plant or regulator values: {exc}") from None
    # The map d y''/d u is the thruster's and the mass's: the tether plays no part.
    params = replace(params, tether_model=0)
    criteria = {"T_r": law.T_r, "T_delta": law.T_delta, **CRITERION}
    tuning = _cached(params, criteria)
    if source == "criterion":
        return Gains("criterion", tuning.k, tuning.h, tuning, plant)
    rule = precise_gains((tuning.alpha2_min, tuning.alpha2_max), noise_std, ACTIVITY_BUDGET,
                         u_mean=_hover(params), **criteria)
    return Gains("precise", rule.k, rule.h, tuning, plant, rule)


def _hover(params) -> float:
    """The control the nominal plant holds its initial depth on, within [-1, 1] (1)."""
    from plant.rov import RovModel

    model = RovModel(params)
    u = model.control_for(-(model.F_c + model.ballast + params.F_b))
    return min(max(u, -1.0), 1.0)


def _tune(params, criteria: dict[str, float]) -> TuningResult:
    from plant.rov import RovModel
    from regulator.tuning import tune_from_map

    model = RovModel(params)
    return tune_from_map(model.dydu, where=model.thrust_follows, **criteria)


#: This process's results by key: a campaign worker asks for the same gains every run.
_MEMO: dict[str, TuningResult] = {}


def _cached(params, criteria: dict[str, float]) -> TuningResult:
    key = json.dumps({"plant": asdict(params), "criteria": criteria, "code": _code()},
                     sort_keys=True)
    if key not in _MEMO:
        _MEMO[key] = _from_disk_or_computed(key, params, criteria)
    return _MEMO[key]


def _from_disk_or_computed(key: str, params, criteria: dict[str, float]) -> TuningResult:
    from plant.tether_cache import cache_root, read_entry, write_entry

    root = cache_root()
    path = (root / "gains" / f"{hashlib.sha256(key.encode()).hexdigest()[:32]}.json"
            if root is not None else None)
    record = read_entry(path) if path is not None else None
    if record is not None:
        with contextlib.suppress(ValueError, KeyError, TypeError, AttributeError):
            if record["key"] == key:
                values = record["result"]
                for name in ("alpha2_min_at", "alpha2_max_at"):
                    if values.get(name) is not None:
                        values[name] = tuple(float(x) for x in values[name])
                names = {f.name for f in fields(TuningResult)}
                if set(values) == names:
                    return TuningResult(**values)
    result = _tune(params, criteria)
    if path is not None:
        write_entry(path, {"key": key, "result": result.as_dict()})
    return result


@functools.cache
def _code() -> str:
    """Hash of the code the criterion's result depends on."""
    import plant.propulsion
    import plant.rov
    import regulator.tuning

    return hashlib.sha256(b"".join(Path(m.__file__).read_bytes() for m in (
        plant.propulsion, plant.rov, regulator.tuning))).hexdigest()[:16]
