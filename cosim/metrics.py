"""Metrics of one closed-loop run, computed from the recorded columns.

Every function takes plain NumPy arrays (one value per communication point, row 0 = t0) so the
same code serves the master's results, the pure-core reference loop, the tests and the sweeps.
Each function's docstring quotes the sentence of Kim & Hannaford (2001), Section IV, it measures.

Several quantities of the paper can be counted in more than one way (what is "a bounce"? when does
"the PC begin to operate"?). Every definition is a function here; :class:`RunMetrics` holds the
*primary* one of each quantity, chosen from the paper's words (see :data:`PRIMARY`), and
:func:`definition_table` evaluates every definition at several thresholds for the sensitivity
table of the main job.

Column names used by :func:`run_metrics` (all in :data:`tdpa.loop.METRIC_INPUTS`, so a sweep's cheap
recording gives the same metrics): ``time``, ``plant.in_contact``, ``plant.f_ve``,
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
    "VISIBLE_FRACTION",
    "FLIGHT_HEIGHT_M",
    "PRIMARY",
    "contact_episodes",
    "visible_bounces",
    "force_pulses",
    "bounces_before",
    "settled",
    "stable_contact_time",
    "pc_onset_index",
    "pc_onset_relative_index",
    "po_negative_index",
    "episode_of",
    "po_end_of_episodes",
    "passive_bounces_by_rise",
    "passive_bounces_by_sign",
    "resets_after_bounces",
    "free_motion_pc_energy",
    "free_motion_pc_activity",
    "RunMetrics",
    "run_metrics",
    "pc_onset_advance",
    "definition_table",
]

EPISODE_GAP_S = 0.002  # contact episodes separated by at least this much no-contact time
SETTLE_WINDOW_S = 0.5  # the final window in which a settled contact must be continuous
SETTLE_FORCE_PTP_N = 1.0  # peak-to-peak wall force allowed in that window (one encoder count
                          # at 90 kN/m is 0.72 N, so this tolerates encoder chatter only)
PC_ONSET_FORCE_N = 0.5  # PC force that counts as "the PC operates" (half the 1 N friction
                        # compensation, far above rounding)
# What a reader sees on a plot scaled to its largest excursion: a pulse of a tenth of the axis
# height. Used for both visual readings (force pulses in panel b, PC force in panel d).
VISIBLE_FRACTION = 0.10
FLIGHT_HEIGHT_M = 1e-4  # a flight visible in the position panel: 0.1 mm (12 encoder counts)

# quantity -> (primary definition, the paper's words it follows)
PRIMARY: dict[str, tuple[str, str]] = {
    "bounces": (f"force pulses >= {VISIBLE_FRACTION:.0%} of the first peak",
                '"a stable contact was achieved with about 13 bounces (Fig. 5b)" and "about 8 '
                'bounces (Fig. 6b)": the paper counts them in panel (b), the force plot, where Fig. 4 '
                'shows the oscillation "observable as force pulses (Fig. 4b)"'),
    "passive bounces": ("PO rise over each contact + flight cycle",
                        '"the initial two bounces were passive, but after the third bounce the system '
                        'gets active": passive is a property of each bounce, the energy that flowed in '
                        'over it (Definition 1 over that interval), not of the running sum'),
    "PC onset": (f"first abs(f_pc) >= {VISIBLE_FRACTION:.0%} of its peak",
                 '"After eight bounces, the PC began to operate (Fig. 5d)": read off panel (d), the '
                 'PC force plot'),
}


def contact_episodes(in_contact: np.ndarray, time: np.ndarray, *,
                     gap_s: float = EPISODE_GAP_S) -> list[tuple[int, int]]:
    """Contact episodes as ``(first_row, last_row)`` pairs, inclusive.

    Measures the contacts of "the PO ... grew to more and more negative values with each
    contact" (Fig. 4). A contact episode is a maximal run of contact samples in which no gap of
    non-contact samples lasts ``gap_s`` or longer (the gap's duration is measured between the last
    contact sample before it and the first after it, minus one sample), so single-sample encoder
    chatter at the surface does not count as a separate contact.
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
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def visible_bounces(episodes: list[tuple[int, int]], x: np.ndarray, *, x_wall_m: float = 0.0,
                    height_m: float = FLIGHT_HEIGHT_M) -> list[tuple[int, int]]:
    """Bounces a reader sees in the position panel: contact episodes merged across every flight
    whose height away from the wall, ``max(x_wall - x)`` over the flight, stays below
    ``height_m``; each returned ``(first_row, last_row)`` is one visible bounce.

    Measures "a stable contact was achieved with about 13 bounces" read as the humps of the
    position plot (Fig. 5a).
    """
    if not episodes:
        return []
    depth = x_wall_m - np.asarray(x, dtype=float)  # > 0: away from the wall
    out = [episodes[0]]
    for (_a0, b0), (a1, b1) in zip(episodes[:-1], episodes[1:], strict=True):
        flight = depth[b0 + 1:a1]
        if flight.size and float(flight.max()) >= height_m:
            out.append((a1, b1))
        else:
            out[-1] = (out[-1][0], b1)
    return out


def force_pulses(episodes: list[tuple[int, int]], force: np.ndarray, *,
                 fraction: float = VISIBLE_FRACTION) -> list[tuple[int, int]]:
    """The contact episodes whose force peak ``max |force|`` is at least ``fraction`` of the first
    episode's: the pulses a reader counts in a force plot scaled to the first impact.

    Measures "a stable contact was achieved with about 13 bounces (Fig. 5b)" and "an oscillation
    observable as force pulses (Fig. 4b)".
    """
    if not episodes:
        return []
    f = np.abs(np.asarray(force, dtype=float))
    peaks = [float(f[a:b + 1].max()) for a, b in episodes]
    level = fraction * peaks[0]
    return [ep for ep, p in zip(episodes, peaks, strict=True) if p >= level]


def bounces_before(row: int | None, bounces: list[tuple[int, int]]) -> int | None:
    """Number of bounces that ended before ``row`` (None when ``row`` is None).

    Measures "After eight bounces, the PC began to operate" (Fig. 5).
    """
    if row is None:
        return None
    return sum(1 for _a, b in bounces if b < row)


def settled(in_contact: np.ndarray, f_ve: np.ndarray, time: np.ndarray, *,
            window_s: float = SETTLE_WINDOW_S, force_ptp_N: float = SETTLE_FORCE_PTP_N) -> bool:
    """True when the device is in contact at every sample of the last ``window_s`` and the wall
    force's peak-to-peak value over that window is below ``force_ptp_N``.

    Measures "a stable contact was achieved" (Figs. 5, 6) and its negation, "the contact was
    unstable, resulting in an oscillation observable as force pulses" (Fig. 4).
    """
    t = np.asarray(time, dtype=float)
    win = t >= t[-1] - window_s + 1e-12
    if t[-1] - t[0] < window_s:
        return False
    c = np.asarray(in_contact, dtype=bool)[win]
    f = np.asarray(f_ve, dtype=float)[win]
    return bool(c.all() and np.ptp(f) < force_ptp_N)


def stable_contact_time(episodes: list[tuple[int, int]], is_settled: bool, time: np.ndarray) -> float | None:
    """Start time of the last contact episode when the run settled in it (else None).

    Measures "the contact transient is shorter" (Fig. 6 against Fig. 5).
    """
    if not is_settled or not episodes:
        return None
    return float(time[episodes[-1][0]])


def pc_onset_index(f_pc: np.ndarray, in_contact: np.ndarray, *, first_row: int = 0,
                   force_N: float = PC_ONSET_FORCE_N) -> int | None:
    """First row at or after ``first_row`` where the device is in contact and ``|f_pc| >= force_N``.

    Measures "After eight bounces, the PC began to operate" with an absolute force level.
    Contact is required because the PC also acts in free motion once the PO is drained (it then
    cancels the 1 N friction compensation: the paper's "viscous feeling"), which is measured
    separately by :func:`free_motion_pc_activity`.
    """
    f = np.abs(np.asarray(f_pc, dtype=float))
    c = np.asarray(in_contact, dtype=bool)
    hit = np.flatnonzero((f >= force_N) & c)
    hit = hit[hit >= first_row]
    return int(hit[0]) if hit.size else None


def pc_onset_relative_index(f_pc: np.ndarray, *, first_row: int = 0,
                            fraction: float = VISIBLE_FRACTION) -> int | None:
    """First row at or after ``first_row`` where ``|f_pc|`` reaches ``fraction`` of its peak over
    the run (None when the PC never acts).

    Measures "After eight bounces, the PC began to operate (Fig. 5d)" as a reader sees it in the
    PC force panel, whose scale is set by the largest PC force.
    """
    f = np.abs(np.asarray(f_pc, dtype=float))
    peak = float(f.max()) if f.size else 0.0
    if peak <= 0.0:
        return None
    hit = np.flatnonzero(f[first_row:] >= fraction * peak)
    return int(hit[0]) + first_row if hit.size else None


def po_negative_index(E_obs: np.ndarray, *, first_row: int = 0, pc_enabled: bool = True) -> int | None:
    """First row at or after ``first_row`` where the PO is negative, when the PC is enabled
    (None without PC: then nothing operates).

    Measures "the PC began to operate ... when all the energy accumulated in the PO was
    dissipated" (Fig. 5 caption): the PC's damping law acts exactly when ``E_obs < 0``.
    """
    if not pc_enabled:
        return None
    hit = np.flatnonzero(np.asarray(E_obs, dtype=float)[first_row:] < 0.0)
    return int(hit[0]) + first_row if hit.size else None


def episode_of(row: int | None, episodes: list[tuple[int, int]]) -> int | None:
    """1-based index of the episode containing ``row`` (None when outside every episode).

    Measures in which bounce something happens ("after the third bounce the system gets active").
    """
    if row is None:
        return None
    for i, (a, b) in enumerate(episodes, start=1):
        if a <= row <= b:
            return i
    return None


def po_end_of_episodes(E_obs: np.ndarray, episodes: list[tuple[int, int]]) -> list[float]:
    """The PO at the last sample of each episode [J].

    Measures "the passivity observer (Fig. 4c) was initially positive, but grew to more and more
    negative values with each contact".
    """
    E = np.asarray(E_obs, dtype=float)
    return [float(E[b]) for _a, b in episodes]


def passive_bounces_by_rise(E_obs: np.ndarray, episodes: list[tuple[int, int]]) -> int:
    """Number of leading bounces over which the PO did not fall: bounce ``i`` is its contact
    episode plus the flight after it (up to the row before the next episode, or the end), and it
    is passive when ``E(end of the cycle) - E(row before its contact) >= 0`` (the PO starts at 0).

    Measures "Note that the initial two bounces were passive, but after the third bounce the
    system gets active" (Fig. 4) and "Again the first bounce can be seen to behave passively"
    (Fig. 5), with passivity (Definition 1) applied to each bounce's interval.
    """
    E = np.asarray(E_obs, dtype=float)
    n = 0
    for i, (a, _b) in enumerate(episodes):
        end = episodes[i + 1][0] - 1 if i + 1 < len(episodes) else E.size - 1
        before = float(E[a - 1]) if a > 0 else 0.0
        if float(E[end]) - before < 0.0:
            break
        n += 1
    return n


def passive_bounces_by_sign(E_obs: np.ndarray, episodes: list[tuple[int, int]]) -> int:
    """Number of leading episodes at whose last sample the PO is still >= 0.

    Measures "the initial two bounces were passive" read as "the PO had not yet turned
    negative" (Fig. 4c: "initially positive, but grew to more and more negative values").
    """
    po = po_end_of_episodes(E_obs, episodes)
    return next((i for i, e in enumerate(po) if e < 0.0), len(po))


def resets_after_bounces(reset_count: np.ndarray, bounces: list[tuple[int, int]]) -> list[int]:
    """1-based indices of the bounces after which the PO was reset: a reset episode starts (the
    reset counter rises) between the end of bounce ``i`` and the start of bounce ``i + 1`` (or
    the end of the run).

    Measures "the contact transient is shorter by resetting the energy accumulated in the PO
    after the first and second bounce" (Fig. 6 caption).
    """
    r = np.asarray(reset_count)
    out = []
    for i, (_a, b) in enumerate(bounces):
        end = bounces[i + 1][0] if i + 1 < len(bounces) else r.size - 1
        if r[end] > r[b]:
            out.append(i + 1)
    return out


def free_motion_pc_energy(E_pc: np.ndarray, in_contact: np.ndarray) -> float:
    """Energy [J] the PC dissipated in samples taken out of contact: the sum of the increments of
    the PC's cumulative dissipation ``E_pc`` over rows where the device is not in contact.

    Measures Table 1's "viscous feeling and PC on in free motion" as energy.
    """
    dE = np.diff(np.asarray(E_pc, dtype=float), prepend=0.0)
    return float(dE[~np.asarray(in_contact, dtype=bool)].sum())


def free_motion_pc_activity(f_pc: np.ndarray, in_contact: np.ndarray) -> tuple[float, float]:
    """``(percent, mean_N)``: the share of the out-of-contact samples in which the PC acts
    (``f_pc != 0``, i.e. its damping a(n) > 0) [%], and the mean ``|f_pc|`` over those samples
    [N]; ``(0.0, 0.0)`` when the device never leaves the wall.

    Measures Case 1: "we found a very sluggish feeling in free motion: the resetting was
    continuous and the PC was operating all the time".
    """
    f = np.abs(np.asarray(f_pc, dtype=float))[~np.asarray(in_contact, dtype=bool)]
    if f.size == 0:
        return 0.0, 0.0
    return float(100.0 * np.count_nonzero(f) / f.size), float(f.mean())


@dataclass(frozen=True)
class RunMetrics:
    """The metrics of one run (times in s, energies in J, forces in N, lengths in m), each
    quantity under its primary definition (:data:`PRIMARY`).

    bounces: :func:`force_pulses` at :data:`VISIBLE_FRACTION` of the first peak of ``f_applied``
        (the force of panel b).
    episodes: number of :func:`contact_episodes`.
    visible_bounces: :func:`visible_bounces` at :data:`FLIGHT_HEIGHT_M`.
    first_contact_s: time of the first contact sample (None: never touched).
    settled: :func:`settled`.
    stable_contact_s: :func:`stable_contact_time`.
    pc_onset_s: :func:`pc_onset_relative_index` from the first contact on, as a time.
    bounces_before_pc: :func:`bounces_before` the PC onset (primary bounces).
    po_at_pc_onset_J: the PO at the PC onset sample.
    passive_bounces: :func:`passive_bounces_by_rise`.
    passive_bounces_sign: :func:`passive_bounces_by_sign`.
    peak_force_N: maximum |f_applied| (after saturation).
    max_penetration_m: maximum of x_true - x_wall.
    free_motion_pc_energy_J: :func:`free_motion_pc_energy`.
    free_motion_pc_pct / free_motion_pc_mean_N: :func:`free_motion_pc_activity`.
    resets: final value of the controller's reset counter (reset episodes).
    resets_after_first_bounces: how many of bounces 1 and 2 a reset followed
        (:func:`resets_after_bounces`; the Fig. 6 caption says both).
    po_end_of_episode_J: :func:`po_end_of_episodes`.
    """

    bounces: int
    episodes: int
    visible_bounces: int
    first_contact_s: float | None
    settled: bool
    stable_contact_s: float | None
    pc_onset_s: float | None
    bounces_before_pc: int | None
    po_at_pc_onset_J: float | None
    passive_bounces: int
    passive_bounces_sign: int
    peak_force_N: float
    max_penetration_m: float
    free_motion_pc_energy_J: float
    free_motion_pc_pct: float
    free_motion_pc_mean_N: float
    resets: int
    resets_after_first_bounces: int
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


def _columns(result) -> dict[str, np.ndarray]:
    return {
        "t": np.asarray(result["time"], dtype=float),
        "contact": np.asarray(result["plant.in_contact"], dtype=bool),
        "f_ve": np.asarray(result["plant.f_ve"], dtype=float),
        "f_applied": np.asarray(result["plant.f_applied"], dtype=float),
        "x_true": np.asarray(result["plant.x_true"], dtype=float),
        "f_pc": np.asarray(result["controller.f_pc"], dtype=float),
        "E": np.asarray(result["controller.E_obs"], dtype=float),
        "E_pc": np.asarray(result["controller.E_pc"], dtype=float),
        "resets": np.asarray(result["controller.reset_count"]),
    }


def run_metrics(result, *, x_wall_m: float = 0.0) -> RunMetrics:
    """All metrics of one run from a structured array (or mapping) with the columns listed in
    the module docstring."""
    c = _columns(result)
    t, contact = c["t"], c["contact"]
    eps = contact_episodes(contact, t)
    pulses = force_pulses(eps, c["f_applied"])
    is_settled = settled(contact, c["f_ve"], t)
    first = eps[0][0] if eps else None
    onset = pc_onset_relative_index(c["f_pc"], first_row=first) if first is not None else None
    pct, mean_N = free_motion_pc_activity(c["f_pc"], contact)
    after = resets_after_bounces(c["resets"], pulses)
    return RunMetrics(
        bounces=len(pulses),
        episodes=len(eps),
        visible_bounces=len(visible_bounces(eps, c["x_true"], x_wall_m=x_wall_m)),
        first_contact_s=float(t[first]) if first is not None else None,
        settled=is_settled,
        stable_contact_s=stable_contact_time(eps, is_settled, t),
        pc_onset_s=float(t[onset]) if onset is not None else None,
        bounces_before_pc=bounces_before(onset, pulses),
        po_at_pc_onset_J=float(c["E"][onset]) if onset is not None else None,
        passive_bounces=passive_bounces_by_rise(c["E"], eps),
        passive_bounces_sign=passive_bounces_by_sign(c["E"], eps),
        peak_force_N=float(np.max(np.abs(c["f_applied"]))),
        max_penetration_m=float(np.max(c["x_true"] - x_wall_m)),
        free_motion_pc_energy_J=free_motion_pc_energy(c["E_pc"], contact),
        free_motion_pc_pct=pct,
        free_motion_pc_mean_N=mean_N,
        resets=int(c["resets"][-1]),
        resets_after_first_bounces=sum(1 for i in after if i <= 2),
        po_end_of_episode_J=tuple(po_end_of_episodes(c["E"], eps)),
    )


def pc_onset_advance(later: RunMetrics, earlier: RunMetrics) -> float | None:
    """How much sooner [s] the PC starts in run ``earlier`` than in run ``later``
    (``later.pc_onset_s - earlier.pc_onset_s``); None when either run has no onset.

    Measures "the PC operates about 200msec sooner after the initial contact" (Fig. 6 vs 5).
    """
    if later.pc_onset_s is None or earlier.pc_onset_s is None:
        return None
    return later.pc_onset_s - earlier.pc_onset_s


# thresholds of the sensitivity table (at least three values each)
FLIGHT_HEIGHTS_M: tuple[float, ...] = (0.05e-3, 0.1e-3, 0.2e-3, 0.5e-3)
PULSE_FRACTIONS: tuple[float, ...] = (0.05, 0.10, 0.20, 0.30)
ONSET_FORCES_N: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0)
ONSET_FRACTIONS: tuple[float, ...] = (0.05, 0.10, 0.20, 0.30)


def definition_table(result, *, x_wall_m: float = 0.0, pc_enabled: bool = True) -> list[dict]:
    """Every definition of every compared quantity on one run, at several thresholds.

    Returns rows ``{"quantity", "definition", "threshold", "value", "primary"}``: ``value`` is a
    count, a time [s] or None (never happens); the PC onsets come with the number of primary
    bounces completed before them as ``bounces_before``.
    """
    c = _columns(result)
    t, contact = c["t"], c["contact"]
    eps = contact_episodes(contact, t)
    first = eps[0][0] if eps else 0
    prim = force_pulses(eps, c["f_applied"])
    rows: list[dict] = []

    def add(quantity, definition, threshold, value, primary=False, **extra):
        rows.append({"quantity": quantity, "definition": definition, "threshold": threshold,
                     "value": value, "primary": primary, **extra})

    add("bounces", "contact episodes", f"gap >= {EPISODE_GAP_S * 1e3:g} ms", len(eps))
    for h in FLIGHT_HEIGHTS_M:
        add("bounces", "visible bounces (flight height)", f">= {h * 1e3:g} mm",
            len(visible_bounces(eps, c["x_true"], x_wall_m=x_wall_m, height_m=h)))
    for fr in PULSE_FRACTIONS:
        add("bounces", "force pulses (peak of f_applied)", f">= {fr:.0%} of the first",
            len(force_pulses(eps, c["f_applied"], fraction=fr)), primary=fr == VISIBLE_FRACTION)
    add("passive bounces", "PO rise over each contact + flight", "rise >= 0",
        passive_bounces_by_rise(c["E"], eps), primary=True)
    add("passive bounces", "PO sign at the end of each contact", "PO >= 0",
        passive_bounces_by_sign(c["E"], eps))

    def onset(definition, threshold, row, primary=False):
        add("PC onset", definition, threshold, None if row is None else float(t[row]), primary,
            bounces_before=bounces_before(row, prim))

    onset("first PO < 0 with the PC enabled", "E_obs < 0",
          po_negative_index(c["E"], first_row=first, pc_enabled=pc_enabled))
    for fN in ONSET_FORCES_N:
        onset("first abs(f_pc) in contact above a force", f">= {fN:g} N",
              pc_onset_index(c["f_pc"], contact, first_row=first, force_N=fN) if pc_enabled else None)
    for fr in ONSET_FRACTIONS:
        onset("first abs(f_pc) above a fraction of its peak", f">= {fr:.0%} of the peak",
              pc_onset_relative_index(c["f_pc"], first_row=first, fraction=fr) if pc_enabled else None,
              primary=fr == VISIBLE_FRACTION)
    return rows

