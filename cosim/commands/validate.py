"""``python -m cosim validate``: schema, fmpy's validation and a short run of each FMU."""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.commands.common import CliError, Formatter, built_fmus, fmu_dir_option, quiet_option

__all__ = ["add_parser", "main"]


def add_parser(sub) -> None:
    """Add ``validate`` to the subcommands ``sub``."""
    p = sub.add_parser("validate", help="check FMUs: FMI schema, fmpy validation, a short run",
                       formatter_class=Formatter,
                       description="Check FMUs (default: the project's, built if needed) against "
                                   "the FMI 2.0 or 3.0 schema and fmpy's validation, and simulate "
                                   "each for 50 ms with fmpy's simulate_fmu. Exit code 1 if any "
                                   "fails.")
    p.add_argument("fmus", nargs="*", metavar="FMU", help="FMU files to check")
    fmu_dir_option(p)
    quiet_option(p)
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """PASS or FAIL per FMU, with each check's problems; 1 if any fails."""
    from cosim.fmi.build import FMI3_NAMES, FMU_NAMES
    from cosim.fmi.validate import validate_fmu_file

    if args.fmus:
        paths = [Path(p) for p in args.fmus]
        for p in paths:
            if not p.is_file():
                raise CliError(f"{p} is {'a directory' if p.is_dir() else 'missing'}, not an "
                               "FMU file")
    else:
        built_fmus(args.fmu_dir, args.quiet)
        paths = [args.fmu_dir / f"{name}.fmu" for name in (*FMU_NAMES, *FMI3_NAMES)]
    failed = 0
    for path in paths:
        report = validate_fmu_file(path)
        failed += not report.passed
        print(f"{'PASS' if report.passed else 'FAIL'}  {path}")
        for check, problems in report.problems.items():
            print(f"      {check}: {'ok' if not problems else f'{len(problems)} problem(s)'}")
            for p in problems:
                print(f"        - {p}")
    return 1 if failed else 0
