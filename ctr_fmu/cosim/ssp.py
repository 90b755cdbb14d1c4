"""SSP 1.0 system files (System Structure and Parameterization) of the palpation scenario.

:func:`build_ssp` writes ``<name>.ssp``: a zip archive holding ``SystemStructure.ssd`` and, under
``resources/``, the three FMUs it names (robot, soft sphere, estimator) built for the scenario's
robot file, shape samples and sphere. The system description gives

* the units (``ssd:Component``, one per FMU) and their connectors;
* the connections: robot tip position -> sphere, sphere contact force -> robot tip force, robot
  base loads -> estimator readings, and the robot's ``readings_*`` outputs (the ``q_b`` its readings
  belong to) -> both the estimator's ``q_b`` and its ``readings_*`` inputs, a wiring that stays
  consistent under a Jacobi master (see :func:`ctr_fmu.cli.cosim.scenario_master`, ``wiring="readings"``);
* the parameter bindings (``ssv:ParameterSet`` inline): both model units in the spatial frame, the
  estimation method, the sphere's centre, radius and force coefficients;
* the default experiment: start, stop and, as an OSP annotation read by libcosim, the fixed
  communication step.

The robot's 2N ``q_b`` inputs (N: the robot file's tubes) are left open: they are the trajectory, which the master drives
(``ctr_fmu.cosim.osp`` overrides them at every step under libcosim).

:func:`system_description` writes the system description of any such system (the intervention's
closed loop too: :mod:`ctr_fmu.intervention.system`), :func:`parameter_set` a stand-alone SSV file,
and :func:`schema_errors` validates an archive against the SSP 1.0 XML schemas that fmpy ships.
"""

from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, indent, register_namespace, tostring

from .fmu import MODELS, build_fmu
from .variables import TIP_FORCE, TIP_POSITION, q_b_rows, readings_q_b_rows, tau_b_rows

__all__ = ["SCHEMAS", "UNITS", "build_ssp", "palpation_connections", "palpation_parameters", "parameter_set",
           "schema_errors", "system_description", "system_structure"]

_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
       "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
       "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
       "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}
UNITS = {"robot": "robot", "environment": "environment", "estimator": "estimator"}  # SSP element -> FMU unit
_SSV_TYPES = {str: "String", bool: "Boolean", int: "Integer", float: "Real"}


def _names(rows) -> list[str]:
    return [name for name, _, _ in rows]


def palpation_connections(n_tubes: int = 2) -> list[tuple[str, str, str, str]]:
    """``(start element, output, end element, input)`` of the palpation system of a robot of
    ``n_tubes`` tubes (its 2N base loads and base kinematics)."""
    readings_q_b = _names(readings_q_b_rows(n_tubes))
    links = [("robot", n, "environment", n) for n in _names(TIP_POSITION)]
    links += [("environment", n, "robot", n) for n in _names(TIP_FORCE)]
    links += [("robot", n, "estimator", n) for n in _names(tau_b_rows(n_tubes)) + readings_q_b]
    links += [("robot", paired, "estimator", name) for paired, name in zip(readings_q_b, _names(q_b_rows(n_tubes)))]
    return links


def palpation_parameters(scenario) -> dict[str, dict]:
    """The parameter values of each element for a :class:`~ctr_fmu.cli.cosim.Scenario` (SI)."""
    sphere = scenario.sphere
    environment = {f"centre_{c}_m": float(x) for c, x in zip("xyz", sphere.centre)}
    environment["radius_m"] = float(sphere.radius)
    environment |= {f"a{i}_N_per_m{i}": float(a) for i, a in enumerate(sphere.coefficients, start=1)}
    return {"robot": {"frame": "spatial"}, "environment": environment,
            "estimator": {"frame": "spatial", "method": scenario.method}}


def _qualified(tag: str) -> str:
    prefix, name = tag.split(":")
    return f"{{{_NS[prefix]}}}{name}"


def _parameters_element(parent, name: str, values: dict):
    """``ssv:ParameterSet`` ``name`` under ``parent`` (``None``: a root element), one
    ``ssv:Parameter`` per value (String, Boolean, Integer or Real by the Python type)."""
    q = _qualified
    attrs = {"version": "1.0", "name": name}
    pset = Element(q("ssv:ParameterSet"), attrs) if parent is None else SubElement(parent, q("ssv:ParameterSet"), attrs)
    params = SubElement(pset, q("ssv:Parameters"))
    for key, value in values.items():
        text = repr(value) if isinstance(value, float) else str(value).lower() if isinstance(value, bool) else str(value)
        SubElement(SubElement(params, q("ssv:Parameter"), name=key), q(f"ssv:{_SSV_TYPES[type(value)]}"), value=text)
    return pset


def parameter_set(name: str, values: dict) -> bytes:
    """A stand-alone SSV 1.0 file (``ssv:ParameterSet``) of ``values`` (name -> SI value)."""
    for prefix, uri in _NS.items():
        register_namespace(prefix, uri)
    root = _parameters_element(None, name, values)
    indent(root)
    return tostring(root, encoding="utf-8", xml_declaration=True)


def system_description(name: str, sources: dict[str, str], connections, parameters: dict[str, dict], stop_time: float,
                       step: float, open_inputs: dict[str, list[str]] | None = None,
                       open_outputs: dict[str, list[str]] | None = None) -> bytes:
    """``SystemStructure.ssd`` of a system: one ``ssd:Component`` per element of ``sources``
    (element -> FMU path in the archive), in that order, with a connector for every input and output
    of ``connections`` (``(start element, output, end element, input)``) and of ``open_inputs`` /
    ``open_outputs`` (element -> names: driven or read by the master), its ``parameters`` bound
    inline; the connections; the default experiment from 0 to ``stop_time`` s, and the fixed
    communication ``step`` (s) as an OSP annotation."""
    for prefix, uri in _NS.items():
        register_namespace(prefix, uri)
    q = _qualified
    open_inputs, open_outputs = open_inputs or {}, open_outputs or {}
    root = Element(q("ssd:SystemStructureDescription"), {"version": "1.0", "name": name})
    system = SubElement(root, q("ssd:System"), name=name)
    elements = SubElement(system, q("ssd:Elements"))
    for element, source in sources.items():
        comp = SubElement(elements, q("ssd:Component"), name=element, source=source,
                          type="application/x-fmu-sharedlibrary")
        connectors = SubElement(comp, q("ssd:Connectors"))
        inputs = [i for _, _, e, i in connections if e == element] + list(open_inputs.get(element, ()))
        outputs = [o for s, o, _, _ in connections if s == element] + list(open_outputs.get(element, ()))
        for key, kind in [(n, "input") for n in dict.fromkeys(inputs)] + [(n, "output") for n in dict.fromkeys(outputs)]:
            SubElement(SubElement(connectors, q("ssd:Connector"), name=key, kind=kind), q("ssc:Real"))
        if parameters.get(element):
            values = SubElement(SubElement(SubElement(comp, q("ssd:ParameterBindings")), q("ssd:ParameterBinding")),
                                q("ssd:ParameterValues"))
            _parameters_element(values, f"{element}-parameters", parameters[element])
    links = SubElement(system, q("ssd:Connections"))
    for start, out, end, inp in connections:
        SubElement(links, q("ssd:Connection"), startElement=start, startConnector=out, endElement=end, endConnector=inp)
    experiment = SubElement(root, q("ssd:DefaultExperiment"), startTime="0.0", stopTime=repr(float(stop_time)))
    annotation = SubElement(SubElement(experiment, q("ssd:Annotations")), q("ssc:Annotation"), type="com.opensimulationplatform")
    SubElement(SubElement(annotation, q("osp:Algorithm")), q("osp:FixedStepAlgorithm"), baseStepSize=repr(float(step)))
    indent(root)
    return tostring(root, encoding="utf-8", xml_declaration=True)


def system_structure(scenario, sources: dict[str, str]) -> bytes:
    """``SystemStructure.ssd`` of the palpation system; ``sources``: element -> FMU path in the archive."""
    return system_description(scenario.name, {element: sources[element] for element in UNITS},
                              palpation_connections(scenario.n_tubes), palpation_parameters(scenario), scenario.stop_time,
                              scenario.step, open_inputs={"robot": _names(q_b_rows(scenario.n_tubes))})


SCHEMAS = {".ssd": "SystemStructureDescription.xsd", ".ssv": "SystemStructureParameterValues.xsd"}


def schema_errors(ssp_path) -> list[str]:
    """Validate ``SystemStructure.ssd`` and every ``.ssv`` file of an SSP archive against the SSP 1.0
    XML schemas (the Modelica Association's XSDs, as shipped in fmpy's ``fmpy/ssp/schema``):
    ``"<file>:<line>: <message>"`` for every violation, empty if the archive is valid."""
    import fmpy
    from lxml import etree

    folder = Path(fmpy.__file__).parent / "ssp" / "schema"
    errors = []
    with zipfile.ZipFile(ssp_path) as z:
        names = [n for n in z.namelist() if Path(n).suffix in SCHEMAS]
        if "SystemStructure.ssd" not in names:
            errors.append("SystemStructure.ssd: missing from the archive")
        for name in names:
            schema = etree.XMLSchema(file=str(folder / SCHEMAS[Path(name).suffix]))
            if not schema.validate(etree.fromstring(z.read(name))):
                errors += [f"{name}:{e.line}: {e.message}" for e in schema.error_log]
    return errors


def build_ssp(scenario, dest) -> Path:
    """Build the three FMUs for ``scenario`` (a :class:`~ctr_fmu.cli.cosim.Scenario`) and write
    ``<dest>/<scenario name>.ssp`` holding them and ``SystemStructure.ssd``; returns its path."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    sources = {element: f"resources/{MODELS[unit]}.fmu" for element, unit in UNITS.items()}
    path = dest / f"{scenario.name}.ssp"
    with tempfile.TemporaryDirectory(prefix="ctr_fmu_ssp_") as tmp:
        fmus = {element: build_fmu(unit, scenario.robot_file, tmp, shape_samples=scenario.shape_samples,
                                   field_degree=len(scenario.sphere.coefficients)) for element, unit in UNITS.items()}
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", system_structure(scenario, sources))
            for element, fmu in fmus.items():
                z.write(fmu, arcname=sources[element])
    return path
