"""A simulated testbed of the user's own device, from its fitted model, and the checks a simulation warns with.

``teleid testbed MODEL.json --loop LOOP.json`` writes a testbed whose master and hand are the fitted
full model (paper Fig. 7a) and whose slave, wall, rate and delay are the loop file's, so that
``teleid run-controller --testbed`` simulates the identified device with the user's own slave and
wall instead of the bundled 72 Hz master.

The masses line up key by key. The fitted ``handle_mass`` is the handle *and the hand* moving with it
(the fit cannot tell them apart); the testbed's ``master.handle_mass`` excludes the hand's
``user.mass``, and :meth:`sysid.testbed.Testbed.master_model` adds them back. The testbed of a fitted
device therefore has

==================================  ====================================================
MODEL.json ``full.parameters``       TESTBED.json
==================================  ====================================================
``motor_mass``                       ``master.motor_mass``
``handle_mass`` (handle + hand)      ``master.handle_mass``, with ``user.mass`` = 0
``transmission_stiffness``           ``master.transmission_stiffness``
``transmission_damping``             ``master.transmission_damping``
``user_stiffness``                   ``user.stiffness``
``user_damping``                     ``user.damping``
``delay_s`` (fitted)                 ``sensor.latency_s``
``drive_pole_hz`` (fitted)           ``drive.pole_hz``
==================================  ====================================================

so ``testbed.master_model()`` is the fitted model exactly. What a fit does not see (encoder step,
DAC step, actuator noise, force limit, the hand's drift) is the loop file's (default: the bundled
testbed's); friction and backlash are zero (the fitted model is linear).

A device identified by its reduced model alone (MODEL.json ``"full": null``: the two-mass
structure was not supported by its data) is simulated as that model, one mass behind its fitted
drive chain: a rigid master (:mod:`sysid.testbed`) with

==================================  ====================================================
MODEL.json ``reduced.parameters``    TESTBED.json
==================================  ====================================================
``mass``                             ``master.motor_mass``, with ``master.handle_mass`` = 0
(none)                               ``master.transmission_stiffness``, ``_damping`` = null
``stiffness``, ``damping``           ``user.stiffness``, ``user.damping``, ``user.mass`` = 0
``delay_s``, ``drive_pole_hz``       ``sensor.latency_s``, ``drive.pole_hz``
==================================  ====================================================

so that ``testbed.master_model()`` is the reduced model 1/(m s^2 + b s + k) exactly: the hand's
intended path moves the mass through that spring and damper, and the force command sees the one
mode the cancellation filter models.
"""

from __future__ import annotations

from dataclasses import replace

from sysid.chain import Chain, DrivePole
from sysid.models import FullModel, ReducedModel
from sysid.testbed import DriveParams, SensorParams, Testbed

__all__ = ["FILTER_RESONANCE_TOLERANCE", "filter_device_mismatch", "simulation_notes",
           "testbed_from_model"]

# A cancellation model whose resonance is this far from the testbed's structural mode (relative) was
# not identified on it: a loop tuning moves it by a few per cent (data/paper-testbed.h5: 71 Hz for a
# 72 Hz mode). Its mass is no test: the fit's is the mode's modal mass, the tuning's can be half of it.
FILTER_RESONANCE_TOLERANCE = 0.15


def testbed_from_model(full: FullModel | ReducedModel, loop: Testbed, *, chain: Chain | None = None,
                       name: str = "fitted") -> Testbed:
    """The testbed whose master and hand are ``full`` and whose slave, wall and loop are ``loop``'s.

    Parameters
    ----------
    full : FullModel or ReducedModel
        The fitted full model (MODEL.json ``full``), or the reduced model of a device without one
        (the master with one mode of the module docstring).
    loop : Testbed
        Gives ``slave``, ``environment``, ``loop`` and the unfitted master properties (encoder, DAC,
        actuator noise, force limit, the hand's drift); e.g. :func:`sysid.io.testbed_file.load_loop`'s.
    chain : Chain, optional
        The fitted delay and drive pole, written as ``sensor.latency_s`` and ``drive.pole_hz``
        (played by ``teleid record``, and on the master's motor-force path of the contact
        simulation and its prediction: :meth:`sysid.testbed.Testbed.drive_chain`).
    name : str

    Returns
    -------
    Testbed
        ``master_model() == full`` (module docstring's mapping).

    Examples
    --------
    >>> from sysid.teleoperation.device_testbed import testbed_from_model
    >>> from sysid.testbed import DEFAULT_TESTBED
    >>> fitted = DEFAULT_TESTBED.master_model()
    >>> tb = testbed_from_model(fitted, DEFAULT_TESTBED)
    >>> tb.master_model() == fitted, tb.master.handle_mass, tb.user.mass
    (True, 0.33, 0.0)
    >>> from sysid.models import ReducedModel
    >>> one = testbed_from_model(ReducedModel(0.16, 4.5, 33000.0), DEFAULT_TESTBED)
    >>> one.master_model(), one.rigid
    (ReducedModel(mass=0.16, damping=4.5, stiffness=33000.0), True)
    """
    if isinstance(full, ReducedModel):
        master = replace(loop.master, motor_mass=full.mass, handle_mass=0.0, transmission_stiffness=None,
                         transmission_damping=None, coulomb_friction=0.0, backlash=0.0)
        user = replace(loop.user, stiffness=full.stiffness, damping=full.damping, mass=0.0)
    else:
        p = full.parameters()
        master = replace(loop.master, motor_mass=p["motor_mass"], handle_mass=p["handle_mass"],
                         transmission_stiffness=p["transmission_stiffness"],
                         transmission_damping=p["transmission_damping"], coulomb_friction=0.0, backlash=0.0)
        user = replace(loop.user, stiffness=p["user_stiffness"], damping=p["user_damping"], mass=0.0)
    chain = chain or Chain()
    pole = chain.get(DrivePole)
    drive = None if pole is None else DriveParams(pole_hz=float(pole.values()[0]))
    sensor = None if chain.delay_s == 0 else SensorParams(latency_s=chain.delay_s)
    return Testbed(master=master, user=user, slave=loop.slave, environment=loop.environment, loop=loop.loop,
                   name=name, drive=drive, sensor=sensor)


def filter_device_mismatch(reduced: ReducedModel | None, testbed: Testbed) -> str | None:
    """Why a cancellation filter looks identified on another device than ``testbed``'s master, or None.

    Compares the filter's reduced model (Eq. 7), which captures the structural mode, with the
    testbed's true master: its resonance with the master's highest mode, within
    :data:`FILTER_RESONANCE_TOLERANCE`.
    """
    if reduced is None:
        return None
    modes = testbed.master_model().resonances_hz()
    if not modes:
        return None
    f_true, f_fit = modes[-1], reduced.resonance_hz
    if abs(f_fit / f_true - 1) <= FILTER_RESONANCE_TOLERANCE:
        return None
    return (f"the cancellation filter's model resonates at {f_fit:.4g} Hz, testbed {testbed.name!r}'s master at "
            f"{f_true:.4g} Hz (more than {FILTER_RESONANCE_TOLERANCE:.0%} apart): it was fitted on another device, "
            "so this simulation does not predict that device (simulate it with `teleid testbed MODEL.json -o "
            "TESTBED.json` and --testbed TESTBED.json)")


def simulation_notes(testbed: Testbed) -> list[str]:
    """Warnings for what the contact simulation and its linear prediction leave out of ``testbed``.

    Both drive the master through the testbed's latency and drive pole
    (:meth:`sysid.testbed.Testbed.drive_chain`) and clip the command at
    :meth:`~sysid.testbed.Testbed.command_limit`. A drive gain other than 1 is not simulated (a fit
    absorbs it into the masses, so a fitted device's testbed has none). The sensor's kind, gain,
    filters and noise describe the identification's sensor that ``teleid record`` plays; the loop
    reads the motor encoder (``master.encoder_resolution``).
    """
    if testbed.drive is None or testbed.drive.gain == 1.0:
        return []
    return [f"testbed {testbed.name!r} has a drive gain of {testbed.drive.gain:g}, which the contact simulation "
            "and its prediction do not model (teleid record plays it): its limits are those of a unit gain"]
