"""Excitation waveforms as plain arrays: the swept sine, a random binary signal, a multisine.

These are the signals only, with unit amplitude. The designs that validate their parameters and
record them in an excitation file are :mod:`sysid.identification.excitation`'s; the random rigs of
:mod:`sysid.simulated_rig` draw their protocols from the same functions, so a property test plays
exactly what ``teleid excite`` would write.

* Swept sine: ``scipy.signal.chirp`` (logarithmic or linear law) with a raised-cosine taper at
  both ends.
* Random binary: +-1, each block of ``hold`` samples drawn independently with equal probability.
  Held for h samples at rate fs, its power spectrum is proportional to
  sinc^2(f h / fs) (sinc(x) = sin(pi x)/(pi x)): flat at low frequency, -0.9 dB at fs/(4 h), first
  null at fs/h (Ljung, *System Identification*, 2nd ed., Sec. 13.3).
* Multisine: one period of P samples, sum over the chosen DFT bins k of cos(2 pi k n / P + phi_k),
  scaled to a peak of one, repeated for whole periods. Every bin outside the chosen set is zero in
  the DFT of any whole number of periods. Phases are random (uniform) or Schroeder's,
  phi_k = -pi k (k - 1) / K for the k-th of K bins (M. R. Schroeder, IEEE Trans. Inf. Theory 16,
  1970), which keeps the crest factor low.

Examples
--------
>>> import numpy as np
>>> from sysid.waveforms import multisine_bins, multisine_wave, schroeder_phases
>>> bins = multisine_bins(1000, 5000.0, 10.0, 200.0)
>>> int(bins[0]), int(bins[-1])
(2, 40)
>>> x = multisine_wave(1000, bins, schroeder_phases(bins.size), periods=3)
>>> x.size, float(np.max(np.abs(x)))
(3000, 1.0)
>>> X = np.fft.rfft(x[:1000])
>>> bool(np.all(np.flatnonzero(np.abs(X) > 1e-9) == bins))
True
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "multisine_bins",
    "multisine_wave",
    "random_binary_wave",
    "random_phases",
    "schroeder_phases",
    "swept_sine_wave",
]


def swept_sine_wave(duration_s: float, fs_hz: float, f_start_hz: float, f_stop_hz: float, *,
                    shape: str = "log", fade_s: float = 0.0) -> np.ndarray:
    """Unit-amplitude swept sine of ``round(duration_s fs_hz)`` samples, tapered at both ends.

    Notes
    -----
    x(t) = w(t) sin(phi(t)) with phi from ``scipy.signal.chirp`` (``shape`` "log": f(t) =
    f0 (f1/f0)^(t/t1); "linear": f(t) = f0 + (f1 - f0) t/t1; chirp's phase -90 deg makes x(0) = 0)
    and w(t) = (1 - cos(pi t / t_fade))/2 over the first and last ``fade_s``.
    """
    from scipy.signal import chirp

    n = round(duration_s * fs_hz)
    t = np.arange(n) / fs_hz
    method = "logarithmic" if shape == "log" else "linear"
    x = chirp(t, f0=f_start_hz, t1=duration_s, f1=f_stop_hz, method=method, phi=-90)
    n_fade = round(fade_s * fs_hz)
    if n_fade > 0:
        w = 0.5 * (1 - np.cos(np.pi * np.arange(n_fade) / n_fade))
        x[:n_fade] *= w
        x[n - n_fade:] *= w[::-1]
    return x


def random_binary_wave(n: int, hold: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` samples of +-1, a new equiprobable sign every ``hold`` samples (the last block cut)."""
    blocks = -(-n // hold)
    return np.repeat(rng.choice([-1.0, 1.0], blocks), hold)[:n]


def multisine_bins(period_samples: int, fs_hz: float, f_lo_hz: float, f_hi_hz: float) -> np.ndarray:
    """DFT bins k (frequencies k fs / P) inside [f_lo_hz, f_hi_hz], excluding DC and Nyquist."""
    k = np.arange(1, (period_samples + 1) // 2)
    f = k * fs_hz / period_samples
    return k[(f >= f_lo_hz) & (f <= f_hi_hz)]


def random_phases(n_bins: int, rng: np.random.Generator) -> np.ndarray:
    """Independent phases, uniform on [0, 2 pi) [rad]."""
    return 2 * np.pi * rng.random(n_bins)


def schroeder_phases(n_bins: int) -> np.ndarray:
    """Schroeder's low-crest-factor phases phi_k = -pi k (k - 1) / K, k = 1..K [rad]."""
    k = np.arange(1, n_bins + 1)
    return -np.pi * k * (k - 1) / n_bins


def multisine_wave(period_samples: int, bins: np.ndarray, phases_rad: np.ndarray, *, periods: int = 1) -> np.ndarray:
    """``periods`` whole periods of the multisine on ``bins`` with ``phases_rad``, peak scaled to one.

    Notes
    -----
    One period is the inverse real DFT of X[k] = exp(j phi_k) on the bins (zero elsewhere), so the
    DFT of any whole number of periods is zero off the bins; it is divided by its largest absolute
    sample and tiled ``periods`` times.
    """
    spectrum = np.zeros(period_samples // 2 + 1, dtype=complex)
    spectrum[bins] = np.exp(1j * np.asarray(phases_rad, dtype=float))
    one = np.fft.irfft(spectrum, period_samples)
    one /= np.max(np.abs(one))
    return np.tile(one, periods)
