"""``validate`` applies the checks ``run`` applies before it unpacks anything, and leaves
nothing in TMPDIR on any path (before: a 600 MB member and a ``../../x`` member passed,
and every FMU that failed its short run left its extraction behind)."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

from fmpy_driver import fmu_variant
from patience import hang_guard

ROOT = Path(__file__).resolve().parent.parent


def _validate(fmu: Path, tmp: Path, **env: str) -> subprocess.CompletedProcess:
    tmp.mkdir(parents=True, exist_ok=True)
    return subprocess.run([sys.executable, "-m", "cosim", "validate", str(fmu)],
                          capture_output=True, text=True, cwd=ROOT, timeout=hang_guard(20),
                          env={**os.environ, "TMPDIR": str(tmp), **env})


def test_a_member_beyond_the_size_cap_fails_before_anything_is_unpacked(fmu_dir, tmp_path):
    """The cap lowered to 1 MB and a 2 MB member of zeros (what a 600 MB one is to the
    default 256 MB cap, at a size a test can afford)."""
    fmu = fmu_variant(fmu_dir / "Regulator.fmu", tmp_path / "Big.fmu",
                      add={"resources/zeros.bin": bytes(2 * 2**20)})
    out = _validate(fmu, tmp_path / "t", ROV_COSIM_MAX_FMU_MB="1")
    assert out.returncode == 1 and out.stdout.startswith("FAIL"), out.stdout
    assert "archive: 1 problem(s)" in out.stdout and "refusing more than 1 MB" in out.stdout
    assert not list((tmp_path / "t").iterdir())


def test_a_member_escaping_its_folder_fails(fmu_dir, tmp_path):
    fmu = fmu_variant(fmu_dir / "Regulator.fmu", tmp_path / "Escape.fmu",
                      add={"../../escaped.txt": b"x"})
    with zipfile.ZipFile(fmu) as z:
        assert "../../escaped.txt" in z.namelist()
    out = _validate(fmu, tmp_path / "a" / "b" / "t")
    assert out.returncode == 1 and "escapes the extraction folder" in out.stdout, out.stdout
    assert not list(tmp_path.rglob("escaped.txt"))
    assert not list((tmp_path / "a" / "b" / "t").iterdir())


def test_an_fmu_that_fails_its_short_run_leaves_nothing_behind(fmu_dir, tmp_path):
    with zipfile.ZipFile(fmu_dir / "Regulator.fmu") as z:
        module = z.read("resources/slavemodule.txt").decode().strip()
        src = z.read(f"resources/{module}.py").decode()
    src += ("\n\ndef _boom(self, current_time, step_size):\n    raise RuntimeError('boom')\n"
            "\n\nRegulator.do_step = _boom\n")
    fmu = fmu_variant(fmu_dir / "Regulator.fmu", tmp_path / "Raising.fmu",
                      drop=(f"resources/{module}.py",),
                      add={f"resources/{module}.py": src.encode()})
    out = _validate(fmu, tmp_path / "t")
    assert out.returncode == 1 and "simulate_fmu failed" in out.stdout, out.stdout
    assert not list((tmp_path / "t").iterdir())


def test_a_good_fmu_passes_and_leaves_nothing_behind(fmu_dir, tmp_path):
    out = _validate(fmu_dir / "Task.fmu", tmp_path / "t")
    assert out.returncode == 0 and out.stdout.startswith("PASS"), out.stdout + out.stderr
    assert not list((tmp_path / "t").iterdir())
