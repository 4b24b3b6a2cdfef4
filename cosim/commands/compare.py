"""``python -m cosim compare``: every regulator on every scenario, a table and figures."""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.commands.common import (
    CliError,
    Formatter,
    RunError,
    built_fmus,
    check_dt,
    controller_names,
    fmu_dir_option,
    gains_option,
    held,
    out_option,
    positive,
    preset_option,
    quiet_option,
    scenario_names,
)
from paramspec import RovError

__all__ = ["add_parser", "main"]


def add_parser(sub) -> None:
    """Add ``compare`` to the subcommands ``sub``."""
    p = sub.add_parser("compare", help="every regulator on every scenario: table and figures",
                       formatter_class=Formatter,
                       description="Run each regulator FMU on each scenario; write table.csv, "
                                   "table.md, compare.json and one figure per scenario.")
    p.add_argument("--scenario", action="append", choices=scenario_names(),
                   help="scenario (repeatable; default: all)")
    p.add_argument("--controller", action="append", choices=controller_names(),
                   help="regulator (repeatable; default: all)")
    p.add_argument("--duration", type=positive, default=100.0, help="simulated time (s)")
    p.add_argument("--dt", type=positive, default=0.001, help="communication step (s)")
    gains_option(p)
    preset_option(p)
    out_option(p, "results/compare", "output folder")
    p.add_argument("--docs", metavar="PATH",
                   help="also write the table into the marked section of PATH "
                        "(e.g. docs/results.md)")
    p.add_argument("--no-plot", action="store_true", help="skip the figures")
    fmu_dir_option(p)
    quiet_option(p)
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Run the grid into one held folder, print its table, optionally into the docs."""
    from cosim.errors import ConfigError, FmuError
    from cosim.progress import Tracker
    from cosim.study.compare import (
        check_comparison,
        check_docs,
        comparison_plan,
        run_comparison,
        update_docs,
    )

    scenarios = args.scenario or list(scenario_names())
    regulators = args.controller or list(controller_names())
    note = (f"Measured by `python -m cosim compare` ({args.duration:g} s per run at "
            f"T_delta = {args.dt * 1e3:g} ms; figures in `results/compare/`).")
    if args.docs is not None:
        docs = Path(args.docs)
        if docs.is_dir() or not docs.parent.is_dir():
            raise CliError(f"--docs {args.docs}: not a file in an existing folder")
        try:
            check_docs(docs, note, scenarios, regulators)
        except ConfigError as exc:
            raise CliError(str(exc)) from None
        except OSError as exc:
            raise CliError(f"--docs {args.docs}: cannot be read: {exc.strerror or exc}") from None
    out = Path(args.out)
    built_fmus(args.fmu_dir, args.quiet)
    from cosim.regulators import REGULATORS

    for name in regulators:
        check_dt(args.dt, args.fmu_dir / f"{REGULATORS[name].fmu}.fmu", {})
    try:
        check_comparison(args.fmu_dir, scenarios=scenarios, regulators=regulators,
                         duration=args.duration, dt=args.dt, gains=args.gains,
                         preset=args.plant_preset)
    except (RovError, FmuError) as exc:  # a preset, the criterion, a run's check
        raise CliError(str(exc)) from None
    tracker = Tracker(comparison_plan(args.fmu_dir, scenarios=scenarios, regulators=regulators,
                                      duration=args.duration, dt=args.dt, gains=args.gains,
                                      preset=args.plant_preset),
                      quiet=args.quiet, closing_lines=False)
    try:
        with held(out) as folder:
            rows = run_comparison(args.fmu_dir, folder, scenarios=scenarios,
                                  regulators=regulators, duration=args.duration, dt=args.dt,
                                  plots=not args.no_plot, tracker=tracker, gains=args.gains,
                                  preset=args.plant_preset)
    except (ConfigError, FmuError) as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise RunError(f"writing into {out} failed: {exc.strerror or exc}") from None
    print((out / "table.md").read_text(), end="")
    if args.docs:
        try:
            update_docs(Path(args.docs), rows, note)
        except OSError as exc:
            raise RunError(f"writing {args.docs} failed: {exc.strerror or exc}") from None
        print(f"table written into {args.docs}")
    print(f"results in {out}/")
    return 1 if any(r.status != "completed" for r in rows) else 0
