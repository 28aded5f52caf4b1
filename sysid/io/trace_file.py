"""TRACE.h5, the closed-loop runs of ``teleid run-controller --lambda``: its writer, its reader, its schema.

Schema ``teleid-trace``, version 1
----------------------------------
Root attributes: ``schema = "teleid-trace"``, ``schema_version = 1``, ``sample_rate_hz`` (the servo
rate), ``wall_position_m``, ``hold_start_s`` (when the hand's path stops; the stability criterion's
window starts 0.5 s later), ``force_limit_n`` (the master motor's saturation) and provenance
(``command``, ``tool_version``, ``lambda``, ``mu``). Dataset ``time`` (s, 1-D). One group
``runs/<name>`` per run with attributes ``index`` (the run's place in the batch), ``lambda``,
``fault``, ``fault_tick`` (-1: none), ``saturated_ticks``, ``dissipated_j`` (the passivity
controller's dissipation over the run), and one 1-D float dataset per recorded signal of
:data:`sysid.trace.TRACE_SIGNALS`, as long as ``time``, with a ``unit`` attribute
(:data:`sysid.trace.TRACE_UNITS`: "m", "N", "J" or "N s/m"). The signals may hold NaN (the force
sensor's reading when it broke).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sysid.errors import InputError, ParameterError
from sysid.io.atomic import write_with
from sysid.io.hdf5 import float_attr, hard_group, open_checked, safe_dataset, str_attr
from sysid.trace import TRACE_SIGNALS, TRACE_UNITS, Trace

__all__ = ["TRACE_SCHEMA", "TRACE_SCHEMA_VERSION", "read_trace", "write_trace"]

TRACE_SCHEMA = "teleid-trace"


TRACE_SCHEMA_VERSION = 1


def write_trace(path, trace: Trace, *, attrs: dict | None = None, force: bool = False) -> None:
    """Write the runs of ``trace`` (one group per name under ``runs/``) atomically.

    Parameters
    ----------
    path : path
    trace : Trace
        Its runs must have distinct, non-empty names without "/".
    attrs : dict, optional
        Provenance written as root attributes.
    force : bool
        Overwrite an existing file.
    """
    import h5py

    names = trace.names
    if len(set(names)) != len(names) or not all(nm and "/" not in nm for nm in names):
        raise ParameterError(f"trace run names {names!r} must be distinct, non-empty and without '/'")

    def writer(tmp):
        with h5py.File(tmp, "w") as h:
            h.attrs["schema"] = TRACE_SCHEMA
            h.attrs["schema_version"] = TRACE_SCHEMA_VERSION
            h.attrs["sample_rate_hz"] = trace.rate_hz
            h.attrs["wall_position_m"] = trace.wall_m
            h.attrs["hold_start_s"] = trace.hold_start_s
            h.attrs["force_limit_n"] = trace.force_limit_n
            for k, v in (attrs or {}).items():
                h.attrs[k] = v
            t = h.create_dataset("time", data=trace.time_s)
            t.attrs["unit"] = "s"
            for i, nm in enumerate(names):
                g = h.create_group(f"runs/{nm}")
                g.attrs["index"] = i
                g.attrs["lambda"] = float(trace.lam[i])
                g.attrs["fault"] = bool(trace.fault[i])
                g.attrs["fault_tick"] = int(trace.fault_tick[i])
                g.attrs["saturated_ticks"] = int(trace.saturated_ticks[i])
                g.attrs["dissipated_j"] = float(trace.dissipated_j[i])
                for s in TRACE_SIGNALS:
                    if s in trace.signals:
                        ds = g.create_dataset(s, data=np.asarray(trace.signals[s][i]), compression="gzip")
                        ds.attrs["unit"] = TRACE_UNITS[s]

    write_with(path, writer, force=force)


def read_trace(path) -> Trace:
    """Read a TRACE.h5 file (module docstring) back into a :class:`~sysid.trace.Trace`.

    Raises
    ------
    InputError
        For a missing, damaged or wrong file, naming the file and the field: another schema or
        version, a missing or non-finite attribute, links, external or virtual storage (see
        :func:`sysid.io.hdf5.safe_dataset`), signals of another length than ``time`` or with
        another unit, runs that record different signals.
    """
    with open_checked(path, schema=TRACE_SCHEMA, version=TRACE_SCHEMA_VERSION) as h5:
        return _read(h5, Path(path))


def _read(h5, path: Path) -> Trace:
    attrs = h5.attrs
    rate = float_attr(attrs, "sample_rate_hz", path)
    if not rate > 0:
        raise InputError(f"{path}: sample_rate_hz = {rate} must be positive")
    wall = float_attr(attrs, "wall_position_m", path)
    hold = float_attr(attrs, "hold_start_s", path)
    limit = float_attr(attrs, "force_limit_n", path, finite=False)
    if not limit > 0:
        raise InputError(f"{path}: force_limit_n = {limit} must be positive")
    time_ds = safe_dataset(h5, "time", path, "", label="time")
    n = time_ds.size
    time_s = np.asarray(time_ds[()], dtype=float)
    if n == 0 or not np.all(np.isfinite(time_s)):
        raise InputError(f"{path}: time must hold at least one sample, all finite")
    runs = hard_group(h5, "runs", path)
    entries = [(name, hard_group(runs, name, path, where=f"runs/{name}")) for name in sorted(runs.keys())]
    if not entries:
        raise InputError(f"{path}: group 'runs' holds no runs")
    entries.sort(key=lambda e: _whole(_run_number(e[1], "index", path, e[0]), path, f"runs/{e[0]} index"))
    recorded = [s for s in TRACE_SIGNALS if s in entries[0][1]]
    signals = {s: np.empty((len(entries), n)) for s in recorded}
    lam, fault, fault_tick, saturated, dissipated = [], [], [], [], []
    for i, (name, g) in enumerate(entries):
        where = f"runs/{name}"
        here = [s for s in TRACE_SIGNALS if s in g]
        if here != recorded:
            raise InputError(f"{path}: {where} records {here}, but runs/{entries[0][0]} records {recorded}")
        for s in recorded:
            ds = safe_dataset(g, s, path, where)
            if ds.size != n:
                raise InputError(f"{path}: {where}/{s} has {ds.size} samples but time has {n}")
            unit = str_attr(ds.attrs, "unit", path, what=f"{where}/{s} attribute")
            if unit != TRACE_UNITS[s]:
                raise InputError(f"{path}: {where}/{s} is in {unit!r}, expected {TRACE_UNITS[s]!r}")
            signals[s][i] = ds[()]
        gain = _run_number(g, "lambda", path, name)
        if not gain >= 0:
            raise InputError(f"{path}: {where} lambda = {gain} must be non-negative")
        lam.append(gain)
        fault.append(bool(_run_number(g, "fault", path, name)))
        fault_tick.append(_whole(_run_number(g, "fault_tick", path, name), path, f"{where} fault_tick", minimum=-1))
        saturated.append(_whole(_run_number(g, "saturated_ticks", path, name), path, f"{where} saturated_ticks"))
        dissipated.append(_run_number(g, "dissipated_j", path, name))
    return Trace(
        time_s=time_s,
        signals=signals,
        lam=np.array(lam),
        names=tuple(name for name, _ in entries),
        fault=np.array(fault, dtype=bool),
        fault_tick=np.array(fault_tick, dtype=int),
        saturated_ticks=np.array(saturated, dtype=int),
        dissipated_j=np.array(dissipated),
        wall_m=wall,
        hold_start_s=hold,
        rate_hz=rate,
        force_limit_n=limit,
    )


def _run_number(group, key: str, path: Path, name: str) -> float:
    """A run's finite numeric attribute (``runs/<name>``)."""
    return float_attr(group.attrs, key, path, what=f"runs/{name} attribute")


def _whole(v: float, path: Path, what: str, *, minimum: int = 0) -> int:
    if not v.is_integer() or v < minimum:
        raise InputError(f"{path}: {what} = {v:g} must be a whole number >= {minimum}")
    return int(v)
