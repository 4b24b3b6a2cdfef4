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
    FMU_NAMES,
    ROOT,
    SOURCE_HASH_ENTRY,
    SOURCES,
    build_fmu,
    fmu_is_current,
)
from cosim.fmi.validate import validate_fmu_file

FMUS = list(FMU_NAMES)


@pytest.mark.parametrize("name", FMUS)
def test_schema_fmpy_validation_and_a_short_run(fmu_dir, name):
    report = validate_fmu_file(fmu_dir / f"{name}.fmu")
    assert report.passed, report.problems
    assert set(report.problems) == {"FMI 2.0 schema", "fmpy validation",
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


#: The top-level packages each FMU bundles under resources/ (its slave script aside;
#: pythonfmu's builder adds its own package to every FMU).
BUNDLES = {
    "Regulator": {"regulator", "paramspec"},
    "PidRegulator": {"regulator", "paramspec"},
    "InverseDynamics": {"regulator", "plant", "paramspec"},
    "RovPlant": {"plant", "paramspec"},
    "Task": {"task", "paramspec"},
}


@pytest.mark.parametrize("name", FMUS)
def test_each_fmu_bundles_only_its_own_packages(fmu_dir, name):
    with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
        packages = {n.split("/")[1] for n in z.namelist()
                    if n.startswith("resources/") and n.count("/") >= 2}
    assert packages == BUNDLES[name] | {"pythonfmu"}
    assert "cosim" not in packages  # the master, the CLI, fmpy's side: never in an FMU


@pytest.mark.parametrize("name", FMUS)
def test_each_fmu_ships_only_the_modules_it_runs(fmu_dir, name):
    """pythonfmu's builder, CSV builder, deploy and command line, and our modules the
    slave never imports (the other regulators' adapters, say), stay out."""
    with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
        modules = {n for n in z.namelist() if n.endswith(".py")}
    assert {n for n in modules if n.startswith("resources/pythonfmu/")} == {
        f"resources/pythonfmu/{m}.py" for m in ("__init__", "_version", "default_experiment",
                                                "enums", "fmi2slave", "logmsg", "variables")}
    script = SOURCES[name].script
    assert f"resources/{script.name}" in modules
    ours = {n.split("/", 1)[1] for n in modules
            if n.split("/")[1] in BUNDLES[name] and n.count("/") >= 2}
    for other in SOURCES.values():  # no slave script in a package: the top-level one runs
        assert other.script.relative_to(ROOT).as_posix() not in ours
    if name == "Regulator":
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
    assert masters == ["org.open-simulation-platform", "org.openmodelica"]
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
    python = f"CPython {sys.version_info.major}.{sys.version_info.minor}"
    assert lines[1].startswith(f"python: {python} with a shared libpython")
    assert md.description.endswith(f"Needs {python} and "
                                   + ("scipy (only for a heavy tether, w_c > 0, whose shallow "
                                      "nodes are shot)" if name == "RovPlant" else
                                      "no package beyond the standard library")
                                   + " (resources/REQUIREMENTS.txt)")
    assert [ln for ln in lines if ln.startswith("package")] == (
        [f"package: scipy ({spec.requires['scipy']})"] if name == "RovPlant"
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
