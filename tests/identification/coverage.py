"""The devices of the coverage test (issue 24): what the paper's protocol meets on a real master.

Each device is logged by its motor encoder (1 um counts) while it plays the paper's sweep (3 s, 200
-> 0.1 Hz at 5 kHz, :func:`sysid.identification.excitation.swept_sine`) five times, through a DAC
of 5 mN steps with 3 mN rms of actuator noise, 0-2 samples late, with Coulomb friction of 0.5-3 %
of the sweep's 1 N at the motor (:class:`sysid.simulated_rig.Rig`): 20 single modes (10-50 Hz,
damping ratio 0.02-0.15, 0.02-0.5 kg, simulated in substeps) and 10 two-mass masters held by a hand
(structural mode 40-120 Hz, damping ratio 0.01-0.06; motor 0.05-0.3 kg, handle 0.3-3 times it, a
hand of 100-1000 N/m with damping ratio 0.2-0.6 and 10 um rms of drift; the master's RK4 path),
all drawn log-uniform from their own seeds.

The truth of a fitted figure is the device's linear part, what the model describes: the mass,
spring and viscous damper of a single mode (its resonance sqrt(k/m)/2 pi and damping ratio
b / (2 sqrt(k m)) from them), the six parameters of a two-mass master and the undamped natural
frequencies of its two modes (:meth:`sysid.models.FullModel.modes`). The friction is not in any
model: the equivalent damping it adds where the sweep passes the mode is an error of the model,
which the stated uncertainties must include for 2 sigma to cover the truth.
"""

from __future__ import annotations

import numpy as np

from sysid.models import FullModel, ReducedModel
from sysid.simulated_rig import Rig

FS = 5000.0  # the paper's sweep's rate [Hz]


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def _chain(rng: np.random.Generator) -> dict:
    return {"coulomb_friction_n": _log_uniform(rng, 0.005, 0.03), "force_resolution_n": 0.005,
            "actuator_noise_n": 0.003, "resolution": 1e-6, "latency_s": int(rng.integers(0, 3)) / FS}


def single_mode_device(seed: int) -> Rig:
    rng = np.random.default_rng(80_000 + seed)
    f, zeta, mass = _log_uniform(rng, 10.0, 50.0), _log_uniform(rng, 0.02, 0.15), _log_uniform(rng, 0.02, 0.5)
    return Rig(plant=ReducedModel.from_resonance(mass, f, zeta), **_chain(rng))


def two_mass_device(seed: int) -> Rig:
    rng = np.random.default_rng(90_000 + seed)
    mm = _log_uniform(rng, 0.05, 0.3)
    mh = mm * _log_uniform(rng, 0.3, 3.0)
    ku = _log_uniform(rng, 100.0, 1000.0)
    mu = mm * mh / (mm + mh)
    km = mu * (2 * np.pi * _log_uniform(rng, 40.0, 120.0)) ** 2
    zeta_s, zeta_h = _log_uniform(rng, 0.01, 0.06), _log_uniform(rng, 0.2, 0.6)
    plant = FullModel(mm, mh, km, 2 * zeta_s * np.sqrt(km * mu), ku, 2 * zeta_h * np.sqrt(ku * (mm + mh)))
    return Rig(plant=plant, drift_m=1e-5, **_chain(rng))


def devices():
    """(name, rig) of the 30 devices (module docstring)."""
    for seed in range(20):
        yield f"single{seed:02d}", single_mode_device(seed)
    for seed in range(10):
        yield f"twomass{seed:02d}", two_mass_device(seed)


def frequency_response(name: str, rig: Rig):
    """The thinned ETFE ``teleid fit`` makes of the device's five sweeps (its noise seeded by ``name``)."""
    import zlib

    from sysid.identification.etfe import etfe, thin_response
    from sysid.identification.excitation import SweepDesign, swept_sine
    from sysid.simulated_rig import simulate_rig

    exc = swept_sine(SweepDesign())
    F = np.tile(exc.force_n, (5, 1))
    y = simulate_rig(rig, F, exc.sample_rate_hz, rng=np.random.default_rng(zlib.crc32(name.encode())))
    return thin_response(etfe(F, y, exc.sample_rate_hz))


def scored(rig: Rig, result) -> list[tuple[str, float, float, float]]:
    """(figure, estimate, 1-sigma, truth) of every figure a coverage counts (module docstring): the
    reduced model's mass, damping, stiffness, resonance and damping ratio on a single mode; on a
    two-mass master the full model's six parameters and two modes where it was fitted as two
    masses (a model, its structure supported by the data, two modes), else nothing."""
    rows = []
    if isinstance(rig.plant, ReducedModel):
        red, truth = result.reduced, rig.plant
        rows += [(k, getattr(red.model, k), red.uncertainties[k], getattr(truth, k))
                 for k in ("mass", "damping", "stiffness")]
        rows.append(("resonance_hz", red.model.resonance_hz, red.resonance_uncertainty_hz, truth.resonance_hz))
        rows.append(("damping_ratio", red.model.damping_ratio, red.damping_ratio_uncertainty, truth.damping_ratio))
    else:
        full = result.full
        if full.model is not None and full.structure_supported and len(full.resonances_hz) == 2:
            rows += [(k, v, full.uncertainties[k], getattr(rig.plant, k)) for k, v in full.model.parameters().items()]
            rows += [(f"mode {i + 1} [Hz]", f, s, t) for i, (f, s, t) in
                     enumerate(zip(full.resonances_hz, full.resonance_uncertainties_hz, rig.plant.resonances_hz(),
                                   strict=True))]
    return [(n, float(e), float(s), float(t)) for n, e, s, t in rows]
