"""The paper preset's drive: how near the paper's alpha_2 range a plausible thruster comes.

``python -m cosim.study.paper_preset`` scans the thrust-linearised drive's exponent
``thrust_expo`` on the shipped thruster (51-60 % efficient at full command) in the
paper's held configuration, prints alpha_2's extremes over the paper's domain on the
continuum (:func:`regulator.tuning.alpha2_over`) and their miss against the paper's
[0.22, 0.98] s^2/m, and the exponent that minimises the log-square miss (about 2 s).
:data:`plant.presets.PRESETS` ``["paper"]`` holds that exponent, rounded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from plant.presets import preset
from plant.rov import RovModel, RovParameters
from regulator.tuning import Alpha2Range, alpha2_over

__all__ = ["PAPER_ALPHA2", "PresetFit", "alpha2_of", "best_expo", "miss"]

#: The paper's alpha_2 range (s^2/m, section 4.6.2).
PAPER_ALPHA2 = (0.22, 0.98)


@dataclass(frozen=True)
class PresetFit:
    """One exponent's alpha_2 range and its miss against the paper's."""

    thrust_expo: float
    found: Alpha2Range
    score: float  # 1, sum of the two ends' squared log-ratios

    @property
    def misses(self) -> tuple[float, float]:
        """Relative miss at each end (1): ``found / paper - 1``."""
        return (self.found.smallest / PAPER_ALPHA2[0] - 1.0,
                self.found.largest / PAPER_ALPHA2[1] - 1.0)


def alpha2_of(values: dict) -> Alpha2Range:
    """alpha_2's extremes for the plant ``values`` (through its driver)."""
    model = RovModel(RovParameters(**(values | {"tether_model": 0})))
    return alpha2_over(model.dydu, where=model.thrust_follows)


def miss(thrust_expo: float) -> PresetFit:
    """The paper configuration with ``thrust_expo`` against the paper's range."""
    found = alpha2_of(preset("paper") | {"thrust_expo": thrust_expo})
    score = (math.log(found.smallest / PAPER_ALPHA2[0]) ** 2
             + math.log(found.largest / PAPER_ALPHA2[1]) ** 2)
    return PresetFit(thrust_expo, found, score)


def best_expo() -> PresetFit:
    """The exponent in [0, 1] of least miss (bounded Brent, to 1e-3)."""
    from scipy.optimize import minimize_scalar

    res = minimize_scalar(lambda e: miss(e).score, bounds=(0.0, 1.0), method="bounded",
                          options={"xatol": 1e-3})
    return miss(float(res.x))


def main() -> None:
    """Print the scan, the best exponent and the shipped preset's range."""
    print("thrust_expo  min alpha_2 (at u, v)          max alpha_2 (at u, v)          miss")
    for e in (0.0, 0.1, 0.2, 0.26, 0.3, 0.4, 0.6, 1.0):
        f = miss(e)
        (u0, v0), (u1, v1) = f.found.at_smallest, f.found.at_largest
        lo, hi = f.misses
        print(f"{e:11.2f}  {f.found.smallest:.4f} ({u0:+.3f}, {v0:+.3f})  "
              f"{f.found.largest:8.4f} ({u1:+.3f}, {v1:+.3f})  {100 * lo:+.0f} % / "
              f"{100 * hi:+.0f} %  (score {f.score:.4f})")
    best = best_expo()
    print(f"least miss at thrust_expo = {best.thrust_expo:.4f}: [{best.found.smallest:.4f}, "
          f"{best.found.largest:.4f}] s^2/m")
    shipped = miss(preset("paper")["thrust_expo"])
    lo, hi = shipped.misses
    print(f"preset paper (thrust_expo = {shipped.thrust_expo:g}): [{shipped.found.smallest:.4f}, "
          f"{shipped.found.largest:.4f}] s^2/m against [0.22, 0.98]: {100 * lo:+.1f} % and "
          f"{100 * hi:+.1f} %")


if __name__ == "__main__":
    main()
