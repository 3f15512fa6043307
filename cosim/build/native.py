"""Build native C models as FMI 2.0 co-simulation FMUs with their sources inside (source FMUs
that also carry ``binaries/linux64``): ``PassivityControllerNative.fmu`` and any other
:class:`tdpa.build.native_model.NativeModel`.

One source for the interface: each model's table (for the controller: the pythonfmu adapter's
``VARIABLES``, the core's ``PARAMETER_SPECS`` and its state and output dataclasses) gives the
generated C header ``model_table.h`` (structs, value references, defaults, ranges, the core's
messages; :func:`tdpa.build.native_model.header_text`) and ``modelDescription.xml`` (names, types,
causality, units, descriptions, value references in table order, start, min and max). The glue
of ``fmu_src/native/`` is the same for every model; the model brings ``model.c``.

Compiled with the machine's C compiler (``$CC``, else ``gcc``, else ``cc``) with ``CFLAGS``
below by :func:`compile_library`; the FMI headers come from fmpy's ``c-code`` folder at build
time. Without a compiler :func:`build_native` prints one line and returns None, so the rest of
``tdpa build`` goes on.

The FMU's bytes depend only on :func:`hash_inputs` (fixed zip time stamps), whose hash it
stores; its readme's prose lives in :mod:`tdpa.build.readmes`, outside the hash.
"""
from __future__ import annotations

import dataclasses
import hashlib
import inspect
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
    load_adapter,
    stored_hash,
)
from tdpa.build.native_model import GENERATED_HEADER, Field, NativeModel, fmi_ranges, header_text, model_token

__all__ = [
    "NATIVE_NAME",
    "CFLAGS",
    "HOST_TARGET",
    "NativeBuildError",
    "controller_model",
    "glue_files",
    "fmu_sources",
    "find_compiler",
    "fmi_include_dir",
    "compile_library",
    "model_description_xml",
    "build_description_xml",
    "hash_inputs",
    "native_source_hash",
    "build_native_model",
    "build_native",
]

NATIVE_NAME = "PassivityControllerNative"
NATIVE_FMI3_NAME = "PassivityControllerFMI3"
NATIVE_DIR = Path(fmu_src.__file__).resolve().parent / "native"
# the model-independent glue: shared sources, then the FMI version's own
GLUE_SOURCES = ("glue_core.c", "fmu_state.c")
GLUE_HEADERS = ("native_model.h", "fmu_state.h")
FMI_GLUE = {2: "fmi2_glue.c", 3: "fmi3_glue.c"}
# exact doubles: C99, no fast-math, no FMA contraction; every warning an error; only the FMI
# functions exported; no undefined symbol left (the library needs nothing but libc)
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared",
          "-fvisibility=hidden", "-Wl,-z,defs")
HOST_TARGET = "linux64"  # the FMI 2 platform folder of the machine's compiler (FMI 3: x86_64-linux)
LOG_CATEGORIES = (
    ("logStatusWarning", "Warnings (fmi2Warning): a communication step other than 1 ms, once."),
    ("logStatusDiscard", "Refused steps (fmi2Discard): an input or result not finite or beyond 1e100."),
    ("logStatusError", "Refused calls (fmi2Error): call sequence, value reference, time, parameters, state."),
)


class NativeBuildError(RuntimeError):
    """A native model's table is inconsistent, or its sources did not compile."""


def controller_adapter():
    """The pythonfmu controller's adapter module: the native FMU has the same variables."""
    return load_adapter("PassivityController")


def _fields(cls, wide=()) -> tuple[Field, ...]:
    """The fields of a core dataclass as C fields: float Real, bool Boolean, int Integer (or
    Int64 for the names in ``wide``)."""
    kinds = {"float": "Real", "bool": "Boolean", "int": "Integer"}
    return tuple(Field(f.name, "Int64" if f.name in wide else kinds[str(f.type)]) for f in dataclasses.fields(cls))


def controller_model() -> NativeModel:
    """The PassivityController as a native model: the adapter's variables, its core's parameter
    specs, state and outputs (the core the adapter bundles, from the source folder), and
    ``fmu_src/native/controller/model.c``."""
    adapter = controller_adapter()
    core = adapter._core
    cls = adapter.PassivityController
    exp = cls.default_experiment
    return NativeModel(
        identifier=NATIVE_NAME, identifier_fmi3=NATIVE_FMI3_NAME, state_magic="TDPAPCN",
        description=cls.description + " (native C99 implementation)", author=cls.author,
        default_experiment=(exp.start_time, exp.stop_time, exp.step_size),
        variables=adapter.VARIABLES, parameters=core.PARAMETER_SPECS,
        state_fields=_fields(core.PassivityState, wide=("n",)), output_fields=_fields(core.PassivityOutputs),
        source_dir=NATIVE_DIR / "controller", model_files=("model.c", "model.h"),
        output_starts=dataclasses.asdict(core.initial_outputs(core.initial_state())),
        unchanged="the PO state was left unchanged", nominal_step=0.001,
        step_warning=("is not the 1 ms the defaults assume: each step is one sample with dT = the step, and the "
                      "reset rule counts tau in time"),
        log_categories=LOG_CATEGORIES,
    ).check()


def glue_files(fmi_version: int = 2) -> list[Path]:
    """The model-independent glue sources and headers for FMI ``fmi_version``."""
    return [NATIVE_DIR / n for n in (*GLUE_SOURCES, FMI_GLUE[fmi_version], *GLUE_HEADERS)]


def fmu_sources(model: NativeModel, fmi_version: int = 2) -> list[tuple[str, bytes]]:
    """``(name, bytes)`` of the FMU's ``sources/``: the glue, the model's files and its generated
    header, in one flat folder (the C files include each other by name)."""
    files = [(p.name, p.read_bytes()) for p in [*glue_files(fmi_version), *model.c_sources()]]
    names = [n for n, _ in files]
    if len(set(names)) != len(names) or GENERATED_HEADER in names:
        raise NativeBuildError(f"{model.identifier}: a model file has the name of a glue file: {names}")
    return files + [(GENERATED_HEADER, header_text(model, fmi_version).encode())]


def c_files(model: NativeModel, fmi_version: int = 2) -> list[str]:
    """The C files compiled into the binary (sources/ order)."""
    return [n for n, _ in fmu_sources(model, fmi_version) if n.endswith(".c")]


def compile_library(sources, include_dirs, out: Path, *, target: str = HOST_TARGET, cc: str | None = None) -> None:
    """Compile the C files ``sources`` (with ``include_dirs`` and the FMI headers on the include
    path) into the shared library ``out`` for ``target`` (an FMI platform folder name; only the
    machine's own: ``linux64`` / ``x86_64-linux``), with :data:`CFLAGS`.

    Raises:
        NativeBuildError: no compiler for the target, or the compiler failed.
    """
    if target not in (HOST_TARGET, "x86_64-linux"):
        raise NativeBuildError(f"no compiler for target {target!r} here (the host's is {HOST_TARGET})")
    cc = cc or find_compiler()
    if cc is None:
        raise NativeBuildError("no C compiler found (set CC or install gcc)")
    includes = [a for d in (*include_dirs, fmi_include_dir()) for a in ("-I", str(d))]
    cmd = [cc, *CFLAGS, *includes, "-o", str(out), *(str(s) for s in sources), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise NativeBuildError(f"compiling {Path(out).name} failed ({' '.join(cmd)}):\n{proc.stderr.strip()}")


def start_text(kind: str, value) -> str:
    if kind == "Boolean":
        return "true" if value else "false"
    if kind == "Integer":
        return str(int(value))
    return repr(float(value))


def start_values(model: NativeModel) -> dict[str, object]:
    """Start values: parameters their defaults, outputs ``output_starts`` (else 0), inputs 0."""
    starts = {s.name: s.default for s in model.parameters}
    starts.update(model.output_starts)
    return starts


def _unit_definitions(root: ET.Element, model: NativeModel) -> None:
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
        "fmiVersion": "2.0", "modelName": model.identifier, "guid": model_token(model, 2),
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
    _unit_definitions(root, model)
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
        ET.SubElement(outs, "Unknown", index=str(index))
    return _xml(root)


def _xml(root: ET.Element) -> bytes:
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode").encode() + b"\n"


def build_description_xml(model: NativeModel | None = None, fmi_version: int = 2) -> bytes:
    """sources/buildDescription.xml (the FMI 3.0 format, which tools also read for FMI 2.0 source
    FMUs): the C files, C99."""
    model = model or controller_model()
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    identifier = model.identifier if fmi_version == 2 else model.identifier_fmi3
    bc = ET.SubElement(root, "BuildConfiguration", modelIdentifier=identifier)
    sfs = ET.SubElement(bc, "SourceFileSet", language="C99")
    for name in c_files(model, fmi_version):
        ET.SubElement(sfs, "SourceFile", name=name)
    return _xml(root)


def _compiler_version(cc: str) -> str:
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError):
        return "?"
    return out.splitlines()[0] if out else "?"


def hash_inputs(cc: str | None = None, model: NativeModel | None = None) -> list[tuple[str, bytes]]:
    """``(name, bytes)`` of everything that determines the FMU, in hash order: compiler and
    flags, the C sources and headers (the generated header too, so the model's table), the
    generated XML, the FMI headers, the zip layout and the code that writes the FMU
    (:data:`_FMU_SHAPING`). Not the readme (:func:`tdpa.readmes.native_readme_text`): editing
    its prose rebuilds nothing."""
    model = model or controller_model()
    cc = cc or find_compiler() or "none"
    parts = [("compiler", f"{_compiler_version(cc)}\n{' '.join(CFLAGS)}\n".encode()),
             ("zip", f"{HASH_ENTRY} {ZIP_DATE!r}\n".encode())]
    parts += fmu_sources(model, 2)
    parts += [("modelDescription.xml", model_description_xml(model)),
              ("buildDescription.xml", build_description_xml(model))]
    parts += [(p.name, p.read_bytes()) for p in sorted(fmi_include_dir().glob("fmi2*.h"))]
    parts += [(f.__name__, inspect.getsource(f).encode()) for f in _FMU_SHAPING]
    return parts


def native_source_hash(cc: str | None = None, model: NativeModel | None = None) -> str:
    """SHA-256 over :func:`hash_inputs`: what goes into the FMU, and only that."""
    h = hashlib.sha256()
    for name, data in hash_inputs(cc, model):
        h.update(name.encode() + b"\0" + data + b"\0")
    return h.hexdigest()


def _entry(name: str, mode: int = 0o644) -> zipfile.ZipInfo:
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
        binary = Path(tmp) / f"{model.identifier}.so"
        compile_library([src / n for n in c_files(model, 2)], [src], binary, cc=cc)
        with atomic_output(dest) as partial:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
                zf.writestr(_entry("modelDescription.xml"), model_description_xml(model))
                zf.writestr(_entry(f"binaries/{HOST_TARGET}/{model.identifier}.so", 0o755), binary.read_bytes())
                for name, data in sources:
                    zf.writestr(_entry(f"sources/{name}"), data)
                zf.writestr(_entry("sources/buildDescription.xml"), build_description_xml(model))
                zf.writestr(_entry(HASH_ENTRY), digest + "\n")
            problems = validate_fmu(partial)
            if problems:
                raise FmuBuildError(f"{dest.name} failed validation:\n  " + "\n  ".join(problems))


# the code that writes the FMU: its source is part of the build hash (add a new build step here);
# the XML writers and the header are covered by their output
_FMU_SHAPING = (fmu_sources, compile_library, _entry, _write_fmu)


def build_native_model(model: NativeModel, out_dir: Path | str, *, force: bool = False, say=print) -> Path | None:
    """Build ``out_dir/<identifier>.fmu`` of ``model`` (FMI 2.0) unless up to date.

    Returns the FMU's path, or None when there is no C compiler (``say`` gets one line).

    Raises:
        NativeBuildError: the model's table is inconsistent, or the compiler failed.
        tdpa.build.common.FmuBuildError: fmpy's validation found fault with the FMU.
    """
    cc = find_compiler()
    if cc is None:
        say(f"  {model.identifier}: not built: no C compiler found (set CC or install gcc); the rest is built")
        return None
    dest = Path(out_dir) / f"{model.identifier}.fmu"
    digest = native_source_hash(cc, model)
    if not force and stored_hash(dest) == digest:
        return dest
    dest.parent.mkdir(parents=True, exist_ok=True)
    _write_fmu(cc, model, dest, digest)
    return dest


def build_native(out_dir: Path | str = "models", *, force: bool = False, say=print) -> Path | None:
    """Build ``out_dir/PassivityControllerNative.fmu`` (unless up to date; its readme:
    :func:`tdpa.build.readmes.write_readmes`).

    Returns the FMU's path, or None when there is no C compiler (``say`` gets one line).
    """
    return build_native_model(controller_model(), out_dir, force=force, say=say)
