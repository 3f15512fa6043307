"""Build the pythonfmu FMUs (the controller and the plant) from their adapters in ``fmu_src/``.

:func:`build_pythonfmu` packs each adapter with its core and the FMI glue the adapters share
(``tdpa_fmi_glue.py``, a copy in each FMU) using pythonfmu, then completes the
``modelDescription.xml`` pythonfmu cannot write (``UnitDefinitions`` and ``unit=`` on every Real
variable, the unit table being the adapter's ``UNITS``; the parameters' ranges; the project's
``version``; the model structure of :mod:`tdpa.build.model_structure`), adds the model's readme
as ``documentation/index.html`` (:mod:`tdpa.build.fmu_docs`), keeps only the binaries of
:data:`SHIPPED_PLATFORMS`, stores a hash of the sources in ``resources/build_hash.txt`` so an
up-to-date FMU is not rebuilt (:func:`source_hash`: what goes into the FMU, not this module's
other code), and refuses an FMU that ``fmpy.validation.validate_fmu`` finds fault with.
:func:`tdpa.build.build_fmus` builds these and everything else.
"""
from __future__ import annotations

import hashlib
import inspect
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from tdpa.build import pyhost
from tdpa.build.common import (
    ALL_FMU_NAMES,
    FMU_NAMES,
    HASH_ENTRY,
    SRC_DIR,
    UNIT_DEFINITIONS,
    FmuBuildError,
    adapter_module_names,
    atomic_output,
    check_name,
    isolated_imports,
    load_adapter,
    stored_hash,
)
from tdpa.build.fmu_docs import DOC_ENTRY
from tdpa.build.model_structure import PROJECT_VERSION, declare_structure, initial_dependencies
from tdpa.build.native_model import fmi_ranges
from tdpa.build.readmes import documentation_html

__all__ = ["fmu_paths", "source_hash", "is_stale", "parameter_ranges", "build_pythonfmu", "SHIPPED_PLATFORMS"]

# each FMU's core, and the cores it imports (bundled with it)
_TWOPORT_FILES = ("tdpa_twoport_core.py", "tdpa_passivity_core.py")
_CORE_FILES = {"PassivityController": ("tdpa_passivity_core.py",), "ExcaliburWall": ("tdpa_excalibur_core.py",),
               "TwoPortController": _TWOPORT_FILES, "DelayChannel": ("tdpa_channel_core.py", *_TWOPORT_FILES),
               "SlaveWall": ("tdpa_slave_core.py", *_TWOPORT_FILES, "tdpa_excalibur_core.py"),
               # a multi-axis core builds on the one-axis core it names second
               "PassivityController3": ("tdpa_multiaxis_core.py", "tdpa_passivity_core.py"),
               "ExcaliburBlocks": ("tdpa_excalibur3_core.py", "tdpa_excalibur_core.py")}
_GLUE_FILE = "tdpa_fmi_glue.py"  # bundled into every FMU

_BUILD_OPTIONS = dict(
    # the FMU runs Python code: it needs a Python interpreter with pythonfmu where it is loaded
    needsExecutionTool=True,
    canHandleVariableCommunicationStepSize=True,
    canGetAndSetFMUstate=True,
    canSerializeFMUstate=True,
)


def fmu_paths(out_dir: Path | str = "models") -> dict[str, Path]:
    """Where each FMU lives (or will) in ``out_dir``."""
    return {name: Path(out_dir) / f"{name}.fmu" for name in ALL_FMU_NAMES}


def _source_files(name: str) -> list[Path]:
    """Adapter, core and glue: the script and the project files of the FMU."""
    return [SRC_DIR / f"{name}.py", *(SRC_DIR / f for f in _CORE_FILES[name]), SRC_DIR / _GLUE_FILE]


def source_hash(name: str) -> str:
    """SHA-256 over what goes into the FMU: its adapter, core and glue, the pythonfmu version,
    the build options, the unit table, the code that writes the FMU (:data:`_FMU_SHAPING`) and
    its documentation (the readme); not the reference results."""
    check_name(name)
    import pythonfmu

    h = hashlib.sha256()
    h.update(f"pythonfmu {pythonfmu.__version__}\nversion {PROJECT_VERSION}\n".encode())
    for path in _source_files(name):
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    h.update(repr(sorted(_BUILD_OPTIONS.items())).encode() + repr(UNIT_DEFINITIONS).encode() + b"\0")
    for function in _FMU_SHAPING:
        h.update(inspect.getsource(function).encode() + b"\0")
    h.update(pyhost.hash_text().encode())  # the C-host loader and the libpython it records
    h.update(documentation_html(name))  # documentation/index.html: the readme goes into the FMU
    return h.hexdigest()


def is_stale(out_dir: Path | str, name: str) -> bool:
    """True when ``out_dir/<name>.fmu`` is missing or was built from other sources."""
    check_name(name)
    return stored_hash(fmu_paths(out_dir)[name]) != source_hash(name)


def parameter_ranges(name: str) -> dict[str, tuple]:
    """``{parameter: (min, max)}`` (None: no bound) that the FMU ``name`` declares: the ranges of
    its core's ``PARAMETER_SPECS`` (the core the adapter bundles;
    :func:`tdpa.build.native_model.fmi_ranges`: a Real that must be > 0 gets the smallest positive
    normal double as its min); the controller's are the native FMU's too."""
    return fmi_ranges(load_adapter(name).CORE.PARAMETER_SPECS)


def _bound_text(kind: str, value) -> str:
    return str(int(value)) if kind == "Integer" else repr(float(value))


def _add_units(xml_bytes: bytes, units: dict[str, str], ranges: dict[str, tuple] | None = None) -> bytes:
    """modelDescription.xml with UnitDefinitions, ``unit=`` on each Real variable and the
    parameters' ``min``/``max`` from ``ranges`` (pythonfmu 0.7.0 writes neither)."""
    root = ET.fromstring(xml_bytes)
    missing = []
    used = set()
    for sv in root.iter("ScalarVariable"):
        if sv.get("causality") == "parameter":
            lo, hi = (ranges or {}).get(sv.get("name"), (None, None))
            for kind in ("Real", "Integer"):
                elem = sv.find(kind)
                if elem is not None:
                    if lo is not None:
                        elem.set("min", _bound_text(kind, lo))
                    if hi is not None:
                        elem.set("max", _bound_text(kind, hi))
        real = sv.find("Real")
        if real is None:
            continue
        unit = units.get(sv.get("name"))
        if unit is None:
            missing.append(sv.get("name"))
        elif unit != "1":  # dimensionless Reals are left without a unit
            real.set("unit", unit)
            used.add(unit)
    if missing:
        raise FmuBuildError(f"no unit for Real variable(s) {', '.join(missing)} in the adapter's UNITS")
    unknown = used - UNIT_DEFINITIONS.keys()
    if unknown:
        raise FmuBuildError(f"unit(s) {', '.join(sorted(unknown))} missing from UNIT_DEFINITIONS")
    defs = ET.Element("UnitDefinitions")
    for unit in sorted(used):
        u = ET.SubElement(defs, "Unit", name=unit)
        ET.SubElement(u, "BaseUnit", {k: str(v) for k, v in UNIT_DEFINITIONS[unit].items()})
    # FMI 2.0 schema order: ModelExchange?, CoSimulation?, UnitDefinitions?, ...
    children = list(root)
    pos = max((i + 1 for i, c in enumerate(children) if c.tag in ("ModelExchange", "CoSimulation")),
              default=0)
    root.insert(pos, defs)
    ET.indent(root)
    text = ET.tostring(root, encoding="unicode")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + text.encode("utf-8") + b"\n"


def _declare(xml_bytes: bytes, calculated: dict[str, tuple[str, ...]]) -> bytes:
    """modelDescription.xml with the project's version and the model structure of
    :func:`tdpa.build.model_structure.declare_structure` (``calculated``: ``{output: parameters}``)."""
    root = ET.fromstring(xml_bytes)
    root.set("version", PROJECT_VERSION)
    declare_structure(root, calculated)
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode").encode("utf-8") + b"\n"


# the platforms whose binary the pythonfmu FMUs keep: pythonfmu's win64 DLL needs Python on
# Windows (python3X.dll of the building version and its standard library), has no loader there
# and is never loaded by a test, so it is left out (README: platforms)
SHIPPED_PLATFORMS = ("linux64",)


def _not_shipped(entry: str) -> bool:
    parts = entry.split("/")
    return parts[0] == "binaries" and len(parts) > 2 and parts[1] not in SHIPPED_PLATFORMS


def _postprocess(raw_fmu: Path, dest: Path, units: dict[str, str], digest: str,
                 ranges: dict[str, tuple] | None = None, calculated: dict | None = None,
                 documentation: bytes | None = None) -> None:
    with zipfile.ZipFile(raw_fmu) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        if documentation is not None:
            zout.writestr(DOC_ENTRY, documentation)
        for item in zin.infolist():
            if item.filename == DOC_ENTRY or _not_shipped(item.filename):
                continue
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = _declare(_add_units(data, units, ranges), calculated or {})
            zout.writestr(item, data)
        zout.writestr(HASH_ENTRY, digest + "\n")


def _build_one(name: str, dest: Path) -> None:
    from fmpy.validation import validate_fmu
    from pythonfmu.builder import FmuBuilder

    adapter = load_adapter(name)
    units = adapter.UNITS
    digest = source_hash(name)
    script, *project_files = _source_files(name)
    dest.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"tdpa_build_{name}_") as tmp:
        with isolated_imports(*adapter_module_names(name)):
            raw = FmuBuilder.build_FMU(script, dest=Path(tmp) / "raw", project_files=project_files,
                                       **_BUILD_OPTIONS)
        pyhost.add_loader(raw, name)  # so C hosts load it (tdpa.build.pyhost)
        # write next to the destination and rename, so a reader never sees a half-written FMU
        with atomic_output(dest) as partial:
            _postprocess(Path(raw), Path(partial), units, digest, parameter_ranges(name),
                         initial_dependencies(adapter), documentation_html(name))
            problems = validate_fmu(str(partial))
            if problems:
                raise FmuBuildError(f"{name}.fmu failed validation:\n  " + "\n  ".join(problems))


# the code that writes an FMU: its source is part of the FMU build hash (add a new build step here)
_FMU_SHAPING = (parameter_ranges, _bound_text, _add_units, _declare, _not_shipped, _postprocess, _build_one,
                initial_dependencies, declare_structure)


def build_pythonfmu(out_dir: Path | str = "models", *, names=None, force: bool = False) -> dict[str, Path]:
    """Build the pythonfmu FMUs (the haptic loop's :data:`FMU_NAMES`, or ``names`` of
    :data:`ALL_FMU_NAMES`) into ``out_dir`` when stale or ``force``; returns ``{name: path}``.
    Says in one line (stderr) when C hosts will not load them (no shared libpython, no C compiler
    for the loader)."""
    out_dir = Path(out_dir)
    names = FMU_NAMES if names is None else tuple(names)
    for name in names:
        check_name(name)
    paths = fmu_paths(out_dir)
    stale = [name for name in names if force or is_stale(out_dir, name)]
    note = pyhost.problem() if stale else None
    if note:
        print(note, file=sys.stderr)  # one line: C hosts will not load these FMUs
    for name in stale:
        _build_one(name, paths[name])
    return {name: paths[name] for name in names}
