"""Where a sweep's runs execute: in this process, or on Dask workers.

* :class:`SerialExecutor` runs every job here, one after the other (``--workers 0``). A Ctrl-C
  while a point runs does not reach the FMUs (it would land in the plant's ``doStep`` and turn
  into a failed run): it is held until the point ends, the point is dropped (never recorded)
  and the sweep stops as a Dask one does. A second Ctrl-C interrupts at once.
* :class:`DaskExecutor` runs jobs on a ``dask.distributed.LocalCluster`` of worker processes
  (one thread each) or an existing cluster by scheduler address.

Each worker process (each worker thread, with several threads) keeps one :class:`Master` per FMU
set in a cache: the FMUs are extracted and instantiated once per worker and reused by every run
there. ``Master.run(start_values=...)`` resets the instances (pythonfmu's ``fmi2Reset`` re-runs
the model's ``__init__``, restoring its defaults) and applies the scenario's and the point's
start values on every run, so no parameter leaks from one run into the next. For an external
cluster the FMU files are shipped to the workers (scattered once, written to a temporary folder
per worker process), so the workers need the project installed but not the client's files.
The loop itself (its FMUs, connections and order) comes from :func:`tdpa.experiments.loop_system`.
"""
from __future__ import annotations

import atexit
import contextlib
import hashlib
import logging
import os
import shutil
import signal
import socket
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

from tdpa.experiments import loop_system, run_on
from tdpa.loop import METRIC_INPUTS
from tdpa.master import CoSimulationError, Master, SystemDefinitionError
from tdpa.scenarios import Scenario
from tdpa.sweep.points import SweepDefinitionError

__all__ = ["Job", "run_job", "fmu_set", "SerialExecutor", "DaskExecutor", "make_executor",
           "dask_available"]

@dataclass(frozen=True)
class Job:
    """What a worker needs for one run (picklable).

    ``fmus``: ``((instance, path, digest), ...)`` in coupling order; ``digest`` identifies the
    file's content (the worker's cache key); with shipped FMUs the path is the client's and the
    worker uses the bytes shipped under ``digest`` instead.
    """

    index: int
    scenario: Scenario  # with the point's values applied
    fmus: tuple

    @property
    def start_values(self) -> dict:
        return self.scenario.start_values


def fmu_set(fmu_files: Mapping[str, Path | str]) -> tuple:
    """``((instance, absolute path, content digest), ...)`` of the loop's FMU files."""
    out = []
    for name, path in fmu_files.items():
        path = os.path.abspath(os.fspath(path))
        with open(path, "rb") as fh:
            digest = hashlib.sha256(fh.read()).hexdigest()
        out.append((name, path, digest))
    return tuple(out)


_LOCAL = threading.local()  # per worker thread: {fmu key: Master}
_SHIPPED_DIRS: dict[str, str] = {}  # digest -> folder holding the shipped FMU (per process)
_SHIPPED_LOCK = threading.Lock()


def _shipped_path(digest: str, filename: str, blob: bytes) -> str:
    with _SHIPPED_LOCK:
        folder = _SHIPPED_DIRS.get(digest)
        if folder is None or not os.path.isdir(folder):
            folder = tempfile.mkdtemp(prefix=f"tdpa-sweep-{digest[:12]}-")
            with open(os.path.join(folder, filename), "wb") as fh:
                fh.write(blob)
            _SHIPPED_DIRS[digest] = folder
        return os.path.join(folder, filename)


@atexit.register
def _remove_shipped() -> None:
    for folder in _SHIPPED_DIRS.values():
        shutil.rmtree(folder, ignore_errors=True)
    _SHIPPED_DIRS.clear()


def _cache_key(fmus: tuple) -> tuple:
    return tuple((inst, digest) for inst, _path, digest in fmus)


def _worker_master(fmus: tuple, blobs: Mapping[str, bytes] | None) -> tuple[Master, bool]:
    """The cached Master of this worker thread for the FMU set (created on first use)."""
    cache = getattr(_LOCAL, "masters", None)
    if cache is None:
        cache = _LOCAL.masters = {}
    master = cache.get(_cache_key(fmus))
    if master is not None and not master.closed:
        return master, False
    paths = {}
    for inst, path, digest in fmus:
        if blobs is not None:
            path = _shipped_path(digest, os.path.basename(path), blobs[digest])
        paths[inst] = path
    master = Master(loop_system(paths))
    master.setup()  # extract and instantiate now, once per worker
    cache[_cache_key(fmus)] = master
    return master, True


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def run_job(job: Job, blobs: Mapping[str, bytes] | None = None) -> dict:
    """Run one point on this worker's cached Master.

    Returns:
        ``{"index", "metrics", "error", "run_s", "worker", "fresh"}`` (``fresh``: the Master was
        created for this run). Simulation failures (a bad parameter value an FMU rejects, a
        failed FMI call) are returned as ``error``; anything else propagates.
    """
    t0 = time.perf_counter()
    master, fresh = _worker_master(job.fmus, blobs)
    out = {"index": job.index, "metrics": None, "error": None, "worker": _worker_name(), "fresh": fresh}
    try:
        out["metrics"] = run_on(master, job.scenario, record=METRIC_INPUTS).metrics.scalars()
    except (CoSimulationError, SystemDefinitionError) as e:
        out["error"] = f"{type(e).__name__}: {e}".replace("\n", " ")
    finally:
        if master.closed:  # a failed run closes the master: the next run creates a new one
            _LOCAL.masters.pop(_cache_key(job.fmus), None)
    out["run_s"] = time.perf_counter() - t0
    return out


class _HeldInterrupt:
    """While active (main thread only), a first SIGINT only sets ``pending``; a second one
    raises ``KeyboardInterrupt`` at once."""

    def __init__(self):
        self.pending = False
        self._previous = None

    def _handler(self, signum, frame):
        if self.pending:
            raise KeyboardInterrupt
        self.pending = True

    def __enter__(self):
        # only where Ctrl-C would interrupt (not in worker threads, nor where SIGINT is ignored)
        if threading.current_thread() is threading.main_thread() \
                and signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


class SerialExecutor:
    """Runs every job in this process, one after the other (``--workers 0``).

    Args:
        runner: ``runner(job, blobs) -> result`` (default :func:`run_job`).
    """

    kind = "serial"
    n_workers = 1

    def __init__(self, runner: Callable[[Job, Any], dict] | None = None):
        self._runner = runner or run_job

    def describe(self) -> str:
        return "serially in this process"

    def map_unordered(self, jobs: Sequence[Job], fmus: tuple) -> Iterator[dict]:
        """Yield each job's result; raise ``KeyboardInterrupt`` after a Ctrl-C, dropping the
        result of the point that was running (it may have been disturbed)."""
        for job in jobs:
            with _HeldInterrupt() as held:
                result = self._runner(job, None)
            if held.pending:
                raise KeyboardInterrupt
            yield result

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@contextlib.contextmanager
def _sigint_ignored():
    """Ignore SIGINT while worker processes are spawned, so a Ctrl-C (sent to the whole
    foreground process group) reaches only this process, which then stops the sweep cleanly.
    Spawned interpreters inherit the ignored disposition and keep it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class DaskExecutor:
    """Runs jobs on Dask.

    Args:
        workers: processes of a ``LocalCluster`` (one thread each) started and closed by this
            executor (None: one per core).
        scheduler: the address of an existing cluster (``tcp://HOST:8786``) instead.
        ship_fmus: send the FMU files to the workers (default: only for an external scheduler,
            whose workers may not see this machine's files).
        start_timeout: seconds to wait for the cluster.
    """

    kind = "dask"

    def __init__(self, workers: int | None = None, scheduler: str | None = None, *,
                 ship_fmus: bool | None = None, start_timeout: float = 60.0):
        from dask.distributed import Client, LocalCluster

        self._cluster = None
        self.scheduler = scheduler
        self.ship_fmus = (scheduler is not None) if ship_fmus is None else bool(ship_fmus)
        self._blob_futures: dict[tuple, Any] = {}
        if scheduler is not None:
            try:
                self.client = Client(scheduler, timeout=min(start_timeout, 20.0))
            except (OSError, TimeoutError, ValueError) as e:
                raise SweepDefinitionError(f"cannot connect to the Dask scheduler at {scheduler!r}: "
                                           f"{type(e).__name__}: {e}") from e
            info = self.client.scheduler_info(n_workers=-1)
            self.n_workers = max(1, len(info.get("workers", {})))
        else:
            n = workers if workers is not None else (os.cpu_count() or 1)
            if n < 1:
                raise ValueError("a Dask LocalCluster needs at least one worker (use SerialExecutor "
                                 "for --workers 0)")
            with _sigint_ignored():
                # loopback only; the scheduler's HTTP server (it runs even without a dashboard)
                # on a free port, so a cluster already on :8787 neither clashes nor warns
                self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                             host="127.0.0.1", dashboard_address="127.0.0.1:0",
                                             silence_logs=logging.ERROR)
            try:
                self.client = Client(self._cluster, timeout=start_timeout)
                self.client.wait_for_workers(n, timeout=start_timeout)
            except BaseException:
                self._cluster.close()
                raise
            self.n_workers = n

    def describe(self) -> str:
        if self.scheduler is not None:
            return f"on the Dask cluster at {self.scheduler} ({self.n_workers} workers)"
        return f"on {self.n_workers} local Dask worker process{'es' if self.n_workers != 1 else ''}"

    def _blobs(self, fmus: tuple):
        if not self.ship_fmus:
            return None
        key = tuple(d for _i, _p, d in fmus)
        fut = self._blob_futures.get(key)
        if fut is None:
            blobs = {}
            for _inst, path, digest in fmus:
                with open(path, "rb") as fh:
                    blobs[digest] = fh.read()
            fut = self.client.scatter([blobs], broadcast=True)[0]
            self._blob_futures[key] = fut
        return fut

    def map_unordered(self, jobs: Sequence[Job], fmus: tuple) -> Iterator[dict]:
        """Yield each job's result as it completes; pending jobs are cancelled on exit."""
        from dask.distributed import as_completed

        blobs = self._blobs(fmus)
        futures = [self.client.submit(run_job, job, blobs, pure=False,
                                      key=f"tdpa-sweep-run-{job.index}-{os.getpid()}-{time.monotonic_ns()}")
                   for job in jobs]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            pending = [f for f in futures if not f.done()]
            if pending:
                self.client.cancel(pending)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.client.close()
        if self._cluster is not None:
            with contextlib.suppress(Exception):
                self._cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def dask_available() -> bool:
    """True when ``dask.distributed`` imports."""
    try:
        import dask.distributed  # noqa: F401
    except Exception:
        return False
    return True


def make_executor(workers: int | None = None, scheduler: str | None = None) -> SerialExecutor | DaskExecutor:
    """``workers == 0``: :class:`SerialExecutor`; else a :class:`DaskExecutor` (local processes,
    or the cluster at ``scheduler``)."""
    if scheduler is None and workers == 0:
        return SerialExecutor()
    if not dask_available():
        raise SweepDefinitionError("dask[distributed] is not installed: pip install 'dask[distributed]' "
                                   "(or run serially with --workers 0)")
    return DaskExecutor(workers=workers, scheduler=scheduler)
