"""Figures: the paper's four-panel plots (Figs. 4-6) and sweep heat maps (matplotlib, Agg)."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["four_panel_figure", "heat_map"]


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
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(7.5, 8.5), constrained_layout=True)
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


def heat_map(values: np.ndarray, x_ticks: Sequence[float], y_ticks: Sequence[float], path: Path | str, *,
             title: str, x_label: str, y_label: str, colorbar_label: str,
             marks: Sequence[tuple[float, float, str]] = (), log_x: bool = True, log_y: bool = True,
             fmt: str = "{:.0f}") -> Path:
    """A labelled heat map of ``values[iy, ix]`` over two swept axes, each cell annotated;
    ``marks`` are ``(x, y, label)`` cells outlined (e.g. the paper's Table 1 cells)."""
    plt = _pyplot()
    vals = np.asarray(values, dtype=float)
    fig, ax = plt.subplots(figsize=(7.5, 5.5), constrained_layout=True)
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
