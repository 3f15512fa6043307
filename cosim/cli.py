"""The ``tdpa`` command line: build the FMUs, run the paper's experiments, run one scenario."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

EPILOG = """examples:
  tdpa build                          build models/PassivityController.fmu and models/ExcaliburWall.fmu
  tdpa paper                          the main job: all experiments, figures and the comparison table in results/
  tdpa paper --out /tmp/paper         the same into another folder
  tdpa list                           the named scenarios
  tdpa run fig6 --plot                one scenario, its metrics, CSV and four-panel figure
  tdpa run fig5 --set plant.k_wall=70e3 --set controller.pairing=1
  tdpa run fig4 --coupling jacobi --stop-time 5
"""


def _models_dir(args) -> Path:
    return Path(args.models)


def _ensure_built(models_dir: Path, force: bool = False) -> None:
    from .build import build_fmus

    built = build_fmus(models_dir, force=force)
    for name, path in built.items():
        print(f"  {name}: {path}")


def cmd_build(args) -> int:
    print(f"building FMUs into {args.models}/")
    _ensure_built(_models_dir(args), force=args.force)
    return 0


def cmd_list(args) -> int:
    from .scenarios import SCENARIOS

    width = max(len(n) for n in SCENARIOS)
    for name, sc in SCENARIOS.items():
        sets = " ".join(f"{k}={v}" for k, v in sc.start_values.items()) or "(defaults)"
        print(f"{name:<{width}}  {sc.description}\n{'':<{width}}  {sets}; {sc.stop_time_s:g} s")
    return 0


def cmd_paper(args) -> int:
    from .paper import run_paper

    t0 = time.perf_counter()
    _ensure_built(_models_dir(args))
    out = run_paper(out_dir=Path(args.out), models_dir=_models_dir(args), progress=lambda m: print("  " + m))
    print()
    print(out["markdown"])
    print(f"wrote {len(out['paths'])} files into {args.out}/ in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_run(args) -> int:
    from .experiments import run_scenario
    from .plots import four_panel_figure
    from .scenarios import get_scenario, parse_set

    sc = get_scenario(args.scenario)
    overrides = parse_set(args.set)
    _ensure_built(_models_dir(args))
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / f"{sc.name}.csv"
    run = run_scenario(sc, models_dir=_models_dir(args), overrides=overrides, coupling=args.coupling,
                       stop_time=args.stop_time, output_file=csv_path)
    print(f"{sc.name}: {sc.description}")
    for key, value in run.metrics.scalars().items():
        print(f"  {key:<26} {value}")
    print(f"  {'po_end_of_episode_mJ':<26} {[round(e * 1e3, 3) for e in run.metrics.po_end_of_episode_J[:20]]}")
    print(f"wrote {csv_path}")
    if args.plot:
        for p in four_panel_figure(run.result, out_dir / sc.name, title=f"{sc.name}: {sc.description}"):
            print(f"wrote {p}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tdpa", description="Time domain passivity control (Kim & Hannaford 2001) as FMI co-simulation.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--models", default="models", help="folder of the built FMUs (default: models)")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("build", help="build both FMUs into the models folder",
                       epilog="example: tdpa build --force", formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--force", action="store_true", help="rebuild even if the FMUs are up to date")
    p.set_defaults(func=cmd_build)

    p = sub.add_parser("list", help="list the named scenarios")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("paper", help="the main job: the paper's experiments, figures and comparison table",
                       epilog="example: tdpa paper --out results", formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.set_defaults(func=cmd_paper)

    p = sub.add_parser("run", help="run one scenario and print its metrics",
                       epilog="examples:\n  tdpa run fig6 --plot\n  tdpa run fig5 --set controller.eps=0.1 --set plant.k_wall=70e3",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario name (see tdpa list)")
    p.add_argument("--set", action="append", default=[], metavar="INSTANCE.VAR=VALUE",
                   help="start value override, e.g. plant.k_wall=70e3 (repeatable)")
    p.add_argument("--coupling", choices=("gauss-seidel", "jacobi"), default=None,
                   help="coupling order (default: the scenario's, gauss-seidel)")
    p.add_argument("--stop-time", type=float, default=None, help="run length in s")
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.add_argument("--plot", action="store_true", help="also write the four-panel figure")
    p.set_defaults(func=cmd_run)
    return parser


def main(argv=None) -> int:
    from .master import CoSimulationError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (KeyError, ValueError, CoSimulationError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
        print(f"tdpa {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
