"""``SENSOR.json``, what ``teleid fit --sensor`` reads: the identification sensor the user knows.

A JSON object with the keys of a testbed's ``sensor`` section (:mod:`sysid.testbed`), all optional:
``output_kind`` (position, velocity or acceleration), ``gain`` (logged units per m, m/s or m/s^2;
negative for a sensor or drive wired the other way round), ``highpass_hz`` and ``highpass_order``
(AC coupling, order 1 or 2), ``lowpass_hz`` and ``lowpass_order`` (a Butterworth roll-off, order 1
or 2 here), ``latency_s`` (the sensor's own delay, never the filter's); ``noise`` and
``resolution`` describe a simulated sensor and are not used by a fit. What is declared is held
fixed, not fitted, and stays out of the cancellation filter; a key given as null declares that
the sensor has no such factor (``"highpass_hz": null``: DC-coupled; ``"lowpass_hz": null``: a
drive pole or roll-off the fit finds is the device's); a declared ``gain`` also declares the
polarity (its sign), and puts the model's parameters in SI units.

Example: an accelerometer logged in g, AC-coupled at 20 Hz, with a 300 Hz anti-alias filter and
2 ms of latency: ``{"output_kind": "acceleration", "gain": 0.10194, "highpass_hz": 20,
"highpass_order": 2, "lowpass_hz": 300, "lowpass_order": 2, "latency_s": 0.002}``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sysid.chain import Chain, Factor, Gain, SensorHighpass, SensorLatency, SensorLowpass
from sysid.errors import InputError
from sysid.io.atomic import read_json

__all__ = ["MAX_SENSOR_BYTES", "SETTLING_KEYS", "DeclaredSensor", "load_sensor", "sensor_from_dict"]

MAX_SENSOR_BYTES = 64 * 1024


# the keys that settle a factor's role (sysid.chain.Factor.SETTLED_BY): given, with a value or null
SETTLING_KEYS = ("highpass_hz", "lowpass_hz", "latency_s")


@dataclass(frozen=True)
class DeclaredSensor:
    """A declared sensor.

    Attributes
    ----------
    chain : Chain
        The sensor's factors, declared (gain as a magnitude, latency, high-pass, low-pass).
    polarity : {1, -1} or None
        The sign of a declared gain; None when no gain was declared (then read from the data).
    output_kind : str or None
        Declared output kind, None when not given.
    raw : dict
        The object as read (MODEL.json ``sensor``).
    """

    chain: Chain
    polarity: int | None
    output_kind: str | None
    raw: dict

    @property
    def settled(self) -> frozenset:
        """The SETTLING_KEYS the file gives, with a value or null (none there)."""
        return frozenset(key for key in SETTLING_KEYS if key in self.raw)


def load_sensor(path: Path | str) -> DeclaredSensor:
    """Read and check a SENSOR.json file (module docstring); InputError naming the file and key."""
    return sensor_from_dict(read_json(path, what="sensor", max_bytes=MAX_SENSOR_BYTES), source=str(path))


def sensor_from_dict(d, *, source: str = "sensor") -> DeclaredSensor:
    """A parsed SENSOR.json object, checked as a testbed's ``sensor`` section is."""
    from sysid.testbed import sensor_from_dict as section

    if not isinstance(d, dict):
        raise InputError(f"{source}: expected a JSON object with a sensor's keys, got {type(d).__name__}")
    params = section(d, source)
    assert params is not None
    if params.lowpass_hz is not None and params.lowpass_order not in (1, 2):
        raise InputError(f"{source}: lowpass_order = {params.lowpass_order} is not fitted through (1 or 2 only)")
    gain = d.get("gain")
    factors: list[Factor] = [Gain(abs(params.gain), declared=True)] if abs(params.gain) != 1.0 else []
    if params.latency_s > 0:
        factors.append(SensorLatency(params.latency_s, declared=True))
    if params.highpass_hz is not None:
        factors.append(SensorHighpass(params.highpass_hz, params.highpass_order, declared=True))
    if params.lowpass_hz is not None:
        factors.append(SensorLowpass(params.lowpass_hz, params.lowpass_order, declared=True))
    chain = Chain(tuple(factors))
    return DeclaredSensor(chain=chain, polarity=None if gain is None else (1 if gain > 0 else -1),
                          output_kind=d.get("output_kind"), raw=dict(d))
