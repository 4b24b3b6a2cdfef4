"""The subcommands of ``python -m cosim``, one module each.

Each module has ``add_parser(sub)``, which adds its sub-parser with its options and sets
``func`` to its ``main(args)``, which runs it; :mod:`cosim.commands.common` holds what
they share. :mod:`cosim.cli` assembles them and maps the errors to exit codes.
"""

from cosim.commands import bench, build, campaign, compare, run, study, tune, validate

#: In the order ``--help`` lists them.
COMMANDS = (build, validate, bench, tune, run, campaign, compare, study)

__all__ = ["COMMANDS"]
