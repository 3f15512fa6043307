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
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from tdpa import fmu_src
from tdpa.fmu_src import tdpa_passivity_core as pc_core

from .files import atomic_output

__all__ = [
    "NATIVE_NAME",
    "CFLAGS",
    "PARAMETER_RANGES",
    "NativeBuildError",
    "native_sources",
    "find_compiler",
    "fmi_include_dir",
    "model_guid",
    "model_description_xml",
    "build_description_xml",
    "native_source_hash",
    "build_native",
    "native_readme_text",
]

NATIVE_NAME = "PassivityControllerNative"
NATIVE_DIR = Path(fmu_src.__file__).resolve().parent / "native"
SOURCE_FILES = ("passivity_model.c", "fmi2_controller.c")
HEADER_FILES = ("passivity_model.h",)
# exact doubles: C99, no fast-math, no FMA contraction; every warning an error; only the FMI
# functions exported; no undefined symbol left (the library needs nothing but libc)
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared",
          "-fvisibility=hidden", "-Wl,-z,defs")
HASH_ENTRY = "resources/build_hash.txt"

# (min, max) of each parameter, from PassivityParams.validate(); None: no bound. FMI bounds are
# inclusive, so f_max > 0 becomes min = the smallest positive double.
PARAMETER_RANGES: dict[str, tuple[float | int | None, float | int | None]] = {
    "eps": (0.0, None),
    "tau": (0.0, None),
    "f_max": (5e-324, None),
    "v_min": (0.0, None),
    "a_max": (0.0, None),
    "pairing": (pc_core.PAIRING_PAPER, pc_core.PAIRING_HELD),
    "reset_mode": (pc_core.RESET_ZERO, pc_core.RESET_CREDIT_ONLY),
    "reset_signal": (pc_core.RESET_SIGNAL_F_VE, pc_core.RESET_SIGNAL_F_VE_PLUS_F_HC),
    "reset_order": (pc_core.RESET_AFTER_UPDATE, pc_core.RESET_BEFORE_UPDATE),
}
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


def find_compiler() -> str | None:
    """``$CC``, else ``gcc``, else ``cc`` on PATH; None if there is none."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def fmi_include_dir() -> Path:
    """fmpy's folder of the FMI headers (fmi2Functions.h ...)."""
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "c-code"


def _adapter():
    from .build import _load_adapter

    return _load_adapter("PassivityController")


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


def _start(kind: str, value) -> str:
    if kind == "Boolean":
        return "true" if value else "false"
    if kind == "Integer":
        return str(int(value))
    return repr(float(value))


def _start_values() -> dict[str, object]:
    """Start values: parameters from PassivityParams, outputs from initial_outputs, inputs 0."""
    import dataclasses

    params = pc_core.PassivityParams()
    outs = dataclasses.asdict(pc_core.initial_outputs(pc_core.initial_state()))
    starts = {f.name: getattr(params, f.name) for f in dataclasses.fields(params)}
    starts.update(outs)
    return starts


def model_description_xml() -> bytes:
    """modelDescription.xml of the native FMU, from the adapter's table and the core's defaults."""
    from .build import UNIT_DEFINITIONS

    adapter = _adapter()
    variables = adapter.VARIABLES
    _check_c_table(variables)
    cls = adapter.PassivityController
    exp = cls.default_experiment
    starts = _start_values()
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": NATIVE_NAME, "guid": model_guid(),
        "description": cls.description + " (native C99 implementation)", "author": cls.author,
        "generationTool": "tdpa-fmu (tdpa.native_build)", "variableNamingConvention": "structured",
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
        raise NativeBuildError(f"unit(s) {', '.join(unknown)} missing from tdpa.build.UNIT_DEFINITIONS")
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
        tattrs = {"start": _start(kind, starts.get(name, 0.0))}
        if kind == "Real" and unit != "1":
            tattrs["unit"] = unit
        lo, hi = PARAMETER_RANGES.get(name, (None, None)) if causality == "parameter" else (None, None)
        if lo is not None:
            tattrs["min"] = _start(kind, lo)
        if hi is not None:
            tattrs["max"] = _start(kind, hi)
        ET.SubElement(sv, kind, tattrs)
    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    for index in outputs:
        ET.SubElement(outs, "Unknown", index=str(index))
    return _xml(root)


def _xml(root: ET.Element) -> bytes:
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode").encode() + b"\n"


def build_description_xml() -> bytes:
    """sources/buildDescription.xml (the FMI 3.0 format, which tools also read for FMI 2.0 source
    FMUs): the C files, C99."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    bc = ET.SubElement(root, "BuildConfiguration", modelIdentifier=NATIVE_NAME)
    sfs = ET.SubElement(bc, "SourceFileSet", language="C99")
    for name in SOURCE_FILES:
        ET.SubElement(sfs, "SourceFile", name=name)
    return _xml(root)


def _compiler_version(cc: str) -> str:
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError):
        return "?"
    return out.splitlines()[0] if out else "?"


def native_source_hash(cc: str | None = None) -> str:
    """SHA-256 over everything that determines the FMU: the C sources, the generated XML (so the
    adapter's table and the core's defaults), the FMI headers, this script, compiler and flags."""
    cc = cc or find_compiler() or "none"
    h = hashlib.sha256()
    h.update(f"{_compiler_version(cc)}\n{' '.join(CFLAGS)}\n".encode())
    parts = [(p.name, p.read_bytes()) for p in native_sources()]
    parts += [("modelDescription.xml", model_description_xml()),
              ("buildDescription.xml", build_description_xml()),
              ("native_build.py", Path(__file__).resolve().read_bytes())]
    parts += [(p.name, p.read_bytes()) for p in sorted(fmi_include_dir().glob("fmi2*.h"))]
    for name, data in parts:
        h.update(name.encode() + b"\0" + data + b"\0")
    return h.hexdigest()


def _stored_hash(fmu: Path) -> str | None:
    try:
        with zipfile.ZipFile(fmu) as zf:
            return zf.read(HASH_ENTRY).decode().strip()
    except (OSError, KeyError, zipfile.BadZipFile):
        return None


def compile_binary(cc: str, out: Path, sources_dir: Path) -> None:
    """Compile the C sources in ``sources_dir`` into the shared library ``out``."""
    cmd = [cc, *CFLAGS, "-I", str(fmi_include_dir()), "-I", str(sources_dir), "-o", str(out),
           *(str(sources_dir / n) for n in SOURCE_FILES), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise NativeBuildError(f"compiling {NATIVE_NAME} failed ({' '.join(cmd)}):\n{proc.stderr.strip()}")


def build_native(out_dir: Path | str = "models", *, force: bool = False, say=print) -> Path | None:
    """Build ``out_dir/PassivityControllerNative.fmu`` (unless up to date) and its readme.

    Returns the FMU's path, or None when there is no C compiler (``say`` gets one line).

    Raises:
        NativeBuildError: the C table disagrees with the adapter's, or the compiler failed.
        tdpa.build.FmuBuildError: fmpy's validation found fault with the FMU.
    """
    from fmpy.validation import validate_fmu

    from .build import FmuBuildError
    from .readmes import _write_if_changed

    out_dir = Path(out_dir)
    _write_if_changed(out_dir / NATIVE_NAME / "readme.md", native_readme_text())
    cc = find_compiler()
    if cc is None:
        say(f"  {NATIVE_NAME}: not built: no C compiler found (set CC or install gcc); the rest is built")
        return None
    dest = out_dir / f"{NATIVE_NAME}.fmu"
    digest = native_source_hash(cc)
    if not force and _stored_hash(dest) == digest:
        return dest
    dest.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="tdpa_build_native_") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        for p in native_sources():
            shutil.copyfile(p, src / p.name)
        binary = Path(tmp) / f"{NATIVE_NAME}.so"
        compile_binary(cc, binary, src)
        with atomic_output(dest) as partial:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
                zf.writestr("modelDescription.xml", model_description_xml())
                zf.write(binary, f"binaries/linux64/{NATIVE_NAME}.so")
                for p in native_sources():
                    zf.write(p, f"sources/{p.name}")
                zf.writestr("sources/buildDescription.xml", build_description_xml())
                zf.writestr(HASH_ENTRY, digest + "\n")
            problems = validate_fmu(partial)
            if problems:
                raise FmuBuildError(f"{NATIVE_NAME}.fmu failed validation:\n  " + "\n  ".join(problems))
    return dest


def native_readme_text() -> str:
    """models/PassivityControllerNative/readme.md."""
    from .readmes import _cell, _unit_cell

    adapter = _adapter()
    starts = _start_values()
    lines = [
        f"# {NATIVE_NAME}",
        "",
        "The PassivityController (time domain passivity observer and series passivity controller with",
        "the Kim & Hannaford 2001 reset heuristic) as a native FMI 2.0 co-simulation FMU: a small C99",
        "library with its sources inside, no Python needed where it is loaded. Same variables, value",
        "references, units, start values and behaviour as the pythonfmu `PassivityController.fmu`; its own",
        f"modelIdentifier `{NATIVE_NAME}` and GUID, so both load in one process.",
        "",
        "- `fmu_src/native/passivity_model.c` / `.h`: parameters, state and `passivity_step`, a",
        "  line-for-line mirror of `fmu_src/tdpa_passivity_core.py`;",
        "- `fmu_src/native/fmi2_controller.c`: the FMI 2.0 glue (instance, call sequence, time check,",
        "  FMU state, logging).",
        "",
        "## Equations (sample n, dT = the communication step)",
        "",
        "```",
        "f2(n)    = f_ve(n) + f_hc(n)",
        "f_r(n)   = f_ve(n) (reset_signal = 0)  or  f2(n) (reset_signal = 1)",
        "quiet    : |f_r(n) + f_reset_noise(n)| < eps;  quiet_time = quiet_time + dT while quiet, else 0",
        "fire     = reset_enabled and quiet and quiet_time >= tau - dT/2 (round(tau/dT) samples)",
        "reset    : E = 0 (reset_mode = 0) or E = min(E, 0) (reset_mode = 1), applied to E(n-1) before",
        "           the update (reset_order = 1) or to E(n) after it (reset_order = 0, the paper)",
        "E(n)     = E(n-1) + v(n) f2(n) dT + f_pc(n-1) v(n-1) dT          pairing = 0 (paper)",
        "E(n)     = E(n-1) + f_out(n-1) v(n) dT                            pairing = 1 (held)",
        "alpha(n) = min(a_max, -E(n) / (dT v(n)^2))   if pc_enabled, E(n) < 0 and |v(n)| > v_min, else 0",
        "f_out(n) = clip(f2(n) + alpha(n) v(n), -f_max, f_max)",
        "f_pc(n)  = f_out(n) - clip(f2(n), -f_max, f_max)",
        "E_pc = sum f_pc v dT;  E_undelivered = sum (alpha v^2 - f_pc v) dT;  reset_count: rising edges",
        "```",
        "",
        "## Variables",
        "",
        "| Variable | vr | Causality | Type | Unit | Start | Range | Description |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for vr, (name, kind, causality, unit, description) in enumerate(adapter.VARIABLES):
        lo, hi = PARAMETER_RANGES.get(name, (None, None)) if causality == "parameter" else (None, None)
        rng = "" if lo is None else (f">= {_start(kind, lo)}" if hi is None else
                                     f"{_start(kind, lo)} .. {_start(kind, hi)}")
        lines.append(f"| `{name}` | {vr} | {causality} | {kind} | {_unit_cell(kind, unit)} | "
                     f"{_start(kind, starts.get(name, 0.0))} | {rng} | {_cell(description)} |")
    flags = " ".join(CFLAGS)
    lines += [
        "",
        "## Exactness",
        "",
        "Every output is the same double as the Python core's for the same inputs and parameters, bit",
        "for bit (`tests/test_native_controller.py` compares with `==` on seeded random input sequences in",
        "every configuration, through fmpy, fmusim and the closed loop). This holds because the C code",
        "performs the same IEEE 754 double operations in the same order (`v * f2 * dT` is `(v * f2) * dT`",
        "in both), and it is compiled without fast-math and without FMA contraction (`-ffp-contract=off`).",
        "A compiler that contracts `a * b + c` into one fused multiply-add, or `-ffast-math`, breaks it.",
        "",
        "## Behaviour",
        "",
        "- NaN, infinite or |x| > 1e100 inputs, or a sample whose results would not be finite:",
        "  `fmi2Discard`, a message naming the variable and its value, state and outputs as before the step.",
        "- Invalid parameters: `fmi2ExitInitializationMode` returns `fmi2Error` naming the parameter, its",
        "  value and the valid range; the instance stays in initialization mode.",
        "- `currentCommunicationPoint` must equal the instance's own time (start time plus the steps taken,",
        "  to 1e-9 relative): otherwise `fmi2Error` with both times.",
        "- A communication step other than 1 ms is allowed (tau and dT follow the step), with one warning.",
        "- Calls out of the FMI 2.0 sequence, unknown value references, setting an output or a parameter",
        "  after initialisation: `fmi2Error` and a message; the instance is unchanged.",
        "- FMU state: get/set/free and serialise/deserialise over the whole instance; the serialised",
        "  layout is fixed (magic `TDPAPCN`, layout version 1, total size, GUID, fields, FNV-1a checksum);",
        "  a foreign, truncated or corrupt blob is refused with `fmi2Error` and the reason.",
        "- `fmi2Reset`: as after `fmi2Instantiate`, parameters back to their start values.",
        "- Messages reach the host's logger only with logging on; categories `logStatusWarning`,",
        "  `logStatusDiscard`, `logStatusError`.",
        "",
        "## Build",
        "",
        "`tdpa build` compiles it with the machine's C compiler (`$CC`, else `gcc`, else `cc`), the FMI 2.0",
        "headers taken from fmpy's `c-code` folder:",
        "",
        "```sh",
        f"gcc {flags} -I <fmpy>/c-code -I sources \\",
        f"    -o binaries/linux64/{NATIVE_NAME}.so sources/passivity_model.c sources/fmi2_controller.c -lm",
        "```",
        "",
        "Without a C compiler `tdpa build` says so in one line and builds the other FMUs.",
        "",
        "## On another platform",
        "",
        "The FMU is also a source FMU (`sources/` with `buildDescription.xml`, and `SourceFiles` in",
        "modelDescription.xml). Compile the two `.c` files with the FMI 2.0 headers on the include path",
        "into `binaries/<platform>/" + NATIVE_NAME + ".<so|dll|dylib>`, keeping IEEE doubles and no FMA",
        "contraction (`-ffp-contract=off` for gcc/clang, `/fp:precise` for MSVC; on 32-bit x86 also",
        "`-msse2 -mfpmath=sse`, so no x87 extended precision), or let fmpy do it:",
        "",
        "```python",
        "from fmpy import extract",
        "from fmpy.build import build_platform_binary",
        "",
        f"d = extract('{NATIVE_NAME}.fmu')",
        "build_platform_binary(d, cmake_options={'CMAKE_C_FLAGS:STRING': '-ffp-contract=off'})",
        "```",
        "",
    ]
    return "\n".join(lines)
