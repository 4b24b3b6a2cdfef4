"""Shared fixtures: FMUs built once per test run into a temporary folder that xdist's
workers share."""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from c_hosts import DEBIAN_PYTHON

from cosim.fmi.build import ROOT, SSP_NAME, build_all

#: The longest tests (s, setup and call, from ``pytest --durations`` on the project's
#: 2-core machine, 2026-12-17), started first: xdist's workers then share the rest of the
#: suite instead of one of them running a long test alone at the end. A parametrized
#: test's value is each case's. A stale value only costs balance.
_LONGEST_S = {
    "test_long_runs.py::test_a_run_ten_times_longer_takes_no_more_memory": 36,
    "test_docs_numbers.py::test_the_compare_tables_are_what_a_fresh_comparison_gives": 25,
    "test_campaign.py::test_an_unreachable_scheduler_is_exit_2_after_the_connect_timeout": 25,
    "test_campaign.py::test_a_worker_that_dies_mid_campaign_does_not_end_it": 21,
    "test_long_runs.py::test_200_runs_in_one_process_without_memory_growth": 18,
    "test_third_party.py::test_libcosimpy_runs_the_ssp": 20,
    "test_compare.py::test_compare_writes_table_figures_and_docs_section": 16,
    "test_campaign.py::test_a_killed_campaign_resumes_to_the_uninterrupted_results": 26,
    "test_campaign.py::test_the_same_campaign_on_a_real_cluster_gives_the_same_rows": 21,
    "test_tether_dynamic.py::test_the_force_depends_on_the_vertical_speed": 13,
    "test_closed_loop.py::test_fmus_equal_the_plain_models": 15,
    "test_metrics.py::test_blocks_cut_anywhere_give_the_same_metrics": 15,
    "test_tether_dynamic.py::test_segment_convergence": 10,
    "test_third_party.py::test_ecospy_runs_the_ssp": 13,
    "test_readme.py::test_snippet_runs": 10,
}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The longest tests first (a stable sort: the rest keep their order)."""
    def expected_s(item: pytest.Item) -> float:
        name = getattr(item, "originalname", item.name)
        return _LONGEST_S.get(f"{item.path.name}::{name}", 0.0)

    items.sort(key=expected_s, reverse=True)


#: Seconds without a finished test after which the suite says what is still running.
HEARTBEAT_S = 30.0


class _Heartbeat:
    """A line on the terminal when no test has finished for :data:`HEARTBEAT_S`: how many
    are done, for how long, and which are running (the dots of ``-q`` stop while the
    longest tests run on both workers)."""

    def __init__(self, config: pytest.Config) -> None:
        self.reporter = config.pluginmanager.get_plugin("terminalreporter")
        self.started = self.last = time.monotonic()
        self.running: dict[str, float] = {}
        self.done = 0
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._beat, name="heartbeat", daemon=True)
        self.thread.start()

    def pytest_runtest_logstart(self, nodeid: str) -> None:
        with self.lock:
            self.running[nodeid] = time.monotonic()

    def pytest_runtest_logfinish(self, nodeid: str) -> None:
        with self.lock:
            self.running.pop(nodeid, None)
            self.done += 1
            self.last = time.monotonic()

    def pytest_unconfigure(self) -> None:
        self.stop.set()

    def _beat(self) -> None:
        while not self.stop.wait(5.0):
            now = time.monotonic()
            with self.lock:
                if now - self.last < HEARTBEAT_S or not self.running:
                    continue
                self.last = now
                running = ", ".join(f"{n.rpartition('/')[2]} ({now - t:.0f} s)"
                                    for n, t in sorted(self.running.items(), key=lambda x: x[1]))
                line = (f"[{now - self.started:.0f} s: {self.done} tests done; running "
                        f"{running}]")
            if self.reporter is not None:
                self.reporter.write_line(line)


@pytest.hookimpl(trylast=True)  # after the terminal reporter is there
def pytest_configure(config: pytest.Config) -> None:
    """The heartbeat, in the process that reports (not in xdist's workers)."""
    if not hasattr(config, "workerinput") and config.pluginmanager.get_plugin(
            "terminalreporter") is not None:
        config.pluginmanager.register(_Heartbeat(config), "heartbeat")


@pytest.fixture(scope="session", autouse=True)
def _tether_cache(tmp_path_factory):
    """The tether tables' disk cache (plant/tether_cache.py) in this run's temporary
    folder, for every worker and every process they start, never the user's.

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
        os.environ["ROV_LFM_CACHE_DIR"] = str(_run_folder(tmp_path_factory, "tether-cache"))


def _run_folder(tmp_path_factory, name: str) -> Path:
    """The folder ``name`` of this test run, one for all of xdist's workers (in the run's
    temporary folder, the parent of each worker's own), so that they build what it holds
    once: the cache's entries are written whole and atomically, the FMUs under
    :func:`_holding`."""
    if os.environ.get("PYTEST_XDIST_WORKER") is None:
        return tmp_path_factory.mktemp(name)
    folder = tmp_path_factory.getbasetemp().parent / name
    folder.mkdir(exist_ok=True)
    return folder


@contextlib.contextmanager
def _holding(folder: Path) -> Iterator[None]:
    """An exclusive lock on ``folder`` among this run's processes."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """The six FMUs and the SSP file, built once per test run as ``python -m cosim
    build`` builds them: the first worker builds, the others wait and find them current."""
    d = _run_folder(tmp_path_factory, "fmus")
    with _holding(d):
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
def regulator3_fmu(fmu_dir) -> Path:
    """The FMI 3.0 Regulator."""
    return fmu_dir / "Regulator3.fmu"


@pytest.fixture(scope="session")
def plant_fmu(fmu_dir) -> Path:
    return fmu_dir / "RovPlant.fmu"


@pytest.fixture(scope="session")
def task_fmu(fmu_dir) -> Path:
    return fmu_dir / "Task.fmu"


@pytest.fixture(scope="session")
def ssp_file(fmu_dir) -> Path:
    return fmu_dir / SSP_NAME


@pytest.fixture(scope="session")
def debian_fmpy(tmp_path_factory) -> Path:
    """fmpy for Debian's python3: its package copied (pure Python); numpy, lxml, attrs and
    msgpack from Debian's packages. The master (cosim/) runs from the checkout."""
    if not Path(DEBIAN_PYTHON).is_file():
        pytest.fail(f"{DEBIAN_PYTHON} is needed (.ci/run installs python3-numpy and co.)")
    import fmpy

    site = tmp_path_factory.mktemp("debian-site")
    shutil.copytree(Path(fmpy.__file__).parent, site / "fmpy",
                    ignore=shutil.ignore_patterns("__pycache__"))
    return site


@pytest.fixture(scope="session")
def other_fmus(tmp_path_factory) -> Path:
    """Regulator.fmu and Regulator3.fmu built from another source tree, whose law has
    another default gain (k = 20 1/m instead of 24.8): the same model identifiers, other
    code."""
    tree = tmp_path_factory.mktemp("other-tree")
    for name in ("cosim", "paramspec", "plant", "regulator", "task"):
        shutil.copytree(ROOT / name, tree / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tree)
    law = tree / "regulator" / "law.py"
    text = law.read_text()
    assert text.count("param(24.8,") == 1
    law.write_text(text.replace("param(24.8,", "param(20.0,"))
    dest = tmp_path_factory.mktemp("other-fmus")
    code = ("import sys; from cosim.fmi.build import build_fmu, ROOT; "
            "assert str(ROOT) == sys.argv[1], ROOT; "
            "[build_fmu(n, sys.argv[2]) for n in ('Regulator', 'Regulator3')]")
    subprocess.run([sys.executable, "-c", code, str(tree), str(dest)], check=True, cwd=tree,
                   env={**os.environ, "PYTHONPATH": str(tree)})
    return dest
