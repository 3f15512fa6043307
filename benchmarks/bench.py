"""Benchmarks of the co-simulation (issue 6): prints one table, not a test.

    python benchmarks/bench.py            # full mode (about 5-8 minutes on 2 cores)
    python benchmarks/bench.py --quick    # smoke check (about a minute)

Measured on the same FMUs (``--models``, default ``models/``; built if missing) and the fig6
scenario, 3 s at 1 ms (3000 communication steps), the median of several repetitions spread over
rounds (rows 1, 1b, 2 and 5 alternate run by run in one process per round; rows 3 and 4 run
once a round, one process each), so a slow phase of a shared machine hits every row alike:

1. our master (:class:`tdpa.master.Master`, Gauss-Seidel) recording every output of both FMUs;
2. the FMI call floor: a hand-written loop making only the calls one Gauss-Seidel step needs
   (``fmi2SetReal``, ``fmi2DoStep``, ``fmi2GetReal`` per FMU, the raw ctypes functions on
   pre-computed value-reference arrays, status checked), no recording;
3. ``fmpy.ssp.simulation.simulate_ssp`` on the SSP package (``tdpa.ssp.write_ssp``); fmpy has
   no set-up/loop split, so its loop rate is taken from the difference of a 3 s and a 0.3 s run;
4. libcosim via libcosimpy on the same FMUs (fixed-step, Jacobi in libcosim), ``step(3000)``
   timed after set-up;
5. the pure-Python cores called directly (``tdpa.reference.run_reference``), no FMI.

The peers run in fresh interpreters: fmpy's ``simulate_ssp`` and libcosim unload the FMU
libraries when done, which a pythonfmu FMU does not survive within one process. The lines
"other processes used ... CPU-s" tell whether the machine was shared while it measured.

Also: the controller FMU's ``fmi2DoStep`` latency over 100 000 closed-loop steps (p50, p99,
p99.9, max; the 1 kHz real-time budget is 1000 us), the memory (RSS) of a 1-hour simulated run
(3.6 million steps) streamed to a CSV file with ``keep_in_memory=False``, sampled by the parent
while the run progresses, and the parallel efficiency of a sweep on 2 Dask worker processes vs 1.

The native C controller (issue 9), side by side with the pythonfmu one: its ``fmi2DoStep``
latency in the same closed loop (target: p99.9 at least 5x below the pythonfmu controller's),
the master's closed-loop steps/s with each controller and the same plant, and the native
controller alone in fmusim (``$FMUSIM`` or PATH; a C host in a clean environment).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from benchmarks.bench_controller import bench_native, child_controllers  # noqa: E402
from benchmarks.bench_loop import bench_native_loop  # noqa: E402
from benchmarks.bench_memory import report_memory  # noqa: E402
from benchmarks.common import MARK, ChildFailed, LoadMonitor, machine_info, percentile, run_child  # noqa: E402

STEP = 1e-3
STOP = 3.0


# ----------------------------------------------------------------------------------------------
# child-side measurements (each runs in a fresh interpreter: python bench.py --child NAME ...)
# ----------------------------------------------------------------------------------------------


def _fig6_values() -> dict:
    from tdpa.scenarios import get_scenario

    return dict(get_scenario("fig6").start_values)


def child_master(models: Path, reps: int, record: list | None = None) -> dict:
    from tdpa.experiments import closed_loop_system
    from tdpa.master import Master
    from tdpa.scenarios import ORDER

    sv = _fig6_values()
    times = []
    with Master(closed_loop_system(models)) as master:
        master.setup()
        master.run(stop_time=0.2, order=list(ORDER), start_values=sv)  # warm-up
        for _ in range(reps):
            t0 = time.perf_counter()
            res = master.run(stop_time=STOP, step_size=STEP, order=list(ORDER), start_values=sv, record=record)
            times.append(time.perf_counter() - t0)
        columns = len(res.dtype.names) - 1
        x_end = float(res["plant.x"][-1]) if "plant.x" in res.dtype.names else None
    return {"times": times, "steps": int(round(STOP / STEP)), "x_end": x_end, "columns": columns}


class _RawLoop:
    """The closed loop on raw FMI calls: the FMI call floor, and the latency probe."""

    def __init__(self, models: Path, controller: str = "python"):
        import ctypes

        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave
        from tdpa.experiments import fmu_files
        from tdpa.run import _extracted_fmu

        self.ctypes = ctypes
        self.fmus, self.vars = {}, {}
        files = fmu_files(controller)
        for inst in ("plant", "controller"):
            path = str(models / files[inst])
            md = read_model_description(path)
            self.vars[inst] = {v.name: v for v in md.modelVariables}
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=_extracted_fmu(os.path.abspath(path)),
                            modelIdentifier=md.coSimulation.modelIdentifier, instanceName=inst)
            fmu.instantiate()
            self.fmus[inst] = fmu
        self.used = False

    def vrs(self, inst, names):
        return (self.ctypes.c_uint * len(names))(*[self.vars[inst][n].valueReference for n in names])

    def initialise(self, start_values: dict, stop: float):
        """The master's initialisation sequence (Gauss-Seidel, order plant, controller)."""
        ct = self.ctypes
        p, c = self.fmus["plant"], self.fmus["controller"]
        if self.used:
            p.reset()
            c.reset()
        self.used = True
        for inst, fmu in (("plant", p), ("controller", c)):
            fmu.setupExperiment(startTime=0.0, stopTime=stop)
            for key, value in start_values.items():
                i, _, var = key.partition(".")
                if i != inst:
                    continue
                v = self.vars[inst][var]
                if v.type == "Real":
                    fmu.setReal([v.valueReference], [float(value)])
                elif v.type == "Boolean":
                    fmu.setBoolean([v.valueReference], [bool(value)])
                else:
                    fmu.setInteger([v.valueReference], [int(value)])
        p.enterInitializationMode()
        c.enterInitializationMode()
        self.p_out_vr = self.vrs("plant", ["v", "f_ve", "f_hc"])
        self.p_in_vr = self.vrs("plant", ["f_cmd"])
        self.c_in_vr = self.vrs("controller", ["v", "f_ve", "f_hc"])
        self.c_out_vr = self.vrs("controller", ["f_out"])
        self.x_vr = self.vrs("plant", ["x"])
        self.p_buf = (ct.c_double * 3)()
        self.c_buf = (ct.c_double * 1)()
        self.x_buf = (ct.c_double * 1)()
        from tdpa.loops import fmi_function

        self.cp, self.cc = p.component, c.component
        calls = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")
        self.p_set, self.p_step, self.p_get = (fmi_function(p, n) for n in calls)
        self.c_set, self.c_step, self.c_get = (fmi_function(c, n) for n in calls)
        # initial exchange as the master does it
        self.p_get(self.cp, self.p_out_vr, 3, self.p_buf)
        self.c_get(self.cc, self.c_out_vr, 1, self.c_buf)
        self.p_set(self.cp, self.p_in_vr, 1, self.c_buf)
        self.p_get(self.cp, self.p_out_vr, 3, self.p_buf)
        self.c_set(self.cc, self.c_in_vr, 3, self.p_buf)
        self.c_get(self.cc, self.c_out_vr, 1, self.c_buf)
        p.exitInitializationMode()
        c.exitInitializationMode()
        self.p_get(self.cp, self.p_out_vr, 3, self.p_buf)
        self.c_get(self.cc, self.c_out_vr, 1, self.c_buf)

    def loop(self, n: int, h: float = STEP) -> float:
        """n Gauss-Seidel steps: plant set/step/get, controller set/step/get. Returns x(t_n)."""
        cp, cc = self.cp, self.cc
        p_set, p_step, p_get = self.p_set, self.p_step, self.p_get
        c_set, c_step, c_get = self.c_set, self.c_step, self.c_get
        p_in, p_out, c_in, c_out = self.p_in_vr, self.p_out_vr, self.c_in_vr, self.c_out_vr
        pb, cb = self.p_buf, self.c_buf
        for k in range(n):
            t = k * h
            if p_set(cp, p_in, 1, cb) > 1 or p_step(cp, t, h, 1) > 1 or p_get(cp, p_out, 3, pb) > 1 \
                    or c_set(cc, c_in, 3, pb) > 1 or c_step(cc, t, h, 1) > 1 or c_get(cc, c_out, 1, cb) > 1:
                raise RuntimeError(f"FMI call failed at step {k}")
        self.p_get(cp, self.x_vr, 1, self.x_buf)
        return self.x_buf[0]

    def latency(self, n: int, h: float = STEP) -> tuple[list[int], list[int]]:
        """n closed-loop steps; the wall time of each controller (and plant) fmi2DoStep in ns."""
        clock = time.perf_counter_ns
        cp, cc = self.cp, self.cc
        p_set, p_step, p_get = self.p_set, self.p_step, self.p_get
        c_set, c_step, c_get = self.c_set, self.c_step, self.c_get
        p_in, p_out, c_in, c_out = self.p_in_vr, self.p_out_vr, self.c_in_vr, self.c_out_vr
        pb, cb = self.p_buf, self.c_buf
        ctrl, plant = [0] * n, [0] * n
        for k in range(n):
            t = k * h
            p_set(cp, p_in, 1, cb)
            a = clock()
            sp = p_step(cp, t, h, 1)
            b = clock()
            p_get(cp, p_out, 3, pb)
            c_set(cc, c_in, 3, pb)
            c0 = clock()
            sc = c_step(cc, t, h, 1)
            c1 = clock()
            c_get(cc, c_out, 1, cb)
            if sp > 1 or sc > 1:
                raise RuntimeError(f"fmi2DoStep failed at step {k}")
            ctrl[k] = c1 - c0
            plant[k] = b - a
        return ctrl, plant

    def close(self):
        for fmu in self.fmus.values():
            fmu.terminate()
            fmu.fmi2FreeInstance(fmu.component)  # no dlclose: see cosim.master


def child_floor(models: Path, reps: int) -> dict:
    loop = _RawLoop(models)
    sv = _fig6_values()
    n = int(round(STOP / STEP))
    loop.initialise(sv, 0.2)
    loop.loop(200)  # warm-up
    times = []
    for _ in range(reps):
        loop.initialise(sv, STOP)
        t0 = time.perf_counter()
        x_end = loop.loop(n)
        times.append(time.perf_counter() - t0)
    loop.close()
    return {"times": times, "steps": n, "x_end": x_end}


def child_latency(models: Path, steps: int, controller: str = "python") -> dict:
    loop = _RawLoop(models, controller)
    loop.initialise(_fig6_values(), steps * STEP)
    ctrl, plant = loop.latency(steps)
    loop.close()
    return {"controller_ns": ctrl, "plant_ns": plant}


def child_reference(models: Path, reps: int) -> dict:
    from tdpa.reference import run_reference

    sv = _fig6_values()
    run_reference(sv, stop_time=0.2, step_size=STEP)
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        res = run_reference(sv, stop_time=STOP, step_size=STEP)
        times.append(time.perf_counter() - t0)
    return {"times": times, "steps": int(round(STOP / STEP)), "x_end": float(res["plant.x"][-1])}


def child_core(models: Path, reps: int) -> dict:
    """Rows 1, 1b, 2 and 5 in one process, alternating run by run, so that the machine's
    slow and fast phases (and the process's placement) hit every row alike."""
    from tdpa.experiments import closed_loop_system
    from tdpa.master import Master
    from tdpa.reference import run_reference
    from tdpa.scenarios import ORDER

    sv = _fig6_values()
    n = int(round(STOP / STEP))
    master = Master(closed_loop_system(models))
    master.setup()
    loop = _RawLoop(models)
    times = {"master": [], "master-norecord": [], "floor": [], "reference": []}
    out = {}

    def run_master(record):
        return master.run(stop_time=STOP, step_size=STEP, order=list(ORDER), start_values=sv, record=record)

    # warm-up of every row
    master.run(stop_time=0.2, order=list(ORDER), start_values=sv)
    loop.initialise(sv, 0.2)
    loop.loop(200)
    run_reference(sv, stop_time=0.2, step_size=STEP)
    for _ in range(reps):
        t0 = time.perf_counter()
        res = run_master(None)
        times["master"].append(time.perf_counter() - t0)
        out["columns"] = len(res.dtype.names) - 1
        out["x_master"] = float(res["plant.x"][-1])
        t0 = time.perf_counter()
        run_master(["plant.x"])
        times["master-norecord"].append(time.perf_counter() - t0)
        loop.initialise(sv, STOP)
        t0 = time.perf_counter()
        out["x_floor"] = loop.loop(n)
        times["floor"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ref = run_reference(sv, stop_time=STOP, step_size=STEP)
        times["reference"].append(time.perf_counter() - t0)
        out["x_reference"] = float(ref["plant.x"][-1])
    loop.close()
    master.close()
    return {"times": times, "steps": n, **out}


def child_ssp(models: Path, ssp: Path, stop: float) -> dict:
    from fmpy.ssp.simulation import simulate_ssp
    from tdpa.ssp import fmpy_parameter_set

    pset = fmpy_parameter_set()
    t0 = time.perf_counter()
    res = simulate_ssp(str(ssp), stop_time=stop, step_size=STEP, parameter_set=pset)
    dt = time.perf_counter() - t0
    x_col = next((n for n in res.dtype.names if n.endswith("plant.x")), None)
    return {"time": dt, "steps": len(res), "x_end": float(res[x_col][-1]) if x_col else None}


def child_libcosim(models: Path) -> dict:
    """One libcosim execution (one per process: libcosim loads its own copy of each FMU library
    and unloads it with the execution, which a pythonfmu FMU does not survive twice in one
    process). 100 warm-up steps, then ``step(3000)`` timed."""
    from fmpy import read_model_description
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    from tdpa.experiments import FMU_FILES
    from tdpa.scenarios import CONNECTIONS

    log_output_level(CosimLogLevel.ERROR)
    paths = {inst: str((models / f).resolve()) for inst, f in FMU_FILES.items()}
    mds = {inst: {v.name: v for v in read_model_description(p).modelVariables} for inst, p in paths.items()}
    n = int(round(STOP / STEP))
    t0 = time.perf_counter()
    ex = CosimExecution.from_step_size(step_size=int(round(STEP * 1e9)))
    idx = {inst: ex.add_local_slave(CosimLocalSlave(fmu_path=paths[inst], instance_name=inst))
           for inst in ("plant", "controller")}
    for conn in CONNECTIONS:
        src, dst = (s.strip() for s in conn.split("->"))
        (si, sv), (di, dv) = src.split("."), dst.split(".")
        ex.connect_real_variables(idx[si], mds[si][sv].valueReference, idx[di], mds[di][dv].valueReference)
    for key, value in _fig6_values().items():
        inst, var = key.split(".")
        v = mds[inst][var]
        if v.type == "Real":
            ex.real_initial_value(idx[inst], v.valueReference, float(value))
        elif v.type == "Boolean":
            ex.boolean_initial_value(idx[inst], v.valueReference, bool(value))
        else:
            ex.integer_initial_value(idx[inst], v.valueReference, int(value))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    setup = time.perf_counter() - t0
    if not ex.step(100):  # warm-up (initialisation happens in the first step)
        raise RuntimeError(f"libcosim step failed: {ex.status()}")
    t1 = time.perf_counter()
    ok = ex.step(n)
    t2 = time.perf_counter()
    if not ok:
        raise RuntimeError(f"libcosim step failed: {ex.status()}")
    x_end = float(obs.last_real_values(idx["plant"], [mds["plant"]["x"].valueReference])[0])
    return {"time": t2 - t1, "setup": setup, "steps": n, "x_end": x_end}


def child_main(argv) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--child", required=True)
    ap.add_argument("--models", type=Path, required=True)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--steps", type=int, default=0)
    ap.add_argument("--stop", type=float, default=STOP)
    ap.add_argument("--ssp", type=Path)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--controller", default="python")
    a = ap.parse_args(argv)
    if a.child == "core":
        r = child_core(a.models, a.reps)
    elif a.child == "master":
        r = child_master(a.models, a.reps)
    elif a.child == "master-norecord":
        r = child_master(a.models, a.reps, record=["plant.x"])
    elif a.child == "floor":
        r = child_floor(a.models, a.reps)
    elif a.child == "reference":
        r = child_reference(a.models, a.reps)
    elif a.child == "ssp":
        r = child_ssp(a.models, a.ssp, a.stop)
    elif a.child == "libcosim":
        r = child_libcosim(a.models)
    elif a.child == "latency":
        r = child_latency(a.models, a.steps, a.controller)
    elif a.child == "controllers":
        r = child_controllers(a.models, a.reps)
    else:
        raise SystemExit(f"unknown child {a.child}")
    sys.stdout.write(MARK + json.dumps(r) + "\n")
    sys.stdout.flush()
    os._exit(0)  # skip interpreter teardown (peers may have unloaded FMU libraries)


# ----------------------------------------------------------------------------------------------
# parent
# ----------------------------------------------------------------------------------------------


def _fmt_rate(x: float | None) -> str:
    return "-" if x is None else f"{x:,.0f}"


def bench_rows(models: Path, rounds: int, reps: int, notes: list[str]) -> list[dict]:
    """The five rows (and 1b). ``rounds`` rounds, each a fresh process running rows 1, 1b, 2 and
    5 alternately ``reps`` times, then one simulate_ssp pair and one libcosim process: a slow
    phase of a shared machine spreads over all rows instead of hitting one."""
    n = int(round(STOP / STEP))
    try:
        from tdpa import ssp as ssp_mod  # the SSP package of issue 5
        has_ssp = hasattr(ssp_mod, "write_ssp") and hasattr(ssp_mod, "fmpy_parameter_set")
        ssp_why = "" if has_ssp else "cosim/ssp.py has no write_ssp / fmpy_parameter_set"
    except ImportError as e:
        has_ssp, ssp_why = False, f"cosim/ssp.py is missing ({e})"
    tmp = Path(tempfile.mkdtemp(prefix="tdpa-bench-ssp-"))
    pkg = None
    if has_ssp:
        try:
            pkg = ssp_mod.write_ssp(tmp / ssp_mod.SSP_NAME, models_dir=models)
        except Exception as e:
            ssp_why = f"write_ssp failed: {type(e).__name__}: {e}"[:200]
    samples: dict[str, list] = {k: [] for k in ("master", "master-norecord", "floor", "reference", "libcosim",
                                                "ssp-full", "ssp-short")}
    errors: dict[str, str] = {}
    last: dict[str, dict] = {}

    def child(key, *args):
        if key in errors:
            return
        try:
            r = run_child(*args)
        except ChildFailed as e:
            errors[key] = str(e)[:200]
            return
        last[key] = r
        samples[key] += r["times"] if "times" in r else [r["time"]]

    try:
        for _ in range(rounds):
            try:
                core = run_child("core", models, "--reps", str(reps))
            except ChildFailed as e:
                for key in ("master", "master-norecord", "floor", "reference"):
                    errors[key] = str(e)[:200]
            else:
                for key, ts in core["times"].items():
                    samples[key] += ts
                last["core"] = core
            if pkg is not None:
                child("ssp-full", "ssp", models, "--ssp", str(pkg), "--stop", str(STOP))
                child("ssp-short", "ssp", models, "--ssp", str(pkg), "--stop", str(STOP / 10))
            child("libcosim", "libcosim", models)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    rows = []

    def add(label, key, detail, t=None):
        if t is None and samples.get(key):
            t = statistics.median(samples[key])
        if t is None:
            detail = f"missing: {errors.get(key, detail)}"
        rows.append({"label": label, "time": t, "rate": None if t is None else n / t, "detail": detail,
                     "samples": len(samples.get(key, []))})

    core = last.get("core", {})
    add("1 our master (Gauss-Seidel), recording on", "master",
        f"records all {core.get('columns', '?')} outputs into memory")
    add("1b our master, recording only plant.x (info)", "master-norecord",
        "same FMI calls as the floor (+1 value): the master's own overhead")
    add("2 FMI call floor (raw set/doStep/get loop)", "floor", "6 raw FMI calls a step, no recording")
    if pkg is None:
        rows.append({"label": "3 fmpy simulate_ssp (SSP package)", "time": None, "rate": None,
                     "detail": f"missing: {ssp_why}", "samples": 0})
    elif samples["ssp-full"] and samples["ssp-short"]:
        t_full, t_short = statistics.median(samples["ssp-full"]), statistics.median(samples["ssp-short"])
        steps_full, steps_short = last["ssp-full"]["steps"], last["ssp-short"]["steps"]
        loop = (t_full - t_short) / (steps_full - steps_short) * n
        add("3 fmpy simulate_ssp (SSP package)", "ssp-full",
            f"loop only (3 s call - 0.3 s call); whole call {t_full:.3f} s for {steps_full} steps; Jacobi", t=loop)
    else:
        add("3 fmpy simulate_ssp (SSP package)", "ssp-full", errors.get("ssp-full") or errors.get("ssp-short", ""))
    add("4 libcosim (libcosimpy 0.0.6)", "libcosim",
        f"step({n}) after set-up and 100 warm-up steps; Jacobi; last-value observer")
    add("5 pure-Python cores, no FMI (run_reference)", "reference",
        "same loop, cores called directly, records 16 columns")
    if core:
        xs = (core["x_master"], core["x_floor"], core["x_reference"])
        if len(set(xs)) != 1:
            notes.append(f"WARNING: x(3 s) differs: master {xs[0]!r}, floor {xs[1]!r}, reference {xs[2]!r}")
        else:
            notes.append(f"check: master, floor loop and pure-Python cores end at the same x(3 s) = {xs[0]!r} m "
                         "(same sequence, bit for bit)")
    return rows


def bench_latency(models: Path, steps: int, controller: str = "python") -> dict:
    r = run_child("latency", models, "--steps", str(steps), "--controller", controller)
    out = {}
    for key in ("controller_ns", "plant_ns"):
        v = sorted(x / 1000.0 for x in r[key])
        out[key] = {"p50": percentile(v, 0.5), "p99": percentile(v, 0.99), "p99.9": percentile(v, 0.999),
                    "max": v[-1], "n": len(v), "over_budget": sum(1 for x in v if x > 1000.0)}
    return out


def bench_parallel(models: Path, points: list[dict], stop: float) -> dict:
    from tdpa.sweep import DaskExecutor, run_sweep

    out = {}
    tmp = Path(tempfile.mkdtemp(prefix="tdpa-bench-sweep-"))
    try:
        for n in (1, 2):
            with DaskExecutor(workers=n) as ex:
                # cold: the workers load the FMUs during the sweep
                cold = run_sweep(points, out=tmp / f"cold{n}.csv", scenario="fig6", models_dir=models,
                                 executor=ex, stop_time=stop, resume=False, progress=False)
                # warm: the same sweep again on the same workers (FMUs loaded, Masters cached)
                warm = run_sweep(points, out=tmp / f"warm{n}.csv", scenario="fig6", models_dir=models,
                                 executor=ex, stop_time=stop, resume=False, progress=False)
                for res in (cold, warm):
                    if res.failed or res.ran != len(points):
                        raise RuntimeError(f"sweep with {n} workers: {res.ran} runs, {res.failed} failed")
                out[n] = {"cold": cold.wall_s, "warm": warm.wall_s, "workers_used": len(warm.runs_per_worker)}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--child" in argv:
        return child_main(argv)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="shorter everything (a smoke check)")
    ap.add_argument("--models", type=Path, default=REPO / "models", help="folder of the FMUs (built if missing)")
    a = ap.parse_args(argv)
    quick = a.quick
    models = a.models.resolve()
    from tdpa.build import build_fmus

    build_fmus(models)
    rounds, reps = (2, 2) if quick else (6, 3)  # in-process reps per round; 1 per round for ssp/libcosim
    lat_steps = 20_000 if quick else 100_000
    mem_steps = 200_000 if quick else 3_600_000
    sweep_axes = ([0.02, 0.2], [0.001, 0.01, 0.1, 0.05]) if quick else \
        ([2e-4, 2e-3, 0.02, 0.2, 2, 20], [0.001, 0.002, 0.005, 0.01, 0.02, 0.05])
    sweep_stop = 1.0 if quick else STOP
    t_start = time.perf_counter()
    load = LoadMonitor()
    mode = "quick" if quick else "full"
    print(f"tdpa benchmarks ({mode} mode): fig6, {STOP:g} s at {STEP * 1e3:g} ms = {int(STOP / STEP)} steps; "
          f"medians over {rounds} rounds (a round: one process alternating rows 1, 1b, 2, 5 {reps} times each, "
          "then rows 3 and 4 once each, one process per run)", flush=True)
    for line in machine_info():
        print(line)
    print(flush=True)

    notes: list[str] = []
    rows_load = LoadMonitor()
    rows = bench_rows(models, rounds, reps, notes)
    notes.append("rows 1-5: " + rows_load.report().replace("of this benchmark", "of these rows"))
    floor = next(r for r in rows if r["label"].startswith("2 "))["time"]
    master_t = rows[0]["time"]
    w = max(len(r["label"]) for r in rows)
    print(f"{'':<{w}}  {'steps/s':>9}  {'s/run':>7}  {'x floor':>7}  {'x master':>8}  {'n':>3}  notes")
    for r in rows:
        if r["time"] is None:
            print(f"{r['label']:<{w}}  {'-':>9}  {'-':>7}  {'-':>7}  {'-':>8}  {'-':>3}  {r['detail']}")
            continue
        print(f"{r['label']:<{w}}  {_fmt_rate(r['rate']):>9}  {r['time']:>7.3f}  {r['time'] / floor:>7.2f}  "
              f"{r['time'] / master_t:>8.2f}  {r['samples']:>3}  {r['detail']}")
    print("('x floor' / 'x master': wall time relative to row 2 / row 1, lower is faster; n: samples)")
    for n in notes:
        print(n)
    print(flush=True)

    lat_load = LoadMonitor()
    lat = bench_latency(models, lat_steps)
    c, p = lat["controller_ns"], lat["plant_ns"]
    print(f"fmi2DoStep latency over {c['n']:,} closed-loop steps (fig6, budget at 1 kHz: 1000 us):")
    print(f"  {'':<22} {'p50':>8} {'p99':>8} {'p99.9':>8} {'max':>9}  steps over 1000 us")
    for name, s in (("controller FMU [us]", c), ("plant FMU [us] (info)", p)):
        print(f"  {name:<22} {s['p50']:>8.1f} {s['p99']:>8.1f} {s['p99.9']:>8.1f} {s['max']:>9.1f}  {s['over_budget']}")
    print("  " + lat_load.report().replace("of this benchmark", "of this measurement"))
    print(flush=True)

    native = bench_native(models, lat_steps, c, 3 if quick else 6, bench_latency)
    bench_native_loop(models, quick=quick)
    growth = report_memory(models, mem_steps)

    eps, taus = sweep_axes
    points = [{"controller.eps": e, "controller.tau": t} for e in eps for t in taus]
    par_load = LoadMonitor()
    par = bench_parallel(models, points, sweep_stop)
    speedup = par[1]["warm"] / par[2]["warm"]
    cold_speedup = par[1]["cold"] / par[2]["cold"]
    print(f"parallel sweep: {len(points)} fig6 runs of {sweep_stop:g} s (eps x tau) on local Dask worker processes, "
          f"wall time of run_sweep once the cluster is up:")
    print(f"  1 worker {par[1]['warm']:.2f} s, 2 workers {par[2]['warm']:.2f} s: speed-up {speedup:.2f}x "
          f"(parallel efficiency {speedup / 2 * 100:.0f} %)")
    print(f"  first sweep on fresh workers (FMU loading included): 1 worker {par[1]['cold']:.2f} s, 2 workers "
          f"{par[2]['cold']:.2f} s: {cold_speedup:.2f}x")
    print("  " + par_load.report().replace("of this benchmark", "of this measurement"))
    print()

    def verdict(ok):
        return "met" if ok else "NOT met"

    ratio = master_t / floor
    peers = [r for r in rows if r["label"][0] in "34" and r["time"] is not None]
    print("targets (issue 6):")
    print(f"  master within 1.3x of the FMI call floor: {ratio:.2f}x -> {verdict(ratio <= 1.3)}")
    if peers:
        faster = all(master_t < r["time"] for r in peers)
        print("  master faster than the peers: " + ", ".join(
            f"{r['label'].split(' (')[0][2:]} {r['time'] / master_t:.1f}x slower" for r in peers)
            + f" -> {verdict(faster and len(peers) == 2)}" + ("" if len(peers) == 2 else " (a peer row is missing)"))
    print(f"  controller doStep p99.9 below 100 us: {c['p99.9']:.1f} us -> {verdict(c['p99.9'] < 100)}")
    if native.get("p99.9") is not None:
        ratio_n = c["p99.9"] / native["p99.9"]
        print(f"  native controller doStep p99.9 at least 5x below the pythonfmu one's (issue 9): "
              f"{native['p99.9']:.2f} us vs {c['p99.9']:.1f} us, {ratio_n:.0f}x -> {verdict(ratio_n >= 5)}")
    else:
        print(f"  native controller doStep p99.9 5x below the pythonfmu one's: not measured ({native.get('error')})")
    if growth is not None:
        print(f"  memory flat over the long run: peak RSS {growth:+.1f} MiB from the first to the last tenth -> "
              f"{verdict(abs(growth) < 20)}")
    print(f"  sweep on 2 workers at least 1.7x faster than on 1: {speedup:.2f}x -> {verdict(speedup >= 1.7)}")
    print(f"\n{load.report()}")
    print(f"total benchmark time {time.perf_counter() - t_start:.0f} s; command: python benchmarks/bench.py"
          + (" --quick" if quick else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
