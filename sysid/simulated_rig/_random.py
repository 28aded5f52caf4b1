"""Random rigs with the protocol that identifies them, for property tests (:func:`random_rig`)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sysid.checks import check_choice
from sysid.models import FullModel, ReducedModel
from sysid.simulated_rig._chain import Rig, RigTruth, rig_truth, simulate_rig
from sysid.simulated_rig._substeps import spring_stretch
from sysid.waveforms import multisine_bins, multisine_wave, random_binary_wave, random_phases, swept_sine_wave

__all__ = ["EXCITATION_KINDS", "RigCase", "random_accelerometer_rig", "random_actuator_rig", "random_rig",
           "second_mode", "with_unmodelled_dynamics"]

EXCITATION_KINDS = ("log", "linear", "binary", "multisine")  # the protocols random_rig draws


@dataclass(frozen=True, eq=False)
class RigCase:
    """A random rig with the protocol that identifies it (:func:`random_rig`).

    ``command_n`` (n_trials, n) is what each trial plays; :meth:`run` plays it. ``hold_samples``
    applies to the binary protocol, ``periods`` to the multisine (both are recorded for every kind).
    """

    rig: Rig
    truth: RigTruth
    fs_hz: float
    command_n: np.ndarray
    excitation: str
    f_lo_hz: float
    f_hi_hz: float
    duration_s: float
    hold_samples: int
    periods: int
    noise_rel: float
    seed: int

    def run(self) -> np.ndarray:
        """The logged outputs (n_trials, n), deterministic in :attr:`seed`."""
        return simulate_rig(self.rig, self.command_n, self.fs_hz, rng=np.random.default_rng(self.seed))


def random_rig(seed: int, *, plant: str = "single") -> RigCase:
    """Draw a random rig and protocol for property tests (deterministic in ``seed``).

    Parameters
    ----------
    seed : int
    plant : {"single", "two-mass"}
        One lightly damped mode at 30-400 Hz (damping ratio 0.02-0.15, mass 5 g - 0.5 kg), or a
        two-mass master held by a hand with its structural mode at 30-300 Hz.

    Returns
    -------
    RigCase
        The rig, its truth (:class:`RigTruth`), the sample rate and the commands.

    Notes
    -----
    Draws (log-uniform where a range is given): fs from {1, 2, 5, 10, 20, 40} kHz with
    fs >= 10 f_res; latency uniform on 0-3 ms, whole samples on half the rigs, zero on a quarter;
    a drive pole at max(50 Hz, 1-5 f_res) on half (none above 0.4 fs); the output kind uniform, an
    accelerometer in g; velocity and acceleration outputs AC-coupled on half (corner 5-20 Hz,
    at most f_res/4, order 1 or 2); the protocol uniform over log and linear sweeps f_lo -> f_hi
    (10 ms fades), random binary (a new sign every round(fs / (8 f_hi)) samples, a new sequence
    per trial) and a four-period random-phase multisine on [f_lo, f_hi]; f_hi = min(4 f_res,
    0.4 fs), f_lo = max(0.5 Hz, f_res/20) (0.5 Hz for two masses); 3, 5 or 10 trials of 2 or 4 s;
    unit amplitude; white output noise of 0.3-5 % of the noise-free output's standard deviation.
    The draws are made in a fixed order, so a seed always gives the same rig and protocol.
    """
    check_choice(plant, ("single", "two-mass"), "plant")
    rng = np.random.default_rng(seed)

    def log_uniform(lo: float, hi: float) -> float:
        return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))

    model: FullModel | ReducedModel
    if plant == "single":
        f_res = log_uniform(30.0, 400.0)
        zeta = log_uniform(0.02, 0.15)
        mass = log_uniform(0.005, 0.5)
        k = mass * (2 * np.pi * f_res) ** 2
        model = ReducedModel(mass, 2 * zeta * np.sqrt(k * mass), k)
    else:
        model = _random_two_mass(log_uniform)
        f_res = model.modes()[-1].frequency_hz
    fs = float(rng.choice([f for f in (1e3, 2e3, 5e3, 1e4, 2e4, 4e4) if f >= 10 * f_res]))
    latency = rng.uniform(0.0, 3e-3)
    if rng.random() < 0.5:
        latency = round(latency * fs) / fs
    if rng.random() < 0.25:
        latency = 0.0
    pole = float(max(50.0, f_res * log_uniform(1.0, 5.0))) if rng.random() < 0.5 else None
    if pole is not None and pole > 0.4 * fs:
        pole = None
    output = str(rng.choice(["position", "velocity", "acceleration"]))
    highpass, highpass_order = None, 1
    if output != "position" and rng.random() < 0.5:
        highpass = min(log_uniform(5.0, 20.0), f_res / 4)
        highpass_order = int(rng.choice([1, 2]))
    kind = str(rng.choice(EXCITATION_KINDS))
    f_hi = min(4 * f_res, 0.4 * fs)
    f_lo = max(0.5, f_res / 20) if plant == "single" else 0.5
    n_trials = int(rng.choice([3, 5, 10]))
    duration = float(rng.choice([2.0, 4.0]))
    hold = int(max(1, round(fs / (8 * f_hi))))
    noise_rel = log_uniform(0.003, 0.05)
    rig = Rig(plant=model, drive_pole_hz=pole, latency_s=float(latency), output_kind=output,
              highpass_hz=highpass, highpass_order=highpass_order,
              sensor_gain=1.0 / 9.81 if output == "acceleration" else 1.0)
    command = _random_protocol(kind, fs, duration, n_trials, f_lo, f_hi, hold, np.random.default_rng(seed + 7919))
    clean = simulate_rig(rig, command, fs)
    rig = replace(rig, noise_rms=noise_rel * float(np.std(clean)))
    return RigCase(rig=rig, truth=rig_truth(rig), fs_hz=fs, command_n=command, excitation=kind, f_lo_hz=f_lo,
                   f_hi_hz=f_hi, duration_s=duration, hold_samples=hold, periods=4, noise_rel=noise_rel, seed=seed)


def random_accelerometer_rig(seed: int) -> RigCase:
    """Draw a random rig like a commercial haptic master's accelerometer log (deterministic in ``seed``).

    Notes
    -----
    At 5 kHz, five trials of 2 s of random binary drive (a new sign every sample, a new sequence
    per trial), drawn log-uniform: the mode at 100-300 Hz, a single mass-spring-damper (damping
    ratio 0.02-0.1, mass 10 g - 0.3 kg) or a two-mass master held by a hand (half the seeds); an
    accelerometer AC-coupled at 10-30 Hz (order 1 or 2), rolled off by a 2nd-order Butterworth at
    1.5-3 times the mode, with a latency of 1-4 ms; a drive pole at 0.7-2 times the mode; either
    polarity (the sensor's gain negative on half); white output noise of 0.3-3 % of the noise-free
    output's standard deviation.
    """
    rng = np.random.default_rng(10_000 + seed)

    def log_uniform(lo: float, hi: float) -> float:
        return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))

    fs, f_res = 5000.0, log_uniform(100.0, 300.0)
    model: FullModel | ReducedModel
    if rng.random() < 0.5:
        mass, zeta = log_uniform(0.01, 0.3), log_uniform(0.02, 0.1)
        k = mass * (2 * np.pi * f_res) ** 2
        model = ReducedModel(mass, 2 * zeta * np.sqrt(k * mass), k)
    else:
        model = _two_mass_at(log_uniform, f_res)
        f_res = model.modes()[-1].frequency_hz
    rig = Rig(plant=model, drive_pole_hz=f_res * log_uniform(0.7, 2.0), latency_s=rng.uniform(1e-3, 4e-3),
              output_kind="acceleration", sensor_gain=(1.0 if rng.random() < 0.5 else -1.0) / 9.81,
              highpass_hz=log_uniform(10.0, 30.0), highpass_order=int(rng.choice([1, 2])),
              lowpass_hz=f_res * log_uniform(1.5, 3.0), lowpass_order=2)
    noise_rel = log_uniform(0.003, 0.03)
    n, trials = int(2.0 * fs), 5
    command = np.stack([random_binary_wave(n, 1, np.random.default_rng(20_000 + 97 * seed + i))
                        for i in range(trials)])
    rig = replace(rig, noise_rms=noise_rel * float(np.std(simulate_rig(rig, command, fs))))
    return RigCase(rig=rig, truth=rig_truth(rig), fs_hz=fs, command_n=command, excitation="binary", f_lo_hz=0.0,
                   f_hi_hz=fs / 2, duration_s=2.0, hold_samples=1, periods=0, noise_rel=noise_rel, seed=10_000 + seed)


def _two_mass_at(log_uniform, f_struct: float) -> FullModel:
    """A two-mass master held by a hand with its structural mode at ``f_struct``: mm 0.02-0.2 kg, mh
    (0.5-3) mm, hand 100-1000 N/m, transmission damping ratio 0.02-0.06, hand's 0.2-0.6."""
    mm = log_uniform(0.02, 0.2)
    mh = mm * log_uniform(0.5, 3.0)
    ku = log_uniform(100.0, 1000.0)
    mu = mm * mh / (mm + mh)
    km = mu * (2 * np.pi * f_struct) ** 2
    zeta_s, zeta_h = log_uniform(0.02, 0.06), log_uniform(0.2, 0.6)
    return FullModel(mm, mh, km, 2 * zeta_s * np.sqrt(km * mu), ku, 2 * zeta_h * np.sqrt(ku * (mm + mh)))


def _random_protocol(kind: str, fs: float, duration: float, n_trials: int, f_lo: float, f_hi: float,
                     hold: int, rng: np.random.Generator) -> np.ndarray:
    n = round(duration * fs)
    if kind == "binary":
        return np.stack([random_binary_wave(n, hold, rng) for _ in range(n_trials)])
    if kind == "multisine":
        period = n // 4
        bins = multisine_bins(period, fs, f_lo, f_hi)
        one = multisine_wave(period, bins, random_phases(bins.size, rng), periods=4)
    else:
        one = swept_sine_wave(duration, fs, f_lo, f_hi, shape=kind, fade_s=0.01)
    return np.tile(one, (n_trials, 1))


def _random_two_mass(log_uniform) -> FullModel:
    """mm 0.05-0.5 kg, mh (0.3-3) mm, hand 50-1000 N/m, structural mode 30-300 Hz, transmission
    damping ratio 0.01-0.08, hand damping ratio 0.2-0.6 (all log-uniform)."""
    mm = log_uniform(0.05, 0.5)
    mh = mm * log_uniform(0.3, 3.0)
    ku = log_uniform(50.0, 1000.0)
    f_struct = log_uniform(30.0, 300.0)
    mu = mm * mh / (mm + mh)
    km = mu * (2 * np.pi * f_struct) ** 2  # the structural mode for ku << km
    zeta_s, zeta_h = log_uniform(0.01, 0.08), log_uniform(0.2, 0.6)
    return FullModel(mm, mh, km, 2 * zeta_s * np.sqrt(km * mu), ku, 2 * zeta_h * np.sqrt(ku * (mm + mh)))


BAND_TOP = {"single": 4.0, "two-mass": 3.0}  # the reduced model's default band top, times the (structural) mode


def second_mode(plant: FullModel | ReducedModel, f_hz: float, damping_ratio: float, *, at_hz: float,
                level_db: float) -> ReducedModel:
    """A mode at ``f_hz`` beside ``plant`` (:attr:`Rig.parallel_modes`) whose continuous response at
    ``at_hz`` is ``level_db`` relative to the plant's there: |G2(at)| = 10^(level/20) |Gf(at)| with
    G2 = 1/(m2 (w2^2 - w^2 + 2 j zeta w2 w)), which fixes its modal mass m2."""
    w2, w = 2 * np.pi * f_hz, 2 * np.pi * at_hz
    shape = abs(w2**2 - w**2 + 2j * damping_ratio * w2 * w)
    m2 = 1.0 / (10 ** (level_db / 20) * abs(complex(plant.response(at_hz))) * shape)
    return ReducedModel.from_resonance(m2, f_hz, damping_ratio)


def with_unmodelled_dynamics(case: RigCase, *, above: float = 3.0, level_db: float = -30.0,
                             cubic_fraction: float = 0.01) -> RigCase:
    """``case`` with small dynamics a reduced or full model leaves out (deterministic in its seed).

    Notes
    -----
    A second mode at ``above`` times the fit band's top f_top (the reduced model's default band top,
    4 times a single mode, 3 times a two-mass device's structural mode, at most the protocol's
    f_hi), damping ratio 0.01-0.05 (log-uniform), at ``level_db`` there (:func:`second_mode`: at
    -30 dB it bends the band's top by 3 %, its mode by about 0.2 %); and a hardening spring, k3 with
    k3 c_max^2 = ``cubic_fraction`` k, c_max the largest stretch of the linear device's spring over
    the protocol (k the single mode's stiffness, the transmission's for two masses): nowhere in the
    records does the cubic force exceed 1 % of the linear one (:func:`spring_stretch`; at the rms
    stretch instead, a lightly damped mode's peak moves by more than its half-power width where a
    sweep passes it, and the records' outputs change by 30-40 %).
    The output noise is rescaled to the same fraction of the new rig's noise-free output.
    """
    rng = np.random.default_rng(30_000 + case.seed)
    plant = case.rig.plant
    single = isinstance(plant, ReducedModel)
    f_top = min(BAND_TOP["single" if single else "two-mass"] * case.truth.resonance_hz, case.f_hi_hz)
    extra = second_mode(plant, above * f_top, float(np.exp(rng.uniform(np.log(0.01), np.log(0.05)))), at_hz=f_top,
                        level_db=level_db)
    rig = replace(case.rig, parallel_modes=(*case.rig.parallel_modes, extra), noise_rms=0.0)
    stretch = float(np.max(np.abs(spring_stretch(rig, case.command_n, case.fs_hz))))
    k = plant.stiffness if isinstance(plant, ReducedModel) else plant.transmission_stiffness
    rig = replace(rig, cubic_stiffness_n_per_m3=cubic_fraction * k / stretch**2)
    clean = simulate_rig(rig, case.command_n, case.fs_hz)
    rig = replace(rig, noise_rms=case.noise_rel * float(np.std(clean)))
    return replace(case, rig=rig, truth=rig_truth(rig))


def random_actuator_rig(seed: int) -> RigCase:
    """Draw a rig like a 40 kHz electromagnetic actuator's velocity log (deterministic in ``seed``).

    Notes
    -----
    At 40 kHz, five trials of 2 s of random binary drive (a new sign every round(fs / (8 f_hi))
    samples, f_hi = 4 times the mode, a new sequence per trial), seen by a velocity sensor with a
    2nd-order anti-alias low-pass at 8-15 kHz, 1.2 ms of latency; drawn log-uniform: a two-mass
    device whose structural mode lies at 150-350 Hz (damping ratio 0.05-0.12) with its
    antiresonance at 0.4-0.8 times it (the moving mass on a compliant mount: the mount's mode at
    5-20 Hz, damping ratio 0.2-0.6), a drive pole at 2-6 times the mode on half the seeds; white
    output noise of 0.3-3 % of the noise-free output's standard deviation.
    """
    rng = np.random.default_rng(40_000 + seed)

    def log_uniform(lo: float, hi: float) -> float:
        return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))

    fs, f_struct, zeta_s = 40_000.0, log_uniform(150.0, 350.0), log_uniform(0.05, 0.12)
    ratio, mm = log_uniform(0.4, 0.8), log_uniform(0.01, 0.1)
    mh = mm * (1.0 / ratio**2 - 1.0)  # w_a / w_s ~ sqrt(mm / (mm + mh)) with a soft mount
    mu = mm * mh / (mm + mh)
    km = mu * (2 * np.pi * f_struct) ** 2
    ku = (mm + mh) * (2 * np.pi * log_uniform(5.0, 20.0)) ** 2
    bu = 2 * log_uniform(0.2, 0.6) * np.sqrt(ku * (mm + mh))
    plant = FullModel(mm, mh, km, 2 * zeta_s * np.sqrt(km * mu), ku, bu)
    pole = f_struct * log_uniform(2.0, 6.0) if rng.random() < 0.5 else None
    rig = Rig(plant=plant, drive_pole_hz=pole, latency_s=1.2e-3, output_kind="velocity",
              lowpass_hz=log_uniform(8000.0, 15_000.0), lowpass_order=2)
    f_res = plant.modes()[-1].frequency_hz
    f_hi = 4 * f_res
    hold = int(max(1, round(fs / (8 * f_hi))))
    noise_rel = log_uniform(0.003, 0.03)
    n = int(2.0 * fs)
    command = np.stack([random_binary_wave(n, hold, np.random.default_rng(50_000 + 97 * seed + i)) for i in range(5)])
    rig = replace(rig, noise_rms=noise_rel * float(np.std(simulate_rig(rig, command, fs))))
    return RigCase(rig=rig, truth=rig_truth(rig), fs_hz=fs, command_n=command, excitation="binary", f_lo_hz=0.0,
                   f_hi_hz=f_hi, duration_s=2.0, hold_samples=hold, periods=0, noise_rel=noise_rel, seed=40_000 + seed)
