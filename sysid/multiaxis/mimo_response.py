"""The N x N frequency response of an N-axis master from its logs: H1 over N independent excitations.

A force on axis j moves every axis i: X(k) = G(k) U(k) at each DFT bin k, G's entry [i, j] the
motion of axis i per force on axis j. One block of samples gives N equations per bin for N^2
unknowns, so G needs blocks whose forces are independent: the segments of a sweep played on one
axis at a time, or those of a multisine with Hadamard signs
(:func:`sysid.multiaxis.excitation.for_axes`). Over the blocks b (and a window of bins),

    G = S_xu S_uu^-1,   S_xu = sum_b X_b U_b^H,   S_uu = sum_b U_b U_b^H,

the H1 estimator of a multiple-input system, and the multiple coherence of output i,
gamma_i^2 = (S_xu S_uu^-1 S_ux)_ii / S_xx,ii, the fraction of its power the N forces explain
(J. S. Bendat and A. G. Piersol, *Random Data*, 4th ed., Wiley 2010, Ch. 7).

Blocks are found from the force alone (:func:`_blocks`), never from a file's names:

* periodic: the smallest period P whose blocks repeat the one before (within 0.1 %); a block that
  does not (the first, and the first after each sign change) holds a transient and is dropped;
* segments: runs in which one axis alone has force; each is a block from the sample before its
  first force, all cut to the shortest run, and must end at rest (the design's tail). The motion
  outside every block, where no logged force acts, is compared with the motion at rest at the
  blocks' ends (their last fifth, if its force is zero): ``quiet_motion``, the ratio of the
  outputs' rms sample-to-sample change, is about 1 or undefined for a log of every axis; a force
  the log does not hold (an axis left out) moves the axes there.

Blocks with the same force are the same pattern; the r-th block of every pattern in a trial is
record r, the unit held out when a model is judged (:mod:`sysid.multiaxis.coupled_fit`).
Each block's output has the line joining its end points removed (a slow drift), and a velocity
or acceleration output is divided by (j w)^n, as for one axis: ``response`` is position per force.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.checks import check_output_kind, check_rate
from sysid.errors import InputError, ParameterError

__all__ = ["MatrixResponse", "RecordSums", "axis_recording", "matrix_response", "matrix_response_from_recording",
           "window_sums"]

SAME_FORCE = 1e-3  # blocks whose forces differ by less than this (relative) repeat each other

MIN_BLOCK_SAMPLES = 100

MIN_INPUT_FRACTION = 1e-4  # a bin is kept where every axis has this fraction of the largest input power

MIN_NOISE_WINDOW = 5  # bins over which the residual power is averaged for the uncertainty


@dataclass(frozen=True)
class RecordSums:
    """Each record's sums at the kept bins: ``sxu`` (R, n, N, N) of X U^H, ``suu`` (R, n, N, N) of
    U U^H, ``sxx`` (R, n, N) of |X_i|^2 (X position-normalised), over its ``blocks`` (R,) blocks."""

    sxu: np.ndarray
    suu: np.ndarray
    sxx: np.ndarray
    blocks: np.ndarray

    @property
    def n_records(self) -> int:
        return int(self.sxu.shape[0])

    def subset(self, records=None, bins=None) -> RecordSums:
        r = slice(None) if records is None else np.asarray(records)
        k = slice(None) if bins is None else np.asarray(bins)
        return RecordSums(self.sxu[r][:, k], self.suu[r][:, k], self.sxx[r][:, k], self.blocks[r])

    def response(self) -> np.ndarray:
        """H1 over all records, bin by bin: (n, N, N)."""
        return _h1(self.sxu.sum(axis=0), self.suu.sum(axis=0))

    def record_responses(self) -> np.ndarray:
        """Each record's own H1: (R, n, N, N)."""
        return _h1(self.sxu, self.suu)


@dataclass(frozen=True)
class MatrixResponse:
    """The empirical N x N response of an N-axis master, position per force.

    Attributes
    ----------
    f_hz : (n,) float
        Kept bins [Hz] (every axis excited; DC and Nyquist excluded).
    response : (n, N, N) complex
        H1 over all records and a boxcar of ``smooth_bins`` bins [m/N]; [k, i, j] axis i per force on j.
    raw_response : (n, N, N) complex
        H1 over all records, bin by bin.
    uncertainty : (n, N, N) float
        1-sigma of each entry of ``raw_response``: sigma_i^2 [S_uu^-1]_jj, sigma_i^2 the residual power
        of output i per degree of freedom (over records, averaged over >= 5 bins).
    coherence : (n, N) float
        Multiple coherence of each output over records and the smoothing window.
    input_power : (n, N) float
        Mean |U_j|^2 per block [N^2], unscaled DFT.
    records : RecordSums
        Each record's sums, for predicting one record from the others.
    layout : {"periodic", "segments"}
    """

    f_hz: np.ndarray
    response: np.ndarray
    raw_response: np.ndarray
    uncertainty: np.ndarray
    coherence: np.ndarray
    input_power: np.ndarray
    records: RecordSums
    sample_rate_hz: float
    record_samples: int
    layout: str
    output_kind: str = "position"
    smooth_bins: int = 1
    n_blocks: int = 0
    axis_names: tuple[str, ...] = ()
    quiet_motion: float = float("nan")  # segments: motion outside the blocks over the motion at rest in them

    @property
    def n_axes(self) -> int:
        return int(self.response.shape[1])

    @property
    def n_records(self) -> int:
        return self.records.n_records


def _h1(sxu: np.ndarray, suu: np.ndarray) -> np.ndarray:
    """S_xu S_uu^-1 over the last two axes (S_uu Hermitian positive definite)."""
    return np.swapaxes(np.linalg.solve(np.swapaxes(suu, -1, -2), np.swapaxes(sxu, -1, -2)), -1, -2)


def matrix_response_from_recording(rec, *, smooth: int | None = None) -> MatrixResponse:
    """:func:`matrix_response` of an N-axis :class:`~sysid.io.recording.Recording` (every trial)."""
    if rec.n_axes < 2:
        raise InputError("the log has one axis: the one-axis ETFE (sysid.identification.etfe) estimates it")
    resp = matrix_response([t.force for t in rec.trials], [t.output for t in rec.trials], rec.sample_rate_hz,
                           output_kind=rec.output_kind, smooth=smooth)
    return resp if not rec.axis_names else _named(resp, rec.axis_names)


def axis_recording(rec, axis: str):
    """One axis of an N-axis recording played one axis at a time: per trial, that axis's force and
    output over its own segment (the block :func:`matrix_response` takes), as a one-axis recording
    for the one-axis fit (its full two-mass model)."""
    from dataclasses import replace

    from sysid.io.recording import Trial

    names = list(rec.axis_names) or [str(i + 1) for i in range(rec.n_axes)]
    if axis not in names:
        raise InputError(f"--axis {axis!r}: the log's axes are {', '.join(names)}")
    j = names.index(axis)
    starts, patterns, length, layout = _blocks([t.force for t in rec.trials])
    if layout != "segments":
        raise InputError(f"--axis {axis}: the force excites every axis at once ({layout}); one axis's own "
                         "response needs a log played one axis at a time (teleid excite --axes N with a sweep)")
    trials = []
    for t, s, p in zip(rec.trials, starts, patterns, strict=True):
        for b in s[p == j]:
            trials.append(Trial(name=f"{t.name}-{axis}" if len(s[p == j]) == 1 else f"{t.name}-{axis}-{b}",
                                force=t.force[b:b + length, j].copy(), output=t.output[b:b + length, j].copy(),
                                source=t.source))
    x_unit, f_unit = rec.axis_units[j] if rec.axis_units else (rec.position_unit, rec.force_unit)
    return replace(rec, trials=tuple(trials), position_unit=x_unit, force_unit=f_unit, axis_names=(), axis_units=())


def _named(resp: MatrixResponse, names) -> MatrixResponse:
    from dataclasses import replace

    return replace(resp, axis_names=tuple(names))


def matrix_response(forces, outputs, fs_hz: float, *, output_kind: str = "position",
                    smooth: int | None = None) -> MatrixResponse:
    """Estimate G (N x N) from trials of N-axis force and output (module docstring).

    Parameters
    ----------
    forces, outputs : sequence of (samples, N) arrays
        Each trial's force [N] (held over each period) and output (position, velocity or
        acceleration, sampled before the force of that period acts).
    fs_hz : float
    output_kind : {"position", "velocity", "acceleration"}
    smooth : int, optional
        Boxcar width over kept bins for ``response`` and the coherence (1: none). None: 1 for a
        periodic excitation (its bins, averaged over periods, lie a period's inverse apart, and a
        window would flatten a lightly damped mode), 5 for segments (as for one axis).

    Returns
    -------
    MatrixResponse

    Raises
    ------
    InputError
        The force is neither periodic with repeating blocks nor played one axis at a time; an
        axis is never excited; no bin is excited on every axis.

    Examples
    --------
    Two uncoupled axes whose output is last period's force, x[k] = f[k - 1]: G = z^-1 I.

    >>> import numpy as np
    >>> from sysid.identification.excitation import MultisineDesign, multisine
    >>> from sysid.multiaxis.excitation import for_axes
    >>> from sysid.multiaxis.mimo_response import matrix_response
    >>> f = for_axes(multisine(MultisineDesign(f_lo_hz=10, f_hi_hz=100, duration_s=0.4, periods=4)), 2).force_n
    >>> mr = matrix_response([f], [np.roll(f, 1, axis=0)], 5000.0)
    >>> mr.layout, mr.n_records
    ('periodic', 3)
    >>> bool(np.allclose(mr.raw_response, np.exp(-2j * np.pi * mr.f_hz / 5000.0)[:, None, None] * np.eye(2)))
    True
    """
    fs = check_rate(fs_hz)
    check_output_kind(output_kind)
    if smooth is not None and (int(smooth) != smooth or smooth < 1):
        raise ParameterError(f"smooth = {smooth!r} bins must be a whole number >= 1")
    forces = [np.asarray(f, dtype=float) for f in forces]
    outputs = [np.asarray(x, dtype=float) for x in outputs]
    starts, patterns, length, layout = _blocks(forces)
    smooth = smooth if smooth is not None else 1 if layout == "periodic" else 5
    spectra, n_blocks = _record_spectra(forces, outputs, starts, patterns, length)
    f_hz = np.arange(spectra.sxu.shape[1]) * fs / length
    keep = _excited(spectra.suu.sum(axis=0))
    keep[0] = False
    if not keep.any():
        raise InputError("no frequency is excited on every axis at once: the forces do not separate the axes")
    order = {"position": 0, "velocity": 1, "acceleration": 2}[output_kind]
    scale = 1.0 / (2j * np.pi * f_hz[keep]) ** order
    sums = spectra.subset(bins=np.flatnonzero(keep))
    sums = RecordSums(sums.sxu * scale[None, :, None, None], sums.suu, sums.sxx * np.abs(scale[None, :, None]) ** 2,
                      sums.blocks)
    resp = _estimate(sums, f_hz[keep], int(smooth), fs, length, layout, output_kind, n_blocks=n_blocks)
    if layout == "segments":
        from dataclasses import replace

        resp = replace(resp, quiet_motion=_quiet_motion(forces, outputs, starts, length))
    return resp


def _quiet_motion(forces, outputs, starts, length: int) -> float:
    """The largest over axes of rms(dx) outside the blocks where no force acts over rms(dx) at rest
    in the blocks' last fifth (NaN where either holds no sample)."""
    sums = {"outside": [0.0, 0], "rest": [0.0, 0]}
    for f, x, s in zip(forces, outputs, starts, strict=True):
        dx2 = np.diff(x, axis=0) ** 2
        idle = ~np.any(f[:-1] != 0, axis=1)
        inside, rest = np.zeros(idle.size, bool), np.zeros(idle.size, bool)
        for b in s:
            inside[b:b + length] = True
            rest[b + length - length // 5:b + length] = True
        for key, mask in (("outside", idle & ~inside), ("rest", idle & rest)):
            sums[key][0] = sums[key][0] + dx2[mask].sum(axis=0)
            sums[key][1] += int(mask.sum())
    (q, nq), (r, nr) = sums["outside"], sums["rest"]
    if nq == 0 or nr == 0:
        return float("nan")
    return float(np.max(np.sqrt((np.asarray(q) / nq) / np.maximum(np.asarray(r) / nr, 1e-300))))


def _estimate(sums: RecordSums, f_hz, smooth: int, fs: float, length: int, layout: str, output_kind: str, *,
              n_blocks: int) -> MatrixResponse:
    sxu, suu, sxx = (a.sum(axis=0) for a in (sums.sxu, sums.suu, sums.sxx))
    raw = _h1(sxu, suu)
    w_sxu, w_suu, w_sxx = (window_sums(a, smooth) for a in (sxu, suu, sxx))
    smoothed = _h1(w_sxu, w_suu)
    explained = np.real(np.einsum("kij,kij->ki", smoothed, w_sxu.conj()))  # (G S_ux)_ii
    coherence = np.clip(explained / np.where(w_sxx > 0, w_sxx, np.inf), 0.0, 1.0)
    n = raw.shape[1]
    width = max(smooth, MIN_NOISE_WINDOW)
    # The noise per block: the records' spread around the bin-by-bin fit, and the spread of the bins
    # around the window's fit (an error common to every record, the force's and the encoder's
    # quantisation of a replayed excitation, varies from bin to bin), whichever is larger.
    w2_sxu, w2_suu, w2_sxx = (window_sums(a, width) for a in (sxu, suu, sxx))
    window_resid = w2_sxx - np.real(np.einsum("kij,kij->ki", _h1(w2_sxu, w2_suu), w2_sxu.conj()))
    sigma2 = np.maximum(window_resid, 0.0) / max(n_blocks * min(width, f_hz.size) - n, 1)
    if sums.n_records >= 2:
        resid = np.maximum(sxx - np.real(np.einsum("kij,kij->ki", raw, sxu.conj())), 0.0)
        sigma2 = np.maximum(sigma2, window_sums(resid, width) / (width * max(n_blocks - n, 1)))
    inv_diag = np.real(np.diagonal(np.linalg.inv(suu), axis1=1, axis2=2))
    uncertainty = np.sqrt(sigma2[:, :, None] * inv_diag[:, None, :])
    power = np.real(np.diagonal(suu, axis1=1, axis2=2)) / max(n_blocks, 1)
    return MatrixResponse(f_hz=f_hz, response=smoothed, raw_response=raw, uncertainty=uncertainty,
                          coherence=coherence, input_power=power, records=sums, sample_rate_hz=fs,
                          record_samples=length, layout=layout, output_kind=output_kind, smooth_bins=smooth,
                          n_blocks=n_blocks)


def window_sums(a: np.ndarray, width: int) -> np.ndarray:
    """Centred boxcar sums of ``width`` bins along axis 0, shrinking at the ends (the smoothing window of
    ``MatrixResponse.response``: H1 of the window's sums)."""
    h = (width - 1) // 2
    if h == 0:
        return a
    c = np.concatenate([np.zeros_like(a[:1]), np.cumsum(a, axis=0)])
    i = np.arange(a.shape[0])
    lo, hi = np.clip(i - h, 0, a.shape[0]), np.clip(i + h + 1, 0, a.shape[0])
    return c[hi] - c[lo]


def _excited(suu: np.ndarray) -> np.ndarray:
    """Bins where every axis has input power and the forces are independent (S_uu well conditioned)."""
    diag = np.real(np.diagonal(suu, axis1=1, axis2=2))
    strong = diag.min(axis=1) >= MIN_INPUT_FRACTION * diag.max()
    eig = np.linalg.eigvalsh(suu[strong])
    ok = np.zeros(diag.shape[0], bool)
    ok[np.flatnonzero(strong)] = eig[:, 0] >= MIN_INPUT_FRACTION * eig[:, -1]
    return ok


def _record_spectra(forces, outputs, starts, patterns, length) -> tuple[RecordSums, int]:
    """Per record (the r-th block of every pattern of a trial), the sums over its blocks; the
    number of blocks in the records."""
    n_bins = length // 2 + 1 - (1 if length % 2 == 0 else 0)  # Nyquist excluded
    rows = []
    used = 0
    for f, x, s, p in zip(forces, outputs, starts, patterns, strict=True):
        idx = s[:, None] + np.arange(length)[None, :]
        U = np.fft.rfft(f[idx], axis=1)[:, :n_bins]  # (blocks, bins, N)
        nxt = np.where(s + length < f.shape[0], s + length, s)  # past the trial's end: at rest or periodic
        ramp = np.arange(length)[None, :, None] / length
        xb = x[idx] - (x[s][:, None, :] + ramp * (x[nxt] - x[s])[:, None, :])
        X = np.fft.rfft(xb, axis=1)[:, :n_bins]
        occurrence = np.array([np.sum(p[:i] == p[i]) for i in range(p.size)])
        for r in range(int(occurrence.max()) + 1):
            b = occurrence == r
            if np.unique(p[b]).size == np.unique(p).size:  # the record holds every pattern
                rows.append((np.einsum("bki,bkj->kij", X[b], U[b].conj()),
                             np.einsum("bki,bkj->kij", U[b], U[b].conj()), np.sum(np.abs(X[b]) ** 2, axis=0),
                             int(b.sum())))
                used += int(b.sum())
    if not rows:
        raise InputError("no record holds every force pattern of its trial")
    return RecordSums(*(np.stack(a) for a in zip(*rows, strict=True))), used


def _blocks(forces) -> tuple[list[np.ndarray], list[np.ndarray], int, str]:
    """(per trial the usable blocks' starts and their pattern ids, the block length, the layout)."""
    n_axes = {f.shape[1] if f.ndim == 2 else 1 for f in forces}
    if len(n_axes) != 1 or n_axes == {1}:
        raise InputError(f"every trial needs the same N >= 2 axes of force (found {sorted(n_axes)})")
    periods = {_period(f) for f in forces}
    if None not in periods and len(periods) == 1:
        P = periods.pop()
        assert P is not None
        found = [_periodic_blocks(f, P) for f in forces]
        return [s for s, _ in found], [p for _, p in found], P, "periodic"
    runs = [_runs(f) for f in forces]
    length = min(int(min(np.diff(np.r_[s, f.shape[0]]))) for (s, _), f in zip(runs, forces, strict=True))
    if length < MIN_BLOCK_SAMPLES:
        raise InputError(f"the force's segments are {length} samples long, fewer than {MIN_BLOCK_SAMPLES}")
    return [s for s, _ in runs], [a for _, a in runs], length, "segments"


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.max(np.abs(a - b)) <= SAME_FORCE * max(np.max(np.abs(b)), 1e-300))


def _period(f: np.ndarray) -> int | None:
    """The smallest period P of the force's power whose blocks repeat (some block equal to the one
    before it, every axis excited in those), else None."""
    e = np.sum(f * f, axis=1)
    n = e.size
    spec = np.fft.rfft(e, 2 * n)
    corr = np.fft.irfft(spec * spec.conj(), 2 * n)[: n // 2 + 1]
    c2 = np.concatenate([[0.0], np.cumsum(e * e)])
    lags = np.arange(corr.size)
    norm = np.sqrt(c2[n - lags] * (c2[n] - c2[lags]))
    r = np.where(norm > 0, corr / np.where(norm > 0, norm, 1.0), 0.0)
    for P in np.flatnonzero(r >= 1 - 1e-6)[:64]:
        if P >= MIN_BLOCK_SAMPLES and 2 * P <= n:
            blocks = f[: n // P * P].reshape(n // P, P, -1)
            steady = [b for b in range(1, blocks.shape[0]) if _same(blocks[b], blocks[b - 1])]
            if steady and np.all(np.max(np.abs(blocks[steady]), axis=(0, 1)) > 0):
                return int(P)
    return None


def _periodic_blocks(f: np.ndarray, P: int) -> tuple[np.ndarray, np.ndarray]:
    """Starts of the blocks that repeat the one before, and pattern ids (equal force, equal id)."""
    blocks = f[: f.shape[0] // P * P].reshape(-1, P, f.shape[1])
    steady = [b for b in range(1, blocks.shape[0]) if _same(blocks[b], blocks[b - 1])]
    first_of: list[int] = []  # the first block of each pattern
    ids = []
    for b in steady:
        same = [i for i, o in enumerate(first_of) if _same(blocks[b], blocks[o])]
        if not same:
            first_of.append(b)
        ids.append(same[0] if same else len(first_of) - 1)
    return np.array(steady) * P, np.array(ids)


def _runs(f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The segments of a force played one axis at a time: starts (the sample before each run's
    first force) and the axis of each run."""
    active = f != 0  # a segment's other axes are at exactly zero force
    if np.any(active.sum(axis=1) > 1):
        raise InputError("the force is neither periodic with repeating blocks (a multisine, whole periods) nor "
                         "played on one axis at a time, so the N columns of G cannot be separated; excite with "
                         "teleid excite --axes N")
    idx = np.flatnonzero(active.any(axis=1))
    axis = np.argmax(active[idx], axis=1)
    first = np.r_[0, np.flatnonzero(np.diff(axis)) + 1]
    missing = sorted(set(range(f.shape[1])) - set(axis[first].tolist()))
    if missing:
        raise InputError(f"axis {missing[0] + 1} has no force: every axis must be excited")
    return np.maximum(idx[first] - 1, 0), axis[first]
