"""The simulated rigs the recorder plays an excitation on (``teleid record``).

Three simulators, the one-axis ones sharing one exact modal recursion:

* :func:`simulate_master`, the bundled master held by a hand, logging its motor encoder (the
  testbed's ``master`` and ``user`` sections);
* :func:`simulate_axes_master`, an N-axis master (:class:`~sysid.coupled_testbed.CoupledTestbed`)
  held by a hand per axis, logging its N motor encoders, on the sampled system
  :func:`axes_master_system` the N-axis contact loop runs too;
* :func:`simulate_rig`, the same plant (or any :class:`~sysid.models.FullModel` or single mode)
  seen through a measurement chain like a real rig's: a drive with an amplifier pole, saturation,
  a velocity or acceleration sensor with AC coupling and roll-off, latency, noise. A
  :class:`Rig` describes it; :func:`rig_from_testbed` derives one from a testbed that declares a
  ``drive`` or ``sensor`` section; :func:`rig_response` is its exact sampled frequency response
  (what an ideal ETFE converges to); :func:`random_rig` draws random rigs with a protocol for
  property tests (:func:`random_accelerometer_rig`, :func:`random_actuator_rig`: like two real
  rigs' logs), :func:`with_unmodelled_dynamics` adds what a model leaves out (a second mode above
  the band, a hardening spring).

Examples
--------
A random rig for a property test: its protocol, the logged outputs, the truth to compare with.

>>> from sysid.simulated_rig import random_rig
>>> case = random_rig(3)
>>> case.excitation, case.rig.output_kind, case.fs_hz
('binary', 'velocity', 40000.0)
>>> y = case.run()
>>> y.shape == case.command_n.shape
True
>>> round(case.truth.resonance_hz, 1), round(case.truth.latency_s * 1e3, 3)
(37.5, 0.275)
"""

from sysid.simulated_rig._axes import axes_master_system, simulate_axes_master
from sysid.simulated_rig._chain import Rig, RigTruth, rig_from_testbed, rig_response, rig_truth, simulate_rig
from sysid.simulated_rig._master import drift_signal, simulate_master
from sysid.simulated_rig._random import (
    EXCITATION_KINDS,
    RigCase,
    random_accelerometer_rig,
    random_actuator_rig,
    random_rig,
    second_mode,
    with_unmodelled_dynamics,
)

__all__ = [
    "EXCITATION_KINDS",
    "Rig",
    "RigCase",
    "RigTruth",
    "axes_master_system",
    "drift_signal",
    "random_accelerometer_rig",
    "random_actuator_rig",
    "random_rig",
    "rig_from_testbed",
    "rig_response",
    "rig_truth",
    "second_mode",
    "simulate_axes_master",
    "simulate_master",
    "simulate_rig",
    "with_unmodelled_dynamics",
]
