"""The native C controller's rows of ``benchmarks/bench.py`` (run from there): its
``fmi2DoStep`` latency side by side with the pythonfmu controller's, the master's closed-loop
steps/s with each controller and the same plant, and the native controller alone in fmusim."""
from __future__ import annotations

import os
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from benchmarks.common import ChildFailed, LoadMonitor, run_child

STEP = 1e-3
STOP = 3.0


def _fig6_values() -> dict:
    from tdpa.scenarios import get_scenario

    return dict(get_scenario("fig6").start_values)


def child_controllers(models: Path, reps: int) -> dict:
    """Closed-loop steps/s of the master with each controller FMU and the same plant, alternating
    run by run in one process (the pythonfmu and the native controller load side by side)."""
    from tdpa.experiments import closed_loop_system
    from tdpa.master import Master
    from tdpa.scenarios import ORDER

    sv = _fig6_values()
    masters = {c: Master(closed_loop_system(models, controller=c)) for c in ("python", "native")}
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


def bench_fmusim(models: Path, reps: int) -> dict:
    """The native controller alone in fmusim (a C host, clean environment): wall time of a 30 s and
    a 0.3 s run at 1 ms (CSV output every step); the loop rate is from their difference."""
    fmusim = os.environ.get("FMUSIM") or shutil.which("fmusim")
    if not fmusim:
        return {"error": "fmusim not found (set FMUSIM or put ../shared/tools/fmi-hosts/bin on PATH)"}
    fmu = models / "PassivityControllerNative.fmu"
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


def bench_native(models: Path, steps: int, python_latency: dict, reps: int, bench_latency) -> dict:
    """Issue 9 rows: the native controller's fmi2DoStep latency (same closed loop as the pythonfmu
    controller's above), closed-loop steps/s with each controller, the native one alone in fmusim.
    Prints them; returns the native latency figures (or an error)."""
    if not (models / "PassivityControllerNative.fmu").exists():
        print("native controller (issue 9): not measured: PassivityControllerNative.fmu not built "
              "(no C compiler?)\n")
        return {"error": "not built"}
    load = LoadMonitor()
    n = bench_latency(models, steps, "native")["controller_ns"]
    py = python_latency
    print(f"native C controller vs pythonfmu controller, fmi2DoStep through fmpy over {n['n']:,} "
          "closed-loop steps:")
    print(f"  {'':<30} {'p50':>8} {'p99':>8} {'p99.9':>8} {'max':>9}")
    for name, s in (("pythonfmu controller [us]", py), ("native controller [us]", n)):
        print(f"  {name:<30} {s['p50']:>8.2f} {s['p99']:>8.2f} {s['p99.9']:>8.2f} {s['max']:>9.1f}")
    print(f"  ratio pythonfmu / native {'':<5} {py['p50'] / n['p50']:>7.0f}x {py['p99'] / n['p99']:>7.0f}x "
          f"{py['p99.9'] / n['p99.9']:>7.0f}x {py['max'] / n['max']:>8.0f}x")
    try:
        loop = run_child("controllers", models, "--reps", str(reps))
    except ChildFailed as e:
        print(f"  closed loop: missing: {e}")
    else:
        steps_run = loop["steps"]
        print(f"closed loop through our master (fig6, {steps_run} steps, same ExcaliburWall plant, recording "
              f"plant.x; median of {reps}):")
        for c in ("python", "native"):
            t = statistics.median(loop["times"][c])
            print(f"  controller {c:<7} {steps_run / t:>10,.0f} steps/s  ({t:.3f} s/run)")
        same = loop["x_end"]["python"] == loop["x_end"]["native"]
        print(f"  check: both end at the same x(3 s): {same} ({loop['x_end']['native']!r} m)")
    fs = bench_fmusim(models, reps=3)
    if "error" in fs:
        print(f"native controller alone in fmusim: missing: {fs['error']}")
    else:
        print(f"native controller alone in fmusim (clean environment, CSV row every 1 ms step): "
              f"{fs['rate']:,.0f} steps/s (30 s run {fs['t_long']:.2f} s minus 0.3 s run "
              f"{fs['t_short']:.2f} s, "
              f"median of {fs['n']})")
    print("  " + load.report().replace("of this benchmark", "of these rows"))
    print(flush=True)
    return n
