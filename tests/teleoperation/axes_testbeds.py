"""N-axis testbeds whose axis 0 is a one-axis testbed: an axis-aligned wall, no coupling, so that every
N-axis computation must reduce to the one-axis one."""

from __future__ import annotations

import numpy as np

from sysid.chain import DrivePole
from sysid.coupled_testbed import CoupledEnvironment, CoupledMaster, CoupledSlave, CoupledTestbed, CoupledUser
from sysid.testbed import BUNDLED_TESTBEDS, Testbed


def one_axis(name: str, comm_delay_samples: int = 0) -> Testbed:
    """A bundled one-axis testbed without its drive's saturation (which the N-axis testbed does not model),
    with a communication delay each way."""
    from dataclasses import replace

    tb = BUNDLED_TESTBEDS[name]
    if tb.drive is not None:
        tb = replace(tb, drive=replace(tb.drive, saturation=None))
    return replace(tb, loop=replace(tb.loop, comm_delay_samples=comm_delay_samples))


def _diag(first: float, others: tuple[float, float]):
    return tuple(tuple(float(v) for v in row) for row in np.diag([first, *others]))


def aligned(tb: Testbed, *, normal=(1.0, 0.0, 0.0)) -> CoupledTestbed:
    """Three uncoupled axes, axis 0 the one-axis testbed ``tb``'s master, hand and slave, the others
    different (so that a mix-up shows), the wall's normal ``normal``. The N-axis testbed clips every
    command at ``master.force_limit``: a one-axis drive's own ``saturation`` has no counterpart."""
    m, u, s, e = tb.master, tb.user, tb.slave, tb.environment
    master = CoupledMaster(_diag(m.motor_mass, (0.10, 0.14)), _diag(m.handle_mass, (0.07, 0.09)),
                           _diag(m.transmission_stiffness, (15000.0, 21000.0)),
                           _diag(m.transmission_damping, (1.5, 2.5)), m.encoder_resolution, m.actuator_noise,
                           m.force_resolution, m.force_limit)
    user = CoupledUser((u.stiffness, 200.0, 120.0), (u.damping, 5.0, 7.0), (u.mass, 0.2, 0.3), u.drift)
    slave = CoupledSlave((s.mass, 0.1, 0.14), s.kp, s.kd, s.force_sensor_noise, s.encoder_resolution)
    nrm = np.array(normal, dtype=float)
    env = CoupledEnvironment(e.stiffness, e.damping, e.position, tuple(float(v) for v in nrm / np.linalg.norm(nrm)))
    chain = tb.drive_chain()
    pole = chain.get(DrivePole)
    poles = (pole.hz, 300.0, None) if pole is not None else None
    latency = (chain.delay_s, 0.0004, 0.0) if chain.delay_s > 0 else None
    return CoupledTestbed(master, user, slave, env, tb.loop, name="aligned", drive_pole_hz=poles, latency_s=latency)
