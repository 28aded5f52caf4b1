"""The bundled simulated testbed's parameters: a one-axis master held by a hand, a PD-servoed slave, a wall.

It stands in for the paper's pair of Impulse Engine joysticks (Sec. 5, Fig. 8). The parameter file
(``data/testbed.json``) is a contract: sections ``master``, ``user``, ``slave``, ``environment``,
``loop`` with the keys below, in SI units for a linear axis (kg, N/m, N s/m, m, N; an optional
``units`` section, :data:`TESTBED_UNITS`, says so, and a file whose ``units`` say otherwise is
refused: the simulator does not convert). The master is
simulated by :mod:`sysid.simulated_rig`, the closed loop by :mod:`sysid.teleoperation.simulate`.

Two optional sections put the master behind a measurement chain like a real rig's (absent: the
motor force is the command and the motor encoder is logged); ``teleid record`` then
plays on :func:`sysid.simulated_rig.simulate_rig`:

* ``drive``: ``pole_hz`` (the amplifier's or coil's electrical pole, force = gain p/(s + p)
  command; absent: none), ``gain`` (N of force per N of command, default 1), ``saturation`` (N:
  the drive clips the command at +-saturation; absent: only ``master.force_limit``).
* ``sensor``: ``output_kind`` (``"position"``, ``"velocity"`` or ``"acceleration"`` of the motor,
  default position), ``latency_s`` (pure delay of the measurement, s, 0-1, any fraction of a
  sample), ``gain`` (logged units per m, m/s or m/s^2, default 1; negative for a sensor or drive
  wired the other way round), ``highpass_hz`` and
  ``highpass_order`` (AC coupling: s/(s + h) for order 1, a 2nd-order Butterworth for 2),
  ``lowpass_hz`` and ``lowpass_order`` (Butterworth roll-off, order 1-8, default 2), ``noise``
  (white noise on the logged output, rms in its units), ``resolution`` (its quantisation step;
  absent: ``master.encoder_resolution`` for a position output, none otherwise).

Their keys are optional; an unknown key is refused (a misspelt ``latency_s`` would silently
simulate none), and ``null`` means absent.

A master with one mode (e.g. the testbed of a device identified by its reduced model alone,
:func:`sysid.teleoperation.device_testbed.testbed_from_model`) has a rigid transmission:
``master.transmission_stiffness`` and ``master.transmission_damping`` are ``null``, motor and handle
move as one mass, and the hand holds it through ``user.stiffness`` and ``user.damping``, so that
:meth:`Testbed.master_model` is the :class:`~sysid.models.ReducedModel` 1/(m s^2 + b s + k) with
m = ``motor_mass + handle_mass + user.mass``, b = ``user.damping``, k = ``user.stiffness``. Such a
master has no backlash or friction (they live in the transmission and at the motor of the two-mass
model): both must be 0.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from sysid.chain import Chain, Delay, DrivePole
from sysid.checks import OUTPUT_KINDS
from sysid.errors import InputError
from sysid.models import FullModel, ReducedModel

__all__ = [
    "BUNDLED_TESTBEDS",
    "DEFAULT_TESTBED",
    "MAX_LATENCY_S",
    "TESTBED_SCHEMA",
    "TESTBED_UNITS",
    "DriveParams",
    "EnvironmentParams",
    "LoopParams",
    "MasterParams",
    "SensorParams",
    "SlaveParams",
    "Testbed",
    "UserParams",
    "bundled_testbed",
    "sensor_from_dict",
    "testbed_from_dict",
]

TESTBED_SCHEMA = "teleid-testbed"

# The units of every testbed (and loop) file and of the simulator: a linear axis in SI units.
TESTBED_UNITS = {"position": "m", "force": "N", "mass": "kg", "stiffness": "N/m", "damping": "N s/m",
                 "frequency": "Hz", "time": "s"}

MAX_LATENCY_S = 1.0  # s; a measurement latency is milliseconds, a second is a mistake in the units


@dataclass(frozen=True)
class MasterParams:
    motor_mass: float  # kg, motor inertia reflected to the handle's axis
    handle_mass: float  # kg, handle and linkage
    transmission_stiffness: float | None  # N/m, cable drive; None: rigid (a master with one mode)
    transmission_damping: float | None  # N s/m; None with the stiffness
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
    comm_delay_samples: int = 0  # communication delay each way between master and slave, in servo periods


@dataclass(frozen=True)
class DriveParams:
    pole_hz: float | None = None  # Hz, amplifier / coil electrical pole
    gain: float = 1.0  # N of force per N of command
    saturation: float | None = None  # N of command, the drive's clip


@dataclass(frozen=True)
class SensorParams:
    output_kind: str = "position"  # what is logged: position, velocity or acceleration of the motor
    latency_s: float = 0.0  # s, pure delay of the measurement
    gain: float = 1.0  # logged units per m, m/s or m/s^2
    highpass_hz: float | None = None  # Hz, AC coupling
    highpass_order: int = 1  # 1: s/(s+h); 2: Butterworth
    lowpass_hz: float | None = None  # Hz, Butterworth roll-off
    lowpass_order: int = 2
    noise: float = 0.0  # rms of white noise on the logged output, in its units
    resolution: float | None = None  # quantisation step of the logged output; None: see the module docstring


@dataclass(frozen=True)
class Testbed:
    master: MasterParams
    user: UserParams
    slave: SlaveParams
    environment: EnvironmentParams
    loop: LoopParams
    name: str = "default"
    drive: DriveParams | None = None
    sensor: SensorParams | None = None

    @property
    def has_chain(self) -> bool:
        """True when a ``drive`` or ``sensor`` section puts the master behind a measurement chain."""
        return self.drive is not None or self.sensor is not None

    def command_limit(self) -> tuple[float, str]:
        """The largest command the drive passes unclipped [N], and the parameter that sets it."""
        limit, where = self.master.force_limit, "master.force_limit"
        if self.drive is not None and self.drive.saturation is not None and self.drive.saturation < limit:
            limit, where = self.drive.saturation, "drive.saturation"
        return limit, where

    def drive_chain(self) -> Chain:
        """The delay and drive pole on the master's motor-force path, as the internal loop sees them.

        ``sensor.latency_s`` and ``drive.pole_hz`` (absent: none). In the loop force command -> motor
        force -> master motion -> encoder, a sensor's latency and a drive's are the same delay in
        Gf, and a fitted delay cannot tell them apart (:func:`testbed_from_model
        <sysid.teleoperation.device_testbed.testbed_from_model>` writes it as ``sensor.latency_s``):
        the contact simulation and its prediction put it before the drive. The sensor's kind, gain,
        filters and noise are the identification's sensor, not the loop's encoder.
        """
        latency = 0.0 if self.sensor is None else self.sensor.latency_s
        pole = None if self.drive is None else self.drive.pole_hz
        return Chain(((Delay(latency),) if latency > 0 else ()) + ((DrivePole(pole),) if pole is not None else ()))

    @property
    def rigid(self) -> bool:
        """The master has one mode: a rigid transmission (module docstring)."""
        return self.master.transmission_stiffness is None

    def master_model(self) -> FullModel | ReducedModel:
        """The linear master-with-hand model the recorder simulates (the fit's ground truth).

        The hand's mass moves with the handle, so the model's handle mass is handle + hand; a rigid
        master is one mass held by the hand (module docstring).
        """
        m, u = self.master, self.user
        if m.transmission_stiffness is None or m.transmission_damping is None:
            return ReducedModel(mass=m.motor_mass + m.handle_mass + u.mass, damping=u.damping, stiffness=u.stiffness)
        return FullModel(
            motor_mass=m.motor_mass,
            handle_mass=m.handle_mass + u.mass,
            transmission_stiffness=m.transmission_stiffness,
            transmission_damping=m.transmission_damping,
            user_stiffness=u.stiffness,
            user_damping=u.damping,
        )

    def ideal(self) -> Testbed:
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
        sensor = None if self.sensor is None else replace(self.sensor, noise=0.0, resolution=0.0)
        return replace(self, master=master, user=user, slave=slave, sensor=sensor, name=self.name + "-ideal")

    def to_dict(self) -> dict:
        d: dict = {"schema": TESTBED_SCHEMA, "schema_version": 1, "name": self.name}
        for section in _SECTIONS:
            d[section] = asdict(getattr(self, section))
        if not self.loop.comm_delay_samples:  # optional: a loop without communication delay does not say so
            del d["loop"]["comm_delay_samples"]
        for section in _CHAIN_SECTIONS:
            params = getattr(self, section)
            if params is not None:
                d[section] = {k: v for k, v in asdict(params).items() if v is not None}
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
    # Slave and wall: the same kind of joystick pressed on a stiff force sensor, calibrated
    # so the standard contact loop goes unstable at lambda ~5.6 just above the structural mode
    # (74 Hz); see data/README.md and sysid/teleoperation/criterion.py for the reasoning.
    slave=SlaveParams(mass=0.12, kp=150.0, kd=0.1, force_sensor_noise=0.005, encoder_resolution=1e-6),
    environment=EnvironmentParams(stiffness=30000.0, damping=20.0, position=0.01),
    loop=LoopParams(rate_hz=5000.0, delay_samples=1),
)


# The bundled testbeds by name (``--testbed NAME``, ``--loop NAME`` from any directory); each is the
# file of the same name in data/ (``default``: testbed.json, else testbed-NAME.json), which a test
# checks against these values.
BUNDLED_TESTBEDS: dict[str, Testbed] = {
    "default": DEFAULT_TESTBED,
    "backlash": replace(DEFAULT_TESTBED, name="backlash",
                        master=replace(DEFAULT_TESTBED.master, backlash=1e-5, coulomb_friction=0.05)),
    "realistic": replace(
        DEFAULT_TESTBED, name="realistic",
        drive=DriveParams(pole_hz=400.0, gain=1.0, saturation=5.0),
        sensor=SensorParams(output_kind="velocity", latency_s=0.0012, gain=1.0, highpass_hz=0.5, highpass_order=1,
                            noise=0.0002),
    ),
}


def bundled_testbed(name: str) -> Testbed:
    """The bundled testbed called ``name`` (:data:`BUNDLED_TESTBEDS`).

    Raises
    ------
    InputError
        An unknown name; the message lists the known ones.
    """
    if name not in BUNDLED_TESTBEDS:
        raise InputError(f"{name!r} is not a bundled testbed ({', '.join(BUNDLED_TESTBEDS)}) nor an existing file")
    return BUNDLED_TESTBEDS[name]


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


_RIGID_NULLS = ("transmission_stiffness", "transmission_damping")  # null together: a rigid master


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
    _check_units(d.get("units"), source)
    if d.get("n_axes", 1) != 1:
        raise InputError(f"{source}: is an N-axis testbed (n_axes = {d['n_axes']!r}); this takes a one-axis testbed "
                         "(the N-axis one is read by sysid.io.coupled_testbed_file)")
    sections = {}
    for section, cls in _SECTIONS.items():
        raw = d.get(section)
        if not isinstance(raw, dict):
            raise InputError(f"{source}: missing section {section!r}")
        values: dict[str, float | int] = {}
        for f in fields(cls):
            key = f.name
            if key not in raw:
                if f.default is not MISSING:  # optional, has a default
                    continue
                raise InputError(f"{source}: missing parameter {section}.{key}")
            v = raw[key]
            if v is None and section == "master" and key in _RIGID_NULLS:
                continue  # checked with the section, below
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InputError(f"{source}: {section}.{key} = {v!r} is not a number")
            if not math.isfinite(v):
                raise InputError(f"{source}: {section}.{key} = {v!r} is not finite")
            if (section, key) not in _SIGNED:
                rigid = section == "master" and raw.get("transmission_stiffness", 0) is None
                if key in _POSITIVE[section] and v <= 0 and not (rigid and key == "handle_mass"):
                    raise InputError(f"{source}: {section}.{key} = {v!r} must be positive")
                if v < 0:
                    raise InputError(f"{source}: {section}.{key} = {v!r} must not be negative")
            if section == "loop" and key in ("delay_samples", "comm_delay_samples"):
                if v != int(v) or v > 1000:
                    raise InputError(
                        f"{source}: loop.{key} = {v!r} must be a whole number of samples (0-1000)"
                    )
                values[key] = int(v)
            else:
                values[key] = float(v)
        if section == "master":
            _check_rigid(raw, values, source)
        sections[section] = cls(**values)
    if sections["loop"].rate_hz > 1e6:
        raise InputError(f"{source}: loop.rate_hz = {sections['loop'].rate_hz} exceeds 1 MHz")
    name = d.get("name", Path(source).stem)
    return Testbed(**sections, name=str(name)[:200], drive=_drive_from_dict(d.get("drive"), source),
                   sensor=_sensor_from_dict(d.get("sensor"), source))


def _check_units(units, source: str) -> None:
    """A testbed's optional ``units`` section: each unit it names must be :data:`TESTBED_UNITS`'s."""
    if units is None:
        return
    if not isinstance(units, dict):
        raise InputError(f"{source}: units must be an object ({', '.join(TESTBED_UNITS)})")
    for key, value in units.items():
        want = TESTBED_UNITS.get(key)
        if want is not None and value != want:
            raise InputError(f"{source}: units.{key}: the {key} is in {str(value):.40}, but a testbed is in {want} (SI "
                             "units of a linear axis); convert the file (teleid testbed --force-constant does for "
                             "a fitted model)")


def _check_rigid(raw: dict, values: dict, source: str) -> None:
    """A rigid master (module docstring): both transmission keys null, no backlash, no friction."""
    nulls = [key for key in _RIGID_NULLS if raw.get(key, 0) is None]
    if not nulls:
        return
    if len(nulls) != len(_RIGID_NULLS):
        raise InputError(f"{source}: master.{nulls[0]} is null but not the other of "
                         f"{' and '.join('master.' + k for k in _RIGID_NULLS)}: both null is a rigid master")
    for key in ("backlash", "coulomb_friction"):
        if values.get(key, 0.0) != 0.0:
            raise InputError(f"{source}: master.{key} = {values[key]!r}: a rigid master (transmission null) has "
                             "no backlash or friction; set it to 0")
    values.update({key: None for key in _RIGID_NULLS})


_CHAIN_SECTIONS = {"drive": DriveParams, "sensor": SensorParams}

def _chain_values(raw, section: str, source: str) -> dict[str, Any] | None:
    """The section's keys checked for type (numbers finite, optional ones may be null), or None."""
    if raw is None:
        return None
    cls = _CHAIN_SECTIONS[section]
    if not isinstance(raw, dict):
        raise InputError(f"{source}: section {section!r} must be a JSON object")
    known = [f.name for f in fields(cls)]
    for key in raw:
        if key not in known:
            raise InputError(f"{source}: {section}.{key} is not a parameter of {section} ({', '.join(known)})")
    values: dict[str, Any] = {}
    for key, v in raw.items():
        if v is None:
            continue
        if key == "output_kind":
            if v not in OUTPUT_KINDS:
                raise InputError(f"{source}: {section}.{key} = {v!r} is not one of {', '.join(OUTPUT_KINDS)}")
            values[key] = v
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InputError(f"{source}: {section}.{key} = {v!r} is not a number")
        if not math.isfinite(v):
            raise InputError(f"{source}: {section}.{key} = {v!r} is not finite")
        values[key] = v
    return values


def _chain_check(values: dict, section: str, source: str, *, positive=(), non_negative=()) -> None:
    for key in positive:
        if key in values and values[key] <= 0:
            raise InputError(f"{source}: {section}.{key} = {values[key]!r} must be positive")
    for key in non_negative:
        if key in values and values[key] < 0:
            raise InputError(f"{source}: {section}.{key} = {values[key]!r} must not be negative")


def _drive_from_dict(raw, source: str) -> DriveParams | None:
    values = _chain_values(raw, "drive", source)
    if values is None:
        return None
    _chain_check(values, "drive", source, positive=("pole_hz", "gain", "saturation"))
    return DriveParams(**{k: float(v) for k, v in values.items()})


def sensor_from_dict(raw, source: str) -> SensorParams | None:
    """A ``sensor`` section (the module docstring's keys), checked; None for null."""
    return _sensor_from_dict(raw, source)


def _sensor_from_dict(raw, source: str) -> SensorParams | None:
    values = _chain_values(raw, "sensor", source)
    if values is None:
        return None
    _chain_check(values, "sensor", source, positive=("highpass_hz", "lowpass_hz"),
                 non_negative=("latency_s", "noise", "resolution"))
    if values.get("gain") == 0:  # negative: the sensor (or the drive) is wired the other way round
        raise InputError(f"{source}: sensor.gain = 0 must not be zero")
    if values.get("latency_s", 0.0) > MAX_LATENCY_S:
        raise InputError(f"{source}: sensor.latency_s = {values['latency_s']!r} exceeds {MAX_LATENCY_S:g} s")
    for key, allowed in (("highpass_order", (1, 2)), ("lowpass_order", range(1, 9))):
        if key in values:
            if values[key] != int(values[key]) or int(values[key]) not in allowed:
                raise InputError(f"{source}: sensor.{key} = {values[key]!r} must be one of "
                                 f"{', '.join(str(v) for v in allowed)}")
            values[key] = int(values[key])
    if "highpass_hz" in values and "lowpass_hz" in values and values["highpass_hz"] >= values["lowpass_hz"]:
        raise InputError(f"{source}: sensor.highpass_hz = {values['highpass_hz']!r} must be below "
                         f"sensor.lowpass_hz = {values['lowpass_hz']!r}")
    typed: dict[str, Any] = {k: v if k in ("output_kind", "highpass_order", "lowpass_order") else float(v)
                             for k, v in values.items()}
    return SensorParams(**typed)

