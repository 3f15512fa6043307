"""What the benchmark scripts share: fresh-interpreter children, the machine and its load."""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

BENCH = Path(__file__).resolve().with_name("bench.py")
REPO = BENCH.parents[1]
MARK = "BENCH-RESULT "


class ChildFailed(RuntimeError):
    pass


def run_child(name: str, models: Path, *extra: str, timeout: float = 900, on_line=None,
              script: Path = BENCH) -> dict:
    """Run ``script --child name --models models *extra`` in a fresh interpreter; its result is
    the JSON after :data:`MARK` on its output."""
    cmd = [sys.executable, str(script), "--child", name, "--models", str(models), *extra]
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


def percentile(sorted_vals, q):
    if not sorted_vals:
        return float("nan")
    k = (len(sorted_vals) - 1) * q
    lo, hi = int(k), min(int(k) + 1, len(sorted_vals) - 1)
    return sorted_vals[lo] + (sorted_vals[hi] - sorted_vals[lo]) * (k - lo)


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
