"""The closed loop as an SSP 1.0 package: ``models/HapticLoop.ssp``.

``write_ssp`` packs both FMUs under ``resources/`` with a ``SystemStructure.ssd`` describing the
loop of :mod:`tdpa.scenarios` (instances ``plant`` and ``controller``, the four
``CONNECTIONS``), one connector per input and output of each FMU (type and unit read from the
FMU's own model description, so the package never disagrees with the FMUs), the units, a
default experiment (0 to 3 s), the fixed master step of 1 ms as OMSimulator's annotation of the
system (``oms:FixedStepMaster``) and OSP's of the default experiment (``osp:FixedStepAlgorithm``,
which libcosim reads, so it needs no step of its own) and the fig6 parameters as an inline
``ParameterBinding`` on each component. The SSD is validated against the SSP 1.0 schemas that fmpy bundles
(``fmpy/ssp/schema``), the inline parameter sets against ``SystemStructureParameterValues.xsd``
(the SSD schema accepts any content there, ``processContents="lax"``), before the file is written.

The package is a plain zip; its entries have fixed time stamps and it carries
``resources/build_hash.txt`` (a hash of the SSD text and of both FMU files), so :func:`is_stale`
can tell whether it must be rewritten after an FMU changed.

Running it elsewhere (see ``docs/using-in-other-tools.md``)::

    from fmpy.ssp.simulation import simulate_ssp
    from tdpa.build.ssp import fmpy_parameter_set
    result = simulate_ssp("models/HapticLoop.ssp", stop_time=3.0, step_size=1e-3,
                          parameter_set=fmpy_parameter_set())   # fmpy ignores inline bindings

    from libcosimpy.CosimExecution import CosimExecution
    execution = CosimExecution.from_ssp_file("models/HapticLoop.ssp")  # the step: 1 ms, from the SSD
"""
from __future__ import annotations

import hashlib
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Mapping
from xml.etree import ElementTree as ET

from tdpa.build.common import HASH_ENTRY, ZIP_DATE, atomic_output, stored_hash, xml_literal
from tdpa.loop import CONNECTIONS, FMU_FILES, ORDER
from tdpa.scenarios import SAMPLE_TIME_S, STOP_TIME_S, get_scenario, split_name

if TYPE_CHECKING:
    from fmpy.ssp.ssd import ParameterSet

__all__ = [
    "SSP_NAME",
    "SSD_ENTRY",
    "HASH_ENTRY",
    "NS",
    "fig6_parameters",
    "ssd_text",
    "validate_ssd",
    "write_ssp",
    "is_stale",
    "PARAMETER_SET",
    "read_inline_parameters",
    "fmpy_parameter_set",
    "master_step",
]

SSP_NAME = "HapticLoop.ssp"
SSD_ENTRY = "SystemStructure.ssd"
SYSTEM_NAME = "HapticLoop"
# every component's inline parameter set has this one name, so a tool asked for a named set
# (libcosim's named parameter sets, `--parameterSet fig6`) selects the whole scenario
PARAMETER_SET = "fig6"
# instance name -> FMU file (in the models folder and under resources/ in the package)

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    # the tools' own annotations of the master step (libcosim matches the prefixes literally)
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)

_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def fig6_parameters() -> dict[str, float | bool]:
    """The fig6 experiment as ``{"instance.variable": value}``: the scenario's start values plus
    the wall stiffness and the PC switch it runs with (the FMU defaults), stated explicitly so the
    package is self-describing."""
    from tdpa.fmu_src.tdpa_excalibur_core import PARAMETER_SPECS
    from tdpa.fmu_src.tdpa_passivity_core import PassivityParams

    k_wall = next(s.default for s in PARAMETER_SPECS if s.name == "k_wall")
    return {"plant.k_wall": float(k_wall), "controller.pc_enabled": PassivityParams().pc_enabled,
            **get_scenario("fig6").start_values}


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _read_md(path: Path):
    from fmpy import read_model_description

    return read_model_description(str(path), validate=False)


def _split(parameters: Mapping[str, object]) -> dict[str, dict[str, object]]:
    per_instance: dict[str, dict[str, object]] = {name: {} for name in ORDER}
    for key, value in parameters.items():
        inst, var = split_name(key)
        per_instance[inst][var] = value
    return per_instance


def ssd_text(models_dir: Path | str = "models", parameters: Mapping[str, object] | None = None, *,
             fmu_files: Mapping[str, str] | None = None) -> str:
    """The ``SystemStructure.ssd`` of the loop (connectors from the FMUs in ``models_dir``;
    ``fmu_files``: ``{instance: FMU file name}``, default :data:`tdpa.experiments.FMU_FILES`)."""
    models_dir = Path(models_dir)
    files = _files(fmu_files)
    parameters = fig6_parameters() if parameters is None else dict(parameters)
    per_instance = _split(parameters)
    mds = {name: _read_md(models_dir / files[name]) for name in ORDER}

    root = ET.Element(_q("ssd", "SystemStructureDescription"),
                      {"version": "1.0", "name": SYSTEM_NAME,
                       "description": "Haptic wall contact with time domain passivity control "
                                      "(Kim & Hannaford 2001): ExcaliburWall plant + "
                                      "PassivityController, fig6 parameters",
                       "generationTool": "tdpa-fmu tdpa.build.ssp"})
    system = ET.SubElement(root, _q("ssd", "System"), {"name": SYSTEM_NAME})
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    used_units: set[str] = set()
    unit_defs = {}
    for name in ORDER:
        md = mds[name]
        for u in md.unitDefinitions:
            unit_defs[u.name] = u
        comp = ET.SubElement(elements, _q("ssd", "Component"),
                             {"name": name, "type": "application/x-fmu-sharedlibrary",
                              "source": f"resources/{files[name]}"})
        connectors = ET.SubElement(comp, _q("ssd", "Connectors"))
        variables = {v.name: v for v in md.modelVariables}
        for v in md.modelVariables:
            if v.causality not in ("input", "output"):
                continue
            c = ET.SubElement(connectors, _q("ssd", "Connector"), {"name": v.name, "kind": v.causality})
            attrs = {}
            if v.type == "Real" and v.unit:
                attrs["unit"] = v.unit
                used_units.add(v.unit)
            ET.SubElement(c, _q("ssc", v.type), attrs)
        values = per_instance[name]
        if values:
            bindings = ET.SubElement(comp, _q("ssd", "ParameterBindings"))
            binding = ET.SubElement(bindings, _q("ssd", "ParameterBinding"))
            pv = ET.SubElement(binding, _q("ssd", "ParameterValues"))
            pset = ET.SubElement(pv, _q("ssv", "ParameterSet"), {"version": "1.0", "name": PARAMETER_SET})
            params = ET.SubElement(pset, _q("ssv", "Parameters"))
            for var_name, value in values.items():
                v = variables.get(var_name)
                if v is None or v.causality != "parameter":
                    raise KeyError(f"parameter '{name}.{var_name}': {files[name]} has no "
                                   "parameter of that name")
                p = ET.SubElement(params, _q("ssv", "Parameter"), {"name": var_name})
                if v.type == "Real":
                    attrs = {"value": xml_literal(float(value))}
                    if v.unit:
                        attrs["unit"] = v.unit
                        used_units.add(v.unit)
                elif v.type == "Boolean":
                    attrs = {"value": xml_literal(bool(value))}
                else:
                    attrs = {"value": str(int(value))}
                ET.SubElement(p, _q("ssv", v.type), attrs)
    connections = ET.SubElement(system, _q("ssd", "Connections"))
    for text in CONNECTIONS:
        src, dst = (s.strip() for s in text.split("->"))
        (se, sc), (de, dc) = src.split("."), dst.split(".")
        for elem, conn in ((se, sc), (de, dc)):
            kinds = {v.name: v.causality for v in mds[elem].modelVariables}
            if kinds.get(conn) not in ("input", "output"):
                raise KeyError(f"connection {text!r}: {elem}.{conn} is not an input or output")
        ET.SubElement(connections, _q("ssd", "Connection"),
                      {"startElement": se, "startConnector": sc, "endElement": de, "endConnector": dc})
    units = ET.SubElement(root, _q("ssd", "Units"))
    for unit_name in sorted(used_units):
        u = ET.SubElement(units, _q("ssc", "Unit"), {"name": unit_name})
        base = unit_defs[unit_name].baseUnit
        exps = {k: str(getattr(base, k)) for k in _BASE_UNITS if getattr(base, k, 0)}
        ET.SubElement(u, _q("ssc", "BaseUnit"), exps)
    _annotate_system_step(system)
    experiment = ET.SubElement(root, _q("ssd", "DefaultExperiment"),
                               {"startTime": "0.0", "stopTime": xml_literal(STOP_TIME_S)})
    _annotate_experiment_step(experiment)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _annotation(parent: ET.Element, annotation_type: str) -> ET.Element:
    annotations = ET.SubElement(parent, _q("ssd", "Annotations"))
    return ET.SubElement(annotations, _q("ssc", "Annotation"), {"type": annotation_type})


def _annotate_system_step(system: ET.Element) -> None:
    """OMSimulator's fixed-step master with the loop's 1 ms (the System's last child)."""
    info = ET.SubElement(ET.SubElement(_annotation(system, "org.openmodelica"), _q("oms", "Annotations")),
                         _q("oms", "SimulationInformation"))
    ET.SubElement(info, _q("oms", "FixedStepMaster"), {"description": "oms-ma", "stepSize": xml_literal(SAMPLE_TIME_S)})


def _annotate_experiment_step(experiment: ET.Element) -> None:
    """OSP's (libcosim's) fixed-step algorithm with the loop's 1 ms base step."""
    algorithm = ET.SubElement(_annotation(experiment, "com.opensimulationplatform"), _q("osp", "Algorithm"))
    ET.SubElement(algorithm, _q("osp", "FixedStepAlgorithm"), {"baseStepSize": xml_literal(SAMPLE_TIME_S)})


def master_step(text: str | bytes) -> dict[str, float]:
    """The master step each tool's annotation of an SSD gives, ``{"org.openmodelica": s,
    "com.opensimulationplatform": s}`` (a tool absent: no entry)."""
    root = ET.fromstring(text)
    found = {}
    for elem in root.iter(_q("oms", "FixedStepMaster")):
        found["org.openmodelica"] = float(elem.get("stepSize"))
    for elem in root.iter(_q("osp", "FixedStepAlgorithm")):
        found["com.opensimulationplatform"] = float(elem.get("baseStepSize"))
    return found


def validate_ssd(text: str | bytes) -> list[str]:
    """Problems found validating an SSD against fmpy's bundled SSP 1.0 schemas (``[]``: valid).

    The SSD is checked against ``SystemStructureDescription.xsd``; each inline
    ``ssv:ParameterSet`` against ``SystemStructureParameterValues.xsd`` (the SSD schema only
    checks it laxly)."""
    import fmpy.ssp
    from lxml import etree

    schema_dir = Path(fmpy.ssp.__file__).parent / "schema"
    data = text.encode("utf-8") if isinstance(text, str) else text
    root = etree.fromstring(data)
    problems = []
    for xsd, elements in (("SystemStructureDescription.xsd", [root]),
                          ("SystemStructureParameterValues.xsd",
                           root.findall(".//ssd:ParameterValues/ssv:ParameterSet", namespaces=NS))):
        schema = etree.XMLSchema(file=str(schema_dir / xsd))
        for element in elements:
            if not schema.validate(element):
                problems += [f"{xsd}: line {e.line}: {e.message}" for e in schema.error_log]
    return problems


def _digest(ssd: str, fmu_paths: list[Path]) -> str:
    h = hashlib.sha256(ssd.encode("utf-8") + b"\0")
    for p in fmu_paths:
        h.update(p.name.encode() + b"\0" + hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def _files(fmu_files: Mapping[str, str] | None) -> Mapping[str, str]:
    return FMU_FILES if fmu_files is None else fmu_files


def _fmu_paths(models_dir: Path, fmu_files: Mapping[str, str] | None = None) -> list[Path]:
    return [models_dir / _files(fmu_files)[name] for name in ORDER]


def is_stale(path: Path | str, *, models_dir: Path | str = "models",
             parameters: Mapping[str, object] | None = None, fmu_files: Mapping[str, str] | None = None) -> bool:
    """True when the package at ``path`` is missing or was written from other FMUs/parameters."""
    models_dir = Path(models_dir)
    stored = stored_hash(Path(path))
    if stored is None:
        return True
    return stored != _digest(ssd_text(models_dir, parameters, fmu_files=fmu_files),
                             _fmu_paths(models_dir, fmu_files))


def write_ssp(path: Path | str = Path("models") / SSP_NAME, *, models_dir: Path | str = "models",
              parameters: Mapping[str, object] | None = None, fmu_files: Mapping[str, str] | None = None) -> Path:
    """Write the SSP package of the loop to ``path``; returns ``path``.

    Parameters:
        path        the ``.ssp`` file to write (atomically: written next to it, then renamed)
        models_dir  folder holding ``ExcaliburWall.fmu`` and ``PassivityController.fmu``
        parameters  ``{"instance.variable": value}`` for the inline parameter bindings
                    (default: :func:`fig6_parameters`)
        fmu_files   ``{instance: FMU file name}`` in ``models_dir`` (default: the pythonfmu
                    FMUs, :data:`tdpa.experiments.FMU_FILES`; the native loop:
                    ``tdpa.experiments.fmu_files("native", "native")``)

    Raises ``ValueError`` when the SSD fails schema validation, ``KeyError`` for an unknown
    parameter, ``FileNotFoundError`` for a missing FMU.
    """
    path = Path(path)
    models_dir = Path(models_dir)
    ssd = ssd_text(models_dir, parameters, fmu_files=fmu_files)
    problems = validate_ssd(ssd)
    if problems:
        raise ValueError(f"{SSD_ENTRY} failed SSP schema validation:\n  " + "\n  ".join(problems))
    fmus = _fmu_paths(models_dir, fmu_files)
    digest = _digest(ssd, fmus)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as partial:
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr(zipfile.ZipInfo(SSD_ENTRY, ZIP_DATE), ssd, compress_type=zipfile.ZIP_DEFLATED)
            for fmu in fmus:
                # FMUs are zips already: stored as they are
                zf.writestr(zipfile.ZipInfo(f"resources/{fmu.name}", ZIP_DATE), fmu.read_bytes(),
                            compress_type=zipfile.ZIP_STORED)
            zf.writestr(zipfile.ZipInfo(HASH_ENTRY, ZIP_DATE), digest + "\n",
                        compress_type=zipfile.ZIP_DEFLATED)
    return path


def read_inline_parameters(path: Path | str, *, parameter_set: str | None = None) -> dict[str, float | int | bool]:
    """The inline parameter bindings of a package as ``{"component.variable": value}`` (typed);
    with ``parameter_set``, only the sets of that name, as a tool selecting a named set sees them."""
    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read(SSD_ENTRY))
    out: dict[str, float | int | bool] = {}
    for comp in root.iterfind(".//ssd:Elements/ssd:Component", NS):
        name = comp.get("name")
        for pset in comp.iterfind("ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/"
                                  "ssv:ParameterSet", NS):
            if parameter_set is not None and pset.get("name") != parameter_set:
                continue
            for p in pset.iterfind("ssv:Parameters/ssv:Parameter", NS):
                (typed,) = list(p)
                kind = typed.tag.rpartition("}")[2]
                text = typed.get("value")
                value = (float(text) if kind == "Real" else text.strip() in ("true", "1") if kind == "Boolean"
                         else int(text))
                out[f"{name}.{p.get('name')}"] = value
    return out


def fmpy_parameter_set(parameters: Mapping[str, object] | None = None, *,
                       ssp_path: Path | str | None = None) -> ParameterSet:
    """An ``fmpy.ssp.ssd.ParameterSet`` for ``simulate_ssp(..., parameter_set=...)``.

    fmpy 0.3.32 ignores the package's inline bindings and applies only this argument (after
    ``fmi2SetupExperiment``, before ``fmi2EnterInitializationMode``). Values stay typed: fmpy
    converts a Boolean with ``value != 0.0``, so the string ``"false"`` would become true.

    Parameters:
        parameters  ``{"component.variable": value}`` (default: :func:`fig6_parameters`)
        ssp_path    take the values from this package's inline bindings instead
    """
    from fmpy.ssp.ssd import Parameter, ParameterSet

    if ssp_path is not None:
        parameters = read_inline_parameters(ssp_path)
    elif parameters is None:
        parameters = fig6_parameters()
    pset = ParameterSet(name=PARAMETER_SET)
    for key, value in parameters.items():
        kind = "Boolean" if isinstance(value, bool) else "Integer" if isinstance(value, int) else "Real"
        pset.parameters.append(Parameter(name=key, type=kind, value=value))
    return pset
