"""Command line: ``python -m cosim {build,validate,bench,tune,run,campaign,compare,study} ...``.

Each subcommand lives in :mod:`cosim.commands` (its options beside the code that reads
them); this module assembles their parsers and maps the error family to exit codes.

Exit codes: 0 done; 1 a run or check failed part-way (its files are kept and marked) or
an I/O error; 2 bad input, found before anything is written (one line on stderr, never
a traceback); 128 + N stopped by signal N (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP), with
the files of what was computed kept and marked ``"interrupted"``.
"""

from __future__ import annotations

import argparse
import os
import sys

from cosim.commands import COMMANDS
from cosim.commands.common import CliError, Parser, RunError
from paramspec import RovError

__all__ = ["main", "make_parser"]


def _versions() -> str:
    from importlib.metadata import PackageNotFoundError, version

    def of(dist: str) -> str:
        try:
            return version(dist)
        except PackageNotFoundError:
            return "not installed"
    return (f"rov-lfm-cosim {of('rov-lfm-cosim')} (fmpy {of('fmpy')}, PythonFMU "
            f"{of('pythonfmu')}, Python {sys.version.split()[0]})")


def make_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m cosim``."""
    parser = Parser(
        prog="python -m cosim",
        description="Depth control of a tethered ROV: LFM regulator and ROV plant as FMI 2.0 "
                    "co-simulation FMUs. Exit codes: 0 done, 1 a run failed part-way or an I/O "
                    "error, 2 bad input, 128+N stopped by signal N.",
    )
    parser.add_argument("--version", action="version", version=_versions(),
                        help="print the versions of this package, fmpy, PythonFMU and Python")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=Parser)
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m cosim``; returns the exit code."""
    from cosim import stopping

    for name in ("stdout", "stderr"):  # closed by the caller (2>&-): Python has None there
        if getattr(sys, name) is None:
            setattr(sys, name, open(os.devnull, "w"))
    parser = make_parser()
    args = parser.parse_args(argv)
    stopping.install()
    instance = sys.modules.get("cosim.fmi.instance")
    before = instance.own_folders() if instance is not None else set()
    try:
        return _run(args)
    finally:
        # A folder a signal orphaned (created, not yet guarded) goes with the command;
        # only a command that loaded the FMI side can have made one, and only the
        # command's own go (a process that embeds it keeps what it had).
        instance = sys.modules.get("cosim.fmi.instance")
        if instance is not None:
            instance.remove_own_folders(keep=before)


def _run(args: argparse.Namespace) -> int:
    """The subcommand, its errors mapped to exit codes and one line on stderr."""
    from cosim import stopping

    try:
        code = args.func(args)
        signum = stopping.received()
        if signum is not None and code != 128 + signum:  # a command that said nothing of it
            print(f"error: interrupted by {stopping.signal_name(signum)}; what was finished "
                  "before is kept", file=sys.stderr)
            return 128 + signum
        return code
    except CliError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except RunError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except RovError as exc:  # one a command did not translate: bad input (2) or not (1)
        print(f"error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, ValueError) else 1
    except stopping.Interrupted as exc:
        print(f"error: {exc}; nothing more was run", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("error: interrupted by SIGINT; nothing more was run", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of our output went away: say so once, on the stream that remains.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        print("error: standard output was closed (broken pipe)", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"error: {exc.strerror or exc}"
              + (f": {exc.filename}" if getattr(exc, "filename", None) else ""), file=sys.stderr)
        return 1
