"""Excitation design: the paper's swept sine (Sec. 5, Fig. 9) and the file that carries it.

The paper's protocol: a 3 s swept sine from 200 Hz down to 0.1 Hz, played by the motor at the 5 kHz
servo rate, the response logged by the motor encoder. The sweep is ``scipy.signal.chirp``; a short
cosine taper at both ends avoids a force step at switch-on, and an optional tail of zero force lets the
response settle so the record becomes (nearly) periodic for the DFT.

File format (``teleid-excitation``): HDF5 with dataset ``force`` [N] and root attributes
``schema``, ``schema_version``, ``sample_rate_hz`` and every design parameter (``f_start_hz``,
``f_stop_hz``, ``duration_s``, ``amplitude_n``, ``shape``, ``fade_s``, ``tail_s``) plus provenance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.checks import check_choice, check_number, check_positive, check_rate
from sysid.errors import ParameterError
from sysid.io.excitation_file import (
    Excitation,
)
from sysid.io.recording import MAX_SAMPLES

__all__ = ["MIN_EXCITATION_SAMPLES", "SHAPES", "SweepDesign", "swept_sine"]

MIN_EXCITATION_SAMPLES = 300  # "a few hundred": the shortest record a spectrum can be built from


SHAPES = ("log", "linear")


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

    def validate(self) -> "SweepDesign":
        fs = check_rate(self.sample_rate_hz, "sample_rate_hz")
        for name in ("f_start_hz", "f_stop_hz", "duration_s", "amplitude_n"):
            check_positive(getattr(self, name), name)
        for name in ("fade_s", "tail_s"):
            if check_number(getattr(self, name), name) < 0:
                raise ParameterError(f"{name} = {getattr(self, name)!r} must be zero or positive")
        nyquist = fs / 2
        for name in ("f_start_hz", "f_stop_hz"):
            v = getattr(self, name)
            if v >= nyquist:
                raise ParameterError(f"{name} = {v:g} must be below Nyquist ({nyquist:g} Hz at {fs:g} Hz)")
        if self.f_start_hz == self.f_stop_hz:
            raise ParameterError(f"f_start_hz and f_stop_hz are both {self.f_start_hz:g}: a sweep needs two frequencies")
        check_choice(self.shape, SHAPES, "shape")
        n = round(self.duration_s * fs)
        if n < MIN_EXCITATION_SAMPLES:
            raise ParameterError(
                f"duration_s = {self.duration_s:g} at {fs:g} Hz gives {n} samples; at least "
                f"{MIN_EXCITATION_SAMPLES} are needed (duration >= {MIN_EXCITATION_SAMPLES / fs:g} s)"
            )
        total = n + round(self.tail_s * fs)
        if total > MAX_SAMPLES:
            raise ParameterError(f"duration and tail give {total} samples, above the limit {MAX_SAMPLES}")
        if 2 * self.fade_s > self.duration_s:
            raise ParameterError(f"fade_s = {self.fade_s:g} must be at most half the duration ({self.duration_s / 2:g} s)")
        return self

    def instantaneous_frequency_hz(self, t_s) -> np.ndarray:
        """The designed instantaneous frequency f(t) during the sweep."""
        t = np.asarray(t_s, dtype=float)
        f0, f1, t1 = self.f_start_hz, self.f_stop_hz, self.duration_s
        if self.shape == "log":
            return f0 * (f1 / f0) ** (t / t1)
        return f0 + (f1 - f0) * t / t1


def swept_sine(design: SweepDesign) -> Excitation:
    """Generate the swept sine of ``design``.

    Notes
    -----
    force(t) = A w(t) sin(phi(t)) for 0 <= t < duration, then ``tail_s`` of zeros, with phi from
    ``scipy.signal.chirp`` (method "logarithmic": f(t) = f0 (f1/f0)^(t/t1); "linear":
    f(t) = f0 + (f1 - f0) t/t1) and w a raised-cosine taper of length ``fade_s`` at both ends.
    The sine phase (chirp's phi = -90 deg) makes the force start at zero.

    Examples
    --------
    >>> from sysid.identification.excitation import SweepDesign, swept_sine
    >>> exc = swept_sine(SweepDesign())  # the paper's: 3 s, 200 -> 0.1 Hz at 5 kHz, 1 N
    >>> exc.force_n.size, exc.sample_rate_hz, float(exc.force_n[0])
    (15000, 5000.0, 0.0)
    >>> swept_sine(SweepDesign(tail_s=2.0)).force_n.size  # 2 s of rest appended
    25000
    """
    from scipy.signal import chirp

    design.validate()
    fs = design.sample_rate_hz
    n = round(design.duration_s * fs)
    t = np.arange(n) / fs
    method = "logarithmic" if design.shape == "log" else "linear"
    x = chirp(t, f0=design.f_start_hz, t1=design.duration_s, f1=design.f_stop_hz, method=method, phi=-90)
    n_fade = round(design.fade_s * fs)
    if n_fade > 0:
        w = 0.5 * (1 - np.cos(np.pi * np.arange(n_fade) / n_fade))
        x[:n_fade] *= w
        x[n - n_fade:] *= w[::-1]
    force = design.amplitude_n * x
    n_tail = round(design.tail_s * fs)
    if n_tail:
        force = np.concatenate([force, np.zeros(n_tail)])
    return Excitation(force_n=force, sample_rate_hz=fs, design=design)

