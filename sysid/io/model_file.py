"""``MODEL.json``, the file ``teleid fit`` writes: its schema, its writer and its validating reader.

Schema ``teleid-model``, version 1 (written by :func:`model_document`, read by :func:`load_model`)::

    {"schema": "teleid-model", "schema_version": 1, "units": {...}, "sample_rate_hz": F,
     "full": {"parameters": {motor_mass, handle_mass, transmission_stiffness,
                             transmission_damping, user_stiffness, user_damping},
              "uncertainties": {...}, "resonances_hz": [...], "band_hz": [lo, hi],
              "quality": {...}} or null,
     "reduced": {"parameters": {mass, damping, stiffness}, "resonance_hz": F,
                 "band_hz": [lo, hi],
                 "tuned_for_loop": null or {"prewarp_hz": null or F, ...}} or null,
     "etfe": {...}, "full_verdict": {"supported": bool, "message": str},
     "loop": {"rate_hz": F, "delay_samples": N}            (optional),
     "provenance": {...}}

Both model sections may also carry the measurement chain the fit found between the force command
and the logged output (:class:`sysid.chain.Chain`), all optional (a model made by hand
need not state them; absent, a factor is not there): the device's ``delay_s`` and
``delay_uncertainty_s`` [s], ``drive_pole_hz`` and ``drive_pole_uncertainty_hz`` (null: no drive
pole), ``drive_rolloff`` (null or ``{"hz": F, "damping_ratio": Z}``); the sensor's
``sensor_highpass`` and ``sensor_lowpass`` (each null or ``{"hz": F, "order": 1|2}``),
``sensor_latency_s``, ``sensor_gain`` and ``polarity`` (1 or -1), never part of the filter; and
``quality.verdict`` (one of :data:`VERDICTS`) with ``quality.reason`` (absent: no verdict).

``teleid fit`` writes besides: ``structure`` (the fitted factors, e.g. ``"reduced+delay+pole"``),
``delay_detected`` (the delay was added because held-out records showed it), ``chain_uncertainties``
(1-sigma of every fitted chain parameter), ``at_bound`` (parameters the data pushed to a bound:
name -> ``{"side", "bound"}``), ``heldout`` (the prediction of held-out records:
``{method, n_records, chi2, chi2_ceiling, systematic, band_hz, attenuation, attenuation_median,
ceiling, ceiling_median, noise_limited, readings, estimator}``, :mod:`sysid.identification.heldout`:
``attenuation_median`` the headline, over the held-out records (each against its own fold model,
combined by power) under the worse reading, ``attenuation`` each record's own, ``ceiling_median``
the noise ceiling, ``readings`` every reading's ``{reading, attenuation_median}``, ``estimator``
``{method, resolution_hz, averages}``), ``tried`` (every structure fitted, label -> its held-out
chi2), ``quality.{chi_rms, chi_median, coherence_median, n_bins}`` and the verdict rule's own
numbers (``order_gain``, ``sign_violations``), ``full.resonance_uncertainties_hz``,
``reduced.{resonance_uncertainty_hz, damping_ratio_uncertainty, band_reason, antiresonance}``
(``antiresonance``: null for Eq. 7, else ``{"hz", "damping_ratio", "leak_hz"}``, part of the filter),
``full_verdict.{verdict, reason}``, and at the top ``sensor`` (what ``--sensor`` declared, or null)
and ``polarity_source`` (``"declared"`` or ``"data"``). They are kept in
:attr:`ModelFile.full_quality` / :attr:`ModelFile.reduced_quality` and :attr:`ModelFile.raw`.

``reduced.filter_method`` (``"tustin"`` or ``"zoh"``) is the discretisation the fit compared with
the data and therefore the one of the exported filter
(:meth:`sysid.chain.Chain.filter`): Tustin for the bare model, the
exact sampled chain for a fitted delay (also one fitted at zero), drive pole or roll-off. Absent (a
model made by hand), Tustin when the filter carries no delay, drive pole or roll-off, else the
sampled chain.

This module is the one owner of the format: :func:`model_document` writes what ``teleid fit``
found, :func:`model_dict` a minimal model made by hand, :func:`model_from_dict` reads both;
``tuned_for_loop.prewarp_hz`` is the Tustin prewarp of the filter ``teleid fit --loop`` tuned for,
which ``teleid export`` compares with its own.

A model file may come from anywhere, so reading is defensive: every problem raises one
:class:`~sysid.errors.InputError` whose one-line message names the file and the field
(``MODEL.json: reduced.parameters.mass = 0 must be positive``). Physical parameters must be finite
and strictly positive: a zero or negative mass, damping or stiffness has no physical meaning in
Fig. 7 and would give the cancellation filter a pole on or outside the unit circle. Keys outside the
contract are kept in :attr:`ModelFile.raw` and otherwise ignored.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sysid.chain import Chain
from sysid.checks import (
    check_band,
    check_choice,
    check_number,
    check_positive,
    check_prewarp,
    check_rate,
)
from sysid.errors import InputError, ParameterError
from sysid.frequency_response import INTERSAMPLE
from sysid.io.atomic import json_safe
from sysid.models import FULL_PARAMETER_NAMES, REDUCED_PARAMETER_NAMES, FullModel, ReducedModel
from sysid.sampled import CANCELLATION_METHODS

__all__ = [
    "DEFAULT_UNITS",
    "CoupledModelFile",
    "coupled_model_dict",
    "coupled_model_document",
    "coupled_model_from_dict",
    "is_coupled_model",
    "read_coupled_model",
    "MAX_MODEL_BYTES",
    "MODEL_SCHEMA",
    "MODEL_SCHEMA_VERSION",
    "ROTARY_UNITS",
    "LoopSpec",
    "ModelFile",
    "load_model",
    "chain_dict",
    "model_dict",
    "model_document",
    "model_from_dict",
    "units_for_log",
    "VERDICTS",
]

MODEL_SCHEMA = "teleid-model"


MODEL_SCHEMA_VERSION = 1

# quality.verdict of a model: explains the data within their uncertainty ("good"), has the right
# structure but a misfit beyond it ("poor"), or is not supported by the data ("unsupported").
VERDICTS = ("good", "poor", "unsupported")


DEFAULT_UNITS = {"position": "m", "force": "N", "mass": "kg", "stiffness": "N/m", "damping": "N s/m",
                 "frequency": "Hz", "time": "s"}


MAX_MODEL_BYTES = 16 * 1024 * 1024  # a model file is a few kB; refuse to parse anything huge


@dataclass(frozen=True)
class LoopSpec:
    """The servo loop a model was identified or tuned for (MODEL.json ``loop``)."""

    rate_hz: float
    delay_samples: int

    def to_dict(self) -> dict:
        return {"rate_hz": float(self.rate_hz), "delay_samples": int(self.delay_samples)}


@dataclass(frozen=True)
class ModelFile:
    """A validated MODEL.json.

    Attributes
    ----------
    full, reduced : FullModel or None, ReducedModel or None
        The fitted full model (Fig. 7a) and the cancellation model (Fig. 7b, Eq. 7); at least one
        is present.
    sample_rate_hz : float
        Sample rate of the logs the model was fitted to [Hz].
    loop : LoopSpec or None
        The servo loop recorded in the file, if any.
    band_hz : tuple (lo, hi) or None
        The band of interest: the reduced model's ``band_hz`` if given, else the full model's.
    full_band_hz, reduced_band_hz : tuple or None
        The bands each model was fitted over [Hz].
    resonances_hz : tuple of float
        The full model's resonances as written (ascending), else computed from its parameters.
    full_chain, reduced_chain : Chain
        The chain fitted with each model (no factor when absent; the reduced model's antiresonance
        is its chain's).
    reduced_filter_method : {"tustin", "zoh"} or None
        How the reduced model runs as the cancellation filter (``reduced.filter_method``; absent,
        "tustin" when the filter carries no delay, drive pole or roll-off, else "zoh"). None without
        a reduced model.
    full_verdict, reduced_verdict : str or None
        ``quality.verdict`` of each model (:data:`VERDICTS`); None when the file has none.
    full_quality, reduced_quality : dict
        Each model's ``quality`` section as written (empty when absent).
    intersample : {"zoh", "bl"}
        How the fit sampled the model (``etfe.intersample``): "zoh" (force held over each period,
        the default) or "bl" (band-limited input: the continuous response).
    tuned_for_loop : bool
        The reduced model was tuned to a contact loop (``teleid fit --loop``) rather than fitted.
    tuned_prewarp_hz : float or None
        The Tustin prewarp of the filter that tuning evaluated (``reduced.tuned_for_loop.prewarp_hz``;
        None without prewarp): the filter to export.
    source : str
        The file name, for messages.
    raw : dict
        The parsed JSON object, unchanged.
    """

    full: FullModel | None
    reduced: ReducedModel | None
    sample_rate_hz: float
    loop: LoopSpec | None = None
    band_hz: tuple[float, float] | None = None
    full_band_hz: tuple[float, float] | None = None
    reduced_band_hz: tuple[float, float] | None = None
    resonances_hz: tuple[float, ...] = ()
    full_chain: Chain = field(default_factory=Chain)
    reduced_chain: Chain = field(default_factory=Chain)
    reduced_filter_method: str | None = None
    full_verdict: str | None = None
    reduced_verdict: str | None = None
    full_quality: dict = field(default_factory=dict)
    reduced_quality: dict = field(default_factory=dict)
    intersample: str = "zoh"
    tuned_for_loop: bool = False
    tuned_prewarp_hz: float | None = None
    source: str = "model"
    units: dict = field(default_factory=lambda: dict(DEFAULT_UNITS))
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def settled(self) -> frozenset:
        """The SENSOR.json keys the fit was given (MODEL.json ``sensor``): the factors whose role they
        settle (:meth:`sysid.chain.Chain.readings`) are not questioned."""
        from sysid.io.sensor_file import SETTLING_KEYS

        sensor = self.raw.get("sensor") or {}
        return frozenset(k for k in SETTLING_KEYS if k in sensor)

    @property
    def structural_resonance_hz(self) -> float | None:
        """The structural (highest) mode of the full model, else the reduced model's resonance."""
        if self.resonances_hz:
            return float(self.resonances_hz[-1])
        if self.reduced is not None and self.reduced.resonance_hz > 0:
            return self.reduced.resonance_hz
        return None


def load_model(path: Path | str) -> ModelFile:
    """Read and validate a MODEL.json file.

    Parameters
    ----------
    path : path
        The file written by ``teleid fit``.

    Returns
    -------
    ModelFile

    Raises
    ------
    InputError
        A missing, empty, binary, malformed or out-of-contract file; the message names the file
        and the field.

    Examples
    --------
    >>> import json
    >>> import tempfile
    >>> from pathlib import Path
    >>> from sysid.io.model_file import load_model, model_dict
    >>> from sysid.models import ReducedModel
    >>> from sysid.testbed import DEFAULT_TESTBED
    >>> path = Path(tempfile.mkdtemp()) / "model.json"
    >>> doc = model_dict(DEFAULT_TESTBED.master_model(), ReducedModel(0.12, 5.4, 24_500.0), sample_rate_hz=5000.0)
    >>> _ = path.write_text(json.dumps(doc))
    >>> mf = load_model(path)
    >>> round(mf.structural_resonance_hz, 1), mf.reduced.mass, mf.tuned_for_loop
    (72.0, 0.12, False)
    """
    from sysid.io.atomic import read_json

    d = read_json(path, what="model", max_bytes=MAX_MODEL_BYTES)
    return model_from_dict(d, source=str(path))


def model_from_dict(d, *, source: str = "model") -> ModelFile:
    """Validate a parsed MODEL.json object (see the module docstring); ``source`` names it in errors."""
    if not isinstance(d, dict):
        raise InputError(f"{source}: expected a JSON object at the top level, got {type(d).__name__}")
    schema = d.get("schema")
    if schema != MODEL_SCHEMA:
        raise InputError(f"{source}: schema is {schema!r}, expected {MODEL_SCHEMA!r}")
    version = d.get("schema_version")
    if isinstance(version, bool) or version != MODEL_SCHEMA_VERSION:
        raise InputError(
            f"{source}: schema_version {version!r} is not supported (expected {MODEL_SCHEMA_VERSION})"
        )
    if is_coupled_model(d):
        raise InputError(f"{source}: a {d['n_axes']}-axis coupled model; this command reads one-axis models "
                         "(sysid.io.model_file.read_coupled_model reads it)")
    if "sample_rate_hz" not in d:
        raise InputError(f"{source}: missing key 'sample_rate_hz'")
    fs = check_rate(d["sample_rate_hz"], f"{source}: sample_rate_hz", error=InputError)
    for key in ("full", "reduced"):
        if key not in d:
            raise InputError(f"{source}: missing section {key!r} (write null when that model was not fitted)")
    full = None if d["full"] is None else _full_section(_section(d["full"], "full", source), fs, source)
    reduced = None if d["reduced"] is None else _reduced_section(_section(d["reduced"], "reduced", source), fs,
                                                                   source)
    if full is None and reduced is None:
        raise InputError(f"{source}: holds neither a full nor a reduced model (both sections are null)")
    loop = None if d.get("loop") is None else _loop_section(_section(d["loop"], "loop", source), source)
    tuning = None if reduced is None else reduced.tuning
    full_band = None if full is None else full.band_hz
    reduced_band = None if reduced is None else reduced.band_hz
    intersample = "zoh"
    etfe_sec = d.get("etfe")
    if isinstance(etfe_sec, dict) and etfe_sec.get("intersample") is not None:
        intersample = check_choice(etfe_sec["intersample"], INTERSAMPLE, f"{source}: etfe.intersample",
                                   error=InputError)
    return ModelFile(
        units=_units(d.get("units"), source),
        full=None if full is None else full.model,
        reduced=None if reduced is None else reduced.model,
        sample_rate_hz=fs,
        loop=loop,
        band_hz=reduced_band or full_band,
        full_band_hz=full_band,
        reduced_band_hz=reduced_band,
        resonances_hz=() if full is None else full.resonances_hz,
        full_chain=Chain() if full is None else full.chain,
        reduced_chain=Chain() if reduced is None else reduced.chain,
        reduced_filter_method=None if reduced is None else reduced.filter_method,
        full_verdict=None if full is None else full.verdict,
        reduced_verdict=None if reduced is None else reduced.verdict,
        full_quality={} if full is None else full.quality,
        reduced_quality={} if reduced is None else reduced.quality,
        intersample=intersample,
        tuned_for_loop=tuning is not None,
        tuned_prewarp_hz=None if tuning is None else _tuned_prewarp(tuning, loop, source),
        source=source,
        raw=d,
    )


@dataclass(frozen=True)
class _FullSection:
    model: FullModel
    band_hz: tuple[float, float] | None
    resonances_hz: tuple[float, ...]
    chain: Chain
    verdict: str | None
    quality: dict


@dataclass(frozen=True)
class _ReducedSection:
    model: ReducedModel
    band_hz: tuple[float, float] | None
    tuning: dict | None
    chain: Chain
    verdict: str | None
    quality: dict
    filter_method: str


def _chain(sec: dict, name: str, source: str) -> Chain:
    """The section's measurement chain (every key optional: absent, the factor is not there)."""
    try:
        return Chain.from_dict(sec, where=f"{name}.")
    except ParameterError as exc:
        raise InputError(f"{source}: {exc}") from None


def _quality(sec: dict, name: str, source: str) -> tuple[str | None, dict]:
    """(quality.verdict or None, the quality section) of a model section."""
    quality = sec.get("quality")
    if quality is None:
        return None, {}
    quality = _section(quality, f"{name}.quality", source)
    verdict = quality.get("verdict")
    if verdict is not None:
        verdict = check_choice(verdict, VERDICTS, f"{source}: {name}.quality.verdict", error=InputError)
    return verdict, quality


def _full_section(sec: dict, fs_hz: float, source: str) -> _FullSection:
    model = FullModel(**_parameters(sec, "full", FULL_PARAMETER_NAMES, source))
    if "resonances_hz" in sec:
        resonances = _resonances(sec["resonances_hz"], "full.resonances_hz", source)
    else:
        resonances = tuple(model.resonances_hz())
    verdict, quality = _quality(sec, "full", source)
    return _FullSection(model, _band(sec, "full", source, fs_hz), resonances, _chain(sec, "full", source), verdict,
                        quality)


def _reduced_section(sec: dict, fs_hz: float, source: str) -> _ReducedSection:
    model = ReducedModel(**_parameters(sec, "reduced", REDUCED_PARAMETER_NAMES, source))
    band = _band(sec, "reduced", source, fs_hz)
    if sec.get("resonance_hz") is not None:
        _finite(sec["resonance_hz"], "reduced.resonance_hz", source)
    tuning = None
    if sec.get("tuned_for_loop") is not None:
        tuning = _section(sec["tuned_for_loop"], "reduced.tuned_for_loop", source)
    verdict, quality = _quality(sec, "reduced", source)
    chain = _chain(sec, "reduced", source)
    method = chain.device().filter_method  # a model made by hand: the filter's own chain decides
    if sec.get("filter_method") is not None:
        method = check_choice(sec["filter_method"], CANCELLATION_METHODS, f"{source}: reduced.filter_method",
                              error=InputError)
        if method == "tustin" and chain.device().factors:
            raise InputError(f"{source}: reduced.filter_method is 'tustin' but the reduced model carries a delay, a "
                             f"drive pole, a roll-off or an antiresonance ({', '.join(chain.device().labels())}), "
                             "whose filter is the exact sampled chain ('zoh')")
    return _ReducedSection(model, band, tuning, chain, verdict, quality, method)


def _loop_section(sec: dict, source: str) -> LoopSpec:
    for key in ("rate_hz", "delay_samples"):
        if key not in sec:
            raise InputError(f"{source}: missing key 'loop.{key}'")
    rate = _positive(sec["rate_hz"], "loop.rate_hz", source)
    delay = _finite(sec["delay_samples"], "loop.delay_samples", source)
    if delay < 0 or delay != int(delay) or delay > 1000:
        raise InputError(f"{source}: loop.delay_samples = {delay!r} must be a whole number of samples (0-1000)")
    return LoopSpec(rate_hz=rate, delay_samples=int(delay))


def _tuned_prewarp(tuning: dict, loop: LoopSpec | None, source: str) -> float | None:
    """``reduced.tuned_for_loop.prewarp_hz``: below the loop's Nyquist when the file names the loop."""
    value = tuning.get("prewarp_hz")
    if value is None:
        return None
    where = f"{source}: reduced.tuned_for_loop.prewarp_hz"
    if loop is None:
        return check_positive(value, where, error=InputError)
    return check_prewarp(value, loop.rate_hz, where, error=InputError)


ROTARY_UNITS = {"position": "rad", "force": "N m", "mass": "kg m^2", "stiffness": "N m/rad",
                "damping": "N m s/rad", "frequency": "Hz", "time": "s"}


def units_for_log(position_unit: str, force_unit: str) -> dict:
    """MODEL.json ``units`` for a log's position and force units.

    The model's parameters are a force per position (stiffness), per velocity (damping) and per
    acceleration (mass), so their units follow the log's: kg, N/m, N s/m for a linear axis in metres
    and newtons; kg m^2, N m/rad, N m s/rad for a rotary one; F s^2/X, F/X, F s/X otherwise.
    """
    if (position_unit, force_unit) == ("m", "N"):
        return dict(DEFAULT_UNITS)
    if (position_unit, force_unit) == ("rad", "N m"):
        return dict(ROTARY_UNITS)
    X, F = position_unit, force_unit
    return {"position": X, "force": F, "mass": f"{F} s^2/{X}", "stiffness": f"{F}/{X}", "damping": f"{F} s/{X}",
            "frequency": "Hz", "time": "s"}


def _units(u, source: str) -> dict:
    """The ``units`` section over the defaults (m, N, kg, N/m, N s/m, Hz); short strings only."""
    out = dict(DEFAULT_UNITS)
    if u is None:
        return out
    if not isinstance(u, dict):
        raise InputError(f"{source}: 'units' must be an object, got {type(u).__name__}")
    for k, v in u.items():
        if not (isinstance(k, str) and isinstance(v, str) and len(v) <= 32 and v.isprintable()):
            raise InputError(f"{source}: units.{k} must be a short printable string, got {v!r:.40}")
        out[k] = v
    return out


def _section(value, name: str, source: str) -> dict:
    if not isinstance(value, dict):
        raise InputError(f"{source}: section {name!r} must be a JSON object or null, got {type(value).__name__}")
    return value


def _finite(value, where: str, source: str) -> float:
    return check_number(value, f"{source}: {where}", error=InputError)


def _positive(value, where: str, source: str) -> float:
    return check_positive(value, f"{source}: {where}", error=InputError)


def _parameters(sec: dict, name: str, names, source: str) -> dict[str, float]:
    if "parameters" not in sec:
        raise InputError(f"{source}: missing key '{name}.parameters'")
    params = sec["parameters"]
    if not isinstance(params, dict):
        raise InputError(f"{source}: {name}.parameters must be a JSON object")
    out = {}
    for key in names:
        if key not in params:
            raise InputError(f"{source}: missing parameter '{name}.parameters.{key}'")
        out[key] = _positive(params[key], f"{name}.parameters.{key}", source)
    return out


def _band(sec: dict, name: str, source: str, fs_hz: float) -> tuple[float, float] | None:
    band = sec.get("band_hz")
    if band is None:
        return None
    if not isinstance(band, list):
        raise InputError(f"{source}: {name}.band_hz = {band!r} must be a list [lo, hi] in Hz")
    return check_band(band, fs_hz, f"{source}: {name}.band_hz", error=InputError)


def _resonances(value, where: str, source: str) -> tuple[float, ...]:
    if not isinstance(value, list):
        raise InputError(f"{source}: {where} must be a list of frequencies in Hz")
    out = tuple(_positive(v, f"{where}[{i}]", source) for i, v in enumerate(value))
    if any(b < a for a, b in zip(out, out[1:], strict=False)):
        raise InputError(f"{source}: {where} = {list(out)!r} must be ascending")
    return out


def model_dict(full: FullModel | None, reduced: ReducedModel | None, *, sample_rate_hz: float,
               full_chain: Chain | None = None, reduced_chain: Chain | None = None,
               reduced_verdict: str | None = None, reduced_band_hz=None, loop: LoopSpec | None = None) -> dict:
    """A minimal MODEL.json object in the contract's layout (for tests and hand-made models).

    A chain, a verdict and a band are written only when given (``quality.reason`` then says the
    model was made by hand). ``teleid fit`` writes richer files (:func:`model_document`);
    :func:`model_from_dict` accepts both.
    """
    d: dict = {"schema": MODEL_SCHEMA, "schema_version": MODEL_SCHEMA_VERSION, "units": dict(DEFAULT_UNITS),
               "sample_rate_hz": float(sample_rate_hz), "full": None, "reduced": None, "provenance": {}}
    if full is not None:
        d["full"] = {"parameters": full.parameters(), "uncertainties": {}, "resonances_hz": full.resonances_hz(),
                     "band_hz": None, "quality": {}}
    if reduced is not None:
        d["reduced"] = {"parameters": reduced.parameters(), "resonance_hz": reduced.resonance_hz,
                        "band_hz": None if reduced_band_hz is None else [float(v) for v in reduced_band_hz],
                        "tuned_for_loop": None}
    for key, chain, verdict in (("full", full_chain, None), ("reduced", reduced_chain, reduced_verdict)):
        if d[key] is None:
            continue
        if chain is not None:
            d[key].update(chain_dict(chain))
        if verdict is not None:
            d[key].setdefault("quality", {}).update({"verdict": verdict, "reason": "made by hand"})
    if loop is not None:
        d["loop"] = loop.to_dict()
    return d


def chain_dict(chain: Chain, fitted=None) -> dict:
    """A model section's chain keys (module docstring); ``fitted`` (a
    :class:`sysid.identification.table.FittedChain`) adds the uncertainties, what sits at a bound
    and the table of structures (``tried``: label -> held-out chi2; ``table``: its rows as scored)."""
    sd = {} if fitted is None else fitted.uncertainties
    d = chain.to_dict()
    d.update({"delay_uncertainty_s": sd.get("delay_s"), "drive_pole_uncertainty_hz": sd.get("drive_pole_hz")})
    if fitted is not None:
        d.update({"structure": fitted.structure, "delay_detected": bool(fitted.delay_detected),
                  "chain_uncertainties": dict(sd),
                  "at_bound": {k: {"side": side, "bound": bound} for k, (side, bound) in fitted.at_bound.items()},
                  "tried": dict(fitted.tried), "table": [dict(row) for row in fitted.explain],
                  "alternative": None if fitted.alternative is None else {
                      "structure": fitted.alternative[0], "heldout_chi2": fitted.alternative[1]}})
    return d


def _heldout_dict(heldout) -> dict | None:
    if heldout is None:
        return None
    return {"method": heldout.method, "n_records": heldout.n_records, "chi2": heldout.chi2,
            "chi2_ceiling": heldout.chi2_ceiling, "systematic": heldout.systematic,
            "band_hz": None if heldout.band_hz is None else list(heldout.band_hz),
            "attenuation": list(heldout.per_record), "attenuation_median": heldout.attenuation,
            "ceiling": [heldout.ceiling] if heldout.band_hz is not None else [], "ceiling_median": heldout.ceiling,
            "noise_limited": heldout.noise_limited,
            "readings": [{"reading": label, "attenuation_median": a} for label, a in heldout.readings],
            "estimator": None if heldout.estimator is None else heldout.estimator.to_dict()}


def _quality_dict(quality, **extra) -> dict:
    out = dict(extra)
    if quality is not None:
        out.update({"verdict": quality.verdict, "reason": quality.reason, **quality.numbers})
    return out


def _full_dict(full) -> dict | None:
    """MODEL.json's ``full`` section: None when the structure is unsupported (readers would use it)."""
    if not full.structure_supported:
        return None
    return {
        "parameters": full.model.parameters(),
        "uncertainties": full.uncertainties,
        "resonances_hz": list(full.resonances_hz),
        "resonance_uncertainties_hz": list(full.resonance_uncertainties_hz),
        "damping_ratios": list(full.damping_ratios),
        "band_hz": list(full.band_hz),
        **chain_dict(full.chain, full.fitted),
        "heldout": _heldout_dict(full.heldout),
        "quality": _quality_dict(full.quality, nrmse=full.nrmse, supported=bool(full.supported), message=full.message),
    }


def _full_verdict_dict(full, *, with_rejected_fit: bool) -> dict:
    """MODEL.json's ``full_verdict``: the verdict and why, with a rejected fit for the record."""
    reason = full.quality.reason if full.quality is not None else full.message
    d: dict = {"verdict": full.verdict, "reason": reason, "supported": bool(full.supported), "message": full.message}
    if with_rejected_fit and full.model is not None and not full.structure_supported:
        d["rejected_fit"] = {"parameters": full.model.parameters(), "resonances_hz": list(full.resonances_hz),
                             "nrmse": full.nrmse}
    return d


def _reduced_dict(reduced) -> dict:
    """MODEL.json's ``reduced`` section."""
    m = reduced.model
    return {
        "parameters": m.parameters(),
        "uncertainties": reduced.uncertainties,
        "resonance_hz": m.resonance_hz,
        "resonance_uncertainty_hz": reduced.resonance_uncertainty_hz,
        "damping_ratio": m.damping_ratio,
        "damping_ratio_uncertainty": reduced.damping_ratio_uncertainty,
        "band_hz": list(reduced.band_hz),
        "band_reason": reduced.band_reason,
        "filter_method": reduced.filter_method,
        **chain_dict(reduced.chain, reduced.fitted),
        "heldout": _heldout_dict(reduced.heldout),
        # Eq. 6 keeps its sign on the band where Re(Ghat/Gf) < 1
        "quality": _quality_dict(reduced.quality, nrmse=reduced.nrmse, max_overestimate=reduced.max_overestimate,
                                 max_re_ratio=reduced.max_re_ratio, sign_limit=1.0 - reduced.sign_margin,
                                 notes=list(reduced.notes)),
        "tuned_for_loop": reduced.tuned_for_loop,
    }


def _etfe_dict(fr) -> dict:
    """MODEL.json's ``etfe`` section: how the estimate was made, and its bins' extent."""
    return {"estimator": fr.estimator, "smooth_bins": fr.smooth_bins, "log_smooth": fr.log_smooth,
            "leakage": fr.leakage, "n_records": fr.n_trials, "n_bins": int(fr.f_hz.size),
            "period_samples": fr.period_samples, "intersample": fr.intersample,
            "f_hz": [float(fr.f_hz[0]), float(fr.f_hz[-1])]}


def model_document(result, *, write_full: bool = True, loop: LoopSpec | None = None, provenance: dict,
                   units: dict | None = None, sensor: dict | None = None) -> dict:
    """The MODEL.json object ``teleid fit`` writes (module docstring).

    Parameters
    ----------
    result : sysid.identification.identify.Identification
        The ETFE (``fr``), the full fit (its verdict always written, its model when ``write_full``
        and supported), the reduced fit (None: not fitted) and ``polarity_source``.
    loop : LoopSpec, optional
        The servo loop a model was tuned for.
    provenance : dict
    units : dict, optional
        From :func:`units_for_log`; default m and N.
    sensor : dict, optional
        What ``--sensor`` declared, as read.
    """
    doc = {
        "schema": MODEL_SCHEMA,
        "schema_version": MODEL_SCHEMA_VERSION,
        "units": dict(DEFAULT_UNITS) if units is None else units,
        "sample_rate_hz": result.fr.sample_rate_hz,
        "full": _full_dict(result.full) if write_full else None,
        "reduced": None if result.reduced is None else _reduced_dict(result.reduced),
        "etfe": _etfe_dict(result.fr),
        "full_verdict": _full_verdict_dict(result.full, with_rejected_fit=write_full),
        "sensor": sensor,
        "polarity_source": result.polarity_source,
    }
    if loop is not None:
        doc["loop"] = loop.to_dict()
    doc["provenance"] = provenance
    return json_safe(doc)


# -------------------------------------------------------------------------------- N-axis models
#
# A coupled MODEL.json (``teleid fit`` of an N-axis log) has the same schema and version, with
# ``n_axes`` (N > 1), ``axis_names``, ``axis_units`` (each axis's position and force unit) and a
# ``reduced`` section holding the coupled model (M s^2 + B s + K)^-1:
#
#     "reduced": {"mass_matrix", "damping_matrix", "stiffness_matrix": N x N in the log's SI units,
#                 "modes": [{"frequency_hz", "damping_ratio", "shape", "frequency_uncertainty_hz"}],
#                 "uncertainties": {"mass_matrix", "damping_matrix", "stiffness_matrix": N x N 1-sigma},
#                 "structure", "filter_method": "zoh", "band_hz", "band_reason",
#                 "chains": [{"axis", "delay_s", "delay_uncertainty_s", "polarity", "sensor_gain",
#                             "sensor_latency_s"} per axis],
#                 "heldout": {...}, "tried": {...}, "alternative", "quality": {"verdict", "reason", ...}}
#
# ``full`` is null (the coupled fit has no two-mass model; ``teleid fit --axis NAME`` fits one
# axis's), with ``full_verdict`` saying so. :func:`load_model` refuses such a file by name;
# :func:`read_coupled_model` reads it.


@dataclass(frozen=True)
class CoupledModelFile:
    """A validated N-axis MODEL.json (:func:`read_coupled_model`).

    Attributes
    ----------
    model : sysid.coupled.CoupledModel
        M, B, K of the coupled reduced model.
    delays_s : tuple of float
        Each axis's input delay [s]: the drive or loop latency the filter carries (force j acts tau_j late).
    polarity, sensor_gain, sensor_latency_s : tuple
        Each output's sensor, never part of the filter.
    axis_names, axis_units : tuple
        Each axis's name and ``{"position", "force"}`` units.
    sample_rate_hz, filter_method, band_hz, verdict, reason, output_kind, source, raw
    """

    model: object
    delays_s: tuple[float, ...]
    polarity: tuple[int, ...]
    sensor_gain: tuple[float, ...]
    sensor_latency_s: tuple[float, ...]
    axis_names: tuple[str, ...]
    axis_units: tuple[dict, ...]
    sample_rate_hz: float
    filter_method: str = "zoh"
    band_hz: tuple[float, float] | None = None
    verdict: str | None = None
    reason: str = ""
    output_kind: str = "position"
    source: str = "model"
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_axes(self) -> int:
        return len(self.axis_names)


def is_coupled_model(d) -> bool:
    """Whether a parsed MODEL.json holds an N-axis coupled model (``n_axes`` > 1)."""
    n = d.get("n_axes", 1) if isinstance(d, dict) else 1
    return isinstance(n, int) and not isinstance(n, bool) and n > 1


def read_coupled_model(path: Path | str) -> CoupledModelFile:
    """Read and validate an N-axis MODEL.json (the layout above).

    Raises
    ------
    InputError
        A one-axis model (use :func:`load_model`), a matrix of the wrong shape, not symmetric or
        not positive definite, a chain per axis missing or out of range; the message names the
        file and the key.

    Examples
    --------
    >>> import json, tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from sysid.coupled import CoupledModel
    >>> from sysid.io.model_file import coupled_model_dict, read_coupled_model
    >>> g = CoupledModel(np.diag([0.1, 0.1]), np.diag([2.0, 2.0]), [[2e4, -5e3], [-5e3, 2e4]])
    >>> path = Path(tempfile.mkdtemp()) / "model.json"
    >>> _ = path.write_text(json.dumps(coupled_model_dict(g, sample_rate_hz=5000.0, delays_s=[2e-4, 0.0])))
    >>> mf = read_coupled_model(path)
    >>> mf.n_axes, mf.delays_s, [round(m.frequency_hz, 1) for m in mf.model.modes()]
    (2, (0.0002, 0.0), [61.6, 79.6])
    """
    from sysid.io.atomic import read_json

    d = read_json(path, what="model", max_bytes=MAX_MODEL_BYTES)
    return coupled_model_from_dict(d, source=str(path))


def coupled_model_from_dict(d, *, source: str = "model") -> CoupledModelFile:
    """Validate a parsed N-axis MODEL.json object; ``source`` names it in errors."""
    from sysid.coupled import CoupledModel
    from sysid.errors import ParameterError

    if not isinstance(d, dict) or d.get("schema") != MODEL_SCHEMA or d.get("schema_version") != MODEL_SCHEMA_VERSION:
        raise InputError(f"{source}: not a {MODEL_SCHEMA!r} file of schema_version {MODEL_SCHEMA_VERSION}")
    if not is_coupled_model(d):
        raise InputError(f"{source}: a one-axis model (no n_axes > 1); read it with load_model")
    n = d["n_axes"]
    fs = check_rate(d.get("sample_rate_hz"), f"{source}: sample_rate_hz", error=InputError)
    sec = _section(d.get("reduced"), "reduced", source)
    mats = []
    for key in ("mass_matrix", "damping_matrix", "stiffness_matrix"):
        try:
            m = [[float(v) for v in row] for row in sec[key]]
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{source}: reduced.{key} must be an {n} x {n} matrix of numbers") from None
        if len(m) != n or any(len(row) != n for row in m):
            raise InputError(f"{source}: reduced.{key} must be {n} x {n} (n_axes)")
        mats.append(np.array(m))
    try:
        model = CoupledModel(*mats)
    except ParameterError as exc:
        raise InputError(f"{source}: reduced: {exc}") from None
    chains = sec.get("chains")
    if not isinstance(chains, list) or len(chains) != n or not all(isinstance(c, dict) for c in chains):
        raise InputError(f"{source}: reduced.chains must be a list of {n} objects, one per axis")
    delays = tuple(check_number(c.get("delay_s", 0.0), f"{source}: reduced.chains[{i}].delay_s", error=InputError)
                   for i, c in enumerate(chains))
    if any(t < 0 for t in delays):
        raise InputError(f"{source}: reduced.chains: a delay_s is negative ({min(delays)!r})")
    polarity = tuple(int(c.get("polarity", 1)) for c in chains)
    if any(p not in (1, -1) for p in polarity):
        raise InputError(f"{source}: reduced.chains: polarity must be 1 or -1, got {polarity}")
    names = d.get("axis_names") or [str(i + 1) for i in range(n)]
    units = d.get("axis_units") or [{"position": "m", "force": "N"}] * n
    if len(names) != n or len(units) != n:
        raise InputError(f"{source}: axis_names and axis_units must name {n} axes")
    band = sec.get("band_hz")
    quality = sec.get("quality") or {}
    etfe_sec: dict = d["etfe"] if isinstance(d.get("etfe"), dict) else {}
    return CoupledModelFile(
        model=model, delays_s=delays, polarity=polarity,
        sensor_gain=tuple(float(c.get("sensor_gain", 1.0)) for c in chains),
        sensor_latency_s=tuple(float(c.get("sensor_latency_s", 0.0)) for c in chains),
        axis_names=tuple(str(v) for v in names), axis_units=tuple(dict(u) for u in units), sample_rate_hz=fs,
        filter_method=str(sec.get("filter_method", "zoh")),
        band_hz=None if band is None else (float(band[0]), float(band[1])),
        verdict=quality.get("verdict"), reason=str(quality.get("reason", "")),
        output_kind=str(etfe_sec.get("output_kind", "position")), source=source, raw=d)


def coupled_model_dict(model, *, sample_rate_hz: float, delays_s=None, polarity=None, axis_names=None,
                       verdict: str | None = None) -> dict:
    """A minimal N-axis MODEL.json object (for tests and hand-made models): the matrices, each axis's
    chain (delay, polarity), the modes; ``quality.reason`` says it was made by hand."""
    n = model.n_axes
    delays = [0.0] * n if delays_s is None else [float(v) for v in delays_s]
    pol = [1] * n if polarity is None else [int(v) for v in polarity]
    names = list(axis_names) if axis_names is not None else [str(i + 1) for i in range(n)]
    reduced = {**_matrices_dict(model), "structure": "coupled" + ("+delay" if any(delays) else ""),
               "filter_method": "zoh", "band_hz": None,
               "chains": [{"axis": a, "delay_s": t, "polarity": p, "sensor_gain": 1.0, "sensor_latency_s": 0.0}
                          for a, t, p in zip(names, delays, pol, strict=True)],
               "quality": {} if verdict is None else {"verdict": verdict, "reason": "made by hand"}}
    return json_safe({"schema": MODEL_SCHEMA, "schema_version": MODEL_SCHEMA_VERSION, "n_axes": n,
                      "axis_names": names, "axis_units": [{"position": "m", "force": "N"}] * n,
                      "units": dict(DEFAULT_UNITS), "sample_rate_hz": float(sample_rate_hz), "full": None,
                      "reduced": reduced, "provenance": {}})


def _matrices_dict(model) -> dict:
    return {"mass_matrix": model.mass_matrix.tolist(), "damping_matrix": model.damping_matrix.tolist(),
            "stiffness_matrix": model.stiffness_matrix.tolist(),
            "modes": [{"frequency_hz": m.frequency_hz, "damping_ratio": m.damping_ratio, "shape": list(m.shape)}
                      for m in model.modes()]}


def coupled_model_document(fit, response, *, provenance: dict, axis_names, axis_units, sensor=None) -> dict:
    """The N-axis MODEL.json ``teleid fit`` writes (layout above).

    Parameters
    ----------
    fit : sysid.multiaxis.coupled_fit.CoupledFit
    response : sysid.multiaxis.mimo_response.MatrixResponse
    axis_names, axis_units : sequences of N
        Each axis's name and (position unit, force unit).
    sensor : dict, optional
        What ``--sensor`` declared.
    """
    n = fit.model.n_axes
    ch = fit.chains
    modes = _matrices_dict(fit.model)["modes"]
    for m, sd in zip(modes, fit.mode_uncertainties_hz, strict=False):
        m["frequency_uncertainty_hz"] = sd
    h = fit.heldout
    reduced = {
        **_matrices_dict(fit.model), "modes": modes,
        "uncertainties": {k: np.asarray(v).tolist() for k, v in fit.uncertainties.items()},
        "structure": fit.structure, "filter_method": "zoh", "band_hz": list(fit.band_hz),
        "band_reason": fit.band_reason,
        "chains": [{"axis": axis_names[i], "delay_s": ch.delays_s[i],
                    "delay_uncertainty_s": fit.delay_uncertainties_s[i] if fit.structure.endswith("+delay")
                    and fit.delay_uncertainties_s else None,
                    "polarity": ch.polarity[i], "sensor_gain": ch.sensor_gain[i],
                    "sensor_latency_s": ch.sensor_latency_s[i]} for i in range(n)],
        "heldout": {"method": h.method, "n_records": h.n_records, "chi2": h.chi2, "chi2_ceiling": h.chi2_ceiling,
                    "attenuation_median": h.attenuation_median, "attenuation_at_modes": h.attenuation_at_modes,
                    "attenuation_min": h.attenuation_min, "per_axis_attenuation": list(h.per_axis_attenuation)},
        "tried": dict(fit.tried), "alternative": fit.alternative,
        "quality": {"verdict": fit.verdict, "reason": fit.reason, "coherence_median": fit.coherence_median,
                    "n_bins": fit.n_bins, "quiet_motion": response.quiet_motion},
    }
    etfe = {"estimator": "h1", "layout": response.layout, "smooth_bins": response.smooth_bins,
            "n_records": response.n_records, "n_blocks": response.n_blocks, "record_samples": response.record_samples,
            "n_bins": int(response.f_hz.size), "f_hz": [float(response.f_hz[0]), float(response.f_hz[-1])],
            "output_kind": response.output_kind, "intersample": "zoh"}
    units = [{"position": x, "force": f} for x, f in axis_units]
    shared = {u["position"] for u in units}, {u["force"] for u in units}
    doc = {"schema": MODEL_SCHEMA, "schema_version": MODEL_SCHEMA_VERSION, "n_axes": n,
           "axis_names": list(axis_names), "axis_units": units,
           "units": units_for_log(*(s.pop() if len(s) == 1 else "mixed" for s in shared)),
           "sample_rate_hz": response.sample_rate_hz, "full": None,
           "full_verdict": {"verdict": "unsupported", "supported": False,
                            "reason": "the coupled fit has no two-mass model",
                            "message": "teleid fit --axis NAME fits one axis's full model from its segment"},
           "reduced": reduced, "etfe": etfe, "sensor": sensor, "polarity_source": fit.polarity_source,
           "provenance": provenance}
    return json_safe(doc)
