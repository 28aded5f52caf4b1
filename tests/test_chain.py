"""The one response and the one discretisation, against closed forms written out here.

Every structure the tables can build (:func:`sysid.identification.table.rows`), through every sensor
kind, with declared sensor factors besides, is evaluated by the single implementation
(:func:`sysid.identification.fit.responses`, which :meth:`sysid.chain.Chain.response` shares) and
compared with its factors' polynomials in s written out here (scipy.signal.butter for the sensor's
Butterworth filters), each evaluated with scipy.signal.freqs and multiplied, the delays as
exp(-s tau); its sampled form with scipy.signal.cont2discrete's zero-order hold of the factors in
series (state space, evaluated as C (zI - Ad)^-1 Bd + Dd: expanding a 10th-order polynomial, or
cont2discrete's own ss2tf, loses 1e-8 of the response); and the exported filter likewise, with
cont2discrete's ZOH and bilinear maps.
"""

import numpy as np
import pytest
from scipy.signal import butter, cont2discrete, freqs, tf2ss

from sysid.chain import (
    Antiresonance,
    Chain,
    Delay,
    DrivePole,
    DriveRolloff,
    Gain,
    SensorHighpass,
    SensorLatency,
    SensorLowpass,
)
from sysid.errors import ParameterError
from sysid.identification.fit import Context, Structure, responses
from sysid.identification.table import rows
from sysid.models import FullModel, ReducedModel
from sysid.testbed import DEFAULT_TESTBED

FS = 5000.0
F = np.geomspace(2.0, 1500.0, 40)
W = 2 * np.pi * F
# the values each factor takes (absolute), and the plants'
MODE = (1 / 0.12, 70.0, 0.05)
FULL = DEFAULT_TESTBED.master_model()
VALUES = {Antiresonance: None, Delay: 3 / FS, DrivePole: 300.0, DriveRolloff: (500.0, 0.6), SensorHighpass: 5.0}


def _theta(structure: Structure) -> np.ndarray:
    theta = list(np.log(MODE)) if structure.plant == "reduced" else list(np.log(FULL.vector()))
    for spec in structure.specs:
        if spec.kind is Antiresonance:
            theta += [np.log(0.5), np.log(0.05), np.log(0.1)]
        elif spec.kind is Delay:
            theta.append(VALUES[Delay])
        else:
            theta += list(np.log(np.atleast_1d(VALUES[spec.kind])))
    return np.array(theta)


def _factors(structure: Structure, fixed: Chain) -> tuple[list, float]:
    """The (num, den) of each factor (descending, in s), the plant's first, and the delay [s] of
    ``structure`` at :func:`_theta` with ``fixed``."""
    if structure.plant == "reduced":
        g, f_r, z = MODE
        w = 2 * np.pi * f_r
        num, den = np.array([g]), np.array([1.0, 2 * z * w, w * w])
    else:
        mm, mh, km, bm, ku, bu = FULL.vector()
        num = np.array([mh, bm + bu, km + ku])
        den = np.polysub(np.polymul([mm, bm, km], [mh, bm + bu, km + ku]), np.polymul([bm, km], [bm, km]))
    parts, delay = [], 0.0
    for spec in structure.specs:
        if spec.kind is Antiresonance:
            wz = 2 * np.pi * MODE[1] * 0.5
            wl = 0.1 * wz
            parts.append(([1.0, 2 * 0.05 * wz, wz * wz], [1.0, np.sqrt(2) * wl, wl * wl]))
        elif spec.kind is Delay:
            delay += VALUES[Delay]
        elif spec.kind is DrivePole:
            wp = 2 * np.pi * VALUES[DrivePole]
            parts.append(([wp], [1.0, wp]))
        elif spec.kind is DriveRolloff:
            wr, zr = 2 * np.pi * VALUES[DriveRolloff][0], VALUES[DriveRolloff][1]
            parts.append(([wr * wr], [1.0, 2 * zr * wr, wr * wr]))
        elif spec.kind is SensorHighpass:
            parts.append(butter(spec.order, 2 * np.pi * VALUES[SensorHighpass], "highpass", analog=True))
    for factor in fixed.factors:
        if isinstance(factor, SensorLowpass):
            parts.append(butter(factor.order, 2 * np.pi * factor.hz, analog=True))
        elif isinstance(factor, SensorLatency):
            delay += factor.seconds
        elif isinstance(factor, Gain):
            parts.append(([factor.gain * factor.polarity], [1.0]))
    return [(num, den), *parts], delay


def _continuous(parts: list, w: np.ndarray) -> np.ndarray:
    out = np.ones(w.size, dtype=complex)
    for b, a in parts:
        out = out * freqs(b, a, worN=w)[1]
    return out


def _series(parts: list):
    """(A, B, C, D) of the factors in series (scipy.signal.tf2ss of each)."""
    A, B, C, D = tf2ss(*parts[0])
    for b, a in parts[1:]:
        a2, b2, c2, d2 = tf2ss(b, a)
        n1, n2 = A.shape[0], a2.shape[0]
        A = np.block([[A, np.zeros((n1, n2))], [b2 @ C, a2]])
        B = np.vstack([B, b2 @ D])
        C, D = np.hstack([d2 @ C, c2]), d2 @ D
    return A, B, C, D


def _discrete(parts: list, dt: float, method: str, w: np.ndarray) -> np.ndarray:
    """cont2discrete of the factors in series, its response at exp(j w dt) from the state space."""
    Ad, Bd, Cd, Dd, _ = cont2discrete(_series(parts), dt, method=method)
    z = np.exp(1j * w * dt)
    n = Ad.shape[0]
    return np.array([(Cd @ np.linalg.solve(zk * np.eye(n) - Ad, Bd) + Dd)[0, 0] for zk in z])


FIXED = Chain((SensorLowpass(900.0, 2, declared=True), SensorLatency(2 / FS, declared=True), Gain(0.3, -1)))


def _all_rows():
    out = []
    for order in (0, 1, 2):
        context = Context(FS, order, fixed=FIXED)
        for plant, anti in (("reduced", True), ("full", False)):
            out += [(order, row) for row in rows(plant, context, delay=None, antiresonance=anti)]
    return out


ROWS = _all_rows()


def test_the_rows_cover_every_factor_and_order():
    labels = {row.label() for _, row in ROWS}
    for part in ("antiresonance", "delay", "pole", "rolloff", "highpass1", "highpass2"):
        assert any(part in label.split("+") for label in labels), part
    # the table's size: the bare row and every combination of antiresonance (reduced only), lags
    # (none, pole, roll-off, both) and, for velocity and acceleration sensors, high-pass (none, 1, 2)
    counts = {}
    for order, row in ROWS:
        counts[order, row.plant] = counts.get((order, row.plant), 0) + 1
    assert counts == {(0, "reduced"): 9, (0, "full"): 5, (1, "reduced"): 25, (1, "full"): 13, (2, "reduced"): 25,
                      (2, "full"): 13}


@pytest.mark.parametrize(("order", "row"), ROWS, ids=[f"{o}-{r.label()}" for o, r in ROWS])
def test_the_one_response_is_the_closed_form(order, row):
    parts, delay = _factors(row, FIXED)
    theta = _theta(row)
    # continuous (band-limited data): the delays as exp(-s tau), the sensor's s^n / (j w)^n = 1
    expected = _continuous(parts, W) * np.exp(-1j * W * delay)
    got = responses(row, theta, F, Context(FS, order, "bl", fixed=FIXED))[0]
    np.testing.assert_allclose(got, expected, rtol=1e-11)  # rtol: a pole-residue sum against factor products
    # sampled with the force held: cont2discrete's ZOH of s^n G(s) (s^n with the plant), whole samples
    # of delay as z^-d, divided by (j w)^n as the position-normalised ETFE is
    (b0, a0), *rest = parts
    held = _discrete([(np.polymul(b0, np.r_[1.0, np.zeros(order)]), a0), *rest], 1 / FS, "zoh", W)
    held = held * np.exp(-1j * W / FS) ** round(delay * FS) / (1j * W) ** order
    got = responses(row, theta, F, Context(FS, order, "zoh", fixed=FIXED))[0]
    # rtol: a pole-residue sum at 0.3 fs, where a 12th-order response has fallen 1e9 below its terms
    # (measured against a 40-digit evaluation: ours 2.1e-9 off, cont2discrete's 1.6e-11; 1e-13 below 0.1 fs)
    np.testing.assert_allclose(got, held, rtol=5e-9)


def test_a_concrete_chain_responds_as_its_structure():
    # Chain.response (a MODEL.json's chain) and the fit's batched responses are one implementation
    row = Structure.of("reduced", Antiresonance, Delay, DrivePole, (SensorHighpass, 2))
    theta = _theta(row)
    context = Context(FS, 1, fixed=FIXED)
    chain = row.factors(theta, context)
    model = row.plant_model(theta)
    np.testing.assert_allclose(chain.response(model, F, FS, output_kind="velocity"),
                               responses(row, theta, F, context)[0], rtol=1e-12)


@pytest.mark.parametrize("chain", [
    Chain(),
    Chain((Delay(3 / FS),)),
    Chain((DrivePole(300.0), Delay(7 / FS))),
    Chain((Antiresonance(35.0, 0.05, 3.5), Delay(2 / FS), DriveRolloff(500.0, 0.6))),
    Chain((Delay(1 / FS), SensorHighpass(5.0, 2), SensorLowpass(900.0, 2), Gain(0.2, -1))),
], ids=["bare", "delay", "pole", "antiresonance", "sensor"])
def test_the_filter_is_cont2discretes(chain):
    # The filter carries the device's and the model's factors, never the sensor's; Tustin for the
    # bare model (scipy's bilinear map), else the zero-order hold with the whole samples of the
    # delay as z^-d (the prediction read before the tick's force acts: cont2discrete's y[k] = C x[k]).
    model = ReducedModel(0.12, 5.4, 24_500.0)
    filt = chain.filter(model, FS)
    device = Chain(tuple(f for f in chain.factors if f.ROLE != "sensor"))
    parts = [(np.array([1.0]), np.array([model.mass, model.damping, model.stiffness]))]
    for factor in device.factors:
        b, a = {Antiresonance: lambda f: ([1.0, 2 * f.damping_ratio * 2 * np.pi * f.hz, (2 * np.pi * f.hz) ** 2],
                                          [1.0, np.sqrt(2) * 2 * np.pi * f.leak_hz, (2 * np.pi * f.leak_hz) ** 2]),
                DrivePole: lambda f: ([2 * np.pi * f.hz], [1.0, 2 * np.pi * f.hz]),
                DriveRolloff: lambda f: ([(2 * np.pi * f.hz) ** 2],
                                         [1.0, 2 * f.damping_ratio * 2 * np.pi * f.hz, (2 * np.pi * f.hz) ** 2]),
                Delay: lambda f: ([1.0], [1.0])}[type(factor)](factor)
        parts.append((b, a))
    method = "bilinear" if chain.filter_method == "tustin" else "zoh"
    expected = _discrete(parts, 1 / FS, method, W) * np.exp(-1j * W / FS) ** round(chain.delay_s * FS)
    assert filt.method == ("tustin" if method == "bilinear" else "zoh")
    # The coefficients, evaluated in extended precision, to 1e-12, or to what rounding them to double
    # moves the response by: one ulp of each moves it by up to 1e-7 where four poles crowd z = 1 and
    # zeros cancel (a 3.5 Hz leak, a 35 Hz antiresonance and a 70 Hz mode at 5 kHz), 1e-14 elsewhere.
    q = np.exp(-1j * W.astype(np.longdouble) / FS).astype(np.clongdouble)

    def response(b, a):
        return np.polyval(b[::-1].astype(np.longdouble), q) / np.polyval(a[::-1].astype(np.longdouble), q)

    exact = response(filt.b, filt.a)
    rng = np.random.default_rng(0)
    ulp = np.max([np.abs(response(np.nextafter(filt.b, filt.b * rng.choice([-2, 2], filt.b.size)),
                                  np.nextafter(filt.a, filt.a * rng.choice([-2, 2], filt.a.size))) / exact - 1)
                  for _ in range(8)], axis=0).astype(float)
    np.testing.assert_array_less(np.abs(exact.astype(complex) / expected - 1), 1e-12 + 3 * ulp)


def test_the_discretisation_rule_is_one():
    assert Chain().filter_method == "tustin" and Chain((Gain(2.0, -1),)).filter_method == "tustin"
    for factor in (Delay(0.0), DrivePole(300.0), SensorHighpass(2.0, 1), SensorLatency(1e-3)):
        assert Chain((factor,)).filter_method == "zoh", factor
    with pytest.raises(ParameterError, match="Tustin"):
        Chain((DrivePole(300.0),)).filter(ReducedModel(0.1, 1.0, 1e4), FS, method="tustin")


@pytest.mark.parametrize("factor", [
    Antiresonance(35.0, 0.05, 3.5), Delay(1.2e-3), DrivePole(400.0), DriveRolloff(900.0, 0.5),
    SensorHighpass(20.0, 2), SensorLowpass(300.0, 1), SensorLatency(2e-3), Gain(0.102, -1)])
def test_each_factor_survives_the_file_and_knows_its_role(factor):
    chain = Chain((factor,))
    assert Chain.from_dict(chain.to_dict()) == chain
    assert factor.ROLE in ("device", "model", "sensor")
    assert (factor in chain.device().factors) == (factor.ROLE != "sensor")
    assert (factor in chain.drive().factors) == (factor.ROLE == "device")


def test_influence_over_a_band():
    # a first-order lag: -3.01 dB and -45 deg at its corner; a delay: no magnitude, -360 f tau deg
    pole = DrivePole(100.0).influence((100.0, 100.0))
    np.testing.assert_allclose(pole["magnitude_db"], (-10 * np.log10(2),) * 2, rtol=1e-12)
    np.testing.assert_allclose(pole["phase_deg"], (-45.0, -45.0), rtol=1e-12)
    delay = Delay(1e-3).influence((50.0, 200.0))
    np.testing.assert_allclose(delay["magnitude_db"], (0.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(delay["phase_deg"], (-72.0, -18.0), rtol=1e-9)
    # a second-order Butterworth high-pass a decade below the band still leads by atan2(sqrt2 x,
    # 1 - x^2), x = 10/100: 8.1 deg at the band's edge, while its magnitude is down only 4e-4 dB
    hp = SensorHighpass(10.0, 2).influence((100.0, 1000.0))
    np.testing.assert_allclose(hp["phase_deg"][1], np.degrees(np.arctan2(np.sqrt(2) * 0.1, 1 - 0.01)), rtol=1e-9)
    assert -5e-4 < hp["magnitude_db"][0] < 0


def test_the_twins_share_their_response():
    f = np.geomspace(10.0, 3000.0, 30)
    np.testing.assert_allclose(SensorLowpass(300.0, 1).response(f), DrivePole(300.0).response(f), rtol=1e-12)
    np.testing.assert_allclose(SensorLowpass(300.0, 2).response(f), DriveRolloff(300.0, np.sqrt(0.5)).response(f),
                               rtol=1e-12)
    assert DrivePole.TWIN == ("lowpass", 1) and DriveRolloff.TWIN == ("lowpass", 2)


@pytest.mark.parametrize("bad", [
    {"delay_s": -1e-3}, {"drive_pole_hz": 0.0}, {"sensor_lowpass": {"hz": 300.0, "order": 3}},
    {"sensor_highpass": {"hz": 500.0, "order": 1}, "sensor_lowpass": {"hz": 300.0, "order": 2}},
    {"polarity": 0}, {"drive_rolloff": {"hz": 100.0}}])
def test_a_bad_chain_is_refused_naming_the_key(bad):
    with pytest.raises(ParameterError, match=next(iter(bad)).split("_")[0]):
        Chain.from_dict(bad)


def test_full_model_tf_is_figure_7a():
    # the two-mass model's denominator written out (paper Fig. 7a) equals FullModel.tf's
    mm, mh, km, bm, ku, bu = FULL.vector()
    den = np.polysub(np.polymul([mm, bm, km], [mh, bm + bu, km + ku]), np.polymul([bm, km], [bm, km]))
    np.testing.assert_allclose(FULL.tf()[1], den, rtol=1e-12)
    assert isinstance(FULL, FullModel)
