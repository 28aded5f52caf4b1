"""What a simulated rig's device truly is, and what an exported filter truly does to it: the helpers of
the figure tests (issue 24), independent of teleid's estimators.

The true device is the rig's plant (and its parallel modes) behind the rig's drive (latency, drive
pole, drive roll-off: every force the loop commands meets them), as the loop's own encoder sees it:
its exact sampled response, the force held over each period (:meth:`sysid.chain.Chain.response` of
the true chain, the parallel modes added by superposition), in the log's units: times the size of
the sensor's gain, which the user does not declare (:func:`tests.conftest.known_sensor`), so that
the fitted model carries it (an accelerometer in g: the model's position is in g s^2), while the
sign is the chain's polarity, never the filter's. The exported filter is the one
``teleid export`` makes of the MODEL.json ``teleid fit`` writes (:func:`model_filter` of the file
read back). Its true attenuation at f is the paper's Fig. 11 from exact responses,
|G(f)| / |G(f) - H(f)|, G the true device, H the filter's response; the figure is its median over
0.8-1.25 times the true (structural) mode, on 401 points.
"""

from __future__ import annotations

import json

import numpy as np

from sysid.cancellation.filter_design import model_filter
from sysid.chain import Chain, Delay, DrivePole, DriveRolloff, Factor
from sysid.errors import ParameterError
from sysid.io.model_file import ModelFile, model_document, model_from_dict
from sysid.sampled import filter_response

MODE_BAND = (0.8, 1.25)  # the verdict's band around the mode, times the true resonance


def device_chain(rig, *extra: Factor) -> Chain:
    """The true device's chain: the rig's latency as the device's delay, its drive pole and roll-off,
    and ``extra`` factors the device has in the world where a shape the log shows is its own."""
    factors: list[Factor] = [Delay(rig.latency_s)] if rig.latency_s else []
    factors += [DrivePole(rig.drive_pole_hz)] if rig.drive_pole_hz else []
    factors += [DriveRolloff(rig.drive_rolloff_hz, rig.drive_rolloff_damping)] if rig.drive_rolloff_hz else []
    return Chain(tuple(factors) + extra)


def device_response(rig, f_hz, fs_hz: float, chain: Chain | None = None) -> np.ndarray:
    """The true device's exact sampled position response through ``chain`` (default
    :func:`device_chain`), the parallel modes added (superposition holds for the sampled response),
    in the log's units per newton (module docstring)."""
    chain = device_chain(rig) if chain is None else chain
    out = chain.response(rig.plant, f_hz, fs_hz)
    for mode in rig.parallel_modes:
        out = out + chain.response(mode, f_hz, fs_hz)
    return abs(rig.sensor_gain) * out


def model_file(result) -> ModelFile:
    """The MODEL.json ``teleid fit`` writes of ``result``, read back as ``teleid export`` reads it."""
    return model_from_dict(json.loads(json.dumps(model_document(result, provenance={}))))


def true_attenuation(model: ModelFile, device, f_res_hz: float, fs_hz: float) -> float:
    """Median over 0.8-1.25 f_res of |G| / |G - H| (module docstring); ``device`` maps frequencies [Hz]
    to the true device's response; nan where ``teleid export`` refuses the filter (a pole the float64
    coefficients put on or outside the unit circle): nothing runs, so nothing is attenuated."""
    f = np.linspace(MODE_BAND[0] * f_res_hz, MODE_BAND[1] * f_res_hz, 401)
    try:
        filt = model_filter(model, fs_hz)
    except ParameterError:
        return float("nan")
    G = device(f)
    return float(np.median(np.abs(G) / np.abs(G - filter_response(filt.b, filt.a, f, fs_hz))))
