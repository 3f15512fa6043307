"""One check in a process of its own, the probe process: a crash, a hang or an FMU's exit
handlers end that process, not the kit.

Probe processes fork from a server that has already imported the kit and fmpy and computed the
closed-loop recordings the checks share (the standard library's ``forkserver``): each costs a
fork instead of a Python start, those imports and those runs. The server never loads an FMU, so
every probe starts clean. Where
there is no fork (Windows), probes are spawned.

A probe redirects its stdout and stderr to a file in its job folder; what a check announces on
stderr (``kit-probe: ...`` lines) tells, after a crash or a hang, what it was doing.
"""
from __future__ import annotations

import importlib
import json
import multiprocessing
import os
import signal
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from .checks import FAIL, Result

# what every probe needs: imported once, in the server (tdpa.kit.preload also computes the
# closed-loop recordings the checks share)
PRELOAD = ("tdpa.kit.runner", "tdpa.kit.registry", "tdpa.kit.multiport", "tdpa.kit.preload", "fmpy.fmi2",
           "fmpy.fmi3", "numpy")

_context_lock = threading.Lock()
_context = None


def _probe_context():
    global _context
    with _context_lock:
        if _context is None:
            if "forkserver" in multiprocessing.get_all_start_methods():
                ctx = multiprocessing.get_context("forkserver")
                ctx.set_forkserver_preload(list(PRELOAD))
            else:
                ctx = multiprocessing.get_context("spawn")
            _context = ctx
        return _context


@dataclass
class Outcome:
    """How a probe ended."""

    result: dict | None  # what the check wrote (None: it wrote nothing)
    exitcode: int | None  # the process's exit status (negative: the signal), None after a timeout
    log: list[str]  # the lines the probe wrote to stdout and stderr
    elapsed_s: float


def _child(worker: str, job_file: str, result_file: str, log_file: str) -> None:
    fd = os.open(log_file, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    module, name = worker.split(":")
    getattr(importlib.import_module(module), name)(job_file, result_file)  # ends with os._exit


def run_probe(worker: str, job: dict, timeout_s: float) -> Outcome:
    """Run ``worker`` (``"module:function"``, called as ``function(job_file, result_file)``) on
    ``job`` in a probe process; kill it after ``timeout_s``."""
    with tempfile.TemporaryDirectory(prefix="tdpa_kit_") as tmp:
        job_file, result_file, log_file = (str(Path(tmp) / n) for n in ("job.json", "result.json", "log.txt"))
        Path(job_file).write_text(json.dumps(job))
        process = _probe_context().Process(target=_child, args=(worker, job_file, result_file, log_file))
        t0 = time.perf_counter()
        process.start()
        try:
            process.join(timeout_s)
        finally:  # a hang past the timeout, or the kit interrupted (Ctrl-C): the probe ends too
            timed_out = process.is_alive()
            if timed_out:
                process.kill()
                process.join()
        elapsed = time.perf_counter() - t0
        log = Path(log_file).read_text(errors="replace").splitlines() if Path(log_file).exists() else []
        result = json.loads(Path(result_file).read_text()) if Path(result_file).exists() else None
        exitcode = None if timed_out else process.exitcode
        process.close()
    return Outcome(result=result, exitcode=exitcode, log=log, elapsed_s=elapsed)


def _signal_name(code: int) -> str:
    try:
        return signal.Signals(-code).name
    except ValueError:
        return f"signal {-code}"


def check_in_probe(worker: str, job: dict, timeout_s: float) -> Result:
    """The :class:`tdpa.kit.checks.Result` of the check ``job["check"]`` run by ``worker`` in a
    probe process: what the check wrote, or a failure that says how the probe ended (no answer
    within ``timeout_s``, a crash and its signal, an exit without a result) and the last probe it
    announced."""
    check = job["check"]
    done = run_probe(worker, job, timeout_s)
    probes = [ln[len("kit-probe:"):].strip() for ln in done.log if ln.startswith("kit-probe:")]
    last = probes[-1] if probes else None
    if done.exitcode is None:
        return Result(check, FAIL, f"no answer within {timeout_s:g} s (last probe: {last or '?'})",
                      duration_s=done.elapsed_s)
    if done.result is not None:
        return Result(**{**done.result, "duration_s": done.elapsed_s})
    how = (f"crashed ({_signal_name(done.exitcode)})" if done.exitcode < 0
           else f"exited with status {done.exitcode} without a result")
    tail = [ln for ln in done.log if ln.strip() and not ln.startswith("kit-probe:")][-3:]
    return Result(check, FAIL, f"the probe process {how} during: {last or 'before the first probe'}",
                  details=tail, duration_s=done.elapsed_s)
