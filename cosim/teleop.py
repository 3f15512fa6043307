"""Bilateral teleoperation over a delayed channel with two-port TDPA: the system, the runs, the study.

Five FMUs on the generic master (:mod:`tdpa.master`, which knows nothing of passivity), in coupling
order: ``master`` (``ExcaliburWall`` with its virtual wall off: the Excalibur axis and the hand),
``master_pc`` (``TwoPortController``, side 0), ``channel`` (``DelayChannel``), ``slave_pc``
(``TwoPortController``, side 1), ``slave`` (``SlaveWall``). Velocity-force architecture: the master's
velocity goes forward and becomes the slave's velocity command; the slave controller's force comes
back and is displayed by the master.

Scenario: the hand starts at rest 20 mm in front of the remote wall's position and pushes toward a
point 25 mm behind it (5 N once stopped); the master moves freely, the slave follows it into the wall
and the contact holds. Every run is checked against the two-port invariant from its recorded port
signals (:func:`tdpa.kit.twoport.invariant_report`), independently of what the controllers report.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from tdpa.master import FmuSpec, System, connect, simulate_system

__all__ = ["FILES", "CONTROLLER_FILES", "teleop_files", "ORDER", "CONNECTIONS", "UNDELAYED_SLAVE_ENERGY",
           "TeleopCase", "STUDY_CASES", "teleop_system", "run_case", "case_metrics", "port_signals", "study",
           "METRIC_COLUMNS", "format_table"]

FILES = {"master": "ExcaliburWall.fmu", "master_pc": "TwoPortController.fmu", "channel": "DelayChannel.fmu",
         "slave_pc": "TwoPortController.fmu", "slave": "SlaveWall.fmu"}
ORDER = ("master", "master_pc", "channel", "slave_pc", "slave")
CONNECTIONS = (
    "master.v -> master_pc.v",
    "channel.f_master -> master_pc.f",
    "channel.E_in_slave_at_master -> master_pc.E_peer_recv",
    "master_pc.f_out -> master.f_cmd",
    "master_pc.v_out -> channel.v",
    "master_pc.E_in -> channel.E_in_master",
    "slave.f -> channel.f",
    "slave_pc.E_in -> channel.E_in_slave",
    "channel.v_slave -> slave_pc.v",
    "slave.f -> slave_pc.f",
    "channel.E_in_master_at_slave -> slave_pc.E_peer_recv",
    "slave_pc.v_out -> slave.v_cmd",
)
# a wiring mistake the invariant check must catch: the slave's PC told the master's input energy
# as it is now, not as it has arrived over the channel
UNDELAYED_SLAVE_ENERGY = "master_pc.E_in -> slave_pc.E_peer_recv"

GAP_M = 0.02  # start distance of master and slave in front of the remote wall
BASE_START_VALUES = {
    # the master device and hand: the haptic loop's plant with its virtual wall switched off
    "master.k_wall": 0.0, "master.gap": GAP_M, "master.v_approach": 0.0,
    "master_pc.side": 0, "master_pc.f_max": 200.0,
    "slave_pc.side": 1,
    "slave.x0": -GAP_M,
}
RECORD = ("master.x", "master.v", "master.f_applied", "master_pc.f_out", "master_pc.v_out", "master_pc.E_in",
          "master_pc.E_out", "master_pc.E_peer", "master_pc.W", "master_pc.E_owed", "master_pc.f_pc",
          "master_pc.E_pc", "master_pc.E_undelivered", "master_pc.pc_active",
          "slave_pc.f_out", "slave_pc.v_out", "slave_pc.E_in", "slave_pc.E_out", "slave_pc.E_peer", "slave_pc.W",
          "slave_pc.E_owed", "slave_pc.v_pc", "slave_pc.E_pc", "slave_pc.E_undelivered", "slave_pc.pc_active",
          "channel.E_in_slave_at_master", "channel.E_in_master_at_slave", "channel.age_forward",
          "channel.age_backward", "channel.lost_forward", "channel.lost_backward",
          "slave.x", "slave.v", "slave.f", "slave.f_env", "slave.x_d", "slave.in_contact")


@dataclass(frozen=True)
class TeleopCase:
    """One run: a channel (delay [s], jitter [s], loss, variation [s]) with TDPA on or off."""

    label: str
    delay: float
    tdpa: bool
    jitter: float = 0.0
    loss: float = 0.0
    delay_variation: float = 0.0
    seed: int = 1
    stop_time: float = 5.0
    extra: Mapping[str, object] = field(default_factory=dict)

    def start_values(self) -> dict:
        values = dict(BASE_START_VALUES)
        values.update({"channel.delay": self.delay, "channel.jitter": self.jitter, "channel.loss": self.loss,
                       "channel.delay_variation": self.delay_variation, "channel.delay_period": 0.5,
                       "channel.seed": self.seed,
                       "master_pc.pc_enabled": self.tdpa, "slave_pc.pc_enabled": self.tdpa})
        values.update(self.extra)
        return values


def _cases() -> tuple[TeleopCase, ...]:
    cases = []
    for delay in (0.0, 0.01, 0.02, 0.05, 0.2):
        for tdpa in (False, True):
            cases.append(TeleopCase(f"{delay * 1e3:g} ms", delay, tdpa))
    for label, kw in (("50 ms + 0-20 ms jitter", {"jitter": 0.02}), ("50 ms, 10 % loss", {"loss": 0.1}),
                      ("50 +- 20 ms varying", {"delay_variation": 0.02})):
        for tdpa in (False, True):
            cases.append(TeleopCase(label, 0.05, tdpa, **kw))
    return tuple(cases)


STUDY_CASES = _cases()


CONTROLLER_FILES = {"python": "TwoPortController.fmu", "native": "TwoPortControllerNative.fmu"}


def teleop_files(controller: str = "python") -> dict[str, str]:
    """:data:`FILES` with both two-port controllers the pythonfmu ("python") or the C ("native") FMU."""
    if controller not in CONTROLLER_FILES:
        raise ValueError(f"unknown controller {controller!r}; choose one of {', '.join(CONTROLLER_FILES)}")
    return {**FILES, "master_pc": CONTROLLER_FILES[controller], "slave_pc": CONTROLLER_FILES[controller]}


def teleop_system(models_dir: Path | str, start_values: Mapping[str, object] | None = None, *,
                  connections: Sequence[str] = CONNECTIONS, controller: str = "python") -> System:
    """The five-FMU teleoperator on the FMUs in ``models_dir`` with ``{"instance.var": value}`` start
    values; ``controller`` chooses the two-port controller FMU (:func:`teleop_files`)."""
    files = teleop_files(controller)
    per: dict[str, dict] = {name: {} for name in ORDER}
    for key, value in (start_values or {}).items():
        inst, var = key.split(".", 1)
        per[inst][var] = value
    fmus = [FmuSpec(Path(models_dir) / files[name], name, per[name]) for name in ORDER]
    return System(fmus=fmus, connections=[connect(c) for c in connections])


def run_case(case: TeleopCase, models_dir: Path | str = "models", *, connections: Sequence[str] = CONNECTIONS,
             step_size: float = 1e-3, controller: str = "python") -> np.ndarray:
    """One run through the master (Gauss-Seidel in :data:`ORDER`); the recorded columns."""
    system = teleop_system(models_dir, case.start_values(), connections=connections, controller=controller)
    return simulate_system(system, stop_time=case.stop_time, step_size=step_size, order=list(ORDER),
                           record=list(RECORD), debug_logging=True)


def port_signals(result) -> dict:
    """Each side's port after its PC, what the channel delivered to it, and what it reports, for
    :func:`tdpa.kit.twoport.invariant_report`."""
    sides = {}
    for side, inst, recv in ((0, "master_pc", "channel.E_in_slave_at_master"),
                             (1, "slave_pc", "channel.E_in_master_at_slave")):
        delivered = np.asarray(result[recv], dtype=float)
        if ORDER.index(inst) < ORDER.index("channel"):
            # it steps before the channel (Gauss-Seidel in ORDER): in sample n it has what the
            # channel delivered in sample n - 1
            delivered = np.concatenate(([0.0], delivered[:-1]))
        sides[inst] = dict(side=side, f=np.asarray(result[f"{inst}.f_out"]), v=np.asarray(result[f"{inst}.v_out"]),
                           E_in=np.asarray(result[f"{inst}.E_in"]), E_recv=delivered,
                           E_undelivered=np.asarray(result[f"{inst}.E_undelivered"]))
    return sides


METRIC_COLUMNS = ("case", "tdpa", "settles", "peak_force_N", "force_swing_N", "position_error_mm",
                  "contact", "channel_energy_J", "pc_active_master", "pc_active_slave", "E_pc_J",
                  "invariant")


def case_metrics(case: TeleopCase, result, dt: float = 1e-3) -> dict:
    """The study's row for one run.

    - ``settles``: over the last second the wall force swings by less than 1 N and the slave moves
      slower than 5 mm/s (the master's measured speed has a floor of one encoder count per sample,
      8 mm/s);
    - ``peak_force_N``: the largest force of the remote wall on the slave;
    - ``force_swing_N``: its peak-to-peak over the last second;
    - ``position_error_mm``: master minus slave position at the end (drift and compliance);
    - ``contact``: the slave is in the wall at the end;
    - ``channel_energy_J``: the most energy the channel ever generated, from the port signals after
      the PCs, ``max_n sum_k (-P_M - P_S) dT`` (> 0: it has put out more than it took in);
    - ``pc_active_*``: share of samples in which each side's PC acted; ``E_pc_J``: the dissipation both
      delivered;
    - ``invariant``: the two-port invariant held at every sample on both sides, or where it was
      first violated (without TDPA that is the channel generating energy).
    """
    from tdpa.kit.twoport import invariant_report

    t = np.asarray(result["time"])
    last = t >= t[-1] - 1.0 + 1e-9
    f_env = np.asarray(result["slave.f_env"])
    swing = float(np.ptp(f_env[last]))
    v_s = np.asarray(result["slave.v"])
    settles = bool(swing < 1.0 and np.max(np.abs(v_s[last])) < 5e-3)
    sig = port_signals(result)
    p_m = sig["master_pc"]["f"] * sig["master_pc"]["v"]
    p_s = -sig["slave_pc"]["f"] * sig["slave_pc"]["v"]
    generated = np.cumsum(-(p_m + p_s) * dt)
    report = invariant_report(sig, dt=dt)
    return {
        "case": case.label, "tdpa": "on" if case.tdpa else "off", "settles": "yes" if settles else "NO",
        "peak_force_N": float(np.max(np.abs(f_env))), "force_swing_N": swing,
        "position_error_mm": float((result["master.x"][-1] - result["slave.x"][-1]) * 1e3),
        "contact": "yes" if bool(result["slave.in_contact"][-1]) else "no",
        "channel_energy_J": float(max(0.0, np.max(generated))),
        "pc_active_master": float(np.mean(result["master_pc.pc_active"])),
        "pc_active_slave": float(np.mean(result["slave_pc.pc_active"])),
        "E_pc_J": float(result["master_pc.E_pc"][-1] + result["slave_pc.E_pc"][-1]),
        "invariant": "holds" if report.passed else f"violated: {report.side}, t = {report.sample * dt:.3f} s",
    }


def _cell(key: str, value) -> str:
    if isinstance(value, float):
        if key.startswith("pc_active"):
            return f"{100 * value:.1f} %"
        return f"{value:.3g}" if abs(value) >= 1e-3 or value == 0.0 else f"{value:.1e}"
    return str(value)


def format_table(rows: Sequence[Mapping]) -> str:
    """The study's rows as a Markdown table."""
    heads = {"case": "channel", "tdpa": "TDPA", "settles": "settles", "peak_force_N": "peak wall force [N]",
             "force_swing_N": "force swing, last 1 s [N]", "position_error_mm": "x_m - x_s at end [mm]",
             "contact": "in contact", "channel_energy_J": "energy generated by the channel [J]",
             "pc_active_master": "PC active, master", "pc_active_slave": "PC active, slave",
             "E_pc_J": "PC dissipation [J]", "invariant": "invariant"}
    lines = ["| " + " | ".join(heads[c] for c in METRIC_COLUMNS) + " |",
             "|" + "---|" * len(METRIC_COLUMNS)]
    for r in rows:
        lines.append("| " + " | ".join(_cell(c, r[c]) for c in METRIC_COLUMNS) + " |")
    return "\n".join(lines) + "\n"


def figure(case_off: TeleopCase, off, case_on: TeleopCase, on, path_stem: Path | str,
           formats: Sequence[str] = ("png",)) -> list[Path]:
    """Both runs of one channel side by side: positions, forces, observers, PC action."""
    import matplotlib

    matplotlib.use("Agg")  # files only
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 2, sharex=True, figsize=(11, 9))
    fig.subplots_adjust(left=0.08, right=0.99, top=0.93, bottom=0.06, hspace=0.3, wspace=0.18)
    for col, (case, r) in enumerate(((case_off, off), (case_on, on))):
        t = np.asarray(r["time"])
        ax = axes[0, col]
        ax.plot(t, r["master.x"] * 1e3, lw=0.8, label="master x_m")
        ax.plot(t, r["slave.x"] * 1e3, lw=0.8, label="slave x_s")
        ax.axhline(0.0, color="k", lw=0.6, ls=":")
        ax.set_title(f"{case.label}, TDPA {'on' if case.tdpa else 'off'}: (a) positions [mm], wall at 0",
                     loc="left", fontsize=9)
        ax = axes[1, col]
        ax.plot(t, r["master_pc.f_out"], lw=0.8, label="displayed at the master")
        ax.plot(t, r["slave.f_env"], lw=0.8, label="wall on the slave")
        ax.set_title("(b) forces [N]", loc="left", fontsize=9)
        ax = axes[2, col]
        for inst, name in (("master_pc", "master"), ("slave_pc", "slave")):
            ax.plot(t, r[f"{inst}.E_peer"] - r[f"{inst}.E_out"], lw=0.8, label=f"{name}: E_peer - E_out")
        ax.axhline(0.0, color="k", lw=0.6, ls=":")
        ax.set_title("(c) observers after the PC [J] (< 0: the channel generated energy)", loc="left", fontsize=9)
        ax = axes[3, col]
        ax.plot(t, r["master_pc.f_pc"], lw=0.8, label="master: force added [N]")
        ax.plot(t, np.asarray(r["slave_pc.v_pc"]) * 1e3, lw=0.8, label="slave: velocity added [mm/s]")
        ax.set_title("(d) PC action", loc="left", fontsize=9)
        ax.set_xlabel("time [s]")
        for ax in axes[:, col]:
            ax.legend(fontsize=7, loc="upper right")
            ax.grid(True, lw=0.3)
    paths = []
    for fmt in formats:
        path = Path(f"{path_stem}.{fmt}")
        fig.savefig(path, dpi=110)
        paths.append(path)
    plt.close(fig)
    return paths


FIGURE_LABELS = ("10 ms", "50 ms", "200 ms", "50 ms, 10 % loss")


def study(models_dir: Path | str, out_dir: Path | str, *, cases: Sequence[TeleopCase] = STUDY_CASES,
          controller: str = "python", progress=None) -> tuple[list[dict], list[Path]]:
    """Run every case, write ``teleop.csv``, ``teleop.md`` and the figures into ``out_dir``.

    Returns ``(rows, written paths)``.
    """
    from tdpa.master.results import write_table

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows, results = [], {}
    for case in cases:
        r = run_case(case, models_dir, controller=controller)
        results[(case.label, case.tdpa)] = (case, r)
        rows.append(case_metrics(case, r))
        if progress:
            progress(rows[-1])
    written = [write_table(out_dir / "teleop.csv", METRIC_COLUMNS, rows)]
    md = out_dir / "teleop.md"
    md.write_text(format_table(rows))
    written.append(md)
    for label in FIGURE_LABELS:
        if (label, False) in results and (label, True) in results:
            stem = out_dir / ("teleop-" + label.replace(" ", "").replace(",", "-").replace("%", "pc"))
            written += figure(*results[(label, False)], *results[(label, True)], stem)
    return rows, written
