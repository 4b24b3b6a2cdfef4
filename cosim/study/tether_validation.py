"""The dynamic tether against the quasi-static one (numbers in docs/model.md).

``python -m cosim.study.tether_validation`` prints, for the towed and the held
configuration: the settled force at rest at 7.5 / 10 / 12.5 m against the quasi-static
table, its convergence in segments (25 / 50 / 100) and in the internal step, the speed
coefficient of the force in a slow constant-speed descent and ascent, and the cost of a
1 ms step; then the closed loop of the harmonic task on the dynamic line against the
same loop on the quasi-static table and on the damped one (``tether_model = 2``): their
miss in the force on the ROV and in its depth; and what the damped model misses of the
line driven up and down at a 50 s and a 200 s period. ``tests/test_tether_dynamic.py`` and
``tests/test_paper_method.py`` check the same quantities.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from plant.rov import RovParameters, tether_table
from plant.tether_dynamic import DynamicTether

__all__ = ["closed_loop_miss", "line", "oscillation_residual", "rest_force",
           "speed_coefficient", "step_cost"]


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


def oscillation_residual(p: RovParameters, period: float, amplitude: float = 2.5,
                         depth: float = 10.0, cache=None) -> dict[str, float]:
    """What the damped quasi-static model (``tether_model = 2``) misses of the dynamic
    line driven along ``depth + amplitude sin(2 pi t / period)`` (m, s), open loop: the
    line's force less ``F_qs(d) - c(d) v + q(d) v^2`` over the second period (the first
    lets the line forget its start). Returns its RMS (N), its part in phase with the
    depth (N/m, a least-squares fit on ``d - depth``, ``v``, ``(d - depth)^2`` and a
    constant), the RMS the fit leaves (N), and the lag of the speed force that such an
    in-phase part means, ``tau = stiffness / (c(depth) omega^2)`` (s): a first-order lag
    ``tau`` of ``-c v`` adds ``c tau v'``, and in this motion ``v' = omega^2 (d - depth)``."""
    table = tether_table(p.tether(p.U_before))
    damping = p.damping(table, p.U_before)
    omega, dt = 2.0 * math.pi / period, 1e-3
    n = round(2.0 * period / dt)
    d = line(p, depth, cache)
    rows = []
    try:
        x0 = depth
        for k in range(1, n + 1):
            x = depth + amplitude * math.sin(omega * k * dt)
            v = (x0 - x) / dt  # up; the end moves from x0 to x over the step
            F = d.advance(dt, x0, v)  # the force at the step's end, at x
            if k > n // 2:
                rows.append((x, v, F - table.force(x) - damping.speed_force(x, v)))
            x0 = x
    finally:
        d.close()
    x, v, res = np.array(rows).T
    X = np.column_stack([x - depth, v, (x - depth) ** 2, np.ones_like(x)])
    coef, *_ = np.linalg.lstsq(X, res, rcond=None)
    # speed_force is q v^2 - c v: its odd part at 1 m/s is c.
    c = 0.5 * (damping.speed_force(depth, -1.0) - damping.speed_force(depth, 1.0))
    return {"rms_N": float(np.sqrt(np.mean(res * res))),
            "in_phase_N_per_m": float(coef[0]),
            "left_N": float(np.sqrt(np.mean((res - X @ coef) ** 2))),
            "lag_s": float(coef[0] / (c * omega * omega))}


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


def closed_loop_miss(models: tuple[int, ...] = (0, 2), scenario: str = "harmonic",
                     controller: str = "lfm") -> dict[int, dict[str, float]]:
    """The closed loop of ``scenario`` on the dynamic line (``tether_model = 1``) against
    the same loop on each of ``models``, through the plain models (which equal the FMUs
    to 1e-12): per model the RMS and largest difference of ``F_c`` (N) and ``y`` (m)
    over the whole run, every step."""
    from cosim.plainloop import run_plain
    from cosim.study.scenarios import SCENARIOS

    sc = SCENARIOS[scenario]
    runs = {m: run_plain(sc.run(controller, plant_overrides={"tether_model": m}).config,
                         controller) for m in (1, *models)}
    out = {}
    for m in models:
        dF = runs[m]["F_c"] - runs[1]["F_c"]
        dy = runs[m]["y"] - runs[1]["y"]
        out[m] = {"F_c_rms_N": float(np.sqrt(np.mean(dF * dF))),
                  "F_c_max_N": float(np.max(np.abs(dF))),
                  "y_rms_m": float(np.sqrt(np.mean(dy * dy))),
                  "y_max_m": float(np.max(np.abs(dy)))}
    return out


def main() -> None:
    """Print the validation numbers, each line as soon as it is known (progress of the
    slower parts on stderr)."""
    import functools
    import sys
    import time

    out = functools.partial(print, flush=True)  # each line as it comes, also in a pipe
    start = time.monotonic()

    def say(text: str) -> None:
        out(f"tether_validation: {text} ({time.monotonic() - start:.0f} s)", file=sys.stderr)

    for towed in (True, False):
        say(f"{'towed' if towed else 'held'} line: rest forces, convergence, speed, cost")
        p = RovParameters(towed=towed)
        name = "towed" if towed else "held"
        for depth in (7.5, 10.0, 12.5):
            dyn, qs = rest_force(p, depth)
            out(f"{name} rest {depth:5.1f} m: dynamic {dyn:9.3f} N, quasi-static {qs:9.3f} N,"
                f" {100 * (dyn / qs - 1):+.2f} %")
        for segments, dt in ((25, 5e-4), (50, 2.5e-4), (100, 1.25e-4), (50, 1.25e-4)):
            dyn, qs = rest_force(p, 10.0, segments=segments, dt=dt)
            out(f"{name} 10 m, {segments} segments, dt {dt:g} s: {dyn:9.3f} N "
                f"({100 * (dyn / qs - 1):+.2f} % of quasi-static)")
        for speed in (0.05, 0.1, 0.2):
            c, down, up = speed_coefficient(p, speed)
            out(f"{name} speed coefficient at {speed:g} m/s: {c:+.2f} N per m/s "
                f"(down {down:.2f} N, up {up:.2f} N)")
        out(f"{name} cost of a 1 ms step: {1e6 * step_cost(p):.1f} us")
    say("the damped model against the line driven up and down, 2.5 m about 10 m, open loop")
    for period in (50.0, 200.0):
        r = oscillation_residual(RovParameters(), period)
        out(f"towed, period {period:.0f} s: damped model misses {r['rms_N']:.2f} N RMS, "
            f"{r['in_phase_N_per_m']:.2f} N/m in phase with the depth ({r['left_N']:.2f} N "
            f"RMS left), as a lag of the speed force {r['lag_s']:.2f} s")
    names = {0: "quasi-static table", 2: "damped quasi-static"}
    say("closed loop on the dynamic line against the quasi-static models (3 runs of 100 s)")
    for m, miss in closed_loop_miss().items():
        out(f"harmonic task, criterion gains, {names[m]} against the dynamic line: F_c "
            f"{miss['F_c_rms_N']:.2f} N RMS ({miss['F_c_max_N']:.1f} N at most), y "
            f"{100 * miss['y_rms_m']:.2f} cm RMS ({100 * miss['y_max_m']:.1f} cm at most)")


if __name__ == "__main__":
    main()
