"""FILTER.json of an N-axis master: the coupled cancellation filter as a discrete state-space system.

Schema ``teleid-filter``, version 1, the one-axis file's (:mod:`sysid.io.filter_file`) with
``n_axes`` and ``state_space`` in place of ``b`` and ``a``::

    {"schema": "teleid-filter", "schema_version": 1, "n_axes": 3, "sample_rate_hz": 5000.0,
     "method": "zoh",
     "state_space": {"A": [[...]], "B": [[...]], "C": [[...]], "D": [[...]]},
     "input": "force [N]", "output": "position [m]",
     "reduced": {"mass_matrix": [[...]], "damping_matrix": [[...]], "stiffness_matrix": [[...]],
                 "modes": [{"frequency_hz": ..., "damping_ratio": ..., "shape": [...]}, ...]},
     "chains": [{"delay_s": ..., "delay_samples": ..., "drive_pole_hz": ..., "drive_rolloff": null}, ...],
     "provenance": {...}}

The system is discrete at ``sample_rate_hz`` in ``scipy.signal.dlsim``'s convention,
x[k+1] = A x[k] + B F[k], x_hat[k] = C x[k] + D F[k]: F[k] the N motor forces applied in tick k
[N], x_hat[k] the N predicted induced motor positions [m] (D = 0: the prediction of tick k is read
before the tick's force acts), from rest (x[0] = 0). ``reduced`` is the coupled model it discretises
(null when unknown; :class:`sysid.coupled.CoupledModel`), ``chains`` what each input axis's filter
carries (its delay, whole and fractional ticks, its drive pole and roll-off). ``method`` is
``"zoh"``: the exact zero-order hold of each axis's held force through its chain
(:func:`sysid.state_space.delayed_zoh`).

:func:`load_coupled_filter` validates everything it reads (schema, shapes, finite numbers, every
eigenvalue of A inside the unit circle) and returns a :class:`sysid.state_space.StateSpaceFilter`,
which steps the same recursion as the C header of :mod:`sysid.io.coupled_c_header`.
"""

from __future__ import annotations

import numpy as np

from sysid.chain import Chain
from sysid.checks import check_number, check_rate
from sysid.coupled import CoupledModel
from sysid.errors import InputError, ParameterError
from sysid.io.atomic import read_json, write_json_atomic
from sysid.io.filter_file import FILTER_SCHEMA, FILTER_SCHEMA_VERSION, MAX_FILTER_BYTES
from sysid.state_space import DiscreteStateSpace, StateSpaceFilter, check_ss_stable

__all__ = ["MAX_AXES", "MAX_STATES", "coupled_filter_dict", "coupled_filter_from_dict", "is_coupled_filter",
           "load_coupled_filter", "write_coupled_filter"]

MAX_AXES = 16


# A 25 ms latency at 40 kHz on seven axes is 7000 states of delay line; this bounds what a hostile
# file can make us allocate (A is MAX_STATES^2 doubles) while leaving room for any loop teleid runs.
MAX_STATES = 2048


def _rows(a: np.ndarray) -> list:
    return [[float(v) for v in row] for row in np.asarray(a, dtype=float)]


def coupled_filter_dict(filt: StateSpaceFilter, *, provenance: dict | None = None, position_unit: str = "m",
                        force_unit: str = "N") -> dict:
    """The FILTER.json object of a coupled filter (module docstring)."""
    s = filt.system
    check_ss_stable(s.A, where="cancellation filter")
    model = filt.model if isinstance(filt.model, CoupledModel) else None
    chains = filt.chains or (Chain(),) * s.n_inputs
    fs = s.sample_rate_hz
    return {
        "schema": FILTER_SCHEMA,
        "schema_version": FILTER_SCHEMA_VERSION,
        "n_axes": s.n_inputs,
        "sample_rate_hz": float(fs),
        "method": filt.method,
        "state_space": {"A": _rows(s.A), "B": _rows(s.B), "C": _rows(s.C), "D": _rows(s.D)},
        "input": f"force [{force_unit}]",
        "output": f"position [{position_unit}]",
        "reduced": None if model is None else {
            "mass_matrix": _rows(model.mass_matrix), "damping_matrix": _rows(model.damping_matrix),
            "stiffness_matrix": _rows(model.stiffness_matrix),
            "modes": [{"frequency_hz": m.frequency_hz, "damping_ratio": m.damping_ratio, "shape": list(m.shape)}
                      for m in model.modes()]},
        "chains": [_chain_dict(c, fs) for c in chains],
        "provenance": dict(provenance or {}),
    }


def write_coupled_filter(path, filt: StateSpaceFilter, *, provenance: dict | None = None, force: bool = False,
                         position_unit: str = "m", force_unit: str = "N") -> dict:
    """Write the coupled FILTER.json atomically (:func:`coupled_filter_dict`); return the object written."""
    d = coupled_filter_dict(filt, provenance=provenance, position_unit=position_unit, force_unit=force_unit)
    write_json_atomic(path, d, force=force)
    return d


def is_coupled_filter(d) -> bool:
    """Whether a parsed FILTER.json holds an N-axis state-space filter (``state_space``) rather than (b, a)."""
    return isinstance(d, dict) and "state_space" in d


def load_coupled_filter(path) -> StateSpaceFilter:
    """Read and validate an N-axis FILTER.json (module docstring).

    Raises
    ------
    InputError
        A missing or malformed file, another schema or version, a one-axis filter, a matrix of the
        wrong shape or with a non-finite entry, or an eigenvalue of A on or outside the unit circle;
        the message names the file and the field.
    """
    d = read_json(path, what="filter", max_bytes=MAX_FILTER_BYTES * 64)
    return coupled_filter_from_dict(d, source=str(path))


def _matrix(v, shape: tuple[int, int], where: str, source: str) -> np.ndarray:
    rows, cols = shape
    if not isinstance(v, list) or len(v) != rows or not all(isinstance(r, list) and len(r) == cols for r in v):
        raise InputError(f"{source}: state_space.{where} must be a {rows} x {cols} matrix (a list of {rows} rows "
                         f"of {cols} numbers)")
    return np.array([[check_number(x, f"{source}: state_space.{where}[{i}][{j}]", error=InputError)
                      for j, x in enumerate(r)] for i, r in enumerate(v)]).reshape(rows, cols)


def _system(ss, n: int, fs: float, source: str) -> DiscreteStateSpace:
    if not isinstance(ss, dict) or any(k not in ss for k in "ABCD"):
        raise InputError(f"{source}: state_space must be an object with A, B, C and D")
    A = ss["A"]
    q = len(A) if isinstance(A, list) else -1
    if not 0 <= q <= MAX_STATES:
        raise InputError(f"{source}: state_space.A must be a square matrix of at most {MAX_STATES} states")
    mats = (_matrix(A, (q, q), "A", source), _matrix(ss["B"], (q, n), "B", source),
            _matrix(ss["C"], (n, q), "C", source), _matrix(ss["D"], (n, n), "D", source))
    check_ss_stable(mats[0], where=f"{source}: filter", error=InputError)
    return DiscreteStateSpace(*mats, fs)


CHAIN_KEYS = ("delay_s", "drive_pole_hz", "drive_rolloff")  # an axis's chain: what the filter carries


def _chain_dict(chain: Chain, fs_hz: float) -> dict:
    keys = chain.to_dict()
    return {"delay_s": float(chain.delay_s), "delay_samples": float(chain.delay_s * fs_hz),
            **{k: keys[k] for k in CHAIN_KEYS[1:]}}


def _chains(raw, n: int, source: str) -> tuple[Chain, ...]:
    if raw is None:
        return (Chain(),) * n
    if not isinstance(raw, list) or len(raw) != n or not all(isinstance(c, dict) for c in raw):
        raise InputError(f"{source}: chains must be a list of {n} objects, one per input axis")
    out = []
    for i, c in enumerate(raw):
        try:
            out.append(Chain.from_dict({k: c.get(k) for k in CHAIN_KEYS if k in c}).drive())
        except ParameterError as exc:
            raise InputError(f"{source}: chains[{i}]: {exc}") from None
    return tuple(out)


def _reduced(raw, n: int, source: str) -> CoupledModel | None:
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise InputError(f"{source}: reduced must be an object or null")
    mats = []
    for key in ("mass_matrix", "damping_matrix", "stiffness_matrix"):
        if key not in raw:
            raise InputError(f"{source}: missing key 'reduced.{key}'")
        v = raw[key]
        if not isinstance(v, list) or len(v) != n or not all(isinstance(r, list) and len(r) == n for r in v):
            raise InputError(f"{source}: reduced.{key} must be an {n} x {n} matrix")
        mats.append(np.array([[check_number(x, f"{source}: reduced.{key}", error=InputError) for x in r] for r in v]))
    try:
        return CoupledModel(*mats)
    except ParameterError as exc:
        raise InputError(f"{source}: reduced: {exc}") from None


def coupled_filter_from_dict(d, *, source: str = "filter") -> StateSpaceFilter:
    """Validate a parsed N-axis FILTER.json object and build its :class:`~sysid.state_space.StateSpaceFilter`."""
    if not isinstance(d, dict):
        raise InputError(f"{source}: expected a JSON object at the top level")
    if d.get("schema") != FILTER_SCHEMA:
        raise InputError(f"{source}: schema is {d.get('schema')!r}, expected {FILTER_SCHEMA!r}")
    version = d.get("schema_version")
    if isinstance(version, bool) or version != FILTER_SCHEMA_VERSION:
        raise InputError(f"{source}: schema_version {version!r} is not supported (expected {FILTER_SCHEMA_VERSION})")
    if not is_coupled_filter(d):
        raise InputError(f"{source}: is a one-axis filter (b, a); an N-axis loop needs a state_space filter "
                         "(teleid export of an N-axis MODEL.json)")
    for key in ("n_axes", "sample_rate_hz", "method"):
        if key not in d:
            raise InputError(f"{source}: missing key {key!r}")
    n = d["n_axes"]
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_AXES:
        raise InputError(f"{source}: n_axes = {n!r} must be a whole number from 1 to {MAX_AXES}")
    fs = check_rate(d["sample_rate_hz"], f"{source}: sample_rate_hz", error=InputError)
    if d["method"] != "zoh":
        raise InputError(f"{source}: method = {d['method']!r}; an N-axis filter is the exact zero-order hold 'zoh'")
    system = _system(d["state_space"], n, fs, source)
    return StateSpaceFilter(system, method="zoh", model=_reduced(d.get("reduced"), n, source),
                            chains=_chains(d.get("chains"), n, source))
