"""Trials and recordings: what every log reader returns, and the checks every sample passes.

A reader accepts what is sound and refuses what is not, and says which: problems that make a fit
wrong raise :class:`~sysid.errors.InputError`; conditions that are sound but worth knowing (clock
jitter, a variable mapped by its conventional name) are collected in :attr:`Recording.warnings`
for the caller to show (``teleid fit`` prints each as ``warning: <text>``).

The rules shared by the CSV and MATLAB readers live here:

* the sample rate from a time column (:func:`rate_from_time`): jitter, dropped samples and time
  in the wrong unit;
* which variables are the force, the output and the time when none are named
  (:func:`conventional_names`, :func:`time_name`).

Every reader's force then passes :func:`sysid.io.saturation.check_drive`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from sysid.checks import OUTPUT_KINDS, check_rate
from sysid.errors import InputError

__all__ = [
    "FOREIGN_FORCE_UNITS",
    "FOREIGN_POSITION_UNITS",
    "FORCE_UNITS",
    "INPUT_NAMES",
    "JITTER_TOLERANCE",
    "MAX_SAMPLES",
    "MIN_PLAUSIBLE_RATE_HZ",
    "MIN_SAMPLES",
    "OUTPUT_NAMES",
    "POSITION_UNITS",
    "RATE_TOLERANCE",
    "TIME_NAMES",
    "ROUNDING_TOLERANCE",
    "Recording",
    "TimeBase",
    "Trial",
    "check_pair",
    "check_signal",
    "conventional_names",
    "overridden_rate",
    "rate_from_time",
    "time_name",
    "uniform_rate",
]

POSITION_UNITS = ("m", "rad")  # what a teleid HDF5 log may declare


FORCE_UNITS = ("N", "N m")


# A CSV or MATLAB log may also hold a voltage for the position (a circuit benchmark) and a drive
# voltage or motor current for the force; the model's units then say F s^2/X and so on.
FOREIGN_POSITION_UNITS = (*POSITION_UNITS, "V")


FOREIGN_FORCE_UNITS = (*FORCE_UNITS, "V", "A")


MIN_SAMPLES = 100  # fewer cannot hold a useful spectrum


MAX_SAMPLES = 500_000_000  # per dataset; refuse larger declared sizes before allocating


# Relative: trials whose rates are declared (an HDF5 attribute, --rate) must share them to this
# precision; a rate measured from a time column is known only to its TimeBase.rate_tolerance.
RATE_TOLERANCE = 1e-6


# Time steps within 1 % of the reference step (rate_from_time) are the rounding of printed times and
# pass silently; up to JITTER_TOLERANCE they are a logger's clock jitter: the samples are still taken
# as uniform, at the mean step, with a warning. Beyond it a step is a gap (a whole number of periods: dropped
# samples) or a time base that is not uniform; both are refused, since a fit at the wrong rate
# puts every resonance at the wrong frequency.
ROUNDING_TOLERANCE = 0.01


JITTER_TOLERANCE = 0.05


# Below this a time column is taken to be in the wrong unit: Nyquist would be under 25 Hz, below a
# haptic master's structural modes (tens to hundreds of Hz; the paper's sweep reaches 200 Hz), so
# no such log identifies the device, while a 1 kHz log whose time is in ms reads as 1 Hz.
MIN_PLAUSIBLE_RATE_HZ = 50.0


# The one rule for foreign files whose variables are not named: these names (any case) are the
# force, the output and the time. teleid's own names (force, position, velocity, acceleration,
# time) are read silently; the others with a warning that says which variable was taken as what.
INPUT_NAMES = ("force", "input", "u")


OUTPUT_NAMES = (*OUTPUT_KINDS, "output", "y")


TIME_NAMES = ("time", "t")


_OWN_NAMES = ("force", *OUTPUT_KINDS, "time")


@dataclass(frozen=True)
class Trial:
    """One record: the force input and the measured output, sampled together."""

    name: str
    force: np.ndarray  # N (or N m), force[k] held over [k T, (k+1) T)
    output: np.ndarray  # position (m/rad), velocity or acceleration, sampled at k T
    source: str = ""

    def __len__(self) -> int:
        return len(self.force)

    @property
    def n_axes(self) -> int:
        """1 for 1-D force and output; N for (samples, N) arrays (:mod:`sysid.io.axis_log`)."""
        return 1 if self.force.ndim == 1 else int(self.force.shape[1])


@dataclass(frozen=True)
class Recording:
    """The trials read from one or more files, with their common rate, units and output kind.

    An N-axis recording's trials hold (samples, N) arrays, its ``axis_names`` and ``axis_units``
    name each column; ``position_unit`` and ``force_unit`` are then the unit all axes share, or the
    axes' units joined by commas.

    ``rate_tolerance`` is how well ``sample_rate_hz`` is known, relative: :data:`RATE_TOLERANCE`
    for a declared rate, a time column's :attr:`TimeBase.rate_tolerance` for a measured one.
    ``warnings`` are the readers' findings that did not stop them (each names its file); a
    caller shows them, it never drops them.
    """

    trials: tuple[Trial, ...]
    sample_rate_hz: float
    position_unit: str = "m"
    force_unit: str = "N"
    output_kind: str = "position"
    sources: tuple[str, ...] = ()
    attrs: dict = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    rate_tolerance: float = RATE_TOLERANCE
    # N-axis logs (sysid.io.axis_log): each axis's name and (position unit, force unit); empty for one axis
    axis_names: tuple[str, ...] = ()
    axis_units: tuple[tuple[str, str], ...] = ()

    @property
    def n_trials(self) -> int:
        return len(self.trials)

    @property
    def n_axes(self) -> int:
        """Axes of every trial: 1 for a one-axis log."""
        return self.trials[0].n_axes if self.trials else 1


def check_signal(values: np.ndarray, where: str) -> np.ndarray:
    """Validate one signal: 1-D, numeric, finite, long enough. Returns it as float64."""
    arr = np.asarray(values)
    if arr.ndim != 1:
        raise InputError(f"{where}: expected a 1-D array, got shape {arr.shape}")
    if arr.dtype.kind not in "fiu":
        raise InputError(f"{where}: expected numeric samples, got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    if arr.size < MIN_SAMPLES:
        raise InputError(f"{where}: {arr.size} samples is too few (at least {MIN_SAMPLES} needed)")
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f"{where}: sample {i} is {arr[i]} (NaN or infinite samples are not allowed)")
    return arr


def check_pair(force, output, where: str, out_name: str) -> tuple[np.ndarray, np.ndarray]:
    """Validate a force and an output signal (:func:`check_signal`) of equal length."""
    f = check_signal(force, f"{where}/force")
    x = check_signal(output, f"{where}/{out_name}")
    if f.shape != x.shape:
        raise InputError(f"{where}: force has {f.size} samples but {out_name} has {x.size}")
    return f, x


# ------------------------------------------------------------------------------------ time base


def _row_label(i: int) -> str:
    return f"row {i}"


@dataclass(frozen=True)
class TimeBase:
    """The sample rate a time column gives (:func:`rate_from_time`).

    Attributes
    ----------
    fs_hz : float
        One over the mean step [Hz].
    rate_tolerance : float
        How well the time stamps fix ``fs_hz``, relative (at least :data:`RATE_TOLERANCE`): two
        trials whose rates differ by less than the sum of their tolerances are one rate.
    warnings : tuple of str
        What the reader must say (clock jitter accepted).
    """

    fs_hz: float
    rate_tolerance: float
    warnings: tuple[str, ...] = ()


def rate_from_time(time_s, where: str, *, row: Callable[[int], str] = _row_label,
                   jitter: float = JITTER_TOLERANCE) -> TimeBase:
    """Sample rate [Hz] of a time column in seconds, how well it is known, and the warnings it gives.

    Parameters
    ----------
    time_s : array_like
        The time of each sample [s].
    where : str
        The file and column, for messages (``"log.csv: column 'time'"``).
    row : callable, optional
        Names sample ``i`` (0-based) in messages, e.g. ``lambda i: f"line {i + 2}"`` for a CSV.
    jitter : float, optional
        Relative step deviation accepted as clock jitter (:data:`JITTER_TOLERANCE`).

    Returns
    -------
    TimeBase
        ``fs_hz`` is one over the mean step ``(t[-1] - t[0]) / (n - 1)``; one warning when a step
        deviates from the reference step (Notes) by more than the printed times' rounding (1 %) but
        not more than ``jitter``.

    Raises
    ------
    InputError
        Time that does not increase; a step that is a whole number (>= 2) of reference steps
        within ``jitter`` (dropped samples; the message names the row); any other step off by
        more than ``jitter``; a rate below :data:`MIN_PLAUSIBLE_RATE_HZ` (time in ms or µs).

    Notes
    -----
    Each step ``dt_k`` is compared with a reference step ``T``, the mean of the steps within
    ``2 jitter`` of the median step (:func:`_reference_step`): ``|dt_k / T - 1| <= jitter`` is
    accepted. Once every step has passed (no gap is accepted), the rate is the mean step's,
    ``(n - 1) / (t[-1] - t[0])``: for time stamps ``k T + e_k`` its relative error is
    ``(e[-1] - e[0]) / (t[-1] - t[0])``, at most ``2 max|e| / (t[-1] - t[0])``. The stamps' deviations
    from the uniform grid through the first and the last one, ``r_k``, estimate ``max|e|``, so
    ``rate_tolerance = 2 max|r| / (t[-1] - t[0])`` (with the float resolution of the stamps, and
    never below :data:`RATE_TOLERANCE`).
    """
    t = check_signal(time_s, where)
    dt = np.diff(t)
    if (dt <= 0).any():
        i = int(np.argmax(dt <= 0))
        raise InputError(f"{where}: time does not increase at {row(i + 1)} ({float(t[i])!r} -> {float(t[i + 1])!r})")
    step = _reference_step(dt, jitter)
    _check_plausible(1.0 / step, step, where)
    # The float resolution of large time stamps adds to the rounding of printed ones.
    resolution = 4 * np.finfo(float).eps * max(abs(t[0]), abs(t[-1]))
    dev = np.abs(dt - step)
    worst = int(np.argmax(dev))
    if dev[worst] > jitter * step + resolution:
        _refuse_step(dt, step, jitter, resolution, t, where, row)
    span = t[-1] - t[0]
    fs_hz = check_rate((t.size - 1) / span, f"{where}: sample rate", error=InputError)
    grid = t[0] + span * np.arange(t.size) / (t.size - 1)
    tolerance = max(RATE_TOLERANCE, 2 * (float(np.max(np.abs(t - grid))) + resolution) / span)
    warnings: tuple[str, ...] = ()
    if dev[worst] > ROUNDING_TOLERANCE * step + resolution:
        warnings = (f"{where}: time steps vary by up to {dev[worst] / step:.1%} of the step "
                    f"{step:.6g} s (worst at {row(worst + 1)}; clock jitter, accepted up to {jitter:.0%}); "
                    f"samples taken as uniform at the mean step's {fs_hz:.6g} Hz",)
    return TimeBase(fs_hz, tolerance, warnings)


def _reference_step(dt: np.ndarray, jitter: float) -> float:
    """The mean of the steps within twice ``jitter`` of the median step: gaps and glitches cannot
    move it (the mean of all steps can), and stamps alternately early and late do not bias it
    (the median alone is then one of the two step lengths)."""
    median = float(np.median(dt))
    near = dt[np.abs(dt - median) <= 2 * jitter * median]
    return float(near.mean())


def _refuse_step(dt, step, jitter, resolution, t, where, row) -> None:
    ratio = dt / step
    whole = np.round(ratio)
    gap = (whole >= 2) & (np.abs(dt - whole * step) <= jitter * step + resolution)
    bad = np.abs(dt - step) > jitter * step + resolution
    i = int(np.argmax(bad))  # the first bad step
    if gap[i]:
        missing = int(whole[i]) - 1
        raise InputError(
            f"{where}: {missing} sample{'s' if missing > 1 else ''} missing before {row(i + 1)} "
            f"(time {float(t[i])!r} -> {float(t[i + 1])!r} s, {ratio[i]:.3g} steps of {step:.6g} s); "
            "fill or cut the gap, or give --rate to take the samples as uniform"
        )
    raise InputError(
        f"{where}: time is not uniform (step {dt[i]:.6g} s at {row(i + 1)}, expected {step:.6g} s "
        f"within {jitter:.0%}); give --rate to take the samples as uniform"
    )


def _check_plausible(fs_hz: float, step: float, where: str) -> None:
    if fs_hz >= MIN_PLAUSIBLE_RATE_HZ:
        return
    fixes = [f"in {unit} ({fs_hz * scale:.6g} Hz): name the unit in the header, e.g. 'time ({unit})', "
             f"or give --rate {fs_hz * scale:.6g}"
             for unit, scale in (("ms", 1e3), ("us", 1e6)) if MIN_PLAUSIBLE_RATE_HZ <= fs_hz * scale <= 1e6]
    hint = "; if it is " + "; if it is ".join(fixes) if fixes else "; give the sample rate with --rate"
    raise InputError(
        f"{where}: the median time step {step:.6g} s gives {fs_hz:.6g} Hz, below the "
        f"{MIN_PLAUSIBLE_RATE_HZ:g} Hz a force -> motion log needs{hint}"
    )


def overridden_rate(time_s, rate_hz: float, where: str) -> tuple[str, ...]:
    """The warning when ``--rate`` overrides a time column that says otherwise.

    Parameters
    ----------
    time_s : array_like
        The time column [s], not otherwise checked.
    rate_hz : float
        The rate the user gave.
    where : str
        The file and column, for the message.

    Returns
    -------
    tuple of str
        One warning when the column's median step gives a rate more than 1 % from ``rate_hz``.

    Notes
    -----
    The user's rate wins: it is how a log with a broken time column (dropped stamps, a clock in
    the wrong unit) is read when the samples themselves are uniform.
    """
    steps = np.diff(np.asarray(time_s, dtype=float))
    steps = steps[np.isfinite(steps) & (steps > 0)]
    if steps.size == 0:
        return ()
    fs_hz = 1.0 / float(np.median(steps))
    if abs(fs_hz - rate_hz) <= 0.01 * rate_hz:
        return ()
    return (f"{where} gives {fs_hz:.6g} Hz; --rate {rate_hz:g} Hz overrides it",)


def uniform_rate(time_s: np.ndarray, where: str) -> float:
    """Sample rate [Hz] of a time column that must be uniform to its printed rounding (1 %).

    For tables teleid designs (an excitation), where no clock jitter is expected.
    """
    return rate_from_time(time_s, where, jitter=ROUNDING_TOLERANCE).fs_hz


# ---------------------------------------------------------------------------- variable mapping


def time_name(names: Sequence[str], where: str, *, what: str = "column") -> str | None:
    """The time variable of a foreign file.

    Parameters
    ----------
    names : sequence of str
        The file's column or variable names.
    where : str
        The file, for messages.
    what : str
        "column" or "variable", for messages.

    Returns
    -------
    str or None
        The one name that is ``time`` or ``t`` in any case (:data:`TIME_NAMES`), or None.

    Raises
    ------
    InputError
        Two such names.
    """
    hits = [n for n in names if n.lower() in TIME_NAMES]
    if len(hits) > 1:
        raise InputError(f"{where}: {what}s {_quoted(hits)} could each be the time; keep one")
    return hits[0] if hits else None


def conventional_names(names: Sequence[str], where: str, *, input_name: str | None, output_name: str | None,
                       what: str = "column") -> tuple[str, str, tuple[str, ...]]:
    """The force and output variables of a foreign file, by the one documented rule.

    Parameters
    ----------
    names : sequence of str
        The file's column or variable names (unit suffixes already removed).
    where : str
        The file, for messages.
    input_name, output_name : str or None
        Names the user gave; they are returned as given (the reader checks they exist).
    what : str
        "column" or "variable", for messages.

    Returns
    -------
    input_name, output_name : str
    warnings : tuple of str
        Which variables were taken by a conventional name that is not teleid's own, so the user
        sees the choice and can name others.

    Raises
    ------
    InputError
        No variable, or more than one, carries a conventional name for the force or the output;
        the message lists the file's variables and names the option to use.

    Notes
    -----
    The rule, for any file: a name not given is the one variable whose name, in any case, is in
    :data:`INPUT_NAMES` (the force) or :data:`OUTPUT_NAMES` (the output). Variables are never
    taken by their order: a MATLAB 7.3 file lists them sorted by name, and real files store
    the output before the input (V2 before V1), so "the first is the input" would fit the inverse system
    on a real file.
    """
    by_key: dict[str, list[str]] = {}
    for n in names:
        by_key.setdefault(n.lower(), []).append(n)
    taken = []
    chosen = []
    for given, conventional, role, flag in ((input_name, INPUT_NAMES, "force", "--input-column"),
                                            (output_name, OUTPUT_NAMES, "output", "--output-column")):
        if given is not None:
            chosen.append(given)
            continue
        hits = [n for k in conventional for n in by_key.get(k, [])]
        if not hits:
            raise InputError(
                f"{where}: no {what} is named as the {role} ({', '.join(conventional)}, any case); name it "
                f"with {flag} (the file has {_quoted(names) or 'none'})"
            )
        if len(hits) > 1:
            raise InputError(f"{where}: {what}s {_quoted(hits)} could each be the {role}; name one with {flag}")
        chosen.append(hits[0])
        if hits[0].lower() not in _OWN_NAMES:
            taken.append(f"{hits[0]!r} as the {role}")
    warnings: tuple[str, ...] = ()
    if taken:
        warnings = (f"{where}: took {' and '.join(taken)} by name; --input-column/--output-column choose others",)
    return chosen[0], chosen[1], warnings


def _quoted(names: Sequence[str]) -> str:
    return ", ".join(repr(n) for n in names)
