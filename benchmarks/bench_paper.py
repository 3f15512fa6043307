"""The main job and the parameter maps on the native FMUs, timed against their targets:

    python benchmarks/bench_paper.py            # tdpa paper --native in a fresh folder, the maps
    python benchmarks/bench_paper.py --quick    # smaller maps

1. ``tdpa paper --native`` in an empty folder, wall time including the build (target: under
   15 s on 2 cores), and its tables compared byte for byte with a ``tdpa paper`` run on the
   pythonfmu FMUs (``--compare DIR``: an existing pythonfmu results folder; else it runs one);
2. the eps x tau and approach maps through :func:`tdpa.sweep.run_sweep` on local Dask workers:
   today's grids on the pythonfmu FMUs, then grids with 4x the points (each axis twice as fine)
   on the native FMUs (target: the 4x maps in no more time).

The 10^7-step flat-memory run: ``python benchmarks/bench_memory.py --steps 10000000 --native``.
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from bench import LoadMonitor  # noqa: E402


def paper(out: Path, *args: str) -> float:
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "tdpa.cli", "paper", "--out", str(out / "results"), *args],
                          cwd=out, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"tdpa paper {' '.join(args)} failed: {(done.stdout + done.stderr)[-500:]}")
    return dt


def doubled(values, log: bool = False) -> list[float]:
    """Twice as many points over the same span (geometric when ``log``), 12 significant digits."""
    import numpy as np

    n = 2 * len(values)
    lo, hi = values[0], values[-1]
    if lo == hi:
        hi = lo * 1.5 if lo else 1e-3
    grid = np.geomspace(lo, hi, n) if log else np.linspace(lo, hi, n)
    return [float(f"{x:.12g}") for x in grid]


def map_points(scale: int, quick: bool) -> tuple[list[dict], list[dict]]:
    from tdpa import paper_maps as pp
    from tdpa.scenarios import eps_of

    eps = list(pp.QUICK_EPS_FRACTIONS if quick else pp.EPS_MAP_FRACTIONS)
    tau = list(pp.QUICK_TAU_S if quick else pp.TAU_MAP_S)
    v = list(pp.QUICK_V_MPS if quick else pp.APPROACH_V_MPS)
    gap = list(pp.QUICK_GAP_M if quick else pp.APPROACH_GAP_M)
    if scale == 4:
        eps, tau, v, gap = doubled(eps, log=True), doubled(tau, log=True), doubled(v), doubled(gap)
    eps_tau = [{"controller.eps": eps_of(e), "controller.tau": t} for e in eps for t in tau]
    approach = [{"scenario": s, "plant.v_approach": x, "plant.gap": g}
                for s in ("fig5", "fig6") for x in v for g in gap]
    return eps_tau, approach


def time_maps(models: Path, choice: str, scale: int, quick: bool, executor) -> tuple[float, int]:
    from tdpa.sweep import run_sweep

    eps_tau, approach = map_points(scale, quick)
    tmp = Path(tempfile.mkdtemp(prefix="tdpa-bench-maps-"))
    try:
        t0 = time.perf_counter()
        for points, scenario, name in ((eps_tau, "fig6", "eps"), (approach, "fig5", "app")):
            res = run_sweep(points, out=tmp / f"{name}.csv", scenario=scenario, models_dir=models, executor=executor,
                            resume=False, progress=False, controller=choice, plant=choice)
            if res.failed or res.ran != len(points):
                raise RuntimeError(f"{choice} maps: {res.ran} runs, {res.failed} failed")
        return time.perf_counter() - t0, len(eps_tau) + len(approach)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--models", type=Path, default=REPO / "models")
    ap.add_argument("--compare", type=Path, default=None, help="a pythonfmu tdpa paper results folder")
    ap.add_argument("--skip-paper", action="store_true")
    a = ap.parse_args(argv)
    load = LoadMonitor()
    from tdpa.build import build_fmus

    models = a.models.resolve()
    build_fmus(models)
    if not a.skip_paper:
        work = Path(tempfile.mkdtemp(prefix="tdpa-bench-paper-"))
        try:
            quick = ("--quick",) if a.quick else ()
            t_native = paper(work, "--native", *quick)
            print(f"tdpa paper --native{' --quick' if a.quick else ''} in an empty folder, build included: "
                  f"{t_native:.1f} s -> target under 15 s {'met' if t_native < 15 else 'NOT met'}")
            ref = a.compare
            if ref is None:
                (work / "py").mkdir()
                t_py = paper(work / "py", *quick)
                ref = work / "py" / "results"
                print(f"tdpa paper{' --quick' if a.quick else ''} (pythonfmu FMUs) in an empty folder: {t_py:.1f} s")
            from tdpa.results_compare import differing_tables

            differ = differing_tables(work / "results", ref)
            print(f"  tables identical to the pythonfmu run: {not differ}" + (f" (differ: {differ})" if differ else ""))
        finally:
            shutil.rmtree(work, ignore_errors=True)
    from tdpa.sweep import DaskExecutor

    with DaskExecutor(workers=2) as ex:
        time_maps(models, "native", 1, True, ex)  # warm the workers' FMU caches alike
        t1, n1 = time_maps(models, "python", 1, a.quick, ex)
        t4, n4 = time_maps(models, "native", 4, a.quick, ex)
    print(f"maps on 2 Dask workers: today's {n1} points on the pythonfmu FMUs {t1:.1f} s; {n4} points "
          f"({n4 / n1:.1f}x) on the native FMUs {t4:.1f} s -> target (4x the points in today's time) "
          f"{'met' if t4 <= t1 and n4 >= 4 * n1 else 'NOT met'}")
    print(load.report())
    return 0


if __name__ == "__main__":
    sys.exit(main())
