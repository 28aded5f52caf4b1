"""The master models of the paper's Fig. 7: the full two-mass model and the reduced cancellation model.

Both map the motor force Ff [N] to the motor position xm [m] (or N m -> rad for a rotary axis).

Full model (Fig. 7a): motor mass ``mm`` driven by Ff, coupled to the handle mass ``mh`` by the
transmission spring ``km`` and damper ``bm``; the user's hand holds the handle with a spring ``ku`` and
damper ``bu`` to ground (or to the hand's intended position xu). With D(s) the characteristic polynomial,

    Gf(s) = Xm/Ff = (mh s^2 + (bm+bu) s + km+ku) / D(s)
    D(s)  = (mm s^2 + bm s + km)(mh s^2 + (bm+bu) s + km+ku) - (bm s + km)^2
          = mm mh s^4 + (mm(bm+bu) + mh bm) s^3 + (mm(km+ku) + mh km + bm bu) s^2
            + (bm ku + km bu) s + km ku,

a fourth-order transfer function of relative degree two whose high-frequency asymptote is
1/(mm s^2). Its two modes are the in-phase biomechanical mode (both masses on the hand's spring) and
the out-of-phase structural mode (motor against handle through the transmission).

Reduced model (Fig. 7b, Eq. 7): Ghat_f(s) = 1/(m s^2 + b s + k). As a device (a master with one
mode, e.g. a testbed made from a reduced model alone), it is a mass m held by the hand through the
spring k and the damper b from the hand's intended position xu: m xm'' = Ff - k (xm - xu) - b (vm - vu).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from sysid.errors import ParameterError

__all__ = ["FULL_PARAMETER_NAMES", "REDUCED_PARAMETER_NAMES", "Antiresonance", "FullModel", "MeasurementChain", "Mode",
           "ReducedModel"]

FULL_PARAMETER_NAMES = (
    "motor_mass",
    "handle_mass",
    "transmission_stiffness",
    "transmission_damping",
    "user_stiffness",
    "user_damping",
)
REDUCED_PARAMETER_NAMES = ("mass", "damping", "stiffness")


@dataclass(frozen=True)
class Mode:
    """One resonant mode: undamped natural frequency [Hz] and damping ratio."""

    frequency_hz: float
    damping_ratio: float


@dataclass(frozen=True)
class FullModel:
    """Paper Fig. 7(a). Masses in kg, stiffnesses in N/m, dampings in N s/m (SI, linear axis)."""

    motor_mass: float
    handle_mass: float
    transmission_stiffness: float
    transmission_damping: float
    user_stiffness: float
    user_damping: float

    def parameters(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_vector(cls, p) -> FullModel:
        return cls(*[float(v) for v in p])

    def vector(self) -> np.ndarray:
        return np.array([getattr(self, n) for n in FULL_PARAMETER_NAMES], dtype=float)

    def tf(self) -> tuple[np.ndarray, np.ndarray]:
        """Numerator and denominator of Gf(s) in descending powers of s."""
        mm, mh, km, bm, ku, bu = self.vector()
        num = np.array([mh, bm + bu, km + ku])
        den = np.array(
            [
                mm * mh,
                mm * (bm + bu) + mh * bm,
                mm * (km + ku) + mh * km + bm * bu,
                bm * ku + km * bu,
                km * ku,
            ]
        )
        return num, den

    def response(self, f_hz) -> np.ndarray:
        """Complex Gf(j 2 pi f) [m/N]."""
        num, den = self.tf()
        s = 2j * np.pi * np.asarray(f_hz, dtype=float)
        return np.polyval(num, s) / np.polyval(den, s)

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, D) with state [xm, vm, xh, vh], inputs [Ff, xu, vu], output xm.

        xu and vu are the position and velocity of the hand's anchor (the user's intended path);
        the hand's spring and damper act on xh - xu and vh - vu.
        """
        mm, mh, km, bm, ku, bu = self.vector()
        A = np.array(
            [
                [0.0, 1.0, 0.0, 0.0],
                [-km / mm, -bm / mm, km / mm, bm / mm],
                [0.0, 0.0, 0.0, 1.0],
                [km / mh, bm / mh, -(km + ku) / mh, -(bm + bu) / mh],
            ]
        )
        B = np.array(
            [
                [0.0, 0.0, 0.0],
                [1.0 / mm, 0.0, 0.0],
                [0.0, 0.0, 0.0],
                [0.0, ku / mh, bu / mh],
            ]
        )
        C = np.array([[1.0, 0.0, 0.0, 0.0]])
        D = np.zeros((1, 3))
        return A, B, C, D

    def modes(self) -> list[Mode]:
        """Complex pole pairs as modes, ascending in frequency (overdamped pairs are omitted)."""
        _, den = self.tf()
        poles = np.roots(den)
        modes = [
            Mode(float(abs(p) / (2 * np.pi)), float(-p.real / abs(p)))
            for p in poles
            if p.imag > 1e-9 * abs(p)
        ]
        return sorted(modes, key=lambda m: m.frequency_hz)

    def resonances_hz(self) -> list[float]:
        """Undamped natural frequencies of the modes [Hz], ascending."""
        return [m.frequency_hz for m in self.modes()]


@dataclass(frozen=True)
class Antiresonance:
    """The cancellation model's antiresonance factor (:class:`ReducedModel`): a zero pair at ``hz`` with
    damping ratio ``damping_ratio``, over the leak's Butterworth pair at ``leak_hz``."""

    hz: float
    damping_ratio: float
    leak_hz: float

    def tf(self) -> tuple[np.ndarray, np.ndarray]:
        wz, wl = 2 * np.pi * self.hz, 2 * np.pi * self.leak_hz
        return (np.array([1.0, 2 * self.damping_ratio * wz, wz * wz]),
                np.array([1.0, np.sqrt(2.0) * wl, wl * wl]))

    def at(self, s):
        (n2, n1, n0), (d2, d1, d0) = self.tf()
        return (n2 * s * s + n1 * s + n0) / (d2 * s * s + d1 * s + d0)


@dataclass(frozen=True)
class ReducedModel:
    """Paper Eq. 7: Ghat_f(s) = 1/(m s^2 + b s + k); kg, N s/m, N/m.

    The cancellation model may carry more where the data show it: an antiresonance below the mode
    and the mass line above it (the motor against the rest of the device, as a two-mass master seen
    at its motor), kept small below the band by a second-order leak instead of the free mass's
    double integrator (the paper's model is "deliberately small below 10 Hz"):

        Ghat(s) = 1/(m s^2 + b s + k) * (s^2 + 2 zeta_z w_z s + w_z^2) / (s^2 + sqrt(2) w_l s + w_l^2),

    the factor :class:`Antiresonance` (w_z, zeta_z, w_l). Above the antiresonance the factor tends
    to 1, so the model's mass, damping and stiffness keep their meaning at the mode;
    ``antiresonance = None`` is Eq. 7 itself.
    """

    mass: float
    damping: float
    stiffness: float
    antiresonance: Antiresonance | None = None

    @classmethod
    def from_resonance(cls, mass, resonance_hz, damping_ratio, antiresonance: Antiresonance | None = None
                       ) -> ReducedModel:
        """The model of mass m resonating at f_r with damping ratio zeta: k = m (2 pi f_r)^2,
        b = 2 zeta sqrt(k m) (the fits' parameters, positive by construction in log form)."""
        k = mass * (2 * np.pi * resonance_hz) ** 2
        return cls(mass, 2 * damping_ratio * np.sqrt(k * mass), k, antiresonance)

    def parameters(self) -> dict[str, float]:
        """mass, damping, stiffness (the mode's; :attr:`zeros` holds the antiresonance)."""
        return {"mass": float(self.mass), "damping": float(self.damping), "stiffness": float(self.stiffness)}

    @property
    def zeros(self) -> dict | None:
        """``{"hz", "damping_ratio", "leak_hz"}`` of the antiresonance factor, None for Eq. 7."""
        a = self.antiresonance
        return None if a is None else {"hz": float(a.hz), "damping_ratio": float(a.damping_ratio),
                                       "leak_hz": float(a.leak_hz)}

    def mode(self) -> ReducedModel:
        """Eq. 7 alone: the mode without the antiresonance factor."""
        return ReducedModel(self.mass, self.damping, self.stiffness)

    def tf(self) -> tuple[np.ndarray, np.ndarray]:
        """Numerator and denominator of Ghat(s) in descending powers of s."""
        den = np.array([self.mass, self.damping, self.stiffness], dtype=float)
        if self.antiresonance is None:
            return np.array([1.0]), den
        num, leak = self.antiresonance.tf()
        return num, np.convolve(den, leak)

    def response(self, f_hz) -> np.ndarray:
        """Complex Ghat(j 2 pi f) [m/N]."""
        return self.at(2j * np.pi * np.asarray(f_hz, dtype=float))

    def at(self, s) -> np.ndarray:
        """Ghat(s) at complex s, e.g. a Tustin filter's warped frequencies (:func:`sysid.sampled.tustin_s`)."""
        g = 1.0 / ((self.mass * s + self.damping) * s + self.stiffness)
        return g if self.antiresonance is None else g * self.antiresonance.at(s)

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, D) of the one-mode device (module docstring): state [xm, vm], inputs [Ff, xu, vu]
        (the hand's intended position and velocity, where the spring and damper are anchored), output xm."""
        m, b, k = self.mass, self.damping, self.stiffness
        A = np.array([[0.0, 1.0], [-k / m, -b / m]])
        B = np.array([[0.0, 0.0, 0.0], [1.0 / m, k / m, b / m]])
        return A, B, np.array([[1.0, 0.0]]), np.zeros((1, 3))

    def resonances_hz(self) -> list[float]:
        """[resonance_hz] for a resonant model, [] for an overdamped or free one (as FullModel's)."""
        return [self.resonance_hz] if self.stiffness > 0 and self.damping_ratio < 1 else []

    @property
    def resonance_hz(self) -> float:
        """Undamped natural frequency sqrt(k/m)/(2 pi) of the mode [Hz] (0 for a free mass)."""
        return float(np.sqrt(max(self.stiffness, 0.0) / self.mass) / (2 * np.pi))

    @property
    def damping_ratio(self) -> float:
        if self.stiffness <= 0:
            return float("inf")
        return float(self.damping / (2 * np.sqrt(self.stiffness * self.mass)))


@dataclass(frozen=True)
class MeasurementChain:
    """What lies between the logged force command and the logged output, besides the device.

    A real rig adds to Gf(s) a delay (computation, communication, a sensor's filtering), a drive
    that does not turn the command into force at once, and a sensor that may measure velocity or
    acceleration, be AC-coupled, roll off, have its own gain, sign and latency. The log then measures

        H(s) = g e^{-s (tau + tau_s)} Gf(s) D(s) R(s) S(s) L(s) s^n,

    sampled with the command held over each period, n = 0, 1, 2 for a position, velocity or
    acceleration output. The factors, and where each belongs:

    the device's (the cancellation filter carries them: every force the loop commands meets them)
        tau = ``delay_s`` (a drive or loop latency; ``teleid export --without-delay`` says it is the
        sensor's instead), D(s) = 1/(1 + s/(2 pi p)) the drive's pole ``drive_pole_hz``, and
        R(s) = w_r^2/(s^2 + 2 zeta_r w_r s + w_r^2) a second-order roll-off ``drive_rolloff_hz``
        with damping ``drive_rolloff_damping`` (an amplifier's, or any roll-off near the mode that
        is not declared as the sensor's: the data cannot tell where a lag sits);
    the sensor's (never in the filter: the loop reads its own encoder)
        tau_s = ``sensor_latency_s``, g = ``polarity`` * ``sensor_gain`` (the wiring's sign and the
        logged units per SI unit), S(s) = s/(s + 2 pi h) or a 2nd-order Butterworth high-pass at h =
        ``highpass_hz`` (AC coupling), L(s) = 1/(1 + s/(2 pi l)) or a 2nd-order Butterworth
        low-pass at l = ``lowpass_hz`` (an anti-alias roll-off).
    """

    delay_s: float = 0.0
    drive_pole_hz: float | None = None
    drive_rolloff_hz: float | None = None
    drive_rolloff_damping: float | None = None
    sensor_latency_s: float = 0.0
    polarity: int = 1
    sensor_gain: float = 1.0
    highpass_hz: float | None = None
    highpass_order: int = 1
    lowpass_hz: float | None = None
    lowpass_order: int = 2

    def __post_init__(self) -> None:
        for name in ("delay_s", "sensor_latency_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ParameterError(f"{name} = {v!r} must be finite and >= 0")
        for name in ("drive_pole_hz", "drive_rolloff_hz", "drive_rolloff_damping", "highpass_hz", "lowpass_hz"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ParameterError(f"{name} = {v!r} must be positive (or None)")
        if (self.drive_rolloff_hz is None) != (self.drive_rolloff_damping is None):
            raise ParameterError("drive_rolloff_hz and drive_rolloff_damping come together (or neither)")
        if self.polarity not in (1, -1):
            raise ParameterError(f"polarity = {self.polarity!r} must be 1 or -1")
        if not (np.isfinite(self.sensor_gain) and self.sensor_gain > 0):
            raise ParameterError(f"sensor_gain = {self.sensor_gain!r} must be positive (the sign is the polarity)")
        if self.highpass_order not in (1, 2):
            raise ParameterError(f"highpass_order = {self.highpass_order!r} must be 1 or 2")
        if self.lowpass_order not in (1, 2):
            raise ParameterError(f"lowpass_order = {self.lowpass_order!r} must be 1 or 2")

    @property
    def measured_delay_s(self) -> float:
        """The delay the log sees: the device's and the sensor's latency together [s]."""
        return self.delay_s + self.sensor_latency_s

    @property
    def has_sensor_dynamics(self) -> bool:
        """The sensor has a high-pass or a low-pass (S(s) L(s) is not 1)."""
        return self.highpass_hz is not None or self.lowpass_hz is not None

    @property
    def has_drive_dynamics(self) -> bool:
        """The filter carries more than the bare model: a delay, a drive pole or a roll-off."""
        return self.delay_s > 0 or self.drive_pole_hz is not None or self.drive_rolloff_hz is not None

    def drive(self, *, include_delay: bool = True) -> MeasurementChain:
        """The device's factors alone, what the cancellation filter and the contact loop carry (the
        delay only with ``include_delay``)."""
        return MeasurementChain(delay_s=self.delay_s if include_delay else 0.0, drive_pole_hz=self.drive_pole_hz,
                                drive_rolloff_hz=self.drive_rolloff_hz,
                                drive_rolloff_damping=self.drive_rolloff_damping)

    def with_delay_as_sensor_latency(self) -> MeasurementChain:
        """The same log's chain with the device's delay declared the sensor's (``--without-delay``)."""
        return replace(self, delay_s=0.0, sensor_latency_s=self.measured_delay_s)

    def drive_tf(self) -> tuple[np.ndarray, np.ndarray]:
        """D(s) R(s) as (num, den) in descending powers of s (1 without a drive pole or roll-off)."""
        num, den = np.array([1.0]), np.array([1.0])
        if self.drive_pole_hz is not None:
            den = np.array([1.0 / (2 * np.pi * self.drive_pole_hz), 1.0])
        if self.drive_rolloff_hz is not None and self.drive_rolloff_damping is not None:
            w = 2 * np.pi * self.drive_rolloff_hz
            num = num * w * w
            den = np.convolve(den, [1.0, 2 * self.drive_rolloff_damping * w, w * w])
        return num, den

    def highpass_tf(self) -> tuple[np.ndarray, np.ndarray]:
        """S(s) as (num, den) in descending powers of s (1 for a DC-coupled sensor)."""
        if self.highpass_hz is None:
            return np.array([1.0]), np.array([1.0])
        w = 2 * np.pi * self.highpass_hz
        if self.highpass_order == 1:
            return np.array([1.0, 0.0]), np.array([1.0, w])
        return np.array([1.0, 0.0, 0.0]), np.array([1.0, np.sqrt(2.0) * w, w * w])

    def lowpass_tf(self) -> tuple[np.ndarray, np.ndarray]:
        """L(s) as (num, den) in descending powers of s: w/(s + w) or the Butterworth
        w^2/(s^2 + sqrt(2) w s + w^2), w = 2 pi l (1 without a low-pass)."""
        if self.lowpass_hz is None:
            return np.array([1.0]), np.array([1.0])
        w = 2 * np.pi * self.lowpass_hz
        if self.lowpass_order == 1:
            return np.array([w]), np.array([1.0, w])
        return np.array([w * w]), np.array([1.0, np.sqrt(2.0) * w, w * w])

    def apply(self, num, den, *, sensor: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(num, den) of the rational part G(s) D(s) R(s) [g S(s) L(s)] (the delays are kept separate;
        ``sensor=False``: the device's factors only, as the filter carries them)."""
        n, d = np.atleast_1d(np.asarray(num, float)), np.atleast_1d(np.asarray(den, float))
        parts = [self.drive_tf()] + ([self.highpass_tf(), self.lowpass_tf()] if sensor else [])
        for fn, fd in parts:  # np.convolve is np.polymul without its poly1d overhead
            n, d = np.convolve(n, fn), np.convolve(d, fd)
        if sensor:
            n = n * (self.polarity * self.sensor_gain)
        return n, d
