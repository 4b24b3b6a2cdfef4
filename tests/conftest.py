"""Shared fixtures: FMUs built once per test session into a temporary folder."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from cosim.fmi.build import SSP_NAME, build_all

#: The longest tests (s, setup and call, from ``pytest --durations`` on the project's
#: 2-core machine, 2026-12-16), started first: xdist's workers then share the rest of
#: the suite instead of one of them running the hour-long run alone at the end (14 min
#: of wall time for 21 min of CPU when it came last). A stale value only costs balance.
_LONGEST_S = {
    "test_long_runs.py::test_an_hour_at_1_ms_with_bounded_memory": 335,
    "test_docs_numbers.py::test_the_compare_tables_are_what_a_fresh_comparison_gives": 127,
    "test_campaign.py::test_a_worker_that_dies_mid_campaign_does_not_end_it": 71,
    "test_metrics.py::test_blocks_cut_anywhere_give_the_same_metrics": 70,
    "test_compare.py::test_compare_writes_table_figures_and_docs_section": 39,
    "test_third_party.py::test_libcosimpy_runs_the_ssp": 39,
    "test_metrics.py::test_the_master_measures_what_the_offline_reference_measures": 37,
    "test_long_runs.py::test_200_runs_in_one_process_without_memory_growth": 35,
    "test_overshoot.py::test_exit_prediction_removes_the_overshoot": 33,
    "test_campaign.py::test_a_killed_campaign_resumes_to_the_uninterrupted_results": 32,
    "test_docs_numbers.py::test_the_readme_table_is_what_the_runs_give": 29,
    "test_closed_loop.py::test_fmus_equal_the_plain_models": 28,
    "test_campaign.py::test_the_same_campaign_on_a_real_cluster_gives_the_same_rows": 25,
    "test_campaign.py::test_an_unreachable_scheduler_is_exit_2_after_the_connect_timeout": 25,
    "test_campaign.py::test_a_small_campaign_has_a_row_per_run_with_the_sampled_values": 21,
    "test_readme.py::test_snippet_runs": 20,
}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The longest tests first (a stable sort: the rest keep their order)."""
    def expected_s(item: pytest.Item) -> float:
        name = getattr(item, "originalname", item.name)
        return _LONGEST_S.get(f"{item.path.name}::{name}", 0.0)

    items.sort(key=expected_s, reverse=True)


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
def host_binary(tmp_path_factory) -> Path:
    """The test C host (tests/c_host/cosim_host.c), compiled once per session."""
    from c_hosts import compile_host

    return compile_host(tmp_path_factory.mktemp("c_host"))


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
