"""Which chain factors the data support: a ladder of structures and an F test between them.

The reduced model is fitted with the rungs of :data:`REDUCED_LADDER` in order (the bare model,
+ delay, + drive pole, and for a velocity or acceleration sensor + its AC coupling of order 1 or 2),
each started from the best smaller nested fits (its new factor inactive) and from the delay grid of
:mod:`sysid.identification.delay_start`. A larger structure replaces the one chosen so far when

    F = ((chi2_small - chi2_big) / (dp / 2)) / (chi2_big / dof_big) > F_CRIT (30)

and it lowers chi2 by at least MIN_CHI2_DROP (5 %): the F test alone added a spurious
high-pass to an actuator log (F ~ 100 for a 4.8 % drop), and a 1 % drop from a delay on a device
without latency reached F = 38. Delays that exist give F of 1e5-1e7. The ladder stops early once
a structure explains the data (chi_rms <= CHI_STOP) and at least three rungs were fitted.

With ``delay=False`` the delay rungs are still fitted, but only as alternatives: a structure that
cannot represent the data then has a significantly better alternative, which its verdict names.

A sensor's low-pass (an anti-alias roll-off, :data:`LOWPASS_RUNGS`: order 2 or 1, with or without the
drive pole, with each high-pass the sensor may have) is tried only after the ladder, and only when
its best eligible structure still misses the data (not :func:`sysid.identification.verdicts.explains`,
the verdict's own test: chi_rms > 2 unless the median says a few bins alone miss). Inside the band
its lag looks like a longer delay and its droop like a stiffer mode, so without it such a log is
fitted "poor" with the roll-off's group delay in the delay; on a log the ladder explains, nothing
changes, not even the time it takes. The rungs start from the best nested fits with the low-pass
ten times above the band (their response to 5e-5, :func:`extended`), from corners at 1 and 3 times
the band's top, and from the delay grid with those corners divided out; they join the F test like
any other rung. They stop once one explains the data (chi_rms <= CHI_STOP), order 2 (the usual
anti-alias filter) before order 1. Unless a low-pass structure is chosen, its fits are dropped and
the search's record (its alternatives, its F statistics) is the ladder's alone.
"""

from __future__ import annotations

from dataclasses import dataclass

from sysid.errors import FitError
from sysid.identification.chain_fit import ChainData, ChainFit, Structure, extended, f_statistic, fit_structure
from sysid.identification.delay_start import reduced_starts
from sysid.identification.verdicts import explains

__all__ = ["CHI_STOP", "F_CRIT", "LOWPASS_RUNGS", "MIN_CHI2_DROP", "REDUCED_LADDER", "StructureSearch", "better",
           "choose", "search_reduced"]

F_CRIT = 30.0


MIN_CHI2_DROP = 0.05


CHI_STOP = 1.5


REDUCED_LADDER = (
    Structure(),
    Structure(delay=True),
    Structure(delay=True, pole=True),
    Structure(delay=True, highpass=1),
    Structure(delay=True, highpass=2),
    Structure(delay=True, pole=True, highpass=1),
    Structure(delay=True, pole=True, highpass=2),
)


LOWPASS_RUNGS = tuple(Structure(delay=True, pole=pole, highpass=hp, lowpass=lp)
                      for lp in (2, 1) for pole in (False, True) for hp in (0, 1, 2))


LOWPASS_CORNERS = (1.0, 3.0)  # starts of a low-pass inside the band's reach: these times its top


@dataclass(frozen=True)
class StructureSearch:
    """The structures fitted (``fits``, in ladder order), which of them could be chosen
    (``eligible``), and the choice."""

    chosen: ChainFit
    fits: tuple[ChainFit, ...]
    eligible: tuple[bool, ...]

    def better_alternative(self) -> tuple[ChainFit, float] | None:
        """A fitted structure that explains the data significantly better than the chosen one
        (:func:`better`), with its F statistic; None when there is none."""
        best = None
        for fit in self.fits:
            if fit is not self.chosen and better(fit, self.chosen):
                F = f_statistic(self.chosen, fit)
                if best is None or F > best[1]:
                    best = (fit, F)
        return best

    def f_of(self, structure: Structure) -> float | None:
        """F of ``structure``'s fit against the chosen one (None when it was not fitted)."""
        for fit in self.fits:
            if fit.structure == structure and fit is not self.chosen:
                return f_statistic(self.chosen, fit) if fit.structure.n_params > self.chosen.structure.n_params \
                    else f_statistic(fit, self.chosen)
        return None


def better(big: ChainFit, small: ChainFit) -> bool:
    """``big`` explains the data significantly better: F > F_CRIT and a chi2 at least 5 % lower."""
    if big.structure.n_params < small.structure.n_params:
        return False
    return f_statistic(small, big) > F_CRIT and big.chi2 <= (1.0 - MIN_CHI2_DROP) * small.chi2


def search_reduced(data: ChainData, *, delay: bool | None = None, highpass: bool = False,
                   bare: bool = True) -> StructureSearch:
    """Fit the reduced ladder to ``data`` and choose a structure (module docstring).

    Parameters
    ----------
    data : ChainData
        The band's usable bins.
    delay : bool or None
        None: the delay is added when the data support it; True: every structure has one (the
        bare model is not tried); False: no chosen structure has one (the delay rung is fitted
        only as the alternative the verdict tests).
    highpass : bool
        Try the sensor's AC coupling (velocity and acceleration sensors).
    bare : bool
        Try the bare model (compared as the Tustin filter it runs as).

    Returns
    -------
    StructureSearch
    """
    ladder = [s for s in REDUCED_LADDER if (highpass or not s.highpass) and (bare or not s.bare)]
    if delay is True:
        ladder = [s for s in ladder if s.delay]
    elif delay is False:
        ladder = [s for s in ladder if not s.delay] + [Structure(pole=True), Structure(delay=True)]
    fits: list[ChainFit] = []
    eligible: list[bool] = []
    for structure in ladder:
        is_eligible = delay is not False or not structure.delay
        if is_eligible and len(fits) >= 3 and min(f.chi_rms for f, ok in zip(fits, eligible) if ok) <= CHI_STOP:
            continue
        nested = sorted((f for f in fits if f.structure.nests(structure)), key=lambda f: f.chi2)[:2]
        starts = [extended(f, structure) for f in nested]
        if structure.pole and nested and not nested[0].structure.pole:
            # a pole inside or near the band, where its gradient is not lost (a delay takes up the
            # lag of a pole that starts far above the band)
            starts += [extended(nested[0], structure, pole_hz=nested[0].data.band_hz[1] * k) for k in (0.5, 2.0)]
        if structure.highpass:
            for corner in (data.f_hz[0] / 2, data.f_hz[0] / 6):
                starts += reduced_starts(data, structure, highpass_hz=corner)
        else:
            starts += reduced_starts(data, structure)
        try:
            fits.append(fit_structure(data, structure, starts))
        except FitError:
            continue
        eligible.append(is_eligible)
    chosen = _choose(fits, eligible)
    explained = any(explains(f.chi_rms, f.chi_median) for f, ok in zip(fits, eligible) if ok)
    if delay is not False and not explained:
        extra = _lowpass_fits(data, fits, highpass=highpass)
        with_lowpass = _choose(fits + extra, eligible + [True] * len(extra))
        if with_lowpass.structure.lowpass:  # else the search stays as it was, its record too
            chosen, fits, eligible = with_lowpass, fits + extra, eligible + [True] * len(extra)
    return StructureSearch(chosen=chosen, fits=tuple(fits), eligible=tuple(eligible))


def choose(fits, eligible) -> ChainFit | None:
    """The smallest eligible structure of ``fits``, replaced by each larger one that is
    :func:`better` (None when none is eligible); the rule of the reduced and the full ladder."""
    candidates = sorted((f for f, ok in zip(fits, eligible, strict=True) if ok), key=lambda f: f.structure.n_params)
    if not candidates:
        return None
    chosen = candidates[0]
    for fit in candidates[1:]:
        if better(fit, chosen):
            chosen = fit
    return chosen


def _choose(fits: list[ChainFit], eligible: list[bool]) -> ChainFit:
    chosen = choose(fits, eligible)
    if chosen is None:
        raise FitError("the reduced-model fit did not converge for any structure")
    return chosen


def _lowpass_fits(data: ChainData, fits: list[ChainFit], *, highpass: bool) -> list[ChainFit]:
    """The :data:`LOWPASS_RUNGS` fitted after the ladder's ``fits`` (module docstring)."""
    f_hi = data.band_hz[1]
    out: list[ChainFit] = []
    for structure in LOWPASS_RUNGS:
        if structure.highpass and not highpass:
            continue
        if any(f.chi_rms <= CHI_STOP for f in out):
            break
        nested = sorted((f for f in fits + out if f.structure.nests(structure)), key=lambda f: f.chi2)[:2]
        starts = [extended(f, structure) for f in nested]
        if nested:
            starts += [extended(nested[0], structure, lowpass_hz=k * f_hi) for k in LOWPASS_CORNERS]
        for k in LOWPASS_CORNERS:
            corners = (data.f_hz[0] / 2, data.f_hz[0] / 6) if structure.highpass else (None,)
            for corner in corners:
                starts += reduced_starts(data, structure, highpass_hz=corner, lowpass_hz=k * f_hi, n_keep=2)
        try:
            out.append(fit_structure(data, structure, starts))
        except FitError:
            continue
    return out
