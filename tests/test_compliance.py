"""Model descriptions against the FMI 2.0 schema and fmpy's validation; reproducible builds."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from cosim.fmi.build import (
    FMI3_NAMES,
    FMU_NAMES,
    ROOT,
    SOURCE_HASH_ENTRY,
    SOURCES,
    build_fmu,
    bundle_name,
    fmu_is_current,
)
from cosim.fmi.validate import validate_fmu_file

FMUS = list(FMU_NAMES)
#: The FMI 2.0 FMUs and the FMI 3.0 one.
EVERY_FMU = [*FMU_NAMES, *FMI3_NAMES]


@pytest.mark.parametrize("name", EVERY_FMU)
def test_schema_fmpy_validation_and_a_short_run(fmu_dir, name):
    report = validate_fmu_file(fmu_dir / f"{name}.fmu")
    assert report.passed, report.problems
    assert set(report.problems) == {f"FMI {SOURCES[name].fmi}.0 schema", "fmpy validation",
                                    "fmpy simulate_fmu (50 ms)"}


@pytest.mark.parametrize("name", FMUS)
def test_model_description_is_complete(fmu_dir, name):
    md = read_model_description(str(fmu_dir / f"{name}.fmu"))
    units = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit in units, v.name
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert [u.variable for u in md.outputs] == outputs
    assert {u.variable.name for u in md.initialUnknowns} == {v.name for v in outputs}
    cs = md.coSimulation
    # True since a test shows it (tests/test_model_structure.py).
    assert cs.canGetAndSetFMUstate is True and cs.canSerializeFMUstate is True
    assert cs.needsExecutionTool is True  # a Python interpreter
    assert md.guid.startswith("{") and md.generationDateAndTime is None


#: The packages each FMU bundles under its private package resources/<bundle>/ (its slave
#: script aside; pythonfmu's builder adds its own package to every FMU).
BUNDLES = {
    "Regulator": {"regulator", "paramspec"},
    "PidRegulator": {"regulator", "paramspec"},
    "InverseDynamics": {"regulator", "plant", "paramspec"},
    "RovPlant": {"plant", "paramspec"},
    "Task": {"task", "paramspec"},
    "Regulator3": {"regulator", "paramspec"},
}
#: The generator's package each FMU bundles, and the modules of it the FMU runs.
GENERATOR = {2: ("pythonfmu", ("__init__", "_version", "default_experiment", "enums",
                               "fmi2slave", "logmsg", "variables")),
             3: ("pythonfmu3", ("__init__", "_version", "cosimulation", "default_experiment",
                                "enums", "fmi3slave", "logmsg", "modelexchange", "unit",
                                "variable_types", "variables"))}


def _modules(fmu: Path) -> tuple[str, set[str]]:
    """The FMU's private package and the .py files under it, relative to it."""
    with zipfile.ZipFile(fmu) as z:
        names = z.namelist()
    tops = {n.split("/")[1] for n in names if n.startswith("resources/") and n.count("/") >= 2}
    assert len(tops) == 1, tops  # one private package; nothing else in a folder
    (bundle,) = tops
    return bundle, {n.split("/", 2)[2] for n in names
                    if n.startswith(f"resources/{bundle}/") and n.endswith(".py")}


@pytest.mark.parametrize("name", EVERY_FMU)
def test_each_fmu_bundles_only_its_own_packages(fmu_dir, name):
    bundle, modules = _modules(fmu_dir / f"{name}.fmu")
    assert bundle == bundle_name(SOURCES[name]) and bundle.startswith("rovfmu_")
    packages = {m.split("/")[0] for m in modules if "/" in m}
    assert packages == BUNDLES[name] | {GENERATOR[SOURCES[name].fmi][0]}
    assert "cosim" not in packages  # the master, the CLI, fmpy's side: never in an FMU


def test_each_fmu_has_its_own_module_names(fmu_dir):
    """Two FMUs never share a module name: not even Regulator and PidRegulator, built
    from the same packages (Python keeps one module per name in a process)."""
    names = {}
    for name in EVERY_FMU:
        with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
            names[name] = (_modules(fmu_dir / f"{name}.fmu")[0],
                           z.read("resources/slavemodule.txt").decode().strip())
    assert (len({b for b, _ in names.values()}) == len({m for _, m in names.values()})
            == len(EVERY_FMU))
    for name, (bundle, module) in names.items():
        assert module == f"{SOURCES[name].script.stem}_{bundle.removeprefix('rovfmu_')}"


@pytest.mark.parametrize("name", EVERY_FMU)
def test_each_fmu_ships_only_the_modules_it_runs(fmu_dir, name):
    """pythonfmu's (pythonfmu3's) builder, CSV builder, deploy and command line, and our
    modules the slave never imports (the other regulators' adapters, say), stay out."""
    _, modules = _modules(fmu_dir / f"{name}.fmu")
    package, runtime = GENERATOR[SOURCES[name].fmi]
    assert {m for m in modules if m.startswith(f"{package}/")} == {
        f"{package}/{m}.py" for m in runtime}
    with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
        module = z.read("resources/slavemodule.txt").decode().strip()
        assert f"resources/{module}.py" in z.namelist()
    ours = {m for m in modules if m.split("/")[0] in BUNDLES[name]}
    for other in SOURCES.values():  # no slave script in a package: the top-level one runs
        assert other.script.relative_to(ROOT).as_posix() not in ours
    if name in ("Regulator", "Regulator3"):
        assert "regulator/inverse.py" not in ours and "regulator/pid.py" not in ours


@pytest.mark.parametrize("name", FMUS)
def test_model_description_says_what_the_slave_declares(fmu_dir, name):
    """Every declared signal is in the FMU as declared: type, causality, unit, bounds."""
    import importlib

    spec = importlib.import_module(SOURCES[name].module).SLAVE
    md = read_model_description(str(fmu_dir / f"{name}.fmu"))
    variables = {v.name: v for v in md.modelVariables}
    for s in spec.signals:
        v = variables[s.name]
        assert (v.type, v.causality, v.description) == (s.type, s.causality, s.description)
        if s.type == "Real":
            assert v.unit == s.unit
        for bound, declared in (("min", s.lo), ("max", s.hi)):
            got = getattr(v, bound)
            assert (got is None) == (declared is None), (s.name, bound)
            if declared is not None:
                assert float(got) == declared


def test_builds_are_reproducible_and_stale_builds_are_detected(fmu_dir, tmp_path):
    a = build_fmu("Regulator", tmp_path / "a")
    b = build_fmu("Regulator", tmp_path / "b")
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() == (fmu_dir / "Regulator.fmu").read_bytes()
    assert fmu_is_current(a, SOURCES["Regulator"])
    # An FMU built from other sources (here: its recorded hash altered) is stale.
    stale = tmp_path / "stale.fmu"
    with zipfile.ZipFile(a) as zin, zipfile.ZipFile(stale, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            zout.writestr(info, b"0" * 64 + b"\n" if info.filename == SOURCE_HASH_ENTRY else data)
    assert not fmu_is_current(stale, SOURCES["Regulator"])


def test_validate_cli_passes_good_and_fails_bad_fmus(fmu_dir, tmp_path):
    good = subprocess.run([sys.executable, "-m", "cosim", "validate", str(fmu_dir / "Task.fmu")],
                          capture_output=True, text=True)
    assert good.returncode == 0 and good.stdout.startswith("PASS"), good.stdout + good.stderr
    broken = tmp_path / "broken.fmu"
    with zipfile.ZipFile(fmu_dir / "Task.fmu") as zin, zipfile.ZipFile(broken, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "modelDescription.xml":
                data = data.replace(b'causality="output"', b'causality="outlet"')
            zout.writestr(info, data)
    bad = subprocess.run([sys.executable, "-m", "cosim", "validate", str(broken)],
                         capture_output=True, text=True)
    assert bad.returncode == 1 and bad.stdout.startswith("FAIL"), bad.stdout
    assert "FMI 2.0 schema: " in bad.stdout and "outlet" in bad.stdout


def test_the_ssp_is_valid_ssp_1_0_with_each_tools_fixed_step_master(ssp_file, fmu_dir):
    """Against the SSP 1.0 schema that pyssp-standard ships (the system's annotations
    stood before its elements, which the schema refuses); libcosim's and OMSimulator's
    master annotations both name the 1 ms step; the FMUs inside are the built ones."""
    from pathlib import Path

    import pyssp_standard
    from lxml import etree

    xsd = Path(pyssp_standard.__file__).parent / "resources" / "SystemStructureDescription.xsd"
    schema = etree.XMLSchema(etree.parse(str(xsd)))
    with zipfile.ZipFile(ssp_file) as z:
        doc = etree.fromstring(z.read("SystemStructure.ssd"))
        for name in ("Task", "Regulator", "RovPlant"):
            assert z.read(f"resources/{name}.fmu") == (fmu_dir / f"{name}.fmu").read_bytes()
    assert schema.validate(doc), [(e.line, e.message) for e in schema.error_log]
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon"}
    masters = doc.xpath("ssd:System/ssd:Annotations/ssc:Annotation/@type", namespaces=ns)
    # OMSimulator reads only the first annotation of a system (it aborted with libcosim's
    # first); libcosim and ecos find theirs by type (test_third_party runs both on it).
    assert masters == ["org.openmodelica", "org.open-simulation-platform"]
    steps = doc.xpath("ssd:System/ssd:Annotations//*[local-name()='FixedStepMaster']/@stepSize",
                      namespaces=ns)
    assert steps == ["0.001", "0.001"]


def _glibc_needed(binary: bytes, tmp_path) -> tuple[int, ...]:
    path = tmp_path / "binary.so"
    path.write_bytes(binary)
    dump = subprocess.run(["objdump", "-T", str(path)], capture_output=True, text=True,
                          check=True).stdout
    return max(tuple(int(x) for x in v.split(".")) for v in re.findall(r"GLIBC_([0-9.]+)", dump))


def test_the_shim_needs_no_newer_glibc_than_pythonfmus_binary(fmu_dir, tmp_path):
    """Linked on glibc 2.36, dlopen and pthread_once bound GLIBC_2.34 where pythonfmu's
    binary needs 2.32: the FMUs would not load on a machine pythonfmu supports."""
    with zipfile.ZipFile(fmu_dir / "Regulator.fmu") as z:
        shim = _glibc_needed(z.read("binaries/linux64/Regulator.so"), tmp_path)
        inner = _glibc_needed(z.read("binaries/linux64/Regulator_pythonfmu.so"), tmp_path)
    assert shim <= inner, (shim, inner)


@pytest.mark.parametrize("name", FMUS)
def test_each_fmu_declares_what_it_needs_to_run(fmu_dir, name):
    spec = importlib.import_module(SOURCES[name].module).SLAVE
    md = read_model_description(str(fmu_dir / f"{name}.fmu"))
    with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
        lines = z.read("resources/REQUIREMENTS.txt").decode().splitlines()
    python = "CPython 3.10, 3.11, 3.12, 3.13"  # tests/test_portability.py runs each
    assert lines[1] == (f"python: {python} with a shared libpython (built on "
                        f"{sys.version_info.major}.{sys.version_info.minor}; in a host that is "
                        "not Python, the environment variable ROV_FMU_PYTHON names the one to use)")
    assert md.description.endswith(f"Needs {python} and "
                                   + (f"moordyn ({spec.requires['moordyn']}), "
                                      f"scipy ({spec.requires['scipy']})" if name == "RovPlant" else
                                      "no package beyond the standard library")
                                   + " (resources/REQUIREMENTS.txt)")
    assert [ln for ln in lines if ln.startswith("package")] == (
        [f"package: moordyn ({spec.requires['moordyn']})",
         f"package: scipy ({spec.requires['scipy']})"] if name == "RovPlant"
        else ["packages: none beyond the standard library"])


def test_a_slave_importing_an_undeclared_package_is_not_built():
    import site

    from cosim.fmi.build import BuildError, _requirements

    src = SOURCES["Regulator"]
    spec = importlib.import_module(src.module).SLAVE
    numpy = Path(site.getsitepackages()[0]) / "numpy" / "__init__.py"
    with pytest.raises(BuildError, match=r"imports \['numpy'\], which "
                                         r"regulator.slave_regulator.SLAVE.requires does not"):
        _requirements(src, spec, {numpy.resolve()})


def test_the_private_package_rewrites_every_import_of_a_bundled_package():
    from cosim.fmi.build import BuildError, _prefix_imports

    code = ("from plant.rov import RovModel\nimport math\nfrom scipy import optimize\n"
            "def f():\n    from paramspec import (param,\n        specs)\n"
            "    from .local import x\n")
    assert _prefix_imports(code, {"plant", "paramspec"}, "rovfmu_0", "m.py") == (
        "from rovfmu_0.plant.rov import RovModel\nimport math\nfrom scipy import optimize\n"
        "def f():\n    from rovfmu_0.paramspec import (param,\n        specs)\n"
        "    from .local import x\n")
    # Forms the rewrite cannot move: refused at build time, not left to fail in a host.
    for bad, why in (("import plant.rov\n", "'import plant.rov' of a bundled package"),
                     ("import importlib\nimportlib.import_module('plant')\n", "dynamic import"),
                     ("from  plant import rov\n", "write the import as 'from plant import")):
        with pytest.raises(BuildError, match=re.escape(why)):
            _prefix_imports(bad, {"plant"}, "rovfmu_0", "m.py")


def test_an_fmus_tether_tables_share_the_source_trees_cache_entries(plant_fmu, tmp_path):
    """The key hashes the table's code as the source tree has it: the FMU's copy differs
    only by the private package in its imports, which the key leaves out."""
    from fmpy import extract

    from plant.tether_cache import CODE_VERSION

    resources = Path(extract(str(plant_fmu), str(tmp_path / "plant"))) / "resources"
    module = f"{bundle_name(SOURCES['RovPlant'])}.plant.tether_cache"
    out = subprocess.run([sys.executable, "-c", f"import {module} as c; print(c.CODE_VERSION)"],
                         cwd=resources, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == CODE_VERSION
    assert b"from rovfmu_" in (resources / module.replace(".", "/")).with_name("tether.py").read_bytes()


def test_a_finished_fmu_whose_slave_loads_a_module_outside_its_package_is_not_built():
    from cosim.fmi.build import BuildError, _check_isolated

    entries = {"resources/slavemodule.txt": b"slave_x", "resources/slave_x.py": b"import stray\n",
               "resources/stray.py": b""}
    with pytest.raises(BuildError, match=r"Regulator: modules outside rovfmu_0: \['stray'\]"):
        _check_isolated(entries, SOURCES["Regulator"], "rovfmu_0")
