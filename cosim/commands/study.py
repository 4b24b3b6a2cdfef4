"""``python -m cosim study precision``: the precision study of docs/precision.md."""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.commands.common import (
    CliError,
    Formatter,
    Parser,
    RunError,
    built_fmus,
    connect_timeout_option,
    count,
    fmu_dir_option,
    held,
    quiet_option,
)

__all__ = ["add_parser", "main"]


def add_parser(sub) -> None:
    """Add ``study`` (and its one study, ``precision``) to the subcommands ``sub``."""
    p = sub.add_parser("study", help="studies over many runs: precision against control "
                                     "activity", formatter_class=Formatter,
                       description="Studies that run as campaigns (Dask, the SQLite store, "
                                   "resumed where a run is missing).")
    studies = p.add_subparsers(dest="study", required=True, metavar="STUDY",
                               parser_class=Parser)
    q = studies.add_parser("precision", formatter_class=Formatter,
                           help="k over criterion (13)'s range, h by (14), noise, tethers",
                           description="The LFM law's precision against its control activity: "
                                       "the step and harmonic tasks, k log-spaced over "
                                       "criterion (13)'s range for the nominal plant, h from "
                                       "(14) at zeta 1 and 1.5, noise of 0, 1, 2 and 5 cm on "
                                       "y, the quasi-static, damped and dynamic tethers (576 "
                                       "runs), and the paper's gains beside; writes "
                                       "precision.json, precision.md and the frontier "
                                       "figures into OUT.")
    q.add_argument("--out", default="results/precision", help="output folder")
    q.add_argument("--quick", action="store_true",
                   help="a small version (3 gains, 2 noises, the quasi-static tether, 20 s runs)")
    where = q.add_mutually_exclusive_group()
    where.add_argument("--workers", type=count, help="worker processes of the local cluster "
                       "(default: one per core)")
    where.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler")
    connect_timeout_option(q)
    fmu_dir_option(q)
    quiet_option(q)
    q.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Run (or resume) the study's campaigns, then analyse and draw them."""
    from cosim import stopping
    from cosim.campaign.precision import analyse, specs, write_outputs
    from cosim.campaign.run import prepare, rows_of, run_campaign
    from cosim.errors import ConfigError, FmuError
    from cosim.outputs import FolderBusyError
    from cosim.progress import Counter

    out = Path(args.out)
    built_fmus(args.fmu_dir, args.quiet)
    try:
        prepared = {name: prepare(spec, args.fmu_dir)
                    for name, spec in zip(("criterion", "paper"), specs(args.quick), strict=True)}
    except (ConfigError, FmuError) as exc:
        raise CliError(str(exc)) from None
    try:
        with held(out) as folder:
            for name, prep in prepared.items():
                counter = Counter(f"precision/{name}", 0, quiet=args.quiet)

                def start(todo: int, skipped: int, counter=counter, name=name) -> None:
                    counter.say(f"precision study, {name} gains: {todo + skipped} runs, "
                                f"{skipped} already done, {todo} to run")
                    counter.begin(todo)
                run_campaign(prep, out / name, workers=args.workers, scheduler=args.scheduler,
                             connect_timeout_s=args.connect_timeout, on_start=start,
                             on_row=lambda row, c=counter: c(row["status"] != "completed"))
                counter.finish()
                if stopping.received() is not None:
                    return 0  # the CLI says it was interrupted; the analysis would be partial
            rows = {name: rows_of(prep, out / name) for name, prep in prepared.items()}
            write_outputs(analyse(rows["criterion"], rows["paper"]), folder)
    except (ConfigError, FolderBusyError) as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise RunError(f"writing into {out} failed: {exc.strerror or exc}") from None
    print(f"results in {out}/ (precision.md, precision.json, frontier_step.png, "
          "frontier_harmonic.png; the campaigns in criterion/ and paper/)")
    return 0
