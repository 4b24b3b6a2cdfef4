"""The dynamic tether against the quasi-static one (issue 13; numbers in docs/model.md).

``python -m cosim.study.tether_validation`` prints, for the towed and the held
configuration: the settled force at rest at 7.5 / 10 / 12.5 m against the quasi-static
table, its convergence in segments (25 / 50 / 100) and in the internal step, the speed
coefficient of the force in a slow constant-speed descent and ascent, and the cost of a
1 ms step. ``tests/test_tether_dynamic.py`` checks the same quantities.
"""

from __future__ import annotations

import time
from dataclasses import replace

from plant.rov import RovParameters, tether_table
from plant.tether_dynamic import DynamicTether

__all__ = ["line", "rest_force", "speed_coefficient", "step_cost"]


def line(p: RovParameters, depth: float, cache=None, **numerics) -> DynamicTether:
    """A settled line for plant ``p`` with the ROV at ``depth`` (m); ``numerics`` override
    ``segments`` / ``dt`` of :meth:`RovParameters.dynamic_tether`."""
    cfg = replace(p.dynamic_tether(), **numerics)
    x0 = tether_table(p.tether(p.U_before)).offset(depth)
    return DynamicTether(cfg, x0, depth, p.U_before, cache, towed=p.towed_end())


def rest_force(p: RovParameters, depth: float, cache=None, **numerics) -> tuple[float, float]:
    """(dynamic, quasi-static) vertical force on the ROV at rest at ``depth`` (N)."""
    d = line(p, depth, cache, **numerics)
    try:
        return d.F_c, tether_table(p.tether(p.U_before)).force(depth)
    finally:
        d.close()


def speed_coefficient(p: RovParameters, speed: float = 0.1, depth: float = 10.0,
                      run_in: float = 20.0, cache=None) -> tuple[float, float, float]:
    """The force's dependence on vertical speed (N per m/s, and the two forces, N): the
    ROV moves at ``speed`` (m/s) down, and in another run up, for ``run_in`` (s) until it
    passes ``depth``; the coefficient is their difference over twice the speed (the rest
    force cancels; the quasi-static model's is 0 by construction)."""
    forces = []
    for v in (-speed, speed):  # down, then up (v is positive up, depth positive down)
        start = depth + v * run_in
        d = line(p, start, cache)
        try:
            for k in range(round(run_in / 1e-3)):
                d.advance(1e-3, start - v * k * 1e-3, v)
            forces.append(d.F_c)
        finally:
            d.close()
    down, up = forces
    return (up - down) / (2.0 * speed), down, up


def step_cost(p: RovParameters, steps: int = 5000) -> float:
    """Wall time of one 1 ms step of the line at rest (s)."""
    d = line(p, -p.y0)
    try:
        t = time.perf_counter()
        for _ in range(steps):
            d.advance(1e-3, -p.y0, 0.0)
        return (time.perf_counter() - t) / steps
    finally:
        d.close()


def main() -> None:
    """Print the validation numbers."""
    for towed in (True, False):
        p = RovParameters(towed=towed)
        name = "towed" if towed else "held"
        for depth in (7.5, 10.0, 12.5):
            dyn, qs = rest_force(p, depth)
            print(f"{name} rest {depth:5.1f} m: dynamic {dyn:9.3f} N, quasi-static {qs:9.3f} N,"
                  f" {100 * (dyn / qs - 1):+.2f} %")
        for segments, dt in ((25, 5e-4), (50, 2.5e-4), (100, 1.25e-4), (50, 1.25e-4)):
            dyn, qs = rest_force(p, 10.0, segments=segments, dt=dt)
            print(f"{name} 10 m, {segments} segments, dt {dt:g} s: {dyn:9.3f} N "
                  f"({100 * (dyn / qs - 1):+.2f} % of quasi-static)")
        for speed in (0.05, 0.1, 0.2):
            c, down, up = speed_coefficient(p, speed)
            print(f"{name} speed coefficient at {speed:g} m/s: {c:+.2f} N per m/s "
                  f"(down {down:.2f} N, up {up:.2f} N)")
        print(f"{name} cost of a 1 ms step: {1e6 * step_cost(p):.1f} us")


if __name__ == "__main__":
    main()
