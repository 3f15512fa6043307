"""The teleoperator's FMUs on the build side: their parameter tables and their readmes
(:func:`tdpa.teleop_models.build_teleop_fmus` builds them).

``TwoPortController`` (one side of the two-port TDPA, ``side`` = 0 master, 1 slave),
``DelayChannel`` (delay, jitter and loss in both directions) and ``SlaveWall`` (the slave robot
with its local controller and a stiff wall). The master side of the teleoperator is the
``ExcaliburWall`` FMU with its virtual wall switched off (``k_wall = 0``): the same device and
hand model as the haptic loop, one source of truth.
"""
from __future__ import annotations

from pathlib import Path

from tdpa.fmu_src import tdpa_channel_core as channel_core
from tdpa.fmu_src import tdpa_slave_core as slave_core
from tdpa.fmu_src import tdpa_twoport_core as twoport_core

__all__ = ["CORES", "parameter_specs", "readme_text", "write_teleop_readmes"]

CORES = {"TwoPortController": twoport_core, "DelayChannel": channel_core, "SlaveWall": slave_core}

_SUMMARY = {
    "TwoPortController": [
        "One side of the two-port time domain passivity control of a delayed communication channel",
        "(Ryu & Preusche, ICRA 2007; Ryu, Artigas & Preusche, Mechatronics 2010), velocity-force",
        "architecture. `side = 0`: the master side, an impedance-type PC that modifies the force the",
        "master device displays (`f' = f + a v`); `side = 1`: the slave side, an admittance-type PC that",
        "modifies the velocity command (`v' = v - b f`, `b >= 0`). Power is counted positive into the",
        "channel: `f v` at the master port, `-f v` at the slave port.",
        "",
        "Each `fmi2DoStep` is one sample (`dT` = the communication step): hold the largest peer input",
        "energy received (`E_peer`), observe `W = E_peer - E_out(n-1) - dT max(-P, 0)`, and when `W < 0`",
        "dissipate the deficit (at most this sample's output); then split the port's power after the",
        "PC into `E_in` (send it to the peer) and `E_out`. Without limits `E_out <= E_peer` at every",
        "sample; with `f_max`/`a_max` (master) or `v_max`/`b_max` (slave) `E_out - E_peer <=",
        "E_undelivered`, and `E_owed` reports the shortfall now. Equations: `tdpa_twoport_core.py`.",
    ],
    "DelayChannel": [
        "The communication channel of a teleoperator, both directions in one FMU: forward the master's",
        "velocity and input energy, backward the slave's force and input energy. Each sample (the",
        "communication step, which must equal `dt`) sends one packet each way; a packet is lost with",
        "probability `loss`, else arrives after `delay + delay_variation sin(2 pi t / delay_period) +",
        "jitter u` rounded to samples (`u` uniform in [0, 1)). The receiver holds the newest packet that",
        "has arrived (an older one arriving late is dropped). Loss and jitter come from a counter-based",
        "generator of `seed`: the same parameters give the same run, and a restored FMU state repeats it.",
        "The packets in flight sit in a ring buffer of `max delay / dt + 1` slots, bounded by",
        f"{channel_core.MAX_DELAY_SAMPLES} samples and {channel_core.MAX_DELAY} s.",
    ],
    "TwoPortControllerNative": [
        "The TwoPortController in C99 (`fmu_src/native/twoport/model.c`, a line-for-line mirror of",
        "`tdpa_twoport_core.py`) on the project's model-independent native FMI 2.0 glue: the same",
        "variables, the same parameters and messages, the same numbers bit for bit, no Python needed.",
        "The FMU carries its sources (`sources/`, C99) and a linux64 binary.",
    ],
    "SlaveWall": [
        "A 1-DOF slave robot with its local position-velocity controller, in contact with a stiff wall.",
        "The controller integrates the velocity command into a position command `x_d` and applies",
        "`f = clip(kp (x_d - x) + kd (v_cmd - v), f_max)`, held over the step; the slave",
        "`m dv/dt = f - b v - f_env` with the unilateral wall `f_env = max(0, k_env (x - x_env) + b_env v)`",
        "inside it, integrated with RK4 sub-steps. `f` is the force sent back to the master.",
    ],
}


def parameter_specs(name: str) -> tuple:
    """The ``PARAMETER_SPECS`` table of teleoperator FMU ``name``."""
    return CORES[name.removesuffix("Native")].PARAMETER_SPECS


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return f"{value:g}" if isinstance(value, float) else str(value)


def readme_text(name: str) -> str:
    """``models/<name>/readme.md``: what the FMU is and its variables (from the adapter)."""
    from tdpa.build.common import load_adapter

    adapter = load_adapter(name.removesuffix("Native"))
    defaults = {s.name: s.default for s in parameter_specs(name)}
    rows = [(n, kind, causality, unit, description,
             _fmt(defaults[n]) if causality == "parameter" else ("0" if causality == "input" else ""))
            for n, kind, causality, unit, description in adapter.VARIABLES]
    table = ["| Variable | Causality | Type | Unit | Start | Description |", "|---|---|---|---|---|---|"]
    table += [f"| `{n}` | {causality} | {kind} | {unit if kind == 'Real' else ''} | {start} | "
              f"{description.replace('|', chr(92) + '|')} |" for n, kind, causality, unit, description, start in rows]
    return "\n".join([f"# {name}", "", *_SUMMARY[name], "", "## Variables", "", *table, ""])


def write_teleop_readmes(out_dir: Path | str = "models", *, names=None) -> dict[str, Path]:
    """Write ``out_dir/<name>/readme.md`` for each teleoperator FMU (or ``names``)."""
    names = tuple(CORES) if names is None else tuple(names)
    written = {}
    for n in names:
        path = Path(out_dir) / n / "readme.md"
        path.parent.mkdir(parents=True, exist_ok=True)
        text = readme_text(n)
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
        written[n] = path
    return written
