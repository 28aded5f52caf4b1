"""Start values for a reduced structure: a grid over the delay, the denominator solved linearly at each.

A delay's phase wraps many times over a band (1.2 ms at 1 kHz: 7.5 turns), so a local solver
from tau = 0 finds the nearest wrap. tau runs over a grid of COARSE_PHASE_RAD at the band's top;
at each tau Y = G e^{s (tau + T/2)} / F(s) (the known factors divided out) is fitted by N(s)/D(s),
linearly from |w (N - Y D)| (Levy) re-weighted by 1/|D_prev| (Sanathanan-Koerner), scored by the
output error, the best coarse minima refined tenfold. D's sign is left free; the fits tell it.
"""

from __future__ import annotations

import numpy as np

from sysid.chain import (
    LEAK_RATIO,
    Antiresonance,
    Delay,
    DrivePole,
    DriveRolloff,
    SensorHighpass,
    SensorLatency,
    SensorLowpass,
    max_delay_s,
)
from sysid.identification.bins import Bins
from sysid.identification.fit import Context, Structure, responses

__all__ = ["COARSE_PHASE_RAD", "GRID_MAX_BINS", "DelayGrid"]

COARSE_PHASE_RAD = 0.25  # grid step: this much phase at the band's top frequency
GRID_MAX_BINS = 200  # the grid's fits use at most this many log-spaced bins


class DelayGrid:
    """The delay scans of one band and context, shared by the structures fitted there."""

    def __init__(self, bins: Bins, context: Context):
        self.bins, self.context = bins.thinned(GRID_MAX_BINS), context
        self._scans: dict = {}

    def assumed(self, structure: Structure, given: dict | None = None) -> dict:
        """Start corners [Hz] of the factors the linear fit cannot represent."""
        f_lo, f_hi = self.bins.band_hz
        return {SensorHighpass: f_lo / 10, SensorLowpass: 10 * f_hi, DriveRolloff: 2 * f_hi, Antiresonance: f_lo,
                **{k: v for k, v in (given or {}).items() if v is not None}}

    def _known(self, structure: Structure, assumed: dict, kinds=(DriveRolloff, Antiresonance)) -> np.ndarray:
        """The fixed factors' response (delays apart) and the structure's assumed factors of ``kinds``."""
        f = self.bins.f_hz
        out = np.ones(f.size, dtype=complex)
        for factor in self.context.fixed.factors:
            if not isinstance(factor, (Delay, SensorLatency)):
                out = out * factor.response(f)
        leak = float(self.context.leak_hz or 0.0)
        for spec in structure.specs:
            if spec.kind not in kinds:
                continue
            hz = assumed[spec.kind]
            factor = (Antiresonance(hz, 0.05, max(leak, 1e-6)) if spec.kind is Antiresonance
                      else DriveRolloff(hz) if spec.kind is DriveRolloff else spec.kind.make([hz], spec.order))
            out = out * factor.response(f)
        return out

    def _shifted(self, known: np.ndarray) -> np.ndarray:
        """G with the hold's half sample and the sensor's latency advanced, the known factors divided out."""
        s = 2j * np.pi * self.bins.f_hz
        half = 0.5 / self.context.fs_hz if self.context.intersample == "zoh" else 0.0
        latency = sum(f.seconds for f in self.context.fixed.factors if isinstance(f, SensorLatency))
        return self.bins.response * np.exp(s * (half + latency)) / known

    def scan(self, Y0: np.ndarray, num: int, den: int, delay: bool) -> dict:
        """tau -> (cost, b, a) of N/D fitted linearly to Y0 e^{s tau} over the grid (or the context's delay)."""
        key = (Y0.tobytes(), num, den, delay)
        if key not in self._scans:
            self._scans[key] = _scan(self.bins, Y0, num, den, self.context, delay)
        return self._scans[key]

    def reduced_starts(self, structure: Structure, *, assumed: dict | None = None, n_keep: int = 3) -> list:
        """Up to ``n_keep`` start vectors theta for a reduced ``structure`` (module docstring), best first."""
        assumed = self.assumed(structure, assumed)
        Y0 = self._shifted(self._known(structure, assumed))
        degree = 3 if structure.get(DrivePole) else 2
        zeros = 0 if structure.get(Antiresonance) else 2
        scan = self.scan(Y0, zeros, degree, structure.get(Delay) is not None)
        taus = np.array(sorted(scan))
        costs = np.array([scan[t][0] for t in taus])
        out = []
        for i in _minima(costs)[:n_keep]:
            tau = float(taus[i])
            a = scan[tau][2] if not zeros else _levy(self.bins.f_hz, Y0 * np.exp(2j * np.pi * self.bins.f_hz * tau),
                                                     np.abs(Y0) / self.bins.sigma, 0, degree)[1]
            out.append(_theta(a, tau, structure, self.bins, self.context, assumed))
        return out

    def rational_starts(self, structure: Structure, *, n_keep: int = 2) -> list:
        """Starts for every factor of a reduced ``structure`` at once (lags that trade with the delay start
        together), from D's and N's roots at the best delays of the structure's own N/D."""
        f = self.bins.f_hz
        s = 2j * np.pi * f
        Y0 = self._shifted(self._known(structure, self.assumed(structure), kinds=()))
        if structure.get(Antiresonance):  # its leak is known: divide it out, N then holds the zero pair
            wl = 2 * np.pi * float(self.context.leak_hz or 0.0)
            Y0 = Y0 * (s * s + np.sqrt(2.0) * wl * s + wl * wl) / (s * s)
        lp = structure.get(SensorLowpass)
        den = 2 + int(structure.get(DrivePole) is not None) + 2 * int(structure.get(DriveRolloff) is not None) + \
            (lp.order if lp else 0)
        fits = self.scan(Y0, 2 if structure.get(Antiresonance) else 0, den, structure.get(Delay) is not None)
        order = sorted(fits, key=lambda t: fits[t][0])
        f_peak = float(f[np.argmax(np.abs(self.bins.smoothed) * f**2)])
        thetas = [t for t in (_factored_theta(fits[tau][2], fits[tau][1], tau, structure, self.bins, f_peak,
                                              self.context) for tau in _distinct(order, n_keep)) if t is not None]
        return _scaled(thetas, structure, self.bins, self.context)


def _scan(d: Bins, Y0: np.ndarray, num: int, den: int, context: Context, delay: bool) -> dict:
    f, G, sigma = d.f_hz, d.response, d.sigma
    s = 2j * np.pi * f
    weight = np.abs(Y0) / sigma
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

    if not delay:
        score(np.array([context.fixed.delay_s]), 2)
        return out
    step = COARSE_PHASE_RAD / (2 * np.pi * f[-1])
    taus = np.arange(0.0, max_delay_s(context.fs_hz) + step, step)
    score(taus, 1)
    costs = np.array([out[float(t)][0] for t in taus])
    score(np.concatenate([np.linspace(max(taus[i] - step, 0.0), taus[i] + step, 11) for i in _minima(costs)[:3]]), 2)
    return out


def _polyval_ascending(c: np.ndarray, s: np.ndarray) -> np.ndarray:
    y = np.zeros((c.shape[0], s.size), dtype=complex)
    for j in range(c.shape[1] - 1, -1, -1):
        y = y * s[None, :] + c[:, j:j + 1]
    return y


def _minima(costs: np.ndarray) -> list[int]:
    """Indices of the local minima of ``costs`` (ends included), lowest first."""
    n = costs.size
    idx = [i for i in range(n) if (i == 0 or costs[i] <= costs[i - 1]) and (i == n - 1 or costs[i] <= costs[i + 1])]
    return sorted(idx, key=lambda i: costs[i])


def _levy(f, Y, weight, num_degree: int, den_degree: int, *, sk_iterations: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Real N = 1 + b_1 s + ... and D minimising sum |w (N - Y D) / D_prev|^2, for each row of ``Y``."""
    if np.ndim(Y) == 1:
        b, a = _levy(f, np.asarray(Y)[None, :], weight, num_degree, den_degree, sk_iterations=sk_iterations)
        return b[0], a[0]
    s = 2j * np.pi * f
    w0 = 2 * np.pi * np.sqrt(f[0] * f[-1])  # s scaled to order one for conditioning
    powers = (s / w0)[:, None] ** np.arange(max(den_degree, num_degree) + 1)[None, :]
    columns = np.concatenate([Y[:, :, None] * powers[None, :, : den_degree + 1],
                              np.broadcast_to(-powers[None, :, 1: num_degree + 1], (Y.shape[0], f.size, num_degree))],
                             axis=2)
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
    """Real x minimising |w (columns x - 1)| per row, by QR of the column-scaled system."""
    A = columns * w[:, :, None]
    A_real = np.concatenate([A.real, A.imag], axis=1)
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


def _mode_of(a: np.ndarray, structure: Structure, band_hz) -> tuple[float, float, float, float | None]:
    """(m, b, k, drive pole [Hz] or None) from D(s): the quadratic, or the cubic factored."""
    if structure.get(DrivePole) is None:
        return a[2], a[1], a[0], None
    roots = np.roots(a[::-1])
    real = roots[np.abs(roots.imag) <= 1e-9 * np.abs(roots)]
    pair = roots[roots.imag > 1e-9 * np.abs(roots)]
    if real.size == 1 and pair.size == 1 and real[0].real < 0 and pair[0].real < 0:
        p = -real[0].real
        quad = np.real(np.poly([pair[0], pair[0].conj()]))
        m = a[3] * p
        return m, m * quad[1], m * quad[2], max(p / (2 * np.pi), 1e-3)
    return a[2], a[1], a[0], 3 * band_hz[1]


FREE_MASS_MODE = 0.25  # a start's mode, times the band's lower edge, where D(s) shows no spring


def _theta(a: np.ndarray, tau: float, structure: Structure, bins: Bins, context: Context, assumed: dict) -> np.ndarray:
    """theta of a reduced ``structure`` from D(s) and the delay (the mode's magnitude; D's sign dropped)."""
    f_lo, f_hi = bins.band_hz
    m, b, k, pole_hz = _mode_of(a, structure, bins.band_hz)
    if m < 0:  # the polarity's sign (the context's is wrong): the mode's magnitude is what starts
        m, b, k = -m, -b, -k
    m = m if m != 0 else 1e-9
    if k <= 0:  # no spring the band shows: a mass line, the mode well below the band
        k = m * (2 * np.pi * FREE_MASS_MODE * f_lo) ** 2
    zeta = float(np.clip(b / (2 * np.sqrt(k * m)), 2e-3, 3.0)) if b > 0 else 0.05
    f_r = np.sqrt(k / m) / (2 * np.pi)
    theta = [np.log(1.0 / m), np.log(f_r), np.log(zeta)]
    values = {Antiresonance: [float(np.clip(assumed[Antiresonance] / f_r, 0.06, 0.94)) * f_r, 0.05, 0.0],
              Delay: [max(tau, 0.0)], DrivePole: [pole_hz if pole_hz is not None else 3 * f_hi],
              DriveRolloff: [assumed[DriveRolloff], np.sqrt(0.5)], SensorHighpass: [min(assumed[SensorHighpass], f_lo)],
              SensorLowpass: [max(assumed[SensorLowpass], f_hi)]}
    return _with_factors(theta, f_r, values, structure, context)


def _with_factors(theta: list, f_r: float, values: dict, structure: Structure, context: Context) -> np.ndarray:
    """theta extended by each spec's ``values`` (an antiresonance's leak at the context's)."""
    for spec in structure.specs:
        v = np.array(values[spec.kind], dtype=float)
        if spec.kind is Antiresonance:
            ratio = float(context.leak_hz or 0.0) / v[0]
            v[2] = v[0] * float(np.clip(ratio, LEAK_RATIO[0] * 1.01, LEAK_RATIO[1] * 0.99))
        theta += list(spec.kind.theta_of(v[None, :], np.array([f_r]))[0])
    return np.array(theta, dtype=float)


def _distinct(taus: list[float], n: int) -> list[float]:
    """The first ``n`` delays of ``taus`` (best first) at least a grid step apart."""
    out: list[float] = []
    for t in taus:
        if all(abs(t - u) > 1e-6 for u in out):
            out.append(t)
        if len(out) == n:
            break
    return out


def _factored_theta(a: np.ndarray, b: np.ndarray, tau: float, structure: Structure, bins: Bins, f_peak: float,
                    context: Context) -> np.ndarray | None:
    """theta of ``structure`` from D's and N's roots, log(1/m) = 0 for now."""
    poles = np.roots(a[::-1])
    if poles.size == 0:
        return None
    poles = np.where(poles.real >= 0, -np.conj(poles), poles)  # a linear fit's unstable root, mirrored
    pairs = sorted((p for p in poles if p.imag > 1e-9 * abs(p)), key=lambda p: abs(abs(p) - 2 * np.pi * f_peak))
    reals = sorted(-p.real for p in poles if abs(p.imag) <= 1e-9 * abs(p))
    f_lo, f_hi = bins.band_hz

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
        return reals.pop(0) if reals else (abs(pairs.pop()) if pairs else None)

    mode = take_pair()
    if mode is None:
        return None
    w_mode, zeta = mode
    f_r = w_mode / (2 * np.pi)
    values: dict = {Delay: [max(tau, 0.0)], SensorHighpass: [f_lo / 10]}
    if structure.get(Antiresonance):
        zeros = np.roots(b[::-1])
        wz = float(np.sqrt(abs(np.prod(zeros)))) if zeros.size == 2 else 0.5 * w_mode
        zz = float(np.clip(-np.sum(zeros).real / (2 * wz), 1e-3, 2.0)) if zeros.size == 2 else 0.05
        values[Antiresonance] = [float(np.clip(wz / w_mode, 0.06, 0.94)) * f_r, max(zz, 1e-3), 0.0]
    if structure.get(DrivePole):
        p = take_real()
        values[DrivePole] = [(p if p else 2 * np.pi * 3 * f_hi) / (2 * np.pi)]
    if structure.get(DriveRolloff):
        r = take_pair() or (2 * np.pi * 2 * f_hi, np.sqrt(0.5))
        values[DriveRolloff] = [r[0] / (2 * np.pi), float(np.clip(r[1], 0.21, 0.94))]
    lp = structure.get(SensorLowpass)
    if lp is not None:
        w = (take_pair() or (2 * np.pi * 3 * f_hi, 0.7))[0] if lp.order == 2 else take_real()
        values[SensorLowpass] = [max((w or 2 * np.pi * 3 * f_hi) / (2 * np.pi), f_hi)]
    theta = [0.0, np.log(f_r), np.log(np.clip(zeta, 2e-3, 3.0))]
    return _with_factors(theta, f_r, values, structure, context)


def _scaled(thetas: list, structure: Structure, bins: Bins, context: Context) -> list[np.ndarray]:
    """Each theta with its least-squares gain log(1/m), dropped where the gain is not positive."""
    if not thetas:
        return []
    T = np.array(thetas)
    M = responses(structure, T, bins.f_hz, context)
    w2 = 1.0 / bins.sigma**2
    g = np.real(np.sum(np.conj(M) * bins.response[None, :] * w2, axis=1)) / np.sum(np.abs(M) ** 2 * w2, axis=1)
    out = []
    for theta, gain in zip(T, g, strict=True):
        if np.isfinite(gain) and gain > 0:
            theta = theta.copy()
            theta[0] = np.log(gain)
            out.append(theta)
    return out
