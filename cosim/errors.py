"""The errors the master, the CLI and the studies raise on purpose.

One family: every class here derives from :class:`paramspec.RovError` (as do the
plant's :class:`plant.tether.TetherSolveError`, the parameter checks'
:class:`paramspec.ParameterError` and the tuner's ``InfeasibleTuningError``), and from the
builtin it replaces, so ``except ValueError`` still catches a :class:`ConfigError`. The
CLI catches this family and ``OSError`` only: anything else is a bug and shows as one.
"""

from __future__ import annotations

from paramspec import ParameterError, RovError

__all__ = [
    "BuildError",
    "ConfigError",
    "FmuError",
    "InterfaceError",
    "OverrideError",
    "ParameterError",
    "RovError",
]


class ConfigError(RovError, ValueError):
    """A run configuration value outside its valid range (the message names it)."""


class OverrideError(ConfigError):
    """A ``--set`` names an unknown FMU or parameter, or gives a malformed value."""


class FmuError(RovError, RuntimeError):
    """An FMU could not be loaded or an FMI call failed (message includes the FMU's log)."""


class InterfaceError(FmuError):
    """An FMU lacks a variable the master wires, or has it with the wrong type or causality."""


class BuildError(RovError, RuntimeError):
    """An FMU could not be built (e.g. no C compiler, an undeclared unit)."""
