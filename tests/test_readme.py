"""Every snippet of README.md marked ``<!-- tested: NAME -->`` runs as a user would run it."""

from __future__ import annotations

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


def test_the_readme_has_the_four_hosts():
    assert set(SNIPPETS) == {"fmpy", "libcosimpy", "ecospy", "c-host"}


@pytest.mark.parametrize("name", sorted(SNIPPETS))
def test_snippet_runs(workdir, name):
    lang, code = SNIPPETS[name]
    env_path = str(Path(sys.executable).parent)
    cmd = [sys.executable, "-c", code] if lang == "python" else ["bash", "-euo", "pipefail", "-c", code]
    env = {"PATH": f"{env_path}:/usr/bin:/bin", "HOME": str(Path.home())}
    env["TMPDIR"] = str(workdir)
    out = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True, timeout=600, env=env)
    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.strip(), "the snippet printed nothing"
    if name == "c-host":
        t, y, _u = (float(x) for x in out.stdout.strip().splitlines()[-1].split(","))
        assert t == 10.0 and -8.0 < y < -7.0
    else:
        depth = float(out.stdout.split(":")[1].split()[0])
        assert 5.0 < depth < 12.0
