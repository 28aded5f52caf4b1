"""Shared fixtures: a seeded rng, paths to the bundled data and to the shared real data, and what is
expensive to make and needed by many tests, made once per session: the fit of data/paper-testbed.h5
as ``teleid fit`` writes it (MODEL.json) and as the library returns it, and the filter exported from
it."""

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data"
REALDATA = ROOT.parent / "shared" / "realdata"
FS = 5000.0  # sample rate of the fit tests' logs [Hz]


@pytest.fixture
def rng():
    """A fresh, seeded generator per test (never global state)."""
    return np.random.default_rng(20261213)


@pytest.fixture
def data_dir() -> Path:
    return DATA


@pytest.fixture
def realdata() -> Path:
    """``../shared/realdata`` beside the project; tests using it skip where a clone lacks it."""
    if not REALDATA.is_dir():
        pytest.skip(f"real data folder {REALDATA} is absent (it is not part of the repository)")
    return REALDATA


def sweep(amp=1.0, f_top=200.0, duration_s=3.0, fs_hz=FS):
    from scipy.signal import chirp

    n = int(round(duration_s * fs_hz))
    t = np.arange(n) / fs_hz
    f = amp * chirp(t, f_top, duration_s, 0.1, method="logarithmic")
    m = int(0.01 * fs_hz)
    ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(m) / m)
    f[:m] *= ramp
    f[-m:] *= ramp[::-1]
    return f


def fixture_truth(path: Path):
    """The master the fixture was recorded on, from the testbed stored in its provenance."""
    import json

    import h5py

    from sysid.testbed import testbed_from_dict

    with h5py.File(path, "r") as h5:
        tb = testbed_from_dict(json.loads(h5.attrs["testbed_json"]))
    return tb.master_model()


def rigid_axis_etfe():
    """ETFE of an EMPS-like rigid axis, 1/(M s^2 + B s) with M = 2.5 kg, noise-free: no structural mode."""
    from dataclasses import replace

    from sysid.identification.etfe import etfe
    from sysid.simulated_rig import simulate_master
    from sysid.testbed import DEFAULT_TESTBED

    tb = DEFAULT_TESTBED.ideal()
    # A stiff, critically damped coupling: no mode below Nyquist and none aliased into the band.
    master = replace(tb.master, motor_mass=2.0, handle_mass=0.5, transmission_stiffness=1e8,
                     transmission_damping=2 * np.sqrt(1e8 * 0.4))
    user = replace(tb.user, stiffness=1e-3, damping=20.0, mass=0.0)
    tb = replace(tb, master=master, user=user)
    F = np.tile(sweep(20.0), (2, 1))
    x = simulate_master(tb, F, FS)
    return etfe(F, x, FS)


@pytest.fixture(scope="session")
def paper_fit():
    """(true master, ETFE, full fit, reduced fit) of data/paper-testbed.h5, as ``teleid fit`` makes them."""
    from sysid.identification.etfe import etfe_from_recording
    from sysid.identification.full_fit import fit_full
    from sysid.identification.reduced_fit import fit_reduced
    from sysid.io.logs import read_log

    path = DATA / "paper-testbed.h5"
    fr = etfe_from_recording(read_log(path))
    full = fit_full(fr)
    return fixture_truth(path), fr, full, fit_reduced(fr, full=full)


@pytest.fixture(scope="session")
def paper_model(tmp_path_factory) -> Path:
    """MODEL.json of data/paper-testbed.h5 as ``teleid fit`` writes it, fitted once per session for the
    tests that need a fitted model. It is shared and read-only: a test that changes it copies it."""
    from click.testing import CliRunner

    from cli.main import cli

    out = tmp_path_factory.mktemp("paper-model") / "model.json"
    res = CliRunner().invoke(cli, ["fit", str(DATA / "paper-testbed.h5"), "-o", str(out)])
    assert res.exit_code == 0, res.output
    out.chmod(0o444)
    return out


@pytest.fixture(scope="session")
def paper_filter(paper_model) -> Path:
    """FILTER.json that ``teleid export`` makes of :func:`paper_model` (shared and read-only)."""
    from click.testing import CliRunner

    from cli.main import cli

    out = paper_model.with_name("filter.json")
    res = CliRunner().invoke(cli, ["export", str(paper_model), "-o", str(out)])
    assert res.exit_code == 0, res.output
    out.chmod(0o444)
    return out


def chain_of(*, delay_s: float = 0.0, drive_pole_hz=None, highpass=None, lowpass=None, gain: float = 1.0):
    """The :class:`sysid.chain.Chain` of a simulated rig's optional values (None or 0: no such factor);
    ``highpass`` and ``lowpass`` are (corner [Hz], order) or None, ``gain`` signed."""
    from sysid.chain import Chain, Delay, DrivePole, Gain, SensorHighpass, SensorLowpass

    factors = [Delay(delay_s)] if delay_s else []
    factors += [DrivePole(drive_pole_hz)] if drive_pole_hz is not None else []
    factors += [SensorHighpass(*highpass)] if highpass is not None and highpass[0] is not None else []
    factors += [SensorLowpass(*lowpass)] if lowpass is not None and lowpass[0] is not None else []
    factors += [Gain(abs(gain), 1 if gain > 0 else -1)] if gain != 1.0 else []
    return Chain(tuple(factors))


def known_sensor(rig):
    """What a user who knows ``rig``'s sensor declares (``teleid fit --sensor``): its high-pass and
    low-pass (each a value or none: the keys are given either way), not its gain (the polarity is
    the data's), as (chain of declared factors, settled keys) for :class:`FitOptions`."""
    from dataclasses import replace

    from sysid.chain import Chain

    sensor = chain_of(highpass=(rig.highpass_hz, rig.highpass_order), lowpass=(rig.lowpass_hz, rig.lowpass_order))
    return Chain(tuple(replace(f, declared=True) for f in sensor.factors)), frozenset({"highpass_hz", "lowpass_hz"})
