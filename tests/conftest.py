"""Shared fixtures: FMUs built once per test session into a temporary folder."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from cosim.fmi.build import SSP_NAME, build_all


@pytest.fixture(scope="session", autouse=True)
def _tether_cache(tmp_path_factory):
    """The tether tables' disk cache (plant/tether_cache.py) in this session's temporary
    folder, for this process and every process it starts, never the user's.

    Under mutmut (docs/testing.md) there is none: every mutant shares one source file,
    so one code version, and would read the unmutated tables. Each mutant's tests also
    run in a process forked from one that already built the default tables: without
    clearing them, a mutant of the table's construction would be tested against them."""
    if os.environ.get("MUTANT_UNDER_TEST"):
        os.environ["ROV_LFM_CACHE_DIR"] = ""
        if os.environ["MUTANT_UNDER_TEST"].startswith(("plant.tether", "plant.numerics")):
            from plant.rov import tether_table

            tether_table.cache_clear()
    else:
        os.environ["ROV_LFM_CACHE_DIR"] = str(tmp_path_factory.mktemp("tether-cache"))


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """The five FMUs and the SSP file, built once per session (per xdist worker) as
    ``python -m cosim build`` builds them."""
    d = tmp_path_factory.mktemp("fmus")
    build_all(d)
    return d


@pytest.fixture(scope="session")
def regulator_fmu(fmu_dir) -> Path:
    return fmu_dir / "Regulator.fmu"


@pytest.fixture(scope="session")
def plant_fmu(fmu_dir) -> Path:
    return fmu_dir / "RovPlant.fmu"


@pytest.fixture(scope="session")
def task_fmu(fmu_dir) -> Path:
    return fmu_dir / "Task.fmu"


@pytest.fixture(scope="session")
def ssp_file(fmu_dir) -> Path:
    return fmu_dir / SSP_NAME
