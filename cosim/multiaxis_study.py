"""The multi-axis study: every scenario of :mod:`tdpa.multiaxis` (hits on a block's face, edge
and corner, sliding along a face; summed vs per-axis PO, each with and without the reset) run
through the generic master on the 3-axis FMUs, one table and one figure per geometry.

The metrics are the one-axis study's definitions (:mod:`tdpa.metrics`) applied to the vectors'
norms: a bounce is a force pulse of ``|f_applied|``, the PC onset the first ``|f_pc|`` of 10 % of
its peak from the first contact on, free motion is every sample outside all blocks. One more
column says what only a multi-axis PC can do: the energy it dissipated along y and z, across
the x_min face's normal (the drag a summed PC puts on sliding).
"""
from __future__ import annotations

import shutil
from pathlib import Path
from typing import Callable, Iterable, Mapping

import numpy as np
from tdpa import metrics
from tdpa.master import simulate_system
from tdpa.master.results import write_table
from tdpa.multiaxis import AXES, GEOMETRIES, ORDER, VARIANTS, get_scenario, system

__all__ = ["TABLE_COLUMNS", "study_metrics", "run_study", "markdown_table", "update_readme", "README_BLOCK"]

TABLE_COLUMNS = ("scenario", "geometry", "po", "reset", "settles", "bounces", "pc_onset_s", "bounces_before_pc",
                 "E_pc_mJ", "free_motion_pc_mJ", "free_motion_pc_pct", "pc_yz_mJ", "resets")
README_BLOCK = "multi-axis table"
_HEADINGS = {"scenario": "scenario", "settles": "settles", "bounces": "bounces", "pc_onset_s": "PC onset [s]",
             "bounces_before_pc": "bounces before PC", "E_pc_mJ": "PC dissipated [mJ]",
             "free_motion_pc_mJ": "of it in free motion [mJ]", "free_motion_pc_pct": "PC on in free motion [%]",
             "pc_yz_mJ": "PC dissipated along y, z [mJ]", "resets": "resets"}


def _norm(result, stem: str) -> np.ndarray:
    return np.sqrt(sum(np.asarray(result[f"{stem}_{a}"], dtype=float) ** 2 for a in AXES))


def study_metrics(result) -> dict:
    """The table's numbers of one run (a structured array or mapping with the loop's columns,
    from the master or :func:`tdpa.multiaxis.run_reference`)."""
    t = np.asarray(result["time"], dtype=float)
    contact = np.asarray(result["plant.in_contact"], dtype=bool)
    f_pc = _norm(result, "controller.f_pc")
    episodes = metrics.contact_episodes(contact, t)
    pulses = metrics.force_pulses(episodes, _norm(result, "plant.f_applied"))
    onset = metrics.pc_onset_relative_index(f_pc, first_row=episodes[0][0]) if episodes else None
    pct, _ = metrics.free_motion_pc_activity(f_pc, contact)
    e_pc = np.asarray(result["controller.E_pc"], dtype=float)
    dt = np.diff(t, prepend=t[0])
    # the PC's power along y and z, with the velocity the PO uses (the measured one)
    yz = sum(np.asarray(result[f"controller.f_pc_{a}"]) * np.asarray(result[f"plant.v_{a}"]) for a in AXES[1:])
    return {
        "settles": bool(metrics.settled(contact, _norm(result, "plant.f_ve"), t)),
        "bounces": len(pulses),
        "pc_onset_s": None if onset is None else float(t[onset]),
        "bounces_before_pc": metrics.bounces_before(onset, pulses),
        "E_pc_mJ": 1e3 * float(e_pc[-1]),
        "free_motion_pc_mJ": 1e3 * metrics.free_motion_pc_energy(e_pc, contact),
        "free_motion_pc_pct": pct,
        "pc_yz_mJ": 1e3 * float(np.sum(yz * dt)),
        "resets": int(np.asarray(result["controller.reset_count"])[-1]),
    }


def _row(name: str, result) -> dict:
    geometry, variant = name.split("/")
    return {"scenario": name, "geometry": geometry, "po": "per-axis" if variant.startswith("per-axis") else "summed",
            "reset": variant.endswith("-reset"), **study_metrics(result)}


def _fmt(value, column: str) -> str:
    if value is None:
        return "never" if column == "pc_onset_s" else "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.3f}" if column == "pc_onset_s" else (f"{value:.0f}" if column.endswith("pct")
                                                               else f"{value:.2f}")
    return str(value)


def markdown_table(rows: Iterable[Mapping]) -> str:
    """The table as Markdown (the README block)."""
    cols = [c for c in TABLE_COLUMNS if c in _HEADINGS]
    lines = ["| " + " | ".join(_HEADINGS[c] for c in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(f"`{r[c]}`" if c == "scenario" else _fmt(r[c], c) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def _figure(geometry: str, results: Mapping[str, np.ndarray], path: Path) -> Path:
    """Four panels over time for the variants of one geometry: (a) depth below the x_min face and
    the y position, (b) |f_applied|, (c) the PO, (d) |f_pc|."""
    import matplotlib

    matplotlib.use("Agg")  # files only
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    for (variant, r), colour in zip(results.items(), ("C0", "C1", "C2", "C3"), strict=False):
        t = r["time"]
        axes[0].plot(t, 1e3 * r["plant.x_true_x"], color=colour, lw=0.8, label=f"{variant}: x")
        axes[0].plot(t, 1e3 * r["plant.x_true_y"], color=colour, lw=0.8, ls=":", label=f"{variant}: y")
        axes[1].plot(t, _norm(r, "plant.f_applied"), color=colour, lw=0.8, label=variant)
        axes[2].plot(t, 1e3 * r["controller.E_obs"], color=colour, lw=0.8, label=variant)
        axes[3].plot(t, _norm(r, "controller.f_pc"), color=colour, lw=0.8, label=variant)
    for ax, label in zip(axes, ("(a) position [mm]", "(b) |f_applied| [N]", "(c) PO E_obs [mJ]",
                                "(d) |f_pc| [N]"), strict=True):
        ax.set_ylabel(label)
        ax.grid(True, lw=0.3)
    axes[0].legend(fontsize=6, ncol=4)
    axes[1].legend(fontsize=7)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"{geometry}: {GEOMETRIES[geometry][0]}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_study(models_dir: Path | str, out_dir: Path | str, *, stop_time: float = 3.0,
              geometries: Iterable[str] | None = None, controller: str = "python",
              progress: Callable[[str], None] | None = None) -> list[dict]:
    """Run the study's scenarios (every variant of each of ``geometries``, default all) through the
    master, with the ``controller`` FMU of :data:`tdpa.multiaxis.CONTROLLER_FMUS`, and write
    ``multiaxis_table.csv``, ``multiaxis_table.md`` and ``multiaxis_<geometry>.png`` into
    ``out_dir``; returns the table's rows."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    geometries = tuple(GEOMETRIES) if geometries is None else tuple(geometries)
    for g in geometries:
        if g not in GEOMETRIES:
            raise KeyError(f"unknown geometry {g!r}; known: {', '.join(GEOMETRIES)}")
    rows = []
    for g in geometries:
        results = {}
        for variant in VARIANTS:
            sc = get_scenario(f"{g}/{variant}")
            results[variant] = simulate_system(system(models_dir, sc.start_values, controller=controller),
                                               stop_time=stop_time,
                                               step_size=sc.step_size_s, order=list(ORDER), debug_logging=True)
            rows.append(_row(sc.name, results[variant]))
            if progress:
                progress(f"  {sc.name}: {rows[-1]['bounces']} bounces, PC dissipated {rows[-1]['E_pc_mJ']:.2f} mJ")
        _figure(g, results, out_dir / f"multiaxis_{g}.png")
    write_table(out_dir / "multiaxis_table.csv", TABLE_COLUMNS, rows)
    (out_dir / "multiaxis_table.md").write_text(markdown_table(rows))
    return rows


def update_readme(out_dir: Path | str, readme: Path | str) -> list[Path]:
    """Paste ``multiaxis_table.md`` into README's ``<!-- multi-axis table: generated by `tdpa
    multiaxis` -->`` block and copy the figures to ``docs/figures``; returns the written paths.

    Raises:
        ValueError: the markers are missing, or the study did not run every geometry.
    """
    out_dir, readme = Path(out_dir), Path(readme)
    missing = [g for g in GEOMETRIES if not (out_dir / f"multiaxis_{g}.png").exists()]
    if missing:
        raise ValueError(f"{out_dir}: no figure of {', '.join(missing)}: run tdpa multiaxis on every geometry")
    text = readme.read_text()
    start, end = f"<!-- {README_BLOCK}: generated by `tdpa multiaxis` -->\n", f"<!-- end of {README_BLOCK} -->"
    if start not in text or end not in text:
        raise ValueError(f"{readme}: the markers of the generated block {README_BLOCK!r} are missing")
    a, b = text.index(start) + len(start), text.index(end)
    readme.write_text(text[:a] + (out_dir / "multiaxis_table.md").read_text() + text[b:])
    figures = readme.parent / "docs" / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    written = [readme]
    for g in GEOMETRIES:
        written.append(Path(shutil.copyfile(out_dir / f"multiaxis_{g}.png", figures / f"multiaxis_{g}.png")))
    return written
