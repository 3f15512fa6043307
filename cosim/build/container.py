"""The closed loop as one FMU: ``models/HapticLoop.fmu``, an FMI 3.0 co-simulation container
made with ``fmpy.container_fmu`` from ``ExcaliburWall.fmu`` (instance ``plant``) and
``PassivityController.fmu`` (instance ``controller``) with the five connections of
:data:`tdpa.loop.CONNECTIONS`.

Run it like any FMU (always pass the output interval, see ``docs/using-in-other-tools.md``)::

    fmpy simulate models/HapticLoop.fmu --output-interval 0.001
    fmpy simulate models/HapticLoop.fmu --output-interval 0.001 --start-values reset_enabled false

Interface (start values are the fig6 experiment): parameters ``k_wall`` (plant), ``pc_enabled``,
``reset_enabled``, ``eps``, ``tau`` (controller); outputs ``x``, ``f_out``, ``E_obs``, ``f_pc``
and, so a result can go straight into :func:`tdpa.metrics.run_metrics`, ``x_true``, ``f_ve``,
``f_applied``, ``in_contact`` (plant) and ``E_pc``, ``reset_count`` (controller).

Coupling semantics of fmpy's container (0.3.32, Rust ``container_fmu`` binary), as checked by
``tests/loop/test_interop.py``: every ``fmi3DoStep(t, H)`` runs internal steps of the fixed
``fixedInternalStepSize`` (1 ms) until ``t + H``; each internal step calls ``fmi2DoStep`` on
*all* components with the inputs they hold, *then* copies every connection (output -> input):
a Jacobi master, one sample of delay on every connection. ``fmi3ExitInitializationMode``
copies the connections once (the components' initial outputs reach the inputs) before the
components leave initialisation, which is what :mod:`tdpa.master` does in Jacobi mode, so the
container reproduces ``simulate_system(..., coupling="jacobi")`` exactly. Its own time is
accumulated (``time += h``), but the FMUs only use the step size, which is always exactly h.

fmpy 0.3.32 needs these workarounds, applied here:

- connection variable types are written as the FMU's FMI 2 type (``Real``), which the container
  does not understand: the connection's start connectors are given as ``Float64``;
- the container answers value reference 0 with its time, and fmpy numbers the model variables
  from 0: an independent ``time`` must be the first model variable, else every value is
  shifted by one variable;
- fmpy writes no ``<ModelStructure>`` of its own: the outputs are listed as ``Output`` and
  ``InitialUnknown`` here, so ``fmpy validate`` finds no problem.

The container declares only the platforms every embedded FMU has a binary for
(:func:`container_platforms`: x86_64-linux, the one platform the pythonfmu FMUs keep a binary
for; fmpy also ships Windows and darwin binaries of the container, which could not load the
children). Its parameters and outputs carry the units
of the variables they map to.

The FMU carries ``resources/build_hash.txt`` (a hash of this module and of both FMU files), so
:func:`is_stale` tells when it must be rebuilt after an FMU changed.
"""
from __future__ import annotations

import hashlib
import tempfile
import uuid
import zipfile
from pathlib import Path

from tdpa.build import fmu_docs
from tdpa.build.common import HASH_ENTRY, ZIP_DATE, FmuBuildError, atomic_output, stored_hash, xml_literal
from tdpa.build.fmu_docs import DOC_ENTRY, container_documentation
from tdpa.build.model_structure import PROJECT_VERSION
from tdpa.build.ssp import fig6_parameters
from tdpa.loop import CONNECTIONS, FMU_FILES, ORDER
from tdpa.scenarios import STOP_TIME_S

__all__ = [
    "CONTAINER_NAME",
    "HASH_ENTRY",
    "PARAMETERS",
    "OUTPUTS",
    "STEP_SIZE_S",
    "child_platforms",
    "container_platforms",
    "container_hash",
    "is_stale",
    "build_container",
]

CONTAINER_NAME = "HapticLoop.fmu"
STEP_SIZE_S = 1e-3
# container variable -> (instance, FMU variable)
PARAMETERS: dict[str, tuple[str, str]] = {
    "k_wall": ("plant", "k_wall"),
    "pc_enabled": ("controller", "pc_enabled"),
    "reset_enabled": ("controller", "reset_enabled"),
    "eps": ("controller", "eps"),
    "tau": ("controller", "tau"),
}
OUTPUTS: dict[str, tuple[str, str]] = {
    "x": ("plant", "x"),
    "f_out": ("controller", "f_out"),
    "E_obs": ("controller", "E_obs"),
    "f_pc": ("controller", "f_pc"),
    "x_true": ("plant", "x_true"),
    "f_ve": ("plant", "f_ve"),
    "f_applied": ("plant", "f_applied"),
    "in_contact": ("plant", "in_contact"),
    "E_pc": ("controller", "E_pc"),
    "reset_count": ("controller", "reset_count"),
}
_FMI3_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
# FMI 2 platform folder of a child -> the container binary's FMI 3 platform folder
_FMI3_PLATFORM = {"linux64": "x86_64-linux", "win64": "x86_64-windows", "darwin64": "x86_64-darwin"}


def _fmu_paths(models_dir: Path) -> dict[str, Path]:
    return {name: models_dir / FMU_FILES[name] for name in ORDER}


def child_platforms(fmu: Path | str) -> set[str]:
    """The FMI 2 platforms (``linux64``, ...) an FMU has a co-simulation binary for."""
    from fmpy import read_model_description

    identifier = read_model_description(str(fmu), validate=False).coSimulation.modelIdentifier
    with zipfile.ZipFile(fmu) as zf:
        return {parts[1] for parts in (n.split("/") for n in zf.namelist())
                if len(parts) == 3 and parts[0] == "binaries"
                and parts[2] in (f"{identifier}.so", f"{identifier}.dll", f"{identifier}.dylib")}


def container_platforms(models_dir: Path | str = "models") -> set[str]:
    """The FMI 3 platforms the container can run on: those every embedded FMU has a binary for
    (fmpy ships its container binary for four; the pythonfmu children keep linux64 only)."""
    common = set.intersection(*(child_platforms(p) for p in _fmu_paths(Path(models_dir)).values()))
    return {_FMI3_PLATFORM[p] for p in common if p in _FMI3_PLATFORM}


def container_hash(models_dir: Path | str = "models") -> str:
    """SHA-256 over what determines the container: this module, its parameter values, the FMUs."""
    import fmpy

    h = hashlib.sha256(f"fmpy {fmpy.__version__}\n".encode())
    h.update(Path(__file__).read_bytes() + b"\0")
    h.update(Path(fmu_docs.__file__).read_bytes() + b"\0")  # documentation/index.html
    h.update(repr(sorted(fig6_parameters().items())).encode() + b"\0")
    for name, p in _fmu_paths(Path(models_dir)).items():
        h.update(name.encode() + b"\0" + hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def is_stale(path: Path | str, *, models_dir: Path | str = "models") -> bool:
    """True when the container at ``path`` is missing or was built from other FMUs."""
    stored = stored_hash(path)
    return stored is None or stored != container_hash(models_dir)


def _configuration(models_dir: Path):
    import attrs
    from fmpy import read_model_description
    from fmpy.container_fmu.config import Component, Configuration, Connection
    from fmpy.model_description import (
        BaseUnit,
        CoSimulation,
        DefaultExperiment,
        ModelDescription,
        ModelVariable,
        Unit,
        Unknown,
    )

    paths = _fmu_paths(models_dir)
    mds = {name: read_model_description(str(p)) for name, p in paths.items()}
    comps = {name: Component(name=name, filename=paths[name], modelDescription=mds[name]) for name in ORDER}
    variables = {name: {v.name: v for v in md.modelVariables} for name, md in mds.items()}
    units = {u.name: u for md in mds.values() for u in md.unitDefinitions}
    start = fig6_parameters()

    used_units: set[str] = set()
    model_variables = [ModelVariable(type="Float64", variability="continuous", causality="independent",
                                     name="time", description="Simulation time")]
    mappings = {}
    outputs = []
    for container_name, (inst, var_name) in PARAMETERS.items():
        v = variables[inst][var_name]
        value = start.get(f"{inst}.{var_name}", v.start)
        mv = ModelVariable(type=_FMI3_TYPE[v.type], variability="fixed", causality="parameter",
                           initial="exact", name=container_name, start=xml_literal(value),
                           description=f"{inst}.{var_name}: {v.description}",
                           unit=v.unit if v.type == "Real" else None)
        model_variables.append(mv)
        mappings[mv] = [(comps[inst], v)]
    for container_name, (inst, var_name) in OUTPUTS.items():
        v = variables[inst][var_name]
        mv = ModelVariable(type=_FMI3_TYPE[v.type],
                           variability="continuous" if v.type == "Real" else "discrete",
                           causality="output", initial="calculated", name=container_name,
                           description=f"{inst}.{var_name}: {v.description}",
                           unit=v.unit if v.type == "Real" else None)
        model_variables.append(mv)
        mappings[mv] = [(comps[inst], v)]
        outputs.append(mv)
    for mv in model_variables:
        if mv.unit:
            used_units.add(mv.unit)

    connections = []
    for text in CONNECTIONS:
        (si, sv), (di, dv) = (tuple(e.strip().split(".")) for e in text.split("->"))
        src, dst = variables[si][sv], variables[di][dv]
        if src.type != "Real" or dst.type != "Real":
            raise ValueError(f"connection {text!r}: only Real connections are supported here")
        # workaround: fmpy writes the connection type from the start connector (FMI 2 "Real"),
        # which the container binary does not know; same variable, FMI 3 type name
        connections.append(Connection(comps[si], [attrs.evolve(src, type="Float64")], comps[di], [dst]))

    token = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "tdpa-fmu/HapticLoop/" + container_hash(models_dir))) + "}"
    md = ModelDescription(
        fmiVersion="3.0",
        modelName="HapticLoop",
        version=PROJECT_VERSION,
        instantiationToken=token,
        description="Haptic wall contact with time domain passivity control (Kim & Hannaford 2001): "
                    "ExcaliburWall + PassivityController in an fmpy container (Jacobi coupling, "
                    "1 ms internal step); start values = the fig6 experiment",
        generationTool="tdpa-fmu tdpa.build.container (fmpy.container_fmu)",
        unitDefinitions=[Unit(name=u, baseUnit=BaseUnit(**{k: getattr(units[u].baseUnit, k)
                                                            for k in ("kg", "m", "s", "A", "K", "mol", "cd")}))
                         for u in sorted(used_units)],
        defaultExperiment=DefaultExperiment(startTime="0.0", stopTime=xml_literal(STOP_TIME_S),
                                            stepSize=xml_literal(STEP_SIZE_S)),
        coSimulation=CoSimulation(modelIdentifier="container_fmu", needsExecutionTool=True,
                                  fixedInternalStepSize=STEP_SIZE_S),
        modelVariables=model_variables,
    )
    md.outputs = [Unknown(variable=v) for v in outputs]
    md.initialUnknowns = [Unknown(variable=v) for v in outputs]
    return Configuration(parallelDoStep=False, modelDescription=md, components=[comps[n] for n in ORDER],
                         connections=connections, variableMappings=mappings)


def build_container(path: Path | str = Path("models") / CONTAINER_NAME, *,
                    models_dir: Path | str = "models") -> Path:
    """Build the container FMU at ``path`` from the FMUs in ``models_dir``; returns ``path``.

    Raises :class:`tdpa.build.common.FmuBuildError` when ``fmpy.validation.validate_fmu`` finds a
    problem (the file is then not written).
    """
    from fmpy.container_fmu.cli import create_container_fmu
    from fmpy.validation import validate_fmu


    path = Path(path)
    models_dir = Path(models_dir)
    config = _configuration(models_dir)
    digest = container_hash(models_dir)
    platforms = container_platforms(models_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="tdpa_container_") as tmp:
        work = Path(tmp) / "unzipped"
        work.mkdir()
        raw = Path(tmp) / "raw.fmu"
        create_container_fmu(config, work, raw)
        with atomic_output(path) as partial:
            # repack: fixed time stamps, no stray archive, the build hash
            with zipfile.ZipFile(raw) as zin, zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zout:
                for item in sorted(zin.infolist(), key=lambda i: i.filename):
                    if item.is_dir() or item.filename.endswith("Container.zip") or item.filename == HASH_ENTRY:
                        continue
                    parts = item.filename.split("/")
                    if parts[0] == "binaries" and len(parts) > 2 and parts[1] not in platforms:
                        continue  # no platform the children cannot run on
                    info = zipfile.ZipInfo(item.filename, ZIP_DATE)
                    info.external_attr = item.external_attr
                    zout.writestr(info, zin.read(item.filename), compress_type=zipfile.ZIP_DEFLATED)
                zout.writestr(zipfile.ZipInfo(HASH_ENTRY, ZIP_DATE), digest + "\n",
                              compress_type=zipfile.ZIP_DEFLATED)
                docs = container_documentation(config.modelDescription, step_size_s=STEP_SIZE_S,
                                               connections=CONNECTIONS)
                zout.writestr(zipfile.ZipInfo(DOC_ENTRY, ZIP_DATE), docs, compress_type=zipfile.ZIP_DEFLATED)
            problems = validate_fmu(partial)
            if problems:
                raise FmuBuildError(f"{path.name} failed validation:\n  " + "\n  ".join(problems))
    return path
