"""Benchmarks of the co-simulation: prints one table, not a test.

    python benchmarks/bench.py            # full mode (10 to 15 minutes on 2 cores; most of it the memory run)
    python benchmarks/bench.py --quick    # smoke check (about a minute)

Measured on the same FMUs (``--models``, default ``models/``; built if missing) and the fig6
scenario, 3 s at 1 ms (3000 communication steps), the median of several repetitions spread over
rounds (rows 1, 1b, 2 and 5 alternate run by run in one process per round; rows 3 and 4 run
once a round, one process each), so a slow phase of a shared machine hits every row alike:

1. our master (:class:`tdpa.master.Master`, Gauss-Seidel) recording every output of both FMUs;
2. the FMI call floor: a hand-written loop making only the calls one Gauss-Seidel step needs
   (``fmi2SetReal``, ``fmi2DoStep``, ``fmi2GetReal`` per FMU, the raw ctypes functions on
   pre-computed value-reference arrays, status checked), no recording;
3. ``fmpy.ssp.simulation.simulate_ssp`` on the SSP package (``tdpa.build.ssp.write_ssp``); fmpy has
   no set-up/loop split, so its loop rate is taken from the difference of a 3 s and a 0.3 s run;
4. libcosim via libcosimpy on the same FMUs (fixed-step, Jacobi in libcosim), ``step(3000)``
   timed after set-up;
5. the pure-Python cores called directly (``tdpa.build.reference.run_reference``), no FMI.

The peers run in fresh interpreters: fmpy's ``simulate_ssp`` and libcosim unload the FMU
libraries when done, which a pythonfmu FMU does not survive within one process. The lines
"other processes used ... CPU-s" tell whether the machine was shared while it measured.

Also: the controller FMU's ``fmi2DoStep`` latency over 100 000 closed-loop steps (p50, p99,
p99.9, max; the 1 kHz real-time budget is 1000 us), the memory (RSS) of a 1-hour simulated run
(3.6 million steps) streamed to a CSV file with ``keep_in_memory=False``, sampled by the parent
while the run progresses, and the parallel efficiency of a sweep on 2 Dask worker processes vs 1.

The native C controller, side by side with the pythonfmu one: its ``fmi2DoStep``
latency in the same closed loop (target: p99.9 at least 5x below the pythonfmu controller's),
the master's closed-loop steps/s with each controller and the same plant, and the native
controller alone in fmusim (``$FMUSIM`` or PATH; a C host in a clean environment).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from bench_children import MARK, REPO, STEP, STOP, bench_fmusim, child_main

# ----------------------------------------------------------------------------------------------
# parent
# ----------------------------------------------------------------------------------------------


class ChildFailed(RuntimeError):
    pass


def run_child(name: str, models: Path, *extra: str, timeout: float = 900, on_line=None) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", name, "--models", str(models), *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(REPO))
    if on_line is not None:
        on_line("started", proc)
    out_lines = []
    for line in proc.stdout:
        out_lines.append(line)
        if on_line is not None:
            on_line(line.strip(), proc)
    err = proc.stderr.read()
    rc = proc.wait(timeout=timeout)
    for line in out_lines:
        if line.startswith(MARK):
            return json.loads(line[len(MARK):])
    tail = (err or "".join(out_lines)).strip().splitlines()[-5:]
    raise ChildFailed(f"{name}: exit status {rc}: " + " | ".join(tail))


def machine_info() -> list[str]:
    cpu = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (ValueError, OSError):
        mem = float("nan")
    from importlib.metadata import PackageNotFoundError, version

    pk = []
    for name in ("fmpy", "pythonfmu", "numpy", "dask", "distributed", "libcosimpy", "psutil"):
        try:
            pk.append(f"{name} {version(name)}")
        except PackageNotFoundError:
            pk.append(f"{name} (not installed)")
    return [f"machine: {cpu}, {os.cpu_count()} cores, {mem:.0f} GiB RAM, {platform.platform()}",
            f"python {platform.python_version()} ({platform.python_implementation()}); " + ", ".join(pk)]


def _fmt_rate(x: float | None) -> str:
    return "-" if x is None else f"{x:,.0f}"


def bench_rows(models: Path, rounds: int, reps: int, notes: list[str]) -> list[dict]:
    """The five rows (and 1b). ``rounds`` rounds, each a fresh process running rows 1, 1b, 2 and
    5 alternately ``reps`` times, then one simulate_ssp pair and one libcosim process: a slow
    phase of a shared machine spreads over all rows instead of hitting one."""
    n = int(round(STOP / STEP))
    try:
        from tdpa.build import ssp as ssp_mod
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


def percentile(sorted_vals, q):
    if not sorted_vals:
        return float("nan")
    k = (len(sorted_vals) - 1) * q
    lo, hi = int(k), min(int(k) + 1, len(sorted_vals) - 1)
    return sorted_vals[lo] + (sorted_vals[hi] - sorted_vals[lo]) * (k - lo)


def bench_latency(models: Path, steps: int, controller: str = "python") -> dict:
    r = run_child("latency", models, "--steps", str(steps), "--controller", controller)
    out = {}
    for key in ("controller_ns", "plant_ns"):
        v = sorted(x / 1000.0 for x in r[key])
        out[key] = {"p50": percentile(v, 0.5), "p99": percentile(v, 0.99), "p99.9": percentile(v, 0.999),
                    "max": v[-1], "n": len(v), "over_budget": sum(1 for x in v if x > 1000.0)}
    return out


def bench_native(models: Path, steps: int, python_latency: dict, reps: int) -> dict:
    """The native controller's fmi2DoStep latency (same closed loop as the pythonfmu
    controller's above), closed-loop steps/s with each controller, the native one alone in fmusim.
    Prints them; returns the native latency figures (or an error)."""
    if not (models / "PassivityControllerNative.fmu").exists():
        print("native controller: not measured: PassivityControllerNative.fmu not built "
              "(no C compiler?)\n")
        return {"error": "not built"}
    load = LoadMonitor()
    n = bench_latency(models, steps, "native")["controller_ns"]
    py = python_latency
    print(f"native C controller vs pythonfmu controller, fmi2DoStep through fmpy over {n['n']:,} "
          "closed-loop steps:")
    print(f"  {'':<30} {'p50':>8} {'p99':>8} {'p99.9':>8} {'max':>9}")
    rows = [("pythonfmu controller [us]", py), ("native controller [us]", n)]
    if (models / "PassivityControllerFMI3.fmu").exists():  # fmi3DoStep, the same loop (FMI 3 types)
        rows.append(("native FMI 3 controller [us]", bench_latency(models, steps, "fmi3")["controller_ns"]))
    for name, s in rows:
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
        for c in loop["times"]:
            t = statistics.median(loop["times"][c])
            print(f"  controller {c:<7} {steps_run / t:>10,.0f} steps/s  ({t:.3f} s/run)")
        same = len(set(loop["x_end"].values())) == 1
        print(f"  check: all end at the same x(3 s): {same} ({loop['x_end']['native']!r} m)")
    for name, label in (("PassivityControllerNative", "native controller"),
                        ("PassivityControllerFMI3", "native FMI 3 controller")):
        fs = bench_fmusim(models, reps=3, name=name)
        if "error" in fs:
            print(f"{label} alone in fmusim: missing: {fs['error']}")
        else:
            print(f"{label} alone in fmusim (clean environment, CSV row every 1 ms step): "
                  f"{fs['rate']:,.0f} steps/s (30 s run {fs['t_long']:.2f} s minus 0.3 s run "
                  f"{fs['t_short']:.2f} s, median of {fs['n']})")
    print("  " + load.report().replace("of this benchmark", "of these rows"))
    print(flush=True)
    return n


def bench_memory(models: Path, steps: int) -> dict:
    import psutil

    tmp = Path(tempfile.mkdtemp(prefix="tdpa-bench-mem-"))
    out_csv = tmp / "one_hour.csv"
    samples: list[tuple[float, int, int]] = []  # (time, rss, file bytes)
    state = {"proc": None, "running": False}
    stop = threading.Event()

    def on_line(line, proc):
        if line == "started":
            state["proc"] = proc
        elif line == "MEMORY-RUN-START":
            state["running"] = True

    def sampler():
        while not stop.is_set():
            proc = state["proc"]
            if proc is not None and state["running"]:
                try:
                    rss = psutil.Process(proc.pid).memory_info().rss
                    size = out_csv.stat().st_size if out_csv.exists() else 0
                    samples.append((time.perf_counter(), rss, size))
                except (psutil.Error, OSError):
                    pass
            stop.wait(0.25)

    th = threading.Thread(target=sampler, daemon=True)
    th.start()
    try:
        r = run_child("memory", models, "--steps", str(steps), "--out", str(out_csv), timeout=3600,
                      on_line=on_line)
    finally:
        stop.set()
        th.join()
        shutil.rmtree(tmp, ignore_errors=True)
    # RSS oscillates with the chunk cycle (a chunk is formatted, written, dropped): compare the
    # lowest and highest RSS within each tenth of the run (by time; the step rate is constant)
    windows = {}
    if samples:
        t_a, t_b = samples[0][0], samples[-1][0]
        span = max(t_b - t_a, 1e-9)
        for lo in range(10):
            ws = [s[1] for s in samples if lo <= min(int(10 * (s[0] - t_a) / span), 9) < lo + 1]
            windows[lo] = (min(ws), max(ws)) if ws else None
    r["windows"] = windows
    r["chunks"] = -(-steps // 65536)
    r["samples"] = len(samples)
    r["sampled_max"] = max((s[1] for s in samples), default=None)
    return r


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


class LoadMonitor:
    """CPU time used by processes outside this benchmark while it runs (the machine may be
    shared): system-wide busy CPU time minus this process's and its children's."""

    def __init__(self):
        import resource

        import psutil

        self._psutil, self._resource = psutil, resource
        self.t0 = time.perf_counter()
        self.busy0 = self._busy()
        self.own0 = self._own()

    def _busy(self):
        c = self._psutil.cpu_times()
        return sum(v for k, v in c._asdict().items() if k not in ("idle", "iowait", "guest", "guest_nice"))

    def _own(self):
        r = self._resource
        return sum(u.ru_utime + u.ru_stime for u in (r.getrusage(r.RUSAGE_SELF), r.getrusage(r.RUSAGE_CHILDREN)))

    def report(self) -> str:
        dt = time.perf_counter() - self.t0
        other = max(0.0, (self._busy() - self.busy0) - (self._own() - self.own0))
        return (f"other processes used {other:.0f} CPU-s during the {dt:.0f} s of this benchmark "
                f"({other / dt:.2f} cores on average; {os.cpu_count()} cores in all)")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--child" in argv:
        return child_main(argv)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="shorter everything (a smoke check)")
    ap.add_argument("--models", type=Path, default=REPO / "models", help="folder of the FMUs (built if missing)")
    ap.add_argument("--controllers", action="store_true",
                    help="only the controller rows: doStep latency of the pythonfmu, FMI 2 and FMI 3 native "
                         "controllers side by side, the closed loop with each, fmusim")
    a = ap.parse_args(argv)
    quick = a.quick
    models = a.models.resolve()
    from tdpa.build import build_fmus

    build_fmus(models)
    rounds, reps = (2, 2) if quick else (6, 3)  # in-process reps per round; 1 per round for ssp/libcosim
    lat_steps = 20_000 if quick else 100_000
    if a.controllers:
        for line in machine_info():
            print(line)
        bench_native(models, lat_steps, bench_latency(models, lat_steps)["controller_ns"], reps=3 if quick else 6)
        print(f"command: python benchmarks/bench.py --controllers{' --quick' if quick else ''}")
        return 0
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
    sections: dict[str, float] = {}  # wall time of each part, printed at the end
    t_part = time.perf_counter()
    rows = bench_rows(models, rounds, reps, notes)
    sections["rows 1-5"], t_part = time.perf_counter() - t_part, time.perf_counter()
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
    sections["doStep latency"], t_part = time.perf_counter() - t_part, time.perf_counter()
    c, p = lat["controller_ns"], lat["plant_ns"]
    print(f"fmi2DoStep latency over {c['n']:,} closed-loop steps (fig6, budget at 1 kHz: 1000 us):")
    print(f"  {'':<22} {'p50':>8} {'p99':>8} {'p99.9':>8} {'max':>9}  steps over 1000 us")
    for name, s in (("controller FMU [us]", c), ("plant FMU [us] (info)", p)):
        print(f"  {name:<22} {s['p50']:>8.1f} {s['p99']:>8.1f} {s['p99.9']:>8.1f} {s['max']:>9.1f}  {s['over_budget']}")
    print("  " + lat_load.report().replace("of this benchmark", "of this measurement"))
    print(flush=True)

    native = bench_native(models, lat_steps, c, reps=3 if quick else 6)
    from bench_loop import bench_native_loop  # the all-native loop: its rows and targets

    sections["native controller"], t_part = time.perf_counter() - t_part, time.perf_counter()
    bench_native_loop(models, quick=quick)
    sections["all-native loop"], t_part = time.perf_counter() - t_part, time.perf_counter()

    mem = bench_memory(models, mem_steps)
    sections["memory run"], t_part = time.perf_counter() - t_part, time.perf_counter()

    def mib(b):
        return "-" if b is None else f"{b / 2**20:.1f}"

    hours = mem_steps * STEP / 3600
    print(f"memory of a {mem_steps * STEP:,.0f} s simulated run ({mem_steps:,} steps, {hours:.2f} h) streamed to "
          f"CSV (keep_in_memory=False, {mem['columns']} columns, {mem['bytes'] / 2**20:,.0f} MiB written, "
          f"{mem['time']:.0f} s, {mem_steps / mem['time']:,.0f} steps/s):")
    win = mem["windows"]
    parts = []
    for lo in range(10):
        w_ = win.get(lo)
        parts.append(f"{lo * 10 + 10} %: {mib(w_[0])}..{mib(w_[1])}" if w_ else f"{lo * 10 + 10} %: -")
    print("  RSS [MiB] min..max in each tenth of the run: " + "; ".join(parts))
    print(f"  ({mem['samples']} samples every 0.25 s over {mem['chunks']} chunks of 65,536 rows; the swing is "
          "a chunk being formatted and written)")
    print(f"  RSS [MiB] before the run (FMUs loaded) {mib(mem['rss_before'])}, after it {mib(mem['rss_after'])}, "
          f"peak (ru_maxrss) {mib(mem['maxrss'])}")
    growth = None
    first = next((win[i] for i in range(10) if win.get(i)), None)
    last = next((win[i] for i in range(9, -1, -1) if win.get(i)), None)
    if first and last and first is not last and mem["chunks"] >= 20:
        growth = (last[1] - first[1]) / 2**20
        print(f"  growth of the per-tenth peak from the first to the last tenth: {growth:+.1f} MiB")
    elif mem["chunks"] < 20:
        print("  (too few chunks in this mode to judge flatness; the full mode writes 55)")
    print(flush=True)

    eps, taus = sweep_axes
    points = [{"controller.eps": e, "controller.tau": t} for e in eps for t in taus]
    par_load = LoadMonitor()
    par = bench_parallel(models, points, sweep_stop)
    sections["parallel sweep"] = time.perf_counter() - t_part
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
    print("targets:")
    print(f"  master within 1.3x of the FMI call floor: {ratio:.2f}x -> {verdict(ratio <= 1.3)}")
    if peers:
        faster = all(master_t < r["time"] for r in peers)
        print("  master faster than the peers: " + ", ".join(
            f"{r['label'].split(' (')[0][2:]} {r['time'] / master_t:.1f}x slower" for r in peers)
            + f" -> {verdict(faster and len(peers) == 2)}" + ("" if len(peers) == 2 else " (a peer row is missing)"))
    print(f"  controller doStep p99.9 below 100 us: {c['p99.9']:.1f} us -> {verdict(c['p99.9'] < 100)}")
    if native.get("p99.9") is not None:
        ratio_n = c["p99.9"] / native["p99.9"]
        print(f"  native controller doStep p99.9 at least 5x below the pythonfmu one's: "
              f"{native['p99.9']:.2f} us vs {c['p99.9']:.1f} us, {ratio_n:.0f}x -> {verdict(ratio_n >= 5)}")
    else:
        print(f"  native controller doStep p99.9 5x below the pythonfmu one's: not measured ({native.get('error')})")
    if growth is not None:
        print(f"  memory flat over the long run: peak RSS {growth:+.1f} MiB from the first to the last tenth -> "
              f"{verdict(abs(growth) < 20)}")
    print(f"  sweep on 2 workers at least 1.7x faster than on 1: {speedup:.2f}x -> {verdict(speedup >= 1.7)}")
    print(f"\n{load.report()}")
    print("wall time of each part: " + ", ".join(f"{k} {v:.0f} s" for k, v in sections.items()))
    print(f"total benchmark time {time.perf_counter() - t_start:.0f} s; command: python benchmarks/bench.py"
          + (" --quick" if quick else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
