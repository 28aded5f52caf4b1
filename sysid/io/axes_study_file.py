"""The results of ``teleid run-controller --testbed 3-axis --json``: an N-axis study's writer.

Schema ``teleid-controller-study``, version 1, the one-axis study's (:mod:`sysid.io.study_file`),
whose keys it keeps where they mean the same, with the N-axis ones added (null stands for a number
that does not exist):

Always: ``schema``, ``schema_version``, the provenance the caller gives (``tool_version``,
``command``, ``testbed``), ``n_axes``, ``coupling_db`` (the testbed's,
:meth:`sysid.coupled_testbed.CoupledTestbed.coupling_db`), ``wall_normal``,
``cancellation_filter`` (where the coupled filter came from, or null), ``mu``, ``seed``, ``wall``,
``scenario``, ``comm_delay_samples``, ``criterion``; ``predicted_lambda_max`` and
``predicted_frequency_hz`` ({compensator: the generalised Nyquist limit and its frequency}),
``per_axis_predicted_lambda_max`` and ``per_axis_predicted_frequency_hz`` ({compensator: [one per
axis]}: each axis's one-axis limit, the other axes still).

A sweep: ``sweep`` ({lo, hi, n, refine}), ``lambda_max`` ({compensator: the largest stable gain
found}), ``lambda_max_bracket`` ({compensator: [that gain, the smallest unstable one found]}),
``lambda_max_censored``, ``stable`` ({compensator: [bool per gain of the grid]}) and ``failure``
({compensator: {lambda, mode, frequency_hz, max_gap_m, oscillation_rms_m, saturated_share}}).

Single runs: ``lambdas`` ({compensator: gain}), ``saturated_ticks``, ``stable`` ({compensator:
bool, or null when the run is too short for the criterion}) and, when long enough, ``max_gap_m``
and ``oscillation_rms_m``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sysid.io.atomic import json_safe, write_json_atomic
from sysid.io.study_file import STUDY_SCHEMA, STUDY_SCHEMA_VERSION

__all__ = ["axes_study_dict", "write_axes_study"]


def axes_study_dict(result: Any, provenance: dict) -> dict:
    """The JSON object of a :class:`~sysid.teleoperation.coupled_study.AxesStudyResult` (module docstring)."""
    request, names, tb = result.request, result.names, result.testbed
    sc = request.scenario
    pred = result.predicted
    d: dict = {"schema": STUDY_SCHEMA, "schema_version": STUDY_SCHEMA_VERSION, **provenance,
               "n_axes": tb.n_axes, "coupling_db": result.coupling_db, "wall_normal": list(tb.environment.normal),
               "cancellation_filter": result.filter_description or None, "mu": request.mu, "seed": request.seed,
               "wall": "bilateral" if request.bilateral else "unilateral",
               "scenario": {"approach_speed_m_s": sc.approach_speed_m_s, "press_depth_m": sc.press_depth_m,
                            "start_gap_m": sc.start_gap_m, "duration_s": sc.duration_s},
               "comm_delay_samples": tb.loop.comm_delay_samples, "criterion": result.criterion,
               "predicted_lambda_max": {nm: pred[nm].coupled.lambda_max for nm in names},
               "predicted_frequency_hz": {nm: pred[nm].coupled.frequency_hz for nm in names},
               "per_axis_predicted_lambda_max": {nm: [p.lambda_max for p in pred[nm].per_axis] for nm in names},
               "per_axis_predicted_frequency_hz": {nm: [p.frequency_hz for p in pred[nm].per_axis] for nm in names}}
    d.update(_sweep_dict(result) if result.sweep is not None else _runs_dict(result))
    return json_safe(d)


def _sweep_dict(result) -> dict:
    sw, names = result.sweep, result.names
    return {"sweep": {"lo": float(sw.lam_grid[0]), "hi": float(sw.lam_grid[-1]), "n": int(sw.lam_grid.size),
                      "refine": result.request.refine},
            "lambda_max": dict(sw.lambda_max),
            "lambda_max_bracket": {nm: [sw.lambda_max[nm], sw.first_unstable[nm]] for nm in names},
            "lambda_max_censored": dict(sw.censored),
            "stable": {nm: [bool(s) for s in sw.stable[i]] for i, nm in enumerate(names)},
            "failure": {nm: {"lambda": f.lam, "mode": f.mode, "frequency_hz": f.frequency_hz, "max_gap_m": f.max_gap_m,
                             "oscillation_rms_m": f.oscillation_rms_m, "saturated_share": f.saturated_share}
                        for nm, f in sw.failure.items()}}


def _runs_dict(result) -> dict:
    tr, names, v = result.trace, result.names, result.verdict
    d: dict = {"lambdas": {nm: float(tr.lam[i]) for i, nm in enumerate(names)},
               "saturated_ticks": {nm: int(tr.saturated_ticks[i]) for i, nm in enumerate(names)}}
    if v is None:
        d["stable"] = {nm: None for nm in names}
        return d
    d["stable"] = {nm: bool(v.stable[i]) for i, nm in enumerate(names)}
    d["max_gap_m"] = {nm: float(v.max_gap_m[i]) for i, nm in enumerate(names)}
    d["oscillation_rms_m"] = {nm: float(v.oscillation_rms_m[i]) for i, nm in enumerate(names)}
    return d


def write_axes_study(path: Path | str, result: Any, *, provenance: dict, force: bool = False) -> None:
    """Write :func:`axes_study_dict` of ``result`` atomically (refusing to overwrite unless ``force``)."""
    write_json_atomic(path, axes_study_dict(result, provenance), force=force)
