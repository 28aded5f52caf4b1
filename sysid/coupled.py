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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.errors import ParameterError

__all__ = ["CoupledMode", "CoupledModel"]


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
