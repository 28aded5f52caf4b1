"""``teleid fit``'s terminal summary and warnings: the ETFE, the intersample choice, the chain's polarity,
each model with its band, chain, held-out figures, 1-sigma uncertainties in the log's units (or
"at its bound") and verdict in words.

The summary agrees with itself: a quantity the data do not determine (1-sigma above half its value,
or a mode that is not in the band) is printed as undetermined, never as a number; an unsupported
full model prints its reason, not a parameter table; the reduced model's verdict says what was
judged (the exported filter on held-out records around the mode, with or without a loop) and, where
the same filter amplifies the fitted device elsewhere (what ``verify --loop`` judges), says so; the
held-out figures name their estimator and noise ceiling; factors whose role (the device's or the
sensor's) the data cannot tell are listed with the attenuation under each reading."""

from __future__ import annotations

VERDICT_WORDS = {"good": "GOOD", "poor": "POOR (use with care)", "unsupported": "UNSUPPORTED"}

FULL_UNITS = {"motor_mass": "mass", "handle_mass": "mass", "transmission_stiffness": "stiffness",
              "user_stiffness": "stiffness", "transmission_damping": "damping", "user_damping": "damping"}


# A parameter whose 1-sigma exceeds this share of its value is undetermined (the full fit's rule).
UNDETERMINED = 0.5


def summary(result, fr, units: dict, outputs, *, amplification=None) -> str:
    """The summary printed on stdout (module docstring); ``amplification`` is
    :func:`sysid.cancellation.amplification.amplification_outside` of the exported filter (None: none
    found, or no full model to look with)."""
    periods = f" (periods of {fr.period_samples} samples)" if fr.period_samples else \
        " (the halves of one trial, so that one can be held out)" if fr.halves else ""
    lines = [
        f"ETFE: {fr.n_trials} record(s){periods}, "
        f"{fr.f_hz.size} bins {fr.f_hz[0]:.3g}-{fr.f_hz[-1]:.4g} Hz at {fr.sample_rate_hz:g} Hz, "
        f"{fr.estimator}, smooth {fr.smooth_bins}{' (log)' if fr.log_smooth else ''}, leakage: {fr.leakage}"
        + (f"; it starts {fr.start_reason}" if fr.start_reason else ""),
        f"intersample: {result.intersample.intersample} ({result.intersample.reason})",
        _polarity_words(result),
    ]
    lines += _full_lines(result.full, units)
    if result.reduced is not None:
        lines += _reduced_lines(result.reduced, units, result.context.settled, amplification)
    lines.append("wrote " + ", ".join(str(p) for p in outputs if p is not None))
    return "\n".join(lines)


def warnings(result, which: str) -> list[str]:
    """The ``warning:`` lines: a sign rule that fails, a model that is not good, a roll-off inside the
    band taken as the device's."""
    full, reduced = result.full, result.reduced
    out = []
    if reduced is not None:
        out += [n for n in reduced.notes if "sign rule" in n]
        if reduced.verdict in ("poor", "unsupported"):
            out.append(f"the reduced model is {reduced.verdict}: {_reduced_reason(reduced)}")
        moved = reduced.chain.ambiguous(result.context.settled)
        if moved and reduced.heldout is not None and len(reduced.heldout.readings) > 1:
            out.append(f"the {', '.join(f.TITLE for f in moved)} may be the sensor's or the device's: the attenuation "
                       f"is {min(a for _, a in reduced.heldout.readings):.3g} under the worse reading, "
                       f"{reduced.heldout.readings[0][1]:.3g} as fitted; settle it with --sensor "
                       f"({', '.join(sorted({f.SETTLED_BY for f in moved}))})")
    if which in ("full", "both") and full.model is not None and full.verdict == "poor":
        out.append(f"the full model is poor: {full.quality.reason}")
    return out


def _polarity_words(result) -> str:
    sign = result.context.polarity
    if result.polarity_source == "declared":
        return f"polarity: {sign:+d} (declared by the sensor's gain)"
    if sign < 0:
        return ("polarity: -1 (from the data: the output moves against the force, the drive or the sensor is "
                "wired the other way round; the filter predicts the device's own motion)")
    return "polarity: +1 (from the data)"


def _undetermined(value: float, sd: float | None) -> bool:
    return sd is not None and not (abs(sd) <= UNDETERMINED * abs(value))


def _value(value: float, sd: float | None, unit: str, fmt: str = ".5g") -> str:
    """``value +- sd unit``, or ``undetermined`` when the data do not determine it (:data:`UNDETERMINED`)."""
    if _undetermined(value, sd):
        return "undetermined"
    return f"{value:{fmt}}{'' if sd is None else f' +- {sd:.2g}'} {unit}".rstrip()


def _bound_words(name: str, at_bound: dict, unit: str) -> str | None:
    if name not in at_bound:
        return None
    side, bound = at_bound[name]
    return f"at its {side} bound {bound:.4g} {unit}".rstrip()


def _chain_words(fitted, units) -> str:
    """Each factor of the chain but its gain (the polarity has its own line): its headline value with
    1-sigma or the bound it sits at, its other parameters in parentheses."""
    sd, bound = fitted.uncertainties, fitted.at_bound
    t = units.get("time", "s")
    parts = []
    for factor in fitted.chain.factors:
        if factor.LABEL == "gain":
            continue
        (key, value, unit, _), *rest = factor.shown()
        scale, unit = (1e3, f"m{t}") if unit == "s" else (1.0, unit)
        words = _bound_words(key, bound, unit)
        if words is None:
            s = sd.get(key)
            words = _value(value * scale, None if s is None else s * scale, unit, ".4g")
        extra = [f"{label} {v:.3g}{' ' + u if u else ''}" for _, v, u, label in rest]
        note = " (declared)" if factor.declared else (" (held-out records show it)" if factor.LABEL == "delay"
                                                       and fitted.delay_detected else "")
        parts.append(f"{factor.TITLE} {words}" + (f" ({', '.join(extra)})" if extra else "") + note)
    return "; ".join(parts) if parts else "no delay, drive pole, roll-off or sensor filter"


def _heldout_words(heldout, what: str) -> str:
    """The held-out figures: the attenuation with its estimator and noise ceiling (what a perfect model
    scores with that estimator on these records), or the chi2 beside the other records' mean."""
    if heldout is None:
        return ""
    kind = "held-out" if heldout.method != "in-sample" else "in-sample (one record: nothing held out)"
    if heldout.band_hz is not None and heldout.estimator is not None:
        est = heldout.estimator
        lo, hi = heldout.band_hz
        figure = f"{'noise-limited: at least ' if heldout.noise_limited else ''}{heldout.attenuation:.3g}"
        each = ", ".join(f"{a:.3g}" for a in heldout.per_record)
        return (f"  {kind}: the exported filter attenuates {what} {lo:.4g}-{hi:.4g} Hz by {figure} (H1 over "
                f"{heldout.n_records} record(s) at {est.resolution_hz:.3g} Hz, {est.averages:.0f} averages; noise "
                f"ceiling {heldout.ceiling:.3g}; each record: {each})")
    return (f"  {kind}: chi2 {heldout.chi2:.3g} per bin (noise ceiling {heldout.chi2_ceiling:.3g}, the other "
            f"records' mean as the prediction), systematic error {100 * heldout.systematic:.2g} %")


def split_lines(chain, settled, band_hz, readings) -> list[str]:
    """The factors whose role the data cannot tell, each with its magnitude and phase over the band
    and the SENSOR.json key that settles it, and the attenuation under every reading (verify prints
    the same)."""
    moved = chain.ambiguous(settled)
    if not moved or len(readings) < 2:
        return []
    lines = ["  not settled: which of these factors are the sensor's (the loop's encoder does not see them, the "
             "filter leaves them out) and which the device's:"]
    for f in moved:
        inf = f.influence(band_hz)
        (_, value, unit, _), *_ = f.shown()
        mag, phase = inf["magnitude_db"], inf["phase_deg"]
        role = "sensor" if f.ROLE == "sensor" else "device"
        lines.append(f"    the {f.TITLE} ({value:.4g} {unit}, fitted as the {role}'s):"
                     f" {mag[0]:+.2g} to {mag[1]:+.2g} dB, {phase[0]:+.3g} to {phase[1]:+.3g} deg over "
                     f"{band_hz[0]:.4g}-{band_hz[1]:.4g} Hz; settle it with --sensor SENSOR.json giving "
                     f"\"{f.SETTLED_BY}\" (its value, or null: none in the sensor)")
    worse = min(readings, key=lambda r: r[1])
    lines.append("    attenuation " + "; ".join(f"{label}: {a:.3g}" for label, a in readings)
                 + f" (the figures above are the worse reading's: {worse[0]})")
    return lines


def _full_lines(full, units) -> list[str]:
    if full.model is None:
        return [f"full model: not fitted: {full.message}"]
    if not full.structure_supported:
        return [f"full model {full.band_hz[0]:.3g}-{full.band_hz[1]:.4g} Hz: " + _quality_words(full.quality)
                + "; no parameters (the rejected fit is MODEL.json's full_verdict.rejected_fit)"]
    p, u = full.model.parameters(), full.uncertainties
    sds = full.resonance_uncertainties_hz or (None,) * len(full.resonances_hz)
    modes = ", ".join(f"{_value(f, s, 'Hz', '.4g')}" + ("" if _undetermined(f, s) else f" (zeta {z:.3f})")
                      for f, s, z in zip(full.resonances_hz, sds, full.damping_ratios, strict=True))
    lines = [f"full model {full.band_hz[0]:.3g}-{full.band_hz[1]:.4g} Hz: modes {modes}; nrmse {full.nrmse:.3f}; "
             + _quality_words(full.quality)]
    if full.fitted is not None:
        lines.append("  chain: " + _chain_words(full.fitted, units))
    numbers = {} if full.quality is None else full.quality.numbers
    if numbers.get("hand_mode_resolved") is False:
        lines.append(f"  {numbers['hand_mode']}")
    lines.append(_heldout_words(full.heldout, "held-out records"))
    bound = {} if full.fitted is None else full.fitted.at_bound
    for k in p:
        unit = units.get(FULL_UNITS[k], "")
        words = _bound_words(k, bound, unit)
        lines.append(f"  {k:24s} " + (words if words is not None else _value(p[k], u.get(k), unit, "12.5g")))
    return [line for line in lines if line]


def _mode_undetermined(reduced) -> bool:
    """No resonance in the reduced model's band: at its bound, or its 1-sigma above half its value."""
    sd = reduced.resonance_uncertainty_hz
    return "resonance_hz" in reduced.fitted.at_bound or (sd is not None and sd > UNDETERMINED
                                                          * reduced.model.resonance_hz)


def _reduced_reason(reduced) -> str:
    """The verdict's reason; for a mode the data do not determine that lies outside the band (where
    the fit's reason names the estimate's frequency), in words without that number."""
    lo, hi = reduced.band_hz
    if _mode_undetermined(reduced) and reduced.verdict == "poor" and not lo <= reduced.model.resonance_hz <= hi:
        return ("there is no resonance in the fit band (the stiffness and the mode are undetermined), so the filter's "
                "attenuation around a mode cannot be measured; record data that reach the mode, or give a --band "
                "over it")
    return reduced.quality.reason


def _judged_words(reduced, amplification) -> list[str]:
    """What the reduced model's verdict judged, and where ``verify --loop`` would judge otherwise."""
    h, t = reduced.heldout, reduced.tuned_for_loop
    if h is None or h.band_hz is None:
        return []
    lo, hi = h.band_hz
    loop = (f"tuned for the loop of {t['testbed']}" if t else "without a loop (verify --loop judges the loop's band)")
    if _mode_undetermined(reduced):
        lines = [f"  judged: no mode to judge the filter around (the mode is undetermined); the held-out figures are "
                 f"over {lo:.4g}-{hi:.4g} Hz, a band its estimate sets, {loop}"]
    else:
        lines = [f"  judged: the exported filter on held-out records around the mode, {lo:.4g}-{hi:.4g} Hz, {loop}"]
    if amplification is not None:
        ranges = ", ".join(f"{a:.4g}-{b:.4g} Hz" if a != b else f"{a:.4g} Hz" for a, b in amplification.ranges_hz[:3])
        lines.append(f"  outside it the filter amplifies the fitted full model's motion at {ranges} (down to "
                     f"{amplification.worst:.2g}, a {1 / amplification.worst:.2g}-fold amplification, at "
                     f"{amplification.worst_hz:.4g} Hz): verify --loop, which judges the band where the loop "
                     "lives, will warn of it there")
    return lines


def _reduced_lines(reduced, units, settled, amplification=None) -> list[str]:
    m, u = reduced.model, reduced.uncertainties
    free = _mode_undetermined(reduced)
    if free:
        mode = (f"a free mass of {_value(m.mass, u.get('mass'), units['mass'])} (no resonance in the band: the "
                "stiffness and the mode are undetermined)")
    else:
        res_sd = reduced.resonance_uncertainty_hz
        mode = f"resonance {_value(m.resonance_hz, res_sd, 'Hz', '.4g')}, zeta {m.damping_ratio:.3g}"
    verdict = "no verdict" if reduced.quality is None else \
        f"verdict {VERDICT_WORDS[reduced.quality.verdict]}: {_reduced_reason(reduced)}"
    lines = [f"reduced model {reduced.band_hz[0]:.3g}-{reduced.band_hz[1]:.4g} Hz ({reduced.band_reason}): {mode}; "
             f"nrmse {reduced.nrmse:.3f}, max Re(Ghat/Gf) {reduced.max_re_ratio:.3f}; " + verdict]
    lines += _judged_words(reduced, amplification)
    stiffness = "undetermined" if free else _value(m.stiffness, u['stiffness'], units['stiffness'])
    lines.append(f"  m = {_value(m.mass, u['mass'], units['mass'])}, "
                 f"b = {_value(m.damping, u['damping'], units['damping'])}, "
                 f"k = {stiffness}")
    lines.append("  chain: " + _chain_words(reduced.fitted, units))
    lines.append(_heldout_words(reduced.heldout, "held-out records' motion" + ("" if free else " around the mode")))
    if reduced.heldout is not None and reduced.heldout.band_hz is not None:
        lines += split_lines(reduced.chain, settled, reduced.heldout.band_hz, reduced.heldout.readings)
    t = reduced.tuned_for_loop
    if t:
        lines.append(f"  tuned for {t['testbed']}: worst-case lambda_max {t['lambda_max_worst']:.3g} over "
                     f"{t['grip_set']['n_grips']} grips (band fit {t['lambda_max_worst_band_fit']:.3g}, "
                     f"no cancellation {t['lambda_max_worst_uncompensated']:.3g}); "
                     f"nominal {t['lambda_max_nominal']:.3g}")
        s = t["sign_rule"]
        if not s["imposed"] and s["lambda_max_worst_sign_safe"] is not None:
            lines.append(f"  Eq. 6 sign rule not imposed (max Re(Ghat/Gf) {s['max_re_ratio_nominal']:.2f}); "
                         f"the sign-safe optimum reaches worst case {s['lambda_max_worst_sign_safe']:.3g}")
    return [line for line in lines if line]


def _quality_words(quality) -> str:
    if quality is None:
        return "no verdict"
    return f"verdict {VERDICT_WORDS[quality.verdict]}: {quality.reason}"


def explain_lines(result) -> list[str]:
    """``teleid fit --explain``: each model's table of structures as the rule read it (MODEL.json
    ``table``): every row fitted with its parameters and held-out chi2, the noise floor, the row
    chosen, the rows not fitted because a simpler one predicted to the noise."""
    from sysid.identification.table import MIN_IMPROVEMENT

    lines = []
    for name, fit in (("full", result.full), ("reduced", result.reduced)):
        rows = () if fit is None or fit.fitted is None else fit.fitted.explain
        if not rows:
            if fit is not None and fit.fitted is not None:
                lines.append(f"{name} model: no table (fitted through the full model's chain, {fit.fitted.structure})")
            continue
        floor = next((r["noise_floor"] for r in rows if r["noise_floor"] is not None), float("nan"))
        lines.append(f"{name} model's table: the simplest row whose held-out chi2 is within "
                     f"{100 * MIN_IMPROVEMENT:g} % "
                     f"of the best, or of the noise floor {floor:.3g}, is chosen")
        lines.append(f"  {'parameters':>10}  {'structure':<46} {'held-out chi2':>14}")
        for r in rows:
            chi2 = "skipped" if r["heldout_chi2"] is None else f"{r['heldout_chi2']:.4g}"
            mark = "  <- chosen" if r["chosen"] else ("  (excluded by the options)" if not r["eligible"]
                                                     and r["heldout_chi2"] is not None else "")
            lines.append(f"  {r['parameters']:>10}  {r['structure']:<46} {chi2:>14}{mark}")
    return lines

