"""``python -m cosim tune``: criteria (13), (14) from an alpha_2 range or the plant model."""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

from cosim.commands.common import (
    CliError,
    Formatter,
    nonnegative,
    positive,
    preset_option,
    set_option,
)
from paramspec import RovError

__all__ = ["add_parser", "main"]


def add_parser(sub) -> None:
    """Add ``tune`` to the subcommands ``sub``."""
    p = sub.add_parser("tune", help="criteria (13), (14): k range, k, h, sigma",
                       formatter_class=Formatter,
                       description="Choose the law's gains from an alpha_2 range or from the "
                                   "plant model's own d y''/d u.")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--alpha2", nargs=2, type=positive, metavar=("MIN", "MAX"),
                     help="range of alpha_2 = (d y''/d u)^-1 over the domain (s^2/m)")
    src.add_argument("--plant", action="store_true",
                     help="the plant model's d y''/d u (through its driver) over u in "
                          "[-1,-0.1] U [0.1,1], y' in [-1,1] m/s: its extremes on the "
                          "continuum (a grid, then an optimiser)")
    src.add_argument("--plant-fmu", metavar="PATH",
                     help="a plant FMU (co-simulation, any maker): its d y''/d u probed over "
                          "the domain (fmi2Get/SetFMUstate where it offers them), then the "
                          "criteria as for --plant")
    preset_option(p, "plant configuration for --plant, the --set overrides on top "
                     "(default: default; paper: held 45 m aft as in the paper)")
    set_option(p, "plant.NAME=VALUE", "plant parameter override for --plant; NAME=VALUE, a "
                                      "parameter of the --plant-fmu (repeatable)")
    probe = p.add_argument_group("--plant-fmu's probe")
    probe.add_argument("--input", default="u", help="its control input (1)")
    probe.add_argument("--output", default="y", help="its position output (m, up)")
    probe.add_argument("--speed-parameter", default="v0", metavar="NAME",
                       help="the parameter that sets its initial speed (m/s); 'none': probe "
                            "at its start speed only")
    probe.add_argument("--u-range", nargs=2, type=float, action="append", metavar=("LO", "HI"),
                       help="a range of u in the domain (repeatable; default [-1, -0.1] and "
                            "[0.1, 1], the dead zone left out)")
    probe.add_argument("--v-range", nargs=2, type=float, metavar=("LO", "HI"),
                       help="the range of the speed y' in the domain (m/s; default -1 1)")
    probe.add_argument("--probe-step", type=positive, metavar="H",
                       help="the probe's step (s; default ten of the FMU's default step)")
    p.add_argument("--Tr", type=positive, default=2.0, help="reference time constant T_r (s)")
    p.add_argument("--c", type=positive, default=10.0, help="ratio T_r/T_u >= c")
    p.add_argument("--n", type=positive, default=10.0, help="ratio T_u/T_delta >= n")
    p.add_argument("--dt", type=positive, default=0.001, help="control period T_delta (s)")
    p.add_argument("--zeta", type=positive, default=1.0, help="damping of the u contour")
    p.add_argument("--k", type=positive, default=None,
                   help="gain to use (1/m); default k_min rounded up to 3 significant figures")
    p.add_argument("--noise-std", type=nonnegative, metavar="S",
                   help="standard deviation of the noise on the measured y (m): choose, "
                        "inside criterion (13), the largest k whose noise activity on u fits "
                        "--activity (the precision rule, docs/precision.md)")
    p.add_argument("--activity", type=positive, metavar="A",
                   help="total variation of u per second the noise may cause (1/s; "
                        "default 20, with --noise-std)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=main)


def _plant_model(items: list[str], preset_name: str | None):
    """The plain plant model of ``preset_name`` with ``--set plant.NAME=VALUE`` overrides."""
    from cosim.config import parse_overrides
    from cosim.errors import OverrideError
    from cosim.regulators import plain_parameters
    from plant.presets import preset
    from plant.rov import RovModel, RovParameters

    try:
        overrides = parse_overrides(items, fmus=("plant",))["plant"]
    except OverrideError as exc:
        raise CliError(str(exc)) from None
    valid = RovParameters.__dataclass_fields__
    for name in overrides:
        if name not in valid:
            raise CliError(f"plant has no parameter {name!r}; valid names: "
                           f"{', '.join(sorted(valid))}")
    try:
        params = plain_parameters(RovParameters, preset(preset_name or "default") | overrides)
    except ValueError:
        raise CliError(f"--set plant.*: not a number in {overrides}") from None
    # The map d y''/d u is the thruster's and the mass's: the tether plays no part.
    return RovModel(replace(params, tether_model=0))


def _probe(args: argparse.Namespace):
    """alpha_2's extremes of ``--plant-fmu``, probed; CliError for what it cannot take."""
    from pathlib import Path

    from cosim.errors import ConfigError, FmuError
    from cosim.plant_probe import ProbeSettings, probe_alpha2
    from regulator.tuning import Domain

    values = {}
    for item in args.set:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise CliError(f"--set {item!r} is malformed: expected NAME=VALUE")
        values[name.strip()] = value.strip()
    speed = None if args.speed_parameter.lower() == "none" else args.speed_parameter
    domain = Domain(**({"u_ranges": tuple(tuple(r) for r in args.u_range)} if args.u_range
                       else {}), **({"v_range": tuple(args.v_range)} if args.v_range else {}))
    settings = ProbeSettings(input=args.input, output=args.output, speed=speed,
                             parameters=values, step=args.probe_step)
    try:
        return probe_alpha2(Path(args.plant_fmu), settings, domain)
    except (ConfigError, FmuError) as exc:
        raise CliError(str(exc)) from None


def main(args: argparse.Namespace) -> int:
    """Print the criteria's range, k, h, sigma and T_u (or their JSON); with
    ``--noise-std``, the precision rule's choice inside that range."""
    from regulator.tuning import precise_gains, tune, tune_from_map

    criteria = dict(T_r=args.Tr, c=args.c, n=args.n, T_delta=args.dt, zeta=args.zeta, k=args.k)
    if args.plant_preset and not args.plant:
        raise CliError("--plant-preset is used only with --plant")
    if args.set and not (args.plant or args.plant_fmu):
        raise CliError("--set is used only with --plant or --plant-fmu")
    if not args.plant_fmu and (args.u_range or args.v_range or args.probe_step is not None):
        raise CliError("--u-range, --v-range and --probe-step are used only with --plant-fmu")
    probed = None
    if args.activity is not None and args.noise_std is None:
        raise CliError("--activity is used only with --noise-std")
    if args.noise_std is not None and args.k is not None:
        raise CliError("--k and --noise-std both choose k: give one")
    try:
        if args.plant:
            model = _plant_model(args.set, args.plant_preset)
            # The propeller overrun by the flow (its thrust against the command: low
            # command, fast motion along it) is outside the law's domain, like the dead
            # zone: d y''/d u there vanishes or turns.
            result = tune_from_map(model.dydu, where=model.thrust_follows, **criteria)
        elif args.plant_fmu is not None:
            probed = _probe(args)
            found = probed.range
            result = replace(tune((found.smallest, found.largest), **criteria),
                             alpha2_min_at=found.at_smallest, alpha2_max_at=found.at_largest)
        elif args.alpha2 is not None:
            result = tune(tuple(args.alpha2), **criteria)
        else:
            raise CliError("tune needs --alpha2 MIN MAX, --plant or --plant-fmu PATH")
        rule = None
        if args.noise_std is not None:
            hover = 0.0
            if args.plant:  # where the noise's excursions are clipped
                hover = min(max(model.control_for(-(model.F_c + model.ballast
                                                    + model.params.F_b)), -1.0), 1.0)
            rule = precise_gains((result.alpha2_min, result.alpha2_max), args.noise_std,
                                 20.0 if args.activity is None else args.activity,
                                 u_mean=hover, **{k: v for k, v in criteria.items() if k != "k"})
    except RovError as exc:  # infeasible criteria, a parameter out of range, the tether
        raise CliError(str(exc)) from None
    if args.json:
        out = result.as_dict()
        if rule is not None:
            out["rule"] = {k: v for k, v in rule.as_dict().items() if k != "criterion"}
        if probed is not None:
            out["probe"] = {"fmu": args.plant_fmu, "method": probed.method,
                            "step_s": probed.step_s, "du": probed.du,
                            "error_bound": probed.error_bound, "points": probed.probes}
        print(json.dumps(out, indent=2))
        return 0
    source = ("plant model dy''/du, on the continuum" if args.plant else
              f"{args.plant_fmu} probed, on the continuum" if probed is not None
              else "given range")
    print(f"alpha2 in [{result.alpha2_min:.4g}, {result.alpha2_max:.4g}] s^2/m ({source})")
    if probed is not None:
        print(f"  probe: {probed.probes} points by {probed.method}, step H = "
              f"{probed.step_s:.4g} s and H/2 extrapolated, du = {probed.du:.3g}; error bound "
              f"{100 * probed.error_bound:.2g} % (the extrapolation's correction, largest)")
    if result.alpha2_min_at is not None:
        (u0, v0), (u1, v1) = result.alpha2_min_at, result.alpha2_max_at
        print(f"  smallest at u = {u0:.4g}, v = {v0:.4g} m/s; largest at u = {u1:.4g}, "
              f"v = {v1:.4g} m/s")
    if result.excluded:
        print(f"  ({100 * result.excluded:.1f} % of the (u, v) grid left out: the thrust "
              "opposes the command there, the propeller overrun by the flow)")
    print(f"k in [{result.k_min:.4g}, {result.k_max:.4g}] 1/m  (criterion 13)")
    if rule is None:
        print(f"k = {result.k:.4g} 1/m")
        print(f"h = {result.h:.3g} 1/s  (criterion 14, zeta = {result.zeta:g})")
    else:
        why = {"k_max": "criterion (13)'s upper end: the noise fits the budget there",
               "activity budget": "the largest k whose noise activity fits the budget",
               "budget not met": "no k inside criterion (13) fits the budget: the noise "
                                 "dithers u at any k there, so the most precise, k_max"
               }[rule.limited_by]
        print(f"k = {rule.k:.4g} 1/m  ({why})")
        print(f"h = {rule.h:.3g} 1/s  (criterion 14, zeta = {result.zeta:g})")
        print(f"noise activity on u: {rule.activity:.3g} 1/s at {1000 * rule.noise_std:g} mm "
              f"of noise, budget {rule.activity_budget:g} 1/s"
              + ("" if rule.budget_met else " (not met)"))
        print(f"lag factor T_r^2 h / k = {rule.lag_scale:.3g} s (the harmonic error is about "
              "it times |u'|)")
    print(f"sigma = {result.sigma:+g}")
    k = result.k if rule is None else rule.k
    print(f"T_u in [{(result.alpha2_min / k) ** 0.5:.4g}, {(result.alpha2_max / k) ** 0.5:.4g}] s")
    return 0
