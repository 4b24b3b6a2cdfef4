"""The FMUs on a machine that is not the build's, and beside other builds.

"Another machine" is this one with the build's interpreter and venv hidden from a child
process (an empty tmpfs over each, tests/c_hosts.py): what remains is Debian's Python
3.11 (libpython3.11, python3-numpy, python3-scipy, which .ci/run installs) and pyenv's
other versions. Results are compared with the build venv's fmpy master: the same Python
code doing the same float operations in the same order, so equal to the last bit
(scipy's solver aside: its root and integrator converge to 1e-10 from a different
scipy, see the heavy-tether test).
"""

from __future__ import annotations

import glob
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from c_hosts import (
    BUILD_PYTHON,
    DEBIAN_PYTHON,
    ClosedLoop,
    compile_host,
    elsewhere,
    environment,
    read_csv,
)
from fmpy_driver import fmu_variant, open_slave
from patience import hang_guard

from cosim.config import RunConfig
from cosim.fmi.build import PYTHON_VERSIONS, ROOT
from cosim.master import run_cosimulation
from task.signals import Task

DEBIAN_LIBPYTHON = "/usr/lib/x86_64-linux-gnu/libpython3.11.so.1.0"


def _no_scipy(version: str) -> str:
    """The pattern of the one message a heavy tether (w_c = 2 N/m) gets from Python
    ``version`` (the major.minor part, as a regex) without scipy."""
    return (r"a heavy tether \(w_c = 2 N/m\) is solved by shooting, which needs scipy, and "
            r"this Python cannot import it \(No module named 'scipy[.\w]*'\)\. The FMU runs "
            rf"on Python {version}\.\d+ at ")


@pytest.fixture(scope="module")
def reference(regulator_fmu, plant_fmu):
    """The build venv's fmpy master on the host's task, 2 s."""
    return run_cosimulation(regulator_fmu, plant_fmu,
                            RunConfig(task=Task.paper("step"), duration=2.0), progress=False)


def _host(host_binary, loop, out, cmd_wrap=lambda c: c, **env):
    """The host's 2 s closed loop to ``out``, logging on, its command passed through
    ``cmd_wrap`` (e.g. :func:`elsewhere`), with the environment variables ``env``."""
    proc = subprocess.run(cmd_wrap([*environment(COSIM_HOST_LOG="1", **env), str(host_binary),
                                    *loop.args(2.0, out)]),
                          capture_output=True, text=True, timeout=hang_guard(15))
    return proc


def _same_as(reference, out: Path) -> None:
    c = read_csv(out)
    assert np.array_equal(c["time"], reference.time)
    assert np.array_equal(c["y"], reference["y"]) and np.array_equal(c["u"], reference["u"])


def _runs_as_the_reference(host_binary, regulator_fmu, plant_fmu, reference, tmp_path,
                           cmd_wrap=lambda c: c, **env) -> str:
    """The host's closed loop (see :func:`_host`) succeeds and gives the reference's
    numbers to the last bit; returns its log (stderr) for the test's own checks."""
    loop = ClosedLoop(regulator_fmu, plant_fmu, tmp_path)
    proc = _host(host_binary, loop, tmp_path / "c.csv", cmd_wrap, **env)
    assert proc.returncode == 0, proc.stderr
    _same_as(reference, tmp_path / "c.csv")
    return proc.stderr


def test_a_c_host_without_the_build_python_runs_on_the_systems(host_binary, regulator_fmu,
                                                               plant_fmu, reference, tmp_path):
    log = _runs_as_the_reference(host_binary, regulator_fmu, plant_fmu, reference, tmp_path,
                                 elsewhere)
    assert re.search(rf"\[regulator 0 logStatusOK\] running on Python 3\.11\.\d+ from "
                     rf"{DEBIAN_LIBPYTHON} \(by the dynamic loader, home /usr\)", log)
    assert re.search(rf"\[plant 0 logStatusOK\] running on Python 3\.11\.\d+ from "
                     rf"{DEBIAN_LIBPYTHON} \(already running in the process\)", log)


def test_with_the_build_python_present_a_c_host_runs_on_it(host_binary, regulator_fmu,
                                                           plant_fmu, reference, tmp_path):
    log = _runs_as_the_reference(host_binary, regulator_fmu, plant_fmu, reference, tmp_path)
    assert f"(the build interpreter, home {sys.base_prefix})" in log


def test_a_host_linked_with_a_libpython_it_has_not_started_gets_that_one(
        regulator_fmu, plant_fmu, reference, tmp_path):
    """Such a host (Py_IsInitialized() is 0) keeps its own library: loading the build
    interpreter's beside it would put two libpythons in one process."""
    exe = compile_host(tmp_path, link=(DEBIAN_LIBPYTHON,))
    log = _runs_as_the_reference(exe, regulator_fmu, plant_fmu, reference, tmp_path)
    assert re.search(rf"\[regulator 0 logStatusOK\] running on Python 3\.11\.\d+ from "
                     rf"{DEBIAN_LIBPYTHON} \(linked into the host, home /usr\)", log)


def _libpython(version: tuple[int, int]) -> str:
    found = sorted(glob.glob(f"/root/.pyenv/versions/{version[0]}.{version[1]}.*/lib/"
                             f"libpython{version[0]}.{version[1]}.so.1.0"))
    if not found:
        pytest.skip(f"no CPython {version[0]}.{version[1]} with a shared library on this machine")
    return found[-1]


@pytest.mark.parametrize("version", [v for v in PYTHON_VERSIONS if v != sys.version_info[:2]],
                         ids=lambda v: f"{v[0]}.{v[1]}")
def test_rov_fmu_python_runs_the_fmus_on_another_version(host_binary, regulator_fmu,
                                                         plant_fmu, reference, tmp_path,
                                                         version):
    """Every version the shim looks for (cosim.fmi.build.PYTHON_VERSIONS) runs the FMUs
    (the default plant needs no package)."""
    lib = _libpython(version)
    log = _runs_as_the_reference(host_binary, regulator_fmu, plant_fmu, reference, tmp_path,
                                 ROV_FMU_PYTHON=lib)
    assert re.search(rf"running on Python {version[0]}\.{version[1]}\.\d+ from {lib} "
                     r"\(ROV_FMU_PYTHON=", log), log


def test_another_version_never_gets_the_build_venvs_packages(host_binary, regulator_fmu,
                                                             plant_fmu, tmp_path):
    """CPython 3.12 without scipy, the build venv (3.11, with scipy) present: a heavy
    tether is refused for want of scipy. With the venv's site-packages appended for any
    interpreter, as before, 3.12 found 3.11's compiled numpy: 'Importing the numpy
    C-extensions failed' (checked)."""
    lib = _libpython((3, 12))
    loop = ClosedLoop(regulator_fmu, plant_fmu, tmp_path)
    proc = _host(host_binary, loop, tmp_path / "c.csv", ROV_FMU_PYTHON=lib, ROV_LFM_CACHE_DIR="",
                 COSIM_HOST_SET_plant=loop.set_plant(w_c=2.0))
    assert proc.returncode == 4, proc.stderr
    assert re.search(r"\[plant 3 logStatusError\] " + _no_scipy(r"3\.12"), proc.stderr), proc.stderr
    assert "C-extensions" not in proc.stderr and "Fatal" not in proc.stderr


def test_rov_fmu_python_may_name_an_executable(host_binary, regulator_fmu, plant_fmu,
                                               reference, tmp_path):
    log = _runs_as_the_reference(host_binary, regulator_fmu, plant_fmu, reference, tmp_path,
                                 elsewhere, ROV_FMU_PYTHON=DEBIAN_PYTHON)
    assert re.search(rf"running on Python 3\.11\.\d+ from {DEBIAN_LIBPYTHON} "
                     rf"\(ROV_FMU_PYTHON={DEBIAN_PYTHON}, home /usr\)", log), log


def test_rov_fmu_python_naming_a_venv_brings_its_site_packages(host_binary, regulator_fmu,
                                                               plant_fmu, tmp_path):
    """A venv of Debian's python3 whose site-packages holds a .pth file that records
    which program processed it: the C host's embedded interpreter did (the shim added
    the folder as a site directory), besides the venv's python that the shim asked."""
    venv = tmp_path / "venv"
    subprocess.run([DEBIAN_PYTHON, "-m", "venv", "--without-pip", str(venv)], check=True)
    mark = tmp_path / "mark"
    (venv / "lib" / "python3.11" / "site-packages" / "mark.pth").write_text(
        "import os; open(os.environ['ROV_MARK'], 'a').write(os.readlink('/proc/self/exe') + "
        "chr(10))\n")
    loop = ClosedLoop(regulator_fmu, plant_fmu, tmp_path)
    proc = _host(host_binary, loop, tmp_path / "c.csv", ROV_FMU_PYTHON=str(venv / "bin" / "python3"),
                 ROV_MARK=str(mark))
    assert proc.returncode == 0, proc.stderr
    assert str(host_binary) in mark.read_text().splitlines()


def test_no_python_anywhere_is_one_clear_error(host_binary, regulator_fmu, plant_fmu, tmp_path):
    loop = ClosedLoop(regulator_fmu, plant_fmu, tmp_path)
    proc = _host(host_binary, loop, tmp_path / "c.csv",
                 lambda c: elsewhere(c, blank=(DEBIAN_LIBPYTHON,)))
    assert proc.returncode == 4  # the host's "fmi2Instantiate failed"
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("[regulator")]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("[regulator 3 logStatusError] fmi2Instantiate: no Python to run "
                               "this FMU")
    for place in (f"the build interpreter: {sys.base_prefix}/lib/libpython3.11.so.1.0: cannot "
                  "open shared object file", "/lib/x86_64-linux-gnu/libpython3.11.so.1.0: file "
                  "too short",
                  *(f"libpython{a}.{b}.so.1.0: cannot open" for a, b in PYTHON_VERSIONS
                    if (a, b) != (3, 11))):
        assert place in lines[0]
    assert "set ROV_FMU_PYTHON to a Python executable or libpython" in lines[0]
    assert "Traceback" not in proc.stderr and "Fatal" not in proc.stderr


def test_a_python_too_old_for_the_slave_is_one_clear_error(host_binary, regulator_fmu,
                                                           plant_fmu, tmp_path):
    """CPython 3.9 starts, but the slave needs 3.10 (abc.update_abstractmethods): the
    shim's own import of the slave reports it instead of pythonfmu's fmi2Fatal."""
    lib = _libpython((3, 9))
    loop = ClosedLoop(regulator_fmu, plant_fmu, tmp_path)
    proc = _host(host_binary, loop, tmp_path / "c.csv", ROV_FMU_PYTHON=lib)
    assert proc.returncode == 4
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("[regulator")]
    assert len(lines) == 1, proc.stderr
    assert re.match(rf"\[regulator 3 logStatusError\] fmi2Instantiate: this FMU cannot run on "
                    rf"Python 3\.9\.\d+ from {lib} \(ROV_FMU_PYTHON={lib}, home .*\): importing "
                    r"its slave slave_regulator_[0-9a-f]{16} failed with AttributeError: module "
                    r"'abc' has no attribute 'update_abstractmethods'\. sys\.path was \[",
                    lines[0]), lines[0]
    assert "ROV_FMU_PYTHON to a Python executable or libpython that has it" in lines[0]
    assert "Fatal" not in proc.stderr


_INSTANTIATE = """
import json, sys
sys.path.insert(0, sys.argv[2])
from fmpy_driver import open_slave
messages = []
try:
    with open_slave(sys.argv[1], messages=messages):
        pass
except Exception as exc:
    messages.append(str(exc))
print(json.dumps(messages))
"""


def test_pythonfmus_own_messages_reach_the_host_with_a_category(regulator_fmu, tmp_path):
    """A slave module that imports but holds no Fmi2Slave: pythonfmu's binary fails its
    class lookup fatally and logs with an empty category, which the shim replaces (some
    C++ hosts crash on a NULL one; categories are what hosts filter on). In a process of
    its own: that failure path of pythonfmu's binary releases a reference it does not own
    (the module's dict), which corrupts the interpreter that ran it."""
    broken = fmu_variant(regulator_fmu, tmp_path / "noclass.fmu",
                         drop=["resources/slavemodule.txt"],
                         add={"resources/slavemodule.txt": b"no_slave_here",
                              "resources/no_slave_here.py": b"x = 1\n"})
    out = subprocess.run([sys.executable, "-c", _INSTANTIATE, str(broken),
                          str(Path(__file__).parent)], capture_output=True, text=True, timeout=hang_guard(6))
    *messages, raised = json.loads(out.stdout)
    assert "Failed to instantiate" in raised
    assert [(status, category) for _, status, category, _ in messages] == [(4, "logStatusFatal")]
    assert messages[0][3].startswith("Fatal py exception encountered: [ctor] findClass")


def test_a_c_host_without_scipy_refuses_a_heavy_tether_clearly(host_binary, regulator_fmu,
                                                                plant_fmu, tmp_path):
    """Debian's Python without its scipy: the default plant (w_c = 0) needs none and runs;
    a heavy tether fails fmi2ExitInitializationMode with one fmi2Error message. (Not
    fmi2Instantiate: whether scipy is needed is known only once w_c is set.)"""
    loop = ClosedLoop(regulator_fmu, plant_fmu, tmp_path)

    def no_scipy(cmd):
        return elsewhere(cmd, hide=(*BUILD_PYTHON, "/usr/lib/python3/dist-packages/scipy"))

    assert _host(host_binary, loop, tmp_path / "c.csv", no_scipy,
                 ROV_LFM_CACHE_DIR="").returncode == 0
    proc = _host(host_binary, loop, tmp_path / "c.csv", no_scipy, ROV_LFM_CACHE_DIR="",
                 COSIM_HOST_SET_plant=loop.set_plant(w_c=2.0))
    assert proc.returncode == 4 and "initialization of RovPlant failed" in proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("[plant 3")]
    assert len(errors) == 1, proc.stderr
    assert re.match(r"\[plant 3 logStatusError\] " + _no_scipy(r"3\.11")
                    + "/usr: install the package for it", errors[0]), errors[0]
    assert "Traceback" not in proc.stderr and "Fatal" not in proc.stderr


def test_a_bad_rov_fmu_python_is_refused_not_replaced(host_binary, regulator_fmu, plant_fmu,
                                                      tmp_path):
    """An explicit choice that does not work is an error, not a silent fallback."""
    loop = ClosedLoop(regulator_fmu, plant_fmu, tmp_path)
    for value, why in ((str(tmp_path / "python9"), "not a Python executable that runs"),
                       (str(tmp_path / "libpython3.11.so.1.0"), "cannot open shared object")):
        proc = _host(host_binary, loop, tmp_path / "c.csv", ROV_FMU_PYTHON=value)
        assert proc.returncode == 4
        assert f"looked at: ROV_FMU_PYTHON={value}" in proc.stderr and why in proc.stderr
        assert "the build interpreter" not in proc.stderr


# -- fmpy in Debian's python3 ------------------------------------------------------------

_MASTER = """
import json, sys
from cosim.config import RunConfig
from cosim.master import run_cosimulation
from task.signals import Task
cfg = RunConfig(task=Task.paper("step"), duration=2.0, plant_parameters=json.loads(sys.argv[3]))
r = run_cosimulation(sys.argv[1], sys.argv[2], cfg, progress=False)
print(json.dumps({"sys": [sys.version, sys.base_prefix], "y": list(r["y"]), "u": list(r["u"])}))
"""


def _debian_master(debian_fmpy, regulator_fmu, plant_fmu, plant_parameters, hide=()):
    # No tether cache: a table there may come from the build venv's scipy.
    cmd = elsewhere([*environment(PYTHONPATH=f"{debian_fmpy}:{ROOT}", ROV_LFM_CACHE_DIR=""),
                     DEBIAN_PYTHON, "-c",
                     _MASTER, str(regulator_fmu), str(plant_fmu), json.dumps(plant_parameters)],
                    hide=(*BUILD_PYTHON, *hide))
    return subprocess.run(cmd, capture_output=True, text=True, timeout=hang_guard(15))


@pytest.mark.parametrize("w_c", [0.0, 2.0], ids=["default", "heavy-tether"])
def test_fmpy_in_debians_python3_runs_the_fmus(debian_fmpy, regulator_fmu, plant_fmu, w_c):
    """The whole master, fmpy and the FMUs on Debian's python3 3.11.2 (numpy 1.24,
    scipy 1.10) without the build's Python: the same numbers as the build venv's. A
    heavy tether's table comes from scipy's shooting (converged to 1e-10 relative, see
    plant/tether.py): another scipy's differs in the last digits."""
    proc = _debian_master(debian_fmpy, regulator_fmu, plant_fmu, {"w_c": w_c})
    assert proc.returncode == 0, proc.stderr
    there = json.loads(proc.stdout)
    assert there["sys"][0].startswith("3.11.") and there["sys"][1] == "/usr"
    ours = run_cosimulation(regulator_fmu, plant_fmu,
                            RunConfig(task=Task.paper("step"), duration=2.0,
                                      plant_parameters={"w_c": w_c}), progress=False)
    if w_c == 0.0:
        assert there["y"] == list(ours["y"]) and there["u"] == list(ours["u"])
    else:
        gap = np.max(np.abs(np.array(there["y"]) - ours["y"]))
        print(f"heavy tether, Debian's scipy against the venv's: max |dy| = {gap:.3g} m")
        assert gap <= 1e-12  # issue 12's bound; measured 3.9e-13 m (scipy 1.10 vs 1.16)


def test_without_scipy_a_heavy_tether_is_one_clear_error(debian_fmpy, regulator_fmu, plant_fmu):
    scipy_dir = "/usr/lib/python3/dist-packages/scipy"
    proc = _debian_master(debian_fmpy, regulator_fmu, plant_fmu, {"w_c": 2.0}, hide=(scipy_dir,))
    assert proc.returncode != 0
    assert re.search(_no_scipy(r"3\.11") + "/usr: install the package for it",
                     proc.stdout + proc.stderr), proc.stdout + proc.stderr
    assert "FATAL" not in proc.stdout + proc.stderr


# -- two builds in one process ---------------------------------------------------------

@pytest.fixture(scope="module")
def other_regulator(other_fmus) -> Path:
    """Regulator.fmu built from another source tree (conftest.py's other_fmus)."""
    return other_fmus / "Regulator.fmu"


_REPLAY = """
import json, sys
sys.path.insert(0, sys.argv[2])
from fmpy_driver import fmu_variant, open_slave
inputs = json.load(sys.stdin)
with open_slave(sys.argv[1]) as (s, vr):
    out = []
    for k, (y_g, y) in enumerate(inputs):
        s.setReal([vr["y_g"], vr["y"]], [y_g, y])
        out.append(s.getReal([vr["u"], vr["u_hat"]]))
        s.doStep(k * 1e-3, 1e-3)
print(json.dumps(out))
"""


def _alone(fmu: Path, inputs: list[list[float]]) -> list[list[float]]:
    """The regulator's (u, u_hat) for the inputs (y_g, y) (m) of successive 1 ms periods,
    driven through fmpy in a process of its own."""
    out = subprocess.run([sys.executable, "-c", _REPLAY, str(fmu), str(Path(__file__).parent)],
                         input=json.dumps(inputs), capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def test_two_builds_of_one_fmu_in_one_fmpy_process_each_run_their_own_code(
        regulator_fmu, other_regulator):
    """Before the private packages, the second build ran the first's modules (both
    bundled 'regulator'): it gave the first one's outputs, as if k were 24.8 1/m."""
    inputs = [[-10.0, -9.0 - 1e-3 * k] for k in range(300)]
    alone = _alone(regulator_fmu, inputs), _alone(other_regulator, inputs)
    assert alone[0][-1][1] == pytest.approx(24.8 / 20.0 * alone[1][-1][1])  # u_hat = k e
    together: tuple[list, list] = ([], [])
    with open_slave(regulator_fmu, "a") as (a, vr), open_slave(other_regulator, "b") as (b, _):
        for k, (y_g, y) in enumerate(inputs):
            for slave, out in zip((a, b), together, strict=True):
                slave.setReal([vr["y_g"], vr["y"]], [y_g, y])
                out.append(slave.getReal([vr["u"], vr["u_hat"]]))
            for slave in (a, b):
                slave.doStep(k * 1e-3, 1e-3)
    assert together == alone


def test_two_builds_of_one_fmu_in_one_c_process_each_run_their_own_code(
        host_binary, regulator_fmu, other_regulator, plant_fmu, tmp_path):
    """The C host runs the closed loop on the first build and feeds the second the same
    inputs: the second's u is what that build alone gives for them."""
    loop = ClosedLoop(regulator_fmu, plant_fmu, tmp_path)
    other = loop.extract_another(other_regulator, tmp_path / "other")
    both = tmp_path / "both.csv"
    proc = subprocess.run([*environment(), str(host_binary),
                           *loop.args(10.0, both, regulator2=other)],
                          capture_output=True, text=True, timeout=hang_guard(15))
    assert proc.returncode == 0, proc.stderr
    c = read_csv(both)
    y_g = -10.0 + 2.5 * np.sign(np.sin(2 * np.pi * 0.02 * c["time"]))  # the host's task
    own = _alone(other_regulator, np.column_stack([y_g, c["y"]]).tolist())
    assert [u for u, _ in own] == c["u2"].tolist()
    assert np.max(np.abs(c["u"] - c["u2"])) > 0.01  # the two laws do differ on this loop
