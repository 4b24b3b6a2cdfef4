"""The tether tables' disk cache (plant/tether_cache.py): what it keeps, what it refuses
to read, concurrent writers, and runs that give the same bytes with or without it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import pytest
from patience import hang_guard

from plant import tether_cache
from plant.tether import TetherConfig, TetherTable
from plant.tether_cache import cached_table, entry_path, load, store

ROOT = Path(__file__).resolve().parents[1]
CFG = TetherConfig(L_c=55.0)  # not the default: no other test has built it


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("ROV_LFM_CACHE_DIR", str(tmp_path))
    return tmp_path / "tether"


def _same(a: TetherTable, b: TetherTable) -> None:
    assert (a.depths, a.forces, a.offsets, a.q0, a.dq) == (b.depths, b.forces, b.offsets,
                                                           b.q0, b.dq)
    probe = [0.3 + 0.0137 * i for i in range(2000)]  # 0.3 .. 27.7 m: all three regimes
    assert [a.force(d) for d in probe] == [b.force(d) for d in probe]
    assert [a.offset(d) for d in probe] == [b.offset(d) for d in probe]


def test_a_miss_builds_and_keeps_the_table_a_hit_reads_it_back_bit_identical(cache):
    built = cached_table(CFG)
    entries = list(cache.iterdir())
    assert entries == [entry_path(CFG, cache)]
    _same(load(CFG, cache), built)
    _same(load(CFG, cache), TetherTable.build(CFG))


def test_a_towed_table_comes_back_with_its_offsets(cache):
    towed = TetherConfig(L_c=55.0, drag_x=900.0)
    built = cached_table(towed)
    assert len(set(built.offsets)) > 10  # x follows the depth
    _same(load(towed, cache), built)


def test_the_key_holds_every_parameter_and_the_code_version(cache, monkeypatch):
    paths = {entry_path(TetherConfig(**{k: v * 1.01 if v else 100.0}), cache)
             for k, v in asdict(CFG).items()}
    assert len(paths) == len(asdict(CFG)) and entry_path(CFG, cache) not in paths
    store(TetherTable.build(CFG), cache)
    monkeypatch.setattr(tether_cache, "CODE_VERSION", "another")
    assert load(CFG, cache) is None  # a changed solver never reads an old table


@pytest.mark.parametrize("damage", ["truncated", "not json", "empty", "version", "config",
                                    "nan", "short", "unsorted", "text number", "no dq"])
def test_a_damaged_entry_is_ignored_and_replaced(cache, damage):
    good = cached_table(CFG)
    path = entry_path(CFG, cache)
    text = path.read_text()
    record = json.loads(text)
    if damage == "truncated":
        path.write_text(text[: len(text) // 2])
    elif damage == "not json":
        path.write_bytes(b"\x00\xff garbage")
    elif damage == "empty":
        path.write_text("")
    else:
        edits = {"version": ("version", "0" * 16), "config": ("config", asdict(TetherConfig())),
                 "nan": ("forces", [float("nan")] * len(record["forces"])),
                 "short": ("depths", record["depths"][:-1]),
                 "unsorted": ("depths", record["depths"][::-1]),
                 "text number": ("q0", "1.0"), "no dq": ("dq", None)}
        key, value = edits[damage]
        if value is None:
            del record[key]
        else:
            record[key] = value
        path.write_text(json.dumps(record))
    assert load(CFG, cache) is None
    _same(cached_table(CFG), good)  # rebuilt...
    _same(load(CFG, cache), good)  # ...and the entry replaced


def test_off_reads_and_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("ROV_LFM_CACHE_DIR", "")
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    assert tether_cache.cache_dir() is None
    cached_table(CFG)
    assert list(tmp_path.iterdir()) == []


def test_default_location_follows_xdg(tmp_path, monkeypatch):
    monkeypatch.delenv("ROV_LFM_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert tether_cache.cache_dir() == tmp_path / "xdg" / "rov-lfm-cosim" / "tether"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert tether_cache.cache_dir() == tmp_path / "home" / ".cache" / "rov-lfm-cosim" / "tether"


def test_an_unwritable_cache_only_costs_the_build(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("a regular file where the folder would be")
    monkeypatch.setenv("ROV_LFM_CACHE_DIR", str(blocker))
    _same(cached_table(CFG), TetherTable.build(CFG))
    assert blocker.read_text().startswith("a regular file")


def test_concurrent_processes_building_one_entry(cache):
    """Four processes miss at once and all write the entry: each gets the table, the
    one entry left is whole, and no temporary file remains."""
    code = ("from plant.tether import TetherConfig; from plant.tether_cache import "
            "cached_table; t = cached_table(TetherConfig(L_c=55.0)); print(len(t.depths))")
    env = os.environ | {"ROV_LFM_CACHE_DIR": str(cache.parent)}
    procs = [subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=env,
                              stdout=subprocess.PIPE, text=True) for _ in range(4)]
    outs = [p.communicate(timeout=hang_guard(6))[0].strip() for p in procs]
    assert [p.returncode for p in procs] == [0] * 4 and len(set(outs)) == 1
    assert [p.name for p in cache.iterdir()] == [entry_path(CFG, cache).name]
    _same(load(CFG, cache), TetherTable.build(CFG))


def test_a_run_gives_the_same_bytes_cold_warm_and_uncached(tmp_path, plant_fmu,
                                                           regulator_fmu):
    """Through the CLI and the FMUs, as a user runs it: a first run fills the cache (the
    plant FMU's entry appears), a second reads it, a third has none; same CSV bytes."""
    outs = []
    for label, cache_dir in (("cold", tmp_path / "c"), ("warm", tmp_path / "c"), ("off", "")):
        out = tmp_path / label
        env = os.environ | {"ROV_LFM_CACHE_DIR": str(cache_dir)}
        subprocess.run([sys.executable, "-m", "cosim", "run", "--scenario", "step",
                        "--duration", "2", "--no-plot", "--out", str(out),
                        "--regulator", str(regulator_fmu), "--plant", str(plant_fmu)],
                       cwd=ROOT, env=env, check=True, capture_output=True)
        outs.append(next(out.rglob("step.csv")).read_bytes())
        if label == "cold":
            assert len(list((tmp_path / "c" / "tether").iterdir())) == 1
    assert outs[0] == outs[1] == outs[2]
