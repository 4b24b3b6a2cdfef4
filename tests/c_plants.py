"""AuvHeave.fmu, a plant FMU that is not ours (tests/c_plant/auv_heave.c, plain C against
the FMI 2.0 headers fmpy ships), built by the tests with gcc; its closed-form alpha_2 and
its equations for scipy."""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from dataclasses import dataclass
from pathlib import Path

import fmpy

SOURCE = Path(__file__).parent / "c_plant" / "auv_heave.c"
GUID = "{5b0c4e0e-7a3e-4f59-9d0c-a0b1c2d3e4f5}"


@dataclass(frozen=True)
class Auv:
    """The C plant's parameters (its defaults), SI units."""

    m: float = 60.0  # kg, with the added mass
    K_t: float = 80.0  # N, thrust at u = 1 (K_t u |u|)
    d1: float = 10.0  # N s/m
    d2: float = 40.0  # N s^2/m^2
    B: float = 0.0  # N, net buoyancy (up)
    y0: float = -5.0  # m
    v0: float = 0.0  # m/s
    h_max: float = 1e-3  # s, the RK4 sub-step's most

    def alpha2(self, u: float) -> float:
        """1 / (d y'' / d u) = m / (2 K_t |u|) (s^2/m), the closed form."""
        return self.m / (2.0 * self.K_t * abs(u))

    def acceleration(self, u: float, v: float) -> float:
        """y'' (m/s^2) at control ``u`` and speed ``v``."""
        return (self.K_t * u * abs(u) - self.d1 * v - self.d2 * abs(v) * v + self.B) / self.m


_VARIABLES = [  # name, causality, variability, initial, start, unit
    ("u", "input", "continuous", None, 0.0, "1"),
    ("y", "output", "continuous", None, None, "m"),
    ("v", "output", "continuous", None, None, "m/s"),
    ("m", "parameter", "fixed", "exact", 60.0, "kg"),
    ("K_t", "parameter", "fixed", "exact", 80.0, "N"),
    ("d1", "parameter", "fixed", "exact", 10.0, "N.s/m"),
    ("d2", "parameter", "fixed", "exact", 40.0, "N.s2/m2"),
    ("B", "parameter", "fixed", "exact", 0.0, "N"),
    ("y0", "parameter", "fixed", "exact", -5.0, "m"),
    ("v0", "parameter", "fixed", "exact", 0.0, "m/s"),
    ("h_max", "parameter", "fixed", "exact", 1e-3, "s"),
]


def _model_description(with_state: bool) -> str:
    flag = "true" if with_state else "false"
    units = sorted({v[5] for v in _VARIABLES})
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<fmiModelDescription fmiVersion="2.0" modelName="AuvHeave" guid="{GUID}" '
           'description="Heave of a small AUV: quadratic thrust, linear and quadratic drag '
           '(C, no Python)" generationTool="rov-lfm-cosim tests" '
           'variableNamingConvention="flat" numberOfEventIndicators="0">',
           '  <CoSimulation modelIdentifier="AuvHeave" canHandleVariableCommunicationStepSize='
           f'"true" canGetAndSetFMUstate="{flag}" canSerializeFMUstate="false" '
           'canNotUseMemoryManagementFunctions="true"/>',
           "  <UnitDefinitions>"]
    out += [f'    <Unit name="{u}"/>' for u in units]
    out += ["  </UnitDefinitions>",
            '  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.001"/>',
            "  <ModelVariables>"]
    for vr, (name, causality, variability, initial, start, unit) in enumerate(_VARIABLES):
        attrs = f'name="{name}" valueReference="{vr}" causality="{causality}" ' \
                f'variability="{variability}"'
        if initial:
            attrs += f' initial="{initial}"'
        real = f'unit="{unit}"' + (f' start="{start!r}"' if start is not None else "")
        if name == "u":
            real += ' min="-1" max="1"'
        out.append(f"    <ScalarVariable {attrs}><Real {real}/></ScalarVariable>")
    params = " ".join(str(i + 1) for i, v in enumerate(_VARIABLES) if v[1] == "parameter")
    out += ["  </ModelVariables>", "  <ModelStructure>", "    <Outputs>",
            '      <Unknown index="2" dependencies=""/>',
            '      <Unknown index="3" dependencies=""/>', "    </Outputs>",
            "    <InitialUnknowns>",
            f'      <Unknown index="2" dependencies="{params}"/>',
            f'      <Unknown index="3" dependencies="{params}"/>',
            "    </InitialUnknowns>", "  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(out)


def build_auv(dest: Path, with_state: bool = True) -> Path:
    """Compile the plant and zip it as ``dest`` (an .fmu); ``with_state=False`` builds it
    without fmi2Get/SetFMUstate (and says so in its model description)."""
    cc = shutil.which("gcc") or shutil.which("cc")
    assert cc is not None, "gcc is needed for the C plant (.ci/run installs it)"
    include = Path(fmpy.__file__).parent / "c-code"
    binary = dest.with_suffix(".so")
    cmd = [cc, "-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-std=c11", f"-I{include}",
           f'-DAUV_GUID="{GUID}"', "-o", str(binary), str(SOURCE), "-lm"]
    if not with_state:
        cmd.insert(1, "-DAUV_NO_STATE")
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    with zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", _model_description(with_state))
        z.write(binary, "binaries/linux64/AuvHeave.so")
    binary.unlink()
    return dest
