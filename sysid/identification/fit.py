"""One structure fitted to one set of bins: the model and the chain's factors together.

The ETFE measures the plant (Eq. 7's reduced model or Fig. 7a's two masses) through the chain
(:mod:`sysid.chain`): the factors a :class:`Structure` fits and those a :class:`Context` holds
fixed. A bare reduced structure is compared as the Tustin filter the cancellation runs (Sec. 6),
every other one as the exact sampled chain. theta holds the plant's parameters (reduced: log 1/m,
log f_r, log zeta; full: the logs of the six), then each factor's. The fit minimises
sum_k |w_k (M_k - G_k)|^2 by bounded Levenberg-Marquardt, the Jacobian by forward differences.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from sysid.chain import FACTOR_KINDS, Chain, Delay, Factor, Factored, Gain, evaluate, mode_part, two_mass_part
from sysid.errors import FitError
from sysid.identification.bins import OUTPUT_ORDER, Bins
from sysid.identification.least_squares import levenberg_marquardt
from sysid.models import FullModel, ReducedModel

__all__ = ["PLANT_NAMES", "Context", "Fit", "Solve", "Spec", "Structure", "at_bound", "bounds", "by_initial_cost",
           "fit_structure", "responses"]

PLANT_NAMES = {"reduced": ("log inverse_mass", "log resonance_hz", "log damping_ratio"),
               "full": tuple(f"log {n}" for n in ("motor_mass", "handle_mass", "transmission_stiffness",
                                                  "transmission_damping", "user_stiffness", "user_damping"))}
ROBUST_FALLBACK_CHI = 5.0  # fit_structure(weights="robust+sigma"): above this chi_rms the robust stage is kept
_ORDER = {kind: i for i, kind in enumerate(FACTOR_KINDS)}


@dataclass(frozen=True, order=True)
class Spec:
    """A factor a structure fits: its kind and, for a sensor filter, its order."""

    rank: int = field(init=False, repr=False)
    kind: type[Factor] = field(compare=False)
    order: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "rank", _ORDER[self.kind])

    @property
    def label(self) -> str:
        return self.kind.LABEL + (str(self.order) if self.kind.LABEL in ("highpass", "lowpass") else "")

    @property
    def n_params(self) -> int:
        return len(self.kind.NAMES)


@dataclass(frozen=True)
class Structure:
    """A plant ("reduced" or "full") and the factors fitted with it, in the canonical order."""

    plant: str = "reduced"
    specs: tuple[Spec, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "specs", tuple(sorted(self.specs)))
        out, i = [], 3 if self.plant == "reduced" else 6
        for s in self.specs:
            out.append((s, slice(i, i + s.n_params)))
            i += s.n_params
        object.__setattr__(self, "_slices", tuple(out))

    @classmethod
    def of(cls, plant: str, *specs: tuple[type[Factor], int] | type[Factor]) -> Structure:
        return cls(plant, tuple(Spec(*s) if isinstance(s, tuple) else Spec(s) for s in specs))

    @property
    def n_plant(self) -> int:
        return 3 if self.plant == "reduced" else 6

    @property
    def n_params(self) -> int:
        return self.n_plant + sum(s.n_params for s in self.specs)

    @property
    def bare(self) -> bool:
        return not self.specs

    def label(self) -> str:
        return "+".join([self.plant, *(s.label for s in self.specs)])

    def get(self, kind: type[Factor]) -> Spec | None:
        return next((s for s in self.specs if s.kind is kind), None)

    def plus(self, kind: type[Factor], order: int = 1) -> Structure:
        return Structure(self.plant, tuple(s for s in self.specs if s.kind is not kind) + (Spec(kind, order),))

    def minus(self, kind: type[Factor]) -> Structure:
        return Structure(self.plant, tuple(s for s in self.specs if s.kind is not kind))

    def slices(self) -> tuple[tuple[Spec, slice], ...]:
        """Each spec with the slice of theta that holds its parameters."""
        return self._slices  # type: ignore[attr-defined]

    def names(self) -> list[str]:
        return list(PLANT_NAMES[self.plant]) + [n for s in self.specs for n in s.kind.NAMES]

    def tustin(self, context: Context) -> bool:
        """Compared as the Tustin filter: a bare reduced structure, nothing but a gain fixed."""
        return self.plant == "reduced" and self.bare and context.fixed.filter_method == "tustin" \
            and context.intersample == "zoh"

    def factors(self, theta, context: Context) -> Chain:
        """The fitted factors of ``theta`` with the context's fixed ones."""
        p = np.asarray(theta, dtype=float)
        mode_hz = float(np.exp(p[1])) if self.plant == "reduced" else float("nan")
        fitted = tuple(s.kind.make(s.kind.values_of(p[sl][None, :], mode_hz)[0], s.order) for s, sl in self.slices())
        return Chain(fitted) + context.fixed

    def plant_model(self, theta) -> ReducedModel | FullModel:
        p = np.exp(np.asarray(theta, dtype=float)[: self.n_plant])
        if self.plant == "full":
            return FullModel.from_vector(p)
        return ReducedModel.from_resonance(1.0 / p[0], p[1], p[2])


@dataclass(frozen=True)
class Context:
    """What a fit holds fixed: the log's sampling, the declared factors, the polarity."""

    fs_hz: float
    output_order: int = 0  # position, velocity or acceleration
    intersample: str = "zoh"
    fixed: Chain = field(default_factory=Chain)  # the declared factors and the Gain with the polarity
    polarity_known: bool = False  # declared: the fits do not question it
    delay_known: bool = False  # --delay-ms (in fixed unless zero): no row fits a delay
    leak_hz: float | None = None  # an antiresonance's leak starts here (a decade below the band)
    settled: frozenset = frozenset()  # SENSOR.json keys: no row fits, no reading questions, what they settle
    fixed_parts: tuple = field(init=False, repr=False, compare=False)  # the fixed factors' parts, once

    def __post_init__(self) -> None:
        object.__setattr__(self, "fixed_parts", tuple(f.own_part() for f in self.fixed.factors))

    @classmethod
    def of(cls, fr, **fixed) -> Context:
        """The context of a frequency response alone: polarity +1, nothing declared."""
        return cls(fs_hz=fr.sample_rate_hz, output_order=OUTPUT_ORDER[fr.output_kind], intersample=fr.intersample,
                   **fixed)

    @property
    def polarity(self) -> int:
        return self.fixed.polarity

    def with_polarity(self, sign: int) -> Context:
        return replace(self, fixed=self.fixed.with_factor(Gain(self.fixed.sensor_gain, sign)))

    def declares(self, kind: type[Factor]) -> bool:
        return self.fixed.get(kind) is not None or (kind.ROLE == "sensor" and kind.SETTLED_BY in self.settled)


def responses(structure: Structure, thetas, f_hz, context: Context, f_spread=None) -> np.ndarray:
    """The model of each row of ``thetas`` (B, P) at ``f_hz`` as the log measures it, (B, N); with
    ``f_spread`` the mean of its values at f -+ the spread (a thinned group's mean to second order)."""
    thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
    f = np.asarray(f_hz, dtype=float)
    if f_spread is not None and np.any(f_spread > 0):
        wide = np.flatnonzero(f_spread > 0)
        M = responses(structure, thetas, np.concatenate([f - f_spread, f[wide] + f_spread[wide]]), context)
        out = M[:, : f.size]
        out[:, wide] = 0.5 * (out[:, wide] + M[:, f.size:])
        return out
    B = thetas.shape[0]
    p = np.exp(thetas[:, : structure.n_plant])
    model: Factored = mode_part(p) if structure.plant == "reduced" else two_mass_part(p)
    mode_hz = p[:, 1] if structure.plant == "reduced" else np.full(B, np.nan)
    for spec, sl in structure.slices():
        model.times(**spec.kind.part(spec.kind.values_of(thetas[:, sl], mode_hz), spec.order))
    for part in context.fixed_parts:  # the fixed factors, broadcast to B rows
        model.times(**{k: (np.broadcast_to(v, (B, *np.shape(v)[1:])) if np.ndim(v) == 2 else v)
                       for k, v in part.items()})
    return evaluate(model, f, context.fs_hz, intersample=context.intersample, output_order=context.output_order,
                    tustin_form=structure.tustin(context))


def bounds(structure: Structure, bins: Bins, context: Context) -> tuple[np.ndarray, np.ndarray]:
    """Box bounds of theta: each factor's own, the reduced mode's f_lo/20 .. min(f_hi, fs/2) (above, a
    roll-off's pole pair would play it) and damping ratio 1e-3..5; the full model's free."""
    n = structure.n_params
    lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
    f_lo, f_hi = bins.band_hz
    if structure.plant == "reduced":
        lb[1], ub[1] = np.log(f_lo / 20), np.log(min(f_hi, 0.5 * context.fs_hz))
        lb[2], ub[2] = np.log(1e-3), np.log(5.0)
    for spec, sl in structure.slices():
        lb[sl], ub[sl] = spec.kind.bounds(bins.band_hz, context.fs_hz, spec.order)
    return lb, ub


@dataclass(frozen=True)
class Fit:
    """One structure fitted to one set of bins; ``chi2`` = sum |M - G|^2 / sigma^2."""

    structure: Structure
    theta: np.ndarray
    chi2: float
    bins: Bins = field(repr=False)
    context: Context = field(repr=False)
    nfev: int = 0
    weights: str = "sigma"
    converged: bool = True

    @property
    def dof(self) -> float:
        """Every complex bin counts once and each real parameter absorbs half a bin."""
        return max(self.bins.n - 0.5 * self.structure.n_params, 1.0)

    @property
    def chi_rms(self) -> float:
        """sqrt(chi^2 / dof): ~1 when the model explains the data to the spread of the trials."""
        return float(np.sqrt(self.chi2 / self.dof))

    @property
    def chi_median(self) -> float:
        """sqrt(median |r/sigma|^2 / ln 2): chi_rms, blind to a few bins whose errors repeat in every trial."""
        r = (self.response() - self.bins.response) / self.bins.sigma
        return float(np.sqrt(np.median(np.abs(r) ** 2) / np.log(2.0)))

    def response(self, f_hz=None) -> np.ndarray:
        """At the bins (each thinned bin as its group's mean), or at ``f_hz``."""
        if f_hz is None:
            return responses(self.structure, self.theta, self.bins.f_hz, self.context, self.bins.f_spread)[0]
        return responses(self.structure, self.theta, f_hz, self.context)[0]

    @property
    def cost(self) -> float:
        """sum |w_k (M_k - G_k)|^2 with the weights the solution was found with."""
        return float(np.sum(np.abs((self.response() - self.bins.response) * self.bins.weight(self.weights)) ** 2))

    @property
    def plant(self) -> ReducedModel | FullModel:
        return self.structure.plant_model(self.theta)

    @property
    def chain(self) -> Chain:
        return self.structure.factors(self.theta, self.context)

    def refit(self, bins: Bins, max_nfev: int = 200) -> Fit:
        """This structure refitted on other bins from this solution (kept as it is when that fails)."""
        try:
            return fit_structure(bins, self.structure, self.context, [self.theta],
                                 weights="robust+sigma" if self.weights == "robust" else "sigma",
                                 solve=Solve(max_nfev=max_nfev, max_starts=1))
        except FitError:
            with np.errstate(all="ignore"):
                M = responses(self.structure, self.theta, bins.f_hz, self.context, bins.f_spread)[0]
            return replace(self, bins=bins, chi2=float(np.sum(np.abs((M - bins.response) / bins.sigma) ** 2)))


def at_bound(fit: Fit) -> dict[str, tuple[str, float]]:
    """The parameters of ``fit`` within 1e-6 of a bound: name -> ("lower" or "upper", the bound)."""
    lb, ub = bounds(fit.structure, fit.bins, fit.context)
    out = {}
    for k, name in enumerate(fit.structure.names()):
        for side, edge in (("lower", lb[k]), ("upper", ub[k])):
            if np.isfinite(edge) and abs(fit.theta[k] - edge) <= 1e-6 * max(1.0, abs(edge)):
                out[name.removeprefix("log ")] = (side, float(np.exp(edge)) if name.startswith("log ") else float(edge))
    return out


class _Residual:
    """The weighted residual (real and imaginary parts stacked) and its forward-difference Jacobian."""

    def __init__(self, structure: Structure, bins: Bins, context: Context, weight: np.ndarray):
        self.structure, self.bins, self.context, self.weight = structure, bins, context, weight
        self.delay_index = next((sl.start for s, sl in structure.slices() if s.kind is Delay), -1)

    def complex(self, thetas: np.ndarray) -> np.ndarray:
        M = responses(self.structure, thetas, self.bins.f_hz, self.context, self.bins.f_spread)
        return (M - self.bins.response[None, :]) * self.weight[None, :]

    def costs(self, thetas: np.ndarray) -> np.ndarray:
        return np.sum(np.abs(self.complex(thetas)) ** 2, axis=1)

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        r = self.complex(theta[None, :])[0]
        return np.concatenate([r.real, r.imag])

    def jacobian(self, theta: np.ndarray) -> np.ndarray:
        step = np.where(np.arange(theta.size) == self.delay_index, 1e-3 / self.context.fs_hz,
                        1e-7 * np.maximum(1.0, np.abs(theta)))
        r = self.complex(np.vstack([theta, theta + np.diag(step)]))
        d = (r[1:] - r[0][None, :]) / step[:, None]
        return np.concatenate([d.real, d.imag], axis=1).T


def _solve(residual: _Residual, theta0, box, max_nfev: int, tol: float):
    try:
        sol = levenberg_marquardt(residual, residual.jacobian, theta0, box, max_nfev=max_nfev, xtol=tol, ftol=tol)
    except (ValueError, np.linalg.LinAlgError):
        return None
    return sol if np.isfinite(sol.cost) else None


def _raced(residual: _Residual, starts: list, box, race: int, max_nfev: int, tol: float):
    """Each start solved for ``race`` evaluations, the two lowest then to ``max_nfev`` in all; the best."""
    heats = [sol for sol in (_solve(residual, t, box, race, tol) for t in starts) if sol is not None]
    finals = [sol if sol.converged else (_solve(residual, sol.x, box, max_nfev - race, tol) or sol)
              for sol in sorted(heats, key=lambda sol: sol.cost)[:2]]
    return min(finals, key=lambda sol: sol.cost, default=None)


def by_initial_cost(bins: Bins, structure: Structure, context: Context, starts, *,
                    weights: str = "sigma") -> list[np.ndarray]:
    """``starts`` (clipped into the bounds) in the order of their cost with ``weights``, lowest first."""
    lb, ub = bounds(structure, bins, context)
    starts = [np.clip(np.asarray(t, dtype=float), lb, ub) for t in starts]
    if len(starts) < 2:
        return starts
    with np.errstate(all="ignore"):
        costs = _Residual(structure, bins, context, bins.weight(weights.split("+")[0])).costs(np.array(starts))
    return [starts[i] for i in np.argsort(np.where(np.isfinite(costs), costs, np.inf), kind="stable")]


@dataclass(frozen=True)
class Solve:
    """How hard :func:`fit_structure` works; with ``race``, each start first gets ``race`` evaluations and
    the two lowest go on to ``max_nfev`` (a start's basin shows after a few steps, not in its cost)."""

    max_nfev: int = 200
    max_starts: int = 3
    tol: float = 1e-10
    race: int = 0


def fit_structure(bins: Bins, structure: Structure, context: Context, starts, *, weights: str = "sigma",
                  solve: Solve = Solve()) -> Fit:
    """Weighted complex least squares of ``structure`` from the best of ``starts`` (the first always
    solved, the others in the order of their cost); FitError when none gives a finite solution.
    ``weights`` "robust+sigma" polishes the robust solution with 1/sigma (alone, 1/sigma can trade a
    noisy structural band for precise low bins), kept when its chi_rms is at most ROBUST_FALLBACK_CHI."""
    lb, ub = bounds(structure, bins, context)
    inner = np.where(np.isfinite(ub - lb), 1e-9 * (ub - lb), 0.0)
    starts = [np.clip(np.asarray(t, dtype=float), lb + inner, ub - inner) for t in starts]
    if not starts:
        raise FitError(f"no start values for the {structure.label()} fit")
    first = _Residual(structure, bins, context, bins.weight("sigma" if weights == "sigma" else "robust"))
    max_nfev, tol = solve.max_nfev, solve.tol
    with np.errstate(all="ignore"):
        if len(starts) > solve.max_starts:
            c0 = first.costs(np.array(starts))
            order = [0] + [i for i in np.argsort(c0, kind="stable") if i != 0]
            starts = [starts[i] for i in order[:solve.max_starts]]
        best = _raced(first, starts, (lb, ub), solve.race, max_nfev, tol) if solve.race and len(starts) > 2 else None
        for k, theta0 in enumerate(starts if best is None else []):
            sol = _solve(first, theta0, (lb, ub), max_nfev if k == 0 else max(max_nfev // 3, 40), tol)
            if sol is not None and (best is None or sol.cost < best.cost):
                best = sol
        if best is None:
            raise FitError(f"the {structure.label()} fit did not converge from any starting point")
        used = "sigma" if weights == "sigma" else "robust"
        if weights == "robust+sigma":
            pure = _Residual(structure, bins, context, bins.weight("sigma"))
            polished = _solve(pure, best.x, (lb, ub), max_nfev, tol)
            dof = max(bins.n - 0.5 * structure.n_params, 1.0)
            if polished is not None and 2 * polished.cost / dof <= ROBUST_FALLBACK_CHI**2:
                best, used = polished, "sigma"
        M = responses(structure, best.x, bins.f_hz, context, bins.f_spread)[0]
    chi2 = float(np.sum(np.abs((M - bins.response) / bins.sigma) ** 2))
    return Fit(structure=structure, theta=best.x, chi2=chi2, bins=bins, context=context, nfev=int(best.nfev),
               weights=used, converged=bool(best.converged))
