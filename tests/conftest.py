"""Shared fixtures: FMUs built once per test session into a temporary folder."""

from __future__ import annotations

from pathlib import Path

import pytest

from cosim.build import build_fmu


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("fmus")
    build_fmu("Regulator", d)
    build_fmu("RovPlant", d)
    return d


@pytest.fixture(scope="session")
def regulator_fmu(fmu_dir) -> Path:
    return fmu_dir / "Regulator.fmu"


@pytest.fixture(scope="session")
def plant_fmu(fmu_dir) -> Path:
    return fmu_dir / "RovPlant.fmu"
