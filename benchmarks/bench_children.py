"""The measured side of benchmarks/bench.py: each function runs in a fresh interpreter
(``python benchmarks/bench.py --child NAME ...``) and returns its figures as JSON on stdout."""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

STEP = 1e-3
STOP = 3.0
MARK = "BENCH-RESULT "


# ----------------------------------------------------------------------------------------------
# child-side measurements (each runs in a fresh interpreter: python bench.py --child NAME ...)
# ----------------------------------------------------------------------------------------------


def _fig6_values() -> dict:
    from tdpa.scenarios import get_scenario

    return dict(get_scenario("fig6").start_values)


def child_master(models: Path, reps: int, record: list | None = None) -> dict:
    from tdpa.experiments import closed_loop_system
    from tdpa.loop import ORDER
    from tdpa.master import Master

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
        from tdpa.loop import fmu_files
        from tdpa.master.run import _extracted_fmu

        self.ctypes = ctypes
        self.fmus, self.vars = {}, {}
        files = fmu_files(controller)
        for inst in ("plant", "controller"):
            path = str(models / files[inst])
            md = read_model_description(path)
            slave = FMU2Slave
            if md.fmiVersion == "3.0":  # the FMI 3 controller, through the master's adapter
                from tdpa.master.fmi3 import Fmi3Slave, as_fmi2_types

                as_fmi2_types(md)
                slave = Fmi3Slave
            self.vars[inst] = {v.name: v for v in md.modelVariables}
            fmu = slave(guid=md.guid, unzipDirectory=_extracted_fmu(os.path.abspath(path)),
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
        from tdpa.master.loops import fmi_function

        self.cp, self.cc = p.component, c.component
        calls = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")
        self.p_set, self.p_step, self.p_get = (fmi_function(p, n) for n in calls)
        self.c_set, self.c_step, self.c_get = (fmi_function(c, n) for n in calls)
        self.c_step_extra = ()  # FMI 3: fmi3DoStep itself, with its out-arguments
        if hasattr(c, "raw_do_step"):
            self.c_step, self.c_step_extra = c.raw_do_step()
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
        pb, cb, extra = self.p_buf, self.c_buf, self.c_step_extra
        for k in range(n):
            t = k * h
            if p_set(cp, p_in, 1, cb) > 1 or p_step(cp, t, h, 1) > 1 or p_get(cp, p_out, 3, pb) > 1 \
                    or c_set(cc, c_in, 3, pb) > 1 or c_step(cc, t, h, 1, *extra) > 1 or c_get(cc, c_out, 1, cb) > 1:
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
        pb, cb, extra = self.p_buf, self.c_buf, self.c_step_extra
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
            sc = c_step(cc, t, h, 1, *extra)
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
    from tdpa.build.reference import run_reference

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
    from tdpa.build.reference import run_reference
    from tdpa.experiments import closed_loop_system
    from tdpa.loop import ORDER
    from tdpa.master import Master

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
    from tdpa.build.ssp import fmpy_parameter_set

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
    from tdpa.loop import CONNECTIONS, FMU_FILES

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


def child_memory(models: Path, steps: int, out_csv: Path) -> dict:
    import resource

    import psutil
    from tdpa.experiments import closed_loop_system
    from tdpa.loop import ORDER
    from tdpa.master import Master

    proc = psutil.Process()
    with Master(closed_loop_system(models)) as master:
        master.setup()
        rss_before = proc.memory_info().rss
        print("MEMORY-RUN-START", flush=True)
        t0 = time.perf_counter()
        master.run(stop_time=steps * STEP, step_size=STEP, order=list(ORDER), start_values=_fig6_values(),
                   output_file=out_csv, keep_in_memory=False)
        dt = time.perf_counter() - t0
        rss_after = proc.memory_info().rss
        columns = len(master.default_record())
    return {"rss_before": rss_before, "rss_after": rss_after,
            "maxrss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024, "time": dt,
            "steps": steps, "bytes": out_csv.stat().st_size, "columns": columns}


def child_controllers(models: Path, reps: int) -> dict:
    """Closed-loop steps/s of the master with each controller FMU and the same plant, alternating
    run by run in one process (the pythonfmu and the native controller load side by side)."""
    from tdpa.experiments import closed_loop_system
    from tdpa.loop import ORDER
    from tdpa.master import Master

    sv = _fig6_values()
    controllers = ("python", "native", "fmi3") if (models / "PassivityControllerFMI3.fmu").exists() else \
        ("python", "native")
    masters = {c: Master(closed_loop_system(models, controller=c)) for c in controllers}
    times = {c: [] for c in masters}
    x_end = {}
    for m in masters.values():
        m.setup()
        m.run(stop_time=0.2, order=list(ORDER), start_values=sv)  # warm-up
    for _ in range(reps):
        for c, m in masters.items():
            t0 = time.perf_counter()
            res = m.run(stop_time=STOP, step_size=STEP, order=list(ORDER), start_values=sv, record=["plant.x"])
            times[c].append(time.perf_counter() - t0)
            x_end[c] = float(res["plant.x"][-1])
    for m in masters.values():
        m.close()
    return {"times": times, "steps": int(round(STOP / STEP)), "x_end": x_end}


def bench_fmusim(models: Path, reps: int, name: str = "PassivityControllerNative") -> dict:
    """The native controller ``name`` alone in fmusim (a C host, clean environment): wall time of a
    30 s and a 0.3 s run at 1 ms (CSV output every step); the loop rate is from their difference."""
    fmusim = os.environ.get("FMUSIM") or shutil.which("fmusim")
    if not fmusim:
        return {"error": "fmusim not found (set FMUSIM or put ../shared/tools/fmi-hosts/bin on PATH)"}
    fmu = models / f"{name}.fmu"
    if not fmu.exists():
        return {"error": f"{fmu} not built (no C compiler?)"}
    env = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/tmp")}
    tmp = Path(tempfile.mkdtemp(prefix="tdpa-bench-fmusim-"))
    out = {"long": [], "short": []}
    try:
        for _ in range(reps):
            for key, stop in (("long", 30.0), ("short", 0.3)):
                cmd = [fmusim, "--interface-type", "cs", "--output-interval", str(STEP), "--stop-time", str(stop),
                       "--log-level", "error", "--start-value", "reset_enabled", "true",
                       "--output-file", str(tmp / "out.csv"), str(fmu)]
                t0 = time.perf_counter()
                done = subprocess.run(cmd, env=env, capture_output=True, text=True)
                out[key].append(time.perf_counter() - t0)
                if done.returncode != 0:
                    return {"error": f"fmusim failed: {(done.stdout + done.stderr).strip()[-200:]}"}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    t_long, t_short = statistics.median(out["long"]), statistics.median(out["short"])
    steps = int(round(30.0 / STEP)) - int(round(0.3 / STEP))
    return {"rate": steps / (t_long - t_short), "t_long": t_long, "t_short": t_short, "n": reps}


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
    elif a.child == "memory":
        r = child_memory(a.models, a.steps, a.out)
    else:
        raise SystemExit(f"unknown child {a.child}")
    sys.stdout.write(MARK + json.dumps(r) + "\n")
    sys.stdout.flush()
    os._exit(0)  # skip interpreter teardown (peers may have unloaded FMU libraries)
