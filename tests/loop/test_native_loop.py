"""The all-native closed loop (ExcaliburWallNative + PassivityControllerNative): its FMUs in the C
hosts from a clean environment, the loop through our master equal bit for bit to the cores
(every scenario, both couplings, the C kernel and the Python loop), and the loop's SSP package
in libcosim, the loop and the FMUs without any Python, equal to our master's run."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from tdpa.build import ssp
from tdpa.build.reference import REFERENCE_COLUMNS, run_reference
from tdpa.experiments import closed_loop_system
from tdpa.loop import ORDER, fmu_files
from tdpa.master import Master
from tdpa.scenarios import SCENARIOS

REPO = Path(__file__).resolve().parents[2]
CLEAN_ENV = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/tmp")}
NATIVE = {"controller": "native", "plant": "native"}
PLANT = "ExcaliburWallNative"


@pytest.fixture(scope="module")
def models(built_fmus) -> Path:
    folder = built_fmus["ExcaliburWall"].parent
    if not all((folder / f).exists() for f in fmu_files(**NATIVE).values()):
        pytest.skip("no C compiler on this machine: tdpa build did not build the native FMUs")
    return folder


def host_tool(env_var: str, name: str) -> str:
    import shutil

    path = os.environ.get(env_var) or shutil.which(name)
    if not path or not os.access(path, os.X_OK):
        pytest.skip(f"{name} not found (set {env_var} or put it on PATH, e.g. ../shared/tools/fmi-hosts/bin)")
    return path


# --- the plant FMU in the C hosts -------------------------------------------------------------

def test_fmucheck_is_clean_in_a_clean_environment(models, tmp_path):
    checker = host_tool("FMUCHECK", "fmuCheck.linux64")
    done = subprocess.run([checker, "-h", "0.001", "-s", "0.2", "-n", "0", "-l", "3", "-o", str(tmp_path / "out.csv"),
                           "-t", str(tmp_path), str(models / f"{PLANT}.fmu")], env=CLEAN_ENV, capture_output=True,
                          text=True, timeout=120)
    text = done.stdout + done.stderr
    assert done.returncode == 0, text[-2000:]
    assert "0 Warning(s)" in text and "0 Error(s)" in text, text[-2000:]
    header = (tmp_path / "out.csv").read_text().splitlines()[0]
    assert header.startswith('"time","x","v","f_ve"'), header


@pytest.mark.parametrize("plant", [PLANT, "ExcaliburWallFMI3"])
def test_fmusim_runs_the_plant_as_the_core_does(models, tmp_path, plant):
    """fmusim, no Python in the process, the FMI 2.0 and the FMI 3.0 plant: f_cmd from an input
    file; its CSV (%.16g) is the core's run on fmusim's grid (step t_(k+1) - t_k) digit for digit,
    every output a column (the Booleans after the Reals)."""
    from tdpa.fmu_src import tdpa_excalibur_core as core

    fmusim = host_tool("FMUSIM", "fmusim")
    fmu = models / f"{plant}.fmu"
    n, h = 300, 1e-3
    f_cmd = [float(30.0 * np.sin(0.05 * k)) + (250.0 if 150 <= k < 170 else 0.0) for k in range(n + 1)]
    inputs = tmp_path / "inputs.csv"
    inputs.write_text('"time","f_cmd"\n' + "".join(f"{k * h!r},{f!r}\n" for k, f in enumerate(f_cmd)))
    out = tmp_path / "out.csv"
    done = subprocess.run([fmusim, "--interface-type", "cs", "--output-interval", "0.001", "--stop-time", repr(n * h),
                           "--log-level", "warning", "--start-value", "k_wall", "50000", "--start-value",
                           "delay_samples", "2", "--input-file", str(inputs), "--output-file", str(out),
                           str(fmu)], env=CLEAN_ENV, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout + done.stderr == "", done.stdout + done.stderr
    rows = [line.split(",") for line in out.read_text().splitlines()]
    names = [c.strip('"') for c in rows[0]]
    outputs = [v for v in read_model_description(str(fmu)).modelVariables if v.causality == "output"]
    assert names[1:] == [v.name for v in outputs if v.type != "Boolean"] + \
        [v.name for v in outputs if v.type == "Boolean"]
    p = core.ExcaliburParams(k_wall=50000.0, delay_samples=2).validate()
    s = core.initial_state(p, h)
    expected = [core.outputs_of(p, s)]
    for k in range(n):
        s, o = core.plant_step(p, s, f_cmd=f_cmd[k], h=(k + 1) * h - k * h)
        expected.append(o)
    assert len(rows) - 1 == len(expected)
    for k, (row, o) in enumerate(zip(rows[1:], expected, strict=True)):
        want = [str(int(getattr(o, c))) if isinstance(getattr(o, c), bool) else "%.16g" % getattr(o, c)
                for c in names[1:]]
        assert row[1:] == want, k
    assert any(o.in_contact for o in expected) and any(abs(o.f_applied) == 200.0 for o in expected)


def test_interface_is_the_pythonfmu_plants(models):
    """Same variables as the pythonfmu plant; start values the core's exactly (pythonfmu writes
    16 significant digits: the initial measured velocity 0.19999999999999965 as ...97)."""
    from tdpa.build.native_facts import start_values
    from tdpa.build.native_plant import plant_model

    nat, py = (read_model_description(str(models / f)) for f in (f"{PLANT}.fmu", "ExcaliburWall.fmu"))
    starts = start_values(plant_model())
    assert len(nat.modelVariables) == len(py.modelVariables) == 42
    for a, b in zip(nat.modelVariables, py.modelVariables, strict=True):
        assert (a.name, a.valueReference, a.causality, a.variability, a.type, a.unit, a.description) == \
               (b.name, b.valueReference, b.causality, b.variability, b.type, b.unit, b.description)
        conv = {"Real": float, "Integer": int, "Boolean": lambda s: s in ("true", "1")}[a.type]
        if a.start is not None:
            assert conv(a.start) == starts.get(a.name, 0.0), a.name
        if a.start is not None and b.start is not None:  # (an output calculated at init has none)
            assert abs(conv(a.start) - conv(b.start)) <= 1e-15 * abs(conv(a.start)), a.name
        assert (a.min, a.max) == (b.min, b.max), a.name
    assert not nat.coSimulation.needsExecutionTool and py.coSimulation.needsExecutionTool
    assert nat.guid != py.guid


# --- the loop through our master --------------------------------------------------------------

def _master_run(models, sc, stepping, coupling):
    with Master(closed_loop_system(models, **NATIVE), stepping=stepping) as master:
        result = master.run(stop_time=sc.stop_time_s, step_size=sc.step_size_s, coupling=coupling,
                            order=list(ORDER), start_values=sc.start_values, record=list(REFERENCE_COLUMNS))
        assert master.last_stepping == stepping
    return result


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_scenario_equals_the_cores_bit_for_bit(models, name):
    """Gauss-Seidel with the C kernel, the scenario's own coupling and length."""
    sc = SCENARIOS[name]
    got = _master_run(models, sc, "kernel", sc.coupling)
    want = run_reference(sc.start_values, stop_time=sc.stop_time_s, step_size=sc.step_size_s, coupling=sc.coupling)
    assert got.dtype.names == want.dtype.names
    for c in want.dtype.names:
        assert got[c].tobytes() == want[c].tobytes(), (name, c)


@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
def test_kernel_and_python_loop_equal_the_cores_in_both_couplings(models, coupling):
    sc = SCENARIOS["fig6"].with_values({"plant.reset_noise": 0.072}, stop_time_s=1.5)
    want = run_reference(sc.start_values, stop_time=sc.stop_time_s, step_size=sc.step_size_s, coupling=coupling)
    for stepping in ("kernel", "python"):
        got = _master_run(models, sc, stepping, coupling)
        for c in want.dtype.names:
            assert got[c].tobytes() == want[c].tobytes(), (stepping, c)
    assert want["controller.reset_count"][-1] > 0


# --- the loop without Python: its SSP package in libcosim --------------------------------------

LIBCOSIM = """
import json, sys
import numpy as np
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
log_output_level(CosimLogLevel.WARNING)
path, out, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
execution = CosimExecution.from_ssp_file(path, step_size=1_000_000)
observer = CosimObserver.create_last_value()
assert execution.add_observer(observer)
index = {info.name.decode(): info.index for info in execution.slave_infos()}
kinds = {0: observer.last_real_values, 1: observer.last_integer_values, 3: observer.last_boolean_values}
groups = []
for name, i in index.items():
    outputs = [v for v in execution.slave_variables(i) if v.causality == 2]
    for kind, get in kinds.items():
        chosen = [v for v in outputs if v.type == kind]
        groups.append((i, get, [v.reference for v in chosen], [f"{name}.{v.name.decode()}" for v in chosen]))
rows = []
for k in range(n):
    assert execution.step(1)
    row = [execution.status().current_time]
    for i, get, refs, _ in groups:
        row += [float(x) for x in get(i, refs)]
    rows.append(tuple(row))
columns = [c for *_, names in groups for c in names]
np.save(out, np.array(rows, dtype=[("time_ns", np.int64)] + [(c, np.float64) for c in columns]))
print(json.dumps(sorted(index)))
"""


def test_libcosim_runs_the_native_loop_package_as_our_master_does(models, tmp_path):
    """The SSP package of the all-native loop in libcosim (FMUs and loop without Python, in a
    subprocess): every output equals the cores' Jacobi loop fed libcosim's step sizes bit for bit
    (libcosim counts integer nanoseconds: h_k = double(t_(k+1)) - double(t_k), not always 1 ms),
    and our master's Jacobi run to 1e-9 with the same bounces, resets and settling."""
    from tdpa.build.reference import split_start_values
    from tdpa.fmu_src import tdpa_excalibur_core as plant_core
    from tdpa.fmu_src import tdpa_passivity_core as pc_core
    from tdpa.metrics import run_metrics

    files = fmu_files(**NATIVE)
    pkg = ssp.write_ssp(tmp_path / "HapticLoopNative.ssp", models_dir=models, fmu_files=files)
    n = 3000
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(LIBCOSIM), str(pkg), str(tmp_path / "lc.npy"),
                           str(n)], capture_output=True, text=True, timeout=600, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads(done.stdout.strip().splitlines()[-1]) == sorted(ORDER)
    peer = np.load(tmp_path / "lc.npy")
    assert np.array_equal(peer["time_ns"], np.arange(1, n + 1) * 1_000_000)

    # the cores' Jacobi loop with libcosim's step sizes
    values = ssp.fig6_parameters()
    p, c = split_start_values(values)
    ps, cs = plant_core.initial_state(p, 1e-3), pc_core.initial_state()
    po, co = plant_core.outputs_of(p, ps), pc_core.initial_outputs(cs)
    rows = []
    for k in range(n):
        h = (k + 1) * 1_000_000 / 1e9 - k * 1_000_000 / 1e9
        cs, co_new = pc_core.passivity_step(c, cs, v=po.v, f_ve=po.f_ve, f_hc=po.f_hc, dt=h,
                                            f_reset_noise=po.f_reset_noise)
        ps, po = plant_core.plant_step(p, ps, f_cmd=co.f_out, h=h)
        co = co_new
        rows.append({**{f"plant.{k_}": v for k_, v in vars(po).items()},
                     **{f"controller.{k_}": v for k_, v in vars(co).items()}})
    for col in peer.dtype.names[1:]:
        want = np.array([float(r[col]) for r in rows])
        assert peer[col].tobytes() == want.tobytes(), col

    # and our master (Jacobi, 1 ms steps) to 1e-9, same outcomes
    with Master(closed_loop_system(models, values, **NATIVE)) as master:
        ours = master.run(stop_time=n * 1e-3, coupling="jacobi", order=list(ORDER))
    for col in peer.dtype.names[1:]:
        a, b = ours[col][1:].astype(float), peer[col]
        assert np.max(np.abs(a - b) / np.maximum(1.0, np.abs(a))) <= 1e-9, col
    m_ours = run_metrics(ours, x_wall_m=0.0)
    m_peer = run_metrics({"time": peer["time_ns"] / 1e9, **{c: peer[c] for c in peer.dtype.names[1:]}}, x_wall_m=0.0)
    assert (m_peer.bounces, m_peer.settled, m_peer.resets) == (m_ours.bounces, m_ours.settled, m_ours.resets)
    assert m_ours.bounces > 0 and m_ours.resets > 0
