"""The coupled master of an N-axis device: G_hat(s) = (M s^2 + B s + K)^-1.

The paper's reduced model 1/(m s^2 + b s + k) (Eq. 7) is one axis of a master whose axes are
coupled through the linkage, the hand and the cable drives: a force on axis i moves axis j. With
the forces f and the positions x of the N axes,

    M x'' + B x' + K x = f,    G_hat(s) = X(s) F(s)^-1 = (M s^2 + B s + K)^-1,

M, B, K symmetric positive definite (N x N, SI units of the log: kg, N s/m, N/m for a linear axis).
The N modes solve the quadratic eigenvalue problem det(M s^2 + B s + K) = 0, taken here from the
first-order form with state [x, v]: each complex pair s = w (-zeta +- j sqrt(1 - zeta^2)) is a mode
of frequency w/(2 pi) and damping ratio zeta, its shape the position part of the eigenvector
(normalised to unit length, the largest entry positive; real for proportional damping).

A log samples the master as a held force does (:func:`coupled_zoh_response`, with a delay of any
fraction of a period per entry); the cancellation of the coupled loop is judged by
:func:`coupled_attenuation`, the paper's |G| / |G - G_hat| (Eq. 6) in the worst direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.errors import ParameterError

__all__ = ["CoupledMode", "CoupledModel", "coupled_attenuation", "coupled_zoh_response"]


OUTPUT_ORDER = {"position": 0, "velocity": 1, "acceleration": 2}  # the derivative a sensor measures


@dataclass(frozen=True)
class CoupledMode:
    """One mode of a :class:`CoupledModel`: frequency [Hz], damping ratio, shape (N,) real."""

    frequency_hz: float
    damping_ratio: float
    shape: tuple[float, ...]


@dataclass(frozen=True, eq=False)
class CoupledModel:
    """G_hat(s) = (M s^2 + B s + K)^-1 of an N-axis master (module docstring).

    Attributes
    ----------
    mass_matrix, damping_matrix, stiffness_matrix : (N, N) array_like
        M, B, K: symmetric positive definite (checked), SI units of the log.

    Examples
    --------
    >>> import numpy as np
    >>> from sysid.coupled import CoupledModel
    >>> g = CoupledModel(np.diag([0.1, 0.1]), np.diag([2.0, 2.0]), [[2e4, -5e3], [-5e3, 2e4]])
    >>> g.n_axes, [round(m.frequency_hz, 1) for m in g.modes()]
    (2, [61.6, 79.6])
    """

    mass_matrix: np.ndarray
    damping_matrix: np.ndarray
    stiffness_matrix: np.ndarray

    def __post_init__(self) -> None:
        names = ("mass_matrix", "damping_matrix", "stiffness_matrix")
        mats = [np.array(getattr(self, n), dtype=float) for n in names]
        n = mats[0].shape[0] if mats[0].ndim == 2 else 0
        for name, m in zip(names, mats, strict=True):
            if m.ndim != 2 or m.shape != (n, n) or n == 0:
                raise ParameterError(f"{name} has shape {m.shape}: expected (N, N) like mass_matrix's "
                                     f"{mats[0].shape}")
            if not np.all(np.isfinite(m)):
                raise ParameterError(f"{name} has non-finite entries")
            if not np.allclose(m, m.T, rtol=1e-9, atol=1e-12 * np.max(np.abs(m))):
                raise ParameterError(f"{name} must be symmetric (max |A - A^T| = {np.max(np.abs(m - m.T)):.3g})")
            m = 0.5 * (m + m.T)
            smallest = float(np.min(np.linalg.eigvalsh(m)))
            if not smallest > 0:
                raise ParameterError(f"{name} must be positive definite (smallest eigenvalue {smallest:.3g})")
            m.setflags(write=False)
            object.__setattr__(self, name, m)

    @property
    def n_axes(self) -> int:
        return int(self.mass_matrix.shape[0])

    def at(self, s) -> np.ndarray:
        """G_hat at complex ``s`` (any shape S): an array of shape S + (N, N)."""
        s = np.asarray(s, dtype=complex)[..., None, None]
        return np.linalg.inv(self.mass_matrix * s * s + self.damping_matrix * s + self.stiffness_matrix)

    def response(self, f_hz) -> np.ndarray:
        """G_hat(j 2 pi f) [m/N]: shape (len(f), N, N), entry [k, i, j] the motion of axis i per force on axis j."""
        return self.at(2j * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float)))

    def sampled_response(self, f_hz, fs_hz: float, *, delays_s=None, output_kind: str = "position") -> np.ndarray:
        """The response a log sampled at ``fs_hz`` sees, force j acting ``delays_s[j]`` late
        (:func:`coupled_zoh_response`); (nf, N, N), position-normalised."""
        n = self.n_axes
        delays = np.zeros((n, n)) if delays_s is None else np.broadcast_to(np.asarray(delays_s, float), (n, n))
        return coupled_zoh_response((self.mass_matrix, self.damping_matrix, self.stiffness_matrix), f_hz, fs_hz,
                                    delays, output_order=OUTPUT_ORDER[output_kind])

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, D) with state [x (N), v (N)], input the N forces, output the N positions."""
        n = self.n_axes
        M_inv = np.linalg.inv(self.mass_matrix)
        A = np.block([[np.zeros((n, n)), np.eye(n)],
                      [-M_inv @ self.stiffness_matrix, -M_inv @ self.damping_matrix]])
        B = np.vstack([np.zeros((n, n)), M_inv])
        C = np.hstack([np.eye(n), np.zeros((n, n))])
        return A, B, C, np.zeros((n, n))

    def modes(self) -> list[CoupledMode]:
        """The underdamped modes, ascending in frequency (overdamped pairs omitted)."""
        A = self.state_space()[0]
        lam, V = np.linalg.eig(A)
        n = self.n_axes
        out = []
        for k in np.flatnonzero(lam.imag > 1e-9 * np.abs(lam)):
            shape = V[:n, k]
            shape = shape * np.exp(-1j * np.angle(shape[np.argmax(np.abs(shape))]))  # its largest entry real
            real = np.real(shape) / np.linalg.norm(shape)
            out.append(CoupledMode(float(abs(lam[k]) / (2 * np.pi)), float(-lam[k].real / abs(lam[k])),
                                   tuple(float(v) for v in real)))
        return sorted(out, key=lambda m: m.frequency_hz)


def coupled_zoh_response(mats, f_hz, fs_hz: float, delays_s, *, output_order: int = 0) -> np.ndarray:
    """The sampled response of (M s^2 + B s + K)^-1 with a held force and a delay per entry: (nf, N, N).

    Parameters
    ----------
    mats : (M, B, K)
        Positive definite (not checked: :class:`CoupledModel` checks them).
    f_hz : array_like
    fs_hz : float
    delays_s : (N, N) array_like
        tau_ij [s] >= 0 of entry (i, j): force j's delay plus output i's latency.
    output_order : {0, 1, 2}
        Position, velocity or acceleration sampled; the result is divided by (j w)^n, as an ETFE is.

    Notes
    -----
    With A = V diag(lambda) V^-1 (state [x, v]), mu = e^{lambda T}, and tau_ij = (d + eps) T, the held
    force of period k acts from kT + eps T, so

        G_ij(z) = z^-d sum_n C_in R_nj (a1_n z^-1 + a2_n) / (z - mu_n),
        a1 = (mu - e^{lambda (1 - eps) T}) / lambda,  a2 = (e^{lambda (1 - eps) T} - 1) / lambda,

    R = V^-1 B, the modified z-transform of a delayed zero-order hold (Franklin, Powell & Workman,
    *Digital Control of Dynamic Systems*, 3rd ed., Sec. 4.4.5). It is the response of
    :func:`sysid.state_space.delayed_zoh`'s discrete system (a test holds them equal to 1e-12) in
    residue form, 60 times faster: the form a fit evaluates thousands of times. eps = 0 is
    :func:`sysid.sampled.ss_zoh_response`. A velocity output reads v (C = [0 I]), an acceleration
    M^-1 (f - B v - K x) with the force held before kT.
    """
    M, Bm, K = (np.asarray(m, dtype=float) for m in mats)
    n = M.shape[0]
    M_inv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-M_inv @ K, -M_inv @ Bm]])
    B = np.vstack([np.zeros((n, n)), M_inv])
    C = (np.hstack([np.eye(n), np.zeros((n, n))]), np.hstack([np.zeros((n, n)), np.eye(n)]), A[n:])[output_order]
    T = 1.0 / fs_hz
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    z = np.exp(2j * np.pi * f * T)
    lam, V = np.linalg.eig(A)
    d, eps = np.divmod(np.asarray(delays_s, dtype=float) / T, 1.0)
    late = np.exp(lam[None, None, :] * (1.0 - eps[:, :, None]) * T)  # (N, N, 2N)
    coeff = (C @ V)[:, None, :] * np.linalg.solve(V, B).T[None, :, :]  # C_in R_nj
    pole = 1.0 / (z[:, None] - np.exp(lam * T)[None, :])  # (nf, 2N); |mu| < 1 for a stable model
    g = (np.einsum("ijn,fn->fij", coeff * (np.exp(lam * T) - late) / lam, pole) / z[:, None, None]
         + np.einsum("ijn,fn->fij", coeff * (late - 1.0) / lam, pole))
    if output_order == 2:  # the held force's direct feedthrough to the acceleration, one period late
        g = g + M_inv[None] / z[:, None, None]
    return g * z[:, None, None] ** -d[None] / (2j * np.pi * f)[:, None, None] ** output_order


def coupled_attenuation(G: np.ndarray, G_hat: np.ndarray) -> np.ndarray:
    """1 / sigma_max((G - G_hat) G^-1) over the last two axes: how much a coupled cancellation
    attenuates the motion the loop's forces induce (x = G f leaves (G - G_hat) f = E x), in the worst
    direction: the paper's |G| / |G - G_hat| (Eq. 6) for N axes."""
    E = np.swapaxes(np.linalg.solve(np.swapaxes(G, -1, -2), np.swapaxes(G - G_hat, -1, -2)), -1, -2)
    return 1.0 / np.maximum(np.linalg.norm(E, ord=2, axis=(-2, -1)), 1e-300)
