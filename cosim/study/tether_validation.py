"""The dynamic tether against the quasi-static one (numbers in docs/model.md).

``python -m cosim.study.tether_validation`` prints, for the towed and the held
configuration: the settled force at rest at 7.5 / 10 / 12.5 m against the quasi-static
table, its convergence in segments (25 / 50 / 100) and in the internal step, the speed
coefficient of the force in a slow constant-speed descent and ascent, and the cost of a
1 ms step; what the damped model (``tether_model = 2``) misses of the line driven up
and down, open loop, with and without its lag; then the closed loop of the harmonic and
the step task on the dynamic line against the same loop on the quasi-static table and on
the damped one: their miss in the force on the ROV and in its depth.
``tests/test_tether_dynamic.py`` and ``tests/test_paper_method.py`` check the same
quantities.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from plant.rov import RovParameters, tether_table
from plant.tether_damping import STEP, oscillate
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
                         depth: float = 10.0, cache=None, lagged: bool = True
                         ) -> dict[str, float]:
    """What the damped quasi-static model (``tether_model = 2``) misses of the dynamic
    line driven along ``depth + amplitude sin(2 pi t / period)`` (m, s), open loop: the
    line's force less ``F_qs(d) - c(d) w + q(d) w^2`` (``w`` the speed through the
    model's lag ``tau``; ``lagged`` false: ``w = v``, the model without it) over the
    second period (the first lets the line forget its start). Returns its RMS (N), its
    part in phase with the depth (N/m, a least-squares fit on ``d - depth``, ``v``,
    ``(d - depth)^2`` and a constant), the RMS the fit leaves (N), the lag of the speed
    force that such an in-phase part means beyond the model's, ``stiffness / (c(depth)
    omega^2)`` (s: a first-order lag ``tau`` of ``-c v`` adds ``c tau v'``, and in this
    motion ``v' = omega^2 (d - depth)``), and the model's ``tau`` (s)."""
    table = tether_table(p.tether(p.U_before))
    damping = p.damping(table, p.U_before)
    omega = 2.0 * math.pi / period
    rows = oscillate(p.dynamic_tether(), table, depth, amplitude, p.U_before, p.towed_end(),
                     2.0 * period, period, cache)
    # The model's lagged speed: exact over each step, whose speed is constant.
    decay = math.exp(-STEP / damping.tau) if lagged and damping.tau > 0.0 else 0.0
    w, kept = 0.0, []
    for k, (x, v, F) in enumerate(rows):
        w = v + (w - v) * decay
        if k >= len(rows) // 2:
            kept.append((x, v, F - table.force(x) - damping.speed_force(x, w)))
    x, v, res = np.array(kept).T
    X = np.column_stack([x - depth, v, (x - depth) ** 2, np.ones_like(x)])
    coef, *_ = np.linalg.lstsq(X, res, rcond=None)
    return {"rms_N": float(np.sqrt(np.mean(res * res))),
            "in_phase_N_per_m": float(coef[0]),
            "left_N": float(np.sqrt(np.mean((res - X @ coef) ** 2))),
            "lag_s": float(coef[0] / (damping.damping_at(depth) * omega * omega)),
            "tau_s": damping.tau}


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
    for towed, period in ((True, 50.0), (True, 200.0), (False, 50.0)):
        for lagged in (True, False):
            r = oscillation_residual(RovParameters(towed=towed), period, lagged=lagged)
            out(f"{'towed' if towed else 'held'}, period {period:.0f} s, damped model "
                f"{'with its lag' if lagged else 'without a lag'} (tau = "
                f"{r['tau_s'] if lagged else 0.0:.2f} s): misses {r['rms_N']:.2f} N RMS, "
                f"{r['in_phase_N_per_m']:.3f} N/m in phase with the depth "
                f"({r['left_N']:.3f} N RMS left), a lag beyond the model's {r['lag_s']:.3f} s")
    names = {0: "quasi-static table", 2: "damped quasi-static"}
    for task in ("harmonic", "step"):
        say(f"closed loop on the dynamic line against the quasi-static models, {task} task "
            "(3 runs of 100 s)")
        for m, miss in closed_loop_miss(scenario=task).items():
            out(f"{task} task, criterion gains, {names[m]} against the dynamic line: F_c "
                f"{miss['F_c_rms_N']:.2f} N RMS ({miss['F_c_max_N']:.1f} N at most), y "
                f"{100 * miss['y_rms_m']:.2f} cm RMS ({100 * miss['y_max_m']:.2f} cm at most)")


if __name__ == "__main__":
    main()
