"""The bundled simulated testbed's parameters: a one-axis master held by a hand, a PD-servoed slave, a wall.

It stands in for the paper's pair of Impulse Engine joysticks (Sec. 5, Fig. 8). The parameter file
(``data/testbed.json``) is a contract: sections ``master``, ``user``, ``slave``, ``environment``,
``loop`` with the keys below, in SI units for a linear axis (kg, N/m, N s/m, m, N). The master is
simulated by :mod:`sysid.simulated_rig`, the closed loop by :mod:`sysid.teleoperation.simulate`.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, asdict, dataclass, fields, replace
from pathlib import Path

from sysid.errors import InputError
from sysid.models import FullModel

TESTBED_SCHEMA = "teleid-testbed"


@dataclass(frozen=True)
class MasterParams:
    motor_mass: float  # kg, motor inertia reflected to the handle's axis
    handle_mass: float  # kg, handle and linkage
    transmission_stiffness: float  # N/m, cable drive
    transmission_damping: float  # N s/m
    encoder_resolution: float  # m per count of the motor encoder
    actuator_noise: float  # N rms, white, added to the motor force
    coulomb_friction: float  # N, at the motor
    backlash: float  # m, total dead band of the transmission
    force_resolution: float  # N per DAC step
    force_limit: float = 20.0  # N, the motor's saturation


@dataclass(frozen=True)
class UserParams:
    stiffness: float  # N/m, hand to ground
    damping: float  # N s/m
    drift: float  # m rms of slow voluntary motion below 1 Hz
    mass: float = 0.0  # kg of the hand, moving with the handle


@dataclass(frozen=True)
class SlaveParams:
    mass: float  # kg
    kp: float  # N/m, PD position servo
    kd: float  # N s/m
    force_sensor_noise: float  # N rms
    encoder_resolution: float = 1e-6  # m per count


@dataclass(frozen=True)
class EnvironmentParams:
    stiffness: float  # N/m, the wall (unilateral: pushes only when penetrated)
    damping: float  # N s/m
    position: float  # m, where the wall's surface is


@dataclass(frozen=True)
class LoopParams:
    rate_hz: float  # servo rate
    delay_samples: int  # computation delay, in servo periods


@dataclass(frozen=True)
class Testbed:
    master: MasterParams
    user: UserParams
    slave: SlaveParams
    environment: EnvironmentParams
    loop: LoopParams
    name: str = "default"

    def master_model(self) -> FullModel:
        """The linear master-with-hand model the recorder simulates (the fit's ground truth).

        The hand's mass moves with the handle, so the model's handle mass is handle + hand.
        """
        m, u = self.master, self.user
        return FullModel(
            motor_mass=m.motor_mass,
            handle_mass=m.handle_mass + u.mass,
            transmission_stiffness=m.transmission_stiffness,
            transmission_damping=m.transmission_damping,
            user_stiffness=u.stiffness,
            user_damping=u.damping,
        )

    def ideal(self) -> "Testbed":
        """The same testbed with every non-ideality of the master and the sensors switched off."""
        master = replace(
            self.master,
            encoder_resolution=0.0,
            actuator_noise=0.0,
            coulomb_friction=0.0,
            backlash=0.0,
            force_resolution=0.0,
        )
        user = replace(self.user, drift=0.0)
        slave = replace(self.slave, force_sensor_noise=0.0, encoder_resolution=0.0)
        return replace(self, master=master, user=user, slave=slave, name=self.name + "-ideal")

    def to_dict(self) -> dict:
        d = {"schema": TESTBED_SCHEMA, "schema_version": 1, "name": self.name}
        for section in _SECTIONS:
            d[section] = asdict(getattr(self, section))
        return d


# Defaults: see data/README.md for how they were chosen. The hand mode is near 3 Hz and the
# structural mode near 72 Hz, as on the paper's joystick (Sec. 5: 3 Hz and 70 Hz).
DEFAULT_TESTBED = Testbed(
    master=MasterParams(
        motor_mass=0.12,
        handle_mass=0.08,
        transmission_stiffness=18000.0,
        transmission_damping=2.0,
        encoder_resolution=1e-6,
        actuator_noise=0.003,
        coulomb_friction=0.0,
        backlash=0.0,
        force_resolution=0.005,
        force_limit=20.0,
    ),
    user=UserParams(stiffness=160.0, damping=6.0, drift=5e-5, mass=0.25),
    # Slave and wall (issue 5): the same kind of joystick pressed on a stiff force sensor, calibrated
    # so the standard contact loop goes unstable at lambda ~5.6 just above the structural mode
    # (74 Hz); see data/README.md and sysid/teleoperation/criterion.py for the reasoning.
    slave=SlaveParams(mass=0.12, kp=150.0, kd=0.1, force_sensor_noise=0.005, encoder_resolution=1e-6),
    environment=EnvironmentParams(stiffness=30000.0, damping=20.0, position=0.01),
    loop=LoopParams(rate_hz=5000.0, delay_samples=1),
)


_SECTIONS = {
    "master": MasterParams,
    "user": UserParams,
    "slave": SlaveParams,
    "environment": EnvironmentParams,
    "loop": LoopParams,
}


# Parameters that must be strictly positive; every other numeric one must be >= 0 (the wall's
# position may have either sign).
_POSITIVE = {
    "master": {"motor_mass", "handle_mass", "transmission_stiffness", "force_limit"},
    "user": {"stiffness", "damping"},
    "slave": {"mass", "kp"},
    "environment": {"stiffness"},
    "loop": {"rate_hz"},
}


_SIGNED = {("environment", "position")}


def testbed_from_dict(d: dict, *, source: str = "testbed") -> Testbed:
    """Build a validated :class:`Testbed` from a parsed JSON object.

    Raises :class:`InputError` naming the section and key for a missing, non-numeric, non-finite
    or out-of-range value. Keys not in the contract are ignored (files may carry notes).
    """
    if not isinstance(d, dict):
        raise InputError(f"{source}: expected a JSON object at the top level")
    schema = d.get("schema", TESTBED_SCHEMA)
    if schema != TESTBED_SCHEMA:
        raise InputError(f"{source}: schema is {schema!r}, expected {TESTBED_SCHEMA!r}")
    sections = {}
    for section, cls in _SECTIONS.items():
        raw = d.get(section)
        if not isinstance(raw, dict):
            raise InputError(f"{source}: missing section {section!r}")
        values = {}
        for f in fields(cls):
            key = f.name
            if key not in raw:
                if f.default is not MISSING:  # optional, has a default
                    continue
                raise InputError(f"{source}: missing parameter {section}.{key}")
            v = raw[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InputError(f"{source}: {section}.{key} = {v!r} is not a number")
            if not math.isfinite(v):
                raise InputError(f"{source}: {section}.{key} = {v!r} is not finite")
            if (section, key) not in _SIGNED:
                if key in _POSITIVE[section] and v <= 0:
                    raise InputError(f"{source}: {section}.{key} = {v!r} must be positive")
                if v < 0:
                    raise InputError(f"{source}: {section}.{key} = {v!r} must not be negative")
            if section == "loop" and key == "delay_samples":
                if v != int(v) or v > 1000:
                    raise InputError(
                        f"{source}: loop.delay_samples = {v!r} must be a whole number of samples (0-1000)"
                    )
                values[key] = int(v)
            else:
                values[key] = float(v)
        sections[section] = cls(**values)
    if sections["loop"].rate_hz > 1e6:
        raise InputError(f"{source}: loop.rate_hz = {sections['loop'].rate_hz} exceeds 1 MHz")
    name = d.get("name", Path(source).stem)
    return Testbed(**sections, name=str(name)[:200])

