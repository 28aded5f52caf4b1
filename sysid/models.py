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

from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["FULL_PARAMETER_NAMES", "REDUCED_PARAMETER_NAMES", "FullModel", "Mode", "ReducedModel"]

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
class ReducedModel:
    """Paper Eq. 7: Ghat_f(s) = 1/(m s^2 + b s + k); kg, N s/m, N/m.

    What the cancellation model carries besides (an antiresonance below the mode, a delay, a drive
    pole) is its chain's (:class:`sysid.chain.Chain`); this is the mode itself.
    """

    mass: float
    damping: float
    stiffness: float

    @classmethod
    def from_resonance(cls, mass, resonance_hz, damping_ratio) -> ReducedModel:
        """The model of mass m resonating at f_r with damping ratio zeta: k = m (2 pi f_r)^2,
        b = 2 zeta sqrt(k m) (the fits' parameters, positive by construction in log form)."""
        k = mass * (2 * np.pi * resonance_hz) ** 2
        return cls(float(mass), float(2 * damping_ratio * np.sqrt(k * mass)), float(k))

    def parameters(self) -> dict[str, float]:
        return {"mass": float(self.mass), "damping": float(self.damping), "stiffness": float(self.stiffness)}

    def tf(self) -> tuple[np.ndarray, np.ndarray]:
        """Numerator and denominator of Ghat(s) in descending powers of s."""
        return np.array([1.0]), np.array([self.mass, self.damping, self.stiffness], dtype=float)

    def response(self, f_hz) -> np.ndarray:
        """Complex Ghat(j 2 pi f) [m/N]."""
        return self.at(2j * np.pi * np.asarray(f_hz, dtype=float))

    def at(self, s) -> np.ndarray:
        """Ghat(s) at complex s, e.g. a Tustin filter's warped frequencies (:func:`sysid.sampled.tustin_s`)."""
        return 1.0 / ((self.mass * s + self.damping) * s + self.stiffness)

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
