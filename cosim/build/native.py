"""Build ``PassivityControllerNative.fmu``: the C99 controller of ``fmu_src/native/`` as an FMI 2.0
co-simulation FMU with its sources inside (a source FMU that also carries ``binaries/linux64``).

One source for the interface: ``modelDescription.xml`` is generated from the pythonfmu adapter's
``VARIABLES`` table (names, types, causality, units, descriptions, value references in table
order), the core's ``PassivityParams`` defaults (start values), ``PARAMETER_RANGES`` (the bounds
of ``PassivityParams.validate``) and the adapter's default experiment and description. The C
glue's own variable table is checked against the same table before compiling, so a reordered or
renamed variable fails the build instead of shipping a wrong value reference.

Compiled with the machine's C compiler (``$CC``, else ``gcc``, else ``cc``) with ``CFLAGS``
below; the FMI 2.0 headers come from fmpy's ``c-code`` folder at build time. Without a compiler
:func:`build_native` prints one line and returns None, so the rest of ``tdpa build`` goes on.

The FMU's bytes depend only on :func:`hash_inputs` (fixed zip time stamps), whose hash it
stores, its readme (``documentation/index.html``) included.
"""
from __future__ import annotations

import hashlib
import inspect
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from tdpa import fmu_src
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
from tdpa.build.fmu_docs import DOC_ENTRY
from tdpa.build.model_structure import PROJECT_VERSION
from tdpa.build.native_facts import (
    BUILD_DESCRIPTION_OPTIONS,
    CFLAGS,
    NATIVE_NAME,
    PARAMETER_RANGES,
    controller_adapter,
    start_text,
    start_values,
)
from tdpa.build.readmes import documentation_html

__all__ = [
    "NATIVE_NAME",
    "CFLAGS",
    "PARAMETER_RANGES",
    "BUILD_DESCRIPTION_OPTIONS",
    "NativeBuildError",
    "native_sources",
    "find_compiler",
    "fmi_include_dir",
    "model_guid",
    "model_description_xml",
    "build_description_xml",
    "hash_inputs",
    "native_source_hash",
    "build_native",
]

NATIVE_DIR = Path(fmu_src.__file__).resolve().parent / "native"
SOURCE_FILES = ("passivity_model.c", "fmi2_controller.c")
HEADER_FILES = ("passivity_model.h",)

LOG_CATEGORIES = (
    ("logStatusWarning", "Warnings (fmi2Warning): a communication step other than 1 ms, once."),
    ("logStatusDiscard", "Refused steps (fmi2Discard): an input or result not finite or beyond 1e100."),
    ("logStatusError", "Refused calls (fmi2Error): call sequence, value reference, time, parameters, state."),
)


class NativeBuildError(RuntimeError):
    """The native FMU's sources are inconsistent with the interface table, or did not compile."""


def native_sources() -> list[Path]:
    """The C sources and headers shipped in the FMU's ``sources/``."""
    return [NATIVE_DIR / n for n in SOURCE_FILES + HEADER_FILES]


def model_guid() -> str:
    """The GUID compiled into the C glue (``MODEL_GUID``); the XML gets the same."""
    text = (NATIVE_DIR / "fmi2_controller.c").read_text()
    for line in text.splitlines():
        if line.startswith("#define MODEL_GUID "):
            return line.split('"')[1]
    raise NativeBuildError("fmi2_controller.c defines no MODEL_GUID")


def _check_c_table(variables) -> None:
    """The C glue's VARIABLES table and ValueReference enum must list the adapter's table in order."""
    import re

    text = (NATIVE_DIR / "fmi2_controller.c").read_text()
    rows = re.findall(r'\{"(\w+)", \'([RIB])\', \'([iop])\'\}', text)
    enum = [(m[0], int(m[1])) for m in re.findall(r"^\s+VR_(\w+) = (\d+),", text, re.M)]
    want = [(name, kind[0], causality[0]) for name, kind, causality, _, _ in variables]
    if rows != want:
        raise NativeBuildError(f"fmi2_controller.c's VARIABLES table {rows} differs from the adapter's "
                               f"{want}")
    if enum != [(name, i) for i, (name, _, _) in enumerate(want)]:
        raise NativeBuildError(f"fmi2_controller.c's ValueReference enum {enum} is not the table order")
    if f"N_VARIABLES = {len(want)}" not in text:
        raise NativeBuildError(f"fmi2_controller.c's N_VARIABLES is not {len(want)}")


def model_description_xml() -> bytes:
    """modelDescription.xml of the native FMU, from the adapter's table and the core's defaults."""

    adapter = controller_adapter()
    variables = adapter.VARIABLES
    _check_c_table(variables)
    cls = adapter.PassivityController
    exp = cls.default_experiment
    starts = start_values()
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": NATIVE_NAME, "guid": model_guid(), "version": PROJECT_VERSION,
        "description": cls.description + " (native C99 implementation)", "author": cls.author,
        "generationTool": "tdpa-fmu (tdpa.build.native)", "variableNamingConvention": "structured",
        "numberOfEventIndicators": "0"})
    cs = ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": NATIVE_NAME, "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
        "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canNotUseMemoryManagementFunctions": "false",
        "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
        "providesDirectionalDerivative": "false"})
    files = ET.SubElement(cs, "SourceFiles")
    for name in SOURCE_FILES:
        ET.SubElement(files, "File", name=name)
    used = sorted({unit for _, kind, _, unit, _ in variables if kind == "Real" and unit != "1"})
    unknown = [u for u in used if u not in UNIT_DEFINITIONS]
    if unknown:
        raise NativeBuildError(f"unit(s) {', '.join(unknown)} missing from tdpa.build.common.UNIT_DEFINITIONS")
    defs = ET.SubElement(root, "UnitDefinitions")
    for unit in used:
        ET.SubElement(ET.SubElement(defs, "Unit", name=unit), "BaseUnit",
                      {k: str(v) for k, v in UNIT_DEFINITIONS[unit].items()})
    cats = ET.SubElement(root, "LogCategories")
    for name, description in LOG_CATEGORIES:
        ET.SubElement(cats, "Category", name=name, description=description)
    ET.SubElement(root, "DefaultExperiment", startTime=repr(float(exp.start_time)),
                  stopTime=repr(float(exp.stop_time)), stepSize=repr(float(exp.step_size)))
    mv = ET.SubElement(root, "ModelVariables")
    outputs = []
    for vr, (name, kind, causality, unit, description) in enumerate(variables):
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
        lo, hi = PARAMETER_RANGES.get(name, (None, None)) if causality == "parameter" else (None, None)
        if lo is not None:
            tattrs["min"] = start_text(kind, lo)
        if hi is not None:
            tattrs["max"] = start_text(kind, hi)
        ET.SubElement(sv, kind, tattrs)
    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    for index in outputs:
        ET.SubElement(outs, "Unknown", index=str(index), dependencies="")  # computed in fmi2DoStep only
    return _xml(root)


def _xml(root: ET.Element) -> bytes:
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode").encode() + b"\n"


def build_description_xml() -> bytes:
    """sources/buildDescription.xml (the FMI 3.0 format, which tools also read for FMI 2.0 source
    FMUs): the C files, C99, the compiler options of :data:`BUILD_DESCRIPTION_OPTIONS`."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    bc = ET.SubElement(root, "BuildConfiguration", modelIdentifier=NATIVE_NAME,
                       description="Bit-exact with the Python core only as stated: C99, no FMA contraction")
    sfs = ET.SubElement(bc, "SourceFileSet", language="C99", compiler="gcc",
                        compilerOptions=" ".join(BUILD_DESCRIPTION_OPTIONS))
    for name in SOURCE_FILES:
        ET.SubElement(sfs, "SourceFile", name=name)
    return _xml(root)


def _compiler_version(cc: str) -> str:
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError):
        return "?"
    return out.splitlines()[0] if out else "?"


def hash_inputs(cc: str | None = None) -> list[tuple[str, bytes]]:
    """``(name, bytes)`` of everything that determines the FMU, in hash order: compiler and
    flags, the C sources and headers, the generated XML (so the adapter's table, the core's
    defaults and the ranges), the FMI headers, the zip layout and the code that writes the FMU
    (:data:`_FMU_SHAPING`) and the readme, which the FMU carries as ``documentation/index.html``
    (:func:`tdpa.build.readmes.native_readme_text`)."""
    cc = cc or find_compiler() or "none"
    parts = [("compiler", f"{_compiler_version(cc)}\n{' '.join(CFLAGS)}\n".encode()),
             ("zip", f"{HASH_ENTRY} {ZIP_DATE!r}\n".encode())]
    parts += [(p.name, p.read_bytes()) for p in native_sources()]
    parts += [("modelDescription.xml", model_description_xml()),
              ("buildDescription.xml", build_description_xml())]
    parts += [(p.name, p.read_bytes()) for p in sorted(fmi_include_dir().glob("fmi2*.h"))]
    parts += [(DOC_ENTRY, documentation_html(NATIVE_NAME))]
    parts += [(f.__name__, inspect.getsource(f).encode()) for f in _FMU_SHAPING]
    return parts


def native_source_hash(cc: str | None = None) -> str:
    """SHA-256 over :func:`hash_inputs`: what goes into the FMU, and only that."""
    h = hashlib.sha256()
    for name, data in hash_inputs(cc):
        h.update(name.encode() + b"\0" + data + b"\0")
    return h.hexdigest()


def compile_binary(cc: str, out: Path, sources_dir: Path) -> None:
    """Compile the C sources in ``sources_dir`` into the shared library ``out``."""
    cmd = [cc, *CFLAGS, "-I", str(fmi_include_dir()), "-I", str(sources_dir), "-o", str(out),
           *(str(sources_dir / n) for n in SOURCE_FILES), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise NativeBuildError(f"compiling {NATIVE_NAME} failed ({' '.join(cmd)}):\n{proc.stderr.strip()}")


def _entry(name: str, mode: int = 0o644) -> zipfile.ZipInfo:
    """A zip entry with the fixed time stamp and file mode: same inputs, same FMU bytes."""
    info = zipfile.ZipInfo(name, ZIP_DATE)
    info.external_attr = mode << 16
    info.compress_type = zipfile.ZIP_DEFLATED
    return info


def _write_fmu(cc: str, dest: Path, digest: str) -> None:
    """Compile and zip the FMU into ``dest`` (atomically), then validate it with fmpy."""
    from fmpy.validation import validate_fmu


    with tempfile.TemporaryDirectory(prefix="tdpa_build_native_") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        for p in native_sources():
            shutil.copyfile(p, src / p.name)
        binary = Path(tmp) / f"{NATIVE_NAME}.so"
        compile_binary(cc, binary, src)
        with atomic_output(dest) as partial:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
                zf.writestr(_entry("modelDescription.xml"), model_description_xml())
                zf.writestr(_entry(f"binaries/linux64/{NATIVE_NAME}.so", 0o755), binary.read_bytes())
                for p in native_sources():
                    zf.writestr(_entry(f"sources/{p.name}"), p.read_bytes())
                zf.writestr(_entry("sources/buildDescription.xml"), build_description_xml())
                zf.writestr(_entry(DOC_ENTRY), documentation_html(NATIVE_NAME))
                zf.writestr(_entry(HASH_ENTRY), digest + "\n")
            problems = validate_fmu(partial)
            if problems:
                raise FmuBuildError(f"{NATIVE_NAME}.fmu failed validation:\n  " + "\n  ".join(problems))


# the code that writes the FMU: its source is part of the build hash (add a new build step here);
# the XML writers are covered by their output
_FMU_SHAPING = (native_sources, compile_binary, _entry, _write_fmu)


def build_native(out_dir: Path | str = "models", *, force: bool = False, say=print) -> Path | None:
    """Build ``out_dir/PassivityControllerNative.fmu`` (unless up to date).

    Returns the FMU's path, or None when there is no C compiler (``say`` gets one line).

    Raises:
        NativeBuildError: the C table disagrees with the adapter's, or the compiler failed.
        tdpa.build.common.FmuBuildError: fmpy's validation found fault with the FMU.
    """
    out_dir = Path(out_dir)
    cc = find_compiler()
    if cc is None:
        say(f"  {NATIVE_NAME}: not built: no C compiler found (set CC or install gcc); the rest is built")
        return None
    dest = out_dir / f"{NATIVE_NAME}.fmu"
    digest = native_source_hash(cc)
    if not force and stored_hash(dest) == digest:
        return dest
    dest.parent.mkdir(parents=True, exist_ok=True)
    _write_fmu(cc, dest, digest)
    return dest
