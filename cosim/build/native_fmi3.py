"""Build native models as FMI 3.0 co-simulation FMUs: ``PassivityControllerFMI3.fmu`` from the
same table and ``model.c`` as the FMI 2.0 one (:mod:`tdpa.build.native`), with the FMI 3 glue
``fmu_src/native/fmi3_glue.c``.

The FMI 3 interface: the table's variables with the same value references (Real as Float64,
Integer as Int32), the independent variable ``time`` after them, ``instantiationToken`` from
:func:`tdpa.build.native_model.model_token`, ``fixedInternalStepSize`` = the model's ``fixed_step``
(a communication step of n fixed steps runs n samples with the inputs held; any other step size
is refused; see the glue's header comment), FMU state get/set/serialise. No event mode, clocks
or Scheduled Execution: the controller is one synchronous sampled loop, so clocks would add a
second way to say "every 1 ms" and nothing a host could use.
"""
from __future__ import annotations

import hashlib
import inspect
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from tdpa.build import targets
from tdpa.build.common import HASH_ENTRY, ZIP_DATE, FmuBuildError, atomic_output
from tdpa.build.fmu_docs import DOC_ENTRY, markdown_html
from tdpa.build.model_structure import PROJECT_VERSION
from tdpa.build.native import (
    build_description_xml,
    build_native_model,
    build_when_stale,
    compile_binaries,
    compile_library,
    compiler_parts,
    compilers_here,
    find_compiler,
    fmi_include_dir,
    skipped_platforms_line,
    unit_definitions,
    xml_bytes,
    zip_entry,
)
from tdpa.build.native_facts import (
    FMI3_TARGETS,
    LOG_CATEGORIES,
    NATIVE_FMI3_NAME,
    c_files,
    controller_model,
    fmu_sources,
    start_text,
    start_values,
)
from tdpa.build.native_model import NativeModel, fmi_ranges, model_token
from tdpa.build.readmes import native_readme_text

__all__ = ["FMI3_PLATFORM", "FMI3_TARGETS", "model_description3_xml", "hash_inputs3", "build_native_model3",
           "build_native3", "build_native_pair", "build_native_controllers"]

FMI3_PLATFORM = targets.HOST.name  # the machine's own platform tuple
_FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
LOG_CATEGORIES3 = (
    ("logStatusWarning", "Warnings (fmi3Warning): a communication step of several fixed internal steps, once."),
    ("logStatusDiscard", "Refused steps (fmi3Discard): an input or result not finite or beyond 1e100."),
    ("logStatusError", "Refused calls (fmi3Error): call sequence, value reference, time, step size, parameters, "
                       "state."),
)


def model_description3_xml(model: NativeModel | None = None) -> bytes:
    """FMI 3.0 modelDescription.xml of ``model`` (default: the controller), from its table."""
    model = model or controller_model()
    start, stop, step = model.default_experiment
    starts = start_values(model)
    ranges = fmi_ranges(model.parameters)
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": model.identifier_fmi3, "instantiationToken": model_token(model, 3),
        "version": PROJECT_VERSION,
        "description": model.description.replace("native C99", "native C99, FMI 3.0"), "author": model.author,
        "generationTool": "tdpa-fmu (tdpa.build.native_fmi3)", "variableNamingConvention": "structured"})
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": model.identifier_fmi3, "needsExecutionTool": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canGetAndSetFMUState": "true",
        "canSerializeFMUState": "true", "providesDirectionalDerivatives": "false",
        "providesAdjointDerivatives": "false", "providesPerElementDependencies": "false",
        "canHandleVariableCommunicationStepSize": "true",
        **({"fixedInternalStepSize": repr(float(model.fixed_step))} if model.fixed_step > 0 else {}),
        "maxOutputDerivativeOrder": "0", "providesIntermediateUpdate": "false",
        "mightReturnEarlyFromDoStep": "false", "canReturnEarlyAfterIntermediateUpdate": "false",
        "hasEventMode": "false", "providesEvaluateDiscreteStates": "false"})
    unit_definitions(root, model)
    cats = ET.SubElement(root, "LogCategories")
    categories = LOG_CATEGORIES3 if model.log_categories == LOG_CATEGORIES else \
        tuple((n, d.replace("fmi2", "fmi3")) for n, d in model.log_categories)
    for name, description in categories:
        ET.SubElement(cats, "Category", name=name, description=description)
    ET.SubElement(root, "DefaultExperiment", startTime=repr(float(start)), stopTime=repr(float(stop)),
                  stepSize=repr(float(step)))
    mv = ET.SubElement(root, "ModelVariables")
    variables = model.variables3()
    ET.SubElement(mv, "Float64", {"name": "time", "valueReference": str(len(variables)),
                                  "causality": "independent", "variability": "continuous",
                                  "description": "Simulation time"})
    outputs = []
    for vr, (name, kind, causality, unit, description, components) in enumerate(variables):
        attrs = {"name": name, "valueReference": str(vr), "description": description, "causality": causality}
        if causality == "parameter":
            attrs["variability"] = "fixed"
        elif causality == "output":
            attrs["variability"] = "continuous" if kind == "Real" else "discrete"
            # set at initialisation from parameters (the plant's start position): calculated
            attrs["initial"] = "calculated" if name in model.calculated else "exact"
            outputs.append(vr)
        if attrs.get("initial") != "calculated":
            attrs["start"] = " ".join(start_text(kind, starts.get(c, 0.0)) for c in components)
        if kind == "Real" and unit != "1":
            attrs["unit"] = unit
        lo, hi = ranges.get(name, (None, None)) if causality == "parameter" else (None, None)
        if lo is not None:
            attrs["min"] = start_text(kind, lo)
        if hi is not None:
            attrs["max"] = start_text(kind, hi)
        element = ET.SubElement(mv, _FMI3_TYPES[kind], attrs)
        if len(components) > 1:  # an array of the table's consecutive variables
            ET.SubElement(element, "Dimension", start=str(len(components)))
    ms = ET.SubElement(root, "ModelStructure")
    for vr in outputs:
        ET.SubElement(ms, "Output", valueReference=str(vr), dependencies="")  # computed in fmi3DoStep only
    vr_of = {name: vr for vr, (name, *_) in enumerate(variables)}  # scalars: the table's names
    for name in sorted(model.calculated, key=vr_of.get):
        ET.SubElement(ms, "InitialUnknown", valueReference=str(vr_of[name]),
                      dependencies=" ".join(str(vr_of[p]) for p in sorted(model.calculated[name], key=vr_of.get)))
    return xml_bytes(root)


FMI3_NOTES = (
    "FMI 3.0 build: the same model.c, generated header and variables (Real as Float64, Integer as Int32, "
    "plus the independent variable `time`) as the FMI 2.0 FMU described below. "
    "`fixedInternalStepSize` is 1 ms: a communication step of n whole samples runs n samples with the "
    "inputs held (one warning at the first such step), any other step size is refused with `fmi3Error`; "
    "no event mode, clocks or Scheduled Execution.")


FMI3_NOTES_ANY_STEP = (
    "FMI 3.0 build: the same model.c, generated header and variables (Real as Float64, Integer as Int32, "
    "plus the independent variable `time`) as the FMI 2.0 FMU described below. No `fixedInternalStepSize`: "
    "each communication step is one step of the model over its whole length, refused or warned about as in "
    "FMI 2.0; no event mode, clocks or Scheduled Execution.")


def documentation3(model: NativeModel) -> bytes:
    """``documentation/index.html`` of the FMI 3.0 FMU: what differs from FMI 2.0 (for a sampled
    model or one that takes any step), then the FMI 2.0 FMU's readme (the controller's; another
    model's: its description)."""
    body = native_readme_text() if model.identifier_fmi3 == NATIVE_FMI3_NAME else model.description
    notes = FMI3_NOTES if model.fixed_step > 0 else FMI3_NOTES_ANY_STEP
    return markdown_html(f"# {model.identifier_fmi3}\n\n{notes}\n\n{body}\n",
                         f"{model.identifier_fmi3}: model documentation").encode("utf-8")


def hash_inputs3(cc: str | None = None, model: NativeModel | None = None) -> list[tuple[str, bytes]]:
    """What determines the FMI 3 FMU, as :func:`tdpa.build.native.hash_inputs` for FMI 2."""
    model = model or controller_model()
    cc = cc or find_compiler() or "none"
    parts = compiler_parts(cc, FMI3_TARGETS)
    parts += [("zip", f"{HASH_ENTRY} {ZIP_DATE!r}\n".encode())]
    parts += fmu_sources(model, 3)
    parts += [("modelDescription.xml", model_description3_xml(model)),
              ("buildDescription.xml", build_description_xml(model, 3))]
    parts += [(p.name, p.read_bytes()) for p in sorted(fmi_include_dir().glob("fmi3*.h"))]
    parts += [(DOC_ENTRY, documentation3(model))]
    parts += [(f.__name__, inspect.getsource(f).encode()) for f in _FMU_SHAPING3]
    return parts


def _digest(cc: str, model: NativeModel) -> str:
    h = hashlib.sha256()
    for name, data in hash_inputs3(cc, model):
        h.update(name.encode() + b"\0" + data + b"\0")
    return h.hexdigest()


def _write_fmu3(cc: str, model: NativeModel, dest: Path, digest: str) -> None:
    from fmpy.validation import validate_fmu

    sources = fmu_sources(model, 3)
    with tempfile.TemporaryDirectory(prefix="tdpa_build_fmi3_") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        for name, data in sources:
            (src / name).write_bytes(data)
        binaries = compile_binaries([src / n for n in c_files(model, 3)], src, Path(tmp), model.identifier_fmi3,
                                    compilers_here(cc, FMI3_TARGETS), lambda t: t.name)
        with atomic_output(dest) as partial:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
                zf.writestr(zip_entry("modelDescription.xml"), model_description3_xml(model))
                for name, data in binaries.items():
                    zf.writestr(zip_entry(name, 0o755), data)
                for name, data in sources:
                    zf.writestr(zip_entry(f"sources/{name}"), data)
                zf.writestr(zip_entry("sources/buildDescription.xml"), build_description_xml(model, 3))
                zf.writestr(zip_entry(DOC_ENTRY), documentation3(model))
                zf.writestr(zip_entry(HASH_ENTRY), digest + "\n")
            problems = validate_fmu(partial)
            if problems:
                raise FmuBuildError(f"{dest.name} failed validation:\n  " + "\n  ".join(problems))


_FMU_SHAPING3 = (fmu_sources, compilers_here, compiler_parts, compile_library, compile_binaries, zip_entry,
                 _write_fmu3)


def build_native_model3(model: NativeModel, out_dir: Path | str, *, force: bool = False, say=print,
                        say_skipped: bool = True) -> Path | None:
    """Build ``out_dir/<identifier_fmi3>.fmu`` of ``model`` (FMI 3.0) unless up to date, for every
    platform of :data:`FMI3_TARGETS` with a compiler here (with ``say_skipped`` one line names the
    others); None (and one line to ``say``) without a C compiler.

    Raises:
        NativeBuildError: the model's table is inconsistent, or the compiler failed.
        tdpa.build.common.FmuBuildError: fmpy's validation found fault with the FMU.
    """
    return build_when_stale(model.identifier_fmi3, out_dir, FMI3_TARGETS,
                            digest=lambda cc: _digest(cc, model),
                            write=lambda cc, dest, digest: _write_fmu3(cc, model, dest, digest),
                            force=force, say=say, say_skipped=say_skipped)


def build_native3(out_dir: Path | str = "models", *, force: bool = False, say=print,
                  say_skipped: bool = True) -> Path | None:
    """Build ``out_dir/PassivityControllerFMI3.fmu`` (unless up to date); None without a C compiler."""
    return build_native_model3(controller_model(), out_dir, force=force, say=say, say_skipped=say_skipped)


def build_native_pair(model: NativeModel, out_dir: Path | str = "models", *, force: bool = False,
                      say=print) -> list[Path]:
    """Build ``model``'s FMI 2.0 and FMI 3.0 FMUs (each unless up to date) for every platform
    with a compiler here; ``say`` gets one line naming the platforms skipped (and why), or one
    line when there is no C compiler at all. Returns the paths built."""
    fmi2 = build_native_model(model, out_dir, force=force, say=say, say_skipped=False)
    if fmi2 is None:
        return []
    line = skipped_platforms_line(f"{model.identifier} and {model.identifier_fmi3}", FMI3_TARGETS)
    if line:
        say(line)
    return [fmi2, build_native_model3(model, out_dir, force=force, say=say, say_skipped=False)]


def build_native_controllers(out_dir: Path | str = "models", *, force: bool = False, say=print) -> list[Path]:
    """Build both native controller FMUs (FMI 2.0 and 3.0): :func:`build_native_pair`."""
    return build_native_pair(controller_model(), out_dir, force=force, say=say)
