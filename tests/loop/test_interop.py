"""The closed loop outside our own master: the SSP package run by fmpy's SSP master and by
libcosim (libcosimpy), and the container FMU run by ``fmpy simulate``, each compared step by step
with :mod:`tdpa.master` in the matching coupling mode on the fig6 scenario.

Findings (fig6, 3 s, h = 1 ms), each asserted below:

- fmpy's SSP master (``simulate_ssp``) is a Jacobi master. Every column is bit-identical to our
  Jacobi run except where its different start convention shows: it starts every connector at
  0.0, so the controller's first sample sees ``v = f_ve = f_hc = 0`` instead of the plant's
  initial outputs (``v0 = 0.2 m/s``, ``f_hc0 = -1 N``). That changes the controller's row 1
  (``E_obs``, ``alpha``, ``f_pc``) and leaves a constant offset ``f_pc(1) v0 h`` in the
  cumulative ``E_pc``; its ``f_out`` and the whole plant trajectory are unaffected (the PC
  cancels the friction compensation in both). With that one convention changed (its connectors
  started at the initial outputs, as ours) it is bit-identical in every column. Its rows are
  labelled with the step's start time (row k holds the values at t_(k+1)), and it accumulates
  ``time += h``, so it takes 3001 steps for a 3 s stop time.
- libcosim (``CosimExecution.from_ssp_file``, which applies the inline parameter bindings) is a
  Jacobi master with the same start convention as ours. It counts time in integer nanoseconds
  and gives each step ``h_k = double(t_(k+1)) - double(t_k)``, which differs from 1 ms in the
  last bits from step k = 8 (t = 8 ms) on: from row 9 the trajectories differ at the 1e-13
  level, with no encoder count flipped in 3 s, so they agree to 1e-9 throughout and the
  outcomes are equal. Our FMUs integrate with the step they are given: a plain Jacobi loop fed
  libcosim's step sizes reproduces libcosim bit for bit.
- the container FMU (``fmpy.container_fmu``) steps all components, then copies the connections
  (Jacobi), propagating the initial outputs at initialisation: bit-identical to our Jacobi run,
  and different from our Gauss-Seidel run.

The peers run in subprocesses, in parallel, so that a crash in a foreign host could never take
the test process down; each must exit with status 0. libcosimpy is a hard requirement (test
extra): a missing libcosimpy fails these tests, it never skips them. The marked commands of
``docs/using-in-other-tools.md`` run as written (``test_docs_*``).
"""
from __future__ import annotations

import csv
import importlib.util
import json
import os
import re
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu
from tdpa.build import common, container, project, ssp
from tdpa.experiments import closed_loop_system
from tdpa.loop import CONNECTIONS, FMU_FILES, ORDER
from tdpa.master import simulate_system
from tdpa.metrics import run_metrics

REPO = Path(__file__).resolve().parents[2]
DOC = REPO / "docs" / "using-in-other-tools.md"
H = 1e-3
STOP = 3.0
N = 3000
TOL = 1e-9
PLANT_OUT = ["x", "v", "f_ve", "f_hc", "x_true", "v_true", "f_applied", "E_actuator", "in_contact",
             "W_hand", "D_damping", "D_friction", "E_kinetic"]
CTRL_OUT = ["f_out", "E_obs", "alpha", "f_pc", "E_pc", "E_undelivered", "reset_count", "reset_active"]
OUTPUTS = [f"plant.{n}" for n in PLANT_OUT] + [f"controller.{n}" for n in CTRL_OUT]


# ---------------------------------------------------------------------------------------------
# peers, each in its own process

FMPY_SSP = """
import sys, numpy as np
from fmpy.ssp.simulation import simulate_ssp
from tdpa.build.ssp import fmpy_parameter_set
path, out, propagate = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
if propagate:
    # diagnostic only: fmpy's master with our start convention (inputs start at the sources'
    # initial outputs instead of 0.0); nothing else changed
    import fmpy.ssp.simulation as sim
    seen = {}
    _get_connections, _do_step = sim.get_connections, sim.do_step
    def get_connections(system, connectors=None):
        seen["connections"] = _get_connections(system, connectors)
        return seen["connections"]
    def do_step(component, time, step_size):
        if not seen.get("started"):
            seen["started"] = True
            for a, b in seen["connections"]:
                b.value = sim.get_value(a.parent, a.name)
        _do_step(component, time, step_size)
    sim.get_connections, sim.do_step = get_connections, do_step
result = simulate_ssp(path, stop_time=3.0, step_size=1e-3, parameter_set=fmpy_parameter_set(ssp_path=path))
np.save(out, result)
"""

LIBCOSIM = """
import json, sys, numpy as np
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
log_output_level(CosimLogLevel.WARNING)
path, out, n, form = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
if form == "ssp":
    execution = CosimExecution.from_ssp_file(path)  # no step given: the 1 ms of the package's OSP annotation
else:
    # the same loop without the SSP file: slaves, connections and parameters by hand
    from pathlib import Path
    from libcosimpy.CosimSlave import CosimLocalSlave
    from tdpa.loop import CONNECTIONS
    from tdpa.loop import FMU_FILES
    from tdpa.build.ssp import fig6_parameters
    execution = CosimExecution.from_step_size(step_size=1_000_000)
    for name, fmu in FMU_FILES.items():
        assert execution.add_local_slave(CosimLocalSlave(fmu_path=str(Path(path) / fmu), instance_name=name)) >= 0
    slave = {info.name.decode(): info.index for info in execution.slave_infos()}
    ref = {name: {v.name.decode(): v.reference for v in execution.slave_variables(i)} for name, i in slave.items()}
    for text in CONNECTIONS:
        (si, sv), (di, dv) = (e.strip().split(".") for e in text.split("->"))
        assert execution.connect_real_variables(slave[si], ref[si][sv], slave[di], ref[di][dv]) == 0
    for key, value in fig6_parameters().items():
        inst, var = key.split(".")
        setter = execution.boolean_initial_value if isinstance(value, bool) else execution.real_initial_value
        assert setter(slave[inst], ref[inst][var], value)
observer = CosimObserver.create_last_value()
assert execution.add_observer(observer)
index = {info.name.decode(): info.index for info in execution.slave_infos()}
getters = {0: observer.last_real_values, 1: observer.last_integer_values, 3: observer.last_boolean_values}
groups, parameters = [], {}
for name, i in index.items():
    variables = execution.slave_variables(i)
    for kind in (0, 1, 3):
        chosen = [v for v in variables if v.type == kind and v.causality == 2]  # outputs
        groups.append((i, kind, [v.reference for v in chosen], [f"{name}.{v.name.decode()}" for v in chosen]))
    parameters[name] = [(v.name.decode(), v.type, v.reference) for v in variables if v.causality == 1]  # parameters
columns = [c for _, _, _, names in groups for c in names]
rows = []
for k in range(n):
    assert execution.step(1)
    row = [execution.status().current_time]
    for i, kind, refs, _ in groups:
        row += [float(x) for x in getters[kind](i, refs)]
    rows.append(tuple(row))
np.save(out, np.array(rows, dtype=[("time_ns", np.int64)] + [(c, np.float64) for c in columns]))
values = {f"{name}.{pn}": getters[kind](index[name], [ref])[0]
          for name, ps in parameters.items() for pn, kind, ref in ps if kind in getters}
print(json.dumps(values))
"""


def _python(code: str, *args, cwd=None) -> subprocess.Popen:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(code), *map(str, args)], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _fmpy_cli(*args, cwd=None) -> subprocess.Popen:
    # `fmpy` is the console script of fmpy.cli:main
    return subprocess.Popen([sys.executable, "-m", "fmpy.cli", *map(str, args)], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen, what: str, timeout=900) -> str:
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, f"{what} exited with {proc.returncode}:\n{err[-3000:]}"
    return out


def read_fmpy_csv(path: Path) -> dict[str, np.ndarray]:
    """A CSV written by ``fmpy simulate`` (Booleans written as True/False, which
    ``fmpy.util.read_csv`` cannot read back)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    literal = {"True": 1.0, "False": 0.0}
    data = np.array([[literal[x] if x in literal else float(x) for x in r] for r in rows[1:]])
    return {name: data[:, j] for j, name in enumerate(rows[0])}


@pytest.fixture(scope="module")
def loop_dir(built_fmus) -> Path:
    return built_fmus["PassivityController"].parent


@pytest.fixture(scope="module")
def peers(loop_dir, tmp_path_factory):
    """Every peer run, started in parallel: {name: result}."""
    assert importlib.util.find_spec("libcosimpy") is not None, \
        "libcosimpy is required (pip install -e .[test]); the interoperability tests do not skip"
    tmp = tmp_path_factory.mktemp("peers")
    pkg, fmu = loop_dir / ssp.SSP_NAME, loop_dir / container.CONTAINER_NAME
    procs = {
        "fmpy_ssp": _python(FMPY_SSP, pkg, tmp / "fmpy_ssp.npy", 0),
        "fmpy_ssp_propagated": _python(FMPY_SSP, pkg, tmp / "fmpy_ssp_propagated.npy", 1),
        "libcosim": _python(LIBCOSIM, pkg, tmp / "libcosim.npy", N, "ssp"),
        "libcosim_by_hand": _python(LIBCOSIM, loop_dir, tmp / "libcosim_by_hand.npy", 1000, "by-hand"),
        "container": _fmpy_cli("simulate", fmu, "--output-interval", "0.001", "--output-file",
                               tmp / "container.csv"),
        "container_k_wall": _fmpy_cli("simulate", fmu, "--output-interval", "0.001", "--stop-time", "1.5",
                                      "--start-values", "k_wall", "70000", "eps", "0.3",
                                      "--output-file", tmp / "container_k_wall.csv"),
        "container_4ms": _fmpy_cli("simulate", fmu, "--output-interval", "0.004", "--stop-time", "0.5",
                                   "--output-file", tmp / "container_4ms.csv"),
    }
    out = {name: _finish(p, name) for name, p in procs.items()}
    return {
        "fmpy_ssp": np.load(tmp / "fmpy_ssp.npy"),
        "fmpy_ssp_propagated": np.load(tmp / "fmpy_ssp_propagated.npy"),
        "libcosim": np.load(tmp / "libcosim.npy"),
        "libcosim_parameters": json.loads(out["libcosim"].strip().splitlines()[-1]),
        "libcosim_by_hand": np.load(tmp / "libcosim_by_hand.npy"),
        "libcosim_by_hand_parameters": json.loads(out["libcosim_by_hand"].strip().splitlines()[-1]),
        "container": read_fmpy_csv(tmp / "container.csv"),
        "container_k_wall": read_fmpy_csv(tmp / "container_k_wall.csv"),
        "container_4ms": read_fmpy_csv(tmp / "container_4ms.csv"),
    }


def _ours(loop_dir, coupling, stop_time=STOP + H, overrides=None):
    values = {**ssp.fig6_parameters(), **(overrides or {})}
    return simulate_system(closed_loop_system(loop_dir, values), stop_time=stop_time, step_size=H,
                           coupling=coupling, order=list(ORDER), record=OUTPUTS)


@pytest.fixture(scope="module")
def jacobi(loop_dir):
    """Our master, Jacobi, fig6: rows 0..3001 (fmpy's SSP master takes 3001 steps)."""
    return _ours(loop_dir, "jacobi")


def _f(a) -> np.ndarray:
    return np.asarray(a, dtype=float)


def first_difference(a: np.ndarray, b: np.ndarray, tol: float = 0.0) -> int | None:
    bad = np.flatnonzero(np.abs(_f(a) - _f(b)) > tol * np.maximum(1.0, np.abs(_f(a))))
    return int(bad[0]) if bad.size else None


def outcomes(columns, time) -> dict:
    m = run_metrics({"time": time, **{c: columns[c] for c in
                     ("plant.in_contact", "plant.f_ve", "plant.f_applied", "plant.x_true", "controller.f_pc",
                      "controller.E_obs", "controller.E_pc", "controller.reset_count")}})
    return {"bounces": m.bounces, "settled": m.settled, "pc_onset_s": m.pc_onset_s, "resets": m.resets}


def assert_same_outcomes(ours: dict, peer: dict):
    assert (peer["bounces"], peer["settled"], peer["resets"]) == (ours["bounces"], ours["settled"], ours["resets"])
    assert (peer["pc_onset_s"] is None) == (ours["pc_onset_s"] is None)
    if ours["pc_onset_s"] is not None:
        assert abs(peer["pc_onset_s"] - ours["pc_onset_s"]) <= 0.005


# ---------------------------------------------------------------------------------------------
# the SSP package

def test_ssp_package_holds_the_loop_and_validates(loop_dir):
    from fmpy.ssp.ssd import get_connections, read_ssd

    pkg = loop_dir / ssp.SSP_NAME
    with zipfile.ZipFile(pkg) as zf:
        assert sorted(zf.namelist()) == sorted([ssp.SSD_ENTRY, "resources/ExcaliburWall.fmu",
                                                "resources/PassivityController.fmu", ssp.HASH_ENTRY])
        for name in ("ExcaliburWall.fmu", "PassivityController.fmu"):
            assert zf.read(f"resources/{name}") == (loop_dir / name).read_bytes()
        text = zf.read(ssp.SSD_ENTRY)
    assert ssp.validate_ssd(text) == []
    doc = read_ssd(str(pkg), validate=True)  # fmpy's own schema check
    assert doc.version == "1.0"
    assert [c.name for c in doc.system.elements] == list(ORDER)
    pairs = {f"{a.parent.name}.{a.name} -> {b.parent.name}.{b.name}" for a, b in get_connections(doc.system)}
    assert pairs == set(CONNECTIONS)
    assert ssp.read_inline_parameters(pkg) == ssp.fig6_parameters() == {
        "plant.k_wall": 90e3, "controller.pc_enabled": True, "controller.reset_enabled": True,
        "controller.eps": 0.2, "controller.tau": 0.01}
    # every input and output of both FMUs is a connector of the right type
    for comp in doc.system.elements:
        md = read_model_description(str(loop_dir / FMU_FILES[comp.name]))
        expected = [(v.name, v.causality) for v in md.modelVariables if v.causality in ("input", "output")]
        assert [(c.name, c.kind) for c in comp.connectors] == expected


def test_every_component_names_its_parameter_set_after_the_scenario(loop_dir, tmp_path):
    """A tool asked for the parameter set "fig6" (libcosim's named sets, ``--parameterSet``)
    gets the whole scenario: every component's inline set has that one name."""
    pkg = loop_dir / ssp.SSP_NAME
    with zipfile.ZipFile(pkg) as zf:
        text = zf.read(ssp.SSD_ENTRY).decode()
    names = re.findall(r'<ssv:ParameterSet version="1.0" name="([^"]*)"', text)
    assert names == [ssp.PARAMETER_SET] * len(ORDER) and ssp.PARAMETER_SET == "fig6"
    assert ssp.read_inline_parameters(pkg, parameter_set="fig6") == ssp.fig6_parameters()
    assert ssp.read_inline_parameters(pkg, parameter_set="fig5") == {}
    # the selection is a real check: with one name per component (as before), "fig6" selects
    # only part of the scenario and the tool runs the FMU defaults for the rest (reset off: fig5)
    per_component = tmp_path / "per_component.ssp"
    with zipfile.ZipFile(per_component, "w") as zf:
        zf.writestr(ssp.SSD_ENTRY, text.replace('name="fig6"', 'name="fig6-plant"', 1))
    partial = ssp.read_inline_parameters(per_component, parameter_set="fig6")
    assert partial and "controller.reset_enabled" in partial and "plant.k_wall" not in partial


def test_ssd_schema_check_finds_an_invalid_document(loop_dir):
    text = ssp.ssd_text(loop_dir)
    broken = text.replace('kind="input"', 'kind="sideways"', 1)
    problems = ssp.validate_ssd(broken)
    assert problems and "sideways" in problems[0]
    bad_value = text.replace('<ssv:Real value="0.2"', '<ssv:Real value="a fifth"', 1)
    assert any("SystemStructureParameterValues.xsd" in p and "a fifth" in p for p in ssp.validate_ssd(bad_value))
    with pytest.raises(KeyError, match="no parameter"):
        ssp.ssd_text(loop_dir, {"controller.f_out": 1.0})


def test_loop_packages_are_rebuilt_only_when_an_fmu_changed(loop_dir, tmp_path):
    stamps = {p: p.stat().st_mtime_ns for p in (loop_dir / ssp.SSP_NAME, loop_dir / container.CONTAINER_NAME)}
    assert project.build_fmus(loop_dir) == {n: loop_dir / f"{n}.fmu" for n in common.FMU_NAMES}
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    assert not ssp.is_stale(loop_dir / ssp.SSP_NAME, models_dir=loop_dir)
    assert not container.is_stale(loop_dir / container.CONTAINER_NAME, models_dir=loop_dir)
    # a changed FMU makes both stale; rebuilding makes them current again
    for name in ("ExcaliburWall.fmu", "PassivityController.fmu"):
        (tmp_path / name).write_bytes((loop_dir / name).read_bytes())
    for name in (ssp.SSP_NAME, container.CONTAINER_NAME):
        (tmp_path / name).write_bytes((loop_dir / name).read_bytes())
    assert not ssp.is_stale(tmp_path / ssp.SSP_NAME, models_dir=tmp_path)
    with zipfile.ZipFile(tmp_path / "PassivityController.fmu", "a") as zf:
        zf.writestr("documentation/changed.txt", "changed\n")
    assert ssp.is_stale(tmp_path / ssp.SSP_NAME, models_dir=tmp_path)
    assert container.is_stale(tmp_path / container.CONTAINER_NAME, models_dir=tmp_path)
    project.build_loop_packages(tmp_path)
    assert not ssp.is_stale(tmp_path / ssp.SSP_NAME, models_dir=tmp_path)
    assert not container.is_stale(tmp_path / container.CONTAINER_NAME, models_dir=tmp_path)
    with zipfile.ZipFile(tmp_path / ssp.SSP_NAME) as zf:
        assert zf.read("resources/PassivityController.fmu") == (tmp_path / "PassivityController.fmu").read_bytes()


# ---------------------------------------------------------------------------------------------
# fmpy's SSP master

@pytest.mark.documents_dependency
def test_fmpy_ssp_takes_3001_steps_and_labels_rows_with_the_step_start(peers):
    """Documents fmpy 0.3.32's SSP master (a dependency, not our code): the step count and row
    labels the comparisons below rely on."""
    peer = peers["fmpy_ssp"]
    t = 0.0
    for _ in range(N):
        t += H
    assert t == 2.9999999999997806 < STOP  # `time += step_size` ... `while time < stop_time`
    assert len(peer) == N + 1
    assert peer["time"][0] == 0.0 and abs(peer["time"][-1] - STOP) < 1e-12


def test_fmpy_ssp_equals_our_jacobi_run_but_for_its_zero_start_values(peers, jacobi):
    peer = peers["fmpy_ssp"]
    ours = jacobi[1:N + 2]  # fmpy's row k is our row k + 1 (values at t_(k+1))
    differing = {"controller.E_obs", "controller.alpha", "controller.f_pc", "controller.E_pc"}
    for c in OUTPUTS:
        if c not in differing:
            assert np.array_equal(_f(peer[c]), _f(ours[c])), c
    # the first controller sample: fmpy's connectors start at 0.0, ours at the plant's initial
    # outputs, so our controller's first PO update sees v0 f_hc0 h of generated energy
    v0, fve0, fhc0 = (float(jacobi[f"plant.{n}"][0]) for n in ("v", "f_ve", "f_hc"))
    assert (v0, fve0, fhc0) == (pytest.approx(0.2, abs=1e-12), 0.0, -1.0)
    assert float(ours["controller.E_obs"][0]) == v0 * fhc0 * H
    assert (peer["controller.E_obs"][0], peer["controller.alpha"][0], peer["controller.f_pc"][0]) == (0.0, 0.0, 0.0)
    f_pc1 = float(ours["controller.f_pc"][0])
    assert f_pc1 == pytest.approx(-fhc0, abs=1e-12)  # the PC cancelled the friction compensation...
    assert ours["controller.f_out"][0] == peer["controller.f_out"][0] == 0.0  # ...so f_out is the same
    # from the second sample on the PO and PC agree exactly (the PO credits the dissipation the
    # PC delivered), only the cumulative PC dissipation keeps the first sample's f_pc v0 h
    for c in ("controller.E_obs", "controller.alpha", "controller.f_pc"):
        assert np.array_equal(_f(peer[c][1:]), _f(ours[c][1:])), c
    offset = _f(ours["controller.E_pc"]) - _f(peer["controller.E_pc"])
    assert np.allclose(offset, f_pc1 * v0 * H, rtol=0, atol=1e-15)


def test_fmpy_ssp_with_our_start_convention_is_bit_identical(peers, jacobi):
    peer = peers["fmpy_ssp_propagated"]
    ours = jacobi[1:N + 2]
    for c in OUTPUTS:
        assert np.array_equal(_f(peer[c]), _f(ours[c])), c


# ---------------------------------------------------------------------------------------------
# libcosim

def libcosim_step_sizes(n: int) -> list[float]:
    """What libcosim gives fmi2DoStep: double(t_(k+1)) - double(t_k), t in integer ns."""
    return [(k + 1) * 1_000_000 / 1e9 - k * 1_000_000 / 1e9 for k in range(n)]


def test_libcosim_applies_the_inline_parameter_bindings(peers):
    got = peers["libcosim_parameters"]
    assert {k: got[k] for k in ssp.fig6_parameters()} == ssp.fig6_parameters()


def test_libcosim_without_the_ssp_file_gives_the_same_run(peers):
    """The FMUs added, connected and parameterised by hand (as the docs describe)."""
    by_hand, from_ssp = peers["libcosim_by_hand"], peers["libcosim"][:1000]
    assert by_hand.dtype.names == from_ssp.dtype.names
    for c in by_hand.dtype.names:
        assert np.array_equal(by_hand[c], from_ssp[c]), c
    got = peers["libcosim_by_hand_parameters"]
    assert {k: got[k] for k in ssp.fig6_parameters()} == ssp.fig6_parameters()


def test_libcosim_reproduces_our_jacobi_run(peers, jacobi):
    peer = peers["libcosim"]
    assert len(peer) == N and np.array_equal(peer["time_ns"], np.arange(1, N + 1) * 1_000_000)
    ours = jacobi[1:N + 1]
    # where and why they differ at all: libcosim's step sizes leave 1 ms from step k = 8 on
    hs = libcosim_step_sizes(N)
    first_other_step = next(k for k, h in enumerate(hs) if h != H)
    assert first_other_step == 8 and hs[8] == 0.0009999999999999992
    # compared row i is our row i + 1, the values after step k = i: the first last-bit
    # difference is after step 8, none before
    first_bits = min(d for c in OUTPUTS if (d := first_difference(ours[c], peer[c])) is not None)
    assert first_bits == first_other_step
    # identical to 1e-9 until the measured position differs (an encoder count flipped by the
    # last-bit differences: then by one count), the outcomes in any case. In fig6 no count flips
    # in 3 s: every column agrees to 1e-9 (in fact to 1e-11) over the whole run.
    flip = first_difference(ours["plant.x"], peer["plant.x"])
    end = N if flip is None else flip
    for c in OUTPUTS:
        assert first_difference(ours[c][:end], peer[c][:end], TOL) is None, c
    if flip is None:
        worst = max(float(np.max(np.abs(_f(ours[c]) - _f(peer[c])))) for c in OUTPUTS)
        assert 0.0 < worst < 1e-11
    else:
        assert abs(float(ours["plant.x"][flip]) - float(peer["plant.x"][flip])) == pytest.approx(8e-6)
    t = peer["time_ns"] / 1e9
    assert_same_outcomes(outcomes(ours, t), outcomes(peer, t))


def test_libcosim_equals_a_jacobi_loop_with_its_step_sizes(peers, loop_dir, open_fmu):
    """Bit for bit: the only difference from our master is the step size libcosim passes."""
    peer = peers["libcosim"]
    params = ssp.fig6_parameters()
    inst = {name: open_fmu(loop_dir / FMU_FILES[name], name, logging_on=False) for name in ORDER}
    conns = [tuple(tuple(e.strip().split(".")) for e in c.split("->")) for c in CONNECTIONS]
    for name, fi in inst.items():
        fi.fmu.setupExperiment(startTime=0.0)
        fi.set({k.partition(".")[2]: v for k, v in params.items() if k.startswith(name + ".")})
    for fi in inst.values():
        fi.fmu.enterInitializationMode()

    def transfer():
        values = [(dst, inst[src[0]].get([src[1]])[src[1]]) for src, dst in conns]
        for (i, var), value in values:
            inst[i].set({var: value})

    transfer()
    for fi in inst.values():
        fi.fmu.exitInitializationMode()
    names = {name: [c.partition(".")[2] for c in OUTPUTS if c.startswith(name + ".")] for name in ORDER}
    rows = []
    t = 0.0
    for h in libcosim_step_sizes(N):
        for fi in inst.values():
            fi.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        transfer()
        t = t + h
        rows.append({f"{n}.{k}": float(v) for n in ORDER for k, v in inst[n].get(names[n]).items()})
    for fi in inst.values():
        fi.fmu.terminate()
    for c in OUTPUTS:
        assert np.array_equal(np.array([r[c] for r in rows]), _f(peer[c])), c


# ---------------------------------------------------------------------------------------------
# the container FMU

def test_container_fmu_validates_and_exposes_the_loop(loop_dir):
    fmu = loop_dir / container.CONTAINER_NAME
    assert validate_fmu(str(fmu)) == []
    done = subprocess.run([sys.executable, "-m", "fmpy.cli", "validate", str(fmu)], capture_output=True, text=True)
    assert done.returncode == 0 and "No problems found" in done.stdout, done.stdout + done.stderr
    md = read_model_description(str(fmu))
    assert md.fmiVersion == "3.0" and float(md.coSimulation.fixedInternalStepSize) == 0.001
    variables = {v.name: v for v in md.modelVariables}
    assert (md.modelVariables[0].name, md.modelVariables[0].causality, md.modelVariables[0].valueReference) == \
        ("time", "independent", 0)
    fig6 = ssp.fig6_parameters()
    for name, (inst, var) in container.PARAMETERS.items():
        v = variables[name]
        assert (v.causality, v.variability) == ("parameter", "fixed")
        start = {"true": True, "false": False}.get(v.start, v.start)
        assert (start if isinstance(start, bool) else float(start)) == fig6[f"{inst}.{var}"]
    assert {"k_wall", "pc_enabled", "reset_enabled", "eps", "tau"} <= set(container.PARAMETERS)
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    assert {"x", "f_out", "E_obs", "f_pc"} <= set(outputs)
    assert [u.variable.name for u in md.outputs] == outputs == [u.variable.name for u in md.initialUnknowns]
    with zipfile.ZipFile(fmu) as zf:
        config = json.loads(zf.read("resources/container.json"))
    assert [c["name"] for c in config["components"]] == list(ORDER)
    assert {c["variableType"] for c in config["connections"]} == {"Float64"}  # the 0.3.32 workaround
    assert len(config["connections"]) == len(CONNECTIONS)


def test_container_declares_only_the_platforms_its_children_run_on(loop_dir, tmp_path):
    fmu = loop_dir / container.CONTAINER_NAME
    children = {name: container.child_platforms(loop_dir / FMU_FILES[name]) for name in ORDER}
    assert children == {name: {"linux64"} for name in ORDER}  # tdpa build leaves pythonfmu's win64 DLL out
    with zipfile.ZipFile(fmu) as zf:
        declared = {n.split("/")[1] for n in zf.namelist() if n.startswith("binaries/") and n.count("/") == 2}
        embedded = {n for n in zf.namelist() if n.startswith("resources/") and "/binaries/" in n}
    assert declared == container.container_platforms(loop_dir) == {"x86_64-linux"}
    # each child keeps its binaries (the loader and pythonfmu's binary on linux64)
    for model in (Path(FMU_FILES[name]).stem for name in ORDER):
        assert f"resources/{model}/binaries/linux64/{model}.so" in embedded
        assert f"resources/{model}/binaries/linux64/{model}.pythonfmu.so" in embedded
    # the check sees a child with binaries for another platform
    extended = tmp_path / "with_win64.fmu"
    with zipfile.ZipFile(loop_dir / "PassivityController.fmu") as zin, zipfile.ZipFile(extended, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, zin.read(item.filename))
        zout.writestr("binaries/win64/PassivityController.dll", b"MZ")
    assert container.child_platforms(extended) == {"linux64", "win64"}


def test_container_variables_keep_the_units_of_their_sources(loop_dir):
    md = read_model_description(str(loop_dir / container.CONTAINER_NAME))
    variables = {v.name: v for v in md.modelVariables}
    children = {name: {v.name: v for v in read_model_description(str(loop_dir / fmu)).modelVariables}
                for name, fmu in FMU_FILES.items()}
    declared = {u.name for u in md.unitDefinitions}
    with_unit = 0
    for name, (inst, var) in {**container.PARAMETERS, **container.OUTPUTS}.items():
        source = children[inst][var]
        assert variables[name].unit == source.unit, name
        with_unit += source.unit is not None
        assert source.unit is None or source.unit in declared, name
    assert with_unit >= 10 and variables["x"].unit == "m" and variables["E_obs"].unit == "J"


def test_container_is_a_jacobi_master_and_equals_ours(peers, jacobi, loop_dir):
    got = peers["container"]
    assert len(got["time"]) == N + 1 and np.array_equal(got["time"], np.arange(N + 1) * H)
    for name, (inst, var) in container.OUTPUTS.items():
        assert np.array_equal(got[name], _f(jacobi[f"{inst}.{var}"][:N + 1])), name
    # and not Gauss-Seidel: there the controller's first sample sees the plant's fresh outputs
    gs = _ours(loop_dir, "gauss-seidel", stop_time=0.05)
    assert first_difference(gs["controller.E_obs"], got["E_obs"][:51]) == 1


def test_container_start_values_reach_the_components(peers, loop_dir):
    got = peers["container_k_wall"]
    ours = _ours(loop_dir, "jacobi", stop_time=1.5, overrides={"plant.k_wall": 70e3, "controller.eps": 0.3})
    assert len(got["time"]) == 1501
    for name, (inst, var) in container.OUTPUTS.items():
        assert np.array_equal(got[name], _f(ours[f"{inst}.{var}"])), name
    assert not np.array_equal(got["x"], peers["container"]["x"][:1501])


def test_container_keeps_its_1ms_internal_step_at_a_larger_output_interval(peers, jacobi):
    got = peers["container_4ms"]
    assert np.array_equal(got["time"], np.arange(126) * 0.004)
    for name, (inst, var) in container.OUTPUTS.items():
        assert np.array_equal(got[name], _f(jacobi[f"{inst}.{var}"][:501:4])), name


# ---------------------------------------------------------------------------------------------
# docs/using-in-other-tools.md: every marked block runs as written

C_HOST_BLOCKS = ("fmucheck", "fmusim")


def doc_blocks() -> dict[str, tuple[str, str]]:
    """``{name: (language, code)}`` of the blocks marked ``<!-- tested: name -->``."""
    pattern = r"<!-- tested: (\S+) -->\n```(\w+)\n(.*?)\n```"
    return {m[1]: (m[2], m[3]) for m in re.finditer(pattern, DOC.read_text(), re.S)}


@pytest.fixture(scope="module")
def docs(loop_dir, tmp_path_factory):
    """Runs every shell and Python block of the docs in a folder whose ``models`` is the
    session's build; returns (folder, {name: stdout})."""
    work = tmp_path_factory.mktemp("docs")
    (work / "models").symlink_to(loop_dir, target_is_directory=True)
    # the C-host blocks need fmuCheck/fmusim: tests/hosts/test_c_hosts.py runs them (or skips)
    blocks = {k: v for k, v in doc_blocks().items() if k not in C_HOST_BLOCKS}
    env = dict(os.environ)
    # `python` and `fmpy` in the shell blocks: this interpreter's
    env["PATH"] = os.pathsep.join([os.path.dirname(sys.executable), env.get("PATH", "")])
    procs = {}
    for name, (lang, code) in blocks.items():
        if lang == "sh":
            procs[name] = subprocess.Popen(["bash", "-e", "-c", code], cwd=work, env=env, text=True,
                                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        elif lang == "python":
            procs[name] = subprocess.Popen([sys.executable, "-c", code], cwd=work, env=env, text=True,
                                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    return work, {name: _finish(p, f"docs block {name!r}") for name, p in procs.items()}


def test_docs_mark_every_command_for_testing():
    assert {name: lang for name, (lang, _) in doc_blocks().items()} == {
        "fmpy-one-fmu": "sh", "container": "sh", "fmpy-ssp": "python", "libcosim": "python",
        "fmucheck": "sh", "fmusim": "sh"}
    text = DOC.read_text()
    assert text.startswith("## Using the FMUs in other tools\n")
    simulate = [line for line in text.splitlines() if line.startswith("fmpy simulate")]
    assert simulate and all("--output-interval 0.001" in line for line in simulate)


def test_docs_one_fmu_commands(docs):
    from tdpa.fmu_src import tdpa_excalibur_core as plant_core

    work, _ = docs
    plant = read_fmpy_csv(work / "plant.csv")
    assert np.array_equal(plant["time"], np.arange(N + 1) * H)
    # the plant alone, f_cmd = 0, with fmpy's steps t_(k+1) - t_k (t_k = k * 1 ms)
    p = plant_core.ExcaliburParams.from_fmu_values({}).validate()
    s = plant_core.initial_state(p, H)
    x = [plant_core.outputs_of(p, s).x]
    for k in range(N):
        s, _ = plant_core.plant_step(p, s, f_cmd=0.0, h=(k + 1) * H - k * H)
        x.append(plant_core.outputs_of(p, s).x)
    assert np.array_equal(plant["x"], np.array(x))
    controller = read_fmpy_csv(work / "controller.csv")
    assert len(controller["time"]) == 101 and not controller["E_obs"].any()


def test_docs_container_commands(docs, jacobi, loop_dir):
    work, out = docs
    assert "No problems found" in out["container"]
    fig6, fig5 = read_fmpy_csv(work / "fig6.csv"), read_fmpy_csv(work / "fig5.csv")
    fig5_ours = _ours(loop_dir, "jacobi", stop_time=STOP, overrides={"controller.reset_enabled": False})
    for name, (inst, var) in container.OUTPUTS.items():
        assert np.array_equal(fig6[name], _f(jacobi[f"{inst}.{var}"][:N + 1])), name
        assert np.array_equal(fig5[name], _f(fig5_ours[f"{inst}.{var}"])), name
    assert fig5["reset_count"][-1] == 0 < fig6["reset_count"][-1]


def test_docs_fmpy_ssp_snippet(docs, jacobi):
    _, out = docs
    x, resets = float(jacobi["plant.x"][N]), int(jacobi["controller.reset_count"][N])
    assert out["fmpy-ssp"].strip() == f"3001 {x!r} {resets}"


def test_docs_libcosim_snippet(docs, jacobi):
    _, out = docs
    x, resets = float(jacobi["plant.x"][N]), int(jacobi["controller.reset_count"][N])
    assert out["libcosim"].strip() == f"x(3 s) = {x!r} m, {resets} resets"
