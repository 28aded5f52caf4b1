"""A rig seen through a measurement chain like a real one's (:class:`Rig`, :func:`simulate_rig`).

Per trial, for the command u[k] (newtons of commanded force) held over each period::

    u --DAC step, clip at +-force_limit_n--> drive gain g, pole p/(s+p), roll-off --> + actuator noise
      --> plant and its parallel modes (force -> position; hand drift) --> s^n (n = 0, 1, 2: position, velocity,
      acceleration) x sensor gain --> high-pass (s/(s+h), or 2nd-order Butterworth at h)
      --> low-pass (Butterworth, order q, corner l) --> latency tau --> + noise --> quantiser --> y[k]

The linear part is one continuous state space built as a series connection of low-order blocks in
physical coordinates (the plant's states, one state for the drive pole, the sensor filters as
their own realisations), never as one high-order polynomial: the quadruple zero at s = 0 of an
AC-coupled accelerometer survives only that way. For the derivative outputs,
y' = C A x + C B u and y'' = C A^2 x + C A B u (C B = 0 for a mechanical plant). With
tau = (d + phi) T, 0 <= phi < 1, sample k is the sensor signal at k T - tau, just before command
k - d acts: from the ZOH state x[k - d - 1], propagated over the (1 - phi) T of the period before
the sample,

    y[k] = C e^{A (1 - phi) T} x[k - d - 1] + (C Bd((1 - phi) T) + D) u[k - d - 1],
    Bd(t) = int_0^t e^{A s} ds B,

exact for any real latency (no interpolation). The recursion runs in the modes of Ad as for the
master; :func:`rig_response` evaluates the same discrete system at z = e^{j w T} by a direct
solve, (Cd (z I - Ad)^-1 Bd + Dd) z^-(d+1). With Coulomb friction or backlash the master's RK4
path is used, for a position output without drive pole or sensor filters, delayed by whole
samples. A rig with a hardening spring, or with Coulomb friction on a single mode, runs the
linear chain in substeps with the nonlinear force as one more input (:mod:`._substeps`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.checks import check_number, check_output_kind, check_positive, check_rate
from sysid.errors import ParameterError
from sysid.models import FullModel, ReducedModel
from sysid.simulated_rig._master import drift_signal, quantize, run_modal, simulate_nonlinear
from sysid.simulated_rig._state_space import latency_steps, sampled_chain
from sysid.simulated_rig._substeps import substepped_output
from sysid.testbed import MAX_LATENCY_S, DriveParams, SensorParams, Testbed

__all__ = ["Rig", "RigTruth", "rig_from_testbed", "rig_response", "rig_truth", "simulate_rig"]

@dataclass(frozen=True)
class Rig:
    """One identification set-up: everything between the logged command and the logged output.

    Every field but ``plant`` defaults to the ideal (no pole, unit gains, no latency, no noise).
    Checked on construction (:class:`~sysid.errors.ParameterError` naming the field).

    Attributes
    ----------
    plant : FullModel or ReducedModel
        Force [N] -> position [m] of the device; a :class:`~sysid.models.ReducedModel` is one
        lightly damped mode 1/(m s^2 + b s + k) without a hand.
    drive_pole_hz : float or None
        The amplifier's (coil's electrical) pole p: force = g p/(s + p) command.
    drive_rolloff_hz, drive_rolloff_damping : float or None, float
        A second-order roll-off of the drive, w^2/(s^2 + 2 zeta w s + w^2) with w = 2 pi hz (a
        device factor: every force the loop commands passes it; default zeta 1/sqrt 2).
    drive_gain : float
        Force per newton of command, g (1 = a calibrated drive).
    force_limit_n : float or None
        The drive saturates: the command is clipped at +-force_limit_n [N].
    force_resolution_n : float
        DAC step of the command [N] (0: none).
    actuator_noise_n : float
        White force noise at the motor [N rms].
    coulomb_friction_n, backlash_m : float
        The master's nonlinearities (see :func:`simulate_master`): Coulomb friction Fc tanh(v/1e-4
        m/s) at the motor (any plant; on a single mode simulated in substeps, :mod:`._substeps`),
        backlash in a two-mass master's transmission (FullModel only).
    cubic_stiffness_n_per_m3 : float
        The plant's spring hardens: its force k c + k3 c^3, c the spring's stretch (a single mode's
        position, a two-mass master's xm - xh); simulated in substeps (:mod:`._substeps`).
    parallel_modes : tuple of ReducedModel
        Further modes of the device at the motor, each adding 1/(m s^2 + b s + k) to the plant's
        force -> position (a higher mode that a fitted model leaves out); linear, in the response.
    drift_m : float
        The hand's slow voluntary motion [m rms] (FullModel only; :func:`drift_signal`).
    latency_s : float
        Pure delay of the measurement, any real >= 0 (whole and fractional samples), at most 1 s.
    output_kind : {"position", "velocity", "acceleration"}
        What the sensor measures: the motor's position, velocity or acceleration.
    sensor_gain : float
        Logged units per SI unit of the measured quantity (e.g. 1/9.81 for an accelerometer in g);
        negative for a sensor (or drive) wired with the opposite polarity.
    highpass_hz, highpass_order : float or None, {1, 2}
        AC coupling of the sensor: s/(s + h) (order 1) or a 2nd-order Butterworth high-pass at h.
    lowpass_hz, lowpass_order : float or None, int
        Anti-alias filter or sensor roll-off: Butterworth low-pass of order 1-8.
    noise_rms : float
        White noise added to the logged output, in its units.
    resolution : float
        Quantisation step of the logged output, in its units (0: none).
    """

    plant: FullModel | ReducedModel
    drive_pole_hz: float | None = None
    drive_gain: float = 1.0
    force_limit_n: float | None = None
    force_resolution_n: float = 0.0
    actuator_noise_n: float = 0.0
    coulomb_friction_n: float = 0.0
    backlash_m: float = 0.0
    drift_m: float = 0.0
    latency_s: float = 0.0
    output_kind: str = "position"
    sensor_gain: float = 1.0
    highpass_hz: float | None = None
    highpass_order: int = 1
    lowpass_hz: float | None = None
    lowpass_order: int = 2
    noise_rms: float = 0.0
    resolution: float = 0.0
    drive_rolloff_hz: float | None = None
    drive_rolloff_damping: float = float(np.sqrt(0.5))
    cubic_stiffness_n_per_m3: float = 0.0
    parallel_modes: tuple[ReducedModel, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "parallel_modes", tuple(self.parallel_modes))
        _check_rig(self)

    @property
    def substepped(self) -> bool:
        """True when a hardening spring, or friction on a single mode, is simulated in substeps
        (:mod:`._substeps`)."""
        single = isinstance(self.plant, ReducedModel)
        return self.cubic_stiffness_n_per_m3 > 0 or (self.coulomb_friction_n > 0 and single)

    @property
    def nonlinear(self) -> bool:
        """True when friction or backlash make the master nonlinear on the RK4 path (a two-mass
        master without a hardening spring)."""
        return (self.coulomb_friction_n > 0 or self.backlash_m > 0) and not self.substepped


@dataclass(frozen=True)
class RigTruth:
    """Reference values of a rig, for property tests of identification.

    ``resonance_hz`` and ``damping_ratio`` are the structural (highest) mode's; ``effective_delay_s``
    is the latency plus the low-pass's group delay at DC, sum(-1/p_i) over its poles (what a pure
    delay term in a fit absorbs besides the latency).
    """

    resonance_hz: float
    damping_ratio: float
    resonances_hz: tuple[float, ...]
    latency_s: float
    effective_delay_s: float
    drive_pole_hz: float | None
    output_kind: str
    highpass_hz: float | None
    highpass_order: int


def rig_truth(rig: Rig) -> RigTruth:
    """The reference values of ``rig`` (see :class:`RigTruth`)."""
    from scipy.signal import butter

    if isinstance(rig.plant, FullModel):
        modes = rig.plant.modes()
        f_res, zeta, resonances = modes[-1].frequency_hz, modes[-1].damping_ratio, [m.frequency_hz for m in modes]
    else:
        f_res, zeta = rig.plant.resonance_hz, rig.plant.damping_ratio
        resonances = [f_res]
    group_delay = 0.0
    if rig.lowpass_hz:
        _, a = butter(rig.lowpass_order, 2 * np.pi * rig.lowpass_hz, analog=True)
        group_delay = float(np.sum(-1.0 / np.roots(a)).real)
    return RigTruth(resonance_hz=f_res, damping_ratio=zeta, resonances_hz=tuple(resonances),
                    latency_s=rig.latency_s, effective_delay_s=rig.latency_s + group_delay,
                    drive_pole_hz=rig.drive_pole_hz, output_kind=rig.output_kind,
                    highpass_hz=rig.highpass_hz, highpass_order=rig.highpass_order)


def rig_from_testbed(testbed: Testbed) -> Rig:
    """The rig of a testbed: its master and hand behind its ``drive`` and ``sensor`` sections.

    The master's DAC step, actuator noise, friction, backlash and the hand's drift carry over; the
    command is clipped at :meth:`Testbed.command_limit` (the smaller of ``master.force_limit`` and
    ``drive.saturation``). An absent section is the ideal one (the motor encoder, no latency).
    """
    m, drive, sensor = testbed.master, testbed.drive or DriveParams(), testbed.sensor or SensorParams()
    resolution = sensor.resolution
    if resolution is None:
        resolution = m.encoder_resolution if sensor.output_kind == "position" else 0.0
    return Rig(plant=testbed.master_model(), drive_pole_hz=drive.pole_hz, drive_gain=drive.gain,
               force_limit_n=testbed.command_limit()[0], force_resolution_n=m.force_resolution,
               actuator_noise_n=m.actuator_noise, coulomb_friction_n=m.coulomb_friction, backlash_m=m.backlash,
               drift_m=testbed.user.drift, latency_s=sensor.latency_s, output_kind=sensor.output_kind,
               sensor_gain=sensor.gain, highpass_hz=sensor.highpass_hz, highpass_order=sensor.highpass_order,
               lowpass_hz=sensor.lowpass_hz, lowpass_order=sensor.lowpass_order, noise_rms=sensor.noise,
               resolution=resolution)


def rig_response(rig: Rig, f_hz, fs_hz: float) -> np.ndarray:
    """Exact sampled response of the logged output to the command at ``f_hz`` (at rate ``fs_hz``).

    Parameters
    ----------
    rig : Rig
    f_hz : array_like
        Frequencies [Hz].
    fs_hz : float
        Sample rate [Hz].

    Returns
    -------
    response : complex ndarray of the shape of ``f_hz``
        Output units per newton of command: what an ETFE of a noise-free, unsaturated record in
        steady state converges to.

    Notes
    -----
    H(z) = (Cd (z I - Ad)^-1 Bd + Dd) z^-(d+1) at z = exp(j 2 pi f / fs), with the chain's exact
    discretisation (module docstring), solved directly at every frequency (independent of the
    modal recursion :func:`simulate_rig` runs). Saturation, quantisation, noise and the
    nonlinearities are not part of it.
    """
    fs = check_rate(fs_hz)
    chain = sampled_chain(rig, fs)
    f = np.asarray(f_hz, dtype=float)
    z = np.exp(2j * np.pi * f.ravel() / fs)
    n = chain.Ad.shape[0]
    rhs = np.broadcast_to(chain.Bd[:, :1], (z.size, n, 1))
    resolvent = np.linalg.solve(z[:, None, None] * np.eye(n) - chain.Ad, rhs)
    H = (chain.Cd @ resolvent)[:, 0, 0] + chain.Dd[0, 0]
    return (H * z ** (-chain.lag)).reshape(f.shape)


def simulate_rig(rig: Rig, command_n, fs_hz: float, *, rng: np.random.Generator | None = None,
                 substeps: int = 10) -> np.ndarray:
    """Play commands on the rig's measurement chain; return the logged output.

    Parameters
    ----------
    rig : Rig
    command_n : array, shape (n,) or (n_trials, n)
        Commanded force [N], sample k held over [k T, (k+1) T).
    fs_hz : float
        Sample rate; T = 1/fs_hz.
    rng : numpy Generator
        Source of the actuator noise, the drift and the output noise (required when the rig has
        any); drawn in that order.
    substeps : int
        RK4 steps per period when the master is nonlinear.

    Returns
    -------
    output : array of the shape of ``command_n``
        Sample k of the sensor signal at k T - latency (module docstring), in the output's units
        (m, m/s or m/s^2 times ``sensor_gain``). The rig starts at rest.

    Notes
    -----
    Per trial: u_applied = clip(q(u), +-force_limit_n) with q the DAC step; then the linear chain
    (module docstring) with u_applied and the actuator noise and drift as its inputs, then the
    output noise and the output quantiser. The log a real rig writes keeps the *commanded* u, so a
    clipped command is not visible in it.

    Examples
    --------
    A multisine in steady state: the DFT ratio over a whole period is the exact sampled response.

    >>> import numpy as np
    >>> from sysid.models import ReducedModel
    >>> from sysid.simulated_rig import Rig, rig_response, simulate_rig
    >>> from sysid.waveforms import multisine_bins, multisine_wave, schroeder_phases
    >>> rig = Rig(plant=ReducedModel(0.05, 10.0, 2e4), drive_pole_hz=300.0, latency_s=1.23e-3,
    ...           output_kind="velocity", highpass_hz=5.0)
    >>> fs, period = 5000.0, 1000
    >>> bins = multisine_bins(period, fs, 10.0, 1000.0)
    >>> u = multisine_wave(period, bins, schroeder_phases(bins.size), periods=6)
    >>> y = simulate_rig(rig, u, fs)
    >>> H = np.fft.rfft(y[-period:])[bins] / np.fft.rfft(u[-period:])[bins]
    >>> exact = rig_response(rig, bins * fs / period, fs)
    >>> bool(np.max(np.abs(H / exact - 1)) < 1e-9)
    True
    """
    fs = check_rate(fs_hz)
    command = np.atleast_2d(np.asarray(command_n, dtype=float))
    if command.ndim != 2:
        raise ParameterError(f"command_n has shape {np.shape(command_n)}; expected (n,) or (n_trials, n)")
    if rig.nonlinear:
        _check_nonlinear_chain(rig, fs)
    if rng is None and (rig.actuator_noise_n > 0 or rig.drift_m > 0 or rig.noise_rms > 0):
        raise ParameterError("simulate_rig needs an rng for the rig's actuator noise, drift or output noise")
    draw = rng if rng is not None else np.random.default_rng(0)  # drawn from only when noisy, which needs rng
    applied = _applied_command(rig, command)
    disturbances = _disturbances(rig, command.shape, fs, draw)
    if rig.substepped:
        y = substepped_output(rig, applied, disturbances, fs)
    elif rig.nonlinear:
        y = _nonlinear_position(rig, applied, disturbances, fs, substeps)
    else:
        modal = sampled_chain(rig, fs).modal()
        y = np.stack([run_modal(modal, (applied[t],) + tuple(d[t] for d in disturbances))
                      for t in range(command.shape[0])])
    if rig.noise_rms > 0:
        y = y + rig.noise_rms * draw.standard_normal(y.shape)
    return quantize(y, rig.resolution).reshape(np.shape(command_n))


# ---------------------------------------------------------------------- the chain's stages


def _applied_command(rig: Rig, command: np.ndarray) -> np.ndarray:
    """The command as the drive applies it: the DAC's step, then the saturation."""
    applied = quantize(command, rig.force_resolution_n)
    if rig.force_limit_n is not None:
        applied = np.clip(applied, -rig.force_limit_n, rig.force_limit_n)
    return applied


def _disturbances(rig: Rig, shape: tuple[int, int], fs_hz: float, rng: np.random.Generator):
    """(force noise at the motor [N], hand anchor xu [m], its velocity vu [m/s]), each ``shape``."""
    n_trials, n = shape
    force = rig.actuator_noise_n * rng.standard_normal(shape) if rig.actuator_noise_n > 0 else np.zeros(shape)
    xu = np.stack([drift_signal(n, fs_hz, rig.drift_m, rng) for _ in range(n_trials)])
    vu = np.gradient(xu, 1.0 / fs_hz, axis=1) if n > 1 else np.zeros_like(xu)
    return force, xu, vu


def _nonlinear_position(rig: Rig, applied, disturbances, fs_hz: float, substeps: int) -> np.ndarray:
    """The master's RK4 path (friction, backlash), its position delayed by whole samples and scaled."""
    if not isinstance(rig.plant, FullModel):
        raise ParameterError("friction and backlash need a FullModel plant")
    force_noise, xu, vu = disturbances
    force = rig.drive_gain * applied + force_noise
    x = simulate_nonlinear(rig.plant, rig.coulomb_friction_n, rig.backlash_m, force, xu, vu, 1.0 / fs_hz, substeps)
    d = min(latency_steps(rig.latency_s, fs_hz)[0], x.shape[1])
    return rig.sensor_gain * np.concatenate([np.zeros((x.shape[0], d)), x[:, : x.shape[1] - d]], axis=1)


def _check_rig(rig: Rig) -> None:
    if not isinstance(rig.plant, (FullModel, ReducedModel)):
        raise ParameterError(f"plant = {rig.plant!r} is not a FullModel or ReducedModel")
    check_positive(rig.drive_gain, "drive_gain")
    check_positive(rig.drive_rolloff_damping, "drive_rolloff_damping")
    if check_number(rig.sensor_gain, "sensor_gain") == 0:  # negative: the sensor's wiring reverses the sign
        raise ParameterError(f"sensor_gain = {rig.sensor_gain!r} must not be zero")
    for name in ("drive_pole_hz", "force_limit_n", "highpass_hz", "lowpass_hz", "drive_rolloff_hz"):
        if getattr(rig, name) is not None:
            check_positive(getattr(rig, name), name)
    for name in ("force_resolution_n", "actuator_noise_n", "coulomb_friction_n", "backlash_m", "drift_m",
                 "latency_s", "noise_rms", "resolution", "cubic_stiffness_n_per_m3"):
        if check_number(getattr(rig, name), name) < 0:
            raise ParameterError(f"{name} = {getattr(rig, name)!r} must not be negative")
    if rig.latency_s > MAX_LATENCY_S:
        raise ParameterError(f"latency_s = {rig.latency_s!r} exceeds {MAX_LATENCY_S:g} s")
    check_output_kind(rig.output_kind)
    if rig.highpass_order not in (1, 2):
        raise ParameterError(f"highpass_order = {rig.highpass_order!r} must be 1 or 2")
    if isinstance(rig.lowpass_order, bool) or rig.lowpass_order not in range(1, 9):
        raise ParameterError(f"lowpass_order = {rig.lowpass_order!r} must be a whole number from 1 to 8")
    if rig.highpass_hz and rig.lowpass_hz and rig.highpass_hz >= rig.lowpass_hz:
        raise ParameterError(f"highpass_hz = {rig.highpass_hz!r} must be below lowpass_hz = {rig.lowpass_hz!r}")
    if not isinstance(rig.plant, FullModel):
        for name in ("backlash_m", "drift_m"):
            if getattr(rig, name) > 0:
                raise ParameterError(f"{name} = {getattr(rig, name)!r} needs a FullModel plant (a hand)")
    for i, mode in enumerate(rig.parallel_modes):
        if not isinstance(mode, ReducedModel):
            raise ParameterError(f"parallel_modes[{i}] = {mode!r} is not a ReducedModel")
    if rig.cubic_stiffness_n_per_m3 > 0 and rig.backlash_m > 0:
        raise ParameterError(f"cubic_stiffness_n_per_m3 = {rig.cubic_stiffness_n_per_m3!r} and backlash_m = "
                             f"{rig.backlash_m!r}: backlash is simulated without a hardening spring only")


def _check_nonlinear_chain(rig: Rig, fs_hz: float) -> None:
    """The RK4 path simulates the position at the samples only: no continuous chain after it."""
    extras = [name for name, on in (("drive_pole_hz", rig.drive_pole_hz), ("drive_rolloff_hz", rig.drive_rolloff_hz),
                                    ("parallel_modes", rig.parallel_modes), ("highpass_hz", rig.highpass_hz),
                                    ("lowpass_hz", rig.lowpass_hz), ("velocity or acceleration output",
                                                                     rig.output_kind != "position")) if on]
    if extras:
        raise ParameterError(f"with friction or backlash the rig simulates a position output without drive pole "
                             f"or sensor filters; this rig has {', '.join(extras)}")
    if latency_steps(rig.latency_s, fs_hz)[1] > 0:
        raise ParameterError(f"latency_s = {rig.latency_s!r} is {rig.latency_s * fs_hz:g} samples at {fs_hz:g} Hz; "
                             "with friction or backlash only whole samples of latency are simulated")
