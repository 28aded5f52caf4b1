"""TRACE.h5, the closed-loop runs of ``teleid run-controller --lambda`` (schema ``teleid-trace``)."""

from __future__ import annotations

import numpy as np

from sysid.io.atomic import write_with
from sysid.trace import TRACE_SIGNALS

TRACE_SCHEMA = "teleid-trace"
TRACE_SCHEMA_VERSION = 1

def write_trace(path, trace, names, attrs, *, force: bool = False) -> None:
    """Write the runs of ``trace`` (one group per name under ``runs/``) atomically."""
    import h5py

    units = {s: ("m" if s.endswith("_m") else "N") for s in TRACE_SIGNALS}

    def writer(tmp):
        with h5py.File(tmp, "w") as h:
            h.attrs["schema"] = TRACE_SCHEMA
            h.attrs["schema_version"] = TRACE_SCHEMA_VERSION
            h.attrs["sample_rate_hz"] = trace.rate_hz
            h.attrs["wall_position_m"] = trace.wall_m
            for k, v in attrs.items():
                h.attrs[k] = v
            t = h.create_dataset("time", data=trace.time_s)
            t.attrs["unit"] = "s"
            for i, nm in enumerate(names):
                g = h.create_group(f"runs/{nm}")
                g.attrs["lambda"] = float(trace.lam[i])
                g.attrs["fault"] = bool(trace.fault[i])
                g.attrs["fault_tick"] = int(trace.fault_tick[i])
                g.attrs["saturated_ticks"] = int(trace.saturated_ticks[i])
                for s in TRACE_SIGNALS:
                    if s in trace.signals:
                        ds = g.create_dataset(s, data=np.asarray(trace.signals[s][i]), compression="gzip")
                        ds.attrs["unit"] = units[s]

    write_with(path, writer, force=force)
