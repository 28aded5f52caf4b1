"""The ETFE as an HDF5 file (``teleid fit --etfe-out``)."""

from __future__ import annotations

from sysid.frequency_response import FrequencyResponse


def write_etfe(path, fr: FrequencyResponse, *, attrs: dict | None = None, force: bool = False) -> None:
    """Write ``fr`` as HDF5: f_hz, response (complex), magnitude, phase, uncertainty, coherence."""
    import h5py

    from sysid.io.atomic import write_with

    def writer(tmp):
        with h5py.File(tmp, "w") as h5:
            for k, v in (attrs or {}).items():
                h5.attrs[k] = v
            h5.attrs["schema"] = "teleid-etfe"
            h5.attrs["schema_version"] = 1
            h5.attrs["sample_rate_hz"] = fr.sample_rate_hz
            h5.attrs["estimator"] = fr.estimator
            h5.attrs["smooth_bins"] = fr.smooth_bins
            h5.attrs["log_smooth"] = fr.log_smooth
            h5.attrs["leakage"] = fr.leakage
            h5.attrs["n_trials"] = fr.n_trials
            for name, data, unit in (
                ("f_hz", fr.f_hz, "Hz"),
                ("response", fr.response, "m/N"),
                ("magnitude", fr.magnitude, "m/N"),
                ("phase", fr.phase, "rad"),
                ("uncertainty", fr.uncertainty, "m/N"),
                ("coherence", fr.coherence, "1"),
                ("raw_response", fr.raw_response, "m/N"),
            ):
                h5.create_dataset(name, data=data).attrs["unit"] = unit

    write_with(path, writer, force=force)

