"""Build the project's FMUs and their reference results (the readmes: :mod:`tdpa.readmes`).

``build_fmus`` packs each adapter in ``fmu_src/`` with its core and the FMI glue the adapters share
(``tdpa_fmi_glue.py``, a copy in each FMU) using pythonfmu, then completes the
``modelDescription.xml`` pythonfmu cannot write (``UnitDefinitions`` and ``unit=`` on every Real
variable; the unit table is the adapter's ``UNITS``), stores a hash of the sources in
``resources/build_hash.txt`` so an up-to-date FMU is not rebuilt (:func:`source_hash`: what goes
into the FMU, not this module's other code or the readmes' prose), and refuses an FMU that
``fmpy.validation.validate_fmu`` finds fault with.

``write_reference_results`` runs each core alone on a fixed input sequence and writes
``<model>/reference.csv`` (fmpy CSV format, row 0 = outputs after initialisation, row k = outputs
after sample k at time k*dT). The FMU tests check both the built FMU and the core against them.
"""
from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import inspect
import math
import sys
import tempfile
import zipfile
from contextlib import contextmanager
from pathlib import Path
from xml.etree import ElementTree as ET

from tdpa import fmu_src
from tdpa.fmu_src import tdpa_excalibur_core as plant_core
from tdpa.fmu_src import tdpa_passivity_core as pc_core

from . import pyhost
from .files import HASH_ENTRY, atomic_output, stored_hash
from .native_model import fmi_ranges
from .results import write_table
from .system import TimeGrid

__all__ = [
    "FMU_NAMES",
    "FmuBuildError",
    "fmu_paths",
    "source_hash",
    "is_stale",
    "parameter_ranges",
    "build_fmus",
    "build_loop_packages",
    "controller_reference_case",
    "plant_reference_case",
    "reference_columns",
    "controller_reference_rows",
    "plant_outputs",
    "plant_reference_rows",
    "write_reference_results",
]

FMU_NAMES = ("PassivityController", "ExcaliburWall")
SRC_DIR = Path(fmu_src.__file__).resolve().parent
_CORE_FILES = {"PassivityController": "tdpa_passivity_core.py", "ExcaliburWall": "tdpa_excalibur_core.py"}
_GLUE_FILE = "tdpa_fmi_glue.py"  # bundled into every FMU

# FMI 2.0 base-unit exponents of every unit the adapters use
UNIT_DEFINITIONS = {
    "N": {"kg": 1, "m": 1, "s": -2},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "N.s/m": {"kg": 1, "s": -1},
    "N/m": {"kg": 1, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2},
    "s": {"s": 1},
    "kg": {"kg": 1},
    "Hz": {"s": -1},
}

_BUILD_OPTIONS = dict(
    # the FMU runs Python code: it needs a Python interpreter with pythonfmu where it is loaded
    needsExecutionTool=True,
    canHandleVariableCommunicationStepSize=True,
    canGetAndSetFMUstate=True,
    canSerializeFMUstate=True,
)


class FmuBuildError(RuntimeError):
    """A built FMU failed validation or its sources are inconsistent."""


def _check_name(name: str) -> None:
    if name not in FMU_NAMES:
        raise ValueError(f"unknown FMU {name!r}; known: {', '.join(FMU_NAMES)}")


def fmu_paths(out_dir: Path | str = "models") -> dict[str, Path]:
    """Where each FMU lives (or will) in ``out_dir``."""
    return {name: Path(out_dir) / f"{name}.fmu" for name in FMU_NAMES}


def _source_files(name: str) -> list[Path]:
    """Adapter, core and glue: the script and the project files of the FMU."""
    return [SRC_DIR / f"{name}.py", SRC_DIR / _CORE_FILES[name], SRC_DIR / _GLUE_FILE]


def source_hash(name: str) -> str:
    """SHA-256 over what goes into the FMU: its adapter, core and glue, the pythonfmu version,
    the build options, the unit table and the code that writes the FMU (:data:`_FMU_SHAPING`);
    not the readmes or the reference results."""
    _check_name(name)
    import pythonfmu

    h = hashlib.sha256()
    h.update(f"pythonfmu {pythonfmu.__version__}\n".encode())
    for path in _source_files(name):
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    h.update(repr(sorted(_BUILD_OPTIONS.items())).encode() + repr(UNIT_DEFINITIONS).encode() + b"\0")
    for function in _FMU_SHAPING:
        h.update(inspect.getsource(function).encode() + b"\0")
    h.update(pyhost.hash_text().encode())  # the C-host loader and the libpython it records
    return h.hexdigest()


def is_stale(out_dir: Path | str, name: str) -> bool:
    """True when ``out_dir/<name>.fmu`` is missing or was built from other sources."""
    _check_name(name)
    return stored_hash(fmu_paths(out_dir)[name]) != source_hash(name)


@contextmanager
def _isolated_imports(*module_names: str):
    """Leave ``sys.path`` and the named ``sys.modules`` entries as they were.

    pythonfmu's builder inserts the script's folder into ``sys.path`` and imports the adapter by
    its module name; the pythonfmu wrapper later instantiates whatever module of that name is in
    ``sys.modules``. Without this, an FMU loaded in the building process would run the source
    tree's adapter instead of its bundled copy, and a second build would reuse a stale module.
    """
    saved_path = list(sys.path)
    saved = {n: sys.modules.pop(n) for n in module_names if n in sys.modules}
    importlib.invalidate_caches()
    try:
        yield
    finally:
        sys.path[:] = saved_path
        for n in module_names:
            sys.modules.pop(n, None)
        sys.modules.update(saved)


def _adapter_names(name: str) -> tuple[str, ...]:
    return (name, f"_{name}_core", f"_{name}_glue", f"_tdpa_build_{name}")


def _load_adapter(name: str):
    """The adapter module (for its UNITS and VARIABLES tables), without leaving it imported."""
    _check_name(name)
    with _isolated_imports(*_adapter_names(name)):
        mod_name = f"_tdpa_build_{name}"
        spec = importlib.util.spec_from_file_location(mod_name, SRC_DIR / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[mod_name] = module
        spec.loader.exec_module(module)
        return module


def parameter_ranges(name: str) -> dict[str, tuple]:
    """``{parameter: (min, max)}`` (None: no bound) that the FMU ``name`` declares: the ranges of
    its core's ``PARAMETER_SPECS`` (the core the adapter bundles; :func:`tdpa.native_model.fmi_ranges`;
    the controller's are the native FMU's too)."""
    return fmi_ranges(_load_adapter(name)._core.PARAMETER_SPECS)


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


def _postprocess(raw_fmu: Path, dest: Path, units: dict[str, str], digest: str,
                 ranges: dict[str, tuple] | None = None) -> None:
    with zipfile.ZipFile(raw_fmu) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = _add_units(data, units, ranges)
            zout.writestr(item, data)
        zout.writestr(HASH_ENTRY, digest + "\n")


def _build_one(name: str, dest: Path) -> None:
    from fmpy.validation import validate_fmu
    from pythonfmu.builder import FmuBuilder

    units = _load_adapter(name).UNITS
    digest = source_hash(name)
    script, *project_files = _source_files(name)
    dest.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"tdpa_build_{name}_") as tmp:
        with _isolated_imports(*_adapter_names(name)):
            raw = FmuBuilder.build_FMU(script, dest=Path(tmp) / "raw", project_files=project_files,
                                       **_BUILD_OPTIONS)
        pyhost.add_loader(raw, name)  # so C hosts load it (tdpa.pyhost)
        # write next to the destination and rename, so a reader never sees a half-written FMU
        with atomic_output(dest) as partial:
            _postprocess(Path(raw), Path(partial), units, digest, parameter_ranges(name))
            problems = validate_fmu(str(partial))
            if problems:
                raise FmuBuildError(f"{name}.fmu failed validation:\n  " + "\n  ".join(problems))


# the code that writes an FMU: its source is part of the FMU build hash (add a new build step here)
_FMU_SHAPING = (parameter_ranges, _bound_text, _add_units, _postprocess, _build_one)


def build_fmus(out_dir: Path | str = "models", *, names=None, force: bool = False) -> dict[str, Path]:
    """Build the FMUs (all, or ``names``) into ``out_dir``; returns ``{name: path}``.

    An FMU whose stored source hash matches is kept unless ``force``. The readmes in
    ``out_dir/<name>/readme.md`` are (re)written as well. When both FMUs are built, the closed
    loop is also packed as ``out_dir/HapticLoop.ssp`` (:func:`tdpa.ssp.write_ssp`) and
    ``out_dir/HapticLoop.fmu`` (:func:`tdpa.container.build_container`), each rewritten only
    when missing, built from other FMU files, or ``force``.
    """
    out_dir = Path(out_dir)
    names = FMU_NAMES if names is None else tuple(names)
    for name in names:
        _check_name(name)
    paths = fmu_paths(out_dir)
    stale = [name for name in names if force or is_stale(out_dir, name)]
    note = pyhost.problem() if stale else None
    if note:
        print(note, file=sys.stderr)  # one line: C hosts will not load these FMUs
    for name in stale:
        _build_one(name, paths[name])
    from .readmes import write_readmes

    write_readmes(out_dir, names=names)
    if set(FMU_NAMES) <= set(names):
        build_loop_packages(out_dir, force=force)
    if "PassivityController" in names:  # and the native C controller (no C compiler: says so, skips it)
        from .native_build import build_native
        build_native(out_dir, force=force)
    if "ExcaliburWall" in names:  # and the native C plant
        from .native_plant import build_native_plant
        build_native_plant(out_dir, force=force)
    return {name: paths[name] for name in names}


def build_loop_packages(out_dir: Path | str = "models", *, force: bool = False) -> dict[str, Path]:
    """Write ``HapticLoop.ssp`` and ``HapticLoop.fmu`` from the FMUs in ``out_dir`` (when stale
    or ``force``); returns ``{file name: path}``."""
    from . import container, ssp

    out_dir = Path(out_dir)
    ssp_path, container_path = out_dir / ssp.SSP_NAME, out_dir / container.CONTAINER_NAME
    if force or ssp.is_stale(ssp_path, models_dir=out_dir):
        ssp.write_ssp(ssp_path, models_dir=out_dir)
    if force or container.is_stale(container_path, models_dir=out_dir):
        container.build_container(container_path, models_dir=out_dir)
    return {ssp.SSP_NAME: ssp_path, container.CONTAINER_NAME: container_path}


# ---------------------------------------------------------------------------------------------
# reference results

def reference_columns(name: str) -> tuple[str, ...]:
    """Columns of ``<name>/reference.csv``: ``time`` and the FMU's outputs in registration order."""
    return ("time", *_load_adapter(name).OUTPUT_NAMES)


def controller_reference_case() -> dict:
    """The fixed controller test sequence: 200 samples at 1 kHz, reset on, f_max = 30 N.

    - n = 0..29, free-space approach: v = 0.2 m/s, f_ve = 0, f_hc = -1 N (friction compensation
      opposes v, so the network generates energy): the PC fires until the reset rule (10 quiet
      samples) zeroes the PO.
    - n = 30..129, contact: position x = 1.5 mm + 1 mm sin(2 pi 20 t'), v by backward difference,
      f_ve = 20 kN/m x two samples late (a delayed spring generates energy; f_ve >= 10 N, so no
      reset). The PC fires; where f_ve > f_max its force is clipped (n = 55, 56) and the debt left
      is still there while the device stops (t' frozen, v = 0 for n = 57..59).
    - n = 130..199, release: f_ve = 0, v = -0.1 m/s with f_hc = +1 N until n = 179, then v = 0,
      f_hc = 0; the reset fires again.
    """
    dt = 1e-3
    k_wall = 20e3
    hold = (56, 59)  # t' frozen over [56, 59): v = 0 for n = 57..59
    v, f_ve, f_hc = [], [], []

    def x_contact(n):
        m = n - 30
        h0, h1 = hold[0] - 30, hold[1] - 30
        m = m if m < h0 else (h0 if m < h1 else m - (h1 - h0))
        return 1.5e-3 + 1e-3 * math.sin(2.0 * math.pi * 20.0 * m * dt)

    for n in range(200):
        if n < 30:
            v.append(0.2)
            f_ve.append(0.0)
            f_hc.append(-1.0)
        elif n < 130:
            v.append((x_contact(n) - x_contact(n - 1)) / dt)
            f_ve.append(k_wall * x_contact(n - 2))
            f_hc.append(0.0)
        else:
            moving = n < 180
            v.append(-0.1 if moving else 0.0)
            f_ve.append(0.0)
            f_hc.append(1.0 if moving else 0.0)
    return {"parameters": {"reset_enabled": True, "f_max": 30.0}, "dt": dt, "v": v, "f_ve": f_ve,
            "f_hc": f_hc}


def plant_reference_case() -> dict:
    """The fixed plant test sequence: default parameters, 300 steps of 1 ms.

    f_cmd = 30 N sin(2 pi 8 t) for k < 150, 250 N (beyond the 200 N limit) for 150 <= k < 170,
    -40 N for 170 <= k < 220, then 0.
    """
    h = 1e-3
    f_cmd = []
    for k in range(300):
        if k < 150:
            f_cmd.append(30.0 * math.sin(2.0 * math.pi * 8.0 * k * h))
        elif k < 170:
            f_cmd.append(250.0)
        elif k < 220:
            f_cmd.append(-40.0)
        else:
            f_cmd.append(0.0)
    return {"parameters": {}, "h": h, "f_cmd": f_cmd}


def controller_reference_rows(case: dict | None = None) -> list[dict]:
    """``{time, output: value}`` rows of the core on ``case`` (default: the reference case)."""
    case = controller_reference_case() if case is None else case
    params = pc_core.PassivityParams(**case["parameters"]).validate()
    dt = case["dt"]
    state = pc_core.initial_state()
    grid = TimeGrid(0.0, dt, len(case["v"]))
    rows = [dict(time=0.0, **dataclasses.asdict(pc_core.initial_outputs(state)))]
    for k, (v, f_ve, f_hc) in enumerate(zip(case["v"], case["f_ve"], case["f_hc"], strict=True), start=1):
        state, out = pc_core.passivity_step(params, state, v=v, f_ve=f_ve, f_hc=f_hc, dt=dt)
        rows.append(dict(time=grid.time(k), **dataclasses.asdict(out)))
    return rows


def plant_outputs(p, s) -> dict:
    """The ExcaliburWall FMU's outputs for parameters ``p`` and plant state ``s``."""
    return dataclasses.asdict(plant_core.outputs_of(p, s))


def plant_reference_rows(case: dict | None = None, initial_step: float = 1e-3) -> list[dict]:
    """``{time, output: value}`` rows of the core on ``case`` (default: the reference case)."""
    case = plant_reference_case() if case is None else case
    p = plant_core.ExcaliburParams.from_fmu_values(case["parameters"]).validate()
    h = case["h"]
    s = plant_core.initial_state(p, initial_step)
    grid = TimeGrid(0.0, h, len(case["f_cmd"]))
    rows = [dict(time=0.0, **plant_outputs(p, s))]
    for k, f in enumerate(case["f_cmd"], start=1):
        s, _ = plant_core.plant_step(p, s, f_cmd=f, h=h)
        rows.append(dict(time=grid.time(k), **plant_outputs(p, s)))
    return rows


def write_reference_results(out_dir: Path | str = "models") -> dict[str, Path]:
    """Write ``out_dir/<name>/reference.csv`` from the cores alone; returns ``{name: path}``."""
    out_dir = Path(out_dir)
    rows = {"PassivityController": controller_reference_rows(), "ExcaliburWall": plant_reference_rows()}
    written = {}
    for name in FMU_NAMES:
        path = out_dir / name / "reference.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        written[name] = write_table(path, reference_columns(name), rows[name])
    return written
