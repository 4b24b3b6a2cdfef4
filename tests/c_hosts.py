"""The test C hosts (tests/c_host/cosim_host.c, FMI 2.0; tests/c_host/fmi3_host.c, FMI 3.0)
and the way the tests run them: with an empty environment, optionally on a machine that
lacks the build's Python."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import fmpy
import numpy as np
from fmpy import extract, read_model_description

SOURCE = Path(__file__).parent / "c_host" / "cosim_host.c"
SOURCE3 = Path(__file__).parent / "c_host" / "fmi3_host.c"
#: Debian's python3 (3.11.2 with its numpy, scipy, lxml, attrs and msgpack: .ci/run
#: installs them), the Python of "another machine".
DEBIAN_PYTHON = "/usr/bin/python3"


def compile_host(dest: Path, link: tuple[str, ...] = (), source: Path = SOURCE) -> Path:
    """Compile the host ``source`` into ``dest`` (a folder), linked with the libraries
    ``link`` too (paths) if given; returns the executable."""
    cc = shutil.which("gcc") or shutil.which("cc")
    assert cc is not None, "gcc is needed for the C host tests (.ci/run installs it)"
    exe = dest / source.stem
    include = Path(fmpy.__file__).parent / "c-code"
    extra = ["-Wl,--no-as-needed", *link] if link else []
    subprocess.run([cc, "-O2", "-Wall", f"-I{include}", "-o", str(exe), str(source), *extra,
                    "-ldl", "-lm"], check=True)
    return exe


#: What hides the build: its interpreter (pyenv's 3.11, mode 700 under /root on this
#: machine kind) and the venv the tests run in.
BUILD_PYTHON = tuple(sorted({sys.base_prefix, sys.prefix}))


def elsewhere(cmd: list[str], hide: tuple[str, ...] = BUILD_PYTHON,
              blank: tuple[str, ...] = ()) -> list[str]:
    """``cmd`` as it runs on a machine without the folders ``hide`` (an empty tmpfs
    over each, in a private mount namespace) nor the files ``blank`` (/dev/null over
    each): the build machine's Python and packages, for one child process."""
    mounts = [f"mount -t tmpfs none '{d}'" for d in hide]
    mounts += [f"mount --bind /dev/null '{f}'" for f in blank]
    script = " && ".join([*mounts, *(f"! test -e '{d}/bin'" for d in hide), 'exec "$@"'])
    return ["unshare", "-m", "sh", "-c", script, "sh", *cmd]


def environment(**extra: str) -> list[str]:
    """``env -i`` with a PATH, the tests' tether cache and ``extra``: a host's clean slate."""
    keep = {"PATH": "/usr/bin:/bin", "ROV_LFM_CACHE_DIR": os.environ["ROV_LFM_CACHE_DIR"]}
    return ["env", "-i", *(f"{k}={v}" for k, v in {**keep, **extra}.items())]


class ClosedLoop:
    """The host's closed loop on a regulator and a plant FMU, extracted once.

    Parameters
    ----------
    regulator, plant : Path
        The FMUs (the host's step task, eq. 22, phi = 0).
    folder : Path
        Where to extract them (a test's temporary folder).
    """

    def __init__(self, regulator: Path, plant: Path, folder: Path):
        self.md = read_model_description(str(regulator)), read_model_description(str(plant))
        self.dirs = (extract(str(regulator), str(folder / "regulator")),
                     extract(str(plant), str(folder / "plant")))

    def extract_another(self, regulator: Path, folder: Path) -> str:
        """Extract a second build of the regulator (same value references), for REG2_DIR."""
        md = read_model_description(str(regulator))
        assert ({v.name: v.valueReference for v in md.modelVariables}
                == {v.name: v.valueReference for v in self.md[0].modelVariables})
        return extract(str(regulator), str(folder))

    def set_plant(self, **values: float) -> str:
        """``COSIM_HOST_SET_plant`` for the plant parameters ``values``, by name."""
        pv = {v.name: v.valueReference for v in self.md[1].modelVariables}
        return ",".join(f"{pv[name]}={value!r}" for name, value in values.items())

    def args(self, duration: float, out: Path, runs: int = 1, regulator2: str | None = None,
             ) -> list[str]:
        rv = {v.name: v.valueReference for v in self.md[0].modelVariables}
        pv = {v.name: v.valueReference for v in self.md[1].modelVariables}
        args = [self.dirs[0], self.md[0].coSimulation.modelIdentifier, self.dirs[1],
                self.md[1].coSimulation.modelIdentifier, str(rv["y_g"]), str(rv["y"]),
                str(rv["u"]), str(pv["u"]), str(pv["y"]), f"{duration:g}", "0.001", str(out)]
        if runs != 1 or regulator2 is not None:
            args.append(str(runs))
        if regulator2 is not None:
            args.append(regulator2)
        return args


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """The host's CSV as columns."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {name: data[name] for name in data.dtype.names}
