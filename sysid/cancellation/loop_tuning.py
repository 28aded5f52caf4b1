"""Tuning the cancellation model to the actual contact loop (``teleid fit --loop``).

The paper leaves this as future work ("characterization of the one-dof testbed's slave and loop
transfer functions to better focus the cancellation model at the frequency of contact instability").
Here the reduced model Ghat_f = 1/(m s^2 + b s + k) is chosen to maximise the *worst-case* predicted
largest stable force-feedback gain (sysid.teleoperation.internal_loop: Eq. 6 with the slave, wall, loop rate
and delay) over a set of grips around the fitted hand, the filter discretised as export writes it:
Tustin for a bare model, the exact sampled chain (its delay and drive pole, which then act on the
grips' masters in the loop too) when the band fit carries one.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sysid.chain import Chain
from sysid.checks import check_prewarp
from sysid.errors import FitError
from sysid.identification.full_fit import FullFit
from sysid.identification.reduced_fit import SIGN_MARGIN, ReducedFit
from sysid.identification.verdicts import Quality
from sysid.models import FullModel, ReducedModel
from sysid.sampled import tustin, tustin_s
from sysid.teleoperation.internal_loop import (
    Compensation,
    default_grid,
    lambda_max,
    lambda_max_from_response,
    master_zoh_response,
    slave_contact_response,
)

__all__ = ["DATA_LAMBDA_TOLERANCE", "GRIP_DAMPING_SCALES", "GRIP_HAND_MASS_SCALES", "GRIP_STIFFNESS_SCALES",
           "LAMBDA_CAP", "data_lambda_max", "grip_set", "tune_reduced_for_loop"]

GRIP_STIFFNESS_SCALES = (0.5, 1.0, 2.0)


GRIP_DAMPING_SCALES = (0.5, 1.0, 2.0)


GRIP_HAND_MASS_SCALES = (0.7, 1.0, 1.3)


LAMBDA_CAP = 1e6  # lambda_max is infinite when the locus never crosses the negative real axis


def grip_set(master: FullModel, hand_mass_kg: float) -> list[FullModel]:
    """The grips the tuned model must keep stable: hand stiffness and damping x0.5, x1, x2 and the
    hand's mass x0.7, x1, x1.3 (27 masters). ``handle_mass`` includes the hand's mass, so only the
    hand's share ``hand_mass_kg`` (at most the fitted handle mass) is varied."""

    hand = min(max(hand_mass_kg, 0.0), 0.95 * master.handle_mass)
    out = []
    for sk in GRIP_STIFFNESS_SCALES:
        for sb in GRIP_DAMPING_SCALES:
            for sm in GRIP_HAND_MASS_SCALES:
                out.append(replace(
                    master,
                    user_stiffness=master.user_stiffness * sk,
                    user_damping=master.user_damping * sb,
                    handle_mass=master.handle_mass + (sm - 1.0) * hand,
                ))
    return out


def tune_reduced_for_loop(start: ReducedFit, full: FullFit, testbed, *, testbed_path: str = "",
                          prewarp_hz: float | None = None, n_grid: int = 2500, data=None) -> ReducedFit:
    """Choose (m, b, k) maximising the worst-case predicted stable force gain over :func:`grip_set`.

    The paper's "future work": the cancellation model is chosen for the loop it will run in rather
    than for its fit. The objective is min over the 27 grips of lambda_max, the Nyquist limit of the
    discrete contact loop with cancellation (Eq. 6 with the slave on the wall, the loop rate and its
    delay; :mod:`sysid.teleoperation.internal_loop`), the model discretised by Tustin at
    ``testbed.loop.rate_hz`` exactly as export does (:func:`sysid.sampled.tustin`), prewarped at
    ``prewarp_hz`` when export is to prewarp (``teleid export --prewarp-hz``; recorded in
    ``tuned_for_loop``, and export warns when its prewarp differs).

    Search: Gf_zoh of every grip and the slave's Gs are evaluated once on the loop's frequency
    grid, and each candidate costs one filter response and 27 crossing searches
    (``lambda_max_from_response`` on L1 = (Gf - Ghat) z^-d Gs, the same product
    ``contact_loop_response`` forms). A grid over mass (x0.25..x4 of the band fit), resonance
    (x0.7..x1.4) and damping ratio (0.005..0.4) is followed by Nelder-Mead from the three best
    points. The winner and the band fit are then re-evaluated with :func:`sysid.teleoperation.internal_loop.lambda_max`
    itself, and those are the numbers reported.

    Eq. 6's sign rule (Re(Ghat/Gf) <= 1 - SIGN_MARGIN on the band, nominal Gf, as
    :func:`fit_reduced` keeps it) is NOT imposed here, by decision: the search is run both ways
    on the same candidates and both results are reported in ``tuned_for_loop``. On the default
    testbed (data/paper-testbed.h5) the sign-safe optimum has a worst-case lambda_max of 7.2
    (nominal 8.1) against 59.7 (nominal 84.3) without the rule: the rule costs a factor of 8 of
    the stable gain, while the quantity it stands for (a loop that stays stable) is exactly what
    the Nyquist limit over the 27 grips already guarantees. The tuned model therefore over-
    estimates |Gf| on the band (``teleid verify`` says so), and ``sign_rule`` in the result
    records this with the sign-safe alternative's numbers.

    Its verdict counts the over-estimate where it costs the loop: with ``data`` (the ETFE the models
    were fitted to) the nominal loop's stable gain is predicted once with the fitted master and once
    with the data's response in its place (:func:`data_lambda_max`); where the data's residual
    G - Ghat lowers it more than DATA_LAMBDA_TOLERANCE below the model's, the tuned model is poor.
    """
    if full is None or full.model is None or not full.structure_supported:
        raise FitError("--loop needs a full model whose two-mass structure the data support (the grips are "
                       "variants of it)")
    rate = testbed.loop.rate_hz
    chain = start.chain
    sampled = start.filter_method == "zoh"
    if sampled and prewarp_hz is not None:
        raise FitError(f"--prewarp-hz {prewarp_hz:g}: the reduced model carries a delay or drive pole, so its filter "
                       "is the exact sampled chain, which has no prewarp")
    grips = grip_set(full.model, testbed.user.mass)
    loops = _ContactLoops.evaluated(testbed, grips, full.model, start.band_hz, check_prewarp(prewarp_hz, rate), n_grid,
                                    chain, sampled)
    candidates = _grid_search(loops, start, full)
    model = _refined(loops, candidates, np.inf)
    assert model is not None  # without a limit every candidate qualifies
    safe = _refined(loops, candidates, 1.0 - SIGN_MARGIN)

    def official(cand: ReducedModel | None, master: FullModel) -> float:
        if sampled:  # the loop through the drive's chain, the filter export writes for it
            Gf = _chain_response(master, chain, loops.grid, rate)
            Gh = 0.0 if cand is None else _chain_response(cand, chain, loops.grid, rate)
            return min(lambda_max_from_response(loops.grid, (Gf - Gh) * loops.slave).lambda_max, LAMBDA_CAP)
        comp = Compensation()
        if cand is not None:
            comp = Compensation(cancel_ba=tustin(*cand.tf(), rate, prewarp_hz=loops.prewarp_hz))
        return min(lambda_max(master, testbed, compensation=comp, f_hz=loops.grid).lambda_max, LAMBDA_CAP)

    ratio = loops.filter_at_band(model) / loops.nominal
    max_re_ratio = float(np.max(np.real(ratio)))
    max_overestimate = float(np.max(np.abs(1.0 - ratio)))
    info = {
        "testbed": testbed_path,
        "prewarp_hz": loops.prewarp_hz,  # the Tustin prewarp of the filter the tuning evaluated
        # Eq. 6's sign rule is not imposed (docstring): both optima are reported.
        "sign_rule": {
            "imposed": False,
            "reason": "it costs most of the worst-case stable gain; the Nyquist limit over the grips is the criterion",
            "max_re_ratio_nominal": max_re_ratio,
            "limit": 1.0 - SIGN_MARGIN,
            "lambda_max_worst_sign_safe": None if safe is None else min(official(safe, g) for g in grips),
            "lambda_max_nominal_sign_safe": None if safe is None else official(safe, full.model),
            "sign_safe_parameters": None if safe is None else safe.parameters(),
        },
        "max_overestimate_nominal": max_overestimate,
        "lambda_max_nominal": official(model, full.model),
        "lambda_max_worst": min(official(model, g) for g in grips),
        "lambda_max_nominal_band_fit": official(start.model, full.model),
        "lambda_max_worst_band_fit": min(official(start.model, g) for g in grips),
        "lambda_max_nominal_uncompensated": official(None, full.model),
        "lambda_max_worst_uncompensated": min(official(None, g) for g in grips),
        "lambda_cap": LAMBDA_CAP,
        "grip_set": {
            "user_stiffness_scales": list(GRIP_STIFFNESS_SCALES),
            "user_damping_scales": list(GRIP_DAMPING_SCALES),
            "hand_mass_scales": list(GRIP_HAND_MASS_SCALES),
            "hand_mass_kg": float(min(testbed.user.mass, 0.95 * full.model.handle_mass)),
            "n_grips": len(grips),
        },
    }
    if data is not None:
        info["lambda_max_nominal_data"], info["lambda_max_nominal_model_on_data"] = data_lambda_max(
            data, model, full, testbed, chain, prewarp_hz if not sampled else None)
    quality = _tuned_quality(start.quality, info, len(grips), max_re_ratio)
    return replace(start, model=model, max_overestimate=max_overestimate, max_re_ratio=max_re_ratio,
                   sign_margin=SIGN_MARGIN, tuned_for_loop=info, quality=quality,
                   notes=("uncertainties and nrmse are those of the band fit",),
                   resonance_uncertainty_hz=None, damping_ratio_uncertainty=None, heldout=None)


def _tuned_quality(band_fit: Quality | None, info: dict, n_grips: int, max_re_ratio: float) -> Quality | None:
    """The band fit's verdict carried over (the tuning starts from its data and chain), the reason
    saying what the tuned model is; poor where the data's residual costs the nominal loop's gain."""
    if band_fit is None:
        return None
    quality = Quality(band_fit.verdict,
                      f"tuned for the contact loop: worst-case lambda_max {info['lambda_max_worst']:.3g} over "
                      f"{n_grips} grips, Eq. 6's sign rule not imposed (max Re(Ghat/Gf) {max_re_ratio:.3g}); "
                      f"the band fit it starts from: {band_fit.reason}",
                      {**band_fit.numbers, "band_fit_verdict": band_fit.verdict})
    on_data, on_model = info.get("lambda_max_nominal_data"), info.get("lambda_max_nominal_model_on_data")
    if on_data is not None and on_model is not None and on_data < (1.0 - DATA_LAMBDA_TOLERANCE) * on_model:
        quality = Quality("poor", f"the data's residual G - Ghat lowers the predicted stable gain of the nominal "
                                  f"loop to {on_data:.3g} from the model's {on_model:.3g}: the tuned model over-"
                                  "estimates the device where it costs the loop", quality.numbers)
    return quality


DATA_LAMBDA_TOLERANCE = 0.1  # the data's prediction may fall this far below the model's


def data_lambda_max(data, model: ReducedModel, full: FullFit, testbed, chain: Chain,
                    prewarp_hz: float | None) -> tuple[float, float]:
    """The nominal contact loop's predicted stable gain with cancellation by ``model``, on the ETFE's
    usable bins below Nyquist: (with the data's response as the master, with the fitted full model),
    the same bins, slave and delay for both. The data's response is the device's as the loop meets
    it: the ETFE over the fitted chain's sensor factors (its gain, polarity, filters, latency)."""
    from sysid.identification.bins import usable_bins

    rate = testbed.loop.rate_hz
    keep = usable_bins(data) & (data.f_hz < 0.5 * rate)
    f = data.f_hz[keep]
    if f.size < 3:
        return float("nan"), float("nan")
    sensor = np.ones(f.size, dtype=complex)
    for factor in full.chain.sensor().factors:
        sensor = sensor * factor.response(f)
    measured = data.response[keep] / sensor
    assert full.model is not None  # tune_reduced_for_loop's precondition
    fitted = _chain_response(full.model, full.chain, f, rate)
    if chain.filter_method == "zoh":
        Gh = _chain_response(model, chain, f, rate)
    else:
        Gh = model.at(tustin_s(f, rate, prewarp_hz=prewarp_hz))
    Gs = slave_contact_response(testbed.slave, testbed.environment, testbed.loop, f)
    Gs = Gs * np.exp(-2j * np.pi * f / rate) ** testbed.loop.delay_samples
    return tuple(min(lambda_max_from_response(f, (G - Gh) * Gs).lambda_max, LAMBDA_CAP)  # type: ignore[return-value]
                 for G in (measured, fitted))


@dataclass(frozen=True)
class _ContactLoops:
    """The responses a candidate is judged against, evaluated once (:func:`tune_reduced_for_loop`)."""

    rate_hz: float
    prewarp_hz: float | None
    grid: np.ndarray  # the loop's frequency grid [Hz]
    slave: np.ndarray  # Gs z^-d on the grid
    masters: list[np.ndarray]  # Gf_zoh of every grip on the grid
    f_band: np.ndarray  # a finer grid over the band fit's band, for the sign rule
    nominal: np.ndarray  # Gf_zoh of the fitted master on f_band
    s_grid: np.ndarray  # tustin_s of grid and of f_band: where Ghat(s) is the exported filter's response
    s_band: np.ndarray

    chain: Chain  # the reduced model's chain: the loop runs through its drive, the filter carries it
    sampled: bool  # the filter is the exact sampled chain (method "zoh"), else Tustin

    @classmethod
    def evaluated(cls, testbed, grips: list[FullModel], master: FullModel, band_hz, prewarp_hz: float | None,
                  n_grid: int, chain: Chain, sampled: bool) -> _ContactLoops:
        rate = testbed.loop.rate_hz
        grid = default_grid(rate, n=n_grid)
        zi = np.exp(-2j * np.pi * grid / rate)
        Gs = slave_contact_response(testbed.slave, testbed.environment, testbed.loop, grid)
        Gs = Gs * zi**testbed.loop.delay_samples
        # The sign rule is checked on a finer grid than the loop's: a candidate's lightly damped peak
        # can fall between the loop grid's points (the Nyquist search interpolates; this cannot).
        f_band = np.geomspace(band_hz[0], band_hz[1], 1000)
        if sampled:
            masters = [_chain_response(g, chain, grid, rate) for g in grips]
            nominal = _chain_response(master, chain, f_band, rate)
        else:
            masters = [master_zoh_response(g, grid, rate) for g in grips]
            nominal = master_zoh_response(master, f_band, rate)
        return cls(rate_hz=rate, prewarp_hz=prewarp_hz, grid=grid, slave=Gs, masters=masters, f_band=f_band,
                   nominal=nominal, s_grid=tustin_s(grid, rate, prewarp_hz=prewarp_hz),
                   s_band=tustin_s(f_band, rate, prewarp_hz=prewarp_hz), chain=chain, sampled=sampled)

    def filter_at_grid(self, model: ReducedModel) -> np.ndarray:
        """Ghat as the exported filter, on the loop's grid: Tustin, or the exact sampled chain."""
        if self.sampled:
            return _chain_response(model, self.chain, self.grid, self.rate_hz)
        return model.at(self.s_grid)

    def filter_at_band(self, model: ReducedModel) -> np.ndarray:
        if self.sampled:
            return _chain_response(model, self.chain, self.f_band, self.rate_hz)
        return model.at(self.s_band)

    def worst_lambda(self, model: ReducedModel) -> float:
        """min over the grips of lambda_max of L1 = (Gf - Ghat) z^-d Gs, Ghat the exported filter."""
        Gh = self.filter_at_grid(model)
        return min(min(lambda_max_from_response(self.grid, (Gf - Gh) * self.slave).lambda_max, LAMBDA_CAP)
                   for Gf in self.masters)

    def max_re_ratio(self, model: ReducedModel) -> float:
        """max over the band of Re(Ghat/Gf), nominal Gf (Eq. 6 keeps its sign below 1)."""
        return float(np.max(np.real(self.filter_at_band(model) / self.nominal)))


def _chain_response(model: FullModel | ReducedModel, chain: Chain, f_hz, rate_hz: float) -> np.ndarray:
    """The model sampled with the force held over each loop tick through what acts on it: a master
    (a full model) through the chain's drive (its delay, pole and roll-off act on every force the
    loop commands), a reduced model through everything its filter carries
    (:meth:`sysid.chain.Chain.filter`'s response)."""
    path = chain.drive() if isinstance(model, FullModel) else chain.device()
    return path.response(model, f_hz, rate_hz, sensor=False)


def _grid_search(loops: _ContactLoops, start: ReducedFit, full: FullFit) -> list[tuple[float, float, tuple]]:
    """(worst lambda_max, max Re(Ghat/Gf), theta) over mass x0.25..x4 of the band fit, resonance
    x0.7..x1.4 and damping ratio 0.005..0.4, theta = log(m, f_r, zeta)."""
    m0 = start.model.mass
    f0 = start.model.resonance_hz if start.model.resonance_hz > 0 else full.resonances_hz[-1]
    candidates = []
    with np.errstate(all="ignore"):
        for m in m0 * np.geomspace(0.25, 4.0, 13):
            for fr in f0 * np.geomspace(0.7, 1.4, 15):
                for zeta in (0.005, 0.01, 0.02, 0.03, 0.05, 0.1, 0.2, 0.4):
                    theta = np.log([m, fr, zeta])
                    cand = ReducedModel.from_resonance(*np.exp(theta))
                    candidates.append((loops.worst_lambda(cand), loops.max_re_ratio(cand), tuple(theta)))
    return candidates


def _refined(loops: _ContactLoops, candidates: list[tuple[float, float, tuple]], limit: float) -> ReducedModel | None:
    """The best worst case among the candidates with max Re(Ghat/Gf) <= limit, refined by
    Nelder-Mead from the three best; None when no candidate keeps the limit."""
    from scipy.optimize import minimize

    ok = sorted((c for c in candidates if c[1] <= limit), key=lambda c: -c[0])
    if not ok:
        return None

    def cost(t):
        cand = ReducedModel.from_resonance(*np.exp(t))
        return -loops.worst_lambda(cand) if loops.max_re_ratio(cand) <= limit else 0.0

    val, theta = ok[0][0], np.array(ok[0][2])
    with np.errstate(all="ignore"):
        for _, _, t0 in ok[:3]:
            res = minimize(cost, np.array(t0), method="Nelder-Mead",
                           options={"maxfev": 150, "xatol": 1e-3, "fatol": 1e-3})
            if -res.fun > val:
                val, theta = -res.fun, res.x
    return ReducedModel.from_resonance(*np.exp(theta))
