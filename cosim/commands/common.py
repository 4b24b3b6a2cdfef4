"""What the subcommands share: their two error kinds, argparse value types, the shared
options (``--fmu-dir``, ``--quiet``, ``--set``, ``--out``), the FMU build on demand, the
held output folder, and the names the parsers offer as choices.

Nothing here loads fmpy or matplotlib: building the parser (``--help``) must not.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

from paramspec import RovError

__all__ = [
    "CliError",
    "Formatter",
    "Parser",
    "RunError",
    "built_fmus",
    "controller_labels",
    "controller_names",
    "count",
    "couplings",
    "default_fmu_dir",
    "finite",
    "fmu_dir_option",
    "gains_option",
    "held",
    "json_target",
    "nonnegative",
    "out_option",
    "positive",
    "preset_names",
    "preset_option",
    "quiet_option",
    "say",
    "scenario_names",
    "scenarios",
    "seed",
    "set_option",
    "whole",
]


class CliError(RovError):
    """Bad input from the user: reported as one line, exit code 2."""


class RunError(RovError):
    """A failure after work started (I/O, a failed run): one line, exit code 1."""


def default_fmu_dir() -> Path:
    """``$ROV_COSIM_FMUS``, else ``./fmus``."""
    return Path(os.environ.get("ROV_COSIM_FMUS", "fmus"))


def say(line: str) -> None:
    """One line of progress on stderr."""
    print(line, file=sys.stderr, flush=True)


# --- argparse value types ------------------------------------------------------------

def finite(text: str) -> float:
    """An argparse type: a finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def positive(text: str) -> float:
    """An argparse type: a finite number > 0."""
    value = finite(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return value


def connect_timeout_option(p: argparse.ArgumentParser) -> None:
    """``--connect-timeout S``: how long ``--scheduler`` may take to answer (s)."""
    p.add_argument("--connect-timeout", type=positive, default=20.0, metavar="S",
                   help="how long to wait for --scheduler to answer (s; default: 20)")


def nonnegative(text: str) -> float:
    """An argparse type: a finite number >= 0."""
    value = finite(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return value


def whole(minimum: int):
    """An argparse type: a whole number of at least ``minimum``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{text!r} must be >= {minimum}")
        return value
    return parse


count = whole(1)  # steps, repeats, samples, workers
seed = whole(0)


class Parser(argparse.ArgumentParser):
    """Usage errors as one line on stderr, exit code 2."""

    def error(self, message: str):
        self.exit(2, f"error: {self.prog}: {message} (see --help)\n")


class Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each option's default, unless its help already says it or there is none."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text or action.default in (None, False, [], argparse.SUPPRESS):
            return text
        return super()._get_help_string(action)


# --- the shared options --------------------------------------------------------------

def quiet_option(p: argparse.ArgumentParser) -> None:
    """``--quiet`` / ``-q``."""
    p.add_argument("--quiet", "-q", action="store_true",
                   help="no progress on stderr (errors are still reported)")


def fmu_dir_option(p: argparse.ArgumentParser) -> None:
    """``--fmu-dir DIR``: where the project's FMUs are, built on demand."""
    p.add_argument("--fmu-dir", type=Path, default=default_fmu_dir(),
                   help="folder of the project's FMUs, built there when missing or stale "
                        "(default: $ROV_COSIM_FMUS or ./fmus; now %(default)s)")


def set_option(p: argparse.ArgumentParser, metavar: str, help: str) -> None:
    """``--set FMU.NAME=VALUE`` (repeatable) parameter overrides."""
    p.add_argument("--set", action="append", default=[], metavar=metavar, help=help)


def gains_option(p: argparse.ArgumentParser) -> None:
    """``--gains criterion|precise|paper``: how the LFM law's k and h are chosen."""
    p.add_argument("--gains", choices=("criterion", "precise", "paper"), default="criterion",
                   help="the LFM law's k and h: criteria (13), (14) for the scenario's plant "
                        "(c = n = 10, zeta = 1: k = k_min), the precision rule (the largest "
                        "k of that range whose noise activity on u stays within 20 1/s for "
                        "the scenario's noise), or the paper's k = 24.8, h = 21.2")


def preset_names() -> tuple[str, ...]:
    """The plant presets' names (:data:`plant.presets.PRESETS`)."""
    from plant.presets import PRESETS

    return tuple(PRESETS)


def preset_option(p: argparse.ArgumentParser,
                  help: str = "plant configuration every scenario starts from (default: the "
                              "scenario's own; paper: held 45 m aft as in the paper)") -> None:
    """``--plant-preset NAME``: a named plant configuration (:mod:`plant.presets`)."""
    p.add_argument("--plant-preset", choices=preset_names(), default=None, help=help)


def out_option(p: argparse.ArgumentParser, default: str | None, help: str) -> None:
    """``--out DIR``: the output folder."""
    p.add_argument("--out", default=default, help=help)


# --- shared steps of the handlers ----------------------------------------------------

def built_fmus(fmu_dir: Path, quiet: bool = False) -> None:
    """Build the project's FMUs into ``fmu_dir`` where missing or stale, saying so."""
    from cosim.errors import BuildError
    from cosim.fmi.build import build_all

    told = False

    def report(line: str) -> None:
        nonlocal told
        if not told and line.startswith("building"):
            # From another folder the default ./fmus is a new one: say where it is.
            say(f"building the project's FMUs into {Path(fmu_dir).resolve()} (--fmu-dir DIR "
                "or $ROV_COSIM_FMUS chooses another folder)")
            told = True
        say(line)

    try:
        build_all(fmu_dir, report=None if quiet else report)
    except (BuildError, OSError) as exc:
        raise CliError(f"building the FMUs into {fmu_dir} failed: {exc}") from None


def check_dt(dt: float, regulator_fmu: Path, overrides: dict[str, str]) -> None:
    """``--dt`` against the regulator's ``T_delta`` (its override or the FMU's start
    value), before the duration is checked against ``--dt``: a step that is not a whole
    number of control periods is the step's fault, whatever the duration."""
    from cosim.config import is_multiple
    from cosim.errors import FmuError
    from cosim.fmi.instance import describe
    from cosim.master.run import regulator_t_delta

    try:
        variables = {v.name: v for v in describe(regulator_fmu).modelVariables}
    except FmuError:
        return  # the run's own checks name the file
    t_delta = regulator_t_delta(variables, overrides)
    if t_delta is not None and not is_multiple(dt, t_delta):
        raise CliError(f"--dt {dt:g} s is invalid: valid are whole multiples of the "
                       f"regulator's T_delta = {t_delta:g} s")


def json_target(path: str | None) -> Path | None:
    """``--json PATH`` checked up front: a file in an existing folder."""
    if path is None:
        return None
    target = Path(path)
    if target.is_dir():
        raise CliError(f"--json {path}: is a directory; give a file name")
    if not target.parent.is_dir():
        raise CliError(f"--json {path}: folder {target.parent} does not exist")
    return target


@contextmanager
def held(path: Path) -> Iterator:
    """The output folder ``path``, held for this run; a folder that cannot be held (busy,
    not writable) is a :class:`CliError`, raised before anything is written."""
    from cosim.outputs import FolderBusyError, OutputFolder

    with ExitStack() as stack:
        try:
            folder = stack.enter_context(OutputFolder(path))
        except FolderBusyError as exc:
            raise CliError(str(exc)) from None
        except OSError as exc:
            raise CliError(f"output folder {path} is not writable: {exc.strerror or exc}") from None
        yield folder


# --- the names the parsers offer -----------------------------------------------------

def scenarios():
    """The named scenarios (:data:`cosim.study.scenarios.SCENARIOS`)."""
    from cosim.study.scenarios import SCENARIOS

    return SCENARIOS


def scenario_names() -> tuple[str, ...]:
    """The scenarios' names."""
    return tuple(scenarios())


def controller_names() -> tuple[str, ...]:
    """The regulators' names (``--controller``)."""
    from cosim.regulators import REGULATORS

    return tuple(REGULATORS)


def controller_labels() -> dict[str, str]:
    """Regulator name -> its label."""
    from cosim.regulators import REGULATORS

    return {name: c.label for name, c in REGULATORS.items()}


def couplings() -> tuple[str, ...]:
    """The data-exchange orders (``--coupling``)."""
    from cosim.config import COUPLINGS

    return COUPLINGS
