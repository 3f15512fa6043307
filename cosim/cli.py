"""The ``tdpa`` command line: build the FMUs, run the paper's experiments, run one scenario."""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

EPILOG = """examples:
  tdpa build                          build every FMU into models/ (paper, run, sweep build only their loop's two)
  tdpa paper                          the main job: all experiments, figures and the comparison table in results/
  tdpa paper --out /tmp/paper         the same into another folder
  tdpa paper --quick                  a smoke run: every table, small parameter maps
  tdpa paper --no-figures             every table and CSV, no figures
  tdpa paper --update-readme README.md   the main job, then README's generated tables and figures
  tdpa teleop                         two-port TDPA teleoperation study (table and figures in results/teleop)
  tdpa list                           the named scenarios
  tdpa run fig6 --plot                one scenario, its metrics, CSV and four-panel figure
  tdpa run fig5 --set plant.k_wall=70e3 --set controller.pairing=1
  tdpa run fig4 --coupling jacobi --stop-time 5
  tdpa run fig6 --controller native     the same run with the native C controller FMU
  tdpa run fig6 --controller fmi3       ... with the native C controller as an FMI 3.0 FMU
  tdpa multiaxis                      the multi-axis study (3-axis Excalibur, blocks): results/multiaxis/
  tdpa run fig6 --plant native --controller native   both FMUs native C (no Python in the loop's FMUs)
  tdpa run fig6 --plant fmi3 --controller fmi3       ... both as FMI 3.0 FMUs (the same numbers)
  tdpa paper --native                 the main job on the native C FMUs (the same tables)
  tdpa sweep fig6 --grid controller.eps=1e-5,1e-3,0.2,2,20 --grid controller.tau=0.001,0.01,0.1 --plot
"""


def _models_dir(args) -> Path:
    return Path(args.models)


class UsageError(ValueError):
    """A user error: the message names the argument and its value (printed in one line, exit 2)."""


def _writable_dir(option: str, path: Path | str) -> Path:
    """``path`` as a folder this process can write into (created if missing), or a
    :class:`UsageError` naming ``option`` and the path."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as err:
        raise UsageError(f"{option} {path}: cannot create or write this folder ({err.strerror or err})") from None
    return path


def _ensure_built(models_dir: Path, *, loop: dict | None = None, files=(), force: bool = False,
                  everything: bool = False, teleop: bool = False, multiaxis: bool = False) -> None:
    """Build what a command needs into ``models_dir`` (each FMU unless up to date): the closed
    loop's FMUs for ``loop`` (``{"controller": choice, "plant": choice}``) and the loop FMU
    ``files``, the teleoperation or 3-axis FMUs, or with ``everything`` all that ``tdpa build``
    writes."""
    from tdpa.build import build_fmus
    from tdpa.build.multiaxis import build_multiaxis_fmus
    from tdpa.build.project import build_loop_fmus
    from tdpa.loop import fmu_files
    from tdpa.teleop_models import build_teleop_fmus

    try:
        built = build_fmus(models_dir, force=force) if everything else {}
        wanted = [*(fmu_files(**loop).values() if loop is not None else ()), *files]
        if wanted:
            for file, path in build_loop_fmus(models_dir, wanted, force=force).items():
                if path is not None:  # None: no C compiler (one line said so; _fmus names the option)
                    built[file[:-4]] = path
        if teleop:
            built.update(build_teleop_fmus(models_dir, force=force))
        if multiaxis or everything:
            built.update(build_multiaxis_fmus(models_dir, force=force))
    except OSError as err:
        raise UsageError(f"--models {models_dir}: cannot build the FMUs there ({err.strerror or err})") from None
    for name, path in built.items():
        print(f"  {name}: {path}")
    if everything:
        natives = ("PassivityControllerNative.fmu", "PassivityControllerFMI3.fmu", "ExcaliburWallNative.fmu",
                   "ExcaliburWallFMI3.fmu")
        for native in natives:  # built with a C compiler
            if (models_dir / native).exists():
                print(f"  {native[:-4]}: {models_dir / native}")
        for package in ("HapticLoop.ssp", "HapticLoop.fmu"):  # written alongside by build_fmus
            if (models_dir / package).exists():
                print(f"  {package[:-4]} ({package[-3:]}): {models_dir / package}")


def _chosen(args) -> dict[str, str]:
    """``{"controller": .., "plant": ..}`` from --controller, --plant (and --native: both)."""
    if getattr(args, "native", False):
        return {"controller": "native", "plant": "native"}
    return {"controller": args.controller, "plant": args.plant}


def _fmus(args) -> dict[str, str]:
    """``{"controller": .., "plant": ..}`` from --controller, --plant (and --native: both),
    checked against the built FMUs (the native ones need a C compiler)."""
    from tdpa.loop import fmu_files

    chosen = _chosen(args)
    files = fmu_files(**chosen)
    for role, choice in chosen.items():
        path = Path(args.models) / files[role]
        if not path.exists():
            option = "--native" if getattr(args, "native", False) else f"--{role} {choice}"
            raise ValueError(f"{option}: {path} was not built (tdpa build needs a C compiler for it)")
    return chosen


def _add_controller_option(p) -> None:
    p.add_argument("--controller", choices=("python", "native", "fmi3"), default="python",
                   help="controller FMU: python (pythonfmu, default), native (C, FMI 2.0) or fmi3 (C, FMI 3.0); "
                        "same numbers")
    p.add_argument("--plant", choices=("python", "native", "fmi3"), default="python",
                   help="plant FMU: python (pythonfmu, default), native (C, FMI 2.0) or fmi3 (C, FMI 3.0); same "
                        "numbers")


def cmd_build(args) -> int:
    print(f"building FMUs into {args.models}/")
    _ensure_built(_writable_dir("--models", _models_dir(args)), force=args.force, everything=True, teleop=True)
    return 0


def cmd_list(args) -> int:
    from tdpa.scenarios import SCENARIOS

    width = max(len(n) for n in SCENARIOS)
    for name, sc in SCENARIOS.items():
        sets = " ".join(f"{k}={v}" for k, v in sc.start_values.items()) or "(defaults)"
        print(f"{name:<{width}}  {sc.description}\n{'':<{width}}  {sets}; {sc.stop_time_s:g} s")
    return 0


def cmd_paper(args) -> int:
    from tdpa.paper import run_paper

    if args.update_readme is not None:
        if args.quick:
            raise ValueError("--update-readme needs the full maps: drop --quick")
        if args.no_figures:
            raise ValueError("--update-readme copies the figures: drop --no-figures")
        if not Path(args.update_readme).is_file():
            raise ValueError(f"--update-readme: no such file {args.update_readme!r}")
    t0 = time.perf_counter()
    _writable_dir("--out", args.out)
    _ensure_built(_models_dir(args), loop=_chosen(args))
    try:
        out = run_paper(out_dir=Path(args.out), models_dir=_models_dir(args),
                        progress=lambda m: print("  " + m), quick=args.quick, figures=not args.no_figures,
                        **_fmus(args))
    except KeyboardInterrupt:
        print(f"tdpa paper: interrupted; the files written so far are in {args.out}/", file=sys.stderr)
        return 130
    print()
    print(out["markdown"])
    print(f"wrote {len(out['paths'])} files into {args.out}/ in {time.perf_counter() - t0:.1f} s")
    if args.update_readme:
        from tdpa.paper import update_readme

        written = update_readme(Path(args.out), Path(args.update_readme))
        print(f"pasted the tables into {args.update_readme} and copied {len(written) - 1} files "
              "into docs/figures/")
    return 0


MULTIAXIS_EPILOG = """examples:
  tdpa multiaxis                       every geometry x PO variant, 3 s each: table and figures in results/multiaxis/
  tdpa multiaxis --geometries face,edge --stop-time 1
  tdpa multiaxis --controller native   the same study with the C controller (the same numbers)
  tdpa multiaxis --update-readme README.md   the full study, then README's multi-axis table and figures
"""


def cmd_multiaxis(args) -> int:
    from tdpa.multiaxis import CONTROLLER_FMUS, GEOMETRIES
    from tdpa.multiaxis_study import run_study, update_readme

    geometries = tuple(GEOMETRIES) if args.geometries is None else tuple(
        g.strip() for g in args.geometries.split(",") if g.strip())
    unknown = [g for g in geometries if g not in GEOMETRIES]
    if unknown or not geometries:
        raise ValueError(f"--geometries {args.geometries!r}: unknown geometry {unknown[0] if unknown else '(none)'!r}"
                         f" (known: {', '.join(GEOMETRIES)})")
    if not (args.stop_time > 0 and args.stop_time <= 60):
        raise ValueError(f"--stop-time {args.stop_time!r}: must be > 0 and <= 60 s")
    if args.update_readme is not None:
        if not Path(args.update_readme).is_file():
            raise ValueError(f"--update-readme: no such file {args.update_readme!r}")
        if geometries != tuple(GEOMETRIES) or args.stop_time != 3.0:
            raise ValueError("--update-readme needs the full study: drop --geometries and --stop-time")
    t0 = time.perf_counter()
    out = _writable_dir("--out", args.out)
    _ensure_built(_models_dir(args), multiaxis=True)
    path = _models_dir(args) / CONTROLLER_FMUS[args.controller]
    if not path.exists():
        raise ValueError(f"--controller {args.controller}: {path} was not built (tdpa build needs a C compiler for it)")
    rows = run_study(_models_dir(args), out, stop_time=args.stop_time, geometries=geometries,
                     controller=args.controller, progress=print)
    print(f"wrote {len(rows)} rows to {out}/multiaxis_table.csv and .md, {len(geometries)} figures, "
          f"in {time.perf_counter() - t0:.1f} s")
    if args.update_readme:
        written = update_readme(out, Path(args.update_readme))
        print(f"pasted the table into {args.update_readme} and copied {len(written) - 1} figures into docs/figures/")
    return 0


# metric-name suffix -> unit (names carry their unit, tdpa.metrics)
_UNIT_SUFFIXES = {"_s": "s", "_J": "J", "_N": "N", "_m": "m"}


def format_metric(key: str, value) -> str:
    """A metric for the terminal: its unit (from the name's suffix) and sensible digits (times to
    the 1 ms sample, other quantities to 4 significant digits); None as "n/a"."""
    if value is None:
        return "n/a"
    if isinstance(value, bool) or not isinstance(value, float):
        return str(value)
    unit = next((u for suffix, u in _UNIT_SUFFIXES.items() if key.endswith(suffix)), "")
    text = f"{value:.3f}" if unit == "s" else f"{value:.4g}"
    return f"{text} {unit}".rstrip()


def cmd_run(args) -> int:
    from tdpa.experiments import run_scenario
    from tdpa.plots import four_panel_figure
    from tdpa.scenarios import check_start_values, get_scenario, parse_set

    sc = get_scenario(args.scenario)
    overrides = parse_set(args.set)
    # the FMUs' own checks, before anything is built
    check_start_values({**sc.start_values, **overrides}, option="--set", given=overrides)
    out_dir = _writable_dir("--out", args.out)
    _ensure_built(_models_dir(args), loop=_chosen(args))
    csv_path = out_dir / f"{sc.name}.csv"
    run = run_scenario(sc, models_dir=_models_dir(args), overrides=overrides, coupling=args.coupling,
                       stop_time=args.stop_time, output_file=csv_path, **_fmus(args))
    print(f"{sc.name}: {sc.description}")
    for key, value in run.metrics.scalars().items():
        print(f"  {key:<26} {format_metric(key, value)}")
    print(f"  {'po_end_of_episode_mJ':<26} {[round(e * 1e3, 3) for e in run.metrics.po_end_of_episode_J[:20]]}")
    print(f"wrote {csv_path}")
    if args.plot:
        for p in four_panel_figure(run.result, out_dir / sc.name, title=f"{sc.name}: {sc.description}"):
            print(f"wrote {p}")
    return 0


SWEEP_EPILOG = """examples:
  tdpa sweep fig6 --grid controller.eps=1e-5,1e-3,0.2,2,20 --grid controller.tau=0.001,0.01,0.1 --plot
  tdpa sweep fig6 --grid controller.eps=log:2e-5:20:7 --grid controller.tau=0.001,0.01,0.1 --workers 2
  tdpa sweep fig5 --grid plant.v_approach=lin:0.15:0.25:11 --grid scenario=fig5,fig6 --stop-time 2
  tdpa sweep fig6 --list points.csv --out results/points.csv      (CSV header: parameter names)
  tdpa sweep fig6 --point controller.eps=0.1,controller.tau=0.02 --point controller.eps=1,controller.tau=0.05
  tdpa sweep fig6 --grid plant.k_wall=50e3,70e3,90e3 --scheduler tcp://HOST:8786
  tdpa sweep fig6 --grid controller.eps=0.02,0.2 --workers 0     (serial, in this process)

Rerunning the same command resumes: rows already in the output table are skipped (--no-resume
starts over). Ctrl-C stops the sweep and keeps the finished rows.
"""


def cmd_sweep(args) -> int:
    from tdpa.scenarios import check_start_values, get_scenario, parse_set
    from tdpa.sweep import (
        SweepDefinitionError,
        grid_points,
        heat_maps,
        parse_grid,
        parse_point,
        read_points_csv,
        run_sweep,
    )

    sc = get_scenario(args.scenario)
    modes = sum(bool(x) for x in (args.grid, args.list, args.point))
    if modes != 1:
        raise ValueError("give exactly one of --grid (repeatable), --list FILE or --point (repeatable)")
    if args.grid:
        axes = parse_grid(args.grid)
        points = grid_points(axes)
    elif args.list:
        points = read_points_csv(args.list)
    else:
        points = [parse_point(p) for p in args.point]
    fixed = parse_set(args.set)
    if fixed:
        clash = sorted(set(fixed) & {n for p in points for n in p})
        if clash:
            raise SweepDefinitionError(f"--set {', '.join(clash)}: also swept")
        points = [{**p, **fixed} for p in points]
    if args.workers is not None and args.workers < 0:
        raise ValueError("--workers must be >= 0")
    # every point as the FMUs will check it, before anything is built
    for point in points:
        values = {n: v for n, v in point.items() if n != "scenario"}
        check_start_values({**sc.start_values, **values}, option="--set" if set(fixed) & set(values) else "point",
                           given=values)
    _ensure_built(_models_dir(args), loop=_chosen(args))
    # a folder gets DIR/sweep-SCENARIO.csv (run_sweep)
    out = args.out if args.out else Path("results") / f"sweep-{sc.name}.csv"
    res = run_sweep(points, out=out, scenario=sc, models_dir=_models_dir(args), workers=args.workers,
                    scheduler=args.scheduler, stop_time=args.stop_time, coupling=args.coupling,
                    resume=not args.no_resume, retry_failed=args.retry_failed, progress=not args.quiet,
                    **_fmus(args))
    where = f" {res.executor}" if res.ran else ""
    print(f"{res.total} runs: {res.ran} run now{where}, {res.skipped} already in the table, "
          f"{res.failed} failed; {res.wall_s:.1f} s")
    print(f"wrote {res.table_path}" + (f" and {res.parquet_path}" if res.parquet_path else
                                       " (install pyarrow for Parquet too)"))
    if res.failed:
        for r in res.rows:
            if r.get("error"):
                print(f"  failed: {', '.join(f'{n}={r.get(n)}' for n in res.param_names)}: {r['error'][:300]}")
    if res.interrupted:
        print(f"interrupted: {len(res.rows)} of {res.total} rows are in {res.table_path}; rerun the same "
              "command to resume", file=sys.stderr)
        return 130
    if args.plot:
        swept = [n for n in res.param_names if len(res.axes[n]) > 1]
        if len(swept) < 2:
            print("--plot: heat maps need two swept parameters; skipped", file=sys.stderr)
        else:
            x, y = swept[0], swept[1]
            for p in heat_maps(res.rows, x, y, res.table_path.with_suffix(""), title=sc.name, units=res.units):
                print(f"wrote {p}")
    return 0


CHECK_EPILOG = """examples:
  tdpa check models/PassivityController.fmu
  tdpa check my_controller.fmu --map v=velocity,f_ve=F_env,f_hc=F_hc,f_out=F_cmd
  tdpa check my_controller.fmu --configs pc,reset,clip --rtol 1e-12 --json > report.json
  tdpa check models/PassivityControllerNative.fmu --configs auto,time --checks numbers,lifecycle
  tdpa check variant.fmu --checks model_description,passivity,bad_input --assume reset_enabled=true
  tdpa check --two-port models/TwoPortController.fmu

Exit status: 0 when no check failed, 1 when one did, 2 on a usage error.
"""


def _check_two_port(args) -> int:
    """The two-port kit (tdpa.kit.twoport) on one two-port TDPA controller FMU."""
    from tdpa.kit.twoport import format_twoport_report, is_two_port, run_twoport_kit

    if not is_two_port(args.fmu):
        raise ValueError(f"--two-port: {args.fmu} lacks the two-port variables (inputs v, f, E_peer_recv; "
                         "parameters side, pc_enabled; outputs f_out, v_out, E_in, E_undelivered)")
    print(f"tdpa check --two-port {args.fmu}", flush=True)
    report = run_twoport_kit(args.fmu)
    print(format_twoport_report(report))
    return 0 if report.passed else 1


def cmd_check(args) -> int:
    """The conformance kit (tdpa.kit) on one controller FMU."""
    from tdpa.kit import CHECK_NAMES, Options, format_report, parse_configs, parse_map, report_json, run_kit
    from tdpa.kit.report import format_result
    from tdpa.kit.runner import parse_assume

    if not Path(args.fmu).is_file():
        raise ValueError(f"no FMU file at {args.fmu}")
    from tdpa.kit.twoport import is_two_port

    if args.two_port or is_two_port(args.fmu):
        return _check_two_port(args)
    names, groups = parse_map(args.map), parse_configs(args.configs)
    checks = tuple(c.strip() for c in args.checks.split(",") if c.strip()) if args.checks else None
    unknown = [c for c in checks or () if c not in CHECK_NAMES]
    if unknown:
        raise ValueError(f"--checks: unknown check(s) {', '.join(unknown)}; known: {', '.join(CHECK_NAMES)}")
    if not Path(args.fmu).is_file():
        raise ValueError(f"no FMU file at {args.fmu}")
    options = Options(rtol=args.rtol, atol=args.atol, configs=groups, assume=parse_assume(args.assume))
    if not args.json:
        print(f"tdpa check {args.fmu}", flush=True)
    progress = None if args.json else (lambda r: print("\n".join(format_result(r, verbose=args.verbose)),
                                                       flush=True))
    report = run_kit(args.fmu, names=names, options=options, checks=checks, progress=progress)
    print(report_json(report) if args.json else format_report(report).splitlines()[-1])
    return 0 if report.passed else 1


def cmd_teleop(args) -> int:
    """The teleoperation study: two-port TDPA over a delayed channel, with and without it."""
    from tdpa.teleop import format_table, study, teleop_files

    models_dir = _writable_dir("--models", _models_dir(args))
    out = _writable_dir("--out", args.out)
    print(f"building FMUs into {models_dir}/")
    _ensure_built(models_dir, files=("ExcaliburWall.fmu",), teleop=True)  # the master side
    print(f"running the teleoperation study into {out}/")
    path = models_dir / teleop_files(args.controller)["master_pc"]
    if not path.exists():
        raise ValueError(f"--controller {args.controller}: {path} was not built (tdpa build needs a C compiler for it)")
    rows, written = study(models_dir, out, controller=args.controller, progress=lambda r: print(
        f"  {r['case']:>24}  TDPA {r['tdpa']:>3}: settles {r['settles']:>3}, peak {r['peak_force_N']:7.1f} N, "
        f"invariant {r['invariant']}", flush=True))
    print(format_table(rows), end="")
    for path in written:
        print(f"  wrote {path}")
    # with TDPA the invariant must hold in every run (without it, its violation is the finding)
    return 1 if any(r["invariant"] != "holds" and r["tdpa"] == "on" for r in rows) else 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tdpa", description="Time domain passivity control (Kim & Hannaford 2001) as FMI co-simulation.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--models", default="models", help="folder of the built FMUs (default: models)")
    # --models is also accepted after the subcommand (tdpa build --models DIR)
    models = argparse.ArgumentParser(add_help=False)
    models.add_argument("--models", default=argparse.SUPPRESS, help="folder of the built FMUs (default: models)")
    sub = parser.add_subparsers(dest="command", required=True)

    def add(name, **kw):
        return sub.add_parser(name, parents=[models], **kw)

    p = add("build", help="build every FMU (controllers, plant, SSP package, container) into the models folder",
                       epilog="example: tdpa build --force", formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--force", action="store_true", help="rebuild even if the FMUs are up to date")
    p.set_defaults(func=cmd_build)

    p = add("list", help="list the named scenarios")
    p.set_defaults(func=cmd_list)

    p = add("paper", help="the main job: the paper's experiments, figures and comparison table",
                       epilog="example: tdpa paper --out results", formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="results", help="output folder (default: results)")
    _add_controller_option(p)
    p.add_argument("--native", action="store_true",
                   help="both FMUs native C (--controller native --plant native): the same tables, faster")
    p.add_argument("--quick", action="store_true",
                   help="smoke run: the same runs and tables, the parameter maps on 3 x 3 and 2 x 1 grids")
    p.add_argument("--no-figures", action="store_true",
                   help="tables and CSVs only, no PNG or SVG figures: the same tables, faster")
    p.add_argument("--update-readme", metavar="README", default=None,
                   help="then paste the generated tables into README's generated blocks and copy its "
                        "figures into docs/figures/ (full runs only)")
    p.set_defaults(func=cmd_paper)

    p = add("run", help="run one scenario and print its metrics",
                       epilog="examples:\n  tdpa run fig6 --plot\n"
                              "  tdpa run fig5 --set controller.eps=0.1 --set plant.k_wall=70e3",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario name (see tdpa list)")
    p.add_argument("--set", action="append", default=[], metavar="INSTANCE.VAR=VALUE",
                   help="start value override, e.g. plant.k_wall=70e3 (repeatable)")
    p.add_argument("--coupling", choices=("gauss-seidel", "jacobi"), default=None,
                   help="coupling order (default: the scenario's, gauss-seidel)")
    p.add_argument("--stop-time", type=float, default=None, help="run length in s")
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.add_argument("--plot", action="store_true", help="also write the four-panel figure")
    _add_controller_option(p)
    p.set_defaults(func=cmd_run)

    p = add("sweep", help="run a scenario over a grid or list of parameter values (Dask)",
                       epilog=SWEEP_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario name (see tdpa list); points may also sweep 'scenario'")
    p.add_argument("--grid", action="append", default=[], metavar="INSTANCE.VAR=V1,V2,...",
                   help="one axis of a cartesian grid (repeatable); values as a list, lin:START:STOP:N "
                        "or log:START:STOP:N")
    p.add_argument("--list", metavar="CSV", help="a CSV of points: header of parameter names, one point a row")
    p.add_argument("--point", action="append", default=[], metavar="A=1,B=2",
                   help="one point (repeatable)")
    p.add_argument("--set", action="append", default=[], metavar="INSTANCE.VAR=VALUE",
                   help="a start value applied to every point (repeatable; a column of the table)")
    p.add_argument("--workers", type=int, default=None,
                   help="local Dask worker processes (default: one per core; 0: serial, in this process)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:8786",
                   help="run on an existing Dask cluster instead of local workers")
    p.add_argument("--out", default=None, help="output table (CSV; default results/sweep-SCENARIO.csv)")
    p.add_argument("--stop-time", type=float, default=None, help="run length in s (default: the scenario's)")
    p.add_argument("--coupling", choices=("gauss-seidel", "jacobi"), default=None,
                   help="coupling order (default: the scenario's)")
    p.add_argument("--no-resume", action="store_true", help="start a new table instead of resuming")
    p.add_argument("--retry-failed", action="store_true", help="rerun points whose row has an error")
    p.add_argument("--plot", action="store_true",
                   help="heat maps (bounces, PC onset, free-motion PC dissipation, settled) "
                        "over the first two swept axes")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_controller_option(p)
    p.set_defaults(func=cmd_sweep)

    p = add("teleop", help="bilateral teleoperation over a delayed channel: two-port TDPA on and off",
            epilog="examples:\n  tdpa teleop\n  tdpa teleop --out /tmp/teleop --controller native",
            formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="results/teleop", help="output folder (default: results/teleop)")
    p.add_argument("--controller", choices=("python", "native"), default="python",
                   help="two-port controller FMU: python (pythonfmu, default) or native (C, same numbers)")
    p.set_defaults(func=cmd_teleop)
    p = add("multiaxis", help="the multi-axis study: the M-port PO on the 3-axis Excalibur and its blocks",
            epilog=MULTIAXIS_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="results/multiaxis", help="output folder (default: results/multiaxis)")
    p.add_argument("--geometries", default=None, metavar="NAME,...",
                   help="face, oblique, edge, corner, slide (default: all)")
    p.add_argument("--stop-time", type=float, default=3.0, help="run length in s (default 3)")
    p.add_argument("--controller", choices=("python", "native"), default="python",
                   help="3-axis controller FMU: python (pythonfmu, default) or native (C, same numbers)")
    p.add_argument("--update-readme", metavar="README", default=None,
                   help="then paste the table into README's multi-axis block and copy the figures into docs/figures/")
    p.set_defaults(func=cmd_multiaxis)

    p = sub.add_parser("check", help="conformance kit: is a controller FMU correct and well behaved?",
                       epilog=CHECK_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("fmu", help="the controller FMU to check")
    p.add_argument("--map", default=None, metavar="KIT=FMU,...",
                   help="the FMU's names for the kit's variables, e.g. v=velocity,f_ve=F_env,f_out=F_cmd")
    p.add_argument("--configs", default=None, metavar="GROUP,...",
                   help="configuration groups the FMU supports (default auto: all it has variables for): pc, "
                        "reset, pairing, reset_mode, reset_signal, reset_order, noise, clip, v_min, a_max; "
                        "opt-in: time (a wrong currentCommunicationPoint is refused), e.g. auto,time")
    p.add_argument("--checks", default=None, metavar="NAME,...",
                   help="run only these checks (default: all)")
    p.add_argument("--rtol", type=float, default=0.0,
                   help="relative tolerance of the numbers check (default 0: exact)")
    p.add_argument("--atol", type=float, default=0.0, help="absolute tolerance of the numbers check (default 0)")
    p.add_argument("--assume", default=None, metavar="PARAMETER=VALUE,...",
                   help="parameters the FMU does not expose, with the values it has built in, "
                        "e.g. reset_enabled=true,pairing=0")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--two-port", action="store_true",
                   help="the two-port TDPA kit (found by its variables without this option too)")
    p.add_argument("-v", "--verbose", action="store_true", help="also the details of the checks that pass")
    p.set_defaults(func=cmd_check)
    return parser


def main(argv=None) -> int:
    from tdpa.master import CoSimulationError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (KeyError, ValueError, CoSimulationError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
        print(f"tdpa {args.command}: error: {msg.splitlines()[0] if msg else type(exc).__name__}", file=sys.stderr)
        return 2
    except MemoryError as exc:
        # an allocation the checks (e.g. the result-size limit) did not foresee: one line
        detail = f": {str(exc).splitlines()[0]}" if str(exc) else ""
        print(f"tdpa {args.command}: error: out of memory{detail}; shorten --stop-time or run fewer "
              "points at once", file=sys.stderr)
        return 2
    except OSError as exc:
        # a path the checks above did not foresee: still one line naming it
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"tdpa {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"tdpa {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
