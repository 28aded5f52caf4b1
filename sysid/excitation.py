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

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .errors import InputError, ParameterError
from .files import write_with
from .logs import MAX_SAMPLES, check_signal, safe_dataset

EXCITATION_SCHEMA = "teleid-excitation"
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
        fs = self.sample_rate_hz
        for name in ("f_start_hz", "f_stop_hz", "duration_s", "sample_rate_hz", "amplitude_n"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ParameterError(f"{name}={v!r} must be a positive finite number")
        for name in ("fade_s", "tail_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"{name}={v!r} must be zero or positive")
        nyquist = fs / 2
        for name in ("f_start_hz", "f_stop_hz"):
            v = getattr(self, name)
            if v >= nyquist:
                raise ParameterError(f"{name}={v:g} must be below Nyquist ({nyquist:g} Hz at {fs:g} Hz)")
        if self.f_start_hz == self.f_stop_hz:
            raise ParameterError(f"f_start_hz and f_stop_hz are both {self.f_start_hz:g}: a sweep needs two frequencies")
        if self.shape not in SHAPES:
            raise ParameterError(f"shape={self.shape!r} must be one of {', '.join(SHAPES)}")
        n = round(self.duration_s * fs)
        if n < MIN_EXCITATION_SAMPLES:
            raise ParameterError(
                f"duration_s={self.duration_s:g} at {fs:g} Hz gives {n} samples; at least "
                f"{MIN_EXCITATION_SAMPLES} are needed (duration >= {MIN_EXCITATION_SAMPLES / fs:g} s)"
            )
        total = n + round(self.tail_s * fs)
        if total > MAX_SAMPLES:
            raise ParameterError(f"duration and tail give {total} samples, above the limit {MAX_SAMPLES}")
        if 2 * self.fade_s > self.duration_s:
            raise ParameterError(f"fade_s={self.fade_s:g} must be at most half the duration ({self.duration_s / 2:g} s)")
        return self

    def instantaneous_frequency_hz(self, t_s) -> np.ndarray:
        """The designed instantaneous frequency f(t) during the sweep."""
        t = np.asarray(t_s, dtype=float)
        f0, f1, t1 = self.f_start_hz, self.f_stop_hz, self.duration_s
        if self.shape == "log":
            return f0 * (f1 / f0) ** (t / t1)
        return f0 + (f1 - f0) * t / t1


@dataclass(frozen=True)
class Excitation:
    force_n: np.ndarray
    sample_rate_hz: float
    design: SweepDesign | None = None
    attrs: dict | None = None

    @property
    def time_s(self) -> np.ndarray:
        return np.arange(self.force_n.size) / self.sample_rate_hz


def swept_sine(design: SweepDesign) -> Excitation:
    """Generate the swept sine of ``design``.

    Notes
    -----
    force(t) = A w(t) sin(phi(t)) for 0 <= t < duration, then ``tail_s`` of zeros, with phi from
    ``scipy.signal.chirp`` (method "logarithmic": f(t) = f0 (f1/f0)^(t/t1); "linear":
    f(t) = f0 + (f1 - f0) t/t1) and w a raised-cosine taper of length ``fade_s`` at both ends.
    The sine phase (chirp's phi = -90 deg) makes the force start at zero.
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


def write_excitation(path, exc: Excitation, *, attrs: dict | None = None, force: bool = False) -> None:
    """Write the excitation HDF5 file atomically."""
    import h5py

    def writer(tmp: Path) -> None:
        with h5py.File(tmp, "w") as h5:
            for k, v in (attrs or {}).items():
                h5.attrs[k] = v
            h5.attrs["schema"] = EXCITATION_SCHEMA
            h5.attrs["schema_version"] = 1
            h5.attrs["sample_rate_hz"] = float(exc.sample_rate_hz)
            if exc.design is not None:
                for k, v in asdict(exc.design).items():
                    if k != "sample_rate_hz":
                        h5.attrs[k] = v
            h5.create_dataset("force", data=exc.force_n).attrs["unit"] = "N"

    write_with(path, writer, force=force)


def read_excitation(path) -> Excitation:
    """Read an excitation: a teleid-excitation HDF5 file or a ``time,force`` CSV table."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if path.suffix.lower() == ".csv":
        return _read_excitation_csv(path)
    import h5py

    try:
        h5 = h5py.File(path, "r")
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable HDF5 file ({str(exc).splitlines()[0][:200]})") from None
    try:
        with h5:
            schema = h5.attrs.get("schema")
            if isinstance(schema, bytes):
                schema = schema.decode("utf-8", "replace")
            if schema != EXCITATION_SCHEMA:
                raise InputError(f"{path}: schema is {schema!r}, expected {EXCITATION_SCHEMA!r}")
            try:
                fs = float(h5.attrs["sample_rate_hz"])
            except (KeyError, TypeError, ValueError):
                raise InputError(f"{path}: missing or non-numeric root attribute 'sample_rate_hz'") from None
            if not (math.isfinite(fs) and fs > 0):
                raise InputError(f"{path}: sample_rate_hz = {fs} must be positive and finite")
            ds = safe_dataset(h5, "force", path, "")
            force = check_signal(ds[()], f"{path}: force")
            if not np.any(force):
                raise InputError(f"{path}: force is zero everywhere; there is nothing to play")
            attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in h5.attrs.items()}
    except InputError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise InputError(f"{path}: damaged or unreadable HDF5 content ({str(exc).splitlines()[0][:200]})") from None
    return Excitation(force_n=force, sample_rate_hz=fs, attrs=attrs)


def _read_excitation_csv(path: Path) -> Excitation:
    from .logs import uniform_rate

    try:
        data = np.genfromtxt(path, delimiter=",", names=True, dtype=float, invalid_raise=True)
    except (ValueError, OSError) as exc:
        raise InputError(f"{path}: malformed CSV ({str(exc).splitlines()[0][:200]})") from None
    names = data.dtype.names or ()
    if "time" not in names or "force" not in names:
        raise InputError(f"{path}: an excitation table needs columns 'time' and 'force' (has {', '.join(names)})")
    fs = uniform_rate(data["time"], f"{path}: column 'time'")
    return Excitation(force_n=check_signal(data["force"], f"{path}: column 'force'"), sample_rate_hz=fs)
