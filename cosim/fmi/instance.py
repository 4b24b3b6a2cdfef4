"""One FMU instance in the master: safe extraction, look-ups by name, raw FMI calls.

Every value reference is looked up by name in the model description; the hot path
calls the ctypes function pointers of the FMU binary directly with preallocated arrays
(fmpy's ``FMU2Slave`` methods build new arrays and lists on every call).
"""

from __future__ import annotations

import shutil
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

from fmpy import calloc, free, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

__all__ = ["FmuError", "FmuInstance", "InterfaceError", "Port", "extract_safely"]

_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}


class FmuError(RuntimeError):
    """An FMU could not be loaded or an FMI call failed (message includes the FMU's log)."""


class InterfaceError(FmuError):
    """An FMU lacks a variable the master wires, or has it with the wrong type or causality."""


@dataclass(frozen=True)
class Port:
    """A variable the master needs: name, FMI type and causality."""

    name: str
    type: str  # "Real" or "Boolean"
    causality: str  # "input" or "output"
    required: bool = True


def extract_safely(path: Path, dest: Path) -> None:
    """Unzip ``path`` into ``dest``, refusing members that would land outside it."""
    dest = dest.resolve()
    try:
        with zipfile.ZipFile(path) as z:
            for info in z.infolist():
                target = (dest / info.filename).resolve()
                if target != dest and dest not in target.parents:
                    raise FmuError(f"{path}: archive member {info.filename!r} escapes the "
                                   "extraction folder; refusing to extract")
            z.extractall(dest)
    except zipfile.BadZipFile as exc:
        raise FmuError(f"{path}: not an FMU (not a zip archive: {exc})") from None


class FmuInstance:
    """A loaded, instantiated co-simulation FMU.

    Use as a context manager: on exit it terminates (if initialized), frees the instance
    and removes the extraction folder, also after an error.
    """

    def __init__(self, path: Path, instance_name: str) -> None:
        self.path = Path(path)
        self.name = instance_name
        self.log: list[str] = []
        self._slave: FMU2Slave | None = None
        self._initialized = False
        if not self.path.is_file():
            raise FmuError(f"FMU file {self.path} does not exist")
        self._dir = Path(tempfile.mkdtemp(prefix=f"cosim_{instance_name}_"))
        try:
            extract_safely(self.path, self._dir)
            try:
                self.md = read_model_description(str(self._dir / "modelDescription.xml"))
            except Exception as exc:  # fmpy raises plain Exceptions on bad XML
                raise FmuError(f"{self.path}: invalid modelDescription.xml: {exc}") from None
            if self.md.coSimulation is None:
                raise FmuError(f"{self.path}: not a co-simulation FMU")
            self.variables = {v.name: v for v in self.md.modelVariables}
        except BaseException:
            shutil.rmtree(self._dir, ignore_errors=True)
            raise

    # -- set-up ---------------------------------------------------------------------------
    def check_ports(self, ports: list[Port]) -> list[str]:
        """Raise :class:`InterfaceError` unless every required port exists as declared.

        Returns the names of the optional ports that are present.
        """
        present, problems = [], []
        for p in ports:
            v = self.variables.get(p.name)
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
            raise InterfaceError(f"{self.path} ({self.name}): " + "; ".join(problems))
        return present

    def parameters(self) -> dict[str, object]:
        """Name -> model variable of every settable parameter."""
        return {n: v for n, v in self.variables.items() if v.causality == "parameter"}

    def vr(self, name: str) -> int:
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
        slave = FMU2Slave(
            guid=self.md.guid, unzipDirectory=str(self._dir),
            modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name,
        )
        self._slave = slave
        self._call(lambda: slave.instantiate(callbacks=self._callbacks, loggingOn=False),
                   "fmi2Instantiate")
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
        self.raw = slave._functions
        self.component = slave.component

    def _on_log(self, env, instance, status, category, message) -> None:
        text = message.decode("utf-8", "replace").replace("%%", "%") if message else ""
        self.log.append(f"[{_STATUS.get(status, status)}] {text}")

    def _call(self, fn, what: str) -> None:
        try:
            fn()
        except Exception as exc:
            raise FmuError(self.failure(what, str(exc))) from None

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
        slave, self._slave = self._slave, None
        try:
            if slave is not None:
                if getattr(slave, "component", None) is None:
                    slave.freeLibrary()
                else:
                    if self._initialized:
                        try:
                            slave.terminate()
                        except Exception:
                            pass
                    slave.freeInstance()
        finally:
            shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self) -> FmuInstance:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
