"""Discrete state-space systems: the exact zero-order hold of a multi-input chain, its response, the filter.

The one-axis filter is a transfer function b(z^-1)/a(z^-1) (:mod:`sysid.sampled`); an N-axis master
couples its axes, and its cancellation filter, its simulated plant and its Nyquist prediction are
state-space systems x[k+1] = A x[k] + B u[k], y[k] = C x[k] + D u[k] at the loop rate
(``scipy.signal.dlsim``'s convention). Every one of them is made by :func:`delayed_zoh`, so the
filter the loop runs, the plant it runs on and the prediction of their loop cannot drift apart:

* :func:`drive_augmented`: a continuous plant behind one drive D_j(s) per force input (a pole, a
  roll-off: :meth:`sysid.chain.Chain.drive_tf`);
* :func:`delayed_zoh`: the exact sampled system of a held input through a delay of whole and
  fractional periods, a different one per input;
* :func:`ss_response`: C (zI - A)^-1 B + D at z = e^{j 2 pi f / fs}, for any A (a delay line's
  shift is a nilpotent block, which an eigen-decomposition cannot diagonalise);
* :class:`StateSpaceFilter`: a stable discrete system that runs one tick at a time or over a whole
  sequence, the N-axis counterpart of :class:`sysid.sampled.DiscreteFilter`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sysid.checks import check_rate
from sysid.errors import ParameterError
from sysid.sampled import POLE_RADIUS_LIMIT, z_at, zoh_matrices

__all__ = ["DiscreteStateSpace", "StateSpaceFilter", "check_ss_stable", "delay_split", "delayed_zoh",
           "diagonal_system", "drive_augmented", "lsim_float32", "ss_float32_deviation", "ss_response"]


@dataclass(frozen=True, eq=False)
class DiscreteStateSpace:
    """x[k+1] = A x[k] + B u[k], y[k] = C x[k] + D u[k] at ``sample_rate_hz`` (read-only arrays)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    sample_rate_hz: float

    def __post_init__(self) -> None:
        mats = [np.array(getattr(self, k), dtype=float, ndmin=2) for k in "ABCD"]
        A, B, C, D = mats
        n = A.shape[0]
        if A.shape != (n, n) or B.shape[0] != n or C.shape[1] != n or D.shape != (C.shape[0], B.shape[1]):
            raise ParameterError(f"state-space shapes do not agree: A {A.shape}, B {B.shape}, C {C.shape}, "
                                 f"D {D.shape}")
        if not all(np.all(np.isfinite(m)) for m in mats):
            raise ParameterError("state-space matrices must be finite")
        for key, m in zip("ABCD", mats):
            m.setflags(write=False)
            object.__setattr__(self, key, m)
        object.__setattr__(self, "sample_rate_hz", check_rate(self.sample_rate_hz, "sample_rate_hz"))

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    @property
    def n_inputs(self) -> int:
        return int(self.B.shape[1])

    @property
    def n_outputs(self) -> int:
        return int(self.C.shape[0])

    def response(self, f_hz) -> np.ndarray:
        """The frequency response (:func:`ss_response`), shape (len(f), outputs, inputs)."""
        return ss_response(self.A, self.B, self.C, self.D, f_hz, self.sample_rate_hz)

    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A) if self.n_states else np.zeros(0, dtype=complex)


def delay_split(delay_s: float, period_s: float) -> tuple[int, float]:
    """tau = (d + phi) T with d whole and 0 <= phi < 1; a fraction below 1e-9 counts as none, as in
    :func:`sysid.sampled.zoh_response` and :func:`sysid.teleoperation.plant.drive_chain`."""
    if not (math.isfinite(delay_s) and delay_s >= 0):
        raise ParameterError(f"delay_s = {delay_s!r} must be finite and >= 0")
    steps = delay_s / period_s
    d = int(math.floor(steps + 1e-9))
    phi = steps - d
    return d, 0.0 if phi < 1e-9 else phi


def drive_augmented(A, B_force, drives: Sequence[tuple]) -> tuple[np.ndarray, np.ndarray]:
    """The plant (A, B_force) with the drive D_j(s) = num_j/den_j (proper) in front of force input j.

    Returns (Aa, Ba): the state [plant, drive states of axis 0, of axis 1, ...], the inputs the N
    commands. A drive of (num, den) = ([1], [1]) adds no state: the command is the force.

    Notes
    -----
    Each drive is realised in controllable form (``scipy.signal.tf2ss``), xi_j' = A_j xi_j + b_j u_j,
    force_j = c_j xi_j + d_j u_j, so the plant sees f = C_d xi + D_d u:

        Aa = [[A, B_force C_d], [0, A_d]],   Ba = [[B_force D_d], [B_d]].
    """
    from scipy.signal import tf2ss

    A = np.asarray(A, dtype=float)
    B_force = np.asarray(B_force, dtype=float)
    n, m = B_force.shape
    if len(drives) != m:
        raise ParameterError(f"{len(drives)} drives for {m} force inputs")
    blocks = []
    for num, den in drives:
        num, den = np.atleast_1d(np.asarray(num, dtype=float)), np.atleast_1d(np.asarray(den, dtype=float))
        if den.size == 1:  # a static gain: tf2ss would give it a state of its own, an integrator at zero
            blocks.append((np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[num[-1] / den[0]]])))
        else:
            blocks.append(tf2ss(num, den))
    sizes = [blk[0].shape[0] for blk in blocks]
    q = sum(sizes)
    Aa = np.zeros((n + q, n + q))
    Ba = np.zeros((n + q, m))
    Aa[:n, :n] = A
    at = n
    for j, ((Aj, Bj, Cj, Dj), size) in enumerate(zip(blocks, sizes)):
        Aa[:n, at:at + size] = np.outer(B_force[:, j], Cj[0])
        Aa[at:at + size, at:at + size] = Aj
        Ba[:n, j] = B_force[:, j] * Dj[0, 0]
        Ba[at:at + size, j] = Bj[:, 0]
        at += size
    return Aa, Ba


def delayed_zoh(A, B, C, fs_hz: float, delays_s: Sequence[float]) -> DiscreteStateSpace:
    """The exact sampled system of a continuous (A, B, C) whose input j is held over each period and
    reaches the plant ``delays_s[j]`` later; the output is sampled at kT, before input k acts (D = 0).

    Parameters
    ----------
    A, B, C : array_like
        The continuous system, n states, m inputs, p outputs.
    fs_hz : float
        The sample rate [Hz], T = 1/fs_hz.
    delays_s : sequence of m floats
        tau_j >= 0 [s], any whole and fractional number of periods.

    Returns
    -------
    DiscreteStateSpace
        State [x, delay line of input 0, of input 1, ...]; input j's line holds its last d_j inputs
        (d_j + 1 when tau_j has a fraction), the newest first.

    Notes
    -----
    With tau_j = (d_j + phi_j) T, over [kT, (k+1)T) the plant sees input j's sample k - d_j - 1 for
    the first phi_j T and sample k - d_j for the rest, so

        x[k+1] = Phi x[k] + sum_j ( Phi(1 - phi_j) Gamma(phi_j) b_j u_j[k - d_j - 1]
                                    + Gamma(1 - phi_j) b_j u_j[k - d_j] ),

    Phi = e^{AT}, Phi(theta) = e^{A theta T}, Gamma(theta) = int_0^{theta T} e^{As} ds: the exact
    response of e^{-s tau_j} to a held input (the modified z-transform, Franklin, Powell & Workman,
    *Digital Control of Dynamic Systems*, 3rd ed., Sec. 4.4.5), input by input with one Phi. For one
    input it is :func:`sysid.sampled.zoh_filter`'s system and
    :func:`sysid.teleoperation.plant.drive_chain`'s recursion.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    C = np.asarray(C, dtype=float)
    fs_hz = check_rate(fs_hz)
    T = 1.0 / fs_hz
    n, m = B.shape
    if len(delays_s) != m:
        raise ParameterError(f"{len(delays_s)} delays for {m} inputs")
    Phi, _ = zoh_matrices(A, B, T)
    splits = [delay_split(float(tau), T) for tau in delays_s]
    lengths = [d + (phi > 0) for d, phi in splits]
    N = n + sum(lengths)
    Ad = np.zeros((N, N))
    Bd = np.zeros((N, m))
    Ad[:n, :n] = Phi
    at = n
    for j, ((d, phi), length) in enumerate(zip(splits, lengths)):
        b = B[:, j:j + 1]
        A2, late = zoh_matrices(A, b, (1.0 - phi) * T)
        if d == 0:
            Bd[:n, j] = late[:, 0]
        else:
            Ad[:n, at + d - 1] = late[:, 0]
        if phi > 0:
            _, first = zoh_matrices(A, b, phi * T)
            Ad[:n, at + d] = (A2 @ first)[:, 0]
        if length:
            Bd[at, j] = 1.0
            for i in range(1, length):
                Ad[at + i, at + i - 1] = 1.0
        at += length
    Cd = np.hstack([C, np.zeros((C.shape[0], N - n))])
    return DiscreteStateSpace(Ad, Bd, Cd, np.zeros((C.shape[0], m)), fs_hz)


def ss_response(A, B, C, D, f_hz, fs_hz: float) -> np.ndarray:
    """C (zI - A)^-1 B + D at z = e^{j 2 pi f / fs}: shape (len(f), outputs, inputs).

    One linear solve per frequency (batched), valid for any A: a delay line makes A defective, where
    the eigen-decomposition of :func:`sysid.sampled.ss_zoh_response` would lose the response.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    C = np.asarray(C, dtype=float)
    D = np.asarray(D, dtype=float)
    z = z_at(np.atleast_1d(np.asarray(f_hz, dtype=float)), fs_hz)
    n = A.shape[0]
    if n == 0:
        return np.broadcast_to(D.astype(complex), (z.size, *D.shape)).copy()
    M = z[:, None, None] * np.eye(n)[None] - A[None]
    X = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (z.size, *B.shape)))
    return np.einsum("pn,fnm->fpm", C, X) + D[None]


def diagonal_system(system: DiscreteStateSpace) -> DiscreteStateSpace:
    """The square system's diagonal alone: input i to output i, the off-diagonal entries zero.

    Notes
    -----
    The block-diagonal system of (A, B[:, i], C[i, :], D[i, i]) for each i: its entry (i, i) is the
    system's own H_ii(z) exactly (a state copy per axis; no minimal realisation is sought).
    """
    n, q = system.n_inputs, system.n_states
    if system.n_outputs != n:
        raise ParameterError(f"a system of {n} inputs and {system.n_outputs} outputs has no diagonal")
    A = np.zeros((n * q, n * q))
    B = np.zeros((n * q, n))
    C = np.zeros((n, n * q))
    for i in range(n):
        A[i * q:(i + 1) * q, i * q:(i + 1) * q] = system.A
        B[i * q:(i + 1) * q, i] = system.B[:, i]
        C[i, i * q:(i + 1) * q] = system.C[i]
    return DiscreteStateSpace(A, B, C, np.diag(np.diag(system.D)), system.sample_rate_hz)


def lsim_float32(system: DiscreteStateSpace, u) -> np.ndarray:
    """The system run from rest in single precision, as the generated C header with ``float`` runs it.

    Notes
    -----
    Each output and each next state is the sum of its terms coefficient * value over the state's
    entries, then the inputs', in that order, left to right, every coefficient, value, product and
    sum rounded to IEEE float32 (C's evaluation with ``FLT_EVAL_METHOD == 0`` and no contraction into
    fused multiply-adds, as :func:`sysid.sampled.lfilter_float32` assumes). The header leaves out the
    zero coefficients; adding a zero product leaves a float32 sum unchanged, so the dense sum here
    gives the same values. One Python step per sample, vectorised over the rows.
    """
    f32 = np.float32
    M = np.hstack([system.A, system.B]).astype(f32)  # the next state's terms
    N = np.hstack([system.C, system.D]).astype(f32)  # the output's
    u32 = np.asarray(u, dtype=f32).reshape(-1, system.n_inputs)
    x = np.zeros(system.n_states, dtype=f32)
    y = np.empty((u32.shape[0], system.n_outputs), dtype=f32)
    cols = M.shape[1]
    for k in range(u32.shape[0]):
        v = np.concatenate([x, u32[k]])
        acc_y = np.zeros(system.n_outputs, dtype=f32)
        acc_x = np.zeros(system.n_states, dtype=f32)
        for j in range(cols):
            acc_y = acc_y + N[:, j] * v[j]
            acc_x = acc_x + M[:, j] * v[j]
        y[k] = acc_y
        x = acc_x
    return y


def ss_float32_deviation(system: DiscreteStateSpace, *, n_samples: int = 20_000, force_rms: float = 1.0,
                         seed: int = 0) -> tuple[float, float]:
    """Worst deviation of the single-precision run (:func:`lsim_float32`) from the double one over a
    white Gaussian input of ``force_rms`` on every axis (seeded: the figure is reproducible);
    (max |y_float - y_double|, that over max |y_double|)."""
    u = force_rms * np.random.default_rng(seed).standard_normal((n_samples, system.n_inputs))
    u = u.astype(np.float32).astype(float)
    y64 = StateSpaceFilter(system).lsim(u)
    dev = float(np.max(np.abs(lsim_float32(system, u).astype(float) - y64)))
    peak = float(np.max(np.abs(y64)))
    return dev, dev / peak if peak > 0 else float("inf")


def check_ss_stable(A, *, where: str = "filter", error=ParameterError) -> np.ndarray:
    """Refuse a discrete system with an eigenvalue of A on or outside the unit circle (|p| >= 1 - 1e-9,
    :data:`sysid.sampled.POLE_RADIUS_LIMIT`); return its eigenvalues."""
    A = np.asarray(A, dtype=float)
    if A.size == 0:
        return np.zeros(0, dtype=complex)
    if not np.all(np.isfinite(A)):
        raise error(f"{where}: A must be finite")
    poles = np.linalg.eigvals(A)
    radius = np.abs(poles)
    i = int(np.argmax(radius))
    if radius[i] >= POLE_RADIUS_LIMIT:
        raise error(f"{where}: pole {poles[i]:.6g} has |p| = {radius[i]:.12g}, on or outside the unit circle "
                    f"(must be below {POLE_RADIUS_LIMIT!r}); the filter would be unstable")
    return poles


class StateSpaceFilter:
    """A stable discrete state-space filter run one tick at a time (:meth:`step`) or over a sequence.

    Parameters
    ----------
    system : DiscreteStateSpace
        Its eigenvalues must lie inside the unit circle (:func:`check_ss_stable`).
    method : str
        How it was made ("zoh": :func:`delayed_zoh`).
    model : object, optional
        The continuous model it discretises (e.g. a :class:`sysid.coupled.CoupledModel`).
    chains : tuple of sysid.chain.Chain, optional
        Per input axis, the delay and drive it carries.

    Notes
    -----
    ``step`` returns y[k] = C x[k] + D u[k] and then advances x[k+1] = A x[k] + B u[k]: for the
    cancellation filter (D = 0) the prediction of tick k is read before the tick's force acts, as
    the one-axis filter's leading zero of ``b`` does. :meth:`lsim` is ``scipy.signal.dlsim`` from rest.

    Examples
    --------
    >>> import numpy as np
    >>> from sysid.state_space import DiscreteStateSpace, StateSpaceFilter
    >>> filt = StateSpaceFilter(DiscreteStateSpace([[0.5]], [[1.0, 0.0]], [[1.0], [2.0]], np.zeros((2, 2)), 1000.0))
    >>> [filt.step([1.0, 0.0]).tolist() for _ in range(2)]
    [[0.0, 0.0], [1.0, 2.0]]
    """

    def __init__(self, system: DiscreteStateSpace, *, method: str = "zoh", model=None, chains: tuple | None = None):
        if not isinstance(system, DiscreteStateSpace):
            raise ParameterError(f"StateSpaceFilter needs a DiscreteStateSpace (got {type(system).__name__})")
        check_ss_stable(system.A, where="filter")
        self.system = system
        self.method = method
        self.model = model
        self.chains = chains
        self._x = np.zeros(system.n_states)

    @property
    def sample_rate_hz(self) -> float:
        return self.system.sample_rate_hz

    @property
    def n_axes(self) -> int:
        return self.system.n_inputs

    @property
    def state(self) -> np.ndarray:
        return self._x.copy()

    def reset(self) -> None:
        self._x = np.zeros(self.system.n_states)

    def step(self, u) -> np.ndarray:
        """y[k] for the input u[k] (n_inputs,), then the state advanced to k + 1."""
        s = self.system
        u = np.asarray(u, dtype=float).reshape(s.n_inputs)
        y = s.C @ self._x + s.D @ u
        self._x = s.A @ self._x + s.B @ u
        return y

    def lsim(self, u) -> np.ndarray:
        """The outputs (n, n_outputs) for the inputs (n, n_inputs) from rest (``dlsim``'s recursion)."""
        s = self.system
        u = np.asarray(u, dtype=float).reshape(-1, s.n_inputs)
        x = np.zeros(s.n_states)
        y = np.empty((u.shape[0], s.n_outputs))
        for k in range(u.shape[0]):
            y[k] = s.C @ x + s.D @ u[k]
            x = s.A @ x + s.B @ u[k]
        return y

    def response(self, f_hz) -> np.ndarray:
        return self.system.response(f_hz)

    def __repr__(self) -> str:
        s = self.system
        return (f"StateSpaceFilter({s.n_states} states, {s.n_inputs} inputs, {s.n_outputs} outputs, "
                f"sample_rate_hz={s.sample_rate_hz!r}, method={self.method!r})")
