"""The samples of a campaign: a seeded design on the unit hypercube (scipy.stats.qmc),
mapped through each distribution's quantile function."""

from __future__ import annotations

import numpy as np

from cosim.campaign.spec import CampaignSpec

__all__ = ["design_points", "samples"]


def design_points(n: int, d: int, design: str, seed: int) -> np.ndarray:
    """``n`` points in [0, 1)^d: Latin hypercube (one point in each of ``n`` strata of
    every coordinate), scrambled Sobol, or plain uniform random; the same for the same
    arguments."""
    if d == 0:
        return np.zeros((n, 0))
    if design == "random":
        return np.random.default_rng(seed).random((n, d))
    from scipy.stats import qmc

    if design == "lhs":
        return qmc.LatinHypercube(d=d, seed=seed).random(n)
    import warnings

    with warnings.catch_warnings():  # Sobol's balance needs n = 2^m; other n are allowed
        warnings.simplefilter("ignore", UserWarning)
        return qmc.Sobol(d=d, scramble=True, seed=seed).random(n)


def samples(spec: CampaignSpec) -> list[dict[str, float]]:
    """One dict per sample: every varied and derived parameter (``FMU.NAME``) -> value.
    A ``grid`` design gives every combination of the values, the first distribution
    varying slowest."""
    if spec.design == "grid":
        import itertools

        combos = itertools.product(*(d.args for d in spec.vary))
        rows = [dict(zip((d.target for d in spec.vary), (float(v) for v in c), strict=True))
                for c in combos]
    else:
        dims = spec.dimensions
        points = design_points(spec.samples, len(dims), spec.design, spec.seed)
        rows = []
        for row in points:
            q = dict(zip((d.target for d in dims), row, strict=True))
            rows.append({d.target: float(d.value(q.get(d.target, 0.0))) for d in spec.vary})
    for values in rows:
        for der in spec.derive:
            values[der.target] = der.factor * values[der.source]
    return rows
