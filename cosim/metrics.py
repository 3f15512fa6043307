"""Metrics of one closed-loop run, computed from the recorded columns.

Every function takes plain NumPy arrays (one value per communication point, row 0 = t0) so the
same code serves the master's results, the pure-core reference loop, the tests and the sweeps.
Column names used by :func:`run_metrics`: ``time``, ``plant.in_contact``, ``plant.f_ve``,
``plant.f_applied``, ``plant.x_true``, ``controller.f_pc``, ``controller.E_obs``,
``controller.E_pc``, ``controller.reset_count``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = [
    "EPISODE_GAP_S",
    "SETTLE_WINDOW_S",
    "SETTLE_FORCE_PTP_N",
    "PC_ONSET_FORCE_N",
    "contact_episodes",
    "settled",
    "stable_contact_time",
    "pc_onset_index",
    "episode_of",
    "free_motion_pc_energy",
    "RunMetrics",
    "run_metrics",
    "pc_onset_advance",
]

EPISODE_GAP_S = 0.002  # contact episodes separated by at least this much no-contact time
SETTLE_WINDOW_S = 0.5  # the final window in which a settled contact must be continuous
SETTLE_FORCE_PTP_N = 1.0  # peak-to-peak wall force allowed in that window (one encoder count
                          # at 90 kN/m is 0.72 N, so this tolerates encoder chatter only)
PC_ONSET_FORCE_N = 0.5  # PC force that counts as "the PC operates" (half the 1 N friction
                        # compensation, far above rounding)


def contact_episodes(in_contact: np.ndarray, time: np.ndarray, *, gap_s: float = EPISODE_GAP_S) -> list[tuple[int, int]]:
    """Contact episodes as ``(first_row, last_row)`` pairs, inclusive.

    A contact episode is a maximal run of contact samples in which no gap of non-contact samples
    lasts ``gap_s`` or longer (the gap's duration is measured between the last contact sample
    before it and the first after it, minus one sample), so single-sample encoder chatter at the
    surface does not count as a bounce. The number of episodes is the bounce count.
    """
    rows = np.flatnonzero(np.asarray(in_contact, dtype=bool))
    if rows.size == 0:
        return []
    t = np.asarray(time, dtype=float)
    # a break between consecutive contact rows i < j when the non-contact time t[j-1]-t[i] >= gap
    gaps = t[rows[1:] - 1] - t[rows[:-1]]
    breaks = np.flatnonzero((rows[1:] - rows[:-1] > 1) & (gaps >= gap_s - 1e-12))
    starts = np.concatenate(([rows[0]], rows[breaks + 1]))
    ends = np.concatenate((rows[breaks], [rows[-1]]))
    return [(int(a), int(b)) for a, b in zip(starts, ends)]


def settled(in_contact: np.ndarray, f_ve: np.ndarray, time: np.ndarray, *,
            window_s: float = SETTLE_WINDOW_S, force_ptp_N: float = SETTLE_FORCE_PTP_N) -> bool:
    """True when the device is in contact at every sample of the last ``window_s`` and the wall
    force's peak-to-peak value over that window is below ``force_ptp_N``."""
    t = np.asarray(time, dtype=float)
    win = t >= t[-1] - window_s + 1e-12
    if t[-1] - t[0] < window_s:
        return False
    c = np.asarray(in_contact, dtype=bool)[win]
    f = np.asarray(f_ve, dtype=float)[win]
    return bool(c.all() and np.ptp(f) < force_ptp_N)


def stable_contact_time(episodes: list[tuple[int, int]], is_settled: bool, time: np.ndarray) -> float | None:
    """Start time of the last contact episode when the run settled in it (else None)."""
    if not is_settled or not episodes:
        return None
    return float(time[episodes[-1][0]])


def pc_onset_index(f_pc: np.ndarray, in_contact: np.ndarray, *, first_row: int = 0,
                   force_N: float = PC_ONSET_FORCE_N) -> int | None:
    """First row at or after ``first_row`` where the device is in contact and ``|f_pc| >= force_N``.

    Contact is required because the PC also acts in free motion once the PO is drained (it then
    cancels the friction compensation: the paper's "viscous feeling"); that is measured
    separately by :func:`free_motion_pc_energy`.
    """
    f = np.abs(np.asarray(f_pc, dtype=float))
    c = np.asarray(in_contact, dtype=bool)
    hit = np.flatnonzero((f >= force_N) & c)
    hit = hit[hit >= first_row]
    return int(hit[0]) if hit.size else None


def episode_of(row: int | None, episodes: list[tuple[int, int]]) -> int | None:
    """1-based index of the episode containing ``row`` (None when outside every episode)."""
    if row is None:
        return None
    for i, (a, b) in enumerate(episodes, start=1):
        if a <= row <= b:
            return i
    return None


def free_motion_pc_energy(E_pc: np.ndarray, in_contact: np.ndarray) -> float:
    """Energy [J] the PC dissipated in samples taken out of contact: the sum of the increments of
    the PC's cumulative dissipation ``E_pc`` over rows where the device is not in contact."""
    dE = np.diff(np.asarray(E_pc, dtype=float), prepend=0.0)
    return float(dE[~np.asarray(in_contact, dtype=bool)].sum())


@dataclass(frozen=True)
class RunMetrics:
    """The metrics of one run (times in s, energies in J, forces in N, lengths in m).

    bounces: number of contact episodes (:func:`contact_episodes`).
    first_contact_s: time of the first contact sample (None: never touched).
    settled: :func:`settled`.
    stable_contact_s: :func:`stable_contact_time`.
    pc_onset_s / pc_onset_bounce: :func:`pc_onset_index` from the first contact on, its time and
        the 1-based episode it falls in.
    passive_bounces: number of leading episodes at whose end the PO is still >= 0 (the paper's
        "the initial two bounces were passive").
    peak_force_N: maximum |f_applied| (after saturation).
    max_penetration_m: maximum of x_true - x_wall.
    free_motion_pc_energy_J: :func:`free_motion_pc_energy`.
    resets: final value of the controller's reset counter (reset episodes).
    po_end_of_episode_J: the PO value at the last sample of each episode.
    """

    bounces: int
    first_contact_s: float | None
    settled: bool
    stable_contact_s: float | None
    pc_onset_s: float | None
    pc_onset_bounce: int | None
    passive_bounces: int
    peak_force_N: float
    max_penetration_m: float
    free_motion_pc_energy_J: float
    resets: int
    po_end_of_episode_J: tuple[float, ...]

    def as_dict(self) -> dict:
        d = asdict(self)
        d["po_end_of_episode_J"] = list(self.po_end_of_episode_J)
        return d

    def scalars(self) -> dict:
        """The scalar metrics (for tidy tables)."""
        d = self.as_dict()
        d.pop("po_end_of_episode_J")
        return d


def run_metrics(result, *, x_wall_m: float = 0.0) -> RunMetrics:
    """All metrics of one run from a structured array (or mapping) with the columns listed in
    the module docstring."""
    t = np.asarray(result["time"], dtype=float)
    contact = np.asarray(result["plant.in_contact"], dtype=bool)
    f_ve = np.asarray(result["plant.f_ve"], dtype=float)
    E = np.asarray(result["controller.E_obs"], dtype=float)
    eps = contact_episodes(contact, t)
    is_settled = settled(contact, f_ve, t)
    first = eps[0][0] if eps else None
    onset = pc_onset_index(result["controller.f_pc"], contact, first_row=first) if first is not None else None
    po_end = tuple(float(E[b]) for a, b in eps)
    passive = next((i for i, e in enumerate(po_end) if e < 0.0), len(po_end))
    return RunMetrics(
        bounces=len(eps),
        first_contact_s=float(t[first]) if first is not None else None,
        settled=is_settled,
        stable_contact_s=stable_contact_time(eps, is_settled, t),
        pc_onset_s=float(t[onset]) if onset is not None else None,
        pc_onset_bounce=episode_of(onset, eps),
        passive_bounces=passive,
        peak_force_N=float(np.max(np.abs(np.asarray(result["plant.f_applied"], dtype=float)))),
        max_penetration_m=float(np.max(np.asarray(result["plant.x_true"], dtype=float) - x_wall_m)),
        free_motion_pc_energy_J=free_motion_pc_energy(result["controller.E_pc"], contact),
        resets=int(np.asarray(result["controller.reset_count"])[-1]),
        po_end_of_episode_J=po_end,
    )


def pc_onset_advance(later: RunMetrics, earlier: RunMetrics) -> float | None:
    """How much sooner [s] the PC starts in run ``earlier`` than in run ``later``
    (``later.pc_onset_s - earlier.pc_onset_s``); None when either run has no onset."""
    if later.pc_onset_s is None or earlier.pc_onset_s is None:
        return None
    return later.pc_onset_s - earlier.pc_onset_s
