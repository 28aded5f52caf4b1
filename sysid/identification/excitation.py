"""Excitation design: the paper's swept sine (Sec. 5, Fig. 9), a random binary signal, a multisine.

The paper's protocol: a 3 s swept sine from 200 Hz down to 0.1 Hz at 5 kHz, tapered at both ends.
Designs are validated before a sample is made and stored with the signal
(:mod:`sysid.io.excitation_file`); random ones are deterministic for their seed.
A master with N axes plays them through :func:`sysid.multiaxis.excitation.for_axes`.

Examples
--------
>>> import numpy as np
>>> from sysid.identification.excitation import BinaryDesign, MultisineDesign, multisine, random_binary
>>> exc = random_binary(BinaryDesign(f_hi_hz=200.0, sample_rate_hz=5000.0, seed=3))
>>> exc.design.hold_samples, exc.force_n.size, sorted(set(exc.force_n.tolist()))
(3, 15000, [-1.0, 1.0])
>>> ms = multisine(MultisineDesign(f_lo_hz=1.0, f_hi_hz=200.0, duration_s=4.0, periods=4))
>>> ms.attrs["period_samples"], ms.attrs["first_bin"], ms.attrs["last_bin"], float(np.max(np.abs(ms.force_n)))
(5000, 1, 200, 1.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sysid.checks import check_choice, check_number, check_positive, check_rate
from sysid.errors import ParameterError
from sysid.identification.periodic import MIN_PERIOD_SAMPLES, MIN_PERIODS
from sysid.io.excitation_file import Excitation
from sysid.io.recording import MAX_SAMPLES
from sysid.waveforms import (
    multisine_bins,
    multisine_wave,
    random_binary_wave,
    random_phases,
    schroeder_phases,
    swept_sine_wave,
)

__all__ = ["MIN_EXCITATION_SAMPLES", "PHASES", "SHAPES", "BinaryDesign", "MultisineDesign", "SweepDesign",
           "multisine", "peak_force_n", "random_binary", "swept_sine"]

MIN_EXCITATION_SAMPLES = 300  # "a few hundred": the shortest record a spectrum can be built from
SHAPES = ("log", "linear")  # the swept sine's laws; "binary" and "multisine" are their own designs
PHASES = ("random", "schroeder")
# A random binary signal held for h samples has power sinc^2(f h / fs): -0.22 dB at f h / fs = 1/8,
# -3 dB at 0.443, where the band's top must stay below.
BINARY_FLAT_FRACTION = 1 / 8
BINARY_HALF_POWER_FRACTION = 0.443


@dataclass(frozen=True)
class SweepDesign:
    """Parameters of a swept sine; frequencies in Hz, times in s, amplitude in N."""

    f_start_hz: float = 200.0
    f_stop_hz: float = 0.1
    duration_s: float = 3.0
    sample_rate_hz: float = 5000.0
    amplitude_n: float = 1.0
    shape: str = "log"
    fade_s: float = 0.01
    tail_s: float = 0.0

    def validate(self) -> SweepDesign:
        fs = check_rate(self.sample_rate_hz, "sample_rate_hz")
        for name in ("f_start_hz", "f_stop_hz", "amplitude_n"):
            check_positive(getattr(self, name), name)
        if check_number(self.fade_s, "fade_s") < 0:
            raise ParameterError(f"fade_s = {self.fade_s!r} must be zero or positive")
        nyquist = fs / 2
        for name in ("f_start_hz", "f_stop_hz"):
            v = getattr(self, name)
            if v >= nyquist:
                raise ParameterError(f"{name} = {v:g} must be below Nyquist ({nyquist:g} Hz at {fs:g} Hz)")
        if self.f_start_hz == self.f_stop_hz:
            raise ParameterError(
                f"f_start_hz and f_stop_hz are both {self.f_start_hz:g}: a sweep needs two frequencies")
        check_choice(self.shape, SHAPES, "shape")
        _check_length(self.duration_s, self.tail_s, fs)
        if 2 * self.fade_s > self.duration_s:
            raise ParameterError(
                f"fade_s = {self.fade_s:g} must be at most half the duration ({self.duration_s / 2:g} s)")
        return self

    def instantaneous_frequency_hz(self, t_s) -> np.ndarray:
        """The designed instantaneous frequency f(t) during the sweep."""
        t = np.asarray(t_s, dtype=float)
        f0, f1, t1 = self.f_start_hz, self.f_stop_hz, self.duration_s
        if self.shape == "log":
            return f0 * (f1 / f0) ** (t / t1)
        return f0 + (f1 - f0) * t / t1


def swept_sine(design: SweepDesign) -> Excitation:
    """Generate the swept sine of ``design``: force(t) = A w(t) sin(phi(t)), then ``tail_s`` of zeros,
    phi from ``scipy.signal.chirp`` (f(t) = f0 (f1/f0)^(t/t1), or linear), w a raised-cosine taper of
    ``fade_s`` at both ends; the sine phase starts the force at zero.

    Examples
    --------
    >>> from sysid.identification.excitation import SweepDesign, swept_sine
    >>> exc = swept_sine(SweepDesign())  # the paper's: 3 s, 200 -> 0.1 Hz at 5 kHz, 1 N
    >>> exc.force_n.size, exc.sample_rate_hz, float(exc.force_n[0])
    (15000, 5000.0, 0.0)
    >>> swept_sine(SweepDesign(tail_s=2.0)).force_n.size  # 2 s of rest appended
    25000
    """
    design.validate()
    fs = design.sample_rate_hz
    x = swept_sine_wave(design.duration_s, fs, design.f_start_hz, design.f_stop_hz, shape=design.shape,
                        fade_s=design.fade_s)
    return Excitation(force_n=_with_tail(design.amplitude_n * x, design.tail_s, fs), sample_rate_hz=fs, design=design)


@dataclass(frozen=True)
class BinaryDesign:
    """A random binary signal; Hz, s, N. ``hold_samples`` None: floor(fs / (8 f_hi)), at least 1."""

    f_lo_hz: float = 0.1
    f_hi_hz: float = 200.0
    duration_s: float = 3.0
    sample_rate_hz: float = 5000.0
    amplitude_n: float = 1.0
    hold_samples: int | None = None
    seed: int = 1
    tail_s: float = 0.0
    shape: str = "binary"

    def validate(self) -> BinaryDesign:
        """Check every parameter; the design with ``hold_samples`` filled in."""
        fs = check_rate(self.sample_rate_hz, "sample_rate_hz")
        _check_band(self.f_lo_hz, self.f_hi_hz, fs)
        check_positive(self.amplitude_n, "amplitude_n")
        _check_seed(self.seed)
        _check_length(self.duration_s, self.tail_s, fs)
        flat_limit = BINARY_HALF_POWER_FRACTION * fs
        if self.f_hi_hz > flat_limit:
            raise ParameterError(f"f_hi_hz = {self.f_hi_hz:g} is above {flat_limit:.4g} Hz, where a random binary "
                                 f"signal at {fs:g} Hz falls by 3 dB even when it may switch every sample")
        hold = self.hold_samples
        if hold is None:
            hold = max(1, math.floor(BINARY_FLAT_FRACTION * fs / self.f_hi_hz))
        if isinstance(hold, bool) or not isinstance(hold, int) or hold < 1:
            raise ParameterError(f"hold_samples = {hold!r} must be a whole number of samples, at least 1")
        corner = BINARY_HALF_POWER_FRACTION * fs / hold
        if corner < self.f_hi_hz:
            raise ParameterError(f"hold_samples = {hold} at {fs:g} Hz puts the spectrum's -3 dB point at "
                                 f"{corner:.4g} Hz, below f_hi_hz = {self.f_hi_hz:g} (hold at most "
                                 f"{math.floor(BINARY_HALF_POWER_FRACTION * fs / self.f_hi_hz)} samples)")
        if self.shape != "binary":
            raise ParameterError(f"shape = {self.shape!r} must be 'binary' for a BinaryDesign")
        return replace(self, hold_samples=hold)


def random_binary(design: BinaryDesign) -> Excitation:
    """The random binary signal of ``design``: force[k] = A s_floor(k/h), independent equiprobable signs,
    power spectrum A^2 h sinc^2(f h / fs) / fs (Ljung, *System Identification*, Sec. 13.3)."""
    design = design.validate()
    fs = design.sample_rate_hz
    hold = design.hold_samples if design.hold_samples is not None else 1
    x = random_binary_wave(round(design.duration_s * fs), hold, np.random.default_rng(design.seed))
    return Excitation(force_n=_with_tail(design.amplitude_n * x, design.tail_s, fs), sample_rate_hz=fs, design=design)


@dataclass(frozen=True)
class MultisineDesign:
    """A multisine of ``periods`` whole periods filling ``duration_s``; Hz, s, N (peak amplitude)."""

    f_lo_hz: float = 0.1
    f_hi_hz: float = 200.0
    duration_s: float = 3.0
    sample_rate_hz: float = 5000.0
    amplitude_n: float = 1.0
    periods: int = 4
    phases: str = "random"
    seed: int = 1
    shape: str = "multisine"

    @property
    def period_samples(self) -> int:
        return round(self.duration_s * self.sample_rate_hz) // self.periods

    def bins(self) -> np.ndarray:
        """The excited DFT bins k of one period (frequencies k fs / P)."""
        return multisine_bins(self.period_samples, self.sample_rate_hz, self.f_lo_hz, self.f_hi_hz)

    def validate(self) -> MultisineDesign:
        fs = check_rate(self.sample_rate_hz, "sample_rate_hz")
        _check_band(self.f_lo_hz, self.f_hi_hz, fs)
        check_positive(self.amplitude_n, "amplitude_n")
        check_choice(self.phases, PHASES, "phases")
        _check_seed(self.seed)
        _check_length(self.duration_s, 0.0, fs)
        if isinstance(self.periods, bool) or not isinstance(self.periods, int) or self.periods < MIN_PERIODS:
            raise ParameterError(f"periods = {self.periods!r} must be a whole number, at least {MIN_PERIODS} "
                                 "(the ETFE drops the first as the transient and averages the others)")
        n = round(self.duration_s * fs)
        if n % self.periods:
            raise ParameterError(f"duration_s = {self.duration_s:g} at {fs:g} Hz is {n} samples, not a whole number "
                                 f"of {self.periods} periods (e.g. {n // self.periods * self.periods / fs:g} s)")
        if self.period_samples < MIN_PERIOD_SAMPLES:
            raise ParameterError(f"a period of {self.period_samples} samples is shorter than {MIN_PERIOD_SAMPLES}")
        if self.bins().size == 0:
            raise ParameterError(f"no harmonic of 1/period = {fs / self.period_samples:g} Hz lies in "
                                 f"[{self.f_lo_hz:g}, {self.f_hi_hz:g}] Hz; lengthen the period or widen the band")
        if self.shape != "multisine":
            raise ParameterError(f"shape = {self.shape!r} must be 'multisine' for a MultisineDesign")
        return self


def multisine(design: MultisineDesign) -> Excitation:
    """The multisine of ``design``: a period sum_k cos(2 pi k n / P + phi_k) over the bins k fs / P in
    the band, scaled to the peak amplitude, repeated; random or Schroeder phases -pi k (k - 1) / K."""
    design.validate()
    bins = design.bins()
    phases = (schroeder_phases(bins.size) if design.phases == "schroeder"
              else random_phases(bins.size, np.random.default_rng(design.seed)))
    P = design.period_samples
    x = multisine_wave(P, bins, phases, periods=design.periods)
    attrs = {"period_samples": P, "first_bin": int(bins[0]), "last_bin": int(bins[-1]),
             "bin_spacing_hz": design.sample_rate_hz / P}
    return Excitation(force_n=design.amplitude_n * x, sample_rate_hz=design.sample_rate_hz, design=design,
                      attrs=attrs)


def peak_force_n(exc: Excitation) -> float:
    """The largest absolute force of an excitation [N]."""
    return float(np.max(np.abs(exc.force_n)))


def _with_tail(force: np.ndarray, tail_s: float, fs_hz: float) -> np.ndarray:
    n_tail = round(tail_s * fs_hz)
    return np.concatenate([force, np.zeros(n_tail)]) if n_tail else force


def _check_band(f_lo_hz, f_hi_hz, fs_hz: float) -> None:
    lo, hi = check_positive(f_lo_hz, "f_lo_hz"), check_positive(f_hi_hz, "f_hi_hz")
    if hi >= fs_hz / 2:
        raise ParameterError(f"f_hi_hz = {hi:g} must be below Nyquist ({fs_hz / 2:g} Hz at {fs_hz:g} Hz)")
    if lo >= hi:
        raise ParameterError(f"f_lo_hz = {lo:g} must be below f_hi_hz = {hi:g}")


def _check_seed(seed) -> None:
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError(f"seed = {seed!r} must be a whole number >= 0")


def _check_length(duration_s, tail_s, fs_hz: float) -> None:
    check_positive(duration_s, "duration_s")
    if check_number(tail_s, "tail_s") < 0:
        raise ParameterError(f"tail_s = {tail_s!r} must be zero or positive")
    n = round(duration_s * fs_hz)
    if n < MIN_EXCITATION_SAMPLES:
        raise ParameterError(f"duration_s = {duration_s:g} at {fs_hz:g} Hz gives {n} samples; at least "
                             f"{MIN_EXCITATION_SAMPLES} are needed (duration >= {MIN_EXCITATION_SAMPLES / fs_hz:g} s)")
    total = n + round(tail_s * fs_hz)
    if total > MAX_SAMPLES:
        raise ParameterError(f"duration and tail give {total} samples, above the limit {MAX_SAMPLES}")
