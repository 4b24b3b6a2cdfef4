"""Every ``--help`` as the user sees it, byte for byte against the texts kept in
``tests/data/help/`` (a change to an option's name, default or wording shows up here;
when it is meant, the text is updated with it)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

HELP = Path(__file__).resolve().parent / "data" / "help"
COMMANDS = ("top", "build", "validate", "bench", "tune", "run", "compare", "campaign", "study")


def _help(command: str) -> str:
    env = {k: v for k, v in os.environ.items() if k not in ("ROV_COSIM_FMUS", "COLUMNS")}
    args = ["--help"] if command == "top" else [command, "--help"]
    out = subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True, text=True,
                         check=True, env=env | {"COLUMNS": "80"})
    return out.stdout


@pytest.mark.parametrize("command", COMMANDS)
def test_help_is_the_kept_text(command):
    assert _help(command) == (HELP / f"{command}.txt").read_text()


def test_every_subcommand_has_a_kept_help_text():
    from cosim.commands import COMMANDS as MODULES

    names = {m.__name__.rpartition(".")[2] for m in MODULES}
    assert names | {"top"} == set(COMMANDS) == {p.stem for p in HELP.glob("*.txt")}
