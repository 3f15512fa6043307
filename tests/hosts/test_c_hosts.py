"""The FMUs in the two C FMI hosts, run as an FMI tool runs them: from a clean environment (no
virtual environment on PATH, no PYTHONPATH, PYTHONHOME or LD_PRELOAD), in a process with no
Python in it.

- the FMU Compliance Checker (``fmuCheck.linux64``, FMI 2 only) checks both pythonfmu FMUs with 0
  warnings and 0 errors and simulates them on the reference inputs;
- the Reference-FMUs' ``fmusim`` simulates both and the FMI 3 container ``HapticLoop.fmu``;
- each result equals fmpy's on the same inputs and start values to 1e-12 (the hosts pass the
  step size 1 ms, fmpy ``t_(k+1) - t_k``, which differs in the last bit);
- an FMU built where the building Python's libpython is missing (faked: a recorded path and
  soname that do not exist) makes ``tdpa build`` say so in one line and refuses to instantiate
  with the same facts in the host's log, instead of a failed dlopen or a segfault.

The hosts are found through ``FMUCHECK`` / ``FMUSIM`` or on PATH (``.ci/run`` puts
``../shared/tools/fmi-hosts/bin`` there); a missing host skips its tests with the reason.
The docs' ``fmucheck`` and ``fmusim`` blocks run here too (they need the hosts).
"""
from __future__ import annotations

import csv
import dataclasses
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from tdpa.build import common, container, project, pyhost, reference_results

REPO = Path(__file__).resolve().parents[2]
DOC = REPO / "docs" / "using-in-other-tools.md"
H = 1e-3
TOL = 1e-12
CLEAN_ENV = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/")}


def _host(env_var: str, name: str) -> str | None:
    path = os.environ.get(env_var) or shutil.which(name)
    return path if path and os.access(path, os.X_OK) else None


FMUCHECK = _host("FMUCHECK", "fmuCheck.linux64")
FMUSIM = _host("FMUSIM", "fmusim")
needs_fmucheck = pytest.mark.skipif(
    FMUCHECK is None,
    reason="FMU Compliance Checker not found: set FMUCHECK or put fmuCheck.linux64 on PATH "
           "(../shared/tools/fmi-hosts/bin)")
needs_fmusim = pytest.mark.skipif(FMUSIM is None, reason="fmusim not found: set FMUSIM or put fmusim on PATH "
                                  "(../shared/tools/fmi-hosts/bin)")


def run_clean(cmd, cwd, timeout=300) -> subprocess.CompletedProcess:
    """Run a host as an FMI tool would: a fresh environment with no Python settings."""
    return subprocess.run([str(c) for c in cmd], cwd=cwd, env=dict(CLEAN_ENV), capture_output=True, text=True,
                          timeout=timeout)


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """A result CSV of fmuCheck, fmusim or fmpy (Booleans as 0/1 or True/False)."""
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r]
    literal = {"True": 1.0, "False": 0.0, "true": 1.0, "false": 0.0}
    data = np.array([[literal[x] if x in literal else float(x) for x in r] for r in rows[1:]])
    return {name.strip(): data[:, j] for j, name in enumerate(rows[0])}


def write_inputs(path: Path, columns: dict[str, list[float]]) -> Path:
    """Input CSV that all three hosts read as sample k at t_k = k h: each value is held over
    [t_k - h/4, t_k + h/4], so a host's time in the last bits (fmuCheck accumulates t += h) does
    not blend in the neighbouring sample when it interpolates."""
    n = len(next(iter(columns.values())))
    with open(path, "w", newline="\n") as f:
        f.write(",".join(f'"{c}"' for c in ("time", *columns)) + "\n")
        for k in range(n):
            values = [repr(float(columns[c][k])) for c in columns]
            for t in ((0.0,) if k == 0 else ((k - 0.25) * H,)) + ((k + 0.25) * H,):
                f.write(",".join([repr(t), *values]) + "\n")
    return path


def fmpy_result(fmu: Path, out: Path, *, stop: float, inputs: Path | None = None, start=()) -> dict:
    cmd = [sys.executable, "-m", "fmpy.cli", "simulate", str(fmu), "--output-interval", repr(H),
           "--stop-time", repr(stop), "--output-file", str(out)]
    if inputs is not None:
        cmd += ["--input-file", str(inputs)]
    if start:
        cmd += ["--start-values", *map(str, start)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return read_csv(out)


def assert_equal_to_tol(host: dict, ref: dict, columns, n_rows: int, what: str) -> float:
    """Every column equal to 1e-12 (relative above 1) over ``n_rows`` rows; returns the largest
    difference seen."""
    assert len(host["time"]) == n_rows == len(ref["time"]), what
    assert np.allclose(host["time"], ref["time"], rtol=0, atol=1e-12), what
    worst = 0.0
    for c in columns:
        a, b = host[c], ref[c]
        diff = np.abs(a - b)
        assert np.all(diff <= TOL * np.maximum(1.0, np.abs(b))), (what, c, float(diff.max()))
        worst = max(worst, float(diff.max()))
    return worst


def machine_problem(py: pyhost.BuildPython) -> str | None:
    """pyhost's message when this machine cannot make C-host-loadable pythonfmu FMUs (not Linux,
    a Python without a shared libpython or whose libpython is missing, no C compiler); None
    when it can. Decided from the facts, not from the message, so a wrong message is ours."""
    if sys.platform != "linux":
        return f"the C-host loader is for linux64, this is {sys.platform}"
    if not py.shared or not os.path.isfile(py.libpython) or pyhost._compiler() is None:
        return pyhost.problem(py) or f"pyhost.problem() says nothing although {py} cannot host the FMUs"
    return None


@pytest.fixture(scope="module")
def fmus(built_fmus) -> Path:
    """The session's build folder: both FMUs and HapticLoop.fmu. Skips where the machine cannot
    give the FMUs a C-host loader (the reason is pyhost's message); fails where it can but
    pyhost still reports a problem (that is ours)."""
    py = pyhost.build_python()
    reason = machine_problem(py)
    if reason is not None:
        pytest.skip(reason)
    assert pyhost.problem(py) is None, pyhost.problem(py)  # the machine can: a problem is our bug
    return built_fmus["PassivityController"].parent


def test_the_fixture_skips_for_the_machines_problems_only(tmp_path):
    """A Python without a shared libpython, or whose libpython is gone, is the machine's problem
    (the tests skip with pyhost's message); this machine's real facts are not."""
    if sys.platform != "linux":
        pytest.skip("the C-host loader is for linux64")
    py = pyhost.build_python()
    static = dataclasses.replace(py, shared=False, libpython="")
    assert machine_problem(static) == pyhost.problem(static) and "no shared libpython" in machine_problem(static)
    gone = dataclasses.replace(py, shared=True, libpython=str(tmp_path / py.soname))
    assert machine_problem(gone) == pyhost.problem(gone) and "does not exist" in machine_problem(gone)
    if py.shared and os.path.isfile(py.libpython) and pyhost._compiler():
        assert machine_problem(py) is None


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    """Input files of the FMUs' reference cases, and the controller's start values."""
    tmp = tmp_path_factory.mktemp("c_host_inputs")
    pc, plant = reference_results.controller_reference_case(), reference_results.plant_reference_case()
    return {
        "PassivityController": dict(inputs=write_inputs(tmp / "pc_in.csv",
                                                        {k: pc[k] for k in ("v", "f_ve", "f_hc")}),
                                    steps=len(pc["v"]), start=("reset_enabled", "true", "f_max", "30")),
        "ExcaliburWall": dict(inputs=write_inputs(tmp / "plant_in.csv", {"f_cmd": plant["f_cmd"]}),
                              steps=len(plant["f_cmd"]), start=("k_wall", "70000")),
    }


def _outputs(fmu: Path) -> list[str]:
    from fmpy import read_model_description

    return [v.name for v in read_model_description(str(fmu)).modelVariables if v.causality == "output"]


# ---------------------------------------------------------------------------------------------
# what is in the FMU

def _dynamic(path: Path, *args: str) -> str:
    tool = shutil.which(args[0])
    if tool is None:
        pytest.skip(f"{args[0]} (binutils) not found")
    return subprocess.run([tool, *args[1:], str(path)], capture_output=True, text=True, check=True).stdout


@pytest.mark.parametrize("name", common.FMU_NAMES)
def test_the_fmu_binary_is_a_loader_without_python_dependency(name, fmus, tmp_path):
    import zipfile

    with zipfile.ZipFile(fmus / f"{name}.fmu") as zf:
        zf.extract(f"binaries/linux64/{name}.so", tmp_path)
        zf.extract(f"binaries/linux64/{name}{pyhost.REAL_SUFFIX}", tmp_path)
    loader = tmp_path / "binaries" / "linux64" / f"{name}.so"
    real = loader.with_name(name + pyhost.REAL_SUFFIX)
    needed = re.findall(r"\(NEEDED\).*\[(.*)\]", _dynamic(loader, "readelf", "-d"))
    assert needed and not [n for n in needed if "python" in n], needed
    undefined = _dynamic(loader, "nm", "-D", "--undefined-only")
    assert "Py" not in undefined  # Python is looked up at run time only
    # it exports exactly the FMI functions of pythonfmu's binary, which still needs libpython, and
    # pythonfmu's finalizePythonInterpreter (the glue's exit handler calls it: no double free)
    def exports(path):
        return sorted(re.findall(r" T (fmi2\w+|finalizePythonInterpreter)\n",
                                 _dynamic(path, "nm", "-D", "--defined-only")))
    assert exports(loader) == exports(real)
    assert {"fmi2DoStep", "finalizePythonInterpreter"} <= set(exports(loader))
    assert "Py_Initialize" in _dynamic(real, "nm", "-D", "--undefined-only")


# ---------------------------------------------------------------------------------------------
# fmuCheck

@needs_fmucheck
@pytest.mark.parametrize("name", common.FMU_NAMES)
def test_fmucheck_passes_and_equals_fmpy(name, fmus, cases, tmp_path):
    case, fmu = cases[name], fmus / f"{name}.fmu"
    stop = case["steps"] * H
    (tmp_path / "unpacked").mkdir()
    done = run_clean([FMUCHECK, "-h", H, "-s", repr(stop), "-n", 0, "-l", 3, "-i", case["inputs"],
                      "-o", tmp_path / "check.csv", "-t", tmp_path / "unpacked", fmu], cwd=tmp_path)
    text = done.stdout + done.stderr
    assert done.returncode == 0, text[-3000:]
    assert re.search(r"Checker reported:\s+0 Warning\(s\)\s+0 Error\(s\)", text), text[-3000:]
    assert "0 warning(s) and error(s)" in text  # what the FMU itself reported
    # fmuCheck cannot set parameters: fmpy runs the same defaults
    ref = fmpy_result(fmu, tmp_path / "fmpy.csv", stop=stop, inputs=case["inputs"])
    worst = assert_equal_to_tol(read_csv(tmp_path / "check.csv"), ref, _outputs(fmu), case["steps"] + 1, name)
    print(f"fmuCheck {name}: {case['steps']} steps, largest difference from fmpy {worst:.3g}")


# ---------------------------------------------------------------------------------------------
# fmusim

@needs_fmusim
@pytest.mark.parametrize("name", common.FMU_NAMES)
def test_fmusim_runs_the_pythonfmu_fmus_like_fmpy(name, fmus, cases, tmp_path):
    case, fmu = cases[name], fmus / f"{name}.fmu"
    stop = case["steps"] * H
    pairs = zip(case["start"][::2], case["start"][1::2], strict=True)
    start = [a for pair in pairs for a in ("--start-value", *pair)]
    done = run_clean([FMUSIM, "--interface-type", "cs", "--output-interval", H, "--stop-time", repr(stop),
                      "--log-level", "warning", "--input-file", case["inputs"], *start,
                      "--output-file", tmp_path / "sim.csv", fmu], cwd=tmp_path)
    assert done.returncode == 0 and not done.stderr.strip(), done.stdout + done.stderr
    ref = fmpy_result(fmu, tmp_path / "fmpy.csv", stop=stop, inputs=case["inputs"], start=case["start"])
    worst = assert_equal_to_tol(read_csv(tmp_path / "sim.csv"), ref, _outputs(fmu), case["steps"] + 1, name)
    print(f"fmusim {name}: {case['steps']} steps, largest difference from fmpy {worst:.3g}")
    # the start values reached the FMU: the comparison fails against a run without them
    plain = fmpy_result(fmu, tmp_path / "fmpy_defaults.csv", stop=stop, inputs=case["inputs"])
    with pytest.raises(AssertionError):
        assert_equal_to_tol(read_csv(tmp_path / "sim.csv"), plain, _outputs(fmu), case["steps"] + 1, name)


@needs_fmusim
def test_fmusim_runs_the_container_like_fmpy(fmus, tmp_path):
    fmu = fmus / container.CONTAINER_NAME
    stop, start = 1.0, ("k_wall", "70000", "eps", "0.3")
    done = run_clean([FMUSIM, "--interface-type", "cs", "--output-interval", H, "--stop-time", stop,
                      "--log-level", "warning", "--start-value", *start[:2], "--start-value", *start[2:],
                      "--output-file", tmp_path / "sim.csv", fmu], cwd=tmp_path)
    assert done.returncode == 0 and "panic" not in done.stderr, done.stdout + done.stderr
    ref = fmpy_result(fmu, tmp_path / "fmpy.csv", stop=stop, start=start)
    sim = read_csv(tmp_path / "sim.csv")
    worst = assert_equal_to_tol(sim, ref, list(container.OUTPUTS), 1001, "HapticLoop")
    print(f"fmusim HapticLoop: 1000 steps, largest difference from fmpy {worst:.3g}")
    assert sim["in_contact"].any() and sim["E_pc"][-1] > 0  # a wall contact with the PC at work


def _system_libpython(soname: str) -> bool:
    done = subprocess.run(["/sbin/ldconfig", "-p"], capture_output=True, text=True) \
        if os.path.exists("/sbin/ldconfig") else None
    return bool(done and soname in done.stdout)


@needs_fmusim
def test_fmusim_runs_an_fmu_moved_to_a_machine_with_the_system_libpython(fmus, cases, tmp_path, monkeypatch):
    """The recorded libpython path does not exist on the target (another machine): the loader
    takes the system's libpythonX.Y.so.1.0 and the standard library next to it."""
    real = pyhost.build_python()
    if not _system_libpython(real.soname):
        pytest.skip(f"no system {real.soname} in the ld.so cache (apt install libpython{real.version})")
    elsewhere = dataclasses.replace(real, libpython="/nonexistent/" + real.soname)
    monkeypatch.setattr(pyhost, "build_python", lambda: elsewhere)
    moved = project.build_loop_fmus(tmp_path / "moved", ["PassivityController.fmu"], force=True)
    monkeypatch.undo()
    case, fmu = cases["PassivityController"], moved["PassivityController.fmu"]
    stop = case["steps"] * H
    done = run_clean([FMUSIM, "--interface-type", "cs", "--output-interval", H, "--stop-time", repr(stop),
                      "--log-level", "warning", "--input-file", case["inputs"], "--output-file",
                      tmp_path / "sim.csv", fmu], cwd=tmp_path)
    assert done.returncode == 0 and not done.stderr.strip(), done.stdout + done.stderr
    ref = fmpy_result(fmus / "PassivityController.fmu", tmp_path / "fmpy.csv", stop=stop,
                      inputs=case["inputs"])
    assert_equal_to_tol(read_csv(tmp_path / "sim.csv"), ref, _outputs(fmu), case["steps"] + 1, "moved")


# ---------------------------------------------------------------------------------------------
# no shared libpython: a message at build and at instantiation

def _missing(real: pyhost.BuildPython) -> pyhost.BuildPython:
    # a Python whose shared library is nowhere: neither the recorded path nor the soname exists
    return dataclasses.replace(real, version="3.99", libpython="/nonexistent/lib/libpython3.99.so.1.0",
                               soname="libpython3.99.so.1.0")


def test_build_names_a_python_without_shared_libpython():
    real = pyhost.build_python()
    static = dataclasses.replace(real, shared=False, libpython="")
    line = pyhost.problem(static)
    assert "\n" not in line and "no shared libpython" in line and "--enable-shared" in line
    assert f"needs {real.soname}" in line and f"apt install libpython{real.version}" in line
    assert pyhost.problem(_missing(real)).startswith("tdpa build: /nonexistent/lib/libpython3.99.so.1.0 ")


@pytest.fixture(scope="module")
def no_libpython_fmu(tmp_path_factory):
    """PassivityController.fmu built as if libpython3.99 were this Python's; what the build said."""
    out = tmp_path_factory.mktemp("no_libpython")
    real = pyhost.build_python
    mp = pytest.MonkeyPatch()
    mp.setattr(pyhost, "build_python", lambda: _missing(real()))
    import contextlib
    import io

    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            paths = project.build_loop_fmus(out, ["PassivityController.fmu"], force=True)
    finally:
        mp.undo()
    return paths["PassivityController.fmu"], err.getvalue()


EXPECTED = ("PassivityController.fmu needs the shared Python library libpython3.99.so.1.0 (Python 3.99) "
            "and cannot find it")


def test_build_says_in_one_line_that_c_hosts_need_libpython(no_libpython_fmu):
    _, said = no_libpython_fmu
    lines = said.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tdpa build: ") and "libpython3.99.so.1.0" in lines[0]


@needs_fmucheck
def test_fmucheck_shows_the_missing_libpython_message(no_libpython_fmu, tmp_path):
    fmu, _ = no_libpython_fmu
    (tmp_path / "unpacked").mkdir()
    done = run_clean([FMUCHECK, "-h", H, "-s", "0.01", "-l", 3, "-o", tmp_path / "out.csv",
                      "-t", tmp_path / "unpacked", fmu], cwd=tmp_path)
    text = done.stdout + done.stderr
    assert done.returncode != 0
    # through the FMU's logger, before fmuCheck gives up on fmi2Instantiate
    assert re.search(r"\[FMU\]\[logStatusError\].*" + re.escape(EXPECTED), text), text[-3000:]
    assert "Install Python 3.99 with its shared library" in text and "Could not instantiate" in text
    assert "No module named" not in text and "undefined symbol" not in text


@needs_fmusim
def test_fmusim_shows_the_missing_libpython_message(no_libpython_fmu, tmp_path):
    fmu, _ = no_libpython_fmu
    done = run_clean([FMUSIM, "--interface-type", "cs", "--stop-time", "0.01", "--log-level", "warning",
                      "--output-file", tmp_path / "out.csv", fmu], cwd=tmp_path)
    text = done.stdout + done.stderr
    assert done.returncode != 0 and done.returncode > 0  # an orderly exit, not a signal
    assert "[Error] " + EXPECTED in text, text[-3000:]
    assert "PassivityControllerNative.fmu" in text  # the way without Python


def test_a_python_host_of_another_version_is_refused_with_a_message(no_libpython_fmu):
    """In fmpy (this process runs Python 3.x, the FMU wants 3.99) the loader logs and returns NULL."""
    from ctypes import byref

    from fmpy import extract, read_model_description
    from fmpy.fmi1 import calloc, free
    from fmpy.fmi2 import (
        FMU2Slave,
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )
    from fmpy.logging import addLoggerProxy

    fmu, _ = no_libpython_fmu
    md = read_model_description(str(fmu))
    messages = []
    callbacks = fmi2CallbackFunctions()
    logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: messages.append(msg.decode()))
    callbacks.logger = logger
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(byref(callbacks))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="controller")
    with pytest.raises(Exception, match="instantiate"):
        slave.instantiate(callbacks=callbacks)
    del logger
    version = ".".join(map(str, sys.version_info[:3]))
    assert len(messages) == 1 and messages[0].startswith(
        f"PassivityController.fmu was built for Python 3.99 but this process runs Python {version}")


# ---------------------------------------------------------------------------------------------
# the docs' C-host blocks, run as written

def _doc_block(name: str) -> str:
    m = re.search(rf"<!-- tested: {name} -->\n```sh\n(.*?)\n```", DOC.read_text(), re.S)
    assert m, name
    return m[1]


@needs_fmucheck
@needs_fmusim
def test_docs_c_host_blocks(fmus, tmp_path):
    (tmp_path / "models").symlink_to(fmus, target_is_directory=True)
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join([str(Path(FMUCHECK).parent), str(Path(FMUSIM).parent), env.get("PATH", "")])
    said = {}
    for name in ("fmucheck", "fmusim"):
        done = subprocess.run(["bash", "-e", "-c", _doc_block(name)], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, (name, done.stdout[-2000:], done.stderr[-2000:])
        said[name] = done.stdout + done.stderr
    assert len(re.findall(r"Checker reported:\s+0 Warning\(s\)\s+0 Error\(s\)", said["fmucheck"])) == 2
    # fig6 through fmusim equals fmpy's run of the container
    ref = fmpy_result(fmus / container.CONTAINER_NAME, tmp_path / "fmpy_fig6.csv", stop=3.0)
    assert_equal_to_tol(read_csv(tmp_path / "fig6.csv"), ref, list(container.OUTPUTS), 3001, "docs fig6")
