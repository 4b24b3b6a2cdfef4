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
#: the studies; the FMI side is never the caller of the run path or the studies; nothing
#: but the CLI calls the subcommands.
_TOP_LAYER = ("cosim.cli", "cosim.commands")
FORBIDDEN = {
    "regulator": ("cosim",), "plant": ("cosim",), "task": ("cosim",), "paramspec": ("cosim",),
    "cosim": ("cosim.study", "cosim.campaign", "cosim.commands"),
    "cosim/fmi": ("cosim.study", "cosim.campaign", "cosim.master", "cosim.plainloop",
                  *_TOP_LAYER),
    "cosim/master": ("cosim.study", "cosim.campaign", *_TOP_LAYER),
    "cosim/study": ("cosim.campaign", *_TOP_LAYER),
    "cosim/campaign": _TOP_LAYER,
}
#: The CLI and its subcommands are the top layer: they may import everything.
TOP = {"cosim/cli.py", "cosim/__main__.py"}
PACKAGES = ("regulator", "plant", "task", "paramspec", "cosim")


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


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _import_graph() -> dict[str, set[str]]:
    """Project module -> the project modules it imports, at any depth of its code
    (imports inside functions too: a lazy import still closes a circle)."""
    import ast

    paths = [p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))]
    modules = {_module_name(p) for p in paths}
    graph: dict[str, set[str]] = {}
    for path in paths:
        edges = graph.setdefault(_module_name(path), set())
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                # "from pkg import sub" imports the module pkg.sub where there is one.
                names = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in modules
                         else node.module for a in node.names]
            else:
                continue
            for name in names:
                while name and name not in modules:  # a.b.func -> a.b
                    name = name.rpartition(".")[0]
                if name:
                    edges.add(name)
    return graph


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module, or with a self-import
    (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph.get(v, ()):
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_module_imports_itself_through_others():
    assert _circles(_import_graph()) == []


def test_the_circle_check_finds_a_circle():
    """The check itself: a planted circle of three, and a self-import, are found."""
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"d"}, "e": {"a"}}
    assert sorted(_circles(graph)) == [["a", "b", "c"], ["d"]]


def test_the_import_graph_sees_lazy_imports():
    """cosim.cli imports the subcommands at the top; cosim.commands.run imports
    cosim.master only inside its handler: both are edges."""
    graph = _import_graph()
    assert "cosim.commands" in graph["cosim.cli"]
    assert "cosim.master" in graph["cosim.commands.run"]
