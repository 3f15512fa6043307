"""Linear stability of the sampled virtual wall on the Excalibur plant (no PC).

Not bundled into the FMU (it needs numpy); the tests, the readme and the parameter choice use it.

The linearised plant is the rigid hand + device of :mod:`tdpa_excalibur_core` without Coulomb
friction or quantisation::

    m x'' + b x' + k_hand x = -u,   m = m_device + m_hand,  b = b_device + b_hand

with ``u`` held over each sample (ZOH) and computed from the sampled position ``d`` samples
earlier: ``u_k = K x_{k-d} + B (x_{k-d} - x_{k-d-1}) / T`` (a *bilateral* spring-damper wall,
the linearisation of the unilateral wall in sustained contact). The wall is stable when every
eigenvalue of the closed-loop sampled system lies inside the unit circle. For small ``k_hand``
the limit tends to Colgate & Schenkel's ``K_max = 2 (b - |B|) / T`` at ``d = 0``.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm
from tdpa.fmu_src.tdpa_excalibur_core import ExcaliburParams

__all__ = ["closed_loop_matrix", "spectral_radius", "stability_limit_N_per_m"]


def closed_loop_matrix(*, mass_kg: float, damping_N_s_per_m: float, hand_stiffness_N_per_m: float,
                       wall_stiffness_N_per_m: float, wall_damping_N_s_per_m: float = 0.0,
                       sample_time_s: float = 1e-3, delay_samples: int = 0) -> np.ndarray:
    """State-transition matrix of the sampled loop; state ``[x_k, v_k, x_{k-1}, ..., x_{k-d-1}]``."""
    m, b, kh, K, B, T = (mass_kg, damping_N_s_per_m, hand_stiffness_N_per_m,
                         wall_stiffness_N_per_m, wall_damping_N_s_per_m, sample_time_s)
    if m <= 0 or T <= 0:
        raise ValueError(f"mass_kg = {m!r} and sample_time_s = {T!r} must be > 0")
    a = np.array([[0.0, 1.0, 0.0], [-kh / m, -b / m, -1.0 / m], [0.0, 0.0, 0.0]])
    e = expm(a * T)  # ZOH: [[phi, gamma], [0, 1]] = exp([[A, B], [0, 0]] T)
    phi, gam = e[:2, :2], e[:2, 2]
    d = int(delay_samples)
    n = 2 + d + 1  # x, v, then x_{k-1} ... x_{k-d-1}
    M = np.zeros((n, n))
    M[:2, :2] = phi
    # u_k from x_{k-d} and x_{k-d-1}; index of x_{k-j} is 0 for j = 0, else 1 + j

    def idx(j: int) -> int:
        return 0 if j == 0 else 1 + j

    # x_{k+1} = phi z_k + gam u_k (gam carries the -1/m), u_k = (K + B/T) x_{k-d} - (B/T) x_{k-d-1}
    M[:2, idx(d)] += gam * (K + B / T)
    M[:2, idx(d + 1)] -= gam * (B / T)
    # shift register of past positions
    M[2, 0] = 1.0
    for j in range(2, d + 2):
        M[1 + j, j] = 1.0
    return M


def spectral_radius(**kw) -> float:
    return float(max(abs(np.linalg.eigvals(closed_loop_matrix(**kw)))))


def _linear_kw(p: ExcaliburParams, sample_time_s: float) -> dict:
    return dict(mass_kg=p.total_mass_kg, damping_N_s_per_m=p.total_damping_N_s_per_m,
                hand_stiffness_N_per_m=p.k_hand,
                wall_damping_N_s_per_m=p.b_wall, sample_time_s=sample_time_s,
                delay_samples=p.delay_samples)


def stability_limit_N_per_m(p: ExcaliburParams | None = None, *, sample_time_s: float = 1e-3,
                            upper_N_per_m: float = 1e8, rel_tol: float = 1e-9) -> float:
    """Largest wall stiffness for which the linearised sampled loop is stable (bisection).

    Args:
        p: plant parameters (defaults: the paper's setup); only mass, damping, hand stiffness,
           wall damping and computational delay matter.
        sample_time_s: the sample time T.
        upper_N_per_m: upper end of the search.
        rel_tol: relative tolerance of the bisection.
    """
    p = p or ExcaliburParams()
    kw = _linear_kw(p, sample_time_s)
    lo, hi = 0.0, float(upper_N_per_m)
    if spectral_radius(wall_stiffness_N_per_m=1e-6 * hi, **kw) >= 1.0:
        return 0.0  # unstable even with a negligible wall (e.g. negative damping)
    while hi - lo > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        if spectral_radius(wall_stiffness_N_per_m=mid, **kw) < 1.0:
            lo = mid
        else:
            hi = mid
    return lo
