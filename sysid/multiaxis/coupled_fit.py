"""The coupled reduced model of an N-axis master: G_hat(s) = (M s^2 + B s + K)^-1 behind each axis's chain.

The paper's reduced model 1/(m s^2 + b s + k) (Eq. 7) becomes, for N coupled axes, the matrix
:class:`sysid.coupled.CoupledModel`, with M, B, K symmetric positive definite, seen through a chain
per axis (:class:`AxisChains`): the force of axis j acts tau_j late (a drive or loop latency, part
of the filter); output i is read with a polarity and, where declared, a sensor gain and latency
(never part of the filter). The log samples it as a held force does, so the model compared with
the data is the exact zero-order-hold response with a fractional delay per entry
(:func:`sampled_response`).

The fit (:func:`fit_coupled`), a table scored by one rule as the one-axis search is:

* start: the dynamic stiffness Z = G^-1 is linear in the matrices, Z(jw) = K - w^2 M + j w B,
  so a linear least-squares fit of each entry, over a grid of one common delay, gives M, B, K
  (projected onto the positive definite cone) and each axis's polarity (the sign that makes its
  diagonal positive);
* the rows ``diagonal``, ``coupled``, ``diagonal+delay``, ``coupled+delay`` are fitted by complex
  least squares of the bin-by-bin H1 over the band, each residual divided by the entry's
  uncertainty (with a 1 % floor of sqrt(|G_ii G_jj|)), M, B, K through their Cholesky factors;
* each row is judged by how well it predicts records it was not fitted to (leave one record out,
  the refit one Gauss-Newton step from the all-records solution, as
  :mod:`sysid.identification.heldout` argues): the held-out chi^2 of the record's output spectrum,
  e_r = sum_b |X_b - G_hat_-r U_b|^2 over the noise; a richer row is kept when it predicts at
  least 5 % better;
* the figure of the cancellation is the coupled loop's attenuation 1/sigma_max((G - G_hat) G^-1)
  (:func:`coupled_attenuation`), G a held-out record's own H1, over the band and around the
  modes (0.8-1.25 x each mode's frequency).

Verdicts (:mod:`sysid.identification.verdicts`' words): ``unsupported`` when the median multiple
coherence over the band is below 0.5 (a band with fewer bins than parameters is refused); ``poor`` when
nothing could be held out (one record), a mode lies outside the data, a row the options excluded
predicts better, the axes move where no logged force acts (segments that do not come to rest, an
axis left out of the log), the held-out attenuation around the modes is below ``min_attenuation``
or the median coherence is below 0.8; else ``good``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from sysid.coupled import OUTPUT_ORDER, CoupledModel, coupled_attenuation, coupled_zoh_response
from sysid.errors import FitError, ParameterError
from sysid.multiaxis.mimo_response import MatrixResponse, RecordSums, window_sums

__all__ = ["STRUCTURES", "AxisChains", "CoupledFit", "CoupledFitOptions", "HeldOutFigures", "fit_coupled",
           "sampled_response"]

STRUCTURES = ("diagonal", "coupled", "diagonal+delay", "coupled+delay")

BETTER = 0.95  # a richer row is kept when its held-out chi2 is this fraction of the best's or less

ERROR_FLOOR = 0.01  # of sqrt(|G_ii G_jj|), added to each entry's uncertainty

MAX_DELAY_S = 0.02  # a drive's or loop's latency: 100 ticks of a 5 kHz loop

MODE_BAND = (0.8, 1.25)  # around each mode, where the verdict reads the attenuation

# The fit weighs the bins at each axis's structural peak (the largest |G_ii| w^2) up to 1 + MODE_EMPHASIS
# times more, over a Gaussian of relative width MODE_WIDTH in log frequency: the filter must be right
# where the contact loop goes unstable (as the one-axis reduced fit's emphasis, which is 10). A
# reduced model of a two-mass master cannot fit its whole band, and on the bundled 3-axis-strong
# testbed's sweep log the fitted filter's stable gain was 4.1 (standard 4.1) without emphasis, 10.5
# with 10 and 13.2 with 30 (teleid run-controller --sweep 2:40:1).
MODE_EMPHASIS, MODE_WIDTH = 30.0, 0.05

# Eq. 6's sign for N axes: along every wall direction n the cancelled loop keeps the sign of the
# uncancelled one, Re(n^T G_hat n / n^T G n) < 1. The verdict allows 1 + SIGN_TOLERANCE at 3 sigma
# around the modes (2 sigma for one axis; the largest of 80 directions' ratios needs the wider
# allowance: at 2 sigma a right model failed on one bin of the 3 x 3 science checks' -12 dB sweep);
# a fit that breaks it is refitted sign-safe, at most 1 - SIGN_MARGIN around the modes (the one-axis
# reduced fit's margin against its full model).
SIGN_TOLERANCE, SIGN_MARGIN, SIGN_PENALTY = 0.05, 0.1, 1000.0

# Wall directions n along which the master moves less than half as much as along its easiest one
# (|n^T G n| below SEEN of the bin's largest) are left out of the sign rule: there the ratio is
# dominated by the other directions' small errors and the noise. With 0.1 the bundled testbeds'
# fitted filters, which raise the stable gain five- to sevenfold, failed the rule on 25-34 bins.
SEEN = 0.5

MIN_COHERENCE, MIN_USABLE_COHERENCE, MIN_ATTENUATION = 0.8, 0.5, 2.0  # the one-axis rules' numbers

# Segments: the motion outside the blocks, where no logged force acts, over the motion at rest at
# the blocks' ends (MatrixResponse.quiet_motion; about 1 for a log of every axis). A third axis
# coupled at -20 dB whose force the log leaves out gives about 5 with the paper's noise.
MAX_QUIET_MOTION = 3.0


@dataclass(frozen=True)
class AxisChains:
    """Each axis's chain: the input delay [s] (in the filter), the output's polarity (+-1), and the
    declared sensor gain and latency [s] (never in the filter)."""

    delays_s: tuple[float, ...]
    polarity: tuple[int, ...]
    sensor_gain: tuple[float, ...] = ()
    sensor_latency_s: tuple[float, ...] = ()

    @classmethod
    def none(cls, n: int) -> AxisChains:
        return cls((0.0,) * n, (1,) * n, (1.0,) * n, (0.0,) * n)


def sampled_response(model: CoupledModel, f_hz, fs_hz: float, chains: AxisChains | None = None, *,
                     output_kind: str = "position") -> np.ndarray:
    """The log's view of ``model`` through ``chains``: (nf, N, N), position-normalised.

    Entry (i, j) is delayed by tau_j + latency_i (:func:`sysid.coupled.coupled_zoh_response`) and
    row i scaled by its polarity and sensor gain.
    """
    mats = (model.mass_matrix, model.damping_matrix, model.stiffness_matrix)
    return _sampled(mats, f_hz, fs_hz, chains or AxisChains.none(model.n_axes), OUTPUT_ORDER[output_kind])


def _sampled(mats, f_hz, fs_hz: float, chains: AxisChains, order: int) -> np.ndarray:
    n = mats[0].shape[0]
    latency = np.asarray(chains.sensor_latency_s or (0.0,) * n)
    g = coupled_zoh_response(mats, f_hz, fs_hz, np.asarray(chains.delays_s)[None, :] + latency[:, None],
                             output_order=order)
    gain = np.asarray(chains.polarity, dtype=float) * np.asarray(chains.sensor_gain or (1.0,) * n)
    return g * gain[None, :, None]


@dataclass(frozen=True)
class CoupledFitOptions:
    """What ``teleid fit`` was told for an N-axis log.

    ``band_hz`` None: 0.5 x the lowest to 4 x the highest peak of sigma_max(G) w^2. ``delay``: None
    lets held-out prediction choose, True always, False never; ``delays_s`` declares each axis's
    delay (held fixed). ``coupling`` False allows only the diagonal rows. ``polarity``,
    ``sensor_gain``, ``sensor_latency_s`` declare the sensor per axis (polarity from the data when
    None).
    """

    band_hz: tuple[float, float] | None = None
    delay: bool | None = None
    delays_s: tuple[float, ...] | None = None
    coupling: bool = True
    polarity: tuple[int, ...] | None = None
    sensor_gain: tuple[float, ...] | None = None
    sensor_latency_s: tuple[float, ...] | None = None
    min_attenuation: float = MIN_ATTENUATION


@dataclass(frozen=True)
class HeldOutFigures:
    """How a row predicts records it was not fitted to (or, with one record, in-sample)."""

    method: str  # "leave-one-record-out" or "in-sample"
    n_records: int
    chi2: float
    chi2_ceiling: float
    attenuation_median: float  # median over records of the median over the band of 1/sigma_max(E)
    attenuation_at_modes: float  # the same over 0.8-1.25 x each mode's frequency
    attenuation_min: float
    per_axis_attenuation: tuple[float, ...]  # each output's |X| / |X - X_hat| over the band, median


@dataclass(frozen=True)
class _Row:
    structure: str
    model: CoupledModel
    chains: AxisChains
    theta: np.ndarray
    jac: np.ndarray  # the weighted residuals' Jacobian at theta
    cost: float
    sign_safe: bool
    model_of: Callable[[np.ndarray], tuple[CoupledModel, AxisChains]] = field(repr=False, compare=False,
                                                                              default=None)  # type: ignore[assignment]
    heldout: HeldOutFigures = field(default=None)  # type: ignore[assignment]


@dataclass(frozen=True)
class CoupledFit:
    """The coupled reduced model, its chain, how it was chosen and judged (MODEL.json ``reduced``)."""

    model: CoupledModel
    chains: AxisChains
    structure: str
    band_hz: tuple[float, float]
    band_reason: str
    heldout: HeldOutFigures
    tried: dict[str, float]
    verdict: str
    reason: str
    uncertainties: dict[str, np.ndarray] = field(default_factory=dict)
    mode_uncertainties_hz: tuple[float, ...] = ()
    delay_uncertainties_s: tuple[float, ...] = ()
    polarity_source: str = "data"
    coherence_median: float = float("nan")
    n_bins: int = 0
    alternative: str | None = None
    sign_safe: bool = False  # refitted under Eq. 6's sign rule (the plain fit over-estimated the master)


def fit_coupled(mr: MatrixResponse, options: CoupledFitOptions | None = None) -> CoupledFit:
    """Fit the coupled reduced model to an N x N response and judge it (module docstring).

    Raises
    ------
    FitError
        No bin in the band, or no row could be fitted.
    """
    options = options or CoupledFitOptions()
    n = mr.n_axes
    for name in ("delays_s", "polarity", "sensor_gain", "sensor_latency_s"):
        given = getattr(options, name)
        if given is not None and len(given) != n:
            raise ParameterError(f"{name} gives {len(given)} values for {n} axes")
    band, band_reason = _band(mr, options.band_hz)
    sel = (mr.f_hz >= band[0]) & (mr.f_hz <= band[1])
    coherence = float(np.median(mr.coherence[sel])) if sel.any() else float("nan")
    if sel.sum() * n * n * 2 < 3 * n * (n + 1) + n:
        raise FitError(f"the band {band[0]:.4g}-{band[1]:.4g} Hz holds {int(sel.sum())} bins, too few for "
                       f"the {n}-axis model; widen it (--band) or record longer")
    data = _FitData.of(mr, sel, options)
    rows = [_fit_row(data, s) for s in _rows(options)]
    rows = [replace(r, heldout=_heldout(data, r)) for r in rows]
    allowed = [r for r in rows if _allowed(r.structure, options)]
    best = allowed[0]
    for r in allowed[1:]:
        if r.heldout.chi2 <= BETTER * best.heldout.chi2:
            best = r
    better = [r for r in rows if r not in allowed and r.heldout.chi2 <= BETTER * best.heldout.chi2]
    alternative = better[0].structure if better else None  # the simplest that predicts better
    violations = _sign_violations(best, data)
    if violations:  # over-estimating the master along some wall: the fit made sign-safe, as for one axis
        safe = _fit_row(data, best.structure, sign_bins=_mode_bins(best.model, data.f_hz), theta0=best.theta)
        best, violations = replace(safe, heldout=_heldout(data, safe)), _sign_violations(safe, data)
    verdict, reason = _verdict(best, coherence, band, mr, options.min_attenuation, alternative, violations)
    unc, modes_unc, delay_unc = _uncertainties(data, best)
    return CoupledFit(model=best.model, chains=best.chains, structure=best.structure, band_hz=band,
                      band_reason=band_reason, heldout=best.heldout, tried={r.structure: r.heldout.chi2 for r in rows},
                      verdict=verdict, reason=reason, uncertainties=unc, mode_uncertainties_hz=modes_unc,
                      delay_uncertainties_s=delay_unc,
                      polarity_source="declared" if options.polarity is not None else "data",
                      coherence_median=coherence, n_bins=int(sel.sum()), alternative=alternative,
                      sign_safe=best.sign_safe)


def _rows(options: CoupledFitOptions) -> list[str]:
    if options.delays_s is not None:  # a declared delay is in every row
        return ["diagonal+delay", "coupled+delay"]
    return list(STRUCTURES)


def _allowed(structure: str, options: CoupledFitOptions) -> bool:
    coupled, delayed = structure.startswith("coupled"), structure.endswith("+delay")
    if not options.coupling and coupled:
        return False
    return options.delay is None or options.delays_s is not None or options.delay == delayed


def _band(mr: MatrixResponse, given) -> tuple[tuple[float, float], str]:
    """The fit band and why: 0.5 x the lowest to 4 x the highest peak of sigma_max(G) w^2, within the data."""
    lo_data, hi_data = float(mr.f_hz[0]), float(mr.f_hz[-1])
    if given is not None:
        lo, hi = sorted(float(v) for v in given)
        if hi <= lo_data or lo >= hi_data:
            raise FitError(f"--band {lo:g}-{hi:g} Hz lies outside the data ({lo_data:.4g}-{hi_data:.4g} Hz)")
        return (max(lo, lo_data), min(hi, hi_data)), "given (--band)"
    from scipy.signal import find_peaks

    w2 = np.linalg.norm(mr.response, ord=2, axis=(1, 2)) * (2 * np.pi * mr.f_hz) ** 2
    level = np.log(np.maximum(w2, 1e-300))
    peaks, _ = find_peaks(level, prominence=np.log(2.0))
    peaks = peaks[w2[peaks] >= w2[peaks].max() / 16] if peaks.size else peaks
    if not peaks.size:
        return (lo_data, hi_data), "no peak of sigma_max(G) w^2 stands out: every bin"
    f_lo, f_hi = float(mr.f_hz[peaks].min()), float(mr.f_hz[peaks].max())
    band = (max(0.5 * f_lo, lo_data), min(4.0 * f_hi, hi_data))
    return band, f"0.5 x the lowest to 4 x the highest peak of sigma_max(G) w^2 ({f_lo:.4g}, {f_hi:.4g} Hz)"


@dataclass(frozen=True)
class _FitData:
    """The band's bins and what every row's fit and held-out judging use."""

    f_hz: np.ndarray
    G: np.ndarray  # bin-by-bin H1 over all records
    smoothed: np.ndarray  # the smoothed response: the sign rule's reference
    sigma: np.ndarray  # each entry's uncertainty with the floor, over the square root of the emphasis
    emphasis: np.ndarray  # (n,) each bin's weight
    records: RecordSums
    noise: np.ndarray  # (n, N) output noise power per block, from the records' spread
    fs_hz: float
    output_kind: str
    options: CoupledFitOptions
    smooth_bins: int = 1

    def smoothed_like(self, G_hat: np.ndarray) -> np.ndarray:
        """A model's response smoothed as ``smoothed`` was (H1 of the window's sums, G_hat S_uu per
        bin): the window's bias at a lightly damped peak then cancels from a comparison."""
        suu = self.records.suu.sum(axis=0)
        num, den = window_sums(G_hat @ suu, self.smooth_bins), window_sums(suu, self.smooth_bins)
        return np.swapaxes(np.linalg.solve(np.swapaxes(den, -1, -2), np.swapaxes(num, -1, -2)), -1, -2)

    @classmethod
    def of(cls, mr: MatrixResponse, sel: np.ndarray, options: CoupledFitOptions) -> _FitData:
        G = mr.raw_response[sel]
        diag = np.abs(np.einsum("kii->ki", mr.response[sel]))
        scale = np.sqrt(diag[:, :, None] * diag[:, None, :])
        f = mr.f_hz[sel]
        peaks = f[np.argmax(diag * (2 * np.pi * f[:, None]) ** 2, axis=0)]  # each axis's structural peak
        emphasis = 1.0 + MODE_EMPHASIS * np.exp(-0.5 * (np.log(f[:, None] / peaks[None, :]) / MODE_WIDTH) ** 2).sum(1)
        sigma = np.sqrt(mr.uncertainty[sel] ** 2 + (ERROR_FLOOR * scale) ** 2) / np.sqrt(emphasis)[:, None, None]
        inv_diag = np.real(np.einsum("kjj->kj", np.linalg.inv(mr.records.suu[:, sel].sum(axis=0))))
        noise = (mr.uncertainty[sel] ** 2 / inv_diag[:, None, :]).mean(axis=2)
        return cls(f, G, mr.response[sel], sigma, emphasis, mr.records.subset(bins=np.flatnonzero(sel)), noise,
                   mr.sample_rate_hz, mr.output_kind, options, mr.smooth_bins)


class _Params:
    """theta <-> (M, B, K, delays): each matrix D^1/2 (L L^T + 1e-9 I) D^1/2 (D its start's diagonal,
    L lower triangular with a log diagonal; only the diagonal for the diagonal rows), then the free
    delays, each tau = MAX_DELAY_S sin^2 q."""

    def __init__(self, start: tuple[np.ndarray, ...], coupled: bool, free_delays: bool):
        self.n = start[0].shape[0]
        self.scale = [np.sqrt(np.diag(m)) for m in start]
        self.coupled, self.free_delays = coupled, free_delays
        self.tril = np.tril_indices(self.n) if coupled else (np.arange(self.n), np.arange(self.n))

    def theta(self, mats, delays) -> np.ndarray:
        parts = []
        for m, s in zip(mats, self.scale, strict=True):
            norm = m / np.outer(s, s) if self.coupled else np.diag(np.diag(m) / s**2)
            L = np.linalg.cholesky(norm)
            L[np.diag_indices(self.n)] = np.log(np.diag(L))
            parts.append(L[self.tril])
        # a delay is tau = MAX_DELAY_S sin^2 q: within [0, MAX_DELAY_S] with q unbounded, so the fit runs
        # unbounded
        q = np.arcsin(np.sqrt(np.clip(np.asarray(delays, dtype=float) / MAX_DELAY_S, 1e-6, 1.0)))
        return np.concatenate([*parts, q if self.free_delays else []])

    def matrices(self, theta) -> tuple[list[np.ndarray], np.ndarray | None]:
        k = len(self.tril[0])
        mats = []
        for i, s in enumerate(self.scale):
            L = np.zeros((self.n, self.n))
            L[self.tril] = theta[i * k:(i + 1) * k]
            L[np.diag_indices(self.n)] = np.exp(np.clip(np.diag(L), -30.0, 30.0))  # a step far out stays finite
            LL = L @ L.T
            # a ridge of 1e-9 of its trace keeps the matrix definite to rounding where the data push a
            # direction to zero (an undamped mode shape) or a trial step far out
            mats.append(np.outer(s, s) * (LL + 1e-9 * np.trace(LL) * np.eye(self.n)))
        return mats, (MAX_DELAY_S * np.sin(theta[3 * k:]) ** 2 if self.free_delays else None)


def _fit_row(data: _FitData, structure: str, *, sign_bins: np.ndarray | None = None, theta0=None) -> _Row:
    """One row of the table: start (or ``theta0``), then least squares of the weighted complex
    residuals; with ``sign_bins`` (a mask of the band's bins) sign-safe: a penalty wherever, on those
    bins, max over wall directions of Re(n^T G_hat n / n^T G n) exceeds 1 - SIGN_MARGIN
    (:func:`_sign_ratio`, G the smoothed response)."""
    from scipy.optimize import least_squares

    coupled, delayed = structure.startswith("coupled"), structure.endswith("+delay")
    opts = data.options
    declared = np.asarray(opts.delays_s) if opts.delays_s is not None else None
    mats, polarity, delay0 = _start(data, coupled, delayed, declared)
    params = _Params(mats, coupled, delayed and declared is None)
    n = data.G.shape[1]

    def chains_for(delays) -> AxisChains:
        d = declared if declared is not None else (delays if delays is not None else np.zeros(n))
        return AxisChains(tuple(float(v) for v in d), polarity, opts.sensor_gain or (1.0,) * n,
                          opts.sensor_latency_s or (0.0,) * n)

    def model_of(theta):
        (M, B, K), delays = params.matrices(theta)
        return CoupledModel(M, B, K), chains_for(delays)

    order = OUTPUT_ORDER[data.output_kind]

    def residuals(theta):
        mats, delays = params.matrices(theta)  # positive definite by construction
        try:
            with np.errstate(all="ignore"):  # a trial step far out: its residuals are replaced below
                g = _sampled(mats, data.f_hz, data.fs_hz, chains_for(delays), order)
        except np.linalg.LinAlgError:
            g = np.full(data.G.shape, np.nan)
        r = (g - data.G) / data.sigma
        r = np.concatenate([r.real.ravel(), r.imag.ravel()])
        if sign_bins is not None:  # each mode bin's excess over the margin, weighted far above the noise
            excess = _sign_ratio(data.smoothed_like(g)[sign_bins], data.smoothed[sign_bins]) - 1 + SIGN_MARGIN
            r = np.concatenate([r, SIGN_PENALTY * 0.01 * np.logaddexp(0.0, excess / 0.01)])  # a smooth hinge
        return np.where(np.isfinite(r), r, 1e8)

    theta0 = params.theta(mats, np.full(n, delay0)) if theta0 is None else np.asarray(theta0)
    try:
        # the sign-safe refit starts at the plain fit's solution, and its penalty's kinks slow LM: it has
        # a tenth of the budget (a refit that does not reach the rule in it is judged as it ends)
        budget = (10 if sign_bins is not None else 100) * (theta0.size + 1)
        sol = least_squares(residuals, theta0, x_scale="jac", method="lm", max_nfev=budget, ftol=1e-5, xtol=1e-6)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise FitError(f"the {structure} fit failed: {exc}") from None
    model, chains = model_of(sol.x)
    return _Row(structure, model, chains, sol.x, np.asarray(sol.jac), float(2 * sol.cost), sign_bins is not None,
                model_of)


def _start(data: _FitData, coupled: bool, delayed: bool, declared) -> tuple[tuple[np.ndarray, ...], tuple, float]:
    """(M, B, K), the polarity and one common delay from the dynamic stiffness Z = G^-1 (module docstring)."""
    n = data.G.shape[1]
    w = 2 * np.pi * data.f_hz
    opts = data.options
    Z = np.linalg.inv(data.G)
    latency = np.asarray(opts.sensor_latency_s or (0.0,) * n)
    gain = np.asarray(opts.sensor_gain or (1.0,) * n) * np.asarray(opts.polarity or (1,) * n)
    half = 0.5 / data.fs_hz  # the hold's half-sample delay

    def corrected(delays):  # X^-1 = D Z L S, continuous
        Dr = np.exp(-1j * w[:, None] * (np.asarray(delays) + half))[:, :, None]
        return Dr * Z * np.exp(-1j * w[:, None] * latency)[:, None, :] * gain[None, None, :]

    grid = ([np.asarray(declared)] if declared is not None else
            [np.full(n, t) for t in np.arange(0.0, MAX_DELAY_S, 1e-4)] if delayed else [np.zeros(n)])
    fits = [_stiffness_fit(corrected(d), w) for d in grid]
    best = int(np.argmin([f[1] for f in fits]))
    mats = fits[best][0]
    polarity = opts.polarity
    if polarity is None:
        signs = np.sign(np.stack([np.diag(m) for m in mats]).sum(axis=0) + 1e-300)  # majority of M, B, K
        polarity = tuple(int(s) if s != 0 else 1 for s in signs)
        mats = _stiffness_fit(corrected(grid[best]) * np.asarray(polarity)[None, None, :], w)[0]
    spd = tuple(_positive_definite(m, coupled) for m in mats)
    return spd, tuple(polarity), float(np.mean(grid[best]))


def _stiffness_fit(Zc: np.ndarray, w: np.ndarray) -> tuple[tuple[np.ndarray, ...], float]:
    """Each entry's K - w^2 M + j w B by weighted linear least squares (the normal equations, every
    entry at once); the matrices symmetrised, and the relative residual."""
    # squared weights: every entry relative to its bin's size of Z (a diagonal entry of Z crosses zero
    # between the modes of a coupled device; the matrix's norm does not)
    q = np.broadcast_to((1.0 / np.linalg.norm(Zc, ord=2, axis=(1, 2)) ** 2)[:, None, None], Zc.shape)
    w2 = (w**2)[:, None, None]
    s0, s2, s4 = q.sum(0), (q * w2).sum(0), (q * w2**2).sum(0)
    r0, r2 = (q * Zc.real).sum(0), (q * w2 * Zc.real).sum(0)
    det = s0 * s4 - s2 * s2
    K = (s4 * r0 - s2 * r2) / det
    M = (s2 * r0 - s0 * r2) / det
    B = (q * w[:, None, None] * Zc.imag).sum(0) / s2
    fit = K[None] - w2 * M[None] + 1j * w[:, None, None] * B[None] - Zc
    return tuple(0.5 * (X + X.T) for X in (M, B, K)), float(np.sum(q * np.abs(fit) ** 2))


def _positive_definite(X: np.ndarray, coupled: bool) -> np.ndarray:
    """The nearest symmetric matrix with eigenvalues at least 1e-3 of the largest (|diagonal| for the
    diagonal rows)."""
    if not coupled:
        d = np.abs(np.diag(X))
        return np.diag(np.maximum(d, 1e-3 * d.max() + 1e-300))
    lam, V = np.linalg.eigh(X)
    top = max(float(np.max(np.abs(lam))), 1e-300)
    return (V * np.maximum(lam, 1e-3 * top)) @ V.T


def _heldout(data: _FitData, row: _Row) -> HeldOutFigures:
    """Leave one record out: the row refitted to the others (one Gauss-Newton step) predicts it."""
    rec = data.records
    n_rec = rec.n_records
    G_hat = sampled_response(row.model, data.f_hz, data.fs_hz, row.chains, output_kind=data.output_kind)
    if n_rec < 2:
        predictions = [G_hat]
        ceiling = [G_hat]
    else:
        J = row.jac
        pinv = _pinv(J)
        m = 2 * data.G.size  # the data's rows (a sign-safe row has its penalty's below them)
        ceiling = [rec.subset(records=np.delete(np.arange(n_rec), r)).response() for r in range(n_rec)]
        predictions = []
        for G_other in ceiling:
            d = (G_other - data.G) / data.sigma
            rhs = np.zeros(J.shape[0])
            rhs[:m] = np.concatenate([d.real.ravel(), d.imag.ravel()])
            step = (J @ (pinv @ rhs))[:m]
            half = m // 2
            predictions.append(G_hat + (step[:half] + 1j * step[half:]).reshape(G_hat.shape) * data.sigma)
    chi2 = [_chi2(rec, r, P, data.noise) for r, P in enumerate(predictions)]
    chi2_ceiling = [_chi2(rec, r, P, data.noise) for r, P in enumerate(ceiling)]
    own = rec.record_responses()
    att = np.stack([coupled_attenuation(own[r], P) for r, P in enumerate(predictions)])  # (R, n)
    modes = _mode_bins(row.model, data.f_hz)
    per_bin = np.median(att, axis=0)
    per_axis = np.median([_axis_attenuation(rec, r, P) for r, P in enumerate(predictions)], axis=0)
    return HeldOutFigures(
        method="leave-one-record-out" if n_rec >= 2 else "in-sample", n_records=n_rec,
        chi2=float(np.mean(chi2)), chi2_ceiling=float(np.mean(chi2_ceiling)) if n_rec >= 2 else float("nan"),
        attenuation_median=float(np.median(np.median(att, axis=1))),
        attenuation_at_modes=float(np.median(np.median(att[:, modes], axis=1))) if modes.any() else float("nan"),
        attenuation_min=float(np.min(per_bin)), per_axis_attenuation=tuple(float(v) for v in per_axis))


def _pinv(J: np.ndarray) -> np.ndarray:
    """J^+ through the column-scaled normal matrix, singular values below 1e-6 of the largest dropped."""
    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    lam, V = np.linalg.eigh((J / scale).T @ (J / scale))
    keep = lam > (1e-6) ** 2 * lam.max()
    return ((V[:, keep] / lam[keep]) @ V[:, keep].T @ (J / scale).T) / scale[:, None]


def _residual_power(rec: RecordSums, r: int, G: np.ndarray) -> np.ndarray:
    """sum over record r's blocks of |X_b - G U_b|^2, per bin and output: (n, N)."""
    cross = np.real(np.einsum("kij,kij->ki", G, rec.sxu[r].conj()))
    quad = np.real(np.einsum("kij,kjl,kil->ki", G, rec.suu[r], G.conj()))
    return np.maximum(rec.sxx[r] - 2 * cross + quad, 0.0)


def _chi2(rec: RecordSums, r: int, G: np.ndarray, noise: np.ndarray) -> float:
    return float(np.mean(_residual_power(rec, r, G) / (rec.blocks[r] * noise)))


def _axis_attenuation(rec: RecordSums, r: int, G: np.ndarray) -> np.ndarray:
    """Each output's |X| / |X - X_hat| over the band (sums over the bins), record r: (N,)."""
    return np.sqrt(rec.sxx[r].sum(axis=0) / np.maximum(_residual_power(rec, r, G).sum(axis=0), 1e-300))


def _mode_bins(model: CoupledModel, f_hz: np.ndarray) -> np.ndarray:
    near = np.zeros(f_hz.size, bool)
    for m in model.modes():
        near |= (f_hz >= MODE_BAND[0] * m.frequency_hz) & (f_hz <= MODE_BAND[1] * m.frequency_hz)
    return near


def _verdict(row: _Row, coherence: float, band, mr: MatrixResponse, min_attenuation: float,
             alternative: str | None, sign_violations: int) -> tuple[str, str]:
    h = row.heldout
    if not coherence >= MIN_USABLE_COHERENCE:
        return "unsupported", (f"median multiple coherence {coherence:.2f} over the band is below "
                               f"{MIN_USABLE_COHERENCE}: the forces do not explain the motion")
    outside = [m.frequency_hz for m in row.model.modes() if not band[0] <= m.frequency_hz <= band[1]]
    if len(row.model.modes()) < row.model.n_axes or outside:
        where = f"at {', '.join(f'{f:.4g}' for f in outside)} Hz" if outside else "overdamped"
        return "poor", f"a mode lies outside the fit band {band[0]:.4g}-{band[1]:.4g} Hz ({where})"
    if mr.quiet_motion > MAX_QUIET_MOTION:
        return "poor", (f"the axes move where no logged force acts ({mr.quiet_motion:.2g} times their motion "
                        "at rest): a force the log does not hold moves them (log every axis)")
    if h.n_records < 2:
        return "poor", ("one record: nothing was held out, so the model's prediction is untested; record at "
                        "least two trials (or whole periods of a multisine)")
    if alternative is not None:
        return "poor", f"the {alternative} structure, which the options excluded, predicts held-out records better"
    if not h.attenuation_at_modes >= min_attenuation:
        return "poor", (f"held-out coupled attenuation around the modes {h.attenuation_at_modes:.3g} is below "
                        f"{min_attenuation:g}")
    if sign_violations:
        return "poor", (f"Eq. 6's sign rule fails around the modes on {sign_violations} bin(s): along some wall "
                        f"direction n, Re(n^T G_hat n / n^T G n) exceeds 1 + {SIGN_TOLERANCE:g} at 3 sigma (the "
                        "filter over-estimates the master there, even refitted sign-safe)")
    if coherence < MIN_COHERENCE:
        return "poor", f"median multiple coherence {coherence:.2f} over the band is below {MIN_COHERENCE}"
    safe = ", refitted sign-safe" if row.sign_safe else ""
    return "good", (f"held-out coupled attenuation around the modes {h.attenuation_at_modes:.3g} >= "
                    f"{min_attenuation:g}, {h.n_records} records, Eq. 6's sign kept along every wall{safe}")


def _uncertainties(data: _FitData, row: _Row) -> tuple[dict[str, np.ndarray], tuple[float, ...], tuple[float, ...]]:
    """1-sigma of M, B, K's entries, the modes' frequencies and the delays, propagated by finite
    differences from the fit's covariance: the sandwich s^2 A W^2 A^T, A = J^+ over the data's rows
    (J weighted by the emphasis w), s^2 = max(1, chi2/dof) of the unweighted residuals: the emphasis
    shapes the estimate, not the noise."""
    J = row.jac
    m = 2 * data.G.size
    w2 = np.tile(np.repeat(data.emphasis, data.G[0].size), 2)
    G_hat = sampled_response(row.model, data.f_hz, data.fs_hz, row.chains, output_kind=data.output_kind)
    chi2 = float(np.sum(np.abs(G_hat - data.G) ** 2 / (data.sigma**2 * data.emphasis[:, None, None])))
    A = _pinv(J)[:, :m]
    cov = (A * w2) @ A.T * max(1.0, chi2 / max(m - J.shape[1], 1))

    def figures(theta):
        model, chains = row.model_of(theta)
        freqs = [m.frequency_hz for m in model.modes()]
        freqs = (freqs + [np.nan] * model.n_axes)[: model.n_axes]
        return np.concatenate([model.mass_matrix.ravel(), model.damping_matrix.ravel(),
                               model.stiffness_matrix.ravel(), freqs, chains.delays_s])

    base = figures(row.theta)
    D = np.zeros((base.size, J.shape[1]))
    for p in range(J.shape[1]):
        h = 1e-6 * max(1.0, abs(row.theta[p]))
        t = row.theta.copy()
        t[p] += h
        D[:, p] = (figures(t) - base) / h
    sigma = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", D, cov, D), 0.0))
    n = row.model.n_axes
    mats = {name: sigma[i * n * n:(i + 1) * n * n].reshape(n, n)
            for i, name in enumerate(("mass_matrix", "damping_matrix", "stiffness_matrix"))}
    return mats, tuple(float(v) for v in sigma[3 * n * n:3 * n * n + n]), tuple(float(v) for v in sigma[-n:])


def _directions(n: int) -> np.ndarray:
    """Unit wall normals: the axes, every pair's diagonals (e_i +- e_j)/sqrt 2, and 64 spread at random
    (a fixed draw): where a wall's normal may point."""
    dirs = [np.eye(n)]
    for i in range(n):
        for j in range(i + 1, n):
            for sign in (1.0, -1.0):
                v = np.zeros(n)
                v[i], v[j] = 1.0, sign
                dirs.append(v[None] / np.sqrt(2))
    spread = np.random.default_rng(0).standard_normal((64, n))
    dirs.append(spread / np.linalg.norm(spread, axis=1, keepdims=True))
    return np.concatenate(dirs)


def _sign_ratio(G_hat: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Per bin, max over wall directions n of Re(n^T G_hat n / n^T G n): above 1 the cancellation
    reverses Eq. 6's sign for a wall along n."""
    n = _directions(G.shape[1])
    b = np.einsum("di,kij,dj->kd", n, G, n)
    seen = np.abs(b) >= SEEN * np.abs(b).max(axis=1, keepdims=True)
    return np.max(np.where(seen, (np.einsum("di,kij,dj->kd", n, G_hat, n) / b).real, -np.inf), axis=1)


def _sign_violations(row: _Row, data: _FitData) -> int:
    """Bins around the modes where the sign rule fails against the smoothed response at 3 sigma."""
    G_hat = data.smoothed_like(sampled_response(row.model, data.f_hz, data.fs_hz, row.chains,
                                                output_kind=data.output_kind))
    n = _directions(G_hat.shape[1])
    a, b = np.einsum("di,kij,dj->kd", n, G_hat, n), np.einsum("di,kij,dj->kd", n, data.smoothed, n)
    sigma2 = (data.sigma**2 * data.emphasis[:, None, None]) / data.smooth_bins  # the smoothed response's
    sd = np.abs(a) * np.sqrt(np.einsum("di,kij,dj->kd", n**2, sigma2, n**2)) / np.abs(b) ** 2
    seen = np.abs(b) >= SEEN * np.abs(b).max(axis=1, keepdims=True)
    bad = np.any(seen & ((a / b).real - 3 * sd > 1 + SIGN_TOLERANCE), axis=1)
    return int(np.sum(bad & _mode_bins(row.model, data.f_hz)))
