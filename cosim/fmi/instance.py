"""One FMU instance in the master: safe extraction, look-ups by name, raw FMI calls.

Every value reference is looked up by name in the model description; the hot path
calls the ctypes function pointers of the FMU binary directly with preallocated arrays
(fmpy's ``FMU2Slave`` methods build new arrays and lists on every call).
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from fmpy import calloc, free, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.model_description import ModelDescription

from cosim import stopping
from cosim.errors import ConfigError, FmuError, InterfaceError

__all__ = [
    "MAX_FMU_MB",
    "MAX_FMU_MEMBERS",
    "TEMP_PREFIX",
    "FmuError",
    "FmuInstance",
    "InstancePool",
    "InterfaceError",
    "Port",
    "RawCalls",
    "check_archive",
    "check_ports",
    "describe",
    "extract_safely",
    "fmu_caps",
    "own_folders",
    "remove_own_folders",
    "remove_stale_folders",
]

_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}
_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Port:
    """A variable the master needs: name, FMI type and causality."""

    name: str
    type: str  # "Real" or "Boolean"
    causality: str  # "input" or "output"
    required: bool = True

    @classmethod
    def of(cls, signal, required: bool = True) -> Port:
        """The port of a declared :class:`paramspec.Signal`."""
        return cls(signal.name, signal.type, signal.causality, required)


class RawCalls(NamedTuple):
    """The FMI functions a hot loop calls, as the binary's ctypes function pointers
    (fmpy's pinned ``FMU2Slave._functions``), and the component they take first.

    Each returns the fmi2Status as an int: compare it with ``fmpy.fmi2.fmi2Warning``.
    """

    set_real: Any
    get_real: Any
    get_boolean: Any
    do_step: Any
    component: Any


#: Caps on what one FMU may unpack (MB, member count); ours are well under 1 MB. The
#: environment variables ``ROV_COSIM_MAX_FMU_MB`` and ``ROV_COSIM_MAX_FMU_MEMBERS`` change
#: them, within these ranges (read when an FMU is checked, so that a bad value is an
#: error naming it, not a failed import).
MAX_FMU_MB = ("ROV_COSIM_MAX_FMU_MB", 256.0, 65536.0)
MAX_FMU_MEMBERS = ("ROV_COSIM_MAX_FMU_MEMBERS", 10000, 10_000_000)


def fmu_caps() -> tuple[int, int]:
    """The caps in force: bytes and members. Raises :class:`ConfigError` naming the
    environment variable whose value is not a number in its range."""
    name, default, most = MAX_FMU_MB
    text = os.environ.get(name, "").strip()
    try:
        mb = float(text) if text else default
    except ValueError:
        mb = math.nan
    if not 0.0 < mb <= most:  # NaN and inf fail too
        raise ConfigError(f"environment variable {name}={text!r} is invalid: valid is a number "
                          f"of megabytes in (0, {most:g}]")
    name, default, most = MAX_FMU_MEMBERS
    text = os.environ.get(name, "").strip()
    members = int(text) if text.isdigit() else (default if not text else 0)
    if not 1 <= members <= most:
        raise ConfigError(f"environment variable {name}={text!r} is invalid: valid is a whole "
                          f"number in [1, {most}]")
    return int(mb * 2**20), members
TEMP_PREFIX = "cosim_"  # temporary folders: cosim_<pid>_<what>_..., see remove_stale_folders
_PLATFORM = "linux64"  # the only platform our FMUs and this master are built for


def _check_file(path: Path) -> None:
    if path.is_dir():
        raise FmuError(f"{path} is a directory, not an FMU file")
    if not path.exists():
        raise FmuError(f"FMU file {path} does not exist")
    if not path.is_file():
        raise FmuError(f"{path} is not a regular file (an FMU is a zip archive)")


def _checked_members(path: Path, z: zipfile.ZipFile, dest: Path | None) -> list[zipfile.ZipInfo]:
    infos = z.infolist()
    total = sum(i.file_size for i in infos)
    max_bytes, max_members = fmu_caps()
    if len(infos) > max_members or total > max_bytes:
        raise FmuError(f"{path}: the archive unpacks to {total / 2**20:.1f} MB in {len(infos)} "
                       f"members; refusing more than {max_bytes / 2**20:g} MB or "
                       f"{max_members} members ({MAX_FMU_MB[0]}, {MAX_FMU_MEMBERS[0]} "
                       "raise the caps)")
    root = (dest or Path("/nonexistent-root")).resolve()
    for info in infos:
        target = (root / info.filename).resolve()
        if target != root and root not in target.parents:
            raise FmuError(f"{path}: archive member {info.filename!r} escapes the "
                           "extraction folder; refusing to extract")
    return infos


def check_archive(path: Path) -> None:
    """The checks every FMU passes before anything reads or unpacks it: a regular file, a
    zip archive within the size caps, no member that would land outside its folder.
    Raises :class:`FmuError` saying which fails."""
    path = Path(path)
    _check_file(path)
    try:
        with zipfile.ZipFile(path) as z:
            _checked_members(path, z, None)
    except zipfile.BadZipFile as exc:
        raise FmuError(f"{path}: not an FMU (not a zip archive: {exc})") from None
    except OSError as exc:
        raise FmuError(f"{path}: cannot be read: {exc.strerror or exc}") from None


def describe(path: Path) -> ModelDescription:
    """The model description of the co-simulation FMU at ``path``, read without extracting.

    Raises :class:`FmuError` for a missing file, a directory, a file that is not a zip,
    an archive beyond the size caps or with members escaping its folder, a malformed
    ``modelDescription.xml``, or an FMU without co-simulation.
    """
    path = Path(path)
    _check_file(path)
    try:
        with zipfile.ZipFile(path) as z:
            _checked_members(path, z, None)
            names = set(z.namelist())
            if "modelDescription.xml" not in names:
                raise FmuError(f"{path}: not an FMU (no modelDescription.xml)")
    except zipfile.BadZipFile as exc:
        raise FmuError(f"{path}: not an FMU (not a zip archive: {exc})") from None
    except OSError as exc:
        raise FmuError(f"{path}: cannot be read: {exc.strerror or exc}") from None
    try:
        md = read_model_description(str(path))
    except Exception as exc:  # fmpy raises plain Exceptions on bad XML
        raise FmuError(f"{path}: invalid modelDescription.xml: {exc}") from None
    if md.coSimulation is None:
        raise FmuError(f"{path}: not a co-simulation FMU")
    binary = f"binaries/{_PLATFORM}/{md.coSimulation.modelIdentifier}.so"
    if binary not in names:
        raise FmuError(f"{path}: has no binary for this platform ({binary})")
    return md


def extract_safely(path: Path, dest: Path) -> None:
    """Unzip ``path`` into ``dest`` after checking its size and that no member would land
    outside ``dest``; nothing is extracted when a check fails."""
    dest = dest.resolve()
    try:
        with zipfile.ZipFile(path) as z:
            _checked_members(path, z, dest)
            z.extractall(dest)
    except zipfile.BadZipFile as exc:
        raise FmuError(f"{path}: not an FMU (not a zip archive: {exc})") from None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process
    return True


def own_folders(tmp: Path | None = None) -> set[Path]:
    """This process's temporary folders (``cosim_<pid>_*``)."""
    tmp = Path(tmp or tempfile.gettempdir())
    return {d for d in tmp.glob(f"{TEMP_PREFIX}{os.getpid()}_*")
            if d.is_dir() and not d.is_symlink()}


def remove_own_folders(keep: set[Path] = frozenset(), tmp: Path | None = None) -> None:
    """Remove this process's temporary folders but those in ``keep`` (what was there
    before the command, e.g. in a process that embeds it): a command's last act, for a
    folder a stop signal orphaned between its creation and the code that would have
    removed it."""
    for d in own_folders(tmp) - set(keep):
        shutil.rmtree(d, ignore_errors=True)


def remove_stale_folders(tmp: Path | None = None) -> list[Path]:
    """Remove this user's extraction folders whose owning process is gone (a run killed
    by SIGKILL leaves its folder behind); returns what was removed."""
    tmp = Path(tmp or tempfile.gettempdir())
    removed = []
    for d in tmp.glob(f"{TEMP_PREFIX}*"):
        parts = d.name.split("_")
        if len(parts) < 3 or not parts[1].isdigit():
            continue
        try:
            if not d.is_dir() or d.is_symlink() or d.stat().st_uid != os.getuid():
                continue
        except OSError:
            continue
        if not _pid_alive(int(parts[1])):
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    return removed


def _forget_folder(folder: Path) -> None:
    """Drop what the FMU's Python left in this process for its removed extraction
    ``folder``: pythonfmu's binary puts the resources folder on ``sys.path`` at every
    instantiation and never takes it off, and the import system caches a finder for it;
    kept, both grow by a run's entries at every run (and every import scans the path)."""
    root = str(folder)

    def inside(entry: object) -> bool:
        return isinstance(entry, str) and (entry == root or entry.startswith(root + os.sep))

    sys.path[:] = [entry for entry in sys.path if not inside(entry)]
    for entry in [e for e in sys.path_importer_cache if inside(e)]:
        sys.path_importer_cache.pop(entry, None)


def check_ports(variables: dict, ports: list[Port], where: str) -> list[str]:
    """Raise :class:`InterfaceError` (naming ``where``) unless every required port is in
    ``variables`` (name -> model variable) as declared; returns the optional ones present."""
    present, problems = [], []
    for p in ports:
        v = variables.get(p.name)
        if v is None:
            if p.required:
                problems.append(f"missing {p.type} {p.causality} {p.name!r}")
            continue
        if v.type != p.type or v.causality != p.causality:
            problems.append(f"{p.name!r} is {v.type} {v.causality}, expected {p.type} "
                            f"{p.causality}")
            continue
        present.append(p.name)
    if problems:
        raise InterfaceError(f"{where}: " + "; ".join(problems))
    return present


class FmuInstance:
    """A loaded, instantiated co-simulation FMU.

    Use as a context manager: on exit it terminates (if initialized), frees the instance
    and removes the extraction folder, also after an error. ``md`` is the model
    description if :func:`describe` already read it (the master checks a run first).
    """

    def __init__(self, path: Path, instance_name: str,
                 md: ModelDescription | None = None) -> None:
        self.path = Path(path)
        self.name = instance_name
        self.log: list[str] = []
        self.pool_key: tuple[str, str, str] | None = None
        self._slave: FMU2Slave | None = None
        self._initialized = False
        self.md = md if md is not None else describe(self.path)  # md: already checked
        self.variables = {v.name: v for v in self.md.modelVariables}
        remove_stale_folders()
        # The owner's pid in the name lets a later run remove the folder if this process
        # is killed before it can.
        self._dir = Path(tempfile.mkdtemp(prefix=f"{TEMP_PREFIX}{os.getpid()}_{instance_name}_"))
        try:
            extract_safely(self.path, self._dir)
        except BaseException:
            shutil.rmtree(self._dir, ignore_errors=True)
            raise

    # -- set-up ---------------------------------------------------------------------------
    def check_ports(self, ports: list[Port]) -> list[str]:
        """Raise :class:`InterfaceError` unless every required port exists as declared.

        Returns the names of the optional ports that are present.
        """
        return check_ports(self.variables, ports, f"{self.path} ({self.name})")

    def parameters(self) -> dict[str, object]:
        """Name -> model variable of every settable parameter."""
        return {n: v for n, v in self.variables.items() if v.causality == "parameter"}

    def vr(self, name: str) -> int:
        """Value reference of the variable ``name``."""
        return self.variables[name].valueReference

    def instantiate(self, start_time: float, parameters: dict[str, float | bool | int]) -> None:
        """Instantiate, set ``parameters`` and initialize at ``start_time`` (s)."""
        # The FMU allocates its component through these callbacks: they must be libc's.
        # No fmpy logger proxy: it keeps one process-wide pointer to the last Python
        # logger given to it, which dangles once this instance is gone. Our FMUs pass
        # messages already formatted ('%' doubled); others' printf arguments are lost.
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._on_log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            slave = FMU2Slave(
                guid=self.md.guid, unzipDirectory=str(self._dir),
                modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name,
            )
        except Exception as exc:  # fmpy raises plain Exceptions when the binary will not load
            raise FmuError(f"{self.path}: its binary cannot be loaded: {exc}") from None
        self._slave = slave
        self._call(lambda: slave.instantiate(callbacks=self._callbacks, loggingOn=False),
                   "fmi2Instantiate")
        self._initialize(start_time, parameters)

    def reinitialize(self, start_time: float, parameters: dict[str, float | bool | int]) -> None:
        """Terminate, ``fmi2Reset`` and initialize again: a new run in the same instance,
        without extracting or loading anything (a campaign worker's runs)."""
        slave = self._slave
        if self._initialized:
            self._initialized = False
            self._call(slave.terminate, "fmi2Terminate")
        self.log.clear()
        self._call(slave.reset, "fmi2Reset")
        self._initialize(start_time, parameters)

    def _initialize(self, start_time: float, parameters: dict[str, float | bool | int]) -> None:
        slave = self._slave
        self._call(lambda: slave.setupExperiment(startTime=start_time), "fmi2SetupExperiment")
        self._call(slave.enterInitializationMode, "fmi2EnterInitializationMode")
        reals = {n: float(v) for n, v in parameters.items() if self.variables[n].type == "Real"}
        if reals:
            self._call(lambda: slave.setReal([self.vr(n) for n in reals], list(reals.values())),
                       "fmi2SetReal")
        others = {n: v for n, v in parameters.items() if n not in reals}
        for n, v in others.items():
            t = self.variables[n].type
            if t == "Boolean":
                self._call(lambda n=n, v=v: slave.setBoolean([self.vr(n)], [bool(v)]), "fmi2SetBoolean")
            elif t in ("Integer", "Enumeration"):
                self._call(lambda n=n, v=v: slave.setInteger([self.vr(n)], [int(v)]), "fmi2SetInteger")
            else:
                self._call(lambda n=n, v=v: slave.setString([self.vr(n)], [str(v)]), "fmi2SetString")
        self._call(slave.exitInitializationMode, "fmi2ExitInitializationMode")
        self._initialized = True
        f = slave._functions
        self.raw = RawCalls(f["fmi2SetReal"], f["fmi2GetReal"], f["fmi2GetBoolean"],
                            f["fmi2DoStep"], slave.component)

    def _on_log(self, env, instance, status, category, message) -> None:
        text = message.decode("utf-8", "replace").replace("%%", "%") if message else ""
        self.log.append(f"[{_STATUS.get(status, status)}] {text}")

    def _call(self, fn, what: str) -> None:
        try:
            # A stop signal raised inside the FMU's Python code (its slave's import, say)
            # comes back as this call's failure: it is the interruption.
            with stopping.interruption_of(Exception):
                fn()
        except Exception as exc:
            # fmpy's text repeats the function's name: keep only what it adds.
            detail = str(exc).removeprefix(f"{what} failed with ").removeprefix(what).strip(" :")
            raise FmuError(self.failure(what, detail)) from None

    def failure(self, what: str, detail: str = "") -> str:
        """Message for a failed call, with the FMU's last log lines."""
        tail = " | ".join(self.log[-3:])
        msg = f"{self.name} ({self.path.name}): {what} failed"
        if detail:
            msg += f": {detail}"
        if tail:
            msg += f"; FMU log: {tail}"
        return msg

    # -- tear-down ------------------------------------------------------------------------
    def close(self) -> None:
        """Terminate (if initialized), free the instance, remove the extraction folder.

        A failed ``fmi2Terminate`` does not stop the rest: it is added to :attr:`log`
        and logged as a warning, unless a stop signal came (the run's own outcome is
        already decided).
        """
        slave, self._slave = self._slave, None
        try:
            if slave is not None:
                if getattr(slave, "component", None) is None:
                    slave.freeLibrary()
                else:
                    if self._initialized:
                        try:
                            slave.terminate()
                        except Exception as exc:  # fmpy raises plain Exceptions
                            self.log.append(f"[Error] fmi2Terminate failed: {exc}")
                            # After a stop signal (which may have landed in the FMU's
                            # Python) the interruption is the one thing to say.
                            if stopping.received() is None:
                                _log.warning("%s (%s): fmi2Terminate failed: %s", self.name,
                                             self.path.name, exc)
                    slave.freeInstance()
        finally:
            shutil.rmtree(self._dir, ignore_errors=True)
            _forget_folder(self._dir)

    def __enter__(self) -> FmuInstance:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class InstancePool:
    """Instantiated FMUs kept between the runs of one process (a campaign's worker).

    :meth:`acquire` gives an instance of the FMU at ``path`` initialized with
    ``parameters``: one kept from an earlier run, reset with ``fmi2Reset`` (nothing
    extracted or loaded again), or a new one. ``parameters`` must then name every
    parameter, so that nothing an earlier run set carries over. :meth:`release` keeps
    an instance whose run went well and closes any other. Use as a context manager;
    on exit every kept instance is closed and its folder removed.
    """

    def __init__(self) -> None:
        self._free: dict[tuple[str, str, str], FmuInstance] = {}
        self.reused = 0  # instances given out again, for the campaign's report

    def acquire(self, path: Path, role: str, md: ModelDescription, start_time: float,
                parameters: dict[str, float | bool | int]) -> FmuInstance:
        """An initialized instance; raises :class:`FmuError` as :meth:`FmuInstance.instantiate`."""
        key = (str(Path(path).resolve()), role, md.guid)
        inst = self._free.pop(key, None)
        try:
            if inst is None:
                inst = FmuInstance(path, role, md)
                inst.pool_key = key
                inst.instantiate(start_time, parameters)
            else:
                inst.reinitialize(start_time, parameters)
                self.reused += 1
        except BaseException:
            if inst is not None:
                inst.close()
            raise
        return inst

    def release(self, inst: FmuInstance, healthy: bool) -> None:
        """Keep ``inst`` for the next run if ``healthy``, else close it."""
        if healthy and inst.pool_key not in self._free:
            self._free[inst.pool_key] = inst
        else:
            inst.close()

    def close(self) -> None:
        """Close every kept instance."""
        while self._free:
            _, inst = self._free.popitem()
            inst.close()

    def __enter__(self) -> InstancePool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
