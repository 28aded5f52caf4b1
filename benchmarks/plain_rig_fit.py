"""The plain scipy script a user would write to fit one mode and a delay to a rig's logs (the bench's
reference for ``teleid fit``'s time on the rig-size and the accelerometer logs).

What it does, with numpy and scipy only, and nothing of teleid:

1. read each ``time,<input>,<output>`` CSV trial with :func:`numpy.loadtxt`; the output kind
   (``position``, ``velocity`` or ``acceleration``) from the header's third name, the sample rate
   from the time column;
2. the H1 estimate over all trials, H = sum_i S_fx,i / sum_i S_ff,i, and its coherence, with
   :func:`scipy.signal.csd` and :func:`scipy.signal.welch` (Hann windows of ``--segment`` seconds,
   half overlapping);
3. the peak of the accelerance |H (j w)^(2 - n)| (n = 0, 1, 2 for the output kind; a structural
   mode stands out of its flat mass line) among the bins above ``--f-min`` with a coherence of at
   least 0.8, and the band 0.5 to 2 times its frequency;
4. one :func:`scipy.optimize.least_squares` fit over that band of

       G(s) = (j w)^n e^{-s tau} / (m s^2 + b s + k)

   to the relative complex error (G - H) / |H|, from a start read off the peak (resonance, height,
   a damping ratio of 0.05, the sign that matches the data's: a sensor wired the other way round
   gives negative m, b, k) with tau >= 0 bounded to a tenth of a second.

It writes a JSON of (m, b, k, tau, resonance) and prints one line. It does none of what teleid adds
(leakage, intersample, the structure search, held-out verdicts, uncertainties, a sensor's filters).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import csd, welch

KINDS = {"position": 0, "velocity": 1, "acceleration": 2}


def read_trial(path: str) -> tuple[float, np.ndarray, np.ndarray, str]:
    with open(path) as fh:
        kind = fh.readline().strip().split(",")[2].strip().lower()
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    return 1.0 / np.median(np.diff(data[:, 0])), data[:, 1], data[:, 2], kind


def h1(trials, segment_s: float):
    """(f, H1, coherence) over all trials: summed cross- and auto-spectra."""
    sums = None
    for fs, force, out, _ in trials:
        n = int(segment_s * fs)
        f, pxy = csd(force, out, fs=fs, nperseg=n)
        _, pxx = welch(force, fs=fs, nperseg=n)
        _, pyy = welch(out, fs=fs, nperseg=n)
        sums = (pxy, pxx, pyy) if sums is None else tuple(a + b for a, b in zip(sums, (pxy, pxx, pyy)))
    sxy, sxx, syy = sums
    return f, sxy / sxx, np.abs(sxy) ** 2 / (sxx * syy)


def model(p, s, n):
    m, b, k, tau = p
    return s**n * np.exp(-s * tau) / (m * s**2 + b * s + k)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("csv", nargs="+")
    ap.add_argument("-o", "--output", required=True)
    ap.add_argument("--segment", type=float, default=0.5, help="Welch segment [s]")
    ap.add_argument("--f-min", type=float, default=20.0, help="lowest frequency the peak is looked for at [Hz]")
    args = ap.parse_args(argv)

    trials = [read_trial(p) for p in args.csv]
    n = KINDS[trials[0][3]]
    f, H, coh = h1(trials, args.segment)
    keep = f > 0
    f, H, coh = f[keep], H[keep], coh[keep]
    w = 2 * np.pi * f
    pos = np.abs(H / (1j * w) ** n)
    above = (f >= args.f_min) & (coh >= 0.8)
    i = np.nonzero(above)[0][np.argmax((pos * w**2)[above])]
    band = (f >= 0.5 * f[i]) & (f <= 2.0 * f[i])
    s, Hb = 1j * w[band], H[band]

    wp = w[i]
    m0 = 1.0 / (2 * 0.05 * wp**2 * pos[i])
    start = np.array([m0, 2 * 0.05 * m0 * wp, m0 * wp**2, 0.0])
    if np.real(np.vdot(model(start, s, n), Hb)) < 0:  # the data's sign is the other one
        start[:3] = -start[:3]

    def residuals(p):
        r = (model(p, s, n) - Hb) / np.abs(Hb)
        return np.concatenate([r.real, r.imag])

    lo = [-np.inf, -np.inf, -np.inf, 0.0]
    hi = [np.inf, np.inf, np.inf, 0.1]
    sol = least_squares(residuals, start, bounds=(lo, hi), x_scale=np.abs(start) + [0, 0, 0, 1e-3])
    m, b, k, tau = sol.x
    f_r = float(np.sqrt(k / m) / (2 * np.pi)) if k / m > 0 else float("nan")
    result = {"mass": m, "damping": b, "stiffness": k, "delay_s": tau, "resonance_hz": f_r,
              "band_hz": [float(f[band][0]), float(f[band][-1])], "cost": float(sol.cost), "output_kind": trials[0][3]}
    with open(args.output, "w") as fh:
        json.dump(result, fh, indent=2)
    print(f"resonance {f_r:.1f} Hz, delay {1e3 * tau:.3f} ms, band {f[band][0]:.0f}-{f[band][-1]:.0f} Hz; "
          f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
