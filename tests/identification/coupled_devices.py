"""Simulated N-axis masters for the coupled identification's tests: an exact zero-order-hold simulation
of a :class:`sysid.coupled.CoupledModel` behind a delay per axis, with the paper's noise and quantisation.

The force on axis j reaches the master tau_j later; over the period [kT, (k+1)T) the applied force is
u[k - d - 1] for the first eps T and u[k - d] for the rest (tau = (d + eps) T), so

    x[k+1] = Ad x[k] + sum_j (B1_j u_j[k - d_j - 1] + B2_j u_j[k - d_j]),
    B2 = Gamma((1 - eps) T),  B1 = e^{A (1 - eps) T} Gamma(eps T),  Gamma(h) = int_0^h e^{As} ds B,

run in modal coordinates with ``scipy.signal.lfilter`` (one first-order recursion per mode), position
sampled at kT before force k acts. Noise (the default testbed's, ``data/README.md``): the force is
quantised to the DAC's 5 mN and 3 mN rms of actuator noise is added before the master; the position
is rounded to the encoder's 1 um. The log holds the commanded force.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from sysid.coupled import CoupledModel
from sysid.sampled import zoh_matrices

PAPER_NOISE = {"force_resolution": 5e-3, "actuator_noise": 3e-3, "encoder_resolution": 1e-6}


@dataclass(frozen=True)
class Device:
    """A coupled master with a delay [s] per input axis and a polarity per output axis."""

    model: CoupledModel
    delays_s: tuple[float, ...] = ()
    polarity: tuple[int, ...] = ()

    @property
    def n_axes(self) -> int:
        return self.model.n_axes


def simulate(device: Device, force: np.ndarray, fs_hz: float, *, rng: np.random.Generator | None = None,
             noise: dict | None = None, output: str = "position") -> np.ndarray:
    """The logged position (samples, N) of ``device`` played ``force`` (samples, N) at ``fs_hz``
    (``output="velocity"``: the velocity, sampled as the position is, and rounded to the encoder's step in m/s)."""
    noise = PAPER_NOISE if noise is None else noise
    u = np.asarray(force, dtype=float)
    if noise["force_resolution"] > 0:
        u = noise["force_resolution"] * np.round(u / noise["force_resolution"])
    if noise["actuator_noise"] > 0:
        assert rng is not None
        u = u + noise["actuator_noise"] * rng.standard_normal(u.shape)
    A, B, C, _ = device.model.state_space()
    n = device.n_axes
    if output == "velocity":
        C = np.hstack([np.zeros((n, n)), np.eye(n)])
    T = 1.0 / fs_hz
    delays = device.delays_s or (0.0,) * n
    Ad = zoh_matrices(A, B, T)[0]
    lam, V = np.linalg.eig(Ad)
    drive = np.zeros((u.shape[0], lam.size), dtype=complex)
    for j in range(n):
        d, eps = divmod(delays[j] / T, 1.0)
        e_late, gamma_late = zoh_matrices(A, B[:, [j]], (1.0 - eps) * T)
        gamma_early = zoh_matrices(A, B[:, [j]], eps * T)[1]
        b1, b2 = np.linalg.solve(V, e_late @ gamma_early)[:, 0], np.linalg.solve(V, gamma_late)[:, 0]
        now = np.concatenate([np.zeros(int(d)), u[:, j]])[: u.shape[0]]
        before = np.concatenate([[0.0], now[:-1]])
        drive += now[:, None] * b2[None, :] + before[:, None] * b1[None, :]
    modal = np.stack([lfilter([0.0, 1.0], [1.0, -lam[m]], drive[:, m]) for m in range(lam.size)], axis=1)
    x = np.real(modal @ (C @ V).T)
    if device.polarity:
        x = x * np.asarray(device.polarity, dtype=float)[None, :]
    res = noise["encoder_resolution"]
    return res * np.round(x / res) if res > 0 else x


def coupled_device(level_db: float, *, rng: np.random.Generator, n_axes: int = 3) -> CoupledModel:
    """A master of ``n_axes`` axes whose strongest off-diagonal entry is ``level_db`` below the
    diagonal (:func:`coupling_db` over 20-200 Hz, within 0.1 dB).

    Masses 0.08-0.25 kg, modes 40-120 Hz, modal damping ratios 0.02-0.08; the mode shapes are the
    axes turned by an angle about a random axis: M = diag(m), K = M^1/2 Q diag(w^2) Q^T M^1/2, B
    the same with 2 zeta w plus a random non-proportional part, Q = expm(angle S) for a random
    skew-symmetric S of unit norm; the smallest angle that reaches the level, found by bisection.
    """
    from scipy.linalg import expm

    m = rng.uniform(0.08, 0.25, n_axes)
    w = 2 * np.pi * np.sort(rng.uniform(40.0, 120.0, n_axes))
    zeta = rng.uniform(0.02, 0.08, n_axes)
    S = rng.standard_normal((n_axes, n_axes))
    S = (S - S.T) / np.linalg.norm(S - S.T, 2)
    extra = rng.uniform(-0.2, 0.2, (n_axes, n_axes))
    root = np.diag(np.sqrt(m))
    band = np.geomspace(20.0, 200.0, 200)

    def device(angle):
        Q = expm(angle * S)
        K = root @ Q @ np.diag(w**2) @ Q.T @ root
        B = root @ Q @ np.diag(2 * zeta * w) @ Q.T @ root
        B = B + 0.1 * np.diag(np.sqrt(np.diag(B))) @ (extra + extra.T) @ np.diag(np.sqrt(np.diag(B)))
        return CoupledModel(np.diag(m), 0.5 * (B + B.T), 0.5 * (K + K.T))

    def level(angle):
        db = coupling_db(device(angle), band)
        return db[~np.eye(n_axes, dtype=bool)].max()

    grid = np.linspace(1e-4, 1.5, 31)
    levels = np.array([level(a) for a in grid])
    above = np.flatnonzero(levels >= level_db)
    if levels[0] >= level_db or not above.size:  # this draw's modes cannot reach the level: draw again
        return coupled_device(level_db, rng=rng, n_axes=n_axes)
    lo, hi = grid[above[0] - 1], grid[above[0]]
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if level(mid) < level_db else (lo, mid)
    return device(0.5 * (lo + hi))


def coupling_db(model: CoupledModel, f_hz: np.ndarray) -> np.ndarray:
    """Each entry's median |G_ij| / sqrt(|G_ii| |G_jj|) over ``f_hz`` [dB], (N, N), the diagonal 0."""
    g = np.abs(model.response(f_hz))
    d = np.sqrt(np.einsum("kii->ki", g)[:, :, None] * np.einsum("kjj->kj", g)[:, None, :])
    return 20 * np.log10(np.median(g / d, axis=0))
