"""The system file ``RovDepthControl.ssp`` (SSP 1.0): task, regulator and plant wired up.

The archive holds ``SystemStructure.ssd`` and the three FMUs under ``resources/``. The
connections are ``task.y_g -> regulator.y_g``, ``plant.y -> regulator.y`` and
``regulator.u -> plant.u``; the parameter values are the paper's (section 4.6.2 and
section 5, step task); the default experiment runs 100 s, and the 1 ms step is given
both as the Open Simulation Platform's fixed-step annotation (libcosim reads it) and as
``stepSize`` on ``DefaultExperiment``'s annotation.
"""

from __future__ import annotations

from pathlib import Path
from xml.etree import ElementTree as ET

from cosim.fmi.archive import publish, zip_bytes

__all__ = ["CONNECTIONS", "PARAMETERS", "ssp_bytes", "write_ssp"]

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
OMS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
for prefix, uri in (("ssd", SSD), ("ssc", SSC), ("ssv", SSV), ("osp", OSP), ("oms", OMS)):
    ET.register_namespace(prefix, uri)

STEP_SIZE = 0.001
STOP_TIME = 100.0

#: Component -> (FMU file, {connector: kind}).
COMPONENTS = {
    "task": ("Task.fmu", {"y_g": "output"}),
    "regulator": ("Regulator.fmu", {"y_g": "input", "y": "input", "u": "output"}),
    "plant": ("RovPlant.fmu", {"u": "input", "y": "output"}),
}
CONNECTIONS = [("task", "y_g", "regulator", "y_g"), ("plant", "y", "regulator", "y"),
               ("regulator", "u", "plant", "u")]
#: The paper's values (Integer for the task kind, Real otherwise).
PARAMETERS = {
    "task": {"kind": 0, "y_g0": -10.0, "A": 2.5, "f": 0.02, "phi": 0.0},
    "regulator": {"k": 24.8, "h": 21.2, "T_r": 2.0, "sigma": 1.0, "T_delta": STEP_SIZE,
                  "u_min": -1.0, "u_max": 1.0},
    "plant": {"m": 100.0, "S": 0.5, "k_h": 1.5, "k_u": 310.0, "L_c": 50.0, "D_c": 0.02,
              "C_n": 1.0, "C_t": 0.1, "x_c": 45.0, "v_vg": 1.5, "v_wg": -1.0, "y0": -10.0,
              "v0": 0.0},
}


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


def system_structure(components: dict | None = None, parameters: dict | None = None,
                     name: str = "RovDepthControl") -> bytes:
    """The ``SystemStructure.ssd`` document: ours by default; ``components`` and
    ``parameters`` (as :data:`COMPONENTS` and :data:`PARAMETERS`) put another plant in."""
    components = COMPONENTS if components is None else components
    parameters = PARAMETERS if parameters is None else parameters
    root = ET.Element(_q(SSD, "SystemStructureDescription"), name=name, version="1.0")
    system = ET.SubElement(root, _q(SSD, "System"), name=name,
                           description="LFM depth regulator on the tethered ROV, paper section 5")
    elements = ET.SubElement(system, _q(SSD, "Elements"))
    for element, (fmu, connectors) in components.items():
        comp = ET.SubElement(elements, _q(SSD, "Component"), name=element,
                             source=f"resources/{fmu}", type="application/x-fmu-sharedlibrary")
        conns = ET.SubElement(comp, _q(SSD, "Connectors"))
        for cname, kind in connectors.items():
            ET.SubElement(ET.SubElement(conns, _q(SSD, "Connector"), name=cname, kind=kind),
                          _q(SSC, "Real"))
        binding = ET.SubElement(ET.SubElement(comp, _q(SSD, "ParameterBindings")),
                                _q(SSD, "ParameterBinding"))
        pset = ET.SubElement(ET.SubElement(binding, _q(SSD, "ParameterValues")),
                             _q(SSV, "ParameterSet"), version="1.0", name="paper")
        params = ET.SubElement(pset, _q(SSV, "Parameters"))
        for pname, value in parameters[element].items():
            p = ET.SubElement(params, _q(SSV, "Parameter"), name=pname)
            tag = "Integer" if isinstance(value, int) else "Real"
            ET.SubElement(p, _q(SSV, tag), value=repr(value))
    connections = ET.SubElement(system, _q(SSD, "Connections"))
    for a, ac, b, bc in CONNECTIONS:
        ET.SubElement(connections, _q(SSD, "Connection"), startElement=a, startConnector=ac,
                      endElement=b, endConnector=bc)
    # The fixed-step master for each tool that needs one named: OMSimulator (whose command
    # line refuses a system without it) and libcosim (OSP). OMSimulator's first: it reads
    # only the first ssc:Annotation of a system (Model::getSystemType, Model.cpp) and
    # aborted on ours ("Unable to add System") when libcosim's came first; libcosim and
    # ecos look for theirs by type, wherever it is. SSP 1.0 puts a system's annotations
    # after its connections.
    notes = ET.SubElement(system, _q(SSD, "Annotations"))
    oms = ET.SubElement(notes, _q(SSC, "Annotation"), type="org.openmodelica")
    ET.SubElement(ET.SubElement(ET.SubElement(oms, _q(OMS, "Annotations")),
                                _q(OMS, "SimulationInformation")),
                  _q(OMS, "FixedStepMaster"), description="oms-ma", stepSize=repr(STEP_SIZE))
    osp = ET.SubElement(notes, _q(SSC, "Annotation"), type="org.open-simulation-platform")
    ET.SubElement(ET.SubElement(osp, _q(OSP, "SimulationInformation")),
                  _q(OSP, "FixedStepMaster"), description="FixedStepAlgorithm",
                  stepSize=repr(STEP_SIZE))
    exp = ET.SubElement(root, _q(SSD, "DefaultExperiment"), startTime="0.0",
                        stopTime=repr(STOP_TIME))
    ET.SubElement(ET.SubElement(ET.SubElement(exp, _q(SSD, "Annotations")), _q(SSC, "Annotation"),
                                type="org.open-simulation-platform"),
                  _q(OSP, "FixedStepMaster"), stepSize=repr(STEP_SIZE))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def ssp_bytes(fmu_dir: Path, components: dict | None = None,
              parameters: dict | None = None) -> bytes:
    """The .ssp archive of the FMUs in ``fmu_dir``, reproducibly (the same bytes for the
    same FMUs); ``components``, ``parameters``: see :func:`system_structure`."""
    components = COMPONENTS if components is None else components
    entries = {"SystemStructure.ssd": system_structure(components, parameters)}
    for fmu, _ in components.values():
        entries[f"resources/{fmu}"] = (Path(fmu_dir) / fmu).read_bytes()
    return zip_bytes(entries)


def write_ssp(fmu_dir: Path, dest: Path) -> Path:
    """Write ``dest`` (an .ssp archive) from the FMUs in ``fmu_dir``, whole or not at all."""
    return publish(Path(dest), ssp_bytes(fmu_dir))
