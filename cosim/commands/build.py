"""``python -m cosim build``: the FMUs and the SSP file."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cosim.commands.common import Formatter, RunError, default_fmu_dir

__all__ = ["add_parser", "main"]


def add_parser(sub) -> None:
    """Add ``build`` to the subcommands ``sub``."""
    p = sub.add_parser("build", help="build the FMUs and the SSP file into fmus/",
                       formatter_class=Formatter,
                       description="Build the six FMUs (FMI 2.0: Regulator, PidRegulator, "
                                   "InverseDynamics, RovPlant, Task; FMI 3.0: Regulator3) that "
                                   "are missing, damaged or stale against their sources, and "
                                   "RovDepthControl.ssp; each file is written whole or not at "
                                   "all.")
    p.add_argument("--out", default=str(default_fmu_dir()), help="destination folder")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Build what is missing or stale; a line per FMU."""
    from cosim.errors import BuildError
    from cosim.fmi.build import build_all

    out = Path(args.out)
    try:
        built = build_all(out, force=args.force,
                          report=lambda line: print(line, file=sys.stderr, flush=True))
    except BuildError as exc:
        raise RunError(str(exc)) from None
    except OSError as exc:  # a full disk, a read-only folder: what was built before stays
        where = f" ({exc.filename})" if exc.filename else ""
        raise RunError(f"building into {out} failed: {exc.strerror or exc}{where}") from None
    for name, (path, rebuilt) in built.items():
        print(f"{name}: {path} ({'built' if rebuilt else 'up to date'})")
    return 0
