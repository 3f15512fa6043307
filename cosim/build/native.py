"""Build native C models as FMI 2.0 co-simulation FMUs with their sources inside (source FMUs
that also carry ``binaries/linux64`` and ``binaries/win64``): ``PassivityControllerNative.fmu``
and any other
:class:`tdpa.build.native_model.NativeModel`.

One source for the interface: each model's table (for the controller: the pythonfmu adapter's
``VARIABLES``, the core's ``PARAMETER_SPECS`` and its state and output dataclasses) gives the
generated C header ``model_table.h`` (structs, value references, defaults, ranges, the core's
messages; :func:`tdpa.build.native_model.header_text`) and ``modelDescription.xml`` (names, types,
causality, units, descriptions, value references in table order, start, min and max). The glue
of ``fmu_src/native/`` is the same for every model; the model brings ``model.c``.

Compiled by :func:`compile_library` for every FMI 2.0 platform of :data:`tdpa.build.targets.TARGETS`
whose compiler is present (linux64: ``$CC``, else ``gcc``, else ``cc``; win64: MinGW-w64), all
with the floating-point flags of :data:`tdpa.build.targets.FP_FLAGS`; the FMI headers come from
fmpy's ``c-code`` folder at build time. Without a host compiler :func:`build_native` prints one
line and returns None, so the rest of ``tdpa build`` goes on; a missing cross compiler costs that
platform only, said in one line.

The FMU's bytes depend only on :func:`hash_inputs` (fixed zip time stamps), whose hash it
stores, its readme (``documentation/index.html``) included.
"""
from __future__ import annotations

import concurrent.futures
import hashlib
import inspect
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Callable
from xml.etree import ElementTree as ET

from tdpa.build import targets
from tdpa.build.common import (
    HASH_ENTRY,
    UNIT_DEFINITIONS,
    ZIP_DATE,
    FmuBuildError,
    atomic_output,
    find_compiler,
    fmi_include_dir,
    stored_hash,
)
from tdpa.build.fmu_docs import DOC_ENTRY, markdown_html
from tdpa.build.model_structure import PROJECT_VERSION, declare_structure
from tdpa.build.multiaxis_readmes import MULTIAXIS_NATIVE_NAME
from tdpa.build.native_facts import (
    BUILD_DESCRIPTION_OPTIONS,
    CFLAGS,
    FMI2_TARGETS,
    LOG_CATEGORIES,
    NATIVE_FMI3_NAME,
    NATIVE_NAME,
    NativeBuildError,
    c_files,
    controller_adapter,
    controller_model,
    fmu_sources,
    glue_files,
    start_text,
    start_values,
)
from tdpa.build.native_model import NativeModel, fmi_ranges, model_token
from tdpa.build.readmes import documentation_html

HOST_TARGET = targets.HOST.fmi2_platform  # the FMI 2 platform folder of the machine's compiler

__all__ = [
    "NATIVE_NAME",
    "NATIVE_FMI3_NAME",
    "CFLAGS",
    "BUILD_DESCRIPTION_OPTIONS",
    "LOG_CATEGORIES",
    "HOST_TARGET",
    "NativeBuildError",
    "controller_adapter",
    "controller_model",
    "glue_files",
    "fmu_sources",
    "c_files",
    "find_compiler",
    "fmi_include_dir",
    "compile_library",
    "compile_binaries",
    "compilers_here",
    "compiler_parts",
    "skipped_platforms_line",
    "start_text",
    "start_values",
    "unit_definitions",
    "xml_bytes",
    "zip_entry",
    "model_token",
    "model_description_xml",
    "build_description_xml",
    "hash_inputs",
    "native_source_hash",
    "build_native_model",
    "build_native",
]

def compilers_here(cc: str | None, platforms=FMI2_TARGETS) -> list[tuple[targets.Target, str]]:
    """``(target, compiler)`` of each of ``platforms`` built here: the host's ``cc``, then each
    cross target whose compiler is present."""
    found, _ = targets.split_available(t for t in platforms if not t.host)
    return ([(targets.HOST, cc)] if cc else []) + found


def compiler_parts(cc: str | None, platforms=FMI2_TARGETS) -> list[tuple[str, bytes]]:
    """The build-hash entries of the compilers: version and flags of each platform built here."""
    return [(f"compiler {t.name}", f"{targets.compiler_version(c)}\n{' '.join(targets.target_flags(t))}\n".encode())
            for t, c in compilers_here(cc, platforms)]


def skipped_platforms_line(names: str, platforms=FMI2_TARGETS) -> str:
    """One line naming the ``platforms`` of the FMUs ``names`` this machine has no compiler for
    ("" if none): an FMI 2.0 folder name with its FMI 3.0 platform tuple."""
    missing = targets.split_available(t for t in platforms if not t.host)[1]
    return targets.skipped_line(names, missing, lambda t: "/".join(filter(None, (t.fmi2_platform, t.name))))


def compile_library(sources, include_dirs, out: Path, *, target: str = HOST_TARGET, cc: str | None = None) -> None:
    """Compile the C files ``sources`` (with ``include_dirs`` and the FMI headers on the include
    path) into the shared library ``out`` for ``target`` (an FMI 2.0 folder or FMI 3.0 platform
    name of :data:`tdpa.build.targets.TARGETS`), with that target's flags
    (:func:`tdpa.build.targets.target_flags`).

    Raises:
        NativeBuildError: an unknown target, no compiler for it, or the compiler failed.
    """
    try:
        t = targets.target(target)
        if t.host and cc is None:
            cc = find_compiler()
            if cc is None:
                raise NativeBuildError("no C compiler found (set CC or install gcc)")
        targets.compile(sources, [*include_dirs, fmi_include_dir()], t, out, cc=cc)
    except (KeyError, targets.CompileError) as err:
        raise NativeBuildError(str(err).strip('"')) from None


def compile_binaries(sources, src: Path, tmp: Path, identifier: str, compilers, folder_of) -> dict[str, bytes]:
    """``{binaries/<folder_of(target)>/<identifier><suffix>: bytes}``: ``sources`` compiled for each
    ``(target, compiler)`` of ``compilers``, side by side (one compiler process per core)."""
    def one(target, compiler) -> tuple[str, bytes]:
        binary = tmp / target.name / f"{identifier}{target.library_suffix}"
        binary.parent.mkdir()
        compile_library(sources, [src], binary, target=target.name, cc=compiler)
        return f"binaries/{folder_of(target)}/{binary.name}", binary.read_bytes()

    with concurrent.futures.ThreadPoolExecutor(max(1, min(len(compilers), os.cpu_count() or 1))) as pool:
        return dict(pool.map(lambda tc: one(*tc), compilers))


def unit_definitions(root: ET.Element, model: NativeModel) -> None:
    """Append ``UnitDefinitions`` of the model's Real units to ``root`` (none when it has none)."""
    used = sorted({unit for _, kind, _, unit, _ in model.variables if kind == "Real" and unit != "1"})
    unknown = [u for u in used if u not in UNIT_DEFINITIONS]
    if unknown:
        raise NativeBuildError(f"unit(s) {', '.join(unknown)} missing from tdpa.build.common.UNIT_DEFINITIONS")
    if not used:
        return
    defs = ET.SubElement(root, "UnitDefinitions")
    for unit in used:
        ET.SubElement(ET.SubElement(defs, "Unit", name=unit), "BaseUnit",
                      {k: str(v) for k, v in UNIT_DEFINITIONS[unit].items()})


def model_description_xml(model: NativeModel | None = None) -> bytes:
    """FMI 2.0 modelDescription.xml of ``model`` (default: the controller), from its table."""
    model = model or controller_model()
    start, stop, step = model.default_experiment
    starts = start_values(model)
    ranges = fmi_ranges(model.parameters)
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": model.identifier, "guid": model_token(model, 2), "version": PROJECT_VERSION,
        "description": model.description, "author": model.author,
        "generationTool": "tdpa-fmu (tdpa.build.native)", "variableNamingConvention": "structured",
        "numberOfEventIndicators": "0"})
    cs = ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": model.identifier, "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
        "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canNotUseMemoryManagementFunctions": "false",
        "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
        "providesDirectionalDerivative": "false"})
    files = ET.SubElement(cs, "SourceFiles")
    for name in c_files(model, 2):
        ET.SubElement(files, "File", name=name)
    unit_definitions(root, model)
    cats = ET.SubElement(root, "LogCategories")
    for name, description in model.log_categories:
        ET.SubElement(cats, "Category", name=name, description=description)
    ET.SubElement(root, "DefaultExperiment", startTime=repr(float(start)), stopTime=repr(float(stop)),
                  stepSize=repr(float(step)))
    mv = ET.SubElement(root, "ModelVariables")
    outputs = []
    for vr, (name, kind, causality, unit, description) in enumerate(model.variables):
        attrs = {"name": name, "valueReference": str(vr), "description": description, "causality": causality}
        if causality == "parameter":
            attrs["variability"] = "fixed"
        elif causality == "output":
            if kind != "Real":
                attrs["variability"] = "discrete"
            attrs["initial"] = "exact"
            outputs.append(vr + 1)
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        tattrs = {"start": start_text(kind, starts.get(name, 0.0))}
        if kind == "Real" and unit != "1":
            tattrs["unit"] = unit
        lo, hi = ranges.get(name, (None, None)) if causality == "parameter" else (None, None)
        if lo is not None:
            tattrs["min"] = start_text(kind, lo)
        if hi is not None:
            tattrs["max"] = start_text(kind, hi)
        ET.SubElement(sv, kind, tattrs)
    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    for index in outputs:
        ET.SubElement(outs, "Unknown", index=str(index), dependencies="")  # computed in fmi2DoStep only
    if model.calculated:  # outputs the parameters set at initialisation (the plant's start position)
        declare_structure(root, dict(model.calculated))
    return xml_bytes(root)


def xml_bytes(root: ET.Element) -> bytes:
    """The indented XML document of ``root``."""
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode").encode() + b"\n"


def build_description_xml(model: NativeModel | None = None, fmi_version: int = 2) -> bytes:
    """sources/buildDescription.xml (the FMI 3.0 format, which tools also read for FMI 2.0 source
    FMUs): the C files, C99, the compiler options of :data:`BUILD_DESCRIPTION_OPTIONS`."""
    model = model or controller_model()
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    identifier = model.identifier if fmi_version == 2 else model.identifier_fmi3
    bc = ET.SubElement(root, "BuildConfiguration", modelIdentifier=identifier,
                       description="Bit-exact with the Python core only as stated: C99, no FMA contraction")
    sfs = ET.SubElement(bc, "SourceFileSet", language="C99", compiler="gcc",
                        compilerOptions=" ".join(BUILD_DESCRIPTION_OPTIONS))
    for name in c_files(model, fmi_version):
        ET.SubElement(sfs, "SourceFile", name=name)
    return xml_bytes(root)


def documentation(model: NativeModel) -> bytes:
    """``documentation/index.html`` of the FMU: the model's readme (the controllers':
    :func:`tdpa.build.readmes.documentation_html`; another model's: its description)."""
    if model.identifier in (NATIVE_NAME, MULTIAXIS_NATIVE_NAME):
        return documentation_html(model.identifier)
    return markdown_html(f"# {model.identifier}\n\n{model.description}\n", model.identifier).encode()


def hash_inputs(cc: str | None = None, model: NativeModel | None = None) -> list[tuple[str, bytes]]:
    """``(name, bytes)`` of everything that determines the FMU, in hash order: compiler and
    flags, the C sources and headers (the generated header too, so the model's table), the
    generated XML, the FMI headers, the documentation (the readme the FMU carries), the zip layout
    and the code that writes the FMU (:data:`_FMU_SHAPING`)."""
    model = model or controller_model()
    cc = cc or find_compiler() or "none"
    parts = compiler_parts(cc)
    parts += [("zip", f"{HASH_ENTRY} {ZIP_DATE!r}\n".encode())]
    parts += fmu_sources(model, 2)
    parts += [("modelDescription.xml", model_description_xml(model)),
              ("buildDescription.xml", build_description_xml(model))]
    parts += [(p.name, p.read_bytes()) for p in sorted(fmi_include_dir().glob("fmi2*.h"))]
    parts += [(DOC_ENTRY, documentation(model))]
    parts += [(f.__name__, inspect.getsource(f).encode()) for f in _FMU_SHAPING]
    return parts


def native_source_hash(cc: str | None = None, model: NativeModel | None = None) -> str:
    """SHA-256 over :func:`hash_inputs`: what goes into the FMU, and only that."""
    h = hashlib.sha256()
    for name, data in hash_inputs(cc, model):
        h.update(name.encode() + b"\0" + data + b"\0")
    return h.hexdigest()


def zip_entry(name: str, mode: int = 0o644) -> zipfile.ZipInfo:
    """A zip entry with the fixed time stamp and file mode: same inputs, same FMU bytes."""
    info = zipfile.ZipInfo(name, ZIP_DATE)
    info.external_attr = mode << 16
    info.compress_type = zipfile.ZIP_DEFLATED
    return info


def _write_fmu(cc: str, model: NativeModel, dest: Path, digest: str) -> None:
    """Compile and zip the FMU into ``dest`` (atomically), then validate it with fmpy."""
    from fmpy.validation import validate_fmu

    sources = fmu_sources(model, 2)
    with tempfile.TemporaryDirectory(prefix="tdpa_build_native_") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        for name, data in sources:
            (src / name).write_bytes(data)
        binaries = compile_binaries([src / n for n in c_files(model, 2)], src, Path(tmp), model.identifier,
                                    compilers_here(cc), lambda t: t.fmi2_platform)
        with atomic_output(dest) as partial:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
                zf.writestr(zip_entry("modelDescription.xml"), model_description_xml(model))
                for name, data in binaries.items():
                    zf.writestr(zip_entry(name, 0o755), data)
                for name, data in sources:
                    zf.writestr(zip_entry(f"sources/{name}"), data)
                zf.writestr(zip_entry("sources/buildDescription.xml"), build_description_xml(model))
                zf.writestr(zip_entry(DOC_ENTRY), documentation(model))
                zf.writestr(zip_entry(HASH_ENTRY), digest + "\n")
            problems = validate_fmu(partial)
            if problems:
                raise FmuBuildError(f"{dest.name} failed validation:\n  " + "\n  ".join(problems))


# the code that writes the FMU: its source is part of the build hash (add a new build step here);
# the XML writers and the header are covered by their output
_FMU_SHAPING = (fmu_sources, compilers_here, compiler_parts, compile_library, compile_binaries, zip_entry,
                _write_fmu, targets.compile, targets.target_flags)


def build_when_stale(identifier: str, out_dir: Path | str, platforms, *, digest: Callable[[str], str],
                     write: Callable[[str, Path, str], None], force: bool = False, say=print,
                     say_skipped: bool = True) -> Path | None:
    """``out_dir/<identifier>.fmu``, written by ``write(cc, dest, digest)`` unless its stored
    hash is ``digest(cc)`` (or ``force``): the one up-to-date rule of the native FMUs, FMI 2.0
    and 3.0. Without a C compiler ``say`` gets one line and the result is None; with
    ``say_skipped`` one line names the ``platforms`` this machine has no compiler for."""
    cc = find_compiler()
    if cc is None:
        say(f"  {identifier}: not built: no C compiler found (set CC or install gcc); the rest is built")
        return None
    skipped = skipped_platforms_line(identifier, platforms) if say_skipped else ""
    if skipped:
        say(skipped)
    dest = Path(out_dir) / f"{identifier}.fmu"
    wanted = digest(cc)
    if not force and stored_hash(dest) == wanted:
        return dest
    dest.parent.mkdir(parents=True, exist_ok=True)
    write(cc, dest, wanted)
    return dest


def build_native_model(model: NativeModel, out_dir: Path | str, *, force: bool = False, say=print,
                       say_skipped: bool = True) -> Path | None:
    """Build ``out_dir/<identifier>.fmu`` of ``model`` (FMI 2.0) unless up to date, for every
    FMI 2.0 platform with a compiler here; with ``say_skipped`` one line names the others.

    Returns the FMU's path, or None when there is no C compiler (``say`` gets one line).

    Raises:
        NativeBuildError: the model's table is inconsistent, or the compiler failed.
        tdpa.build.common.FmuBuildError: fmpy's validation found fault with the FMU.
    """
    return build_when_stale(model.identifier, out_dir, FMI2_TARGETS,
                            digest=lambda cc: native_source_hash(cc, model),
                            write=lambda cc, dest, digest: _write_fmu(cc, model, dest, digest),
                            force=force, say=say, say_skipped=say_skipped)


def build_native(out_dir: Path | str = "models", *, force: bool = False, say=print,
                 say_skipped: bool = True) -> Path | None:
    """Build ``out_dir/PassivityControllerNative.fmu`` unless up to date (its readme:
    :mod:`tdpa.build.readmes`).

    Returns the FMU's path, or None when there is no C compiler (``say`` gets one line).
    """
    return build_native_model(controller_model(), out_dir, force=force, say=say, say_skipped=say_skipped)
