"""Benchmark of the 3-axis closed loop: prints one table, not a test.

    python benchmarks/bench_multiaxis.py            # 3 s runs, 7 repetitions each
    python benchmarks/bench_multiaxis.py --quick    # 1 s runs, 3 repetitions (all-native: 10 s)

Side by side in one process, alternating run by run so a slow phase of a shared machine hits
both alike: the one-axis loop (ExcaliburWall + PassivityController, fig6) and the 3-axis loop
(ExcaliburBlocks + PassivityController3, the corner hit with the summed PO and the reset)
through our master (:func:`tdpa.master.simulate_system`, Gauss-Seidel, recording one position
column), the same two loops with the native C controllers (PassivityControllerNative,
PassivityController3Native; the plants stay pythonfmu), both loops all native (the C controllers
with the C plants ExcaliburWallNative and ExcaliburBlocksNative: the master steps them in its C
kernel; 30 s runs, each master instantiated once before the timing; with the two native plants
alone for the breakdown), and both loops on the
pure-Python cores (no FMI). Each comparison has the same kind of FMU on both sides. Target: the
3-axis loop through the master at no less than half the one-axis loop's steps/s.
"""
from __future__ import annotations

import argparse
import functools
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--models", default=str(REPO / "models"), help="folder of the built FMUs (built if stale)")
    parser.add_argument("--quick", action="store_true", help="1 s runs, 3 repetitions")
    args = parser.parse_args(argv)

    from tdpa import multiaxis
    from tdpa.build import build_fmus, reference
    from tdpa.build.multiaxis import build_multiaxis_fmus
    from tdpa.experiments import closed_loop_system
    from tdpa.loop import ORDER
    from tdpa.master import FmuSpec, Master, System, simulate_system
    from tdpa.scenarios import get_scenario

    models = Path(args.models)
    build_fmus(models)
    native = build_multiaxis_fmus(models).get("ExcaliburBlocksNative") is not None
    stop, reps = (1.0, 3) if args.quick else (3.0, 7)
    native_stop = 10.0 if args.quick else 30.0  # the C kernel: longer runs for a steady rate
    steps = int(round(stop / 1e-3))
    one = get_scenario("fig6").start_values
    three = multiaxis.get_scenario("corner/summed-reset").start_values
    runs = {
        "one-axis loop, our master": lambda: simulate_system(
            closed_loop_system(models, one), stop_time=stop, order=list(ORDER), record=["plant.x"]),
        "3-axis loop, our master": lambda: simulate_system(
            multiaxis.system(models, three), stop_time=stop, order=list(multiaxis.ORDER), record=["plant.x_x"]),
        "one-axis loop, C controller": lambda: simulate_system(
            closed_loop_system(models, one, controller="native"), stop_time=stop, order=list(ORDER),
            record=["plant.x"]),
        "3-axis loop, C controller": lambda: simulate_system(
            multiaxis.system(models, three, controller="native"), stop_time=stop, order=list(multiaxis.ORDER),
            record=["plant.x_x"]),
        "one-axis loop, cores (no FMI)": lambda: reference.run_reference(one, stop_time=stop),
        "3-axis loop, cores (no FMI)": lambda: multiaxis.run_reference(three, stop_time=stop),
    }
    n_steps = dict.fromkeys(runs, steps)
    masters = []
    if native:  # all native: one master each, stepping in the C kernel
        all_native = {
            "one-axis loop, all native": (Master(closed_loop_system(models, one, controller="native", plant="native"),
                                                 stepping="kernel"), list(ORDER), ["plant.x"]),
            "3-axis loop, all native": (Master(multiaxis.system(models, three, controller="native", plant="native"),
                                               stepping="kernel"), list(multiaxis.ORDER), ["plant.x_x"]),
        }
        # the plants alone (f_cmd held at 0, the scenario's plant start values): the 3-axis plant is
        # three one-axis integrations by construction
        for name, (path, instance_values, column) in {
                "one-axis plant alone, native": (models / "ExcaliburWallNative.fmu", one, "x"),
                "3-axis plant alone, native": (models / "ExcaliburBlocksNative.fmu", three, "x_x")}.items():
            plant_values = {k.split(".", 1)[1]: v for k, v in instance_values.items() if k.startswith("plant.")}
            all_native[name] = (Master(System(fmus=[FmuSpec(path, "plant", plant_values)], connections=[]),
                                       stepping="kernel"), ["plant"], [f"plant.{column}"])
        for name, (master, order, record) in all_native.items():
            master.run(stop_time=0.2, order=order, record=record)  # warm-up (the kernel compiled, FMUs loaded)
            masters.append(master)
            runs[name] = functools.partial(master.run, stop_time=native_stop, order=order, record=record)
            n_steps[name] = int(round(native_stop / 1e-3))
    else:  # no C compiler: the pythonfmu and core rows only
        runs = {k: f for k, f in runs.items() if "C controller" not in k}
    times = {name: [] for name in runs}
    try:
        for _ in range(reps):
            for name, run in runs.items():
                t0 = time.perf_counter()
                run()
                times[name].append(time.perf_counter() - t0)
    finally:
        for master in masters:
            master.close()
    print(f"{'':<34}{'steps/s':>10}{'s/run':>9}   (median of {reps} runs of {steps} steps; all native: "
          f"{int(round(native_stop / 1e-3))})")
    rate = {}
    for name, ts in times.items():
        med = statistics.median(ts)
        rate[name] = n_steps[name] / med
        print(f"{name:<34}{rate[name]:>10,.0f}{med:>9.3f}")
    ratio = rate["3-axis loop, our master"] / rate["one-axis loop, our master"]
    core_ratio = rate["3-axis loop, cores (no FMI)"] / rate["one-axis loop, cores (no FMI)"]
    print(f"3-axis / one-axis through the master: {ratio:.2f} (cores alone: {core_ratio:.2f})")
    if native:
        c_ratio = rate["3-axis loop, C controller"] / rate["one-axis loop, C controller"]
        print(f"3-axis / one-axis with the C controllers: {c_ratio:.2f}")
    print(f"target: the 3-axis loop at no less than half the one-axis loop's steps/s: "
          f"{'met' if ratio >= 0.5 else 'NOT met'} with the pythonfmu FMUs")
    if native:
        n_ratio = rate["3-axis loop, all native"] / rate["one-axis loop, all native"]
        print(f"3-axis / one-axis all native (C kernel): {n_ratio:.2f} against the target 0.5: "
              f"{'met' if n_ratio >= 0.5 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
