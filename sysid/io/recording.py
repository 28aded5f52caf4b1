"""Trials and recordings: what every log reader returns, and the checks every sample passes."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sysid.checks import check_rate
from sysid.errors import InputError

__all__ = [
    "FORCE_UNITS",
    "MAX_SAMPLES",
    "MIN_SAMPLES",
    "POSITION_UNITS",
    "RATE_TOLERANCE",
    "Recording",
    "Trial",
    "check_pair",
    "check_signal",
    "uniform_rate",
]

POSITION_UNITS = ("m", "rad")


FORCE_UNITS = ("N", "N m")


MIN_SAMPLES = 100  # fewer cannot hold a useful spectrum


MAX_SAMPLES = 500_000_000  # per dataset; refuse larger declared sizes before allocating


RATE_TOLERANCE = 1e-6  # relative; trials must share the sample rate to this precision


@dataclass(frozen=True)
class Trial:
    """One record: the force input and the measured output, sampled together."""

    name: str
    force: np.ndarray  # N (or N m), force[k] held over [k T, (k+1) T)
    output: np.ndarray  # position (m/rad), velocity or acceleration, sampled at k T
    source: str = ""

    def __len__(self) -> int:
        return len(self.force)


@dataclass(frozen=True)
class Recording:
    """The trials read from one or more files, with their common rate, units and output kind."""

    trials: tuple[Trial, ...]
    sample_rate_hz: float
    position_unit: str = "m"
    force_unit: str = "N"
    output_kind: str = "position"
    sources: tuple[str, ...] = ()
    attrs: dict = field(default_factory=dict)

    @property
    def n_trials(self) -> int:
        return len(self.trials)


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
    f = check_signal(force, f"{where}/force")
    x = check_signal(output, f"{where}/{out_name}")
    if f.shape != x.shape:
        raise InputError(f"{where}: force has {f.size} samples but {out_name} has {x.size}")
    return f, x


def uniform_rate(time_s: np.ndarray, where: str) -> float:
    """Sample rate [Hz] of a time column, which must be strictly increasing and uniform."""
    t = check_signal(time_s, where)
    dt = np.diff(t)
    if (dt <= 0).any():
        i = int(np.argmax(dt <= 0))
        raise InputError(f"{where}: time does not increase at row {i + 1} ({t[i]!r} -> {t[i + 1]!r})")
    step = (t[-1] - t[0]) / (t.size - 1)
    dev = np.abs(dt - step)
    # Printed times carry rounding: allow 1 % of a step, plus the float resolution of the values.
    tol = 0.01 * step + 4 * np.finfo(float).eps * max(abs(t[0]), abs(t[-1]))
    if (dev > tol).any():
        i = int(np.argmax(dev))
        raise InputError(
            f"{where}: time is not uniform (step {dt[i]:.6g} s at row {i + 1}, expected {step:.6g} s)"
        )
    return check_rate(1.0 / step, f"{where}: sample rate", error=InputError)

