"""Start values for a reduced chain fit: a grid over the delay, the denominator solved linearly at each.

A delay's phase -w tau wraps many times over a band (1.2 ms at 1 kHz is 7.5 turns), so a local
solver started at tau = 0 finds the nearest wrap, not the delay. Here tau runs over a grid
0 .. tau_max with a step of ``COARSE_PHASE_RAD`` of phase at the band's top frequency; at each tau
the ETFE with the delay and the zero-order hold's half sample removed,
Y = G e^{s (tau + T/2)} (the assumed high-pass and low-pass corners divided out), is fitted by
1/D(s), D a quadratic (or a cubic: the mode times the drive pole) solved *linearly* from the
equation error |w (1 - Y D)| (Levy), re-weighted twice by 1/|D_prev| (Sanathanan-Koerner),
w = |Y|/sigma. Each tau is scored by the output error of e^{-s tau}/D against Y, the best three
coarse minima are refined tenfold, and the best minima become starts (a cubic is factored into
its real pole and its mode).
"""

from __future__ import annotations

import numpy as np

from sysid.identification.chain_fit import INACTIVE_LOWPASS_FACTOR, ChainData, Structure, max_delay_s

__all__ = ["COARSE_PHASE_RAD", "GRID_MAX_BINS", "reduced_starts"]

COARSE_PHASE_RAD = 0.25  # grid step: this much phase at the band's top frequency


GRID_MAX_BINS = 200  # the grid's fits use at most this many log-spaced bins


def reduced_starts(data: ChainData, structure: Structure, *, highpass_hz: float | None = None,
                   lowpass_hz: float | None = None, n_keep: int = 3) -> list[np.ndarray]:
    """Up to ``n_keep`` start vectors theta for a reduced ``structure`` (module docstring), best first.

    ``highpass_hz`` is the corner assumed for a structure with a high-pass (divided out of the data
    before the linear fits), ``lowpass_hz`` likewise the corner assumed for a structure with a sensor
    low-pass (default: ten times the band's top); the structure without delay gets one start, at tau = 0.
    """
    d = data.thinned(GRID_MAX_BINS)
    f, G, sigma = d.f_hz, d.response, d.sigma
    s = 2j * np.pi * f
    half = 0.5 / d.fs_hz if d.intersample == "zoh" else 0.0
    Y0 = G * np.exp(s * half)
    if structure.highpass and highpass_hz is not None:
        h = 2 * np.pi * highpass_hz
        Y0 = Y0 / (s / (s + h) if structure.highpass == 1 else s * s / (s * s + np.sqrt(2.0) * h * s + h * h))
    if structure.lowpass:
        lowpass_hz = lowpass_hz if lowpass_hz is not None else INACTIVE_LOWPASS_FACTOR * d.band_hz[1]
        w = 2 * np.pi * lowpass_hz
        Y0 = Y0 * ((1 + s / w) if structure.lowpass == 1 else (1 + np.sqrt(2.0) * s / w + (s / w) ** 2))
    weight = np.abs(Y0) / sigma
    degree = 3 if structure.pole else 2
    scored: dict[float, tuple[float, np.ndarray]] = {}

    def score(tau: float) -> float:
        if tau not in scored:
            Y = Y0 * np.exp(s * tau)
            a = _levy_denominator(f, Y, weight, degree)
            D = np.polyval(a[::-1], s)
            M = np.exp(-s * tau) / np.where(D == 0, 1e-300, D)
            scored[tau] = (float(np.sum(np.abs((M - Y0) / sigma * np.abs(Y0 / G)) ** 2)), a)
        return scored[tau][0]

    if structure.delay:
        step = COARSE_PHASE_RAD / (2 * np.pi * f[-1])
        taus = np.arange(0.0, max_delay_s(d.fs_hz) + step, step)
        costs = np.array([score(float(t)) for t in taus])
        for i in _minima(costs)[:3]:
            for t in np.linspace(max(taus[i] - step, 0.0), taus[i] + step, 21):
                score(float(t))
    else:
        score(0.0)
    taus = np.array(sorted(scored))
    costs = np.array([scored[t][0] for t in taus])
    return [_theta(scored[taus[i]][1], float(taus[i]), structure, d, highpass_hz, lowpass_hz)
            for i in _minima(costs)[:n_keep]]


def _minima(costs: np.ndarray) -> list[int]:
    """Indices of the local minima of ``costs`` (ends included), lowest first."""
    n = costs.size
    idx = [i for i in range(n) if (i == 0 or costs[i] <= costs[i - 1]) and (i == n - 1 or costs[i] <= costs[i + 1])]
    return sorted(idx, key=lambda i: costs[i])


def _levy_denominator(f, Y, weight, degree: int, *, sk_iterations: int = 2) -> np.ndarray:
    """Real coefficients a (ascending powers of s) of D(s) minimising sum |w (1 - Y D) / D_prev|^2."""
    s = 2j * np.pi * f
    w0 = 2 * np.pi * np.sqrt(f[0] * f[-1])  # s scaled to order one for conditioning
    columns = np.stack([Y * (s / w0) ** j for j in range(degree + 1)], axis=1)
    w = weight.astype(complex)
    a = np.zeros(degree + 1)
    for _ in range(sk_iterations + 1):
        A = columns * w[:, None]
        A_real = np.vstack([A.real, A.imag])
        b_real = np.concatenate([w.real, w.imag])
        norms = np.linalg.norm(A_real, axis=0)
        norms[norms == 0] = 1.0
        a = np.linalg.lstsq(A_real / norms, b_real, rcond=None)[0] / norms
        D = columns @ a / np.where(Y == 0, 1, Y)
        w = weight / np.maximum(np.abs(D), 1e-300)
    return a / w0 ** np.arange(degree + 1)


def _theta(a: np.ndarray, tau: float, structure: Structure, data: ChainData, highpass_hz: float | None,
           lowpass_hz: float | None = None) -> np.ndarray:
    """theta of a reduced ``structure`` from D(s) = sum a_j s^j (ascending) and the delay."""
    f_lo, f_hi = data.band_hz
    if structure.pole:
        roots = np.roots(a[::-1])
        real = roots[np.abs(roots.imag) <= 1e-9 * np.abs(roots)]
        pair = roots[roots.imag > 1e-9 * np.abs(roots)]
        if real.size == 1 and pair.size == 1 and real[0].real < 0 and pair[0].real < 0:
            p = -real[0].real
            quad = np.real(np.poly([pair[0], pair[0].conj()]))  # s^2 + beta s + gamma
            m = a[3] * p
            b, k = m * quad[1], m * quad[2]
        else:  # no clean factorisation: the quadratic part, and a pole above the band
            p = 2 * np.pi * 3 * f_hi
            m, b, k = a[2], a[1], a[0]
        pole_hz = max(p / (2 * np.pi), 1e-3)
    else:
        k, b, m = a[0], a[1], a[2]
        pole_hz = None
    m = abs(m) if m != 0 else 1e-9
    if k <= 0:
        k = m * (2 * np.pi * np.sqrt(f_lo * f_hi)) ** 2
    zeta = float(np.clip(b / (2 * np.sqrt(k * m)), 2e-3, 3.0)) if b > 0 else 0.05
    theta = [np.log(1.0 / m), np.log(np.sqrt(k / m) / (2 * np.pi)), np.log(zeta)]
    if structure.delay:
        theta.append(max(tau, 0.0))
    if pole_hz is not None:
        theta.append(np.log(pole_hz))
    if structure.highpass:
        theta.append(np.log(highpass_hz if highpass_hz is not None else f_lo / 4))
    if structure.lowpass:
        theta.append(np.log(lowpass_hz if lowpass_hz is not None else INACTIVE_LOWPASS_FACTOR * f_hi))
    return np.array(theta, dtype=float)
