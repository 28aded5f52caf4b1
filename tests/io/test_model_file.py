"""MODEL.json's measurement-chain and verdict keys: read when present, defaults when absent, every
bad value refused with the field named."""

import pytest

from sysid.chain import Chain, Delay, DrivePole, DriveRolloff, Gain, SensorHighpass, SensorLatency, SensorLowpass
from sysid.errors import InputError
from sysid.io.model_file import model_dict, model_from_dict
from sysid.models import ReducedModel
from sysid.testbed import DEFAULT_TESTBED

REDUCED = ReducedModel(0.12, 5.4, 24_500.0)


def test_a_model_made_by_hand_without_chain_or_verdict_reads_as_no_chain_and_no_verdict():
    mf = model_from_dict(model_dict(DEFAULT_TESTBED.master_model(), REDUCED, sample_rate_hz=5000.0))
    assert mf.reduced_chain == Chain() and mf.full_chain == Chain()
    assert mf.reduced_verdict is None and mf.full_verdict is None


def test_chain_and_verdict_round_trip():
    chain = Chain((DrivePole(400.0), Delay(1.2e-3), DriveRolloff(900.0, 0.5), SensorHighpass(0.5, 2),
                   SensorLowpass(2000.0, 1), SensorLatency(2e-4), Gain(0.1, -1)))
    d = model_dict(DEFAULT_TESTBED.master_model(), REDUCED, sample_rate_hz=5000.0, full_chain=chain,
                   reduced_chain=Chain((DrivePole(400.0), Delay(1.2e-3))), reduced_verdict="good")
    d["full"]["quality"] = {"verdict": "poor", "reason": "made by hand"}
    mf = model_from_dict(d)
    assert mf.full_chain == chain
    assert mf.reduced_chain == Chain((DrivePole(400.0), Delay(1.2e-3)))
    assert (mf.full_verdict, mf.reduced_verdict) == ("poor", "good")
    assert mf.reduced_quality["reason"] == "made by hand"


@pytest.mark.parametrize("chain, expected", [
    (Chain(), "tustin"),
    (Chain((SensorHighpass(0.5, 1),)), "tustin"),
    (Chain((Delay(1e-3),)), "zoh"),
    (Chain((DrivePole(400.0),)), "zoh"),
])
def test_a_file_without_filter_method_reads_it_from_the_chain(chain, expected):
    mf = model_from_dict(model_dict(None, REDUCED, sample_rate_hz=5000.0, reduced_chain=chain))
    assert mf.reduced_filter_method == expected


def test_filter_method_is_read_and_a_tustin_filter_with_a_delay_is_refused():
    d = model_dict(None, REDUCED, sample_rate_hz=5000.0)
    d["reduced"]["filter_method"] = "zoh"  # a delay fitted at zero: the sampled chain all the same
    assert model_from_dict(d).reduced_filter_method == "zoh"
    d = model_dict(None, REDUCED, sample_rate_hz=5000.0, reduced_chain=Chain((Delay(1e-3),)))
    d["reduced"]["filter_method"] = "tustin"
    with pytest.raises(InputError, match="reduced.filter_method is 'tustin' but the reduced model carries a delay"):
        model_from_dict(d)
    d["reduced"]["filter_method"] = "bilinear"
    with pytest.raises(InputError, match="reduced.filter_method"):
        model_from_dict(d)


@pytest.mark.parametrize("key, value, message", [
    ("delay_s", -1e-3, "reduced.delay_s = -0.001 must lie in [0, 1) s"),
    ("drive_pole_hz", 0.0, "reduced.drive_pole_hz"),
    ("sensor_highpass", {"hz": 5.0, "order": 3}, "reduced.sensor_highpass.order"),
    ("sensor_highpass", {"hz": 5.0}, "missing key 'reduced.sensor_highpass.order'"),
    ("quality", {"verdict": "fine"}, "reduced.quality.verdict"),
])
def test_bad_chain_or_verdict_values_are_refused_naming_the_field(key, value, message):
    d = model_dict(None, REDUCED, sample_rate_hz=5000.0)
    d["reduced"][key] = value
    with pytest.raises(InputError, match=message.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")):
        model_from_dict(d, source="m.json")


def test_the_chain_factors_multiply_the_model():
    import numpy as np

    chain = Chain((DrivePole(100.0), SensorHighpass(2.0, 1)))
    num, den = chain.tf(REDUCED)
    s = 2j * np.pi * 30.0
    expected = REDUCED.at(s) / (1 + s / (2 * np.pi * 100.0)) * s / (s + 2 * np.pi * 2.0)
    assert np.isclose(np.polyval(num, s) / np.polyval(den, s), expected, rtol=1e-12)
    num, den = chain.tf(REDUCED, sensor=False)
    assert np.isclose(np.polyval(num, s) / np.polyval(den, s), REDUCED.at(s) / (1 + s / (2 * np.pi * 100.0)))


def test_the_sensor_lowpass_round_trips_and_an_older_file_reads_as_none():
    chain = Chain((DrivePole(400.0), Delay(3e-3), SensorHighpass(20.0, 2), SensorLowpass(300.0, 2)))
    d = model_dict(DEFAULT_TESTBED.master_model(), REDUCED, sample_rate_hz=5000.0, full_chain=chain,
                   reduced_chain=Chain((SensorLowpass(800.0, 1),)))
    assert d["full"]["sensor_lowpass"] == {"hz": 300.0, "order": 2}
    mf = model_from_dict(d)
    assert mf.full_chain == chain and mf.reduced_chain == Chain((SensorLowpass(800.0, 1),))
    # a low-pass is the sensor's, so like the high-pass it does not make the filter the sampled chain
    assert mf.reduced_filter_method == "tustin"
    del d["full"]["sensor_lowpass"]
    assert model_from_dict(d).full_chain.get(SensorLowpass) is None


@pytest.mark.parametrize("value, message", [
    ({"hz": 300.0, "order": 3}, "reduced.sensor_lowpass.order"),
    ({"order": 2}, "missing key 'reduced.sensor_lowpass.hz'"),
    ({"hz": -300.0, "order": 2}, "reduced.sensor_lowpass.hz"),
    ({"hz": 0.1, "order": 2}, "reduced.sensor_highpass.hz = 0.5 must be below reduced.sensor_lowpass.hz = 0.1"),
    ([300.0, 2], "reduced.sensor_lowpass"),
])
def test_a_bad_sensor_lowpass_is_refused_naming_the_field(value, message):
    d = model_dict(None, REDUCED, sample_rate_hz=5000.0, reduced_chain=Chain((SensorHighpass(0.5, 1),)))
    d["reduced"]["sensor_lowpass"] = value
    with pytest.raises(InputError, match=message):
        model_from_dict(d, source="m.json")
