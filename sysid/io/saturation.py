"""A saturated drive in a force record: the flat-top detector and the refusal rules.

A drive at its limit does not apply the force the log records, and the motion it causes is not the
linear response to the logged force: a fit would be wrong with no sign of it. Every log reader
passes each trial's force through :func:`check_drive`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.errors import InputError

__all__ = ["FlatTop", "check_drive", "flat_top"]


@dataclass(frozen=True)
class FlatTop:
    """A run of force samples pinned at an extreme of the record (:func:`flat_top`)."""

    side: str  # "maximum" or "minimum"
    level: float  # the extreme, in the log's force unit
    share: float  # fraction of all samples within the pinned band


_HIST_BINS = 1000  # fine histogram over the range: bins of 0.1 % of it
_FEW_LEVEL_SHARE = 0.9  # a few-level design puts this share ...
_FEW_LEVEL_BINS = 20  # ... into this many of 100 coarse bins (1 % of the range each)
_PINNED_SHARE = 1e-3  # a flat top holds at least 0.1 % of the samples (and at least 5) ...
_PINNED_MIN = 5
_PINNED_RATIO = 5.0  # ... and 5 times as many as the band 4 times as wide just inside it


def flat_top(force: np.ndarray) -> FlatTop | None:
    """The extreme at which a force record is clipped, or None if it is not.

    Parameters
    ----------
    force : ndarray
        One trial's force samples (finite).

    Returns
    -------
    FlatTop or None

    Notes
    -----
    A clipped drive leaves a point mass at an extreme of the force's distribution: many samples
    within a narrow band ``[L - w, L]`` at the extreme ``L`` and few in the band ``[L - 5 w,
    L - w)`` just inside. Every unclipped waveform spreads out toward its extremes: a sine, the
    most edge-heavy of them (arcsine density ``1/(pi sqrt(A^2 - x^2))``), puts
    ``sqrt(1)/(sqrt(5) - 1) = 0.81`` times as many samples in the outer band as in the inner, at
    any ``w``; noise and multisines far fewer. The record is flagged when the outer band holds at
    least 0.1 % of the samples (and 5) and 5 times the inner, for ``w`` = 1, 3 and 10 times the
    larger of 0.1 % of the range and the quantisation step at that extreme (so a plateau blurred
    by noise up to about 0.1 % of the range is still seen). Designed few-level signals are
    exempt: when 90 % of the samples fall into 20 of 100 equal bins (a binary or ternary
    sequence, with or without a fade or sensor noise) the two levels are the design, not a clip.

    Measured (tests/io/test_logs.py and the real data): no flag on sines, sweeps (the paper's),
    multisines, Gaussian and uniform noise, 5- and 8-bit quantised sines, binary and ternary
    sequences, the drive signals of two real benchmark recordings (largest ratio 0.87 against the threshold 5);
    flagged: a sweep clipped at 95 % of its peak, noise and multisines clipped at 60-70 %.
    Missed: noise or multisines clipped above 80 % of their peak (at most 0.2 % of the samples
    pinned) and plateaus blurred by noise above about 0.1 % of the range.
    """
    f = np.asarray(force, dtype=float)
    n = f.size
    lo, hi = float(f.min()), float(f.max())
    span = hi - lo
    if n == 0 or span <= 0:
        return None
    if _few_levels(f, lo, span):
        return None
    edge = 0.05 * span  # the bands of the largest scale lie within 5 % of the range from an extreme
    for side, level, dist in (("maximum", hi, hi - f[f >= hi - edge]), ("minimum", lo, f[f <= lo + edge] - lo)):
        counts = np.bincount(np.minimum((dist * (_HIST_BINS / span)).astype(np.int64), _HIST_BINS // 20),
                             minlength=_HIST_BINS // 20 + 1)
        share = _pinned_share(counts, n)
        if share is not None:
            return FlatTop(side=side, level=level, share=share)
    return None


def _few_levels(f: np.ndarray, lo: float, span: float) -> bool:
    sample = f[:: max(1, f.size // 100_000)]  # the shape of the histogram, not every sample
    coarse = np.bincount(np.minimum(((sample - lo) * (100 / span)).astype(np.int64), 99), minlength=100)
    return bool(np.sort(coarse)[::-1][:_FEW_LEVEL_BINS].sum() >= _FEW_LEVEL_SHARE * sample.size)


def _pinned_share(counts: np.ndarray, n: int) -> float | None:
    """counts[j]: samples 0.1 % of the range * [j, j+1) inside the extreme (the last bin: the rest)."""
    occupied = np.flatnonzero(counts[:-1])
    k0 = max(1, int(occupied[1])) if occupied.size > 1 else 1  # the quantisation step in bins
    cum = np.concatenate([[0], np.cumsum(counts)])
    for k in (k0, 3 * k0, 10 * k0):
        if 5 * k > counts.size - 1:
            break
        outer, inner = cum[k], cum[5 * k] - cum[k]
        if outer >= max(_PINNED_MIN, _PINNED_SHARE * n) and outer >= _PINNED_RATIO * inner:
            return float(outer / n)
    return None


# The limit's tolerance: a flat top within 1 % of the declared limit is the drive at its limit.
_AT_LIMIT = 0.99


def check_drive(force: np.ndarray, where: str, *, force_limit: float | None = None) -> tuple[str, ...]:
    """Refuse a force record from a saturated drive; return the warnings it gives.

    Parameters
    ----------
    force : ndarray
        One trial's force samples.
    where : str
        The file and trial, for messages.
    force_limit : float, optional
        The largest |force| the drive delivers, in the log's force unit (``--force-limit``).

    Returns
    -------
    tuple of str
        A warning when the force is flat-topped below a declared limit.

    Raises
    ------
    InputError
        |force| above ``force_limit``; a flat top within 1 % of ``force_limit``; a flat top
        with no limit declared.

    Notes
    -----
    A saturated drive does not apply the force the log records, and the motion it causes is not
    the linear response to the logged force: a fit would be wrong with no sign of it. So:

    * |force| above the declared limit: refused (the drive cannot have applied it);
    * flat-topped at the declared limit: refused (the drive was saturated);
    * flat-topped with no limit declared: refused, since the detector cannot tell whether the
      clip happened before the log (the logged force was applied; the fit is sound) or after
      (it was not); declaring the drive's limit with ``--force-limit`` says which;
    * flat-topped below the declared limit: accepted with a warning, as an excitation limited
      before it was logged, which the drive applied as logged.
    """
    f = np.asarray(force, dtype=float)
    if force_limit is not None:
        above = np.abs(f) > force_limit
        if above.any():
            i = int(np.argmax(np.abs(f)))
            raise InputError(
                f"{where}: |force| reaches {abs(f[i]):.6g} at sample {i} ({int(above.sum())} samples above "
                f"--force-limit {force_limit:g}): "
                "a drive cannot apply more than its limit, so the log is not the force the device felt; "
                "re-record with a smaller amplitude (or correct --force-limit)"
            )
    top = flat_top(f)
    if top is None:
        return ()
    pinned = f"{top.share:.1%} of the samples sit at its {top.side} {top.level:.6g}"
    if force_limit is None:
        raise InputError(
            f"{where}: the force is flat-topped: {pinned} (a clipped or saturated drive, which a linear fit "
            f"misreads); re-record with a smaller amplitude, or, if {abs(top.level):.6g} is below the drive's "
            "limit, declare that limit with --force-limit"
        )
    if abs(top.level) >= _AT_LIMIT * force_limit:
        raise InputError(
            f"{where}: the force is flat-topped at the drive's limit: {pinned}, within 1 % of --force-limit "
            f"{force_limit:g} (a saturated drive, which a linear fit misreads); re-record with a smaller amplitude"
        )
    return (f"{where}: the force is flat-topped: {pinned}, below --force-limit {force_limit:g}; taken as an "
            "excitation limited before it was logged, not as a saturated drive",)
