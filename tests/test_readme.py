"""Every snippet of README.md and the docs marked ``<!-- tested: NAME -->`` runs as a user
would run it, and prints what its ``<!-- output: NAME -->`` block says."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from patience import hang_guard

ROOT = Path(__file__).resolve().parent.parent
BLOCK = re.compile(r"<!-- tested: ([\w-]+) -->\s*```(\w+)\n(.*?)```", re.S)
OUTPUT = re.compile(r"<!-- output: ([\w-]+) -->\s*```text\n(.*?)```", re.S)
#: The pages that hold snippets, and which.
PAGES = {"README.md": {"fmpy"},
         "docs/interop.md": {"libcosimpy", "ecospy", "c-host", "fmpy-fmi3"},
         "docs/campaigns.md": {"campaign"}}
TEXTS = {page: (ROOT / page).read_text() for page in PAGES}
SNIPPETS = {m.group(1): (m.group(2), m.group(3)) for text in TEXTS.values()
            for m in BLOCK.finditer(text)}
OUTPUTS = {m.group(1): m.group(2) for text in TEXTS.values() for m in OUTPUT.finditer(text)}


@pytest.fixture(scope="module")
def workdir(fmu_dir, tmp_path_factory):
    """A folder laid out like the checkout (``fmus/``, ``tests/``), written only by tests."""
    d = tmp_path_factory.mktemp("readme")
    (d / "fmus").symlink_to(fmu_dir)
    (d / "tests").symlink_to(ROOT / "tests")
    return d


COMMAND = re.compile(r"<!-- command: ([\w-]+) -->\s*```sh\n(.*?)\n```", re.S)
COMMANDS = {m.group(1): m.group(2) for m in COMMAND.finditer((ROOT / "README.md").read_text())}


def test_ci_runs_the_readmes_test_command_as_written():
    """The two set-up commands are one line each, and .ci/run's last line is the test
    command itself, so the command a newcomer copies is the one CI runs."""
    assert set(COMMANDS) == {"main-job", "tests"}
    assert all("\n" not in c for c in COMMANDS.values())
    ci = (ROOT / ".ci" / "run").read_text().rstrip("\n").splitlines()
    assert ci[-1] == COMMANDS["tests"]
    assert COMMANDS["main-job"].endswith("python -m cosim run")
    assert COMMANDS["tests"].startswith("apt-get update")  # its system packages too


def test_the_pages_have_their_tested_snippets_each_with_its_output():
    for page, names in PAGES.items():
        assert {m.group(1) for m in BLOCK.finditer(TEXTS[page])} == names, page
    assert set(OUTPUTS) == set(SNIPPETS)


def _comparable(text: str) -> list[str]:
    """The lines a snippet's output must match: all but a campaign's timing line."""
    return [line.rstrip() for line in text.strip().splitlines() if not line.startswith("ran ")]


@pytest.mark.parametrize("name", sorted(SNIPPETS))
def test_snippet_runs(workdir, name):
    lang, code = SNIPPETS[name]
    env_path = str(Path(sys.executable).parent)
    cmd = [sys.executable, "-c", code] if lang == "python" else ["bash", "-euo", "pipefail", "-c", code]
    env = {"PATH": f"{env_path}:/usr/bin:/bin", "HOME": str(Path.home())}
    env["TMPDIR"] = str(workdir)
    env["ROV_LFM_CACHE_DIR"] = os.environ["ROV_LFM_CACHE_DIR"]  # conftest's, not ~/.cache
    out = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True,
                         timeout=hang_guard(60 if name == "campaign" else 30), env=env)
    assert out.returncode == 0, out.stdout + out.stderr
    assert _comparable(out.stdout) == _comparable(OUTPUTS[name]), out.stdout
    if name == "campaign":
        import sqlite3

        with sqlite3.connect(workdir / "results/campaigns/small/results.sqlite") as db:
            status = [r[0] for r in db.execute("SELECT status FROM runs")]
        assert status == ["completed"] * 12
        return
    if name == "fmpy-fmi3":
        # At t = 0 the law's output is its proportional part, u = k e: 24.8 1/m x 10 mm;
        # the FMI 2.0 Regulator ends the second where the FMI 3.0 one does.
        from fmpy import simulate_fmu

        first, last = (float(x) for x in re.findall(r": (\S+?)(?:,|$)", out.stdout.strip()))
        assert first == round(24.8 * 0.01, 4)
        two = simulate_fmu(str(workdir / "fmus" / "Regulator.fmu"), stop_time=1.0,
                           step_size=0.001, output_interval=0.001,
                           start_values={"y_g": -9.99, "y": -10.0})
        assert last == round(float(two["u"][-1]), 4)
        return
    depths = [float(line.split(":")[1].split()[0]) for line in out.stdout.strip().splitlines()]
    if name == "fmpy":
        # Open loop from 10 m on the 40 N of trim thrust: the towed vehicle's ballast is
        # the tether's 257.9 N there and that thrust, so it stays; 124.3 N of payload wet
        # weight sinks it.
        bare, loaded = depths
        assert abs(bare - 10.0) < 1e-3 and loaded > 10.1
    else:
        # The closed loop of the step task at t = 20 s: the task is 7.5 m deep from
        # t = 0+, and the first step settles into its 2 % band (5 cm) at 14.7 s.
        assert abs(depths[-1] - 7.5) < 0.05, out.stdout
