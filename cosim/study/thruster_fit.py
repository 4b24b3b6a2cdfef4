"""Refit of the thruster's constants with bounds on its operating point.

``python -m cosim.study.thruster_fit`` runs the fit (scipy differential evolution, a
few minutes) and prints the constants and what they reach; :func:`operating_checks` is
what ``tests/test_plant.py`` holds the shipped constants to.

Bounds, each at ``u = +-1`` and ``v`` in {0, +-0.7} m/s:

- the motor's shaft power over its electrical power at least :data:`MIN_EFFICIENCY`;
- the motor at :data:`SPEED_FRACTION` of its no-load speed ``U / k_e`` (a DC motor's
  efficiency peaks at 80-90 % of it; below half it is past its best and heating);
- the propeller no better than momentum theory allows: its figure of merit
  ``P_ideal / P_shaft`` at bollard, ``P_ideal = T^1.5 / sqrt(2 rho A)``, at most
  :data:`MAX_FIGURE_OF_MERIT` (a ducted propeller can pass 1 of the open disc, ideally
  sqrt(2); real ducted thrusters reach 0.8-1.0 of it);
- open-water curves with zero thrust at ``J`` in [0.5, 1.3] and zero torque beyond it.

Targets: ``F_p(+1, 0) = 205 N``, ``F_p(-1, 0) = -126 N`` (within 2 %, Table-1) and the
paper's alpha_2 range [0.22, 0.98] s^2/m, as close as the bounds allow.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace

from plant.propulsion import PropulsionParameters, Thruster

__all__ = ["MAX_FIGURE_OF_MERIT", "MIN_EFFICIENCY", "SPEED_FRACTION", "alpha2_extremes",
           "operating_checks"]

MIN_EFFICIENCY = 0.5  # 1, P_shaft / P_el at full command
SPEED_FRACTION = (0.5, 0.95)  # 1, motor speed over its no-load speed at full command
MAX_FIGURE_OF_MERIT = 1.0  # 1, bollard figure of merit against the open actuator disc
MASS = 100.0  # kg, Table-1's m (alpha_2 = m / dF_p/du)
RHO = 1025.0  # kg/m^3
POINTS = [(u, v) for u in (1.0, -1.0) for v in (0.0, 0.7, -0.7)]

# (name, low, high) of the fitted constants; k_u is Table-1's 310 V.
BOUNDS = [
    ("R_a", 2.0, 200.0), ("k_e", 0.05, 2.0), ("b_m", 0.0, 2e-3), ("tau_f", 0.0, 0.5),
    ("N_g", 1.0, 20.0), ("D_p", 0.15, 0.35),
    ("K_T0", 0.3, 0.6), ("K_T1", 0.2, 0.9), ("K_Q0", 0.02, 0.09), ("K_Q1", 0.0, 0.08),
    ("K_T0r", 0.2, 0.6), ("K_T1r", 0.1, 0.9), ("K_Q0r", 0.02, 0.09), ("K_Q1r", 0.0, 0.08),
]


def alpha2_extremes(th: Thruster, n_u: int = 37, n_v: int = 41) -> tuple[float, float, float]:
    """(min, max) of alpha_2 = m / dF_p/du (s^2/m) over u in [-1,-0.1] U [0.1,1],
    v in [-1, 1] m/s where the thrust has the command's sign, and the share of that
    domain (1) where it has not (the propeller overrun by the flow: not counted)."""
    lo, hi, out, n = math.inf, 0.0, 0, 0
    for i in range(n_u):
        a = 0.1 + 0.9 * i / (n_u - 1)
        for u in (a, -a):
            for j in range(n_v):
                v = -1.0 + 2.0 * j / (n_v - 1)
                n += 1
                if th.force(u, v) * u <= 0.0 or th.force(u - math.copysign(1e-4, u), v) * u <= 0.0:
                    out += 1
                    continue
                g = th.dforce_du(u, v, 1e-5)
                if g <= 0.0:
                    out += 1
                    continue
                alpha = MASS / g
                lo, hi = min(lo, alpha), max(hi, alpha)
    return lo, hi, out / n


def operating_checks(p: PropulsionParameters, rho: float = RHO) -> dict[str, float]:
    """The quantities the bounds hold, at their worst over :data:`POINTS`."""
    th = Thruster(p, rho)
    eff, frac = [], []
    for u, v in POINTS:
        op = th.operating_point(u, v)
        eff.append(op.P_shaft / op.P_el)
        w_m = 2.0 * math.pi * p.N_g * abs(op.n_p)
        frac.append(w_m * p.k_e / (p.k_u * abs(u)))
    area = math.pi * p.D_p**2 / 4.0
    fom = []
    for u in (1.0, -1.0):
        op = th.operating_point(u, 0.0)
        fom.append(abs(op.F) ** 1.5 / math.sqrt(2.0 * rho * area) / op.P_shaft)
    return {
        "F_up": th.force(1.0, 0.0), "F_down": th.force(-1.0, 0.0),
        "efficiency_min": min(eff), "speed_fraction_min": min(frac),
        "speed_fraction_max": max(frac), "figure_of_merit_max": max(fom),
        "J_zero_thrust": p.K_T0 / p.K_T1, "J_zero_thrust_r": p.K_T0r / p.K_T1r,
        "J_zero_torque": p.K_Q0 / max(p.K_Q1, 1e-12),
        "J_zero_torque_r": p.K_Q0r / max(p.K_Q1r, 1e-12),
        "thrust_per_power_up": th.force(1.0, 0.0) / th.operating_point(1.0, 0.0).P_el,
        "thrust_per_power_down": -th.force(-1.0, 0.0) / th.operating_point(-1.0, 0.0).P_el,
    }


def _params(x) -> PropulsionParameters:
    return replace(PropulsionParameters(), **{b[0]: float(v) for b, v in zip(BOUNDS, x,
                                                                             strict=True)})


def _cost(x, coarse: bool = True) -> float:
    try:
        p = _params(x)
        c = operating_checks(p)
        th = Thruster(p, RHO)
        a_lo, a_hi, out = alpha2_extremes(th, 10, 11) if coarse else alpha2_extremes(th)
    except (ValueError, ZeroDivisionError, OverflowError):
        return 1e9
    pen = 0.0
    pen += (c["F_up"] / 205.0 - 1.0) ** 2 * 1e4 + (c["F_down"] / -126.0 - 1.0) ** 2 * 1e4
    pen += max(0.0, MIN_EFFICIENCY + 0.01 - c["efficiency_min"]) ** 2 * 1e5
    pen += max(0.0, SPEED_FRACTION[0] + 0.01 - c["speed_fraction_min"]) ** 2 * 1e5
    pen += max(0.0, c["speed_fraction_max"] - SPEED_FRACTION[1]) ** 2 * 1e5
    pen += max(0.0, c["figure_of_merit_max"] - MAX_FIGURE_OF_MERIT) ** 2 * 1e5
    for key in ("J_zero_thrust", "J_zero_thrust_r"):
        pen += (max(0.0, 0.5 - c[key]) + max(0.0, c[key] - 1.3)) ** 2 * 1e4
    for key, jt in (("J_zero_torque", "J_zero_thrust"), ("J_zero_torque_r", "J_zero_thrust_r")):
        pen += max(0.0, c[jt] + 0.1 - c[key]) ** 2 * 1e4
    if not math.isfinite(a_lo):
        return 1e8
    pen += math.log(a_lo / 0.22) ** 2 + math.log(a_hi / 0.98) ** 2 + 1.0 * out
    return pen


def main() -> None:
    """Run the fit and print the constants and the checks."""
    import sys
    import time

    from scipy.optimize import differential_evolution, minimize

    bounds = [(lo, hi) for _, lo, hi in BOUNDS]
    start, count = time.monotonic(), {"de": 0, "nm": 0}

    def say(text: str) -> None:  # progress on stderr, the results alone on stdout
        print(f"thruster_fit: {text} ({time.monotonic() - start:.0f} s)", file=sys.stderr,
              flush=True)

    # scipy's callbacks differ between versions in what they pass: only counted here.
    def generation(*_args, **_kw) -> None:
        count["de"] += 1
        if count["de"] % 10 == 0:
            say(f"global search, generation {count['de']} of at most 300")

    def iteration(*_args, **_kw) -> None:
        count["nm"] += 1
        if count["nm"] % 250 == 0:
            say(f"local polish, iteration {count['nm']} of at most 4000")

    say("global search (differential evolution) started")
    res = differential_evolution(_cost, bounds, seed=13, maxiter=300, popsize=20, tol=1e-8,
                                 polish=False, callback=generation)
    say(f"global search done after {count['de']} generations; local polish (Nelder-Mead)")
    res2 = minimize(lambda x: _cost(x, coarse=False), res.x, method="Nelder-Mead",
                    bounds=bounds, options={"maxiter": 4000, "xatol": 1e-7, "fatol": 1e-10},
                    callback=iteration)
    say("done")
    p = _params(res2.x)
    for f in fields(p):
        print(f"{f.name} = {getattr(p, f.name):.5g}")
    for k, v in operating_checks(p).items():
        print(f"{k}: {v:.4g}")
    print("alpha2 (min, max, share overrun):", alpha2_extremes(Thruster(p, RHO)))


if __name__ == "__main__":
    main()
