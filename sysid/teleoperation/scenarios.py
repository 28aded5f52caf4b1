"""The user's intended path in a closed-loop run: a strike on the wall, or free-space tracking."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.errors import ParameterError

__all__ = ["DEFAULT_CONTACT", "DEFAULT_TRACKING", "ContactScenario", "TrackingScenario"]


@dataclass(frozen=True)
class ContactScenario:
    """Approach, strike, press and hold (slave coordinates; the master path is this / mu)."""

    start_gap_m: float = 0.002
    approach_speed_m_s: float = 0.03
    press_depth_m: float = 0.02
    ramp_s: float = 0.02
    duration_s: float = 2.0

    def check(self, *, for_criterion: bool = True) -> None:
        """Refuse non-positive values; with ``for_criterion``, a run too short for the criterion."""
        for name in ("start_gap_m", "approach_speed_m_s", "press_depth_m", "ramp_s", "duration_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ParameterError(f"scenario {name}={v!r} must be positive")
        if for_criterion and not self.long_enough:
            from sysid.teleoperation.criterion import CRITERION_SPAN_S

            raise ParameterError(
                f"scenario duration_s={self.duration_s} s is too short: the hold starts at "
                f"{self.hold_start_s:.3f} s and the criterion needs {CRITERION_SPAN_S} s more"
            )

    @property
    def long_enough(self) -> bool:
        """Whether the run leaves the criterion (:mod:`sysid.teleoperation.gain_sweep`) its window after the
        hold starts."""
        from sysid.teleoperation.criterion import CRITERION_SPAN_S

        return self.hold_start_s + CRITERION_SPAN_S <= self.duration_s

    @property
    def distance_m(self) -> float:
        return self.start_gap_m + self.press_depth_m

    @property
    def hold_start_s(self) -> float:
        """When the hand's anchor stops (the ramps cover v*ramp/2 each, the cruise the rest)."""
        v, r = self.approach_speed_m_s, self.ramp_s
        cruise = max(self.distance_m - v * r, 0.0) / v
        return 2 * r + cruise

    def path(self, t_s: np.ndarray, wall_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Anchor position and velocity (slave coordinates) at the times ``t_s``."""
        v, r = self.approach_speed_m_s, self.ramp_s
        D = self.distance_m
        if D < v * r:  # too short to reach full speed: scale the speed down
            v = D / r
        t_cruise = max(D - v * r, 0.0) / v
        t1, t2, t3 = r, r + t_cruise, 2 * r + t_cruise
        t = np.asarray(t_s, dtype=float)
        vel = np.where(
            t < t1,
            0.5 * v * (1 - np.cos(np.pi * np.clip(t, 0, None) / r)),
            np.where(t < t2, v, np.where(t < t3, 0.5 * v * (1 + np.cos(np.pi * (t - t2) / r)), 0.0)),
        )
        # Closed-form integral of the velocity profile.
        tc = np.clip(t, 0, t1)
        pos = 0.5 * v * (tc - r / np.pi * np.sin(np.pi * tc / r))
        pos = pos + v * np.clip(t - t1, 0, t_cruise)
        td = np.clip(t - t2, 0, r)
        pos = pos + 0.5 * v * (td + r / np.pi * np.sin(np.pi * td / r))
        return wall_m - self.start_gap_m + pos, vel


@dataclass(frozen=True)
class TrackingScenario:
    """Free-space sinusoid of the hand's anchor (the wall is out of reach) for transparency."""

    frequency_hz: float = 2.0
    amplitude_m: float = 0.005
    duration_s: float = 2.0

    def check(self, *, for_criterion: bool = False) -> None:
        for name in ("frequency_hz", "amplitude_m", "duration_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ParameterError(f"scenario {name}={v!r} must be positive")

    def path(self, t_s, wall_m) -> tuple[np.ndarray, np.ndarray]:
        """Anchor position and velocity (slave coordinates) at the times ``t_s``."""
        w = 2 * np.pi * self.frequency_hz
        t = np.asarray(t_s, dtype=float)
        # Start from rest: the amplitude ramps in over the first period (raised cosine).
        T0 = 1.0 / self.frequency_hz
        env = np.where(t < T0, 0.5 * (1 - np.cos(np.pi * np.clip(t, 0, None) / T0)), 1.0)
        denv = np.where(t < T0, 0.5 * np.pi / T0 * np.sin(np.pi * np.clip(t, 0, None) / T0), 0.0)
        base = wall_m - 0.05  # 5 cm away from the wall
        x = base + self.amplitude_m * env * np.sin(w * t)
        v = self.amplitude_m * (denv * np.sin(w * t) + env * w * np.cos(w * t))
        return x, v



DEFAULT_CONTACT = ContactScenario()


DEFAULT_TRACKING = TrackingScenario()
