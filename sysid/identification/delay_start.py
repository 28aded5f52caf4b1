"""Start values for a reduced chain fit, and the chain's polarity: a grid over the delay, the
denominator solved linearly at each.

A delay's phase -w tau wraps many times over a band (1.2 ms at 1 kHz is 7.5 turns), so a local
solver started at tau = 0 finds the nearest wrap, not the delay. Here tau runs over a grid
0 .. tau_max with a step of ``COARSE_PHASE_RAD`` of phase at the band's top frequency; at each tau
the ETFE with the delay, the zero-order hold's half sample and every factor assumed known divided
out (the declared sensor and gain, the corners assumed for a high-pass, low-pass or roll-off),
Y = G e^{s (tau + T/2)} / F(s), is fitted by 1/D(s), D a quadratic (or a cubic: the mode times the
drive pole) solved *linearly* from the equation error |w (1 - Y D)| (Levy), re-weighted twice by
1/|D_prev| (Sanathanan-Koerner), w = |Y|/sigma. Each tau is scored by the output error of
e^{-s tau}/D against Y, the best three coarse minima are refined tenfold, and the best minima become
starts (a cubic is factored into its real pole and its mode).

The linear solve leaves D's sign free, so a rig whose drive or sensor is wired the other way round
comes out with a negative mass: :func:`polarity` reads the chain's sign from there.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sysid.identification.chain_fit import ChainData, Context, Structure, max_delay_s

__all__ = ["COARSE_PHASE_RAD", "GRID_MAX_BINS", "polarity", "reduced_starts"]

COARSE_PHASE_RAD = 0.25  # grid step: this much phase at the band's top frequency


GRID_MAX_BINS = 200  # the grid's fits use at most this many log-spaced bins


def polarity(data: ChainData, context: Context) -> int:
    """The sign of the chain: the sign of the mass line 1/(m s^2) of the best delay-grid fit of a
    mode with the context's declared factors (module docstring)."""
    _, scored = _grid(data, Structure(delay=True), replace(context, polarity=1), {})
    best = min(scored.values(), key=lambda v: v[0])
    return -1 if best[1][2] < 0 else 1


def reduced_starts(data: ChainData, structure: Structure, context: Context, *, assumed: dict | None = None,
                   n_keep: int = 3) -> list[np.ndarray]:
    """Up to ``n_keep`` start vectors theta for a reduced ``structure`` (module docstring), best first.

    ``assumed`` gives start values [Hz] for the factors the linear fit cannot represent:
    "highpass", "lowpass" and "rolloff" corners (their responses divided out of the data first),
    "antiresonance" (a zero pair at that frequency, damping 0.05). Unnamed ones start a decade
    outside the band (sensor filters) or at twice its top (the roll-off), where they are nearly
    inactive. The structure without delay gets one start, at tau = 0.
    """
    assumed = _assumed(data, structure, context, assumed or {})
    taus, scored = _grid(data, structure, context, assumed)
    costs = np.array([scored[t][0] for t in taus])
    return [_theta(scored[taus[i]][1], float(taus[i]), structure, data, context, assumed)
            for i in _minima(costs)[:n_keep]]


def _assumed(data: ChainData, structure: Structure, context: Context, given: dict) -> dict:
    f_lo, f_hi = data.band_hz
    out = {"highpass": f_lo / 10, "lowpass": 10 * f_hi, "rolloff": 2 * f_hi, "antiresonance": f_lo,
           **{k: v for k, v in given.items() if v is not None}}
    return out


def _grid(data: ChainData, structure: Structure, context: Context, assumed: dict):
    d = data.thinned(GRID_MAX_BINS)
    f, G, sigma = d.f_hz, d.response, d.sigma
    s = 2j * np.pi * f
    half = 0.5 / context.fs_hz if context.intersample == "zoh" else 0.0
    Y0 = G * np.exp(s * (half + context.sensor.sensor_latency_s)) / _known(s, structure, context, assumed)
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
        taus = np.arange(0.0, max_delay_s(context.fs_hz) + step, step)
        costs = np.array([score(float(t)) for t in taus])
        for i in _minima(costs)[:3]:
            for t in np.linspace(max(taus[i] - step, 0.0), taus[i] + step, 21):
                score(float(t))
    else:
        score(context.delay_s)
    return np.array(sorted(scored)), scored


def _known(s: np.ndarray, structure: Structure, context: Context, assumed: dict) -> np.ndarray:
    """The response of every factor the linear fit does not solve for, at s (module docstring)."""
    c = context.sensor
    out = np.full(s.size, complex(context.polarity * c.sensor_gain))
    hp = (c.highpass_hz, c.highpass_order) if c.highpass_hz is not None else (
        (assumed["highpass"], structure.highpass) if structure.highpass else None)
    lp = (c.lowpass_hz, c.lowpass_order) if c.lowpass_hz is not None else (
        (assumed["lowpass"], structure.lowpass) if structure.lowpass else None)
    if hp is not None:
        h = 2 * np.pi * hp[0]
        out = out * (s / (s + h) if hp[1] == 1 else s * s / (s * s + np.sqrt(2.0) * h * s + h * h))
    if lp is not None:
        w = 2 * np.pi * lp[0]
        out = out / ((1 + s / w) if lp[1] == 1 else (1 + np.sqrt(2.0) * s / w + (s / w) ** 2))
    if structure.rolloff:
        w = 2 * np.pi * assumed["rolloff"]
        out = out / (1 + np.sqrt(2.0) * s / w + (s / w) ** 2)
    if structure.antiresonance:
        wz, wl = 2 * np.pi * assumed["antiresonance"], 2 * np.pi * context.leak_hz
        out = out * (s * s + 0.1 * wz * s + wz * wz) / (s * s + np.sqrt(2.0) * wl * s + wl * wl)
    return out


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


def _theta(a: np.ndarray, tau: float, structure: Structure, data: ChainData, context: Context,
           assumed: dict) -> np.ndarray:
    """theta of a reduced ``structure`` from D(s) = sum a_j s^j (ascending) and the delay; the sign
    of D is the polarity's, already divided out when the context's polarity is right."""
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
    if m < 0:  # the polarity's sign (the context's is wrong): the mode's magnitude is what starts
        m, b, k = -m, -b, -k
    m = m if m != 0 else 1e-9
    if k <= 0:
        k = m * (2 * np.pi * np.sqrt(f_lo * f_hi)) ** 2
    zeta = float(np.clip(b / (2 * np.sqrt(k * m)), 2e-3, 3.0)) if b > 0 else 0.05
    theta = [np.log(1.0 / m), np.log(np.sqrt(k / m) / (2 * np.pi)), np.log(zeta)]
    for name in structure.factors():
        if name == "antiresonance":
            ratio = assumed["antiresonance"] / (np.sqrt(k / m) / (2 * np.pi))
            theta += [np.log(np.clip(ratio, 0.06, 0.94)), np.log(0.05)]
        elif name == "delay":
            theta.append(max(tau, 0.0))
        elif name == "pole":
            theta.append(np.log(pole_hz))
        elif name == "rolloff":
            theta += [np.log(assumed["rolloff"]), np.log(np.sqrt(0.5))]
        elif name == "highpass":
            theta.append(np.log(min(assumed["highpass"], f_lo)))
        elif name == "lowpass":
            theta.append(np.log(max(assumed["lowpass"], f_hi)))
    return np.array(theta, dtype=float)
