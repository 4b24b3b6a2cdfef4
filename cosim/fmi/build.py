"""Build the FMUs with pythonfmu and complete their model descriptions.

pythonfmu writes no units, no ``InitialUnknowns``, a fresh GUID and a timestamp on every
build. After ``pythonfmu build`` this step rewrites
``modelDescription.xml`` with a ``UnitDefinitions`` block and a unit on every Real,
bounds where they are known, each output's ``dependencies``, ``InitialUnknowns``, a
``DefaultExperiment``, the version and what the FMU needs to run; it keeps only the
modules the slave imports, puts the C shim in front of pythonfmu's binary, derives the
GUID from the archive's content and writes the archive with fixed timestamps and sorted
entries, so that building twice from the same sources gives byte-identical files.
"""

from __future__ import annotations

import ast
import hashlib
import importlib
import json
import os
import shutil
import site
import subprocess
import sys
import sysconfig
import tempfile
import tomllib
import uuid
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

from cosim import stopping
from cosim.errors import BuildError
from cosim.fmi.archive import is_whole, publish, zip_bytes
from cosim.fmi.instance import TEMP_PREFIX, remove_stale_folders
from paramspec import SlaveSpec, specs

__all__ = [
    "FMI3_NAMES", "FMU_NAMES", "BuildError", "FmuSource", "build_all", "build_fmu", "bundle_name",
    "compile_shim", "fmu_is_current", "source_hash",
]

ROOT = Path(__file__).resolve().parents[2]
SHIM_FOLDER = Path(__file__).resolve().parent / "shim"
#: The shim's source for each FMI version (both include python_host.h and shim_common.h).
SHIM_SOURCES = {2: SHIM_FOLDER / "fmu_shim.c", 3: SHIM_FOLDER / "fmu_shim3.c"}
#: Inside the archive: the build interpreter (version, prefix) and its site-packages
#: folders, which the slave adds only when that interpreter is the one running it.
PYTHON_PATHS_ENTRY = "resources/python_paths.txt"
#: Inside the archive: the hash of the sources it was built from.
SOURCE_HASH_ENTRY = "resources/source_hash.txt"
#: Inside the archive: what the FMU needs to run (Python version, packages).
REQUIREMENTS_ENTRY = "resources/REQUIREMENTS.txt"
#: Inside the archive: the GUID, which the FMU's binary compares with the host's.
GUID_ENTRY = "resources/guid.txt"
_GUID_NAMESPACE = uuid.UUID("6f1c2b9e-3a57-4c4e-9d0e-0b7c1f5e2a10")

#: SI base-unit exponents of every unit the FMUs use (FMI 2.0 BaseUnit attributes).
UNIT_BASES: dict[str, dict[str, int]] = {
    "1": {},
    "m": {"m": 1},
    "m.s": {"m": 1, "s": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "m2": {"m": 2},
    "1/m": {"m": -1},
    "1/s": {"s": -1},
    "1/(m.s)": {"m": -1, "s": -1},
    "s/m": {"m": -1, "s": 1},
    "s": {"s": 1},
    "Hz": {"s": -1},
    "rad": {"rad": 1},
    "kg": {"kg": 1},
    "kg/m3": {"kg": 1, "m": -3},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "V.s/rad": {"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "A": {"A": 1},
    "W": {"kg": 1, "m": 2, "s": -3},
    "J": {"kg": 1, "m": 2, "s": -2},
}


@dataclass(frozen=True)
class FmuSource:
    """Where an FMU's slave script lives and which packages it bundles."""

    name: str
    script: Path
    packages: tuple[Path, ...]
    #: The FMI version: 2 (pythonfmu) or 3 (pythonfmu3).
    fmi: int = 2

    @property
    def module(self) -> str:
        """Importable name of the slave module, e.g. ``regulator.slave_regulator``."""
        rel = self.script.relative_to(ROOT).with_suffix("")
        return ".".join(rel.parts)

    def files(self) -> list[Path]:
        """Every source file the FMU is built from, sorted."""
        # pyproject.toml: the version the model description states.
        out = [Path(__file__).resolve(), SHIM_SOURCES[self.fmi], SHIM_FOLDER / "python_host.h",
               SHIM_FOLDER / "shim_common.h", ROOT / "pyproject.toml"]
        for pkg in self.packages:
            out += [p for p in pkg.rglob("*.py") if "__pycache__" not in p.parts]
        return sorted(set(out))


SOURCES: dict[str, FmuSource] = {
    "Regulator": FmuSource(
        "Regulator", ROOT / "regulator" / "slave_regulator.py",
        (ROOT / "regulator", ROOT / "paramspec"),
    ),
    "PidRegulator": FmuSource(
        "PidRegulator", ROOT / "regulator" / "slave_pid.py",
        (ROOT / "regulator", ROOT / "paramspec"),
    ),
    "InverseDynamics": FmuSource(
        "InverseDynamics", ROOT / "regulator" / "slave_inverse.py",
        (ROOT / "regulator", ROOT / "plant", ROOT / "paramspec"),
    ),
    "RovPlant": FmuSource(
        "RovPlant", ROOT / "plant" / "slave_rovplant.py", (ROOT / "plant", ROOT / "paramspec"),
    ),
    "Task": FmuSource(
        "Task", ROOT / "task" / "slave_task.py", (ROOT / "task", ROOT / "paramspec"),
    ),
    "Regulator3": FmuSource(
        "Regulator3", ROOT / "regulator" / "slave_regulator3.py",
        (ROOT / "regulator", ROOT / "paramspec"), fmi=3,
    ),
}
#: The FMI 2.0 FMUs (the master's, the SSP's).
FMU_NAMES = tuple(n for n, s in SOURCES.items() if s.fmi == 2)
#: The FMI 3.0 FMUs.
FMI3_NAMES = tuple(n for n, s in SOURCES.items() if s.fmi == 3)


def source_hash(src: FmuSource) -> str:
    """SHA-256 over the relative paths and contents of the FMU's sources."""
    h = hashlib.sha256()
    for p in src.files():
        h.update(p.relative_to(ROOT).as_posix().encode())
        h.update(b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def fmu_is_current(path: Path, src: FmuSource) -> bool:
    """Whether ``path`` is a whole archive (every member's CRC checks) built from the
    current sources."""
    if not is_whole(path):
        return False
    try:
        with zipfile.ZipFile(path) as z:
            return z.read(SOURCE_HASH_ENTRY).decode().strip() == source_hash(src)
    except (OSError, KeyError, zipfile.BadZipFile):
        return False


#: The paper's experiment as the master runs it by default: 100 s at the 1 ms control
#: period (s); a regulator's step is its default T_delta.
DEFAULT_EXPERIMENT = {"startTime": 0.0, "stopTime": 100.0, "stepSize": 0.001}


def _version() -> str:
    """The project's version, from the source tree being built."""
    with open(ROOT / "pyproject.toml", "rb") as fh:
        return tomllib.load(fh)["project"]["version"]


def _default_experiment(spec: SlaveSpec) -> ET.Element:
    values = dict(DEFAULT_EXPERIMENT)
    if spec.parameters is not None and "T_delta" in specs(spec.parameters):
        values["stepSize"] = specs(spec.parameters)["T_delta"][1]
    return ET.Element("DefaultExperiment", {k: f"{v:.16g}" for k, v in values.items()})


def _add_units_and_experiment(root: ET.Element, used_units: set[str], spec: SlaveSpec,
                              src: FmuSource) -> None:
    """A ``UnitDefinitions`` block of ``used_units`` after ``CoSimulation`` and a
    ``DefaultExperiment`` before ``ModelVariables``: their places in FMI 2.0 and 3.0 alike
    (CoSimulation, UnitDefinitions, TypeDefinitions, LogCategories, DefaultExperiment, ...,
    ModelVariables)."""
    unknown = used_units - UNIT_BASES.keys()
    if unknown:
        raise BuildError(f"{src.name}: units without a definition: {sorted(unknown)}")
    unit_defs = ET.Element("UnitDefinitions")
    for name in sorted(used_units):
        unit = ET.SubElement(unit_defs, "Unit", name=name)
        ET.SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNIT_BASES[name].items()})
    root.insert(list(root).index(root.find("CoSimulation")) + 1, unit_defs)
    root.insert(list(root).index(root.find("ModelVariables")), _default_experiment(spec))


def _complete_model_description(xml: bytes, src: FmuSource) -> ET.Element:
    spec: SlaveSpec = importlib.import_module(src.module).SLAVE
    units, ranges = spec.units(), spec.ranges()
    root = ET.fromstring(xml)
    root.attrib.pop("generationDateAndTime", None)
    root.set("version", _version())
    # pythonfmu writes "true", but its binary allocates through the host's callbacks.
    root.find("CoSimulation").set("canNotUseMemoryManagementFunctions", "false")
    variables = root.find("ModelVariables")
    used_units: set[str] = set()
    outputs: list[int] = []
    parameters: list[int] = []
    index_of: dict[str, int] = {}
    for index, sv in enumerate(variables.findall("ScalarVariable"), start=1):
        name = sv.get("name")
        index_of[name] = index
        real = sv.find("Real")
        integer = sv.find("Integer")
        if integer is not None and name in ranges:
            lo, hi = ranges[name]
            if lo is not None:
                integer.set("min", str(int(lo)))
            if hi is not None:
                integer.set("max", str(int(hi)))
        if real is not None:
            if name not in units:
                raise BuildError(f"{src.name}: no unit declared for Real variable {name!r}")
            real.set("unit", units[name])
            used_units.add(units[name])
            lo, hi = ranges.get(name, (None, None))
            if lo is not None:
                real.set("min", f"{lo:.16g}")
            if hi is not None:
                real.set("max", f"{hi:.16g}")
        if sv.get("causality") == "output":
            outputs.append(index)
        elif sv.get("causality") == "parameter":
            parameters.append(index)
    _add_units_and_experiment(root, used_units, spec, src)

    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    if outputs:
        outs = ET.SubElement(structure, "Outputs")
        names = {i: n for n, i in index_of.items()}
        for i in outputs:
            deps = [str(index_of[d]) for d in spec.dependencies(names[i])]
            ET.SubElement(outs, "Unknown", index=str(i), dependencies=" ".join(deps),
                          dependenciesKind=" ".join(["dependent"] * len(deps)))
        # During initialization an output depends on the inputs it depends on when
        # stepping (its direct feedthrough) and on the parameters, every one (the slaves
        # compute their initial outputs from the whole parameter set: the plant's
        # equilibrium and tether, the law's gains and limits). Without the attribute FMI
        # 2.0 reads "every input" too, and a master sees an algebraic loop through the
        # plant's y, which does not depend on u (OMSimulator reported one).
        init = ET.SubElement(structure, "InitialUnknowns")
        for i in outputs:
            deps = sorted({index_of[d] for d in spec.dependencies(names[i])} | set(parameters))
            ET.SubElement(init, "Unknown", index=str(i), dependencies=" ".join(map(str, deps)))
    return root


def _complete_model_description3(xml: bytes, src: FmuSource) -> ET.Element:
    """:func:`_complete_model_description` for an FMI 3.0 model description (pythonfmu3's):
    units on every Float64 (the independent ``time`` in s), bounds, each output's
    ``dependencies`` by value reference, ``InitialUnknown``s, a ``DefaultExperiment``."""
    spec: SlaveSpec = importlib.import_module(src.module).SLAVE
    units, ranges = {**spec.units(), "time": "s"}, spec.ranges()
    root = ET.fromstring(xml)
    root.attrib.pop("generationDateAndTime", None)
    root.set("version", _version())
    variables = root.find("ModelVariables")
    used_units: set[str] = set()
    outputs: list[int] = []
    parameters: list[int] = []
    vr_of: dict[str, int] = {}
    for var in variables:
        name, vr = var.get("name"), int(var.get("valueReference"))
        vr_of[name] = vr
        lo, hi = ranges.get(name, (None, None))
        if var.tag == "Float64":
            if name not in units:
                raise BuildError(f"{src.name}: no unit declared for Float64 variable {name!r}")
            var.set("unit", units[name])
            used_units.add(units[name])
            bounds = (None if lo is None else f"{lo:.16g}", None if hi is None else f"{hi:.16g}")
        elif var.tag == "Int32":
            bounds = (None if lo is None else str(int(lo)), None if hi is None else str(int(hi)))
        else:
            bounds = (None, None)
        for attr, value in zip(("min", "max"), bounds, strict=True):
            if value is not None:
                var.set(attr, value)
        if var.get("causality") == "output":
            outputs.append(vr)
        elif var.get("causality") == "parameter":
            parameters.append(vr)
    _add_units_and_experiment(root, used_units, spec, src)
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    names = {vr: n for n, vr in vr_of.items()}
    for vr in outputs:
        deps = [str(vr_of[d]) for d in spec.dependencies(names[vr])]
        ET.SubElement(structure, "Output", valueReference=str(vr), dependencies=" ".join(deps),
                      dependenciesKind=" ".join(["dependent"] * len(deps)))
    # As in FMI 2.0: at initialization an output depends on its inputs and on every
    # parameter.
    for vr in outputs:
        deps = sorted({vr_of[d] for d in spec.dependencies(names[vr])} | set(parameters))
        ET.SubElement(structure, "InitialUnknown", valueReference=str(vr),
                      dependencies=" ".join(map(str, deps)))
    return root


def _libpython() -> Path:
    libdir = Path(sysconfig.get_config_var("LIBDIR") or "")
    name = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY") or ""
    lib = libdir / name
    if not (sysconfig.get_config_var("Py_ENABLE_SHARED") and lib.is_file()):
        raise BuildError(
            f"the build interpreter has no shared libpython ({lib}): C hosts could not run the "
            "FMUs; use a Python built with --enable-shared")
    return lib


#: The CPython versions the FMUs are tested on in a C host (tests/test_portability.py):
#: pythonfmu 0.7's binary uses 45 functions of the C API, all in each of them.
PYTHON_VERSIONS = ((3, 11), (3, 13), (3, 12), (3, 10))


def _sonames() -> list[str]:
    """The libpythons a C host's shim looks for, the build interpreter's version first."""
    mine = sys.version_info[:2]
    ordered = [mine, *(v for v in PYTHON_VERSIONS if v != mine)]
    return [f"libpython{a}.{b}.so.1.0" for a, b in ordered]


def compile_shim(model_identifier: str, dest: Path, fmi: int = 2) -> None:
    """Compile the FMI ``fmi`` shim (:data:`SHIM_SOURCES`) for ``model_identifier`` into
    ``dest``.

    The shim is the FMU's binary; it forwards to pythonfmu's (pythonfmu3's) binary,
    renamed ``<model_identifier>_pythonfmu.so``, and records this interpreter's libpython
    and home, and the other libpythons to look for, for hosts that are not Python programs.
    """
    import fmpy

    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        raise BuildError("a C compiler (gcc) is needed to build the FMUs: apt-get install gcc")
    include = Path(fmpy.__file__).parent / "c-code"
    cmd = [
        cc, "-shared", "-fPIC", "-O2", "-Wall", "-std=gnu11", f"-I{include}",
        f'-DSHIM_LIBPYTHON="{_libpython()}"', f'-DSHIM_PYTHONHOME="{sys.base_prefix}"',
        f'-DSHIM_SONAMES="{":".join(_sonames())}"',
        f'-DSHIM_INNER="{model_identifier}_pythonfmu.so"',
        "-o", str(dest), str(SHIM_SOURCES[fmi]), "-lpthread", "-ldl", "-lm",
    ]
    # gcc's temporary files beside its output (the build's own folder, removed with it),
    # and gcc killed with this process, however it ends.
    out = subprocess.run(cmd, capture_output=True, text=True,
                         env={**os.environ, "TMPDIR": str(Path(dest).parent)},
                         preexec_fn=stopping.die_with_parent)
    if out.returncode != 0:
        raise BuildError(f"compiling the FMU shim failed:\n{out.stderr}")


#: pythonfmu as an FMU runs it: the slave side, without the builder, its CSV variant, the
#: deploy and command-line code that pythonfmu's ``__init__`` pulls in.
PYTHONFMU_INIT = b'''"""pythonfmu's slave side as rov-lfm-cosim bundles it (the builder stays behind)."""
from ._version import __version__
from .default_experiment import DefaultExperiment
from .enums import Fmi2Causality, Fmi2Initial, Fmi2Variability
from .fmi2slave import Fmi2Slave
from .variables import Boolean, Integer, Real, String
'''
PYTHONFMU_RUNTIME = ("__init__", "_version", "default_experiment", "enums", "fmi2slave",
                     "logmsg", "variables")
#: The same for pythonfmu3.
PYTHONFMU3_INIT = b'''"""pythonfmu3's slave side as rov-lfm-cosim bundles it (the builder stays behind)."""
from ._version import __version__
from .cosimulation import CoSimulation
from .default_experiment import DefaultExperiment
from .enums import Fmi3Causality, Fmi3Initial, Fmi3Status, Fmi3Variability
from .fmi3slave import Fmi3Slave, Fmi3SlaveBase, Fmi3StepResult
from .variables import Boolean, Enumeration, Float64, Int32, Int64, String, UInt64
'''
PYTHONFMU3_RUNTIME = ("__init__", "_version", "cosimulation", "default_experiment", "enums",
                      "fmi3slave", "logmsg", "modelexchange", "unit", "variable_types",
                      "variables")


@dataclass(frozen=True)
class _Generator:
    """What differs between pythonfmu (FMI 2.0) and pythonfmu3 (FMI 3.0) builds."""

    package: str  # the generator's package, bundled in the FMU
    base: str  # the class the slave derives from
    runtime: tuple[str, ...]  # its modules an FMU runs
    init: bytes  # its __init__ as bundled
    binaries: str  # the platform folder of the binary
    dropped: tuple[str, ...]  # what its builder writes that the FMU does not keep


_GENERATORS = {
    2: _Generator("pythonfmu", "Fmi2Slave", PYTHONFMU_RUNTIME, PYTHONFMU_INIT,
                  "binaries/linux64", ("binaries/win64/",)),
    # pythonfmu3 adds its C++ sources, which a host may take for buildable ones.
    3: _Generator("pythonfmu3", "Fmi3Slave", PYTHONFMU3_RUNTIME, PYTHONFMU3_INIT,
                  "binaries/x86_64-linux", ("binaries/x86_64-windows/", "sources/")),
}


def _import_fresh(module: str, folders: list[str], cwd: Path, what: str) -> dict[str, str]:
    """Import ``module`` the way pythonfmu's binary does (a top-level module, ``folders``
    first on the path), in a fresh interpreter without the site module's hooks (.pth
    files) but with the site-packages folders on the path; the name and file of every
    module then loaded. BuildError naming ``what`` if the import fails."""
    code = ("import importlib, json, sys; importlib.import_module(sys.argv[1]); "
            "print(json.dumps({n: getattr(m, '__file__', None) or '' "
            "for n, m in list(sys.modules.items())}))")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = os.pathsep.join([*folders, *_site_dirs()])
    out = subprocess.run([sys.executable, "-S", "-c", code, module], capture_output=True,
                         text=True, env=env, cwd=cwd)
    if out.returncode != 0:
        raise BuildError(f"{what} failed:\n{out.stderr}")
    return json.loads(out.stdout)


def _runtime_files(src: FmuSource) -> set[Path]:
    """Every source file the slave imports (:func:`_import_fresh` from the source tree).
    Our packages import nothing lazily but scipy (plant/tether.py's shooting)."""
    loaded = _import_fresh(src.script.stem, [str(src.script.parent), str(ROOT)],
                           src.script.parent, f"{src.name}: importing {src.script.name}")
    return {Path(f).resolve() for f in loaded.values() if f}


def _requirements(src: FmuSource, spec: SlaveSpec, used: set[Path]) -> str:
    """``resources/REQUIREMENTS.txt``: the Python and the packages the FMU needs. Raises
    BuildError for a package the slave imports that its ``SLAVE.requires`` omits."""
    sites = [Path(d).resolve() for d in _site_dirs()]
    imported = {f.relative_to(d).parts[0].split(".")[0] for f in used for d in sites
                if f.is_relative_to(d)} - {g.package for g in _GENERATORS.values()}
    missing = imported - spec.requires.keys()
    if missing:
        raise BuildError(f"{src.name}: its slave imports {sorted(missing)}, which "
                         f"{src.module}.SLAVE.requires does not declare")
    lines = [f"# What {src.name}.fmu needs to run (rov-lfm-cosim {_version()}).",
             f"python: {_PYTHON} with a shared libpython (built on "
             f"{sys.version_info.major}.{sys.version_info.minor}; in a host that is not "
             "Python, the environment variable ROV_FMU_PYTHON names the one to use)"]
    lines += [f"package: {p}" for p in _packages(spec)]
    if not spec.requires:
        lines.append("packages: none beyond the standard library")
    return "\n".join(lines) + "\n"


_PYTHON = "CPython " + ", ".join(f"{a}.{b}" for a, b in sorted(PYTHON_VERSIONS))


def _packages(spec: SlaveSpec) -> list[str]:
    return [name + (f" ({when})" if when else "") for name, when in sorted(spec.requires.items())]


def _requirement_summary(spec: SlaveSpec) -> str:
    """What ``resources/REQUIREMENTS.txt`` says, in one sentence for the description."""
    packages = ", ".join(_packages(spec)) or "no package beyond the standard library"
    return f"Needs {_PYTHON} and {packages} (resources/REQUIREMENTS.txt)"


def _lean(entries: dict[str, bytes], src: FmuSource, used: set[Path]) -> dict[str, bytes]:
    """Only the modules the FMU runs: ours that its slave imports, pythonfmu's (pythonfmu3's)
    slave side."""
    ours = {pkg.name for pkg in src.packages}
    gen = _GENERATORS[src.fmi]
    kept = {}
    for name, data in entries.items():
        parts = name.split("/")
        if len(parts) >= 3 and parts[0] == "resources" and name.endswith(".py"):
            if parts[1] in ours and ROOT.joinpath(*parts[1:]).resolve() not in used:
                continue
            if parts[1] == gen.package and (len(parts) > 3
                                            or parts[2][:-3] not in gen.runtime):
                continue
        kept[name] = data
    kept[f"resources/{gen.package}/__init__.py"] = gen.init
    return kept


def bundle_name(src: FmuSource) -> str:
    """The private package the FMU's modules live under, unique to its sources.

    Every FMU's ``regulator``, ``plant``, ``paramspec`` and ``pythonfmu`` move under it,
    and its slave module is named after it, so that FMUs from different builds in one
    process never share a module (Python keeps one module per name per process).
    """
    # The name too: Regulator and PidRegulator are built from the same packages but
    # bundle different modules of them.
    return "rovfmu_" + hashlib.sha256(f"{src.name}\0{source_hash(src)}".encode()).hexdigest()[:16]


def _prefix_imports(code: str, names: set[str], prefix: str, where: str) -> str:
    """``code`` with every absolute import of a package in ``names`` moved under ``prefix``.

    Raises BuildError for an ``import pkg`` without ``as`` (it would bind ``prefix``
    instead of ``pkg``) and for a dynamic import of a bundled package (one whose target is
    not a constant naming another package: pythonfmu3 imports numpy so).
    """
    tree = ast.parse(code)
    lines = code.splitlines(keepends=True)
    edits: list[tuple[int, int, str, str]] = []  # line, column, old, new
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0:
            if node.module.split(".")[0] in names:
                edits.append((node.lineno, node.col_offset, f"from {node.module}",
                              f"from {prefix}.{node.module}"))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in names:
                    raise BuildError(f"{where}:{node.lineno}: 'import {alias.name}' of a bundled "
                                     f"package: write 'from {alias.name} import ...'")
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute | ast.Name)
              and getattr(node.func, "attr", getattr(node.func, "id", "")) in
              ("import_module", "__import__")
              and not (node.args and isinstance(node.args[0], ast.Constant)
                       and isinstance(node.args[0].value, str)
                       and node.args[0].value.split(".")[0] not in names)):
            raise BuildError(f"{where}:{node.lineno}: a dynamic import cannot be bundled (its "
                             "target could not be moved under the FMU's private package)")
    for line, col, old, new in sorted(edits, reverse=True):
        text = lines[line - 1]
        head, tail = text[:col], text[col:]
        if not tail.startswith(old):  # "from  x" spelt otherwise: keep to the plain form
            raise BuildError(f"{where}:{line}: write the import as '{old} import ...'")
        lines[line - 1] = head + new + tail[len(old):]
    return "".join(lines)


def _isolate(entries: dict[str, bytes], src: FmuSource, prefix: str) -> dict[str, bytes]:
    """The FMU's modules under ``prefix`` (:func:`bundle_name`), the slave module renamed
    after it."""
    script = src.script.stem
    bundled = {pkg.name for pkg in src.packages} | {_GENERATORS[src.fmi].package}
    out = {}
    for name, data in entries.items():
        parts = name.split("/")
        if parts[0] == "resources" and len(parts) >= 3 and parts[1] in bundled:
            if name.endswith(".py"):
                data = _prefix_imports(data.decode(), bundled, prefix, name).encode()
            name = "/".join(["resources", prefix, *parts[1:]])
        out[name] = data
    code = out.pop(f"resources/{script}.py").decode()
    module = f"{script}_{prefix.removeprefix('rovfmu_')}"
    cls = _slave_class(code, script, _GENERATORS[src.fmi].base)
    if src.fmi == 3:
        # pythonfmu3's binary imports the module once a process and finds the class by
        # its `class X(Fmi3Slave):` line: the slave script itself, renamed.
        out[f"resources/{module}.py"] = _prefix_imports(code, bundled, prefix, script).encode()
    else:
        inner = f"resources/{prefix}/{script}.py"
        if inner in out:
            raise BuildError(f"{src.name}: {inner} is bundled twice")
        out[inner] = _prefix_imports(code, bundled, prefix, script).encode()
        out[f"resources/{module}.py"] = _slave_module(src, prefix, script, cls)
    out["resources/slavemodule.txt"] = module.encode()
    out[f"resources/{prefix}/__init__.py"] = (
        f'"""{src.name}.fmu\'s own modules, under a name no other build shares."""\n').encode()
    return out


def _slave_class(code: str, where: str, base: str = "Fmi2Slave") -> str:
    """The name of the one top-level class of a slave script derived from ``base``."""
    found = [node.name for node in ast.parse(code).body if isinstance(node, ast.ClassDef)
             and any(getattr(b, "id", getattr(b, "attr", "")) == base for b in node.bases)]
    if len(found) != 1:
        raise BuildError(f"{where}: needs exactly one class derived from {base}, found "
                         f"{found or 'none'}")
    return found[0]


#: The module pythonfmu's binary loads (see :func:`_slave_module`).
_SLAVE_MODULE = '''"""{fmu}.fmu's slave class, defined in {prefix}.{script}.

pythonfmu's binary runs this code again for each instance and keeps what it finds here,
so only names of objects that exist already are bound (cosim/fmi/build.py, _slave_module).
"""

from {prefix} import {script} as _impl

{cls} = _impl.{cls}
globals().update((k, v) for k, v in vars(_impl).items() if k.startswith("_rovfmu_"))
_HELD = globals().setdefault("_HELD", [])
_HELD.append(globals())
'''


def _slave_module(src: FmuSource, prefix: str, script: str, cls: str) -> bytes:
    """The module pythonfmu's binary loads: the slave class imported from where it is
    defined (``prefix.script``), nothing defined here.

    pythonfmu 0.7's binary runs the slave module's code again for every instance, into
    the module's globals, and keeps a reference to each class it finds there (a list it
    never releases): a class defined in this file would be made anew, and kept, at every
    instantiation (43 kB a run, measured). It also releases, each time, one reference to
    the module's globals that it does not own, which the functions a run of a class
    definition makes would hold: ``_HELD`` holds one for each instance instead.
    """
    return _SLAVE_MODULE.format(fmu=src.name, prefix=prefix, script=script, cls=cls).encode()


def _check_isolated(entries: dict[str, bytes], src: FmuSource, prefix: str) -> None:
    """Import the finished FMU's slave from its resources alone (:func:`_import_fresh`);
    BuildError if a module it loads from the archive is not under its private package
    ``prefix``."""
    with tempfile.TemporaryDirectory(prefix=f"{TEMP_PREFIX}{os.getpid()}_check_") as tmp:
        for name, data in entries.items():
            if name.startswith("resources/"):
                dest = Path(tmp, name)
                dest.parent.mkdir(parents=True, exist_ok=True)
                dest.write_bytes(data)
        resources = Path(tmp, "resources")
        module = (resources / "slavemodule.txt").read_text().strip()
        loaded = _import_fresh(module, [str(resources)], Path(tmp),
                               f"{src.name}: importing the finished FMU's slave")
        root = str(resources.resolve())
        stray = sorted(n for n, f in loaded.items()
                       if f and str(Path(f).resolve()).startswith(root)
                       and n != module and n.split(".")[0] != prefix)
    if stray:
        raise BuildError(f"{src.name}: modules outside {prefix}: {stray}")


def _site_dirs() -> list[str]:
    return [p for p in (*site.getsitepackages(), site.getusersitepackages()) if Path(p).is_dir()]


def _site_paths() -> str:
    """``resources/python_paths.txt``: a JSON line naming the build interpreter, then its
    site-packages folders, one a line."""
    me = {"version": list(sys.version_info[:2]), "base_prefix": sys.base_prefix}
    return json.dumps(me) + "\n" + "".join(p + "\n" for p in _site_dirs())


def _serialize(root: ET.Element) -> bytes:
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def build_fmu(name: str, dest_dir: Path) -> Path:
    """Build one FMU (a name of :data:`FMU_NAMES`) into ``dest_dir``.

    Returns the path of the ``.fmu`` file.
    """
    src = SOURCES[name]
    gen = _GENERATORS[src.fmi]
    FmuBuilder = importlib.import_module(gen.package).FmuBuilder
    dest_dir = Path(dest_dir)
    dest_dir.mkdir(parents=True, exist_ok=True)
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    # Named like the master's extraction folders: one a killed build leaves is removed.
    remove_stale_folders()
    with tempfile.TemporaryDirectory(prefix=f"{TEMP_PREFIX}{os.getpid()}_build_") as tmp:
        # pythonfmu's builder makes a temporary folder of its own: inside this one, so
        # that one a SIGKILL leaves goes with it.
        saved, tempfile.tempdir = tempfile.tempdir, tmp
        try:
            state = ({"canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true"}
                     if src.fmi == 2 else
                     {"canGetAndSetFMUState": "true", "canSerializeFMUState": "true"})
            raw = FmuBuilder.build_FMU(
                src.script, dest=Path(tmp), project_files=list(src.packages),
                needsExecutionTool="true", canHandleVariableCommunicationStepSize="true",
                **state,
            )
        finally:
            tempfile.tempdir = saved
        with zipfile.ZipFile(raw) as z:
            entries = {
                i.filename: z.read(i) for i in z.infolist()
                if not i.is_dir() and "__pycache__" not in i.filename
                and not i.filename.startswith(gen.dropped)
            }
        used = _runtime_files(src)
        bundle = bundle_name(src)
        entries = _isolate(_lean(entries, src, used), src, bundle)
        # pythonfmu's binary moves aside; the shim takes its name.
        binary = f"{gen.binaries}/{name}.so"
        entries[f"{gen.binaries}/{name}_pythonfmu.so"] = entries.pop(binary)
        shim = Path(tmp) / "shim.so"
        compile_shim(name, shim, src.fmi)
        entries[binary] = shim.read_bytes()
    complete = _complete_model_description if src.fmi == 2 else _complete_model_description3
    root = complete(entries.pop("modelDescription.xml"), src)
    spec: SlaveSpec = importlib.import_module(src.module).SLAVE
    entries[REQUIREMENTS_ENTRY] = _requirements(src, spec, used).encode()
    root.set("description", f"{root.get('description')}. {_requirement_summary(spec)}")
    entries[SOURCE_HASH_ENTRY] = (source_hash(src) + "\n").encode()
    entries[PYTHON_PATHS_ENTRY] = _site_paths().encode()
    _check_isolated(entries, src, bundle)
    # The GUID (FMI 3.0: the instantiation token) names the content: hash everything with
    # it left blank.
    key = "guid" if src.fmi == 2 else "instantiationToken"
    root.set(key, "")
    h = hashlib.sha256(_serialize(root))
    for k in sorted(entries):
        h.update(k.encode())
        h.update(entries[k])
    root.set(key, "{" + str(uuid.uuid5(_GUID_NAMESPACE, h.hexdigest())) + "}")
    entries["modelDescription.xml"] = _serialize(root)
    entries[GUID_ENTRY] = (root.get(key) + "\n").encode()  # the shim checks a host's GUID
    return publish(dest_dir / f"{name}.fmu",
                   zip_bytes(entries, lambda n: n.startswith("binaries/")))


SSP_NAME = "RovDepthControl.ssp"


def build_all(dest_dir: Path, *, force: bool = False,
              report: Callable[[str], None] | None = None) -> dict[str, tuple[Path, bool]]:
    """Build every FMU that is missing or stale in ``dest_dir``, then the SSP system file.

    ``report`` gets a line before each FMU is built (a build takes a few seconds).
    Returns name -> (path, rebuilt), the SSP under its file name.
    """
    from cosim.fmi.ssp import ssp_bytes

    out = {}
    for name, src in SOURCES.items():
        path = Path(dest_dir) / f"{name}.fmu"
        if force or not fmu_is_current(path, src):
            if report is not None:
                report(f"building {path}")
            out[name] = (build_fmu(name, dest_dir), True)
        else:
            out[name] = (path, False)
    ssp = Path(dest_dir) / SSP_NAME
    data = ssp_bytes(dest_dir)  # reproducible: stale is different bytes, whatever the cause
    try:
        rebuilt = force or ssp.is_symlink() or ssp.read_bytes() != data
    except OSError:
        rebuilt = True
    out[SSP_NAME] = (publish(ssp, data) if rebuilt else ssp, rebuilt)
    return out
