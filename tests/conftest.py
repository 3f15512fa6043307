"""Shared fixtures: the FMUs built once per test run into a temporary folder, and an fmpy driver.

The suite runs on every core (pytest-xdist, ``-n auto`` in pyproject.toml). The FMUs are built
once for the whole run, not once per worker: the first worker to ask builds them under a file
lock in the run's shared temporary folder, and the others take what it wrote.
"""
from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import pytest
import pythonfmu.builder  # noqa: F401 - see below
from filelock import FileLock
from fmpy import extract, read_model_description
from tdpa.build import build_fmus
from tdpa.kit.driver import call, instantiate_logged
from tdpa.master.fmi3 import as_fmi2_types

# pythonfmu is imported before any test loads a pythonfmu FMU into a worker: an FMU loaded first
# would put its bundled copy of pythonfmu (no platform binaries) in sys.modules, and an FMU this
# worker builds afterwards (a mutant) would lack its binaries/linux64 library.

# Modules whose own module-scoped fixtures do real work (a paper run, builds, Wine and QEMU, the C
# hosts): each runs on one worker, so that work is done once. Longest first, and run before the
# rest, so that no long module is left to run alone at the end.
ONE_WORKER_MODULES = (
    "tests/studies/test_main_job.py",
    "tests/hosts/test_platforms.py",
    "tests/loop/test_interop.py",
    "tests/hosts/test_c_hosts.py",
    "tests/fmus/test_native_controller.py",
    "tests/fmus/test_kit_oracle.py",
    "tests/loop/test_closed_loop.py",
    "tests/hosts/test_teleop_hosts.py",
    "tests/loop/test_master.py",
    "tests/fmus/test_native_plant_model.py",
    "tests/fmus/test_native_boundaries.py",
    "tests/fmus/test_native_glue.py",
)


# The modules of the 3-axis FMUs run on one worker too, one after the other: they share one build
# (built_multiaxis_fmus), which the other worker would otherwise wait for, idle.
GROUPED_MODULES = {
    "multiaxis": ("tests/fmus/test_blocks_native.py", "tests/fmus/test_multiaxis_native.py",
                  "tests/fmus/test_multiaxis_fmi3.py", "tests/fmus/test_multiaxis_fmus.py",
                  "tests/fmus/test_multiaxis_kit.py", "tests/hosts/test_multiaxis_hosts.py",
                  "tests/hosts/test_multiaxis_platforms.py", "tests/studies/test_multiaxis_study.py"),
}


def pytest_collection_modifyitems(config, items) -> None:
    group = {module: Path(module).stem for module in ONE_WORKER_MODULES}
    group.update({module: name for name, modules in GROUPED_MODULES.items() for module in modules})
    rank = {module: i for i, module in enumerate(ONE_WORKER_MODULES)}
    for i, modules in enumerate(GROUPED_MODULES.values(), start=len(rank)):
        rank.update({module: i for module in modules})  # a group's modules together, in collection order
    for item in items:
        module = item.nodeid.split("::", 1)[0]
        if module in group:
            item.add_marker(pytest.mark.xdist_group(group[module]))
    items.sort(key=lambda item: rank.get(item.nodeid.split("::", 1)[0], len(rank)))  # stable


def _run_temp(tmp_path_factory) -> Path:
    """The temporary folder all workers of this run share (one process: its own)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base  # a worker's is <run>/popen-gwN


def _built_once(tmp_path_factory, what: str, build: Callable[[Path], dict]) -> dict[str, Path]:
    """``build(models)`` into the run's shared build folder, once per test run; ``{name: path}``."""
    shared = _run_temp(tmp_path_factory)
    models, done = shared / "fmus", shared / f"fmus-{what}.json"
    with FileLock(str(shared / "fmus.lock")):
        if not done.exists():
            models.mkdir(exist_ok=True)
            built = build(models)
            done.write_text(json.dumps({name: str(path) for name, path in built.items()}))
        return {name: Path(path) for name, path in json.loads(done.read_text()).items()}


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory) -> dict[str, Path]:
    """``{name: path}`` of both FMUs, freshly built from the working tree for this test run."""
    return _built_once(tmp_path_factory, "main", lambda models: build_fmus(models, force=True))


@pytest.fixture(scope="session")
def teleop_fmus(built_fmus, tmp_path_factory) -> Path:
    """The run's build folder with the teleoperator's FMUs (two-port controller, channel, slave) added."""
    from tdpa.teleop_models import build_teleop_fmus

    _built_once(tmp_path_factory, "teleop", lambda models: build_teleop_fmus(models, force=True))
    return built_fmus["ExcaliburWall"].parent


class FmuInstance:
    """One co-simulation instance driven through ``fmpy.fmi2.FMU2Slave`` (FMI 3.0:
    :class:`tdpa.master.fmi3.Fmi3Slave`, the same calls), variables by name.

    Log messages the FMU sends (logging is on) are collected in ``messages`` as
    ``(status, category, text)``.
    """

    _unzipped: dict[Path, str] = {}

    def __init__(self, fmu_path: Path, instance_name: str = "instance", logging_on: bool = True):
        fmu_path = Path(fmu_path)
        self.md = read_model_description(str(fmu_path))
        if self.md.fmiVersion == "3.0":  # driven through the same calls (tdpa.master.fmi3)
            as_fmi2_types(self.md)
        self.variables = {v.name: v for v in self.md.modelVariables}
        if fmu_path not in self._unzipped:
            self._unzipped[fmu_path] = extract(str(fmu_path))
        self.unzip_dir = self._unzipped[fmu_path]
        self.messages: list[tuple[int, str | None, str]] = []
        # the kit's driver: the same instantiation and logger as `tdpa check` uses
        self.fmu, self._callbacks = instantiate_logged(
            guid=self.md.guid, unzip_dir=self.unzip_dir, model_identifier=self.md.coSimulation.modelIdentifier,
            instance_name=instance_name, logging_on=logging_on,
            on_log=lambda status, category, text: self.messages.append((status, category, text)),
            fmi_version=self.md.fmiVersion)
        self._freed = False

    def vr(self, name: str) -> int:
        return self.variables[name].valueReference

    def set(self, values: dict) -> None:
        for name, value in values.items():
            kind = self.variables[name].type
            if kind == "Real":
                self.fmu.setReal([self.vr(name)], [float(value)])
            elif kind == "Integer":
                self.fmu.setInteger([self.vr(name)], [int(value)])
            elif kind == "Boolean":
                self.fmu.setBoolean([self.vr(name)], [bool(value)])
            else:
                raise TypeError(f"{name}: {kind}")

    def get(self, names) -> dict:
        out = {}
        for name in names:
            kind = self.variables[name].type
            if kind == "Real":
                out[name] = self.fmu.getReal([self.vr(name)])[0]
            elif kind == "Integer":
                out[name] = self.fmu.getInteger([self.vr(name)])[0]
            elif kind == "Boolean":
                out[name] = bool(self.fmu.getBoolean([self.vr(name)])[0])
        return out

    def initialize(self, parameters: dict | None = None, start_time: float = 0.0) -> int:
        """setupExperiment, enterInitializationMode, set ``parameters``, exitInitializationMode.

        Returns the status of exitInitializationMode (an FMICallException is caught).
        """
        self.fmu.setupExperiment(startTime=start_time)
        self.fmu.enterInitializationMode()
        self.set(parameters or {})
        return self.call(self.fmu.exitInitializationMode)

    def step(self, t: float, h: float) -> int:
        return self.call(self.fmu.doStep, currentCommunicationPoint=t, communicationStepSize=h)

    call = staticmethod(call)

    def error_messages(self) -> list[str]:
        """What the FMU logged with fmi2Discard or worse."""
        return [text for status, _, text in self.messages if status >= 2]

    def free(self) -> None:
        if not self._freed:
            # fmi2FreeInstance only: unloading the pythonfmu library under a live interpreter is
            # not something the tests need to exercise
            self.fmu.fmi2FreeInstance(self.fmu.component)
            self._freed = True


@pytest.fixture
def open_fmu():
    """Factory ``open_fmu(path, instance_name="instance", logging_on=True) -> FmuInstance``;
    every instance is freed after the test."""
    instances: list[FmuInstance] = []

    def _open(path, instance_name: str = "instance", logging_on: bool = True) -> FmuInstance:
        inst = FmuInstance(path, instance_name, logging_on)
        instances.append(inst)
        return inst

    yield _open
    for inst in instances:
        inst.free()


@pytest.fixture(scope="session")
def built_multiaxis_fmus(built_fmus, tmp_path_factory) -> dict[str, Path]:
    """``{name: path}`` of the 3-axis FMUs (the pythonfmu pair; with a C compiler also the native
    controller, FMI 2.0 and 3.0), freshly built into the run's build folder."""
    from tdpa.build.multiaxis import build_multiaxis_fmus

    return _built_once(tmp_path_factory, "multiaxis", lambda models: build_multiaxis_fmus(models, force=True))
