"""Caches and files we did not just write: the master's compiled loop, the tether tables,
the dynamic tether's settled states, the build's archives. A damaged, replaced or
unusable cache costs a compilation or a solve, never a run; a build leaves whole files
or the ones before, and nothing in TMPDIR."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from patience import hang_guard

from cosim.fmi.archive import is_whole
from plant import tether_cache
from plant.rov import RovParameters
from plant.tether import solve_tether

ROOT = Path(__file__).resolve().parent.parent
_LOAD = "from cosim.master.native import library; print(library()._name)"


def _load_loop(cache: Path | str, tmp: Path) -> str:
    """Load the master's loop in a fresh process (the library is cached per process)."""
    tmp.mkdir(exist_ok=True)
    out = subprocess.run([sys.executable, "-c", _LOAD], capture_output=True, text=True,
                         cwd=ROOT, timeout=hang_guard(5),
                         env={**os.environ, "ROV_LFM_CACHE_DIR": str(cache), "TMPDIR": str(tmp)})
    assert out.returncode == 0, out.stderr
    assert not list(tmp.iterdir())  # a private compilation is removed once loaded
    return out.stdout.strip()


@pytest.fixture
def loop_cache(tmp_path) -> tuple[Path, Path]:
    """A cache holding the compiled loop, and the library's path in it."""
    cache = tmp_path / "cache"
    name = _load_loop(cache, tmp_path / "t0")
    assert Path(name).parent == cache / "native"
    return cache, Path(name)


def _record_holds(lib: Path) -> bool:
    import hashlib

    meta = json.loads(lib.with_suffix(".json").read_text())
    data = lib.read_bytes()
    return meta == {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}


@pytest.mark.parametrize("damage", ["truncated", "another library", "a symlink"])
def test_a_damaged_cached_loop_is_compiled_again(loop_cache, tmp_path, damage):
    """Before: a truncated copy was SIGBUS (exit 135), another library an AttributeError."""
    cache, lib = loop_cache
    if damage == "truncated":
        os.truncate(lib, 1000)
    elif damage == "another library":
        shutil.copyfile("/lib/x86_64-linux-gnu/libm.so.6", lib)
    else:
        real = tmp_path / "elsewhere.so"
        shutil.copyfile(lib, real)
        lib.unlink()
        lib.symlink_to(real)
    assert _load_loop(cache, tmp_path / "t1") == str(lib)
    assert not lib.is_symlink() and _record_holds(lib)


@pytest.mark.parametrize("problem", ["cache is a file", "library path is a folder",
                                     "full cache disk"])
def test_an_unusable_cache_compiles_privately(tmp_path, problem):
    cache = tmp_path / "cache"
    if problem == "cache is a file":
        cache.write_text("not a folder")
    elif problem == "library path is a folder":
        name = _load_loop(cache, tmp_path / "t0")
        Path(name).unlink()
        Path(name).mkdir()
    else:
        cache.mkdir()
        if shutil.which("unshare") is None:
            pytest.skip("unshare (util-linux) is needed to mount a full disk")
        # A 16 KiB tmpfs: the library (15 KB) and gcc's temporaries do not fit.
        code = (f"mount -t tmpfs -o size=16k tmpfs {cache} && "
                f"{sys.executable} -c '{_LOAD}'")
        out = subprocess.run(["unshare", "-m", "sh", "-c", code], capture_output=True,
                             text=True, cwd=ROOT, timeout=hang_guard(5),
                             env={**os.environ, "ROV_LFM_CACHE_DIR": str(cache),
                                  "TMPDIR": str(tmp_path)})
        if "mount:" in out.stderr:
            pytest.skip(f"cannot mount here: {out.stderr.strip()}")
        assert out.returncode == 0, out.stderr
        assert "/cosim_" in out.stdout and not list(cache.iterdir())
        return
    name = _load_loop(cache, tmp_path / "t1")
    assert "/cosim_" in name  # the process's own folder, gone once loaded


def test_a_compilation_a_killed_process_left_is_removed(loop_cache, tmp_path):
    cache, lib = loop_cache
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    left = cache / "native" / f".build-{dead}-abc"
    left.mkdir()
    (left / "ccXYZ.s").write_text("half")
    lib.unlink()  # a compilation is needed: the folder is swept then
    _load_loop(cache, tmp_path / "t1")
    assert not left.exists()


def test_a_run_with_an_unusable_cache_completes(tmp_path, fmu_dir):
    """The whole run, not only the loop: the tether tables' and the gains' caches too."""
    cache = tmp_path / "cache-file"
    cache.write_text("not a folder")
    out = subprocess.run([sys.executable, "-m", "cosim", "run", "--scenario", "step",
                          "--duration", "0.5", "--no-plot", "--out", str(tmp_path / "out"),
                          "--fmu-dir", str(fmu_dir)], capture_output=True, text=True,
                         cwd=ROOT, timeout=hang_guard(20),
                         env={**os.environ, "ROV_LFM_CACHE_DIR": str(cache)})
    assert out.returncode == 0, out.stderr
    report = json.loads((tmp_path / "out" / "lfm" / "step.json").read_text())
    assert report["run"]["status"] == "completed"


# -- the tether tables and the dynamic tether's states -------------------------------------

def _default_cfg():
    p = RovParameters()
    return p.tether(p.U_before)


def test_a_tether_entry_with_altered_numbers_is_rebuilt(tmp_path, monkeypatch):
    """Forces x 1.3 with every length and type plausible: before, F_c 235.6 N was used for
    178.3 N. The checksum refuses it; the table is built again and stored anew."""
    monkeypatch.setenv("ROV_LFM_CACHE_DIR", str(tmp_path))
    cfg = _default_cfg()
    built = tether_cache.cached_table(cfg)
    entry = tether_cache.entry_path(cfg, tether_cache.cache_dir())
    record = json.loads(entry.read_text())
    record["forces"] = [1.3 * f for f in record["forces"]]
    entry.write_text(json.dumps(record))
    assert tether_cache.load(cfg, tether_cache.cache_dir()) is None
    again = tether_cache.cached_table(cfg)
    assert again.force(10.0) == built.force(10.0)
    assert again.force(10.0) == pytest.approx(solve_tether(cfg, 10.0).F_c, rel=1e-6)
    assert tether_cache.load(cfg, tether_cache.cache_dir()) is not None  # replaced


def test_a_tether_entry_behind_a_symlink_is_not_followed(tmp_path, monkeypatch):
    monkeypatch.setenv("ROV_LFM_CACHE_DIR", str(tmp_path))
    cfg = _default_cfg()
    tether_cache.cached_table(cfg)
    entry = tether_cache.entry_path(cfg, tether_cache.cache_dir())
    elsewhere = tmp_path / "elsewhere.json"
    entry.rename(elsewhere)
    entry.symlink_to(elsewhere)
    assert tether_cache.load(cfg, tether_cache.cache_dir()) is None


@pytest.mark.parametrize("text", ["[" * 100_000, "\xff\xfe not utf-8", "[1, 2]", "null"])
def test_a_cache_entry_that_is_not_a_record_is_none(tmp_path, text):
    path = tmp_path / "entry.json"
    path.write_bytes(text.encode("latin-1"))
    assert tether_cache.read_entry(path) is None


def test_a_dynamic_tether_state_altered_on_disk_is_settled_again(tmp_path):
    pytest.importorskip("moordyn")
    from plant.tether_dynamic import DynamicTether

    p = RovParameters(tether_model=1)
    args = (p.dynamic_tether(), 48.97, 10.0, p.U_before)
    first = DynamicTether(*args, cache=tmp_path, towed=p.towed_end())
    assert first.settle_time > 0.0
    first.close()
    again = DynamicTether(*args, cache=tmp_path, towed=p.towed_end())
    assert again.settle_time == 0.0  # read back
    again.close()
    state = next(tmp_path.glob("*.state"))
    data = bytearray(state.read_bytes())
    data[len(data) // 2] ^= 0x01
    state.write_bytes(bytes(data))
    third = DynamicTether(*args, cache=tmp_path, towed=p.towed_end())
    assert third.settle_time > 0.0 and third.F_c == pytest.approx(first.F_c, rel=1e-12)
    third.close()


# -- the build --------------------------------------------------------------------------------

def _build(out: Path, tmp: Path, *extra: str) -> subprocess.CompletedProcess:
    tmp.mkdir(exist_ok=True)
    return subprocess.run([sys.executable, "-m", "cosim", "build", "--out", str(out), *extra],
                          capture_output=True, text=True, cwd=ROOT, timeout=hang_guard(60),
                          env={**os.environ, "TMPDIR": str(tmp)})


def test_a_damaged_build_output_is_not_up_to_date(fmu_dir, tmp_path):
    out = tmp_path / "fmus"
    shutil.copytree(fmu_dir, out)
    ssp = out / "RovDepthControl.ssp"
    whole = ssp.read_bytes()
    os.truncate(ssp, 5000)  # a full disk used to leave this, and "up to date" after
    plant = out / "RovPlant.fmu"
    data = bytearray(plant.read_bytes())
    data[len(data) // 3] ^= 0xFF  # a member whose CRC no longer holds
    plant.write_bytes(bytes(data))
    done = _build(out, tmp_path / "t")
    assert done.returncode == 0, done.stderr
    assert "RovPlant.fmu (built)" in done.stdout and "Task.fmu (up to date)" in done.stdout
    assert "RovDepthControl.ssp (built)" in done.stdout
    assert ssp.read_bytes() == whole and is_whole(plant)
    assert not list((tmp_path / "t").iterdir())


def test_a_full_disk_leaves_the_files_before_and_no_part(fmu_dir, tmp_path):
    if shutil.which("unshare") is None:
        pytest.skip("unshare (util-linux) is needed to mount a full disk")
    out = tmp_path / "fmus"
    out.mkdir()
    # 400 KiB: the first FMUs fit, a later one does not.
    code = (f"mount -t tmpfs -o size=400k tmpfs {out} && "
            f"{sys.executable} -m cosim build --out {out}; echo rc=$?; ls -a {out}")
    tmp = tmp_path / "t"
    tmp.mkdir()
    done = subprocess.run(["unshare", "-m", "sh", "-c", code], capture_output=True, text=True,
                          cwd=ROOT, timeout=hang_guard(60), env={**os.environ, "TMPDIR": str(tmp)})
    if "mount:" in done.stderr:
        pytest.skip(f"cannot mount here: {done.stderr.strip()}")
    assert "rc=1" in done.stdout, done.stdout + done.stderr
    assert "No space left on device" in done.stderr and "Traceback" not in done.stderr
    assert ".part" not in done.stdout  # the listing of the folder, inside the namespace
    assert not list(tmp.iterdir())


def test_a_stopped_or_killed_build_leaves_nothing_behind(tmp_path):
    """SIGTERM at three moments (FMU builds and their shim's compilations): TMPDIR is empty
    after each; a SIGKILL's folder is removed by the next build."""
    out, tmp = tmp_path / "fmus", tmp_path / "t"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp)}
    for delay in (0.5, 1.5, 2.5):
        proc = subprocess.Popen([sys.executable, "-m", "cosim", "build", "--force", "--out",
                                 str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, cwd=ROOT, env=env)
        time.sleep(delay)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=hang_guard(3))
        if proc.returncode == 0:
            continue  # it had finished
        assert proc.returncode == 143, err
        assert not list(tmp.iterdir()), (delay, list(tmp.iterdir()))
        assert not list(out.glob(".*.part"))
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "build", "--force", "--out",
                             str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            cwd=ROOT, env=env)
    time.sleep(1.5)
    proc.kill()
    proc.communicate(timeout=hang_guard(3))
    done = _build(out, tmp)
    assert done.returncode == 0, done.stderr
    assert not list(tmp.iterdir())
    assert not list(out.glob(".*.part"))


def test_pythonfmus_builder_works_inside_the_builds_own_folder(tmp_path, monkeypatch):
    """pythonfmu's builder makes a ``pythonfmu_*`` folder of its own: it is made inside the
    build's ``cosim_<pid>_build_*`` folder, which the next build removes when a SIGKILL
    left it (a SIGKILL during the builder's part left ``pythonfmu_*`` in TMPDIR)."""
    import tempfile

    import pythonfmu.builder

    from cosim.fmi.build import build_fmu

    made: list[Path] = []
    real = tempfile.TemporaryDirectory

    def recording(*args, **kwargs):
        folder = real(*args, **kwargs)
        made.append(Path(folder.name))
        return folder

    monkeypatch.setattr(pythonfmu.builder.tempfile, "TemporaryDirectory", recording)
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.setattr(tempfile, "tempdir", None)  # TMPDIR is read again
    build_fmu("Task", tmp_path / "out")
    ours = [p for p in made if p.name.startswith("pythonfmu_")]
    assert ours and all(p.parent.name.startswith(f"cosim_{os.getpid()}_build_") for p in ours)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
