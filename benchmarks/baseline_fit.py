"""The plain script a competent new user would write for the paper's identification (the benchmark's baseline).

It does the job of ``teleid fit`` on CSV trials with numpy and scipy only, the way the paper
describes it (Sec. 5) and without teleid's additions (no leakage handling, no input-energy weighting,
no peak-based start, no loop-aware reduced fit):

1. read each ``time,force,position`` CSV with :func:`numpy.loadtxt`; the sample rate from the time
   column;
2. per trial, the ETFE H_i(k) = DFT(position)(k) / DFT(force)(k) (``numpy.fft.rfft``);
3. the trials averaged in the complex domain, H = mean_i H_i;
4. magnitude and unwrapped phase smoothed with a centred boxcar of ``--smooth`` bins;
5. the full model of the paper's Fig. 7(a) written out by hand,
   Gf(s) = (mh s^2 + (bm+bu) s + km+ku) / ((mm s^2 + bm s + km)(mh s^2 + (bm+bu) s + km+ku) - (bm s + km)^2),
   fitted by ``scipy.optimize.least_squares`` on the six physical parameters (log-parametrised so
   they stay positive) to the relative complex error (G - H)/|H| over the swept band, from a few
   starts drawn log-uniformly over physically plausible ranges; the best cost wins;
6. the reduced model of Eq. 7, 1/(m s^2 + b s + k), fitted the same way over a band around the
   structural peak (the largest |H| between 20 Hz and the top of the band: 0.5x to 2x its frequency);
7. ``scipy.signal.bilinear`` of the reduced model at the sample rate (the cancellation filter).

It writes a JSON with both models, their resonances and the filter, and prints one line.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import bilinear


def read_trial(path):
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    t, force, position = data[:, 0], data[:, 1], data[:, 2]
    fs = 1.0 / np.median(np.diff(t))
    return fs, force, position


def smooth(values, width):
    if width <= 1:
        return values
    kernel = np.ones(width) / width
    padded = np.pad(values, width // 2, mode="edge")
    return np.convolve(padded, kernel, mode="valid")[: values.size]


def full_model(p, s):
    mm, mh, km, bm, ku, bu = p
    num = mh * s**2 + (bm + bu) * s + km + ku
    den = (mm * s**2 + bm * s + km) * num - (bm * s + km) ** 2
    return num / den


def reduced_model(p, s):
    m, b, k = p
    return 1.0 / (m * s**2 + b * s + k)


def fit(model, H, s, starts):
    def residuals(logp):
        r = (model(np.exp(logp), s) - H) / np.abs(H)
        return np.concatenate([r.real, r.imag])

    best = None
    for p0 in starts:
        sol = least_squares(residuals, np.log(p0), method="lm", max_nfev=2000)
        if best is None or sol.cost < best.cost:
            best = sol
    return np.exp(best.x), best.cost


def resonances_hz(den):
    poles = np.roots(den)
    return sorted(abs(p) / (2 * np.pi) for p in poles if p.imag > 0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("csv", nargs="+")
    ap.add_argument("-o", "--output", required=True)
    ap.add_argument("--smooth", type=int, default=5, help="boxcar width in bins")
    ap.add_argument("--band", type=float, nargs=2, default=(0.5, 150.0), help="fit band [Hz]")
    ap.add_argument("--starts", type=int, default=5)
    args = ap.parse_args(argv)

    ratios = []
    for path in args.csv:
        fs, force, position = read_trial(path)
        ratios.append(np.fft.rfft(position) / np.fft.rfft(force))
    n = force.size
    f = np.fft.rfftfreq(n, 1.0 / fs)
    H = np.mean(ratios, axis=0)
    mag = smooth(np.abs(H), args.smooth)
    phase = smooth(np.unwrap(np.angle(H)), args.smooth)
    H = mag * np.exp(1j * phase)

    band = (f >= args.band[0]) & (f <= args.band[1])
    s = 2j * np.pi * f[band]
    rng = np.random.default_rng(0)
    lo = np.array([0.01, 0.01, 1e3, 0.1, 10.0, 0.5])
    hi = np.array([1.0, 1.0, 1e5, 20.0, 2e3, 50.0])
    starts = np.exp(rng.uniform(np.log(lo), np.log(hi), size=(args.starts, 6)))
    p_full, cost_full = fit(full_model, H[band], s, starts)
    mm, mh, km, bm, ku, bu = p_full
    den = [mm * mh, mm * (bm + bu) + mh * bm, mm * (km + ku) + mh * km + bm * bu, bm * ku + km * bu, km * ku]
    res_full = resonances_hz(den)

    above = (f > 20.0) & (f <= args.band[1])
    f_peak = f[above][np.argmax(np.abs(H[above]))]
    rband = (f >= 0.5 * f_peak) & (f <= 2.0 * f_peak)
    s_r = 2j * np.pi * f[rband]
    k0 = 1.0 / np.abs(H[above][np.argmax(np.abs(H[above]))]) / 10
    r_starts = [(k0 / (2 * np.pi * f_peak) ** 2, 0.1 * k0 / (2 * np.pi * f_peak), k0) for _ in range(1)]
    r_starts += [(m0, 1.0, m0 * (2 * np.pi * f_peak) ** 2) for m0 in (0.05, 0.2, 1.0)]
    p_red, cost_red = fit(reduced_model, H[rband], s_r, r_starts)
    m, b, k = p_red
    bz, az = bilinear([1.0], [m, b, k], fs=fs)

    result = {
        "full": {"parameters": dict(zip(["motor_mass", "handle_mass", "transmission_stiffness",
                                         "transmission_damping", "user_stiffness", "user_damping"],
                                        p_full.tolist())),
                 "resonances_hz": [float(r) for r in res_full], "cost": float(cost_full)},
        "reduced": {"parameters": {"mass": m, "damping": b, "stiffness": k},
                    "resonance_hz": float(np.sqrt(k / m) / (2 * np.pi)),
                    "band_hz": [float(f[rband][0]), float(f[rband][-1])], "cost": float(cost_red)},
        "filter": {"b": bz.tolist(), "a": az.tolist(), "sample_rate_hz": float(fs)},
    }
    with open(args.output, "w") as fh:
        json.dump(result, fh, indent=2)
    print("full-model resonances " + ", ".join(f"{r:.1f}" for r in res_full)
          + f" Hz; reduced {result['reduced']['resonance_hz']:.1f} Hz; wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
