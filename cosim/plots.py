"""Figures: the paper's four-panel plots (Figs. 4-6) and sweep heat maps (matplotlib, Agg)."""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

__all__ = ["four_panel_figure", "overlay_figure", "heat_map"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only; no display on CI or servers
    import matplotlib.pyplot as plt

    return plt


def four_panel_figure(result, path_stem: Path | str, *, title: str, x_wall_m: float = 0.0,
                      formats: Sequence[str] = ("png", "svg")) -> list[Path]:
    """The paper's panels on a shared time axis: (a) position, (b) force, (c) PO energy, (d) PC force.

    Position is the measured (encoder) position relative to the wall surface, positive into the
    wall; force is the force the device displays (after saturation) with the wall's share; the
    PO is the controller's E_obs after its reset step. Returns the written paths.
    """
    plt = _pyplot()
    t = np.asarray(result["time"])
    # fixed margins: constrained_layout measured every text box and was half the job's plotting time
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(7.5, 8.5))
    fig.subplots_adjust(left=0.12, right=0.98, top=0.93, bottom=0.06, hspace=0.25)
    ax = axes[0]
    ax.plot(t, (np.asarray(result["plant.x"]) - x_wall_m) * 1e3, lw=0.8, color="C0")
    ax.axhline(0.0, color="k", lw=0.6, ls=":")
    ax.set_ylabel("position [mm]\n(into wall +)")
    ax.set_title("(a) position", loc="left", fontsize=9)
    ax = axes[1]
    ax.plot(t, result["plant.f_applied"], lw=0.8, color="C1", label="displayed force f_out")
    ax.plot(t, result["plant.f_ve"], lw=0.6, color="C2", alpha=0.7, label="wall force f_ve")
    ax.set_ylabel("force [N]")
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title("(b) force", loc="left", fontsize=9)
    ax = axes[2]
    ax.plot(t, np.asarray(result["controller.E_obs"]) * 1e3, lw=0.8, color="C3")
    ax.axhline(0.0, color="k", lw=0.6, ls=":")
    ax.set_ylabel("PO energy [mJ]")
    ax.set_title("(c) PO energy", loc="left", fontsize=9)
    ax = axes[3]
    ax.plot(t, result["controller.f_pc"], lw=0.8, color="C4")
    ax.set_ylabel("PC force [N]")
    ax.set_xlabel("time [s]")
    ax.set_title("(d) PC force", loc="left", fontsize=9)
    fig.suptitle(title, fontsize=10)
    stem = Path(path_stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    written = []
    for fmt in formats:
        p = stem.with_suffix("." + fmt)
        fig.savefig(p, dpi=130)
        written.append(p)
    plt.close(fig)
    return written


def overlay_figure(results: Mapping[str, object], onsets_s: Mapping[str, float | None], path: Path | str, *,
                   title: str, x_wall_m: float = 0.0, t_max_s: float | None = 1.5) -> Path:
    """Runs overlaid on shared axes: (a) position, (b) PO energy, (c) PC force, each run's PC
    onset (``onsets_s``, same keys as ``results``) a dashed vertical line in its colour.

    ``t_max_s`` limits the time axis to the contact transient (None: the whole run).
    """
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8.0, 7.5))
    fig.subplots_adjust(left=0.11, right=0.98, top=0.9, bottom=0.07, hspace=0.22)
    styles = [dict(color="C0", lw=1.1), dict(color="C3", lw=0.9, alpha=0.85)]
    for (label, result), st in zip(results.items(), styles, strict=False):
        t = np.asarray(result["time"])
        axes[0].plot(t, (np.asarray(result["plant.x"]) - x_wall_m) * 1e3, label=label, **st)
        axes[1].plot(t, np.asarray(result["controller.E_obs"]) * 1e3, **st)
        axes[2].plot(t, result["controller.f_pc"], **st)
        onset = onsets_s.get(label)
        for ax in axes:
            if onset is not None:
                ax.axvline(onset, color=st["color"], ls="--", lw=1.0)
        if onset is not None:
            axes[2].annotate(f"PC onset {onset:.3f} s", xy=(onset, 0.0), xytext=(4, 0),
                             textcoords="offset points", color=st["color"], fontsize=8,
                             va="bottom", rotation=90)
    for ax in (axes[0], axes[1]):
        ax.axhline(0.0, color="k", lw=0.6, ls=":")
    axes[0].set_ylabel("position [mm]\n(into wall +)")
    axes[0].set_title("(a) position", loc="left", fontsize=9)
    axes[0].legend(loc="lower right", fontsize=7)
    axes[1].set_ylabel("PO energy [mJ]")
    axes[1].set_title("(b) PO energy (reset: the red curve returns to 0 in each flight)", loc="left",
                      fontsize=9)
    axes[2].set_ylabel("PC force [N]")
    axes[2].set_title("(c) PC force", loc="left", fontsize=9)
    axes[2].set_xlabel("time [s]")
    if t_max_s is not None:
        axes[2].set_xlim(0.0, t_max_s)
    fig.suptitle(title, fontsize=10)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def heat_map(values: np.ndarray, x_ticks: Sequence[float], y_ticks: Sequence[float], path: Path | str, *,
             title: str, x_label: str, y_label: str, colorbar_label: str,
             marks: Sequence[tuple[float, float, str]] = (), log_x: bool = True, log_y: bool = True,
             fmt: str = "{:.0f}") -> Path:
    """A labelled heat map of ``values[iy, ix]`` over two swept axes, each cell annotated;
    ``marks`` are ``(x, y, label)`` cells outlined (e.g. the paper's Table 1 cells)."""
    plt = _pyplot()
    vals = np.asarray(values, dtype=float)
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    fig.subplots_adjust(left=0.1, right=0.97, top=0.93, bottom=0.15)
    im = ax.imshow(vals, origin="lower", aspect="auto", cmap="viridis")
    ax.set_xticks(range(len(x_ticks)), [f"{v:g}" for v in x_ticks], rotation=45, fontsize=8)
    ax.set_yticks(range(len(y_ticks)), [f"{v:g}" for v in y_ticks], fontsize=8)
    for iy in range(vals.shape[0]):
        for ix in range(vals.shape[1]):
            v = vals[iy, ix]
            finite = np.isfinite(v)  # NaN cells are left blank (white): mark them in grey
            ax.text(ix, iy, fmt.format(v) if finite else "-", ha="center", va="center",
                    fontsize=7, color="w" if finite else "0.4")
    xs, ys = list(x_ticks), list(y_ticks)
    for mx, my, label in marks:
        ix = int(np.argmin([abs(np.log(x / mx)) if log_x else abs(x - mx) for x in xs]))
        iy = int(np.argmin([abs(np.log(y / my)) if log_y else abs(y - my) for y in ys]))
        ax.add_patch(plt.Rectangle((ix - 0.5, iy - 0.5), 1, 1, fill=False, ec="red", lw=2))
        ax.text(ix, iy + 0.32, label, ha="center", va="center", fontsize=6, color="red")
    ax.set_xlabel(x_label)
    ax.set_ylabel(y_label)
    ax.set_title(title, fontsize=10)
    fig.colorbar(im, ax=ax, label=colorbar_label)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
