"""How much the coupled cancellation attenuates an N-axis master's induced motion (Eq. 6 for N axes).

For one axis the paper's figure is |G| / |G - G_hat| (Fig. 11). With N axes the loop's forces f
induce x = G f, the filter predicts G_hat f, and what reaches the slave is (G - G_hat) f =
E x, E = (G - G_hat) G^-1; the coupled figure is the attenuation in the worst direction,
1 / sigma_max(E), and its per-axis reading 1 / ||E[i, :]||_2 (how much of the induced motion is
left on axis i). Beside it, the per-axis cancellation (N one-axis filters, the diagonal of G_hat,
the coupling ignored): each axis's one-axis figure |G_ii| / |G_ii - G_hat_ii|, and the coupled
figure of that diagonal filter, 1 / sigma_max((G - diag G_hat) G^-1), which shows the coupling it
leaves.

Both are reported on the data and on the model:

* on the data, G is the logs' N x N response (:mod:`sysid.multiaxis.mimo_response`, H1)
  and G_hat the exported filter as the log sees it (its delays, through the sensor's polarity,
  gain and latency; ``include_delay=False`` leaves the delays out, as ``teleid export
  --without-delay`` does);
* on the model, G is the fitted model through its chain, sampled as the log samples it: the
  coupled figure is then infinite unless the filter differs from the model (the delay left out),
  and the diagonal filter's figure is what the model says the coupling costs a per-axis
  cancellation.

The band is the model's fit band where the logs' multiple coherence is at least 0.5 (``band_hz``
overrides); every range where a figure on the data falls below 1 (the cancellation amplifies) is a
warning with its worst value.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sysid.coupled import coupled_attenuation
from sysid.errors import InputError
from sysid.multiaxis.coupled_fit import AxisChains, sampled_response
from sysid.multiaxis.mimo_response import MatrixResponse, matrix_response_from_recording

__all__ = ["AttenuationFigures", "CoupledVerification", "verify_coupled"]

MIN_BAND_COHERENCE = 0.5


@dataclass(frozen=True)
class AttenuationFigures:
    """The figures over the band, on the data or on the model (module docstring); inf: exact."""

    coupled_min: float
    coupled_median: float
    coupled_at_modes: float
    coupled_per_axis: tuple[float, ...]  # median over the band of 1/||E[i, :]||
    per_axis_min: tuple[float, ...]  # |G_ii| / |G_ii - G_hat_ii|
    per_axis_median: tuple[float, ...]
    diagonal_min: float  # 1/sigma_max((G - diag G_hat) G^-1)
    diagonal_median: float

    def to_dict(self) -> dict:
        """The JSON keys; an exact figure (infinite) is null."""
        def v(x):
            return [v(e) for e in x] if isinstance(x, tuple) else None if not np.isfinite(x) else float(x)

        return {"coupled": {"min": v(self.coupled_min), "median": v(self.coupled_median),
                            "at_modes": v(self.coupled_at_modes), "per_axis": v(self.coupled_per_axis)},
                "per_axis": {"min": v(self.per_axis_min), "median": v(self.per_axis_median)},
                "diagonal_filter": {"min": v(self.diagonal_min), "median": v(self.diagonal_median)}}


@dataclass(frozen=True)
class CoupledVerification:
    """What ``teleid verify`` reports for an N-axis model."""

    axis_names: tuple[str, ...]
    band_hz: tuple[float, float]
    band_source: str
    n_bins: int
    n_trials: int
    data: AttenuationFigures
    model: AttenuationFigures
    include_delay: bool
    warnings: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        return {"n_axes": len(self.axis_names), "axis_names": list(self.axis_names), "band_hz": list(self.band_hz),
                "band_source": self.band_source, "n_bins": self.n_bins, "n_trials": self.n_trials,
                "include_delay": self.include_delay,
                "attenuation": {"data": self.data.to_dict(), "model": self.model.to_dict()},
                "warnings": list(self.warnings)}


def verify_coupled(mf, rec, *, band_hz=None, include_delay: bool = True, smooth: int | None = None
                   ) -> CoupledVerification:
    """Verify the coupled model ``mf`` (:class:`sysid.io.model_file.CoupledModelFile`) on the N-axis
    recording ``rec`` (module docstring).

    Raises
    ------
    InputError
        The recording's axes differ from the model's, or no bin of the band is coherent.
    """
    if rec.n_axes != mf.n_axes:
        raise InputError(f"{mf.source}: a {mf.n_axes}-axis model; the log has {rec.n_axes} axis(es)")
    if rec.output_kind != mf.output_kind:
        raise InputError(f"{mf.source}: fitted to {mf.output_kind} logs; the log holds {rec.output_kind}")
    mr = matrix_response_from_recording(rec, smooth=smooth)
    sel, band, source = _band(mr, mf, band_hz)
    f = mr.f_hz[sel]
    seen = AxisChains(mf.delays_s, mf.polarity, mf.sensor_gain, mf.sensor_latency_s)
    filt = seen if include_delay else replace(seen, delays_s=(0.0,) * mf.n_axes)
    G_model = sampled_response(mf.model, f, mr.sample_rate_hz, seen, output_kind=mr.output_kind)
    G_hat = sampled_response(mf.model, f, mr.sample_rate_hz, filt, output_kind=mr.output_kind)
    modes = np.zeros(f.size, bool)
    for m in mf.model.modes():
        modes |= (f >= 0.8 * m.frequency_hz) & (f <= 1.25 * m.frequency_hz)
    data = _figures(mr.response[sel], G_hat, modes)
    model = _figures(G_model, G_hat, modes)
    warnings = _amplifying(f, mr.response[sel], G_hat)
    return CoupledVerification(axis_names=mf.axis_names, band_hz=band, band_source=source, n_bins=int(sel.sum()),
                               n_trials=rec.n_trials, data=data, model=model, include_delay=include_delay,
                               warnings=warnings)


def _band(mr: MatrixResponse, mf, band_hz) -> tuple[np.ndarray, tuple[float, float], str]:
    if band_hz is not None:
        lo, hi = sorted(float(v) for v in band_hz)
        sel, source = (mr.f_hz >= lo) & (mr.f_hz <= hi), "given (--band)"
    else:
        lo, hi = mf.band_hz or (float(mr.f_hz[0]), float(mr.f_hz[-1]))
        sel = (mr.f_hz >= lo) & (mr.f_hz <= hi) & (mr.coherence.min(axis=1) >= MIN_BAND_COHERENCE)
        source = f"the model's fit band where every output's multiple coherence is at least {MIN_BAND_COHERENCE}"
    if not sel.any():
        raise InputError(f"{mf.source}: no bin of the logs lies in the band {lo:.4g}-{hi:.4g} Hz ({source})")
    f = mr.f_hz[sel]
    return sel, (float(f[0]), float(f[-1])), source


def _figures(G: np.ndarray, G_hat: np.ndarray, modes: np.ndarray) -> AttenuationFigures:
    with np.errstate(divide="ignore"):
        coupled = coupled_attenuation(G, G_hat)
        E = np.swapaxes(np.linalg.solve(np.swapaxes(G, -1, -2), np.swapaxes(G - G_hat, -1, -2)), -1, -2)
        rows = 1.0 / np.linalg.norm(E, axis=2)
        diag_hat = np.einsum("kii->ki", G_hat)
        one_axis = np.abs(np.einsum("kii->ki", G)) / np.abs(np.einsum("kii->ki", G) - diag_hat)
        diagonal = coupled_attenuation(G, np.einsum("ki,ij->kij", diag_hat, np.eye(G.shape[1])))

    def exact(v):  # an error of rounding only is no error: the filter is the model
        return np.where(v > 1e9, np.inf, v)

    coupled, rows, one_axis, diagonal = (exact(v) for v in (coupled, rows, one_axis, diagonal))
    return AttenuationFigures(
        coupled_min=float(np.min(coupled)), coupled_median=float(np.median(coupled)),
        coupled_at_modes=float(np.median(coupled[modes])) if modes.any() else float("nan"),
        coupled_per_axis=tuple(float(v) for v in np.median(rows, axis=0)),
        per_axis_min=tuple(float(v) for v in np.min(one_axis, axis=0)),
        per_axis_median=tuple(float(v) for v in np.median(one_axis, axis=0)),
        diagonal_min=float(np.min(diagonal)), diagonal_median=float(np.median(diagonal)))


def _amplifying(f: np.ndarray, G: np.ndarray, G_hat: np.ndarray) -> tuple[str, ...]:
    """A warning for every range of bins where the coupled cancellation amplifies (figure < 1)."""
    a = coupled_attenuation(G, G_hat)
    bad = a < 1.0
    out = []
    edges = np.flatnonzero(np.diff(np.r_[0, bad.astype(int), 0]))
    for lo, hi in zip(edges[::2], edges[1::2], strict=True):
        worst = lo + int(np.argmin(a[lo:hi]))
        out.append(f"the coupled cancellation amplifies the induced motion at {f[lo]:.4g}-{f[hi - 1]:.4g} Hz "
                   f"(worst {a[worst]:.3g} at {f[worst]:.4g} Hz, on the data)")
    return tuple(out)
