"""The layout's promises: what imports what, one error family, cleanup that keeps the
first error, and the CLI's --version."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import cosim.errors as errors
from cosim.config import RunConfig
from cosim.master import run_cosimulation
from cosim.outputs import FolderBusyError
from cosim.study.bench import DriverError
from paramspec import ParameterError, RovError
from plant.tether import TetherSolveError
from regulator.tuning import InfeasibleTuningError
from task.signals import Task


@pytest.mark.parametrize("cls, builtin", [
    (errors.ConfigError, ValueError), (errors.OverrideError, ValueError),
    (errors.FmuError, RuntimeError), (errors.InterfaceError, RuntimeError),
    (errors.BuildError, RuntimeError), (ParameterError, ValueError),
    (InfeasibleTuningError, ValueError), (TetherSolveError, RuntimeError),
    (FolderBusyError, OSError), (DriverError, RuntimeError),
])
def test_every_error_is_one_family_and_its_builtin(cls, builtin):
    assert issubclass(cls, RovError) and issubclass(cls, builtin)


@pytest.mark.parametrize("code", [
    "import cosim.plainloop, cosim.study.scenarios, cosim.regulators, cosim.config",
    "from cosim.cli import make_parser; make_parser().format_help()",
])
def test_reference_loop_scenarios_and_help_load_neither_fmpy_nor_matplotlib(code):
    probe = (f"{code}; import sys; "
             "print(sorted(m for m in ('fmpy', 'matplotlib', 'pythonfmu') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_a_csv_that_cannot_be_written_fails_the_run_with_its_reason(regulator_fmu, plant_fmu):
    """/dev/full accepts the open and refuses the data: the run ends as failed with the
    write's own reason, nothing is raised, and both FMUs are closed (the next run works)."""
    cfg = RunConfig(task=Task.paper("step"), duration=0.05)
    res = run_cosimulation(regulator_fmu, plant_fmu, cfg, csv_path=Path("/dev/full"),
                           progress=False)
    assert res.info.status == "failed"
    assert "No space left on device" in res.info.stop_reason
    again = run_cosimulation(regulator_fmu, plant_fmu, cfg, progress=False)
    assert again.completed and again.info.steps == 50


def test_version_names_the_package_and_its_hosts():
    out = subprocess.run([sys.executable, "-m", "cosim", "--version"], capture_output=True,
                         text=True, check=True)
    words = out.stdout.split()
    assert words[0] == "rov-lfm-cosim" and "fmpy" in out.stdout and "PythonFMU" in out.stdout


ROOT = Path(__file__).resolve().parent.parent

#: Folder -> top-level modules it must never import. The models and their FMU adapters
#: (bundled into the FMUs) know nothing of the master; the run path does not reach into
#: the studies; the FMI side is never the caller of the run path or the studies.
FORBIDDEN = {
    "regulator": ("cosim",), "plant": ("cosim",), "task": ("cosim",), "paramspec": ("cosim",),
    "cosim": ("cosim.study", "cosim.campaign"),
    "cosim/fmi": ("cosim.study", "cosim.campaign", "cosim.master", "cosim.cli",
                  "cosim.plainloop"),
    "cosim/master": ("cosim.study", "cosim.campaign", "cosim.cli"),
    "cosim/study": ("cosim.cli", "cosim.campaign"),
    "cosim/campaign": ("cosim.cli",),
}
#: The CLI is the top layer: it may import everything.
TOP = {"cosim/cli.py", "cosim/__main__.py"}


def _imports(path: Path) -> set[str]:
    import ast

    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out.add(node.module)
    return out


@pytest.mark.parametrize("folder", sorted(FORBIDDEN))
def test_layers_import_only_downwards(folder):
    bad = []
    for path in sorted((ROOT / folder).glob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel in TOP:
            continue
        for name in _imports(path):
            if any(name == f or name.startswith(f + ".") for f in FORBIDDEN[folder]):
                bad.append(f"{rel} imports {name}")
    assert not bad
