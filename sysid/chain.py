"""The measurement chain: everything between the logged force command and the logged output.

A rig's log does not see the master's Gf(s) alone. It measures

    H(s) = g e^{-s (tau + tau_s)} P(s) A(s) D(s) R(s) S(s) L(s) s^n,   divided by (j w)^n,

sampled with the command held over each period: P the master model (the paper's Eq. 7 or the
two-mass model of Fig. 7a), and the factors of a :class:`Chain`, each an object that owns its
parameters, bounds, start, response, poles and zeros, its role and whether the user declared it:

* :class:`Antiresonance` (model role): (s^2 + 2 zeta_z w_z s + w_z^2) / (s^2 + sqrt2 w_l s + w_l^2);
* :class:`Delay` (device): e^{-s tau}, a drive or loop latency;
* :class:`DrivePole` (device): 1 / (1 + s/w_p);
* :class:`DriveRolloff` (device): w_r^2 / (s^2 + 2 zeta_r w_r s + w_r^2);
* :class:`SensorHighpass` (sensor): s/(s + w_h), or the Butterworth s^2/(s^2 + sqrt2 w_h s + w_h^2);
* :class:`SensorLowpass` (sensor): w_l/(s + w_l), or the Butterworth w^2/(s^2 + sqrt2 w s + w^2);
* :class:`SensorLatency` (sensor): e^{-s tau_s};
* :class:`Gain` (sensor): polarity x gain (the wiring's sign, the logged units per SI unit).

A *device* factor is in every force the loop commands (the drive path), so the cancellation filter
carries it; a *model* factor shapes the cancellation model itself (the filter carries it, the
device's drive does not: it is the two-mass master's response seen at its motor); a *sensor* factor
is the identification sensor's, never in the filter (the loop reads its own encoder). Two factors of
different roles can have the same response (a drive pole and a first-order sensor low-pass; a roll-
off at damping 0.707 and a Butterworth low-pass): :attr:`Factor.TWIN` names the other, whose role
the data cannot tell.

One response. Every model the project evaluates (a fit's candidates by the thousand, the exported
filter's model, verify, the testbed's device, the loop prediction) is put into one pole-residue
form, a :class:`Factored` batch, by the factors' and plants' ``part`` methods, and evaluated by
:func:`evaluate`: exactly sampled with the force held (the modified z-transform,
:func:`sysid.sampled.modified_z_from_poles`), continuous (band-limited data), or as the Tustin
filter (a bare model). One discretisation rule, :meth:`Chain.filter_method`, says which form the
cancellation filter takes, and :meth:`Chain.filter` makes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import ClassVar, TypeVar

import numpy as np

from sysid.errors import ParameterError
from sysid.models import FullModel, ReducedModel
from sysid.sampled import DiscreteFilter, FactoredNumerator, modified_z_from_poles, tustin, tustin_s, zoh_coefficients

__all__ = [
    "FACTOR_KINDS",
    "MAX_DELAY_S",
    "MAX_DELAY_SAMPLES",
    "Antiresonance",
    "Chain",
    "Delay",
    "DrivePole",
    "DriveRolloff",
    "Factor",
    "Factored",
    "Gain",
    "Reading",
    "SensorHighpass",
    "SensorLatency",
    "SensorLowpass",
    "evaluate",
    "max_delay_s",
    "mode_part",
    "plant_part",
    "two_mass_part",
]

MAX_DELAY_S = 5e-3  # a fitted delay: 0 .. 5 ms, and at most MAX_DELAY_SAMPLES periods


MAX_DELAY_SAMPLES = 200


SQRT_HALF = float(np.sqrt(0.5))


def max_delay_s(fs_hz: float) -> float:
    return float(min(MAX_DELAY_S, MAX_DELAY_SAMPLES / fs_hz))


def _pair(w: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """The poles (B, 2) of s^2 + 2 zeta w s + w^2 (a complex pair, or two real poles for zeta > 1)."""
    root = np.sqrt(np.asarray(zeta * zeta - 1.0, dtype=complex))
    out = np.empty((np.size(w), 2), dtype=complex)
    out[:, 0] = w * (root - zeta)
    out[:, 1] = -w * (root + zeta)
    return out


def _columns(*values) -> np.ndarray:
    """(B, k) of k columns, each an array (B,) or a scalar."""
    B = max(np.size(v) for v in values)
    out = np.empty((B, len(values)))
    for k, v in enumerate(values):
        out[:, k] = v
    return out


# ----------------------------------------------------------------------------- the batch form


@dataclass
class Factored:
    """A batch of B models in pole-residue form: gain prod_k c_k(s) / (lead prod_i (s - p_i)) e^{-s tau}.

    ``factors`` are (B, m_k) numerator polynomials (descending), ``poles`` (B, q_k) arrays, ``lead``
    and ``delay_s`` (B,)."""

    gain: np.ndarray
    poles: list
    lead: np.ndarray
    delay_s: np.ndarray
    factors: list = field(default_factory=list)

    def times(self, gain=None, num=None, poles=None, delay_s=None) -> Factored:
        """Multiplied in place by a factor's part; returns itself."""
        if gain is not None:
            self.gain = self.gain * gain
        if num is not None:
            self.factors.append(num)
        if poles is not None:
            self.poles.append(poles)
        if delay_s is not None:
            self.delay_s = self.delay_s + delay_s
        return self

    @property
    def numerator(self) -> FactoredNumerator:
        return FactoredNumerator(self.gain, tuple(self.factors))

    def at(self, s: np.ndarray) -> np.ndarray:
        """The rational part at complex ``s`` (N,): (B, N)."""
        P = np.concatenate(self.poles, axis=1)
        S = np.broadcast_to(s[None, :], (self.gain.size, s.size))
        den = self.lead[:, None] * np.prod(S[:, :, None] - P[:, None, :], axis=2)
        return self.numerator.at(S) / den


def evaluate(model: Factored, f_hz, fs_hz: float, *, intersample: str = "zoh", output_order: int = 0,
             tustin_form: bool = False) -> np.ndarray:
    """The response (B, N) of ``model`` at ``f_hz`` as a log at ``fs_hz`` measures it [m/N].

    ``intersample`` "zoh": the force held over each period, the output sampled before the period's
    force acts, through s^n (``output_order`` n for a velocity or acceleration sensor) and divided
    by (j w)^n (:func:`sysid.sampled.modified_z_from_poles`); "bl": the continuous response.
    ``tustin_form``: the Tustin filter of a model without delay, H(s_w) at s_w = j 2 fs tan(w T/2).
    """
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    if tustin_form:
        return model.at(tustin_s(f, fs_hz))
    if intersample != "zoh":
        s = 2j * np.pi * f
        return model.at(s) * np.exp(-s[None, :] * model.delay_s[:, None])
    return modified_z_from_poles(model.numerator, np.concatenate(model.poles, axis=1), model.lead, f, fs_hz,
                                 np.maximum(model.delay_s, 0.0), output_order=output_order)


def mode_part(p: np.ndarray) -> Factored:
    """Eq. 7 for rows (g = 1/m, f_r [Hz], zeta) of ``p`` (B, 3): g / (s^2 + 2 zeta w s + w^2)."""
    g, f_r, zeta = p[:, 0], p[:, 1], p[:, 2]
    B = p.shape[0]
    return Factored(g.astype(float), [_pair(2 * np.pi * f_r, zeta)], np.ones(B), np.zeros(B))


def two_mass_part(p: np.ndarray) -> Factored:
    """Fig. 7a for rows (mm, mh, km, bm, ku, bu) of ``p`` (B, 6) (:class:`sysid.models.FullModel`)."""
    mm, mh, km, bm, ku, bu = p.T
    B = p.shape[0]
    den = _columns(mm * mh, mm * (bm + bu) + mh * bm, mm * (km + ku) + mh * km + bm * bu, bm * ku + km * bu,
                   km * ku)
    companion = np.zeros((B, 4, 4))
    companion[:, 0, :] = -den[:, 1:] / den[:, :1]
    companion[:, 1:, :3] = np.eye(3)
    return Factored(np.ones(B), [np.linalg.eigvals(companion)], den[:, 0], np.zeros(B),
                    [_columns(mh, bm + bu, km + ku)])


def plant_part(model: ReducedModel | FullModel) -> Factored:
    """The one-row batch of a concrete model."""
    if isinstance(model, FullModel):
        return two_mass_part(model.vector()[None, :])
    return mode_part(np.array([[1.0 / model.mass, model.resonance_hz, model.damping_ratio]]))


# ----------------------------------------------------------------------------- factors


@dataclass(frozen=True)
class Factor:
    """One factor of a :class:`Chain` (module docstring). Subclasses set the class attributes and
    implement :meth:`part`.

    Class attributes
    ----------------
    LABEL : str
        Its name in a structure's label (with the order for a sensor filter: "highpass2").
    ROLE : {"device", "model", "sensor"}
    KEY : str
        Its key in a MODEL.json section (absent or null: the factor is not there).
    NAMES : tuple of str
        The fitted parameters in theta, "log x" where theta holds log x; x also names its
        1-sigma in MODEL.json ``chain_uncertainties``.
    TWIN : (kind name, order) or None
        The factor of the other role with the same response (order None: any).
    SETTLED_BY : str
        The SENSOR.json key whose presence settles the factor's role (``teleid fit --sensor``:
        a value declares the sensor's, null says the sensor has none); empty: nothing to settle.
    """

    LABEL: ClassVar[str] = ""
    TITLE: ClassVar[str] = ""
    ROLE: ClassVar[str] = "device"
    KEY: ClassVar[str] = ""
    NAMES: ClassVar[tuple[str, ...]] = ()
    TWIN: ClassVar[tuple[str, int | None] | None] = None
    SETTLED_BY: ClassVar[str] = ""
    declared: bool = field(default=False, kw_only=True, compare=False)

    # -- values and response
    def values(self) -> np.ndarray:
        """The absolute parameters (in :meth:`part`'s order)."""
        raise NotImplementedError

    @property
    def order(self) -> int:
        return 1

    @classmethod
    def part(cls, v: np.ndarray, order: int = 1) -> dict:
        """This kind's contribution for rows of absolute parameters ``v`` (B, k): keyword arguments
        of :meth:`Factored.times` (gain, num, poles, delay_s)."""
        raise NotImplementedError

    def own_part(self) -> dict:
        return self.part(self.values()[None, :], self.order)

    def label(self) -> str:
        return self.LABEL

    def shown(self) -> tuple[tuple[str, float, str, str], ...]:
        """What a summary prints: (uncertainty key, value, unit, label) per parameter, the headline
        first (label empty)."""
        raise NotImplementedError

    def response(self, f_hz) -> np.ndarray:
        """The factor alone at j 2 pi f (continuous, its delay included)."""
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        one = Factored(np.ones(1), [np.zeros((1, 0))], np.ones(1), np.zeros(1)).times(**self.own_part())
        if sum(p.shape[1] for p in one.poles) == 0 and not one.factors:
            s = 2j * np.pi * f
            return (one.gain[0] * np.exp(-s * one.delay_s[0])).astype(complex) * np.ones(f.size)
        return evaluate(one, f, 1.0, intersample="bl")[0]

    def poles(self) -> np.ndarray:
        """Its poles [rad/s] (none for a delay or a gain)."""
        poles = self.own_part().get("poles")
        return np.zeros(0, dtype=complex) if poles is None else poles[0]

    def zeros(self) -> np.ndarray:
        """Its zeros [rad/s]."""
        num = self.own_part().get("num")
        return np.zeros(0, dtype=complex) if num is None else np.roots(num[0])

    def influence(self, band_hz) -> dict:
        """Its magnitude [dB] and phase [deg] over ``band_hz``: ``{"magnitude_db": (lo, hi),
        "phase_deg": (lo, hi)}`` on 64 log-spaced points (the delay's and gain's phase included)."""
        f = np.geomspace(float(band_hz[0]), float(band_hz[1]), 64)
        h = self.response(f)
        mag = 20 * np.log10(np.abs(h))
        phase = np.degrees(np.unwrap(np.angle(h)))
        return {"magnitude_db": (float(mag.min()), float(mag.max())),
                "phase_deg": (float(phase.min()), float(phase.max()))}

    # -- the file
    def to_keys(self) -> dict:
        """Its MODEL.json keys."""
        raise NotImplementedError

    @classmethod
    def absent_keys(cls) -> dict:
        """The keys when the factor is not there."""
        return {cls.KEY: None}

    @classmethod
    def from_keys(cls, d: dict, where: str = "") -> Factor | None:
        """The factor a MODEL.json section's keys describe (None: not there); ParameterError names the
        key, after ``where`` (e.g. "reduced.")."""
        raise NotImplementedError

    # -- the fit: theta = the NAMES' values
    @classmethod
    def theta_of(cls, v: np.ndarray, mode_hz) -> np.ndarray:
        """theta rows from absolute rows ``v`` (B, k); ``mode_hz`` (B,) the plant's mode."""
        return np.log(v)

    @classmethod
    def values_of(cls, theta: np.ndarray, mode_hz) -> np.ndarray:
        """The inverse of :meth:`theta_of`."""
        return np.exp(theta)

    @classmethod
    def bounds(cls, band_hz, fs_hz: float, order: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """theta's box bounds for a fit over ``band_hz`` of a log at ``fs_hz``."""
        raise NotImplementedError

    @classmethod
    def inactive(cls, band_hz, order: int = 1) -> np.ndarray:
        """Absolute values that leave the factor nearly inactive over the band (a new factor's start)."""
        raise NotImplementedError

    @classmethod
    def lag_s(cls, v: np.ndarray, order: int = 1) -> float:
        """Its low-frequency group delay [s] at absolute values ``v`` (a delay's start gives it back)."""
        return 0.0

    @classmethod
    def make(cls, v, order: int = 1, *, declared: bool = False) -> Factor:
        """The factor of absolute values ``v``."""
        raise NotImplementedError


def _fast_log_hz(band_hz, fs_hz: float) -> float:
    """The top of a drive's or low-pass's corner: a fast amplifier's pole may lie above Nyquist."""
    return float(np.log(max(2.0 * fs_hz, 200.0 * band_hz[1])))


def _number(value, name: str) -> float | None:
    """A finite number (None stays None); ParameterError naming ``name`` otherwise."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterError(f"{name} = {value!r} is not a number")
    v = float(value)
    if not np.isfinite(v):
        raise ParameterError(f"{name} = {value!r} is not finite")
    return v


def _positive(value, name: str) -> float:
    v = _number(value, name)
    if v is None or not v > 0:
        raise ParameterError(f"{name} = {value!r} must be positive")
    return v


def _entry(d: dict, key: str, fields: tuple[str, ...], where: str) -> dict | None:
    """The object ``d[key]`` with its ``fields`` (None when absent or null)."""
    v = d.get(key)
    if v is None:
        return None
    if not isinstance(v, dict):
        raise ParameterError(f"{where}{key} must be null or an object {{{', '.join(fields)}}}, got {v!r:.60}")
    for k in fields:
        if k not in v:
            raise ParameterError(f"missing key '{where}{key}.{k}'")
    return v


@dataclass(frozen=True)
class _DelayFactor(Factor):
    seconds: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.seconds) and self.seconds >= 0):
            raise ParameterError(f"{self.KEY} = {self.seconds!r} must be finite and >= 0")

    def values(self) -> np.ndarray:
        return np.array([self.seconds])

    def shown(self):
        return ((self.NAMES[0], self.seconds, "s", ""),)

    @classmethod
    def part(cls, v, order=1):
        return {"delay_s": v[:, 0]}

    def to_keys(self) -> dict:
        return {self.KEY: float(self.seconds)}

    @classmethod
    def absent_keys(cls) -> dict:
        return {cls.KEY: 0.0}

    @classmethod
    def from_keys(cls, d, where=""):
        v = _number(d.get(cls.KEY), f"{where}{cls.KEY}")
        if v is None or v == 0.0:
            return None
        if not 0 <= v < 1:
            raise ParameterError(f"{where}{cls.KEY} = {v!r} must lie in [0, 1) s")
        return cls(v)

    @classmethod
    def theta_of(cls, v, mode_hz):
        return np.asarray(v, dtype=float).copy()

    @classmethod
    def values_of(cls, theta, mode_hz):
        return np.asarray(theta, dtype=float).copy()

    @classmethod
    def bounds(cls, band_hz, fs_hz, order=1):
        return np.array([0.0]), np.array([max_delay_s(fs_hz)])

    @classmethod
    def inactive(cls, band_hz, order=1):
        return np.array([0.0])

    @classmethod
    def make(cls, v, order=1, *, declared=False):
        return cls(float(np.ravel(v)[0]), declared=declared)


@dataclass(frozen=True)
class Delay(_DelayFactor):
    """The device's delay tau [s] (a drive or loop latency: the filter carries it)."""

    LABEL: ClassVar[str] = "delay"
    TITLE: ClassVar[str] = "delay"
    KEY: ClassVar[str] = "delay_s"
    NAMES: ClassVar[tuple[str, ...]] = ("delay_s",)


@dataclass(frozen=True)
class SensorLatency(_DelayFactor):
    """The identification sensor's own latency tau_s [s] (never in the filter)."""

    LABEL: ClassVar[str] = "latency"
    TITLE: ClassVar[str] = "sensor latency"
    SETTLED_BY: ClassVar[str] = "latency_s"
    ROLE: ClassVar[str] = "sensor"
    KEY: ClassVar[str] = "sensor_latency_s"
    NAMES: ClassVar[tuple[str, ...]] = ("sensor_latency_s",)


@dataclass(frozen=True)
class DrivePole(Factor):
    """The drive's first-order lag 1/(1 + s/(2 pi hz))."""

    LABEL: ClassVar[str] = "pole"
    TITLE: ClassVar[str] = "drive pole"
    SETTLED_BY: ClassVar[str] = "lowpass_hz"
    KEY: ClassVar[str] = "drive_pole_hz"
    NAMES: ClassVar[tuple[str, ...]] = ("log drive_pole_hz",)
    TWIN: ClassVar[tuple[str, int | None] | None] = ("lowpass", 1)
    hz: float = 1.0

    def __post_init__(self) -> None:
        _positive(self.hz, "drive_pole_hz")

    def values(self):
        return np.array([self.hz])

    def shown(self):
        return (("drive_pole_hz", self.hz, "Hz", ""),)

    @classmethod
    def part(cls, v, order=1):
        w = 2 * np.pi * v[:, 0]
        return {"gain": w, "poles": -w[:, None] + 0j}

    def to_keys(self):
        return {self.KEY: float(self.hz)}

    @classmethod
    def from_keys(cls, d, where=""):
        v = d.get(cls.KEY)
        return None if v is None else cls(_positive(v, f"{where}{cls.KEY}"))

    @classmethod
    def bounds(cls, band_hz, fs_hz, order=1):
        return np.array([np.log(band_hz[0] / 4)]), np.array([_fast_log_hz(band_hz, fs_hz)])

    @classmethod
    def inactive(cls, band_hz, order=1):
        return np.array([100.0 * band_hz[1]])

    @classmethod
    def lag_s(cls, v, order=1):
        return float(1.0 / (2 * np.pi * v[0]))

    @classmethod
    def make(cls, v, order=1, *, declared=False):
        return cls(float(v[0]), declared=declared)


@dataclass(frozen=True)
class DriveRolloff(Factor):
    """The drive's second-order roll-off w^2/(s^2 + 2 zeta w s + w^2), w = 2 pi hz."""

    LABEL: ClassVar[str] = "rolloff"
    TITLE: ClassVar[str] = "drive roll-off"
    SETTLED_BY: ClassVar[str] = "lowpass_hz"
    KEY: ClassVar[str] = "drive_rolloff"
    NAMES: ClassVar[tuple[str, ...]] = ("log drive_rolloff_hz", "log drive_rolloff_damping")
    TWIN: ClassVar[tuple[str, int | None] | None] = ("lowpass", 2)
    hz: float = 1.0
    damping_ratio: float = SQRT_HALF

    def __post_init__(self) -> None:
        _positive(self.hz, "drive_rolloff.hz")
        _positive(self.damping_ratio, "drive_rolloff.damping_ratio")

    def values(self):
        return np.array([self.hz, self.damping_ratio])

    def shown(self):
        return (("drive_rolloff_hz", self.hz, "Hz", ""), ("drive_rolloff_damping", self.damping_ratio, "", "damping"))

    @classmethod
    def part(cls, v, order=1):
        w = 2 * np.pi * v[:, 0]
        return {"gain": w * w, "poles": _pair(w, v[:, 1])}

    def to_keys(self):
        return {self.KEY: {"hz": float(self.hz), "damping_ratio": float(self.damping_ratio)}}

    @classmethod
    def from_keys(cls, d, where=""):
        v = _entry(d, cls.KEY, ("hz", "damping_ratio"), where)
        if v is None:
            return None
        return cls(_positive(v["hz"], f"{where}{cls.KEY}.hz"), _positive(v["damping_ratio"],
                                                                          f"{where}{cls.KEY}.damping_ratio"))

    @classmethod
    def bounds(cls, band_hz, fs_hz, order=1):
        return (np.array([np.log(band_hz[0] / 4), np.log(0.2)]),
                np.array([_fast_log_hz(band_hz, fs_hz), np.log(0.95)]))

    @classmethod
    def inactive(cls, band_hz, order=1):
        return np.array([10.0 * band_hz[1], SQRT_HALF])

    @classmethod
    def lag_s(cls, v, order=1):
        return float(2 * v[1] / (2 * np.pi * v[0]))

    @classmethod
    def make(cls, v, order=1, *, declared=False):
        return cls(float(v[0]), float(v[1]), declared=declared)


@dataclass(frozen=True)
class _SensorFilter(Factor):
    ROLE: ClassVar[str] = "sensor"
    hz: float = 1.0
    filter_order: int = 1

    def __post_init__(self) -> None:
        _positive(self.hz, f"{self.KEY}.hz")
        if self.filter_order not in (1, 2):
            raise ParameterError(f"{self.KEY}.order = {self.filter_order!r} must be 1 or 2")

    @property
    def order(self) -> int:
        return self.filter_order

    def label(self) -> str:
        return f"{self.LABEL}{self.filter_order}"

    def values(self):
        return np.array([self.hz])

    def shown(self):
        return ((f"{self.LABEL}_hz", self.hz, "Hz", ""), ("order", float(self.filter_order), "", "order"))

    def to_keys(self):
        return {self.KEY: {"hz": float(self.hz), "order": int(self.filter_order)}}

    @classmethod
    def from_keys(cls, d, where=""):
        v = _entry(d, cls.KEY, ("hz", "order"), where)
        if v is None:
            return None
        if v["order"] not in (1, 2) or isinstance(v["order"], bool):
            raise ParameterError(f"{where}{cls.KEY}.order = {v['order']!r} must be 1 or 2")
        return cls(_positive(v["hz"], f"{where}{cls.KEY}.hz"), int(v["order"]))

    @classmethod
    def make(cls, v, order=1, *, declared=False):
        return cls(float(v[0]), int(order), declared=declared)


_HIGHPASS_NUM = {1: np.array([1.0, 0.0]), 2: np.array([1.0, 0.0, 0.0])}  # s and s^2


@dataclass(frozen=True)
class SensorHighpass(_SensorFilter):
    """The sensor's AC coupling: s/(s + w) or the Butterworth s^2/(s^2 + sqrt2 w s + w^2), w = 2 pi hz."""

    LABEL: ClassVar[str] = "highpass"
    TITLE: ClassVar[str] = "sensor high-pass"
    SETTLED_BY: ClassVar[str] = "highpass_hz"
    KEY: ClassVar[str] = "sensor_highpass"
    NAMES: ClassVar[tuple[str, ...]] = ("log highpass_hz",)

    @classmethod
    def part(cls, v, order=1):
        w = 2 * np.pi * v[:, 0]
        B = w.size
        if order == 1:
            return {"num": np.broadcast_to(_HIGHPASS_NUM[1], (B, 2)), "poles": -w[:, None] + 0j}
        return {"num": np.broadcast_to(_HIGHPASS_NUM[2], (B, 3)),
                "poles": _pair(w, np.full(B, SQRT_HALF))}

    @classmethod
    def bounds(cls, band_hz, fs_hz, order=1):
        return np.array([np.log(0.01)]), np.array([np.log(band_hz[0])])

    @classmethod
    def inactive(cls, band_hz, order=1):
        return np.array([band_hz[0] / 10])


@dataclass(frozen=True)
class SensorLowpass(_SensorFilter):
    """The sensor's anti-alias roll-off: w/(s + w) or the Butterworth w^2/(s^2 + sqrt2 w s + w^2)."""

    LABEL: ClassVar[str] = "lowpass"
    TITLE: ClassVar[str] = "sensor low-pass"
    SETTLED_BY: ClassVar[str] = "lowpass_hz"
    KEY: ClassVar[str] = "sensor_lowpass"
    NAMES: ClassVar[tuple[str, ...]] = ("log lowpass_hz",)
    filter_order: int = 2

    @classmethod
    def part(cls, v, order=2):
        w = 2 * np.pi * v[:, 0]
        if order == 1:
            return {"gain": w, "poles": -w[:, None] + 0j}
        return {"gain": w * w, "poles": _pair(w, np.full(w.size, SQRT_HALF))}

    @classmethod
    def bounds(cls, band_hz, fs_hz, order=2):
        return np.array([np.log(band_hz[1])]), np.array([_fast_log_hz(band_hz, fs_hz)])

    @classmethod
    def inactive(cls, band_hz, order=2):
        return np.array([10.0 * band_hz[1]])

    @classmethod
    def lag_s(cls, v, order=2):
        return float((np.sqrt(2.0) if order == 2 else 1.0) / (2 * np.pi * v[0]))

    def twin_device(self) -> Factor:
        """The device factor with this response."""
        return DrivePole(self.hz) if self.filter_order == 1 else DriveRolloff(self.hz, SQRT_HALF)


ANTIRESONANCE_RATIO = (0.05, 0.95)  # the antiresonance's bounds, times the mode's frequency


LEAK_RATIO = (0.01, 0.9)  # the leak's bounds, times the antiresonance's frequency (the hand's mode lies below)


@dataclass(frozen=True)
class Antiresonance(Factor):
    """A two-mass master seen at its motor: a zero pair at ``hz`` (damping ratio ``damping_ratio``)
    below the mode, over the leak's Butterworth pair at ``leak_hz`` (the model stays small below the
    band instead of rising as a free mass). Above the antiresonance it tends to 1, so the mode's
    mass, damping and stiffness keep their meaning; it is part of the filter. Fitted relative to the
    mode (theta: log hz/f_mode, log zeta, log leak_hz/hz), between 0.05 and 0.95 times the mode."""

    LABEL: ClassVar[str] = "antiresonance"
    TITLE: ClassVar[str] = "antiresonance"
    ROLE: ClassVar[str] = "model"
    KEY: ClassVar[str] = "antiresonance"
    NAMES: ClassVar[tuple[str, ...]] = ("log antiresonance_ratio", "log antiresonance_damping", "log leak_ratio")
    hz: float = 1.0
    damping_ratio: float = 0.05
    leak_hz: float = 0.1

    def __post_init__(self) -> None:
        for name in ("hz", "damping_ratio", "leak_hz"):
            _positive(getattr(self, name), f"antiresonance.{name}")

    def values(self):
        return np.array([self.hz, self.damping_ratio, self.leak_hz])

    def shown(self):
        return (("antiresonance_hz", self.hz, "Hz", ""), ("antiresonance_damping", self.damping_ratio, "", "zeta"),
                ("leak_hz", self.leak_hz, "Hz", "leaked below"))

    @classmethod
    def part(cls, v, order=1):
        wz, zz, wl = 2 * np.pi * v[:, 0], v[:, 1], 2 * np.pi * v[:, 2]
        return {"num": _columns(1.0, 2 * zz * wz, wz * wz),
                "poles": _pair(wl, np.full(wl.size, SQRT_HALF))}

    def to_keys(self):
        return {self.KEY: {"hz": float(self.hz), "damping_ratio": float(self.damping_ratio),
                           "leak_hz": float(self.leak_hz)}}

    @classmethod
    def from_keys(cls, d, where=""):
        v = _entry(d, cls.KEY, ("hz", "damping_ratio", "leak_hz"), where)
        if v is None:
            return None
        return cls(*(_positive(v[k], f"{where}{cls.KEY}.{k}") for k in ("hz", "damping_ratio", "leak_hz")))

    @classmethod
    def theta_of(cls, v, mode_hz):
        v = np.atleast_2d(v)
        return _columns(np.log(v[:, 0] / mode_hz), np.log(v[:, 1]), np.log(v[:, 2] / v[:, 0]))

    @classmethod
    def values_of(cls, theta, mode_hz):
        theta = np.atleast_2d(theta)
        hz = mode_hz * np.exp(theta[:, 0])
        return _columns(hz, np.exp(theta[:, 1]), hz * np.exp(theta[:, 2]))

    @classmethod
    def bounds(cls, band_hz, fs_hz, order=1):
        return (np.log([ANTIRESONANCE_RATIO[0], 1e-3, LEAK_RATIO[0]]),
                np.log([ANTIRESONANCE_RATIO[1], 2.0, LEAK_RATIO[1]]))

    @classmethod
    def inactive(cls, band_hz, order=1):
        return np.array([band_hz[0], SQRT_HALF, band_hz[0] / 10])

    @classmethod
    def make(cls, v, order=1, *, declared=False):
        return cls(float(v[0]), float(v[1]), float(v[2]), declared=declared)


@dataclass(frozen=True)
class Gain(Factor):
    """The sensor's sign and gain: ``polarity`` (+1, or -1 where the drive or the sensor is wired the
    other way round) times ``gain`` (> 0, the logged units per SI unit, e.g. 1/9.81 for g)."""

    LABEL: ClassVar[str] = "gain"
    TITLE: ClassVar[str] = "sensor gain"
    ROLE: ClassVar[str] = "sensor"
    KEY: ClassVar[str] = "sensor_gain"
    gain: float = 1.0
    polarity: int = 1

    def __post_init__(self) -> None:
        _positive(self.gain, "sensor_gain")
        if self.polarity not in (1, -1):
            raise ParameterError(f"polarity = {self.polarity!r} must be 1 or -1")

    def values(self):
        return np.array([self.gain * self.polarity])

    def shown(self):
        return (("sensor_gain", self.gain, "", ""),)

    @classmethod
    def part(cls, v, order=1):
        return {"gain": v[:, 0]}

    def to_keys(self):
        return {"sensor_gain": float(self.gain), "polarity": int(self.polarity)}

    @classmethod
    def absent_keys(cls):
        return {"sensor_gain": 1.0, "polarity": 1}

    @classmethod
    def from_keys(cls, d, where=""):
        gain = 1.0 if d.get("sensor_gain") is None else _positive(d["sensor_gain"], f"{where}sensor_gain")
        polarity = 1 if d.get("polarity") is None else d["polarity"]
        if polarity not in (1, -1) or isinstance(polarity, bool):
            raise ParameterError(f"{where}polarity = {polarity!r} must be 1 or -1")
        return None if (gain, polarity) == (1.0, 1) else cls(gain, int(polarity))

    @classmethod
    def make(cls, v, order=1, *, declared=False):
        g = float(v[0])
        return cls(abs(g), 1 if g > 0 else -1, declared=declared)


# the factors in their canonical order: the chain's, a structure's label's and theta's
FACTOR_KINDS: tuple[type[Factor], ...] = (Antiresonance, Delay, DrivePole, DriveRolloff, SensorHighpass,
                                          SensorLowpass, SensorLatency, Gain)


_KIND_INDEX = {kind: i for i, kind in enumerate(FACTOR_KINDS)}


F = TypeVar("F", bound=Factor)


# ----------------------------------------------------------------------------- the chain


@dataclass(frozen=True)
class Reading:
    """One reading of a chain's split between the device and the sensor: ``moved`` are the factors
    read in the other role than fitted. A sensor factor read as the device's is a shape the loop's
    encoder sees too and the exported filter leaves out; a device factor read as the sensor's is a
    shape the loop never sees and the filter carries. Against a measured output X and the filter's
    prediction as the fitted chain measures it, X_hat, the loop's attenuation under the reading is
    |X| / |X - m X_hat| with m = :meth:`multiplier`."""

    moved: tuple[Factor, ...] = ()

    def label(self) -> str:
        if not self.moved:
            return "as fitted"
        return ", ".join(f"the {f.TITLE} as the {'device' if f.ROLE == 'sensor' else 'sensor'}'s" for f in self.moved)

    def multiplier(self, f_hz) -> np.ndarray:
        """The product over ``moved`` of each factor's response (a device factor read as the
        sensor's) or its inverse (a sensor factor read as the device's)."""
        m = np.ones(np.size(f_hz), dtype=complex)
        for f in self.moved:
            h = f.response(f_hz)
            m = m * (h if f.ROLE != "sensor" else 1.0 / h)
        return m


PREWARP_NYQUIST_SHARE = 0.9  # a default prewarp only for a mode below this share of Nyquist


@dataclass(frozen=True)
class Chain:
    """A measurement chain: at most one factor of each kind, kept in the canonical order
    (:data:`FACTOR_KINDS`).

    Examples
    --------
    >>> from sysid.chain import Chain, Delay, DrivePole, SensorHighpass
    >>> from sysid.models import ReducedModel
    >>> chain = Chain((DrivePole(400.0), Delay(1.2e-3), SensorHighpass(10.0, 2, declared=True)))
    >>> chain.labels(), chain.filter_method, chain.device().labels()
    (('delay', 'pole', 'highpass2'), 'zoh', ('delay', 'pole'))
    >>> filt = chain.filter(ReducedModel(0.12, 5.4, 24_500.0), 5000.0)
    >>> filt.method, int((filt.b == 0).sum())  # 6 whole samples of delay: z^-7
    ('zoh', 7)
    """

    factors: tuple[Factor, ...] = ()

    def __post_init__(self) -> None:
        kinds = [type(f) for f in self.factors]
        if len(set(kinds)) != len(kinds):
            raise ParameterError(f"a chain holds one factor of each kind: {[k.__name__ for k in kinds]}")
        if any(k not in _KIND_INDEX for k in kinds):
            raise ParameterError(f"not a chain factor: {kinds}")
        object.__setattr__(self, "factors", tuple(sorted(self.factors, key=lambda f: _KIND_INDEX[type(f)])))

    # -- what it holds
    def get(self, kind: type[F]) -> F | None:
        return next((f for f in self.factors if isinstance(f, kind)), None)

    def labels(self) -> tuple[str, ...]:
        return tuple(f.label() for f in self.factors if not isinstance(f, Gain))

    def with_factor(self, factor: Factor) -> Chain:
        """This chain with ``factor`` (replacing one of its kind)."""
        return Chain(tuple(f for f in self.factors if type(f) is not type(factor)) + (factor,))

    def without(self, *kinds: type[Factor]) -> Chain:
        return Chain(tuple(f for f in self.factors if type(f) not in kinds))

    def device(self, *, include_delay: bool = True) -> Chain:
        """What the cancellation filter carries: the device's and the model's factors (the delay only
        with ``include_delay``)."""
        return Chain(tuple(f for f in self.factors if f.ROLE != "sensor" and (include_delay or type(f) is not Delay)))

    def drive(self, *, include_delay: bool = True) -> Chain:
        """The drive path's factors alone (delay, pole, roll-off): what every force the loop commands
        meets on its way to the master (the delay only with ``include_delay``)."""
        return Chain(tuple(f for f in self.factors if f.ROLE == "device" and (include_delay or type(f) is not Delay)))

    def sensor(self) -> Chain:
        """The sensor's factors: never in the filter."""
        return Chain(tuple(f for f in self.factors if f.ROLE == "sensor"))

    def __add__(self, other: Chain) -> Chain:
        return Chain(self.factors + other.factors)

    @property
    def polarity(self) -> int:
        g = self.get(Gain)
        return 1 if g is None else g.polarity

    @property
    def sensor_gain(self) -> float:
        g = self.get(Gain)
        return 1.0 if g is None else g.gain

    @property
    def delay_s(self) -> float:
        """The device's delay [s] (0 without one)."""
        d = self.get(Delay)
        return 0.0 if d is None else d.seconds

    @property
    def measured_delay_s(self) -> float:
        """The delay the log sees: the device's and the sensor's latency together [s]."""
        return sum(f.seconds for f in self.factors if isinstance(f, _DelayFactor))

    @property
    def filter_method(self) -> str:
        """The one discretisation rule: "tustin" (paper Sec. 6) when the chain holds nothing but a
        gain, so the model is compared with the data as the Tustin filter it runs as; else "zoh",
        the exact sampled chain."""
        return "tustin" if all(isinstance(f, Gain) for f in self.factors) else "zoh"

    def default_prewarp_hz(self, model: ReducedModel, fs_hz: float, intersample: str) -> float | None:
        """The Tustin prewarp the filter takes unless told: at the model's resonance where the fit
        compared the continuous response with a band-limited log (the map then keeps the mode where
        the fit put it; unprewarped, it moves a mode at f by (fs/pi) atan(pi f/fs) - f), none where
        it compared the Tustin filter itself with a held force, or for the exact sampled chain."""
        if self.filter_method != "tustin" or intersample != "bl" or not model.resonances_hz():
            return None
        f = float(model.resonance_hz)
        return f if f < PREWARP_NYQUIST_SHARE * fs_hz / 2 else None

    def delay_as_sensor_latency(self) -> Chain:
        """The same log's chain with the device's delay declared the sensor's (``--without-delay``)."""
        return self.without(Delay, SensorLatency).with_factor(SensorLatency(self.measured_delay_s))

    def ambiguous(self, settled: frozenset = frozenset()) -> tuple[Factor, ...]:
        """The fitted factors whose role the data cannot tell (:class:`Reading`): a sensor filter or
        latency, and a device factor with a sensor twin (a drive pole, a roll-off), unless declared
        or settled by their SENSOR.json key (:attr:`Factor.SETTLED_BY`) in ``settled``."""
        return tuple(f for f in self.factors
                     if f.SETTLED_BY and not f.declared and f.SETTLED_BY not in settled)

    def readings(self, settled: frozenset = frozenset()) -> tuple[Reading, ...]:
        """As fitted, each ambiguous factor in the other role, and all of them at once (when two or more)."""
        moved = self.ambiguous(settled)
        out = [Reading(())] + [Reading((f,)) for f in moved]
        return tuple(out + ([Reading(moved)] if len(moved) > 1 else []))

    # -- the one response
    def factored(self, model: ReducedModel | FullModel, *, sensor: bool = True) -> Factored:
        """``model`` through this chain (its sensor factors only with ``sensor``), a one-row batch."""
        out = plant_part(model)
        for f in self.factors:
            if sensor or f.ROLE == "device":
                out.times(**f.own_part())
        return out

    def response(self, model: ReducedModel | FullModel, f_hz, fs_hz: float, *, output_kind: str = "position",
                 intersample: str = "zoh", sensor: bool = True, method: str = "zoh") -> np.ndarray:
        """``model`` through this chain as a log at ``fs_hz`` measures it, position-normalised [m/N]
        (:func:`evaluate`): the force held over each period (``intersample`` "zoh"), or band-limited
        ("bl", the continuous response); ``sensor=False``: the device's factors only (the filter's
        model); ``method`` "tustin": the Tustin filter of a bare reduced model (a chain of a gain
        alone), as the paper's cancellation runs it."""
        order = {"position": 0, "velocity": 1, "acceleration": 2}[output_kind]
        chain = self if sensor else self.device()
        tustin_form = method == "tustin" and intersample == "zoh"
        if tustin_form and (chain.filter_method != "tustin" or not isinstance(model, ReducedModel)):
            raise ParameterError("the Tustin form is that of a bare reduced model (nothing in its chain but a gain)")
        return evaluate(chain.factored(model), f_hz, fs_hz, intersample=intersample, output_order=order,
                        tustin_form=tustin_form)[0]

    def tf(self, model: ReducedModel | FullModel, *, sensor: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(num, den) in descending powers of s of the rational part (delays apart): the model's own
        polynomials times each factor's (its part's gain and numerator over the monic polynomial of
        its poles); the bare model's are exactly ``model.tf()``."""
        return self.apply(*model.tf(), sensor=sensor)

    def apply(self, num, den, *, sensor: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(num, den) in descending powers of s times this chain's rational factors (its sensor's only
        with ``sensor``; delays apart)."""
        fn, fd = self._polynomials(f for f in self.factors if sensor or f.ROLE != "sensor")
        return np.real(np.convolve(num, fn)), np.convolve(den, fd)

    def drive_tf(self) -> tuple[np.ndarray, np.ndarray]:
        """(num, den) in descending powers of s of the drive's rational factors, D(s) R(s) (1 without
        a drive pole or roll-off): what the drive does to a force before it acts, its delay apart."""
        return self._polynomials(self.drive().factors)

    @staticmethod
    def _polynomials(factors) -> tuple[np.ndarray, np.ndarray]:
        """The product of the factors' parts: their gains and numerators over the monic polynomials of
        their poles (delays contribute nothing)."""
        num, den = np.ones(1), np.ones(1)
        for f in factors:
            part = f.own_part()
            fn = np.atleast_1d(part.get("gain", np.ones(1)))[0] * (part["num"][0] if "num" in part else np.ones(1))
            fd = np.real(np.poly(part["poles"][0])) if "poles" in part else np.ones(1)
            num, den = np.convolve(num, fn), np.convolve(den, fd)
        return np.real(num), den

    def filter(self, model: ReducedModel, fs_hz: float, *, prewarp_hz: float | None = None,
               include_delay: bool = True, method: str | None = None) -> DiscreteFilter:
        """The cancellation filter Ghat(z) the loop runs at ``fs_hz``: the model with the device's
        factors (the delay only with ``include_delay``), never the sensor's.

        ``method`` (default :attr:`filter_method`): "tustin", the Tustin map of Eq. 7 (three
        coefficients each, paper Sec. 6; only for a chain without device factors); "zoh", the
        exact zero-order-hold discretisation with the force held over each tick and the prediction
        read before the tick's force acts (:func:`sysid.sampled.zoh_coefficients`): the whole samples of
        the delay are leading zeros of ``b``, the fraction in its other coefficients.
        """
        for name, value in model.parameters().items():
            _positive(value, f"reduced model {name}")
        method = self.filter_method if method is None else method
        device = self.device(include_delay=include_delay)
        if method == "tustin":
            if device.factors:
                raise ParameterError("the Tustin filter is the bare model; a model with a delay, a drive pole, a "
                                     "roll-off or an antiresonance runs as the exact sampled chain (method 'zoh')")
            b, a = tustin(*device.tf(model), fs_hz, prewarp_hz=prewarp_hz)
            return DiscreteFilter(b, a, fs_hz, method="tustin", prewarp_hz=prewarp_hz, reduced=model, chain=Chain())
        if method != "zoh":
            raise ParameterError(f"filter method {method!r}: expected 'tustin' or 'zoh'")
        if prewarp_hz is not None:
            raise ParameterError("prewarp_hz applies to the Tustin filter of a bare model; this model's filter is "
                                 "the exact sampled chain (no prewarp)")
        fac = device.factored(model)
        b, a = zoh_coefficients(fac.numerator, np.concatenate([q[0] for q in fac.poles]), float(fac.lead[0]), fs_hz,
                                device.delay_s)
        return DiscreteFilter(b, a, fs_hz, method="zoh", reduced=model, chain=device)

    # -- the file
    def to_dict(self) -> dict:
        """The chain's MODEL.json keys, every kind's (absent factors as null, 0 or 1)."""
        out: dict = {}
        for kind in FACTOR_KINDS:
            f = self.get(kind)
            out.update(kind.absent_keys() if f is None else f.to_keys())
        return out

    @classmethod
    def from_dict(cls, d: dict, *, declared: bool = False, where: str = "") -> Chain:
        """The chain a MODEL.json section's keys describe (absent keys: no factor); ParameterError
        names the key at fault, after ``where`` (e.g. "reduced.")."""
        found = [kind.from_keys(d, where) for kind in FACTOR_KINDS]
        chain = cls(tuple(replace(f, declared=declared) for f in found if f is not None))
        hp, lp = chain.get(SensorHighpass), chain.get(SensorLowpass)
        if isinstance(hp, SensorHighpass) and isinstance(lp, SensorLowpass) and hp.hz >= lp.hz:
            raise ParameterError(f"{where}sensor_highpass.hz = {hp.hz!r} must be below {where}sensor_lowpass.hz = "
                                 f"{lp.hz!r}")
        return chain
