"""Every snippet of README.md marked ``<!-- tested: NAME -->`` runs as a user would run it."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BLOCK = re.compile(r"<!-- tested: ([\w-]+) -->\s*```(\w+)\n(.*?)```", re.S)
SNIPPETS = {m.group(1): (m.group(2), m.group(3)) for m in BLOCK.finditer(
    (ROOT / "README.md").read_text())}


@pytest.fixture(scope="module")
def workdir(fmu_dir, tmp_path_factory):
    """A folder laid out like the checkout (``fmus/``, ``tests/``), written only by tests."""
    d = tmp_path_factory.mktemp("readme")
    (d / "fmus").symlink_to(fmu_dir)
    (d / "tests").symlink_to(ROOT / "tests")
    return d


def test_the_readme_has_its_tested_snippets():
    assert set(SNIPPETS) == {"fmpy", "libcosimpy", "ecospy", "c-host", "campaign"}


@pytest.mark.parametrize("name", sorted(SNIPPETS))
def test_snippet_runs(workdir, name):
    lang, code = SNIPPETS[name]
    env_path = str(Path(sys.executable).parent)
    cmd = [sys.executable, "-c", code] if lang == "python" else ["bash", "-euo", "pipefail", "-c", code]
    env = {"PATH": f"{env_path}:/usr/bin:/bin", "HOME": str(Path.home())}
    env["TMPDIR"] = str(workdir)
    env["ROV_LFM_CACHE_DIR"] = os.environ["ROV_LFM_CACHE_DIR"]  # conftest's, not ~/.cache
    out = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True, timeout=600, env=env)
    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.strip(), "the snippet printed nothing"
    if name == "campaign":
        import sqlite3

        with sqlite3.connect(workdir / "results/campaigns/small/results.sqlite") as db:
            status = [r[0] for r in db.execute("SELECT status FROM runs")]
        assert status == ["completed"] * 12
        return
    depths = [float(line.split(":")[1].split()[0]) for line in out.stdout.strip().splitlines()]
    if name == "fmpy":
        # Open loop from 10 m at u = 0 (no thrust): the towed vehicle's ballast is the
        # tether's 257.9 N there, so it stays; 124.3 N of payload wet weight sinks it.
        bare, loaded = depths
        assert abs(bare - 10.0) < 1e-3 and loaded > 10.1
    else:
        # The closed loop of the step task at t = 20 s: the task is 7.5 m deep from
        # t = 0+, and the first step settles into its 2 % band (5 cm) at 14.7 s.
        assert abs(depths[-1] - 7.5) < 0.05, out.stdout
