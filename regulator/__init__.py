"""The regulator: the control law of local-functional minimisation and its tuning.

Plain Python with no FMI in it; ``slave_regulator.py`` beside it is the thin pythonfmu
adapter that becomes ``fmus/Regulator.fmu``.
"""

from regulator.law import LfmParameters, LfmRegulator
from regulator.tuning import (
    InfeasibleTuningError,
    TuningResult,
    alpha2_range_from_map,
    tune,
    tune_from_map,
)

__all__ = [
    "InfeasibleTuningError",
    "LfmParameters",
    "LfmRegulator",
    "TuningResult",
    "alpha2_range_from_map",
    "tune",
    "tune_from_map",
]
