"""Compliance checks of an FMU: the FMI 2.0 or 3.0 schema, fmpy's validation, a short
simulation."""

from __future__ import annotations

import os
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from cosim.errors import FmuError

__all__ = ["CheckReport", "validate_fmu_file"]


@dataclass
class CheckReport:
    """Outcome of the checks on one FMU: name -> list of problems (empty = passed)."""

    path: Path
    problems: dict[str, list[str]] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return not any(self.problems.values())


def _schema_problems(xml: bytes, major: str) -> list[str]:
    import fmpy
    from lxml import etree

    xsd = Path(fmpy.__file__).parent / "schema" / f"fmi{major}" / f"fmi{major}ModelDescription.xsd"
    schema = etree.XMLSchema(etree.parse(str(xsd)))
    try:
        doc = etree.fromstring(xml)
    except etree.XMLSyntaxError as exc:
        return [f"modelDescription.xml is not well-formed XML: {exc}"]
    if schema.validate(doc):
        return []
    return [f"line {e.line}: {e.message}" for e in schema.error_log]


def _simulation_problems(path: Path) -> list[str]:
    from fmpy import simulate_fmu

    from cosim.fmi.instance import TEMP_PREFIX, extract_safely

    # Unpacked here, with the master's checks, and removed on every path (simulate_fmu's
    # own extraction stays behind when the simulation fails).
    with tempfile.TemporaryDirectory(prefix=f"{TEMP_PREFIX}{os.getpid()}_validate_") as tmp:
        try:
            extract_safely(path, Path(tmp))
            result = simulate_fmu(tmp, stop_time=0.05, step_size=0.001,  # the folder:
                                  output_interval=0.001)                  # fmpy keeps it
        except Exception as exc:  # fmpy raises plain Exceptions for failed FMI calls
            return [f"simulate_fmu failed: {exc}"]
    if len(result) != 51:
        return [f"simulate_fmu returned {len(result)} samples instead of 51"]
    return []


def _fmi_major(xml: bytes) -> str | None:
    """The major FMI version the model description declares, "2" or "3"; None for any
    other."""
    from lxml import etree

    try:
        version = etree.fromstring(xml).get("fmiVersion", "")
    except etree.XMLSyntaxError:
        return "2"  # the schema check reports the XML itself
    return version[0] if version in ("2.0", "3.0") else None


def validate_fmu_file(path: Path) -> CheckReport:
    """Run every check on ``path``; never raises for a bad FMU, reports instead."""
    from fmpy.validation import validate_fmu

    from cosim.fmi.instance import check_archive

    path = Path(path)
    report = CheckReport(path)
    try:
        check_archive(path)  # the size caps and member names the master refuses
    except FmuError as exc:
        report.problems["archive"] = [str(exc)]
        return report
    try:
        with zipfile.ZipFile(path) as z:
            xml = z.read("modelDescription.xml")
    except (OSError, KeyError, zipfile.BadZipFile) as exc:
        report.problems["archive"] = [f"cannot read modelDescription.xml: {exc}"]
        return report
    major = _fmi_major(xml)
    if major is None:
        report.problems["FMI version"] = ["modelDescription.xml declares no fmiVersion 2.0 or 3.0"]
        return report
    report.problems[f"FMI {major}.0 schema"] = _schema_problems(xml, major)
    try:
        report.problems["fmpy validation"] = list(validate_fmu(str(path)))
    except Exception as exc:  # fmpy raises on unreadable model descriptions
        report.problems["fmpy validation"] = [str(exc)]
    if report.passed:
        report.problems["fmpy simulate_fmu (50 ms)"] = _simulation_problems(path)
    return report
