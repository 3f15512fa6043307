"""Benchmarks of the all-native closed loop (native plant + native controller): prints its rows
and the targets, met or missed. ``benchmarks/bench.py`` runs it after its own rows; alone:

    python benchmarks/bench_loop.py            # full mode
    python benchmarks/bench_loop.py --quick    # smoke check

The fig6 scenario, run for ``STOP`` seconds at 1 ms on ``ExcaliburWallNative.fmu`` and
``PassivityControllerNative.fmu``, side by side in rounds (every row once a round, so a slow
phase of a shared machine hits them alike), medians over the rounds:

N1. our master (:class:`tdpa.master.Master`, Gauss-Seidel) with its C stepping kernel,
    recording every output of both FMUs into memory;
N1b. the same with the Python loop (``stepping="python"``, the kernel's reference; info);
N2. the FMI call floor: ``benchmarks/c_floor.c``, a C program without Python that loads the two
    binaries and makes the master's FMI calls (its value buffers, get/set groups and order,
    written from the master's own layout), recording into memory; only its loop is timed;
N3. libcosim via libcosimpy on the same FMUs (fixed step; libcosim steps all slaves from the same
    inputs, i.e. Jacobi), ``step(n)`` timed after set-up and 100 warm-up steps;
N4. ``fmpy.ssp.simulation.simulate_ssp`` on ``HapticLoopNative.ssp``; its loop time is the
    difference of a full and a tenth-length call.

Targets: N1 within 1.5x of N2; N1 at least 3x faster than N3.
"""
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
HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from bench import ChildFailed, LoadMonitor  # noqa: E402

STEP = 1e-3
MARK = "BENCH-RESULT "
NATIVE = {"controller": "native", "plant": "native"}


def run_child(name: str, models: Path, *extra: str, timeout: float = 3600) -> dict:
    """This script's child ``name`` in a fresh interpreter; its result is the JSON after MARK."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", name, "--models", str(models), *extra]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=str(REPO))
    for line in done.stdout.splitlines():
        if line.startswith(MARK):
            return json.loads(line[len(MARK):])
    raise ChildFailed(f"{name}: exit status {done.returncode}: " + " | ".join(done.stderr.strip().splitlines()[-4:]))


def _fig6() -> dict:
    from tdpa.scenarios import get_scenario

    return dict(get_scenario("fig6").start_values)


def _master(models: Path, stepping: str):
    from tdpa.experiments import closed_loop_system
    from tdpa.master import Master

    return Master(closed_loop_system(models, **NATIVE), stepping=stepping)


def child_memory(models: Path, steps: int) -> dict:
    """A ``steps``-step fig6 run of the native loop streamed to CSV (``keep_in_memory=False``);
    a thread samples this process's RSS every 0.25 s meanwhile."""
    import threading

    import psutil
    from tdpa.loop import ORDER

    proc, samples, stop = psutil.Process(), [], threading.Event()

    def sample():
        while not stop.is_set():
            samples.append((time.perf_counter(), proc.memory_info().rss))
            stop.wait(0.25)

    out = Path(tempfile.mkdtemp(prefix="tdpa-bench-mem-")) / "run.csv"
    try:
        with _master(models, "auto") as master:
            master.run(stop_time=0.01, order=list(ORDER))
            th = threading.Thread(target=sample, daemon=True)
            t0 = time.perf_counter()
            th.start()
            master.run(stop_time=steps * STEP, step_size=STEP, order=list(ORDER), start_values=_fig6(),
                       output_file=out, keep_in_memory=False)
            dt = time.perf_counter() - t0
            stop.set()
            th.join()
        size = out.stat().st_size
    finally:
        shutil.rmtree(out.parent, ignore_errors=True)
    t_a, t_b = samples[0][0], samples[-1][0]
    tenths = [[r for t, r in samples if min(int(10 * (t - t_a) / max(t_b - t_a, 1e-9)), 9) == i] for i in range(10)]
    return {"time": dt, "steps": steps, "bytes": size, "samples": len(samples),
            "first_max": max(tenths[0]), "last_max": max(tenths[-1]), "max": max(r for _, r in samples)}


def child_master(models: Path, stop: float, reps: int) -> dict:
    """N1 and N1b alternating in one process."""
    from tdpa.loop import ORDER

    sv = _fig6()
    masters = {s: _master(models, s) for s in ("kernel", "python")}
    times = {s: [] for s in masters}
    x_end = {}
    for m in masters.values():
        m.run(stop_time=0.2, order=list(ORDER), start_values=sv)  # warm-up
    for _ in range(reps):
        for s, m in masters.items():
            t0 = time.perf_counter()
            res = m.run(stop_time=stop, step_size=STEP, order=list(ORDER), start_values=sv)
            times[s].append(time.perf_counter() - t0)
            x_end[s] = float(res["plant.x"][-1])
    cols = len(res.dtype.names) - 1
    for m in masters.values():
        m.close()
    return {"times": times, "x_end": x_end, "columns": cols}


def floor_plan(models: Path, stop: float, coupling: str = "gauss-seidel") -> str:
    """The C floor's plan: the master's layout of buffers, get/set groups and recorded columns
    (:func:`tdpa.master.loops._layout`) and its start values, for the native loop."""
    from tdpa.experiments import closed_loop_system
    from tdpa.loop import ORDER
    from tdpa.master.loops import _layout
    from tdpa.master.run import _extracted_fmu
    from tdpa.master.system import Definition

    definition = Definition(closed_loop_system(models, **NATIVE))
    plan = definition.plan(stop_time=stop, step_size=STEP, start_time=0.0, coupling=coupling, order=list(ORDER),
                           record=None, output_file=None, keep_in_memory=True, chunk_rows=1 << 16,
                           start_values=_fig6(), overrides={})
    layouts, placed, runs = _layout(plan.columns, definition.groups)
    lines = []
    for inst in definition.instances:
        folder = Path(_extracted_fmu(os.path.abspath(inst.path)))
        ident = inst.md.coSimulation.modelIdentifier
        lines.append(f"fmu {inst.name} {folder / 'binaries' / 'linux64' / (ident + '.so')} {inst.md.guid} "
                     f"{(folder / 'resources').as_uri()}")
    for (index, _name), (var, value) in plan.start_values.items():
        lines.append(f"start {index} {var.type[0]} {var.valueReference} {float(value)!r}")
    buffer_ids = {}
    for key, vrs in layouts.items():
        buffer_ids[key] = len(buffer_ids)
        lines.append(f"buffer {key[0]} {key[1][0]} {len(vrs)}")
    for key, vrs in layouts.items():
        lines.append(f"get {key[0]} {key[1][0]} {buffer_ids[key]} {len(vrs)} " + " ".join(map(str, vrs)))
    for si, ti, t, tgt_vrs, offset in placed:
        lines.append(f"set {ti} {t[0]} {buffer_ids[(si, t)]} {offset} {len(tgt_vrs)} " + " ".join(map(str, tgt_vrs)))
    for _j0, ncols, key, pos in runs:
        lines += [f"column {buffer_ids[key]} {pos + i}" for i in range(ncols)]
    lines.append("order " + " ".join(str(inst.index) for inst in plan.order))
    n0, nh, den = plan.grid._scaled
    lines.append(f"run {plan.grid.n_steps} {nh} {den} {coupling}")
    return "\n".join(lines) + "\n"


def build_floor(tmp: Path) -> Path:
    import fmpy

    exe = tmp / "c_floor"
    cc = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    include = str(Path(fmpy.__file__).parent / "c-code")
    subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-I", include, "-o", str(exe),
                    str(REPO / "benchmarks" / "c_floor.c"), "-ldl"], check=True, capture_output=True, text=True)
    return exe


def run_floor(exe: Path, plan_file: Path) -> dict:
    done = subprocess.run([str(exe), str(plan_file)], capture_output=True, text=True, timeout=600)
    if done.returncode != 0:
        raise ChildFailed(f"c_floor: {done.stderr.strip()[-300:]}")
    words = done.stdout.split()
    return {"time": float(words[1]), "steps": int(words[3]), "x_end": float(words[5])}


def child_libcosim(models: Path, stop: float) -> dict:
    from fmpy import read_model_description
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    from tdpa.loop import CONNECTIONS, fmu_files

    log_output_level(CosimLogLevel.ERROR)
    paths = {inst: str((models / f).resolve()) for inst, f in fmu_files(**NATIVE).items()}
    mds = {inst: {v.name: v for v in read_model_description(p).modelVariables} for inst, p in paths.items()}
    n = int(round(stop / STEP))
    ex = CosimExecution.from_step_size(step_size=int(round(STEP * 1e9)))
    idx = {inst: ex.add_local_slave(CosimLocalSlave(fmu_path=paths[inst], instance_name=inst))
           for inst in ("plant", "controller")}
    for conn in CONNECTIONS:
        (si, sv), (di, dv) = (s.strip().split(".") for s in conn.split("->"))
        ex.connect_real_variables(idx[si], mds[si][sv].valueReference, idx[di], mds[di][dv].valueReference)
    for key, value in _fig6().items():
        inst, var = key.split(".")
        v = mds[inst][var]
        {"Real": ex.real_initial_value, "Boolean": ex.boolean_initial_value,
         "Integer": ex.integer_initial_value}[v.type](idx[inst], v.valueReference,
                                                       {"Real": float, "Boolean": bool, "Integer": int}[v.type](value))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    if not ex.step(100):
        raise RuntimeError(f"libcosim step failed: {ex.status()}")
    t0 = time.perf_counter()
    ok = ex.step(n)
    dt = time.perf_counter() - t0
    if not ok:
        raise RuntimeError(f"libcosim step failed: {ex.status()}")
    return {"time": dt, "steps": n,
            "x_end": float(obs.last_real_values(idx["plant"], [mds["plant"]["x"].valueReference])[0])}


def child_ssp(models: Path, ssp: Path, stop: float) -> dict:
    from fmpy.ssp.simulation import simulate_ssp
    from tdpa.build.ssp import fmpy_parameter_set

    t0 = time.perf_counter()
    res = simulate_ssp(str(ssp), stop_time=stop, step_size=STEP, parameter_set=fmpy_parameter_set())
    return {"time": time.perf_counter() - t0, "steps": len(res) - 1}


def child_main(argv) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--child", required=True)
    ap.add_argument("--models", type=Path, required=True)
    ap.add_argument("--stop", type=float, required=True)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--ssp", type=Path)
    a = ap.parse_args(argv)
    if a.child == "master":
        r = child_master(a.models, a.stop, a.reps)
    elif a.child == "libcosim":
        r = child_libcosim(a.models, a.stop)
    elif a.child == "ssp":
        r = child_ssp(a.models, a.ssp, a.stop)
    elif a.child == "memory":
        r = child_memory(a.models, int(a.stop))
    else:
        raise SystemExit(f"unknown child {a.child}")
    sys.stdout.write(MARK + json.dumps(r) + "\n")
    sys.stdout.flush()
    os._exit(0)


def bench_native_loop(models: Path, *, quick: bool) -> dict:
    """Measure and print the rows and targets; returns the figures (or ``{"error": ...}``)."""
    from tdpa.build.ssp import write_ssp
    from tdpa.loop import fmu_files

    files = fmu_files(**NATIVE)
    missing = [f for f in files.values() if not (models / f).exists()]
    if missing:
        print(f"all-native loop: not measured: {', '.join(missing)} not built (no C compiler?)\n")
        return {"error": "not built"}
    stop = 10.0 if quick else 30.0
    rounds, reps = (2, 2) if quick else (5, 3)
    n = int(round(stop / STEP))
    load = LoadMonitor()
    tmp = Path(tempfile.mkdtemp(prefix="tdpa-bench-native-"))
    samples = {k: [] for k in ("kernel", "python", "floor", "libcosim", "ssp-full", "ssp-short")}
    errors, x_end, cols = {}, {}, None
    try:
        exe = build_floor(tmp)
        plan_file = tmp / "plan.txt"
        plan_file.write_text(floor_plan(models, stop))
        ssp = write_ssp(tmp / "HapticLoopNative.ssp", models_dir=models, fmu_files=files)
        for _ in range(rounds):
            for key, call in (
                    ("master", lambda: run_child("master", models, "--stop", str(stop), "--reps", str(reps))),
                    ("floor", lambda: run_floor(exe, plan_file)),
                    ("libcosim", lambda: run_child("libcosim", models, "--stop", str(stop))),
                    ("ssp-full", lambda: run_child("ssp", models, "--ssp", str(ssp), "--stop", str(stop / 10))),
                    ("ssp-short", lambda: run_child("ssp", models, "--ssp", str(ssp), "--stop", str(stop / 100)))):
                try:
                    r = call()
                except (ChildFailed, subprocess.SubprocessError, OSError) as e:
                    errors[key] = str(e)[:200]
                    continue
                if key == "master":
                    for s in ("kernel", "python"):
                        samples[s] += r["times"][s]
                        x_end[s] = r["x_end"][s]
                    cols = r["columns"]
                else:
                    samples[key].append(r["time"])
                    x_end[key] = r.get("x_end")
                    if key.startswith("ssp"):
                        x_end[key + "-steps"] = r["steps"]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    def med(key):
        return statistics.median(samples[key]) if samples[key] else None

    t = {k: med(k) for k in ("kernel", "python", "floor", "libcosim")}
    if samples["ssp-full"] and samples["ssp-short"]:
        steps_full, steps_short = x_end["ssp-full-steps"], x_end["ssp-short-steps"]
        t["ssp"] = (med("ssp-full") - med("ssp-short")) / (steps_full - steps_short) * n
    else:
        t["ssp"] = None
    labels = {"kernel": f"N1 our master, C kernel, recording {cols} outputs",
              "python": "N1b our master, Python loop (reference; info)",
              "floor": "N2 C floor (c_floor.c: same FMI calls, recording)",
              "libcosim": "N3 libcosim (libcosimpy), same FMUs",
              "ssp": "N4 fmpy simulate_ssp (HapticLoopNative.ssp)"}
    print(f"all-native loop (ExcaliburWallNative + PassivityControllerNative), fig6, {stop:g} s at 1 ms = {n:,} steps, "
          f"median of {rounds} rounds:")
    w = max(map(len, labels.values()))
    print(f"  {'':<{w}}  {'steps/s':>11}  {'us/step':>8}  {'x floor':>7}  {'x master':>8}")
    for key, label in labels.items():
        if t[key] is None:
            why = errors.get(key) or errors.get("ssp-full") or errors.get("ssp-short") or "?"
            print(f"  {label:<{w}}  {'-':>11}  missing: {why}")
            continue
        floor_x = f"{t[key] / t['floor']:.2f}" if t["floor"] else "-"
        master_x = f"{t[key] / t['kernel']:.2f}" if t["kernel"] else "-"
        print(f"  {label:<{w}}  {n / t[key]:>11,.0f}  {t[key] / n * 1e6:>8.2f}  {floor_x:>7}  {master_x:>8}")
    same = {k: x_end.get(k) for k in ("kernel", "python", "floor")}
    print(f"  check: master (kernel), master (Python loop) and the C floor end at the same x = "
          f"{len(set(same.values())) == 1} ({same})")
    print("  " + load.report().replace("of this benchmark", "of these rows"))
    targets = {}
    if t["kernel"] and t["floor"]:
        ratio = t["kernel"] / t["floor"]
        targets["floor"] = ratio
        print(f"  target: master within 1.5x of the C floor: {ratio:.2f}x -> {'met' if ratio <= 1.5 else 'NOT met'}")
    if t["kernel"] and t["libcosim"]:
        ratio = t["libcosim"] / t["kernel"]
        targets["libcosim"] = ratio
        print(f"  target: master at least 3x faster than libcosim: {ratio:.2f}x -> "
              f"{'met' if ratio >= 3 else 'NOT met'}")
    print(flush=True)
    return {"times": t, "steps": n, "targets": targets}


def bench_native_memory(models: Path, steps: int) -> dict:
    """Print the RSS of a ``steps``-step native-loop run streamed to CSV; target: growth under 50 MB."""
    r = run_child("memory", models, "--stop", str(steps))
    growth = r["last_max"] - r["first_max"]
    print(f"memory of a {steps:,}-step all-native fig6 run streamed to CSV (keep_in_memory=False, "
          f"{r['bytes'] / 2**20:,.0f} MiB written, {r['time']:.0f} s, {steps / r['time']:,.0f} steps/s):")
    print(f"  RSS peak in the first tenth {r['first_max'] / 2**20:.1f} MiB, in the last tenth "
          f"{r['last_max'] / 2**20:.1f} MiB, overall {r['max'] / 2**20:.1f} MiB ({r['samples']} samples)")
    print(f"  target: RSS growth under 50 MB over the run: {growth / 1e6:+.1f} MB -> "
          f"{'met' if growth < 50e6 else 'NOT met'}", flush=True)
    return {**r, "growth": growth}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--child" in argv:
        return child_main(argv)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs and fewer rounds")
    ap.add_argument("--models", type=Path, default=REPO / "models", help="folder of the FMUs (built if missing)")
    ap.add_argument("--memory-steps", type=int, default=0,
                    help="also the RSS of a run this long streamed to CSV (10000000: the 10^7-step target)")
    a = ap.parse_args(argv)
    from tdpa.build import build_fmus

    build_fmus(a.models)
    bench_native_loop(a.models.resolve(), quick=a.quick)
    if a.memory_steps:
        bench_native_memory(a.models.resolve(), a.memory_steps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
