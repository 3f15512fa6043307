"""The memory of a long run streamed to CSV (``keep_in_memory=False``): RSS sampled by the parent
while a fresh interpreter runs fig6 for ``--steps`` steps. ``benchmarks/bench.py`` runs it on the
pythonfmu loop; alone, on either loop:

    python benchmarks/bench_memory.py --steps 10000000 --native   # 10^7 steps, both FMUs native C

Target: RSS growth under 50 MB over the run (the per-tenth peak, first tenth to last).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from benchmarks.common import MARK, run_child  # noqa: E402

STEP = 1e-3


def child_memory(models: Path, steps: int, out_csv: Path, controller: str, plant: str) -> dict:
    import resource

    import psutil
    from tdpa.experiments import closed_loop_system
    from tdpa.master import Master
    from tdpa.scenarios import ORDER, get_scenario

    proc = psutil.Process()
    with Master(closed_loop_system(models, controller=controller, plant=plant)) as master:
        master.setup()
        rss_before = proc.memory_info().rss
        print("MEMORY-RUN-START", flush=True)
        t0 = time.perf_counter()
        master.run(stop_time=steps * STEP, step_size=STEP, order=list(ORDER),
                   start_values=dict(get_scenario("fig6").start_values), output_file=out_csv, keep_in_memory=False)
        dt = time.perf_counter() - t0
        rss_after = proc.memory_info().rss
        columns = len(master.default_record())
    return {"rss_before": rss_before, "rss_after": rss_after,
            "maxrss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024, "time": dt,
            "steps": steps, "bytes": out_csv.stat().st_size, "columns": columns}


def bench_memory(models: Path, steps: int, controller: str = "python", plant: str = "python") -> dict:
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
        r = run_child("memory", models, "--steps", str(steps), "--out", str(out_csv), "--controller", controller,
                      "--plant", plant, timeout=7200, on_line=on_line, script=Path(__file__).resolve())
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


def report_memory(models: Path, mem_steps: int, controller: str = "python", plant: str = "python") -> float | None:
    """Run :func:`bench_memory` and print it; returns the per-tenth peak's growth [MiB] (None
    when the run is too short to tell)."""
    mem = bench_memory(models, mem_steps, controller, plant)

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
    return growth


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", type=Path, default=REPO / "models")
    ap.add_argument("--steps", type=int, default=10_000_000)
    ap.add_argument("--native", action="store_true", help="both FMUs native C")
    ap.add_argument("--child")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--controller", default="python")
    ap.add_argument("--plant", default="python")
    a = ap.parse_args(argv)
    if a.child == "memory":
        r = child_memory(a.models, a.steps, a.out, a.controller, a.plant)
        sys.stdout.write(MARK + json.dumps(r) + "\n")
        sys.stdout.flush()
        os._exit(0)
    choice = "native" if a.native else "python"
    growth = report_memory(a.models.resolve(), a.steps, choice, choice)
    if growth is not None:
        print(f"target: RSS growth under 50 MB: {growth * 2**20 / 1e6:+.1f} MB -> "
              f"{'met' if abs(growth * 2**20) < 50e6 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
