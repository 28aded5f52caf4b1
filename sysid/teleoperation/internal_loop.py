"""Linear analysis of the teleoperator's internal loop (paper Eq. 1-6), in discrete time.

The controller runs at ``fs`` with ``d`` servo periods of computation delay; every signal crossing it
is sampled, and every actuator holds its command over a period (zero-order hold). At tick k:

* master:  xm[k] = Gf_zoh(z) Ff_applied[k],   Ff_applied[k] = Ff_cmd[k - d]; Gf_zoh is the exact
           sampled e^{-s tau} Gf(s) D(s) when the testbed has a latency tau or a drive pole
           (D(s) = 1/(1 + s/(2 pi p)), :meth:`sysid.testbed.Testbed.drive_chain`)
* slave:   e[k] = xc[k] - xs[k],  u[k] = kp e[k] + kd (e[k] - e[k-1]) fs   (PD servo on the
           tracking error, applied at k + d);
           xs, Fs = ZOH responses of the slave pressed on the wall, ms s^2 + be s + ke, to u;
           Gs(z) = Fs/xc = z^-d K(z) PF(z) / (1 + z^-d K(z) Px(z)),  K(z) = kp + kd fs (1 - z^-1)
* feedback: Ff_cmd = -lam K_lam(z) z^-D Fs - b_d fs (1 - z^-1) xm     (force filter, local damping)
* command:  xc = mu K_mu(z) (xm - xhat),  xhat = Ghat(z) Ff_applied  (cancellation, Eq. 5), reaching
           the slave z^-D later
* channel:  D = ``loop.comm_delay_samples`` ticks each way between master and slave

Cutting the loop at the force gain gives the return ratio lam * L1(z) with

    L1(z) = mu K_mu K_lam (Gf_zoh - Ghat) z^-(d + 2D) Gs / (1 + z^-d b_d fs (1 - z^-1) Gf_zoh),

the discrete counterpart of Eq. 1 (Ghat = 0), Eq. 2 (damping), Eq. 3 (K_mu), Eq. 4 (K_lam) and
Eq. 6 (cancellation). ``Ghat`` is evaluated with the filter's own (b, a) coefficients, i.e. the
same discretisation that is exported and run in the loop.

Stability limit: every block is stable on its own (the master with the hand, the slave servo on the
wall, the filters), so L1 has no poles outside the unit circle and, by the Nyquist criterion, the
closed loop first loses stability at the smallest lam > 0 for which -1/lam lies on the locus
L1(e^{jwT}), 0 <= w <= pi/T: lam_max = min over crossings of the negative real axis of -1/Re L1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.chain import Chain
from sysid.models import FullModel, ReducedModel
from sysid.sampled import filter_response, ss_zoh_response, z_at
from sysid.teleoperation.compensators import STANDARD, Compensation
from sysid.testbed import EnvironmentParams, LoopParams, SlaveParams, Testbed

__all__ = ["Margins", "StabilityLimit", "contact_loop_response", "default_grid", "lambda_max",
           "lambda_max_from_response", "margins", "master_zoh_response", "slave_contact_response"]


def master_zoh_response(model: FullModel | ReducedModel, f_hz, fs_hz, *, chain: Chain | None = None) -> np.ndarray:
    """Gf_zoh(e^{jwT}): sampled motor position per unit of held force command [m/N].

    ``model`` is the two-mass master with the hand, or a master with one mode (a
    :class:`~sysid.models.ReducedModel` as a device: the mass held by the hand's spring and damper).

    Through the device factors of ``chain`` (a delay tau, a drive pole p: e^{-s tau} Gf(s) D(s), the
    chain of the exported cancellation filter and of the simulated drive), exactly sampled
    (:meth:`sysid.chain.Chain.response`); the sensor's factors are not on this path.
    """
    return (chain or Chain()).response(model, np.atleast_1d(f_hz), fs_hz, sensor=False)


def slave_contact_response(
    slave: SlaveParams, env: EnvironmentParams, loop: LoopParams, f_hz
) -> np.ndarray:
    """Gs(e^{jwT}) = Fs/xc for the PD-servoed slave held against the wall (see module docstring)."""
    ms, ke, be = slave.mass, env.stiffness, env.damping
    A = np.array([[0.0, 1.0], [-ke / ms, -be / ms]])
    B = np.array([[0.0], [1.0 / ms]])
    C = np.array([[1.0, 0.0], [ke, be]])  # outputs: xs, contact force Fs
    D = np.zeros((2, 1))
    fs = loop.rate_hz
    H = ss_zoh_response(A, B, C, D, f_hz, fs)
    Px, PF = H[:, 0, 0], H[:, 1, 0]
    zi = 1.0 / z_at(np.atleast_1d(f_hz), fs)
    delay = zi ** loop.delay_samples
    K = slave.kp + slave.kd * fs * (1.0 - zi)
    return delay * K * PF / (1.0 + delay * K * Px)


def contact_loop_response(
    master: FullModel | ReducedModel,
    testbed: Testbed,
    f_hz,
    *,
    mu: float = 1.0,
    compensation: Compensation = STANDARD,
) -> np.ndarray:
    """L1(e^{jwT}), the internal loop's return ratio per unit force-feedback gain (module docstring).

    ``master`` is seen through the testbed's drive chain (:meth:`sysid.testbed.Testbed.drive_chain`:
    its latency and drive pole), as the simulation drives it.
    """
    f_hz = np.atleast_1d(np.asarray(f_hz, dtype=float))
    fs = testbed.loop.rate_hz
    d = testbed.loop.delay_samples
    zi = 1.0 / z_at(f_hz, fs)
    Gf = master_zoh_response(master, f_hz, fs, chain=testbed.drive_chain())
    Gs = slave_contact_response(testbed.slave, testbed.environment, testbed.loop, f_hz)
    path = Gf.copy()
    c = compensation
    if c.cancel_ba is not None:
        b, a = c.cancel_ba
        path = path - filter_response(b, a, f_hz, fs)
    L = mu * path * zi ** (d + 2 * testbed.loop.comm_delay_samples) * Gs
    for ba in (c.command_filter_ba, c.force_filter_ba):  # K_mu and K_lam
        if ba is not None:
            L = L * filter_response(ba[0], ba[1], f_hz, fs)
    if c.damping:
        L = L / (1.0 + zi**d * c.damping * fs * (1.0 - zi) * Gf)
    return L


def default_grid(fs_hz: float, n: int = 4000, f_min_hz: float = 0.05, *, delay_samples: int = 0) -> np.ndarray:
    """DC, then log-spaced frequencies from ``f_min_hz`` up to just below Nyquist, plus Nyquist itself.

    Both ends are points where a real-coefficient locus is real, and both can be where it crosses the
    negative real axis: Nyquist through the delay, DC through a static positive feedback (a
    cancellation filter whose static gain exceeds the master's, e.g. one that models a softer hand
    than the user's, makes L1(1) < 0: the press force then runs away, without any oscillation).

    A loop with a round-trip delay of ``delay_samples`` ticks turns its phase by 2 pi per fs /
    delay_samples Hz; the grid then also holds a uniform grid 32 points per such turn, so that the
    interpolation of :func:`lambda_max_from_response` sees every crossing.
    """
    f = np.geomspace(f_min_hz, fs_hz / 2 * (1 - 1e-9), n - 2)
    if delay_samples > 0:
        f = np.union1d(f, np.linspace(f_min_hz, fs_hz / 2 * (1 - 1e-9), 16 * delay_samples + 2))
    return np.concatenate([[0.0], f, [fs_hz / 2]])


@dataclass(frozen=True)
class StabilityLimit:
    """Largest stable force-feedback gain and where the locus crosses the negative real axis."""

    lambda_max: float  # inf when the locus never crosses the negative real axis
    frequency_hz: float  # frequency of the limiting crossing (nan if none)


def lambda_max_from_response(f_hz, L1) -> StabilityLimit:
    """Smallest lam at which -1/lam meets the locus L1 (sampled on an ascending grid ``f_hz``).

    Crossings of the negative real axis are located by linear interpolation of L1 between adjacent
    grid points (use a grid dense enough to resolve the resonances); grid points exactly at DC and at
    Nyquist, where the locus is real, count when Re L1 < 0 (a real closed-loop pole leaving the unit
    circle at z = 1 or z = -1). :func:`default_grid` includes both.
    """
    f_hz = np.asarray(f_hz, dtype=float)
    L1 = np.asarray(L1, dtype=complex)
    im = L1.imag
    best = (np.inf, np.nan)
    if f_hz[0] == 0.0 and L1[0].real < 0:
        best = (-1.0 / L1[0].real, 0.0)
    idx = np.nonzero(np.signbit(im[:-1]) != np.signbit(im[1:]))[0]
    for i in idx:
        denom = im[i] - im[i + 1]
        t = 0.0 if denom == 0 else im[i] / denom
        re = L1[i].real + t * (L1[i + 1].real - L1[i].real)
        if re < 0:
            lam = -1.0 / re
            if lam < best[0]:
                best = (lam, f_hz[i] + t * (f_hz[i + 1] - f_hz[i]))
    if L1[-1].real < 0 and abs(L1[-1].imag) <= 1e-9 * abs(L1[-1]):
        lam = -1.0 / L1[-1].real
        if lam < best[0]:
            best = (lam, f_hz[-1])
    return StabilityLimit(float(best[0]), float(best[1]))


def lambda_max(
    master: FullModel | ReducedModel,
    testbed: Testbed,
    *,
    mu: float = 1.0,
    compensation: Compensation = STANDARD,
    f_hz=None,
) -> StabilityLimit:
    """Predicted largest stable lam of the contact loop (see the module docstring)."""
    if f_hz is None:
        f_hz = default_grid(testbed.loop.rate_hz, delay_samples=2 * testbed.loop.comm_delay_samples)
    L1 = contact_loop_response(master, testbed, f_hz, mu=mu, compensation=compensation)
    return lambda_max_from_response(f_hz, L1)


@dataclass(frozen=True)
class Margins:
    gain_margin: float  # factor by which lam may still grow (lambda_max / lam); inf if never unstable
    phase_margin_deg: float  # smallest over the unity-gain crossings of lam*L1 (nan if there are none)
    crossover_hz: float  # where that smallest phase margin occurs


def margins(f_hz, L1, lam: float) -> Margins:
    """Gain and phase margins of the loop lam * L1 sampled on the ascending grid ``f_hz``.

    The phase margin at a unity-gain crossing is 180 deg - |arg(lam L1)| (arg in (-180, 180]):
    how far the locus passes from -1 there.
    """
    f_hz = np.asarray(f_hz, dtype=float)
    L = lam * np.asarray(L1, dtype=complex)
    gm = lambda_max_from_response(f_hz, L1).lambda_max / lam
    mag = np.abs(L)
    above = mag >= 1
    idx = np.nonzero(above[:-1] != above[1:])[0]
    if len(idx) == 0:
        return Margins(float(gm), float("nan"), float("nan"))
    best = (np.inf, np.nan)
    for i in idx:
        t = (1 - mag[i]) / (mag[i + 1] - mag[i])
        pm = 180.0 - abs(np.angle(L[i] + t * (L[i + 1] - L[i]), deg=True))
        if pm < best[0]:
            best = (pm, f_hz[i] + t * (f_hz[i + 1] - f_hz[i]))
    return Margins(float(gm), float(best[0]), float(best[1]))

