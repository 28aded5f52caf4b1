"""The units a file's numbers are in, checked where files meet, and the one conversion teleid makes.

Every file carries its units: a log its ``position_unit`` and ``force_unit`` (declared by an HDF5 log,
said with ``--position-unit`` / ``--force-unit`` for a CSV or MATLAB one), MODEL.json and FILTER.json
a ``units`` section that follows the log, a testbed and the contact loop SI units of a linear axis
(:data:`LOOP_UNITS`). Where files in different units meet, a command converts with a factor the
user states or refuses with one line naming both units; nothing is relabelled.

The one conversion is a drive's **force constant** k [N per unit]: a log, model or filter whose force
is a motor current (A) or a drive voltage (V) is brought to newtons with F = k u. A model's
parameters are force per position, per velocity and per acceleration, so each scales by k
(1/(m s^2 + b s + k_s) in m/A is 1/(k m s^2 + k b s + k k_s) in m/N); a filter from that force to
the position scales by 1/k; a log's force by k. A position is never converted: a log in volts of
a position sensor is compared only with a model in the same volts.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace

import numpy as np

from sysid.errors import InputError, ParameterError
from sysid.models import FullModel, ReducedModel
from sysid.testbed import TESTBED_UNITS

__all__ = [
    "CONVERTIBLE_FORCE_UNITS",
    "LOOP_UNITS",
    "ForceConstant",
    "filter_in_newtons",
    "model_in_newtons",
    "parse_force_constant",
    "recording_in_newtons",
    "require_loop_units",
    "same_units",
]

# The units of a testbed, the contact loop and the simulator: a linear axis in SI units.
LOOP_UNITS = dict(TESTBED_UNITS)

# The force units a force constant converts to newtons: a motor current, a drive voltage.
CONVERTIBLE_FORCE_UNITS = ("A", "V")


@dataclass(frozen=True)
class ForceConstant:
    """A drive's force constant: ``n_per_unit`` newtons per ``unit`` (None: the unit of whatever it
    converts, as the user gave a bare number).

    Examples
    --------
    >>> from sysid.io.units import parse_force_constant
    >>> k = parse_force_constant("2.5 N/A")
    >>> k.n_per_unit, k.unit, k.text("A")
    (2.5, 'A', '2.5 N/A')
    """

    n_per_unit: float
    unit: str | None = None

    def text(self, unit: str) -> str:
        return f"{self.n_per_unit:g} N/{unit}"

    def check(self, unit: str, where: str) -> float:
        """The constant [N per ``unit``] for a file in ``unit``; a constant for another unit, or for
        a file already in N, is a ParameterError naming both."""
        if unit not in CONVERTIBLE_FORCE_UNITS:
            raise ParameterError(f"--force-constant converts a force in {' or '.join(CONVERTIBLE_FORCE_UNITS)} to N; "
                                 f"{where} is in {unit}")
        if self.unit is not None and self.unit != unit:
            raise ParameterError(f"--force-constant is {self.n_per_unit:g} N/{self.unit}, but {where} is in {unit} "
                                 f"(give N/{unit})")
        return self.n_per_unit


_CONSTANT = re.compile(r"^\s*([-+0-9.eE]+)\s*(?:N\s*/\s*([A-Za-z]+))?\s*$")


def parse_force_constant(text: str) -> ForceConstant:
    """``"2.5"`` or ``"2.5 N/A"`` (``N/V``): a positive, finite number of newtons per unit.

    Raises
    ------
    ParameterError
        Not of that form, not positive, or in a unit other than :data:`CONVERTIBLE_FORCE_UNITS`.
    """
    m = _CONSTANT.match(str(text))
    value = None
    if m is not None:
        try:
            value = float(m.group(1))
        except ValueError:
            value = None
    if value is None or not (np.isfinite(value) and value > 0):
        raise ParameterError(f"--force-constant {text!r} must be a positive number of newtons per unit, "
                             "e.g. 2.5 or '2.5 N/A'")
    unit = m.group(2) if m is not None else None
    if unit is not None and unit not in CONVERTIBLE_FORCE_UNITS:
        raise ParameterError(f"--force-constant {text!r}: the unit converted must be "
                             f"{' or '.join(CONVERTIBLE_FORCE_UNITS)} (N/A, N/V)")
    return ForceConstant(value, unit)


def _fix(key: str, a, b) -> str:
    """How two files whose ``key`` is in ``a`` and ``b`` can meet: a force constant, or not at all."""
    if key == "force" and "N" in (a, b) and ({a, b} - {"N"}) <= set(CONVERTIBLE_FORCE_UNITS):
        return f"give the drive's force constant (--force-constant N/{b if a == 'N' else a})"
    return f"teleid converts only a force in {' or '.join(CONVERTIBLE_FORCE_UNITS)} to N"


def same_units(have: dict, want: dict, what: str, *, keys=("position", "force")) -> None:
    """Refuse, naming both units and the fix, when ``have`` and ``want`` differ in one of ``keys``;
    ``what`` names the two sides, e.g. ``"model.json and the logs"``."""
    for key in keys:
        a, b = have.get(key), want.get(key)
        if a != b:
            raise InputError(f"{what}: the {key} is in {a} in one and in {b} in the other, and a unit is never "
                             f"relabelled; {_fix(key, a, b)}")


def require_loop_units(units: dict, what: str, needed_by: str) -> None:
    """Refuse a file whose position or force is not the loop's (m, N), naming both and the fix."""
    for key in ("position", "force"):
        if units.get(key) != LOOP_UNITS[key]:
            raise InputError(f"{what}: the {key} is in {units.get(key)}, but {needed_by} is in {LOOP_UNITS[key]}; "
                             f"{_fix(key, units.get(key), LOOP_UNITS[key])}")


def _scaled_units(units: dict, k: ForceConstant, where: str) -> dict:
    """``units`` with the force in N (the parameters' units rebuilt from the position's)."""
    k.check(units.get("force", "N"), where)
    from sysid.io.model_file import units_for_log

    out = dict(units)
    out.update(units_for_log(units.get("position", "m"), "N"))
    return out


def model_in_newtons(mf, k: ForceConstant):
    """A :class:`~sysid.io.model_file.ModelFile` in another force unit, in N: every parameter of the
    full and the reduced model multiplied by k (module docstring). Its ``raw`` is the file as read."""
    units = _scaled_units(mf.units, k, f"{mf.source} (units.force)")
    factor = k.n_per_unit
    full = None if mf.full is None else FullModel(**{n: v * factor for n, v in mf.full.parameters().items()})
    reduced = None
    if mf.reduced is not None:
        r = mf.reduced
        reduced = ReducedModel(r.mass * factor, r.damping * factor, r.stiffness * factor)
    return replace(mf, full=full, reduced=reduced, units=units)


def filter_in_newtons(filt, units: dict, k: ForceConstant, where: str):
    """A cancellation filter from a force in A or V to the position, as one from N: b / k."""
    from sysid.sampled import DiscreteFilter

    factor = k.check(units.get("force", "N"), f"{where} (units.force)")
    reduced = None
    if filt.reduced is not None:
        r = filt.reduced
        reduced = ReducedModel(r.mass * factor, r.damping * factor, r.stiffness * factor)
    return DiscreteFilter(np.asarray(filt.b) / factor, filt.a, filt.sample_rate_hz, method=filt.method,
                          prewarp_hz=filt.prewarp_hz, reduced=reduced, chain=filt.chain)


def recording_in_newtons(rec, k: ForceConstant):
    """A :class:`~sysid.io.recording.Recording` whose force is in A or V, in N: each trial's force
    multiplied by k; ``attrs["force_converted_from"]`` names the unit it was in."""
    factor = k.check(rec.force_unit, "the logs (force_unit)")
    trials = tuple(replace(t, force=np.asarray(t.force, dtype=float) * factor) for t in rec.trials)
    return replace(rec, trials=trials, force_unit="N", attrs={**rec.attrs, "force_converted_from": rec.force_unit})
