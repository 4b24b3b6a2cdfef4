"""``python -m cosim campaign``: Monte Carlo over the uncertain parameters, on Dask."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from cosim.commands.common import (
    CliError,
    Formatter,
    RunError,
    built_fmus,
    connect_timeout_option,
    controller_names,
    count,
    fmu_dir_option,
    out_option,
    positive,
    preset_names,
    quiet_option,
    scenario_names,
    seed,
)

__all__ = ["add_parser", "main"]


def add_parser(sub) -> None:
    """Add ``campaign`` to the subcommands ``sub``."""
    p = sub.add_parser("campaign", help="Monte Carlo over the uncertain parameters, on Dask",
                       formatter_class=Formatter,
                       description="Run scenarios x regulators x samples of the uncertain "
                                   "parameters (--vary FMU.NAME=DIST, or a TOML --spec) as full "
                                   "FMU co-simulations on a local Dask cluster or a running one; "
                                   "results in OUT/results.sqlite (one row per run, written as "
                                   "runs finish; a second invocation resumes), runs.csv and a "
                                   "report. DIST: uniform:LO:HI, normal:MEAN:SD, choice:A,B,..., "
                                   "fixed:V; FMU: plant, regulator, or run (noise_std).")
    p.add_argument("--spec", metavar="FILE", help="campaign file (TOML, table [campaign]; "
                   "e.g. campaigns/uncertainty.toml); --vary and --derive add to its lists (and "
                   "win for a parameter both name), every other option below replaces the "
                   "file's value (a repeated --scenario or --controller the whole list)")
    p.add_argument("--scenario", action="append", choices=scenario_names(),
                   help="scenario (repeatable; default: step)")
    p.add_argument("--controller", action="append", choices=controller_names(),
                   help="regulator (repeatable; default: lfm, lfm-exit, pid)")
    p.add_argument("--vary", action="append", default=[], metavar="FMU.NAME=DIST",
                   help="an uncertain parameter, e.g. plant.m_payload=uniform:0:60")
    p.add_argument("--derive", action="append", default=[], metavar="FMU.NAME=F*FMU.OTHER",
                   help="a parameter set from a varied one, e.g. "
                        "plant.W_payload=3.107*plant.m_payload")
    p.add_argument("--samples", type=count, help="samples of the uncertain parameters "
                   "(default: 10)")
    p.add_argument("--design", choices=("lhs", "sobol", "random", "grid"),
                   help="sampling design (default: lhs, Latin hypercube; grid: every "
                        "combination of choice values)")
    p.add_argument("--seed", type=seed, help="seed of the design (default: 0)")
    p.add_argument("--duration", type=positive, help="simulated time per run (s; default: 100)")
    p.add_argument("--dt", type=positive, help="communication step (s; default: 0.001)")
    p.add_argument("--spec-overshoot", type=positive, metavar="M",
                   help="overshoot a run must not exceed to meet the spec (m; default: 0.05)")
    p.add_argument("--spec-settling", type=positive, metavar="S",
                   help="settling time a run must not exceed to meet the spec (s; default: 20)")
    p.add_argument("--gains", choices=("criterion", "precise", "paper"),
                   help="the LFM law's k and h, chosen for each scenario's nominal plant "
                        "(default: criterion)")
    p.add_argument("--plant-preset", choices=preset_names(),
                   help="plant configuration every scenario starts from (default: the "
                        "scenario's own)")
    p.add_argument("--allow-outside-criterion", action="store_true", default=None,
                   help="let a varied regulator.k leave criterion (13)'s range for the "
                        "nominal plant")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=count, help="worker processes of the local cluster "
                       "(default: one per core)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="a running Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a "
                            "local cluster)")
    connect_timeout_option(p)
    out_option(p, None, "output folder (default: results/campaigns/CAMPAIGN_ID)")
    p.add_argument("--report", action="store_true",
                   help="only write the report from the results file in --out; run nothing")
    fmu_dir_option(p)
    quiet_option(p)
    p.set_defaults(func=main)


def campaign_spec(args: argparse.Namespace):
    """The campaign of ``--spec`` with the options on top: ``--vary`` and ``--derive``
    add to the file's (and win for a parameter both name), the others replace its
    values."""
    from cosim.campaign.spec import CampaignSpec, load_spec, parse_derive, parse_vary

    kwargs = load_spec(Path(args.spec)) if args.spec else {}
    for key, items, parse in (("vary", args.vary, parse_vary),
                              ("derive", args.derive, parse_derive)):
        given = {d.target: d for d in kwargs.get(key, ())}
        given |= {d.target: d for d in map(parse, items)}
        kwargs[key] = tuple(given.values())
    for key, value in (("scenarios", args.scenario), ("controllers", args.controller),
                       ("samples", args.samples), ("design", args.design),
                       ("seed", args.seed), ("duration", args.duration), ("dt", args.dt),
                       ("spec_overshoot", args.spec_overshoot),
                       ("spec_settling", args.spec_settling), ("gains", args.gains),
                       ("plant_preset", args.plant_preset),
                       ("allow_outside_criterion", args.allow_outside_criterion)):
        if value is not None:
            kwargs[key] = tuple(value) if isinstance(value, list) else value
    return CampaignSpec(**kwargs)


def main(args: argparse.Namespace) -> int:
    """Run (or resume) the campaign, or only its report; print the summary."""
    from cosim.campaign.run import prepare, report_only, run_campaign
    from cosim.errors import ConfigError, FmuError
    from cosim.outputs import FolderBusyError
    from cosim.progress import Counter, format_seconds

    try:
        spec = campaign_spec(args)
        built_fmus(args.fmu_dir, args.quiet)
        prepared = prepare(spec, args.fmu_dir)
    except (ConfigError, FmuError) as exc:
        raise CliError(str(exc)) from None
    except TypeError as exc:  # a TOML value of the wrong kind
        raise CliError(f"--spec {args.spec}: {exc}") from None
    for warning in prepared.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    out = Path(args.out) if args.out else Path("results") / "campaigns" / prepared.campaign_id
    try:
        if args.report:
            summary = report_only(prepared, out)
            outcome = None
        else:
            counter = Counter("campaign", 0, quiet=args.quiet)

            def start(todo: int, skipped: int) -> None:
                counter.say(f"campaign {prepared.campaign_id}: {todo + skipped} runs, "
                            f"{skipped} already in {out}, {todo} to run")
                counter.begin(todo)
            started = time.monotonic()

            def phase(text: str) -> None:
                if text.startswith("writing"):
                    counter.finish()
                counter.say(f"campaign: {text}")
            outcome = run_campaign(prepared, out, workers=args.workers,
                                   scheduler=args.scheduler,
                                   connect_timeout_s=args.connect_timeout, on_start=start,
                                   on_row=lambda row: counter(row["status"] != "completed"),
                                   on_phase=phase)
            wall = time.monotonic() - started
            summary = outcome.summary
    except (ConfigError, FolderBusyError) as exc:  # the folder, the results file, the scheduler
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise RunError(f"writing into {out} failed: {exc.strerror or exc}") from None
    _print_summary(summary)
    if outcome is not None and outcome.ran:
        ex = outcome.execution
        print(f"ran {outcome.ran} runs ({outcome.failed} failed) on {ex.get('workers')} workers: "
              f"{format_seconds(ex.get('wall_s', 0.0))} of runs, {format_seconds(wall)} in all "
              "(workers' start-up and the report included)")
    print(f"results in {out}/ (results.sqlite, runs.csv, report.md)")
    return 0


def _print_summary(summary: dict) -> None:
    def chance(x: float | None) -> str:
        return "n/a" if x is None else f"{x:.2f}"

    print(f"{'scenario':<12}{'controller':<10}{'runs':>6}{'failed':>7}{'P(spec)':>9}"
          f"{'P(5 cm)':>9}{'P(1 cm)':>9}{'P(RMS 2 cm)':>13}{'overshoot p50':>15}"
          f"{'settling p50':>14}")
    for scenario, by_ctrl in summary["groups"].items():
        for ctrl, g in by_ctrl.items():
            o = (g["percentiles"]["overshoot_m"] or {}).get("p50")
            s = (g["percentiles"]["settling_time_s"] or {}).get("p50")
            print(f"{scenario:<12}{ctrl:<10}{g['runs']:>6}{g['failed']:>7}{g['p_spec']:>9.2f}"
                  f"{chance(g['p_end_error_within_5cm']):>9}"
                  f"{chance(g['p_end_error_within_1cm']):>9}"
                  f"{chance(g['p_rms_within_2cm']):>13}"
                  f"{'n/a' if o is None else f'{o:.3f} m':>15}"
                  f"{'n/a' if s is None else ('never' if s == float('inf') else f'{s:.1f} s'):>14}")
