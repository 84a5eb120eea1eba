"""A scenario's FMU plant out as SSP (System Structure and Parameterization 1.0).

:func:`export_ssp` writes one ``.ssp`` archive: ``SystemStructure.ssd`` and ``resources/<FMU>``
for every FMU component of the scenario, the connections between them, and the parameter values
the scenario gives them (those that differ from the FMU's start values), so that another tool
(libcosim's ``CosimExecution.from_ssp_file``, OMSimulator, ...) runs the same plant:

- one ``ssd:Component`` per FMU component, ``source="resources/<name>.fmu"``, with the
  connectors its connections use (``kind`` input or output, the type as ``ssc:Real``,
  ``ssc:Integer``, ``ssc:Boolean``, ``ssc:String`` or ``ssc:Enumeration``);
- the parameters inline (``ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/
  ssv:ParameterSet``): Real, Integer, Boolean, String, and Enumeration by item name;
- each component's period as an Open Simulation Platform step-size hint
  (``osp:StepSizeHint``), the greatest common divisor of the periods as the fixed-step base step
  and the scenario's duration as the stop time (``ssd:DefaultExperiment``).

What SSP cannot carry is said in :attr:`SspExport.notes` and the export goes on without it:
inputs fed by components that are not FMUs (controllers, setpoint generators: left open, at the
FMU's start values unless the importer drives them), ``delay:`` on a connection, ``offset:``.
The twin's own run of the same plant is :func:`plant_scenario_text`: the scenario with its
non-FMU components and their connections removed.

libcosim 0.0.6 reads the subset written here, with two limits of its own: it ignores FMI 2.0
Enumeration variables and cannot read an ``ssv:Enumeration``, so an Enumeration parameter set to
something other than its start value does not reach it (a note says so).
"""

from __future__ import annotations

import math
import os
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from twin.core.component import ParamSpec, PortSpec
from twin.core.errors import TwinError
from twin.core.yamlfile import parse_yaml
from twin.fmu.build import ensure_built
from twin.scenario.model import ComponentDecl, Scenario

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
OSP_ANNOTATION = "com.opensimulationplatform"
SSD_NAME = "SystemStructure.ssd"
FMU_MIME = "application/x-fmu-sharedlibrary"
# libcosim reads the file with the prefixes as written: keep these four
for _prefix, _uri in (("ssd", SSD_NS), ("ssc", SSC_NS), ("ssv", SSV_NS), ("osp", OSP_NS)):
    ET.register_namespace(_prefix, _uri)

_SSC_TYPES = {
    "real": "Real",
    "integer": "Integer",
    "boolean": "Boolean",
    "string": "String",
    "enumeration": "Enumeration",
}


class SspError(TwinError):
    """A scenario cannot be exported as SSP."""


@dataclass(frozen=True)
class SspExport:
    """What :func:`export_ssp` wrote.

    Attributes
    ----------
    path : Path
        The ``.ssp`` archive.
    components : tuple of str
        The FMU components, in scenario order.
    connections : tuple of str
        ``a.port -> b.port`` between them, as exported (one per variable).
    parameters : dict
        ``{component: {parameter: value}}`` written into the SSD.
    open_inputs : tuple of str
        FMU inputs fed by a component that is not exported: ``"plant.u <- source.u"``.
    notes : tuple of str
        What the SSP does not carry, one line each.
    """

    path: Path
    components: tuple[str, ...]
    connections: tuple[str, ...]
    parameters: dict[str, dict[str, Any]]
    open_inputs: tuple[str, ...]
    notes: tuple[str, ...]


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


def _variables(port: PortSpec) -> list[tuple[str, str]]:
    """The FMU variable name and kind of each field of an FMU port (inverse of the grouping in
    twin.fmu: ``port.field``, or the plain name for a one-field ``value`` port)."""
    out = []
    for field, kind in zip(port.fields, port.field_kinds, strict=True):
        base, bracket, index = field.partition("[")
        name = port.name if base == "value" else f"{port.name}.{base}"
        out.append((name + (bracket + index if bracket else ""), kind))
    return out


def _seconds(t_ns: int) -> str:
    return repr(t_ns / 1e9)


def _parameter_element(parent: ET.Element, spec: ParamSpec, value: Any) -> None:
    parameter = ET.SubElement(parent, _q(SSV_NS, "Parameter"), name=spec.name)
    if spec.kind == "float":
        ET.SubElement(parameter, _q(SSV_NS, "Real"), value=repr(float(value)))
    elif spec.kind == "int":
        ET.SubElement(parameter, _q(SSV_NS, "Integer"), value=str(int(value)))
    elif spec.kind == "bool":
        ET.SubElement(parameter, _q(SSV_NS, "Boolean"), value="true" if value else "false")
    elif spec.choices is not None:
        ET.SubElement(parameter, _q(SSV_NS, "Enumeration"), value=str(value))
    else:
        ET.SubElement(parameter, _q(SSV_NS, "String"), value=str(value))


def _changed_parameters(decl: ComponentDecl) -> dict[str, Any]:
    defaults = {p.name: p for p in decl.interface.parameters}
    return {
        key: value
        for key, value in decl.params.items()
        if key in defaults and value != defaults[key].default
    }


def build_ssd(scenario: Scenario) -> tuple[ET.ElementTree, SspExport]:
    """The SSD of a scenario's FMU plant and what it holds (``path`` left empty).

    Raises
    ------
    SspError
        The scenario has no FMU components, or an FMU parameter is an array (SSP 1.0 has none).
    """
    fmus = [d for d in scenario.components if d.kind == "fmu"]
    if not fmus:
        raise SspError(f"{scenario.path}: expected FMU components to export, found none")
    names = {d.name for d in fmus}
    notes: list[str] = []
    open_inputs: list[str] = []
    links: list[tuple[str, str, str, str, str]] = []  # (src, var, dst, var, kind)
    used: dict[str, dict[str, tuple[str, str]]] = {d.name: {} for d in fmus}
    for conn in scenario.connections:
        if conn.dst not in names:
            continue
        if conn.src not in names:
            open_inputs.append(f"{conn.dst}.{conn.dst_port} <- {conn.src}.{conn.src_port}")
            continue
        out_port = scenario.component(conn.src).interface.output(conn.src_port)
        in_port = scenario.component(conn.dst).interface.input(conn.dst_port)
        assert out_port is not None and in_port is not None
        if conn.delay_ns:
            notes.append(f"'{conn.text}': SSP has no delay; exported without its delay")
        for (out_var, kind), (in_var, in_kind) in zip(
            _variables(out_port), _variables(in_port), strict=True
        ):
            used[conn.src][out_var] = ("output", kind)
            used[conn.dst][in_var] = ("input", in_kind)
            links.append((conn.src, out_var, conn.dst, in_var, kind))
    if open_inputs:
        notes.append(
            "inputs fed by components that are not FMUs are left open (the FMU's start values "
            "unless the importer drives them): " + ", ".join(open_inputs)
        )
    for decl in fmus:
        if decl.offset_ns:
            notes.append(
                f"{decl.name}: SSP has no offset; exported without its offset "
                f"({_seconds(decl.offset_ns)} s)"
            )
    periods = [d.period_ns for d in fmus]
    base_ns = math.gcd(*periods)

    root = ET.Element(_q(SSD_NS, "SystemStructureDescription"), name=scenario.name, version="1.0")
    system = ET.SubElement(
        root,
        _q(SSD_NS, "System"),
        name="plant",
        description=f"the FMU plant of {scenario.name} (exported by needle-twin)",
    )
    elements = ET.SubElement(system, _q(SSD_NS, "Elements"))
    parameters: dict[str, dict[str, Any]] = {}
    for decl in fmus:
        component = ET.SubElement(
            elements,
            _q(SSD_NS, "Component"),
            name=decl.name,
            type=FMU_MIME,
            source=f"resources/{decl.name}.fmu",
        )
        if used[decl.name]:
            connectors = ET.SubElement(component, _q(SSD_NS, "Connectors"))
            for var, (kind, field_kind) in used[decl.name].items():
                connector = ET.SubElement(connectors, _q(SSD_NS, "Connector"), name=var, kind=kind)
                ET.SubElement(connector, _q(SSC_NS, _SSC_TYPES[field_kind]))
        changed = _changed_parameters(decl)
        if changed:
            specs = {p.name: p for p in decl.interface.parameters}
            for key in changed:
                if specs[key].kind == "list":
                    raise SspError(
                        f"{decl.name}.{key}: an array parameter cannot be written into SSP 1.0"
                    )
                if specs[key].choices is not None:
                    notes.append(
                        f"{decl.name}.{key} = {changed[key]!r} is an Enumeration: SSP carries it "
                        "by item name; libcosim 0.0.6 cannot set it"
                    )
            bindings = ET.SubElement(component, _q(SSD_NS, "ParameterBindings"))
            binding = ET.SubElement(bindings, _q(SSD_NS, "ParameterBinding"))
            values = ET.SubElement(binding, _q(SSD_NS, "ParameterValues"))
            parameter_set = ET.SubElement(
                values, _q(SSV_NS, "ParameterSet"), version="1.0", name=f"{decl.name}-parameters"
            )
            listed = ET.SubElement(parameter_set, _q(SSV_NS, "Parameters"))
            for key, value in changed.items():
                _parameter_element(listed, specs[key], value)
            parameters[decl.name] = changed
        annotations = ET.SubElement(component, _q(SSD_NS, "Annotations"))
        annotation = ET.SubElement(annotations, _q(SSC_NS, "Annotation"), type=OSP_ANNOTATION)
        ET.SubElement(annotation, _q(OSP_NS, "StepSizeHint"), value=_seconds(decl.period_ns))
    if links:
        connections = ET.SubElement(system, _q(SSD_NS, "Connections"))
        for src, out_var, dst, in_var, _ in links:
            ET.SubElement(
                connections,
                _q(SSD_NS, "Connection"),
                startElement=src,
                startConnector=out_var,
                endElement=dst,
                endConnector=in_var,
            )
    experiment = ET.SubElement(
        root,
        _q(SSD_NS, "DefaultExperiment"),
        startTime="0.0",
        stopTime=_seconds(scenario.duration_ns),
    )
    annotations = ET.SubElement(experiment, _q(SSD_NS, "Annotations"))
    annotation = ET.SubElement(annotations, _q(SSC_NS, "Annotation"), type=OSP_ANNOTATION)
    algorithm = ET.SubElement(annotation, _q(OSP_NS, "Algorithm"))
    ET.SubElement(algorithm, _q(OSP_NS, "FixedStepAlgorithm"), baseStepSize=_seconds(base_ns))
    ET.indent(root)
    export = SspExport(
        Path(),
        tuple(d.name for d in fmus),
        tuple(f"{s}.{o} -> {d}.{i}" for s, o, d, i, _ in links),
        parameters,
        tuple(open_inputs),
        tuple(notes),
    )
    return ET.ElementTree(root), export


def _fmu_entries(decl: ComponentDecl) -> list[tuple[str, Path | bytes]]:
    """The archive entries of one FMU: the ``.fmu`` file, or an FMU folder zipped."""
    source = Path(decl.source)
    name = f"resources/{decl.name}.fmu"
    if not source.is_dir():
        return [(name, ensure_built(source))]
    with tempfile.SpooledTemporaryFile() as buffer:
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as zf:
            for file in sorted(p for p in source.rglob("*") if p.is_file()):
                zf.write(file, file.relative_to(source).as_posix())
        buffer.seek(0)
        return [(name, buffer.read())]


def export_ssp(scenario: Scenario, path: str | Path) -> SspExport:
    """Write the scenario's FMU plant as an SSP archive (see the module docstring).

    The archive is written to a temporary file beside ``path`` and moved into place.

    Raises
    ------
    SspError
        See :func:`build_ssd`; or the file cannot be written.
    """
    path = Path(path)
    if path.suffix != ".ssp":
        raise SspError(f"--ssp {path}: expected a file name ending in .ssp")
    tree, export = build_ssd(scenario)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".ssp")
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr(
                SSD_NAME, ET.tostring(tree.getroot(), encoding="utf-8", xml_declaration=True)
            )
            for decl in scenario.components:
                if decl.kind == "fmu":
                    for name, data in _fmu_entries(decl):
                        if isinstance(data, Path):
                            zf.write(data, name)
                        else:
                            zf.writestr(name, data)
        os.replace(tmp, path)
    except OSError as exc:
        raise SspError(f"cannot write {path}: {exc}") from None
    finally:
        tmp.unlink(missing_ok=True)
    return SspExport(
        path.resolve(),
        export.components,
        export.connections,
        export.parameters,
        export.open_inputs,
        export.notes,
    )


def plant_scenario_text(scenario: Scenario) -> str:
    """The scenario with only its FMU components and the connections among them: the twin's
    own run of the plant that :func:`export_ssp` writes (inputs from elsewhere held at their
    start values). FMU paths are made absolute, so the text runs from any folder."""
    data, _ = parse_yaml(scenario.text, str(scenario.path))
    fmus = {d.name: d for d in scenario.components if d.kind == "fmu"}
    components = {}
    for name, spec in (data.get("components") or {}).items():
        if name in fmus:
            entry = dict(spec)
            entry["fmu"] = fmus[name].source
            entry.pop("source", None)
            components[name] = entry
    connections = [
        (c.text if not c.delay_ns else {c.text: {"delay": f"{c.delay_ns} ns"}})
        for c in scenario.connections
        if c.src in fmus and c.dst in fmus
    ]
    plant: dict[str, Any] = {
        "name": f"{scenario.name}-plant",
        "description": f"the FMU plant of {scenario.name}",
        "duration": f"{scenario.duration_ns} ns",
        "seed": scenario.seed,
        "components": components,
        "connections": connections,
    }
    return yaml.safe_dump(plant, sort_keys=False)


def check_ssd(xml: bytes) -> list[str]:
    """Structural problems of an SSD as :func:`export_ssp` writes it (empty: none).

    Not the SSP schema itself (the tests validate against the official SSP 1.0 XSDs, which the
    twin does not ship): the rules of SSP 1.0 that this subset relies on and what the schema
    cannot say, checked by hand: the root element and its ``name`` and ``version="1.0"``,
    the order of the root's and the components' children, each connector's ``kind`` and its one
    type element, connections naming existing elements and connectors, parameter sets with
    ``version`` and one typed value per parameter.
    """
    problems: list[str] = []
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        return [f"malformed XML: {exc}"]
    if root.tag != _q(SSD_NS, "SystemStructureDescription"):
        return [f"root element: expected ssd:SystemStructureDescription, got {root.tag}"]
    if root.get("version") != "1.0" or not root.get("name"):
        problems.append("root: expected name and version='1.0'")
    order = ["System", "Enumerations", "Units", "DefaultExperiment", "MetaData", "Annotations"]
    problems += _ordered(root, order, "root")
    system = root.find(_q(SSD_NS, "System"))
    if system is None or not system.get("name"):
        return [*problems, "expected one named ssd:System"]
    problems += _ordered(
        system,
        [
            "Connectors",
            "ElementGeometry",
            "ParameterBindings",
            "Elements",
            "Connections",
            "Annotations",
        ],
        "system",
    )
    connectors: dict[tuple[str, str], str] = {}
    for component in system.iter(_q(SSD_NS, "Component")):
        name = component.get("name") or ""
        if not name or not component.get("source"):
            problems.append(f"component {name!r}: expected name and source")
        problems += _ordered(
            component, ["Connectors", "ElementGeometry", "ParameterBindings", "Annotations"], name
        )
        for connector in component.iter(_q(SSD_NS, "Connector")):
            kind = connector.get("kind")
            if kind not in ("input", "output", "parameter", "calculatedParameter", "inout"):
                problems.append(f"{name}.{connector.get('name')}: bad kind {kind!r}")
            types = [c for c in connector if c.tag.startswith(f"{{{SSC_NS}}}")]
            if len(types) != 1 or types[0].tag.split("}")[1] not in _SSC_TYPES.values():
                problems.append(f"{name}.{connector.get('name')}: expected one ssc type element")
            connectors[(name, connector.get("name") or "")] = kind or ""
        for parameter_set in component.iter(_q(SSV_NS, "ParameterSet")):
            if parameter_set.get("version") != "1.0" or not parameter_set.get("name"):
                problems.append(f"{name}: parameter set without name and version='1.0'")
            for parameter in parameter_set.iter(_q(SSV_NS, "Parameter")):
                if not parameter.get("name") or len(list(parameter)) != 1:
                    problems.append(f"{name}: parameter needs a name and one value element")
                elif list(parameter)[0].get("value") is None:
                    problems.append(f"{name}.{parameter.get('name')}: value element without value")
    for connection in system.iter(_q(SSD_NS, "Connection")):
        start = (connection.get("startElement") or "", connection.get("startConnector") or "")
        end = (connection.get("endElement") or "", connection.get("endConnector") or "")
        for where, want in ((start, "output"), (end, "input")):
            if connectors.get(where) != want:
                problems.append(f"connection end {'.'.join(where)}: expected an {want} connector")
    experiment = root.find(_q(SSD_NS, "DefaultExperiment"))
    if experiment is not None:
        for attribute in ("startTime", "stopTime"):
            value = experiment.get(attribute)
            if value is not None and not _is_float(value):
                problems.append(f"DefaultExperiment.{attribute}: expected a number, got {value!r}")
    return problems


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _ordered(element: ET.Element, order: list[str], where: str) -> list[str]:
    """Problems with the order of an element's ssd children (others are not checked)."""
    seen = [c.tag.split("}")[1] for c in element if c.tag.startswith(f"{{{SSD_NS}}}")]
    known = [t for t in seen if t in order]
    if known != sorted(known, key=order.index):
        return [f"{where}: children out of order: {', '.join(seen)} (expected {', '.join(order)})"]
    unknown = [t for t in seen if t not in order]
    return [f"{where}: unexpected element ssd:{t}" for t in unknown]


def step_size_ns(scenario: Scenario) -> int:
    """The fixed-step base step of the exported plant: the gcd of the FMU periods, ns."""
    return math.gcd(*(d.period_ns for d in scenario.components if d.kind == "fmu"))
