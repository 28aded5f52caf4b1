"""Start values for a reduced chain fit, and the chain's polarity: a grid over the delay, the
denominator solved linearly at each.

A delay's phase -w tau wraps many times over a band (1.2 ms at 1 kHz is 7.5 turns), so a local
solver started at tau = 0 finds the nearest wrap, not the delay. Here tau runs over a grid
0 .. tau_max with a step of ``COARSE_PHASE_RAD`` of phase at the band's top frequency; at each tau
the ETFE with the delay, the zero-order hold's half sample and every factor assumed known divided
out (the declared sensor and gain, the corners assumed for a high-pass, low-pass or roll-off),
Y = G e^{s (tau + T/2)} / F(s), is fitted by N(s)/D(s), D a quadratic (or a cubic: the mode times
the drive pole) and N = 1 + b_1 s + b_2 s^2 (an antiresonance in the band, which the mode alone
cannot follow and whose misfit would hide the delay), solved *linearly* from the equation error
|w (N - Y D)| (Levy), re-weighted twice by 1/|D_prev| (Sanathanan-Koerner), w = |Y|/sigma. Each tau
is scored by the output error of e^{-s tau} N/D against Y, the best three coarse minima are refined
tenfold, and the best minima become starts, from the fit of 1/D alone at that tau (a cubic is
factored into its real pole and its mode).

The linear solve leaves D's sign free, so a rig whose drive or sensor is wired the other way round
comes out with a negative mass; the chain's sign itself is told by nonlinear fits (:func:`polarity`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sysid.errors import FitError
from sysid.identification.chain_fit import ChainData, Context, Structure, leak_start, max_delay_s

__all__ = ["COARSE_PHASE_RAD", "GRID_MAX_BINS", "polarity", "rational_starts", "reduced_starts"]

COARSE_PHASE_RAD = 0.25  # grid step: this much phase at the band's top frequency


GRID_MAX_BINS = 200  # the grid's fits use at most this many log-spaced bins


def polarity(data: ChainData, context: Context) -> int:
    """The sign of the chain: of +1 and -1, the one with which a mode with a delay (and with a drive
    pole) predicts held-out records better. The linear fits of the delay grid leave D's sign free and
    cannot tell: a sign flip and the lags of a roll-off near the mode look alike at any one
    frequency; over the band, a causal model fits only the right sign (measured on 12 random
    accelerometer rigs: the wrong sign's held-out chi2 3-100 times the right one's)."""
    from sysid.identification.chain_fit import by_initial_cost, fit_structure
    from sysid.identification.heldout import held_out

    d = data.thinned(GRID_MAX_BINS)
    scores = {}
    for sign in (1, -1):
        signed = replace(context, polarity=sign)
        best = np.inf
        for structure in (Structure(delay=True), Structure(delay=True, pole=True), Structure(delay=True, rolloff=True)):
            try:
                starts = by_initial_cost(d, structure, signed, reduced_starts(d, structure, signed, n_keep=2))
                fit = fit_structure(d, structure, signed, starts[:1], max_nfev=60)
            except FitError:
                continue
            best = min(best, held_out(fit).chi2)
        scores[sign] = best
    return -1 if scores[-1] < scores[1] else 1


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
    scored = _grid(data, structure, context, assumed)
    return [_theta(scored[tau][1], tau, structure, data, context, assumed)
            for tau in sorted(scored, key=lambda t: scored[t][0])[:n_keep]]


def _assumed(data: ChainData, structure: Structure, context: Context, given: dict) -> dict:
    f_lo, f_hi = data.band_hz
    out = {"highpass": f_lo / 10, "lowpass": 10 * f_hi, "rolloff": 2 * f_hi, "antiresonance": f_lo,
           **{k: v for k, v in given.items() if v is not None}}
    return out


def _grid(data: ChainData, structure: Structure, context: Context, assumed: dict) -> dict:
    """tau -> (cost, a) at the scan's local minima (:func:`_delay_scan`, scored with a free zero
    pair), a the denominator of 1/D alone there (the starts' mode)."""
    d = data.thinned(GRID_MAX_BINS)
    f, G, sigma = d.f_hz, d.response, d.sigma
    s = 2j * np.pi * f
    half = 0.5 / context.fs_hz if context.intersample == "zoh" else 0.0
    Y0 = G * np.exp(s * (half + context.sensor.sensor_latency_s)) / _known(s, structure, context, assumed)
    weight = np.abs(Y0) / sigma
    degree = 3 if structure.pole else 2
    zeros = 0 if structure.antiresonance else 2  # a device with an antiresonance in the band is still scored right
    scan = _delay_scan(d, Y0, weight, zeros, degree, context, structure.delay)
    taus = np.array(sorted(scan))
    costs = np.array([scan[t][0] for t in taus])
    scored = {}
    for i in _minima(costs):
        tau = float(taus[i])
        a = scan[tau][2] if not zeros else _levy(f, Y0 * np.exp(s * tau), weight, 0, degree)[1]
        scored[tau] = (scan[tau][0], a)
    return scored


_SCANS: dict = {}  # the last scans: a search asks for the same one several times


def _delay_scan(d: ChainData, Y0: np.ndarray, weight: np.ndarray, num: int, den: int, context: Context,
                scan: bool) -> dict[float, tuple[float, np.ndarray, np.ndarray]]:
    """tau -> (cost, b, a) of N/D (degrees ``num``, ``den``) fitted linearly (:func:`_levy`) to
    Y0 e^{s tau}: a coarse grid over 0 .. the largest delay (one Sanathanan-Koerner pass), its three
    best minima refined tenfold (two passes); without ``scan``, the context's delay alone (0, or the
    one declared). The cost is the
    output error of e^{-s tau} N/D against Y0. Scans are remembered by their inputs: the sign of Y0
    (the polarity) changes only the signs of N and D."""
    f, G, sigma = d.f_hz, d.response, d.sigma
    key = (f.tobytes(), np.abs(Y0).tobytes(), (Y0 / Y0[0]).tobytes(), num, den, scan, context.fs_hz,
           context.delay_s)
    if key in _SCANS:
        sign = np.sign(np.real(Y0[0] / _SCANS[key][0]))
        return {t: (c, b, a * sign) for t, (c, b, a) in _SCANS[key][1].items()}
    s = 2j * np.pi * f
    out: dict[float, tuple[float, np.ndarray, np.ndarray]] = {}

    def score(taus: np.ndarray, passes: int) -> None:
        taus = np.array([t for t in dict.fromkeys(float(t) for t in taus) if t not in out])
        if taus.size == 0:
            return
        shift = np.exp(s[None, :] * taus[:, None])
        b, a = _levy(f, Y0[None, :] * shift, weight, num, den, sk_iterations=passes)
        M = _polyval_ascending(b, s) / _polyval_ascending(a, s) / shift
        costs = np.sum(np.abs((M - Y0[None, :]) / sigma * np.abs(Y0 / G)) ** 2, axis=1)
        for i, tau in enumerate(taus):
            out[float(tau)] = (float(costs[i]), b[i], a[i])

    if not scan:
        score(np.array([context.delay_s]), 2)
    else:
        step = COARSE_PHASE_RAD / (2 * np.pi * f[-1])
        taus = np.arange(0.0, max_delay_s(context.fs_hz) + step, step)
        score(taus, 1)
        costs = np.array([out[float(t)][0] for t in taus])
        score(np.concatenate([np.linspace(max(taus[i] - step, 0.0), taus[i] + step, 11)
                              for i in _minima(costs)[:3]]), 2)
    if len(_SCANS) > 16:
        _SCANS.clear()
    _SCANS[key] = (Y0[0], out)
    return out


def _polyval_ascending(c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """sum_j c[b, j] s^j for each row b of ``c`` (B, m): (B, N)."""
    y = np.zeros((c.shape[0], s.size), dtype=complex)
    for j in range(c.shape[1] - 1, -1, -1):
        y = y * s[None, :] + c[:, j:j + 1]
    return y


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
        wz, wl = 2 * np.pi * assumed["antiresonance"], 2 * np.pi * float(context.leak_hz or 0.0)
        out = out * (s * s + 0.1 * wz * s + wz * wz) / (s * s + np.sqrt(2.0) * wl * s + wl * wl)
    return out


def _minima(costs: np.ndarray) -> list[int]:
    """Indices of the local minima of ``costs`` (ends included), lowest first."""
    n = costs.size
    idx = [i for i in range(n) if (i == 0 or costs[i] <= costs[i - 1]) and (i == n - 1 or costs[i] <= costs[i + 1])]
    return sorted(idx, key=lambda i: costs[i])


def _levy(f, Y, weight, num_degree: int, den_degree: int, *, sk_iterations: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Real coefficients (ascending powers of s) of N(s) = 1 + b_1 s + ... and D(s) minimising
    sum |w (N - Y D) / D_prev|^2 (Levy, then Sanathanan-Koerner re-weighting), for each row of
    ``Y`` (B, N) at once (one row: 1-D ``Y``, 1-D results)."""
    if np.ndim(Y) == 1:
        b, a = _levy(f, np.asarray(Y)[None, :], weight, num_degree, den_degree, sk_iterations=sk_iterations)
        return b[0], a[0]
    s = 2j * np.pi * f
    w0 = 2 * np.pi * np.sqrt(f[0] * f[-1])  # s scaled to order one for conditioning
    powers = (s / w0)[:, None] ** np.arange(max(den_degree, num_degree) + 1)[None, :]  # (N, q)
    columns = np.concatenate([Y[:, :, None] * powers[None, :, : den_degree + 1],
                              np.broadcast_to(-powers[None, :, 1: num_degree + 1], (Y.shape[0], f.size, num_degree))],
                             axis=2)  # (B, N, P)
    w = np.broadcast_to(np.asarray(weight, dtype=float), Y.shape)
    x = np.zeros(columns.shape[::2])
    for _ in range(sk_iterations + 1):
        x = _weighted_solve(columns, w)
        D = np.einsum("bnp,bp->bn", columns[:, :, : den_degree + 1], x[:, : den_degree + 1]) / np.where(Y == 0, 1, Y)
        w = weight / np.maximum(np.abs(D), 1e-300)
    a = x[:, : den_degree + 1] / w0 ** np.arange(den_degree + 1)
    b = np.concatenate([np.ones((Y.shape[0], 1)), x[:, den_degree + 1:] / w0 ** np.arange(1, num_degree + 1)], axis=1)
    return b, a


def _weighted_solve(columns: np.ndarray, w: np.ndarray) -> np.ndarray:
    """x minimising |w (columns x - 1)| for each row, real x, complex data (real and imaginary parts
    stacked): QR of the column-scaled system, least squares where it is rank-deficient."""
    A = columns * w[:, :, None]
    A_real = np.concatenate([A.real, A.imag], axis=1)  # (B, 2N, P)
    rhs = np.concatenate([w, np.zeros_like(w)], axis=1)
    norms = np.linalg.norm(A_real, axis=1)
    norms[norms == 0] = 1.0
    A_real = A_real / norms[:, None, :]
    Q, R = np.linalg.qr(A_real)
    diag = np.abs(np.diagonal(R, axis1=1, axis2=2))
    solid = diag.min(axis=1) > 1e-10 * diag.max(axis=1)
    x = np.empty(norms.shape)
    R[~solid] = np.eye(R.shape[1])
    x[:] = np.linalg.solve(R, np.einsum("bnp,bn->bp", Q, rhs)[..., None])[..., 0]
    for i in np.flatnonzero(~solid):
        x[i] = np.linalg.lstsq(A_real[i], rhs[i], rcond=None)[0]
    return x / norms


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
            f_r = np.sqrt(k / m) / (2 * np.pi)
            ratio = float(np.clip(assumed["antiresonance"] / f_r, 0.06, 0.94))
            theta += [np.log(ratio), np.log(0.05), leak_start(context, ratio * f_r)]
        elif name == "delay":
            theta.append(max(tau, 0.0))
        elif name == "pole":
            theta.append(np.log(pole_hz if pole_hz is not None else 3 * f_hi))
        elif name == "rolloff":
            theta += [np.log(assumed["rolloff"]), np.log(np.sqrt(0.5))]
        elif name == "highpass":
            theta.append(np.log(min(assumed["highpass"], f_lo)))
        elif name == "lowpass":
            theta.append(np.log(max(assumed["lowpass"], f_hi)))
    return np.array(theta, dtype=float)


def rational_starts(data: ChainData, structure: Structure, context: Context, *, n_keep: int = 2) -> list[np.ndarray]:
    """Starts for every factor of a reduced ``structure`` at once (its sensor high-pass, if any, at an
    assumed corner): at each delay of the grid the data are fitted by the rational N/D whose degrees
    are the structure's own (D: the mode, the drive pole, the roll-off's pair, the low-pass's poles;
    N: the antiresonance's zero pair), linearly (:func:`_levy`); at the best delays D's roots are
    given to the factors (the pair nearest the peak of |G| w^2 to the mode, the others to the
    roll-off or the low-pass, the real ones to the drive pole or a first-order low-pass) and N's to
    the antiresonance, and the mass is the least-squares gain of the exact sampled model with those
    factors. Lags that trade off with the delay (a drive pole, a roll-off, an anti-alias filter near
    the band) so start together, where adding them one at a time meets a local minimum.
    """
    d = data.thinned(GRID_MAX_BINS)
    f, G, sigma = d.f_hz, d.response, d.sigma
    s = 2j * np.pi * f
    half = 0.5 / context.fs_hz if context.intersample == "zoh" else 0.0
    plain = Structure(highpass=structure.highpass)  # the high-pass at its assumed corner, nothing else
    Y0 = G * np.exp(s * (half + context.sensor.sensor_latency_s)) / _known(s, plain, context, _assumed(d, plain,
                                                                                                     context, {}))
    if structure.antiresonance:  # its leak is known: divide it out, N then holds the zero pair
        wl = 2 * np.pi * float(context.leak_hz or 0.0)
        Y0 = Y0 * (s * s + np.sqrt(2.0) * wl * s + wl * wl) / (s * s)
    weight = np.abs(Y0) / sigma
    den = 2 + int(structure.pole) + 2 * int(structure.rolloff) + structure.lowpass
    num = 2 if structure.antiresonance else 0
    fits = _delay_scan(d, Y0, weight, num, den, context, structure.delay)
    order = sorted(fits, key=lambda t: fits[t][0])
    f_peak = float(f[np.argmax(np.abs(d.smoothed) * f**2)])
    thetas = [t for t in (_factored_theta(fits[tau][2], fits[tau][1], tau, structure, d, f_peak, context)
                          for tau in _distinct(order, n_keep)) if t is not None]
    return _scaled(thetas, structure, d, context)


def _distinct(taus: list[float], n: int) -> list[float]:
    """The first ``n`` delays of ``taus`` (best first) at least a grid step apart."""
    out: list[float] = []
    for t in taus:
        if all(abs(t - u) > 1e-6 for u in out):
            out.append(t)
        if len(out) == n:
            break
    return out


def _factored_theta(a: np.ndarray, b: np.ndarray, tau: float, structure: Structure, data: ChainData,
                    f_peak: float, context: Context) -> np.ndarray | None:
    """theta of ``structure`` from D's and N's roots (:func:`rational_starts`), log(1/m) = 0 for now."""
    poles = np.roots(a[::-1])
    if poles.size == 0:
        return None
    poles = np.where(poles.real >= 0, -np.conj(poles), poles)  # a linear fit's unstable root, mirrored
    pairs = sorted((p for p in poles if p.imag > 1e-9 * abs(p)), key=lambda p: abs(abs(p) - 2 * np.pi * f_peak))
    reals = sorted(-p.real for p in poles if abs(p.imag) <= 1e-9 * abs(p))
    f_lo, f_hi = data.band_hz

    def take_pair():
        if pairs:
            p = pairs.pop(0)
            return abs(p), -p.real / abs(p)
        if len(reals) >= 2:
            p1, p2 = reals.pop(0), reals.pop(0)
            w = np.sqrt(p1 * p2)
            return w, (p1 + p2) / (2 * w)
        return None

    def take_real():
        if reals:
            return reals.pop(0)
        if pairs:
            return abs(pairs.pop())
        return None

    mode = take_pair()
    if mode is None:
        return None
    w_mode, zeta = mode
    theta = [0.0, np.log(w_mode / (2 * np.pi)), np.log(np.clip(zeta, 2e-3, 3.0))]
    for name in structure.factors():
        if name == "antiresonance":
            zeros = np.roots(b[::-1])
            wz = float(np.sqrt(abs(np.prod(zeros)))) if zeros.size == 2 else 0.5 * w_mode
            zz = float(np.clip(-np.sum(zeros).real / (2 * wz), 1e-3, 2.0)) if zeros.size == 2 else 0.05
            ratio = float(np.clip(wz / w_mode, 0.06, 0.94))
            theta += [np.log(ratio), np.log(max(zz, 1e-3)), leak_start(context, ratio * w_mode / (2 * np.pi))]
        elif name == "delay":
            theta.append(max(tau, 0.0))
        elif name == "pole":
            p = take_real()
            theta.append(np.log((p if p else 2 * np.pi * 3 * f_hi) / (2 * np.pi)))
        elif name == "rolloff":
            r = take_pair() or (2 * np.pi * 2 * f_hi, np.sqrt(0.5))
            theta += [np.log(r[0] / (2 * np.pi)), np.log(np.clip(r[1], 0.21, 0.94))]
        elif name == "highpass":
            theta.append(np.log(f_lo / 10))
        elif name == "lowpass":
            w = (take_pair() or (2 * np.pi * 3 * f_hi, 0.7))[0] if structure.lowpass == 2 else take_real()
            theta.append(np.log(max((w or 2 * np.pi * 3 * f_hi) / (2 * np.pi), f_hi)))
    return np.array(theta, dtype=float)


def _scaled(thetas: list, structure: Structure, data: ChainData, context: Context) -> list[np.ndarray]:
    """Each theta with the gain log(1/m) that fits the exact sampled model best (least squares,
    weights 1/sigma); a theta whose best gain is not positive is dropped (its polarity is wrong)."""
    from sysid.identification.chain_fit import responses

    if not thetas:
        return []
    T = np.array(thetas)
    M = responses(structure, T, data.f_hz, context)
    w2 = 1.0 / data.sigma**2
    g = np.real(np.sum(np.conj(M) * data.response[None, :] * w2, axis=1)) / np.sum(np.abs(M) ** 2 * w2, axis=1)
    out = []
    for theta, gain in zip(T, g):
        if np.isfinite(gain) and gain > 0:
            theta = theta.copy()
            theta[0] = np.log(gain)
            out.append(theta)
    return out
