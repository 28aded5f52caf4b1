"""The results of ``teleid run-controller --json``: their writer, their reader, their schema.

Schema ``teleid-controller-study``, version 1 (a JSON object; null stands for a number that does
not exist: no stable gain, no linear prediction, no settling)
-------------------------------------------------------------------------------------------------
Always: ``schema``, ``schema_version``, the provenance the caller gives (``tool_version``,
``command``, ``testbed``), ``cancellation_filter`` (where the filter came from, or null), ``mu``,
``seed``, ``wall`` (``unilateral`` or ``bilateral``), ``scenario`` ({approach_speed_m_s,
press_depth_m, start_gap_m, duration_s}), ``tunings`` ({damping_ns_per_m, command_cutoff_hz,
force_cutoff_hz}), ``comm_delay_ms`` and ``comm_delay_samples`` (the communication delay each way
as simulated: whole ticks), ``criterion`` (the stability criterion in words),
``predicted_lambda_max`` and ``predicted_frequency_hz`` ({compensator: value}; null for the
passivity compensators, which have no linear prediction), ``notes`` and ``warnings`` (lists of
text), and ``units`` (:data:`STUDY_UNITS`: the gains are dimensionless, N of force fed back per N
sensed; positions in m, forces in N, times in s, energies in J).

A sweep (``--sweep``): ``sweep`` ({lo, hi, step, n}), ``lambda_max`` ({compensator: the largest
gain stable in every strike below an unstable one, bisected between the grid's points,
:mod:`sysid.teleoperation.limit_search`}), ``lambda_max_censored`` ({compensator: true when the
grid's top was stable}), ``stable`` ({compensator: [bool per gain]}, the grid's strike) and
``failure`` ({compensator: {lambda, mode, frequency_hz, max_gap_m, oscillation_rms_m,
saturated_share, growth_rate_per_s}} of the unstable gain just above the limit); also
``lambda_max_bracket`` ({compensator: [stable, unstable]}: the limit's bracket, null for an end
not found), ``stable_again`` ({compensator: [gains stable in every strike above the bracket]}:
stability not monotonic in the gain), ``growth_rate_per_s`` ({compensator: [the envelope's growth
rate per gain]}) and ``search`` ({duration_s: the runs as simulated, crossing_hz: the slowest
predicted crossing the criterion watched for, strikes, resolution}).

Single runs: ``lambda`` (the common gain, or null), ``lambdas`` ({compensator: gain}), ``fault``,
``saturated_ticks``, ``stable`` ({compensator: bool, or null when the run is too short for the
criterion}) and, when long enough, ``max_gap_m`` and ``oscillation_rms_m``.

A delay sweep (``--delay-sweep``): ``delay_sweep`` ({lo, hi, step, delays_ms, delay_samples}),
``lambda_max_vs_delay`` ({compensator: [[delay_ms, lambda_max], ...]}), ``lambda_max_vs_delay_censored``
({compensator: [bool per delay]}), ``predicted_lambda_max_vs_delay`` (the same shape, for the
linear compensators), ``lambda_max_vs_delay_stable_again`` ({compensator: [[delay_ms, [gains]],
...]}) and, in ``delay_sweep``, ``duration_s`` (the runs as simulated at each delay).

The price (with transparency): ``transparency_lambda``, ``transparency`` ({compensator:
{tracking_rms_error_m, tracking_rms_error_ratio, tracking_lag_s, felt_hf_share,
displayed_hf_share}}, on the noise-free testbed), ``transparency_contact`` ({compensator: {lambda,
force_error_rms, settling_s, dissipated_j, stable}} at ``transparency_lambda``, on the testbed as
simulated) and, after a sweep, ``transparency_at_lambda_max`` (the same at each compensator's
largest stable gain).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sysid.errors import InputError
from sysid.io.atomic import json_safe, read_json, write_json_atomic

__all__ = ["MAX_STUDY_BYTES", "STUDY_SCHEMA", "STUDY_SCHEMA_VERSION", "STUDY_UNITS", "read_study", "study_dict",
           "write_study"]

STUDY_SCHEMA = "teleid-controller-study"


STUDY_SCHEMA_VERSION = 1


MAX_STUDY_BYTES = 64 * 1024 * 1024  # a study is kilobytes (a long delay sweep: a few hundred)


# The units of a study's figures (the simulator's: a linear axis in SI units).
STUDY_UNITS = {"lambda": "1", "mu": "1", "position": "m", "force": "N", "time": "s", "frequency": "Hz",
               "energy": "J", "force_error_rms": "1", "share": "1"}


def study_dict(result: Any, provenance: dict) -> dict:
    """The JSON object of a :class:`~sysid.teleoperation.controller_study.StudyResult` (module docstring).

    Parameters
    ----------
    result : StudyResult
    provenance : dict
        ``tool_version``, ``command`` and ``testbed`` (where the testbed came from).
    """
    request, names, tb = result.request, result.names, result.testbed
    sc = request.scenario
    d: dict = {"schema": STUDY_SCHEMA, "schema_version": STUDY_SCHEMA_VERSION, **provenance,
               "cancellation_filter": None if result.cancellation is None else result.cancellation.description,
               "mu": request.mu, "seed": request.seed, "wall": "bilateral" if request.bilateral else "unilateral",
               "scenario": {"approach_speed_m_s": sc.approach_speed_m_s, "press_depth_m": sc.press_depth_m,
                            "start_gap_m": sc.start_gap_m, "duration_s": sc.duration_s},
               "tunings": vars(request.tunings).copy(),
               "comm_delay_ms": 1e3 * tb.loop.comm_delay_samples / tb.loop.rate_hz,
               "comm_delay_samples": tb.loop.comm_delay_samples, "criterion": result.criterion,
               "predicted_lambda_max": {nm: _lim(result, nm, "lambda_max") for nm in names},
               "predicted_frequency_hz": {nm: _lim(result, nm, "frequency_hz") for nm in names},
               "notes": list(result.notes), "warnings": list(result.warnings), "units": dict(STUDY_UNITS)}
    d.update(_sweep_dict(result) if result.sweep is not None else _runs_dict(result))
    if result.delay_sweep is not None:
        d.update(_delay_dict(result))
    if result.transparency is not None:
        d.update(_price_dict(result))
    return json_safe(d)


def _lim(result, name: str, key: str):
    p = result.predicted.get(name)
    return None if p is None else getattr(p, key)


def _grid(values) -> dict:
    return {"lo": float(values[0]), "hi": float(values[-1]),
            "step": float(values[1] - values[0]) if len(values) > 1 else 0.0}


def _sweep_dict(result) -> dict:
    res, names = result.sweep, result.names
    return {"sweep": {**_grid(res.lam_grid), "n": int(res.lam_grid.size)},
            "lambda_max": {nm: res.lambda_max[nm] for nm in names},
            "lambda_max_censored": {nm: res.censored[nm] for nm in names},
            "stable": {nm: [bool(s) for s in res.stable[i]] for i, nm in enumerate(names)},
            "failure": {nm: {"lambda": f.lam, "mode": f.mode, "frequency_hz": f.frequency_hz,
                             "max_gap_m": f.max_gap_m, "oscillation_rms_m": f.oscillation_rms_m,
                             "saturated_share": f.saturated_share, "growth_rate_per_s": f.growth_rate_per_s}
                        for nm, f in res.failure.items()},
            "lambda_max_bracket": {nm: list(res.bracket[nm]) for nm in names},
            "stable_again": {nm: list(res.stable_again[nm]) for nm in names},
            "growth_rate_per_s": {nm: [float(r) for r in res.growth_rate_per_s[i]] for i, nm in enumerate(names)},
            "search": {"duration_s": res.duration_s, "crossing_hz": res.crossing_hz, "strikes": res.strikes,
                       "resolution": res.resolution}}


def _runs_dict(result) -> dict:
    tr, names, gains, v = result.trace, result.names, result.gains, result.verdict
    lams = [gains[nm] for nm in names]
    d = {"lambda": lams[0] if all(g == lams[0] for g in lams) else None,
         "lambdas": {nm: gains[nm] for nm in names},
         "fault": {nm: bool(tr.fault[i]) for i, nm in enumerate(names)},
         "saturated_ticks": {nm: int(tr.saturated_ticks[i]) for i, nm in enumerate(names)}}
    if v is None:
        d["stable"] = {nm: None for nm in names}
    else:
        d["stable"] = {nm: bool(v.stable[i]) for i, nm in enumerate(names)}
        d["max_gap_m"] = {nm: float(v.max_gap_m[i]) for i, nm in enumerate(names)}
        d["oscillation_rms_m"] = {nm: float(v.oscillation_rms_m[i]) for i, nm in enumerate(names)}
    return d


def _delay_dict(result) -> dict:
    ds, delays = result.delay_sweep, result.request.delay_sweep_ms
    ms = list(ds.delay_ms)
    return {"delay_sweep": {**_grid(delays), "delays_ms": ms, "delay_samples": list(ds.delay_samples),
                            "duration_s": list(ds.duration_s)},
            "lambda_max_vs_delay": {nm: [[d, lam] for d, lam in zip(ms, v)] for nm, v in ds.lambda_max.items()},
            "lambda_max_vs_delay_censored": {nm: list(v) for nm, v in ds.censored.items()},
            "predicted_lambda_max_vs_delay": {nm: [[d, lam] for d, lam in zip(ms, v)]
                                              for nm, v in ds.predicted.items()},
            "lambda_max_vs_delay_stable_again": {nm: [[d, list(g)] for d, g in zip(ms, v)]
                                                 for nm, v in ds.stable_again.items()}}


def _figures(f) -> dict:
    return {"lambda": f.lam, "force_error_rms": f.force_error_rms, "settling_s": f.settling_s,
            "dissipated_j": f.dissipated_j, "stable": f.stable}


def _price_dict(result) -> dict:
    d = {"transparency_lambda": result.request.transparency_lambda,
         "transparency": {nm: vars(t).copy() for nm, t in result.transparency.items()},
         "transparency_contact": {nm: _figures(f) for nm, f in result.contact.items()}}
    if result.contact_at_limit is not None:
        d["transparency_at_lambda_max"] = {nm: _figures(f) for nm, f in result.contact_at_limit.items()}
    return d


def write_study(path: Path | str, result: Any, *, provenance: dict, force: bool = False) -> None:
    """Write :func:`study_dict` of ``result`` atomically (refusing to overwrite unless ``force``)."""
    write_json_atomic(path, study_dict(result, provenance), force=force)


def read_study(path: Path | str) -> dict:
    """A results file written by :func:`write_study`, checked for its schema and version.

    Raises
    ------
    InputError
        The file is missing, not JSON, another schema or version, or lacks ``lambda_max`` or
        ``lambdas`` (neither a sweep's nor single runs').
    """
    d = read_json(path, what="run-controller results", max_bytes=MAX_STUDY_BYTES)
    if not isinstance(d, dict) or d.get("schema") != STUDY_SCHEMA:
        got = d.get("schema") if isinstance(d, dict) else type(d).__name__
        raise InputError(f"{path}: schema is {got!r}, expected {STUDY_SCHEMA!r}")
    if d.get("schema_version") != STUDY_SCHEMA_VERSION:
        raise InputError(f"{path}: schema_version {d.get('schema_version')!r} is not supported "
                         f"(this teleid reads {STUDY_SCHEMA_VERSION})")
    if "lambda_max" not in d and "lambdas" not in d:
        raise InputError(f"{path}: holds neither a sweep's 'lambda_max' nor single runs' 'lambdas'")
    return d
