"""sysid.plots: files in the format their extension names, readable phase on noisy records, labelled
figures (units, legends, panels), unsupported models named but not drawn, plain log tick labels."""

import ast
import json
from dataclasses import replace
from types import SimpleNamespace

import click
import numpy as np
import pytest
from click.testing import CliRunner

from cli.common import plot_option
from sysid import plots
from sysid.errors import ParameterError
from sysid.frequency_response import FrequencyResponse
from tests.conftest import DATA, ROOT
from tests.figure_checks import figure_problems

MAGIC = {"png": b"\x89PNG\r\n\x1a\n", "pdf": b"%PDF"}


def _legend_texts(ax) -> list[str]:
    """The legend's entries, each on one line (long entries are wrapped)."""
    legend = ax.get_legend()
    assert legend is not None, f"axes {ax.get_title()!r} has no legend"
    return [" ".join(t.get_text().split()) for t in legend.get_texts()]


def _all_legend_text(fig) -> str:
    return " | ".join(t for ax in fig.axes if ax.get_legend() for t in _legend_texts(ax))


def _line(ax, prefix: str):
    (line,) = [ln for ln in ax.get_lines() if ln.get_label().startswith(prefix)]
    return line


def _tick_texts(fig) -> list[str]:
    fig.canvas.draw()
    out = []
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            for minor in (False, True):
                out += [t.get_text() for t in axis.get_ticklabels(minor=minor) if t.get_text()]
    return out


def _tiny_figure():
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2, 2))
    fig.subplots().plot([0, 1], [1, 0])
    return fig


# ----------------------------------------------------------------------------------------- saving


@pytest.mark.parametrize("name", ["f.png", "f.pdf", "f.svg", "f.PNG", "f.Pdf", "f.SVG"])
def test_save_writes_the_format_the_extension_names(tmp_path, name):
    path = tmp_path / name
    plots.save(_tiny_figure(), path)
    data = path.read_bytes()
    fmt = name.rsplit(".", 1)[1].lower()
    if fmt == "svg":
        assert b"<svg" in data[:2000] and not data.startswith(MAGIC["png"])
    else:
        assert data.startswith(MAGIC[fmt]), data[:8]


def test_save_replaces_an_existing_file_whole(tmp_path):
    path = tmp_path / "f.pdf"
    path.write_bytes(b"old content")
    plots.save(_tiny_figure(), path)
    assert path.read_bytes().startswith(b"%PDF")


@pytest.mark.parametrize("name", ["f.jpg", "f.eps", "f.png.txt", "f"])
def test_unknown_extension_is_refused_before_writing(tmp_path, name):
    path = tmp_path / name
    with pytest.raises(ParameterError) as info:
        plots.save(_tiny_figure(), path)
    msg = str(info.value)
    assert all(ext in msg for ext in (".png", ".pdf", ".svg"))
    assert (path.suffix in msg) if path.suffix else ("no extension" in msg)
    assert not path.exists() and list(tmp_path.iterdir()) == []
    with pytest.raises(ParameterError):
        plots.check_plot_path(path)


def test_check_plot_path_returns_the_format():
    assert [plots.check_plot_path(p) for p in ("a.png", "b.PDF", "dir.x/c.Svg")] == ["png", "pdf", "svg"]


def test_plot_option_makes_an_unknown_extension_a_usage_error_before_any_work():
    ran = []

    @click.command()
    @plot_option("A figure.")
    def cmd(plot_path):
        ran.append(plot_path)

    bad = CliRunner().invoke(cmd, ["--plot", "fig.jpg"])
    assert bad.exit_code == 2, bad.output
    assert "fig.jpg" in bad.output and ".png, .pdf, .svg" in bad.output
    assert ran == []
    ok = CliRunner().invoke(cmd, ["--plot", "fig.SVG"])
    assert ok.exit_code == 0, ok.output
    assert ran and ran[0].name == "fig.SVG"


def test_only_sysid_plots_imports_matplotlib_and_only_inside_functions():
    for path in sorted((ROOT / "sysid").rglob("*.py")) + sorted((ROOT / "cli").glob("*.py")):
        tree = ast.parse(path.read_text())
        top = set(tree.body)
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] + [getattr(node, "module", None) or ""]
                if any(n.split(".")[0] == "matplotlib" for n in names):
                    assert path.name == "plots.py" and path.parent.name == "sysid", path
                    assert node not in top, f"{path.name}:{node.lineno} imports matplotlib at module level"


# ----------------------------------------------------------------------------------------- Fig. 10


@pytest.fixture(scope="module")
def fig10_inputs(paper_fit):
    """The fixture's ETFE and fits, with both models on a dense log grid, as ``teleid fit`` makes them."""
    _, fr, full, reduced = paper_fit
    grid = np.geomspace(fr.f_hz[0], fr.f_hz[-1], 600)
    full_curve = plots.ModelCurve("full model", grid, full.chain.response(full.model, grid, fr.sample_rate_hz,
                                                                          intersample=fr.intersample))
    red_curve = plots.ModelCurve("reduced (cancellation) model", grid,
                                 reduced.chain.response(reduced.model, grid, fr.sample_rate_hz,
                                                        intersample=fr.intersample, method=reduced.filter_method))
    bands = [("full-model fit band", full.band_hz), ("reduced-model fit band", reduced.band_hz)]
    return fr, full_curve, red_curve, bands


def test_fit_plot_panels_units_legends_and_models_on_their_own_grid(fig10_inputs):
    fr, full_curve, red_curve, bands = fig10_inputs
    fig = plots.fit_plot(fr, [full_curve, red_curve], units=("m", "N"), bands=bands)
    a1, a2, a3 = fig.axes
    assert a1.get_ylabel().endswith("[m/N]")
    assert a2.get_ylabel().endswith("[deg]")
    assert a3.get_ylabel().startswith("coherence") and a3.get_ylim() == (0.0, 1.05)
    assert a3.get_xlabel() == "frequency [Hz]"
    assert all(a.get_xscale() == "log" for a in (a1, a2, a3)) and a1.get_yscale() == "log"
    texts = _legend_texts(a1)
    for want in ("ETFE ±1σ (unsmoothed)", "full model", "reduced (cancellation) model"):
        assert want in texts
    assert any(t.startswith("full-model fit band 1-") for t in texts)
    assert any(t.startswith("reduced-model fit band") for t in texts)
    _legend_texts(a2), _legend_texts(a3)
    # The models are drawn on their 600-point grid, not kinked at the ETFE's bins.
    np.testing.assert_array_equal(_line(a1, "full model").get_xdata(), full_curve.f_hz)
    np.testing.assert_array_equal(_line(a2, "reduced").get_xdata(), red_curve.f_hz)
    # The uncertainty band spans raw +- uncertainty (where the lower edge is positive).
    (band,) = [c for c in a1.collections if c.get_label() == "ETFE ±1σ (unsmoothed)"]
    ys = np.concatenate([p.vertices[:, 1] for p in band.get_paths()])
    raw = np.abs(fr.raw_response)
    assert ys.max() == pytest.approx(np.max(raw + fr.uncertainty))


def test_fit_plot_units_come_from_the_caller_and_db_is_a_flag(fig10_inputs):
    fr, full_curve, _, _ = fig10_inputs
    fig = plots.fit_plot(fr, [full_curve], units=("rad", "N m"), db=True)
    a1 = fig.axes[0]
    assert a1.get_ylabel() == "magnitude |Xm/Ff| [dB re 1 rad/(N m)]" and a1.get_yscale() == "linear"
    line = _line(a1, "full model")
    np.testing.assert_allclose(line.get_ydata(), 20 * np.log10(np.abs(full_curve.response)))
    assert "[V/V]" in plots.fit_plot(fr, units={"position": "V", "force": "V"}).axes[0].get_ylabel()


@pytest.mark.parametrize("kind, units, unit", [("velocity", ("m", "A"), "m/A"), ("acceleration", ("m", "V"), "m/V")])
def test_fit_plot_names_the_logs_sensor_and_units(fig10_inputs, kind, units, unit):
    """A velocity or acceleration log's ETFE is drawn as the position it was converted to, in the
    log's own units: the legend says which, the axis names the unit, and nothing says m/N."""
    fr, full_curve, _, _ = fig10_inputs
    fig = plots.fit_plot(replace(fr, output_kind=kind), [full_curve], units=units)
    a1 = fig.axes[0]
    assert a1.get_ylabel() == f"magnitude |Xm/Ff| [{unit}]"
    texts = _legend_texts(a1)
    assert f"{kind} ETFE, converted to position (unsmoothed)" in texts
    assert f"{kind} ETFE, converted to position ±1σ (unsmoothed)" in texts
    assert "ETFE (unsmoothed)" not in texts
    assert "m/N" not in " ".join([a1.get_ylabel(), *texts])
    with pytest.raises(ParameterError, match="output_kind"):
        plots.fit_plot(replace(fr, output_kind="jerk"))


def test_unsupported_model_is_named_in_the_legend_but_not_drawn(fig10_inputs):
    fr, full_curve, red_curve, _ = fig10_inputs
    unsupported = replace(full_curve, supported=False, reason="mode outside the excited band")
    not_fitted = plots.ModelCurve("second mode", supported=False)
    fig = plots.fit_plot(fr, [unsupported, red_curve, not_fitted])
    labels = [ln.get_label() for ax in fig.axes for ln in ax.get_lines()]
    assert not any(lb.startswith(("full model", "second mode")) for lb in labels)
    assert any(lb.startswith("reduced") for lb in labels)
    texts = _legend_texts(fig.axes[0])
    assert "full model: not supported (mode outside the excited band)" in texts
    assert "second mode: not supported" in texts


def test_fit_plot_still_takes_responses_at_the_etfe_bins(fig10_inputs):
    fr, _, _, _ = fig10_inputs
    fig = plots.fit_plot(fr, [("model", fr.response)])
    np.testing.assert_array_equal(_line(fig.axes[0], "model").get_xdata(), fr.f_hz)
    with pytest.raises(ParameterError, match="'bad'"):
        plots.fit_plot(fr, [plots.ModelCurve("bad", fr.f_hz, fr.response[:-1])])


@pytest.fixture(scope="module")
def noisy_record():
    """A known response (the default testbed's master and a 2 ms delay: phase 0 to about -470 deg)
    whose every other bin, chosen at random, is replaced by a random phase with coherence 0.05."""
    from sysid.testbed import DEFAULT_TESTBED

    rng = np.random.default_rng(11)
    f = 0.1 * np.arange(1, 4001)
    truth = DEFAULT_TESTBED.master_model().response(f) * np.exp(-2j * np.pi * f * 0.002)
    bad = rng.random(f.size) < 0.5
    noisy = np.where(bad, np.abs(truth) * np.exp(2j * np.pi * rng.random(f.size)), truth)
    coherence = np.where(bad, 0.05, 0.97)
    fr = FrequencyResponse(
        f_hz=f, response=noisy, magnitude=np.abs(noisy), phase=np.unwrap(np.angle(noisy)),
        uncertainty=0.1 * np.abs(noisy), coherence=coherence, raw_response=noisy,
        input_power=np.ones(f.size), n_trials=3, sample_rate_hz=1000.0, record_samples=10000)
    return fr, truth, bad


def test_fit_plot_phase_stays_readable_on_a_noisy_record(noisy_record):
    fr, truth, bad = noisy_record
    true_phase = np.degrees(np.unwrap(np.angle(truth)))
    assert abs(true_phase[0]) < 5 and true_phase.min() < -400
    naive = np.degrees(np.unwrap(np.angle(fr.response)))  # what unwrapping every bin gives
    assert naive.min() < -720 or naive.max() > 360
    fig = plots.fit_plot(fr)
    a2 = fig.axes[1]
    lo, hi = a2.get_ylim()
    assert -720 <= lo < hi <= 360, (lo, hi)
    for line in a2.get_lines():
        y = np.asarray(line.get_ydata(), dtype=float)
        assert np.all((y >= -720) & (y <= 360)), line.get_label()
    coherent = _line(a2, "ETFE, coherence ≥")
    np.testing.assert_array_equal(coherent.get_xdata(), fr.f_hz[~bad])
    # The coherent part is unwrapped exactly as the truth (a tiny rounding from the angle's round trip).
    np.testing.assert_allclose(coherent.get_ydata(), true_phase[~bad], atol=1e-9)
    scattered = _line(a2, "ETFE, coherence <")
    ref = np.interp(fr.f_hz[bad], fr.f_hz[~bad], true_phase[~bad])
    assert np.all(np.abs(np.asarray(scattered.get_ydata()) - ref) <= 180 + 1e-9)


def test_display_phase_without_coherent_bins_is_wrapped():
    f = np.arange(1.0, 6.0)
    r = np.exp(-1j * np.radians([10, 200, 400, 700, 1000]))
    ph, coherent = plots.display_phase_deg(f, r, np.full(5, np.nan))
    assert not coherent.any()
    np.testing.assert_allclose(ph, [-10, 160, -40, 20, 80], atol=1e-9)


# ----------------------------------------------------------------------------------------- Fig. 11 and loop gain


@pytest.fixture(scope="module")
def verified():
    """``teleid verify --loop`` on the fixture's first trial with the true master and a mode-tuned filter."""
    from sysid.cancellation.verify import VerifyOptions, verify
    from sysid.io.logs import read_log
    from sysid.io.model_file import model_dict, model_from_dict
    from sysid.io.recording import Recording
    from sysid.models import ReducedModel
    from sysid.testbed import DEFAULT_TESTBED

    truth = DEFAULT_TESTBED.master_model()
    m = truth.motor_mass
    k = m * (2 * np.pi * truth.resonances_hz()[-1]) ** 2
    red = ReducedModel(mass=m, damping=0.1 * np.sqrt(k * m), stiffness=k)
    model = model_from_dict(model_dict(truth, red, sample_rate_hz=5000.0), source="MODEL.json")
    rec = read_log(DATA / "paper-testbed.h5")
    rec = Recording(trials=rec.trials[:1], sample_rate_hz=rec.sample_rate_hz)
    return verify(model, rec, VerifyOptions(testbed=DEFAULT_TESTBED, lam=4.0)), model


@pytest.fixture(scope="module")
def loop_arrays(verified):
    """L1 of Eq. 1 and Eq. 6 on the grid stability() uses (coarser: 4000 points), as the lead will store them."""
    from sysid.teleoperation.internal_loop import (
        Compensation,
        contact_loop_response,
        default_grid,
    )
    from sysid.testbed import DEFAULT_TESTBED

    result, model = verified
    f = default_grid(DEFAULT_TESTBED.loop.rate_hz, n=4000)
    std = contact_loop_response(model.full, DEFAULT_TESTBED, f)
    can = contact_loop_response(model.full, DEFAULT_TESTBED, f, compensation=Compensation(cancel_ba=result.filter.ba))
    return f, std, can


def test_cancellation_plot_legends_and_plain_tick_labels(verified):
    result, _ = verified
    fig = plots.cancellation_plot(result, loop=False)
    a1, a2 = fig.axes
    for ax in (a1, a2):
        texts = _legend_texts(ax)
        assert any(t.startswith("band of interest ") and "Hz" in t for t in texts), texts
        assert any(t.startswith("structural mode ") for t in texts), texts
    assert a1.get_ylabel().endswith("[m/N]") and a2.get_xlabel() == "frequency [Hz]"
    ticks = _tick_texts(fig)
    assert ticks and not [t for t in ticks if "×" in t or "^" in t or "times" in t or "$" in t], ticks
    assert {"1", "10", "100"} <= set(ticks)


def test_cancellation_plot_names_the_logs_sensor_and_units(verified):
    result, _ = verified
    fig = plots.cancellation_plot(result, units=("m", "A"), output_kind="velocity", loop=False)
    a1 = fig.axes[0]
    assert a1.get_ylabel() == "|Xm/Ff| [m/A]"
    texts = _legend_texts(a1)
    assert "data: raw velocity ETFE, converted to position" in texts and "data: with cancellation" in texts
    assert not any("raw position" in t for t in texts)
    assert "data: raw position" in _legend_texts(plots.cancellation_plot(result, loop=False).axes[0])
    with pytest.raises(ParameterError, match="output_kind"):
        plots.cancellation_plot(result, output_kind="displacement")


def test_verify_plots_a_velocity_log_in_its_own_units(tmp_path, monkeypatch):
    """``teleid verify --plot`` on the velocity-sensed fixture's trials, as CSV tables of a
    current-driven rig (force column in A): Fig. 11 is labelled with the log's sensor and units."""
    from cli.main import cli
    from sysid.cancellation.filter_design import reduced_from_truth
    from sysid.io.logs import read_log
    from sysid.io.model_file import model_dict, units_for_log
    from sysid.testbed import DEFAULT_TESTBED

    truth = DEFAULT_TESTBED.master_model()
    model = tmp_path / "model.json"
    doc = model_dict(truth, reduced_from_truth(truth), sample_rate_hz=5000.0)
    doc["units"] = units_for_log("m", "A")  # a model of the current-driven rig (a model in N is refused)
    model.write_text(json.dumps(doc))
    rec = read_log(DATA / "realistic-rig.h5")
    logs = []
    for trial in rec.trials:
        t = np.arange(len(trial)) / rec.sample_rate_hz
        logs.append(tmp_path / f"{trial.name}.csv")
        columns = zip(t.tolist(), trial.force.tolist(), trial.output.tolist())
        rows = "\n".join(f"{a!r},{b!r},{c!r}" for a, b, c in columns)
        logs[-1].write_text(f"time (s),current [A],velocity [m/s]\n{rows}\n")
    drawn = []
    monkeypatch.setattr(plots, "save", lambda fig, path: drawn.append(fig))
    res = CliRunner().invoke(cli, ["verify", str(model), *map(str, logs), "--input-column", "current",
                                   "--plot", str(tmp_path / "fig11.png")])
    assert res.exit_code == 0, res.output
    (fig,) = drawn
    assert "data: raw velocity ETFE, converted to position" in _legend_texts(fig.axes[0])
    assert fig.axes[0].get_ylabel() == "|Xm/Ff| [m/A]"


def test_cancellation_plot_adds_the_loop_gain_when_the_report_carries_it(verified, loop_arrays):
    result, _ = verified
    f, std, can = loop_arrays
    stab = SimpleNamespace(**{**vars(result.stability), "f_hz": f, "loop_standard": std, "loop_cancellation": can})
    fig = plots.cancellation_plot(replace(result, stability=stab))
    assert len(fig.axes) == 4
    assert fig.axes[2].get_ylabel().startswith("loop gain |λ L1|")
    assert any(t.startswith("standard (Eq. 1): GM ") for t in _legend_texts(fig.axes[2]))
    assert not [t for t in _tick_texts(fig) if "×" in t or "^" in t]
    bare = replace(result, stability=replace(result.stability, f_hz=None, loop_standard=None, loop_cancellation=None))
    with pytest.raises(ParameterError, match="loop_standard"):
        plots.cancellation_plot(bare, loop=True)


def test_loop_gain_plot_marks_margins_and_the_critical_point(verified, loop_arrays):
    result, _ = verified
    f, std, can = loop_arrays
    s = result.stability
    fig = plots.loop_gain_plot(f, std, can, 4.0, stability=s)
    a_mag, a_ph, a_ny = fig.axes
    assert a_mag.get_xscale() == "log" and a_ph.get_xlabel() == "frequency [Hz]"
    assert a_ph.get_ylabel().endswith("[deg]") and a_ny.get_xlabel() == "Re λ L1 [-]"
    texts = _all_legend_text(fig)
    gm = s.margins_standard.gain_margin
    assert f"GM {gm:.3g}" in texts and f"PM {s.margins_standard.phase_margin_deg:.3g}°" in texts
    assert f"λmax {s.lambda_max_cancellation:.3g}" in texts
    critical = _line(a_ny, "-1 (L1 = -1/λ")
    assert list(critical.get_xdata()) == [-1.0]
    crossing = _line(a_ny, "standard: crossing at -1/GM")
    assert crossing.get_xdata()[0] == pytest.approx(-1 / gm)
    # The locus drawn is lam * L1, the one that must not reach -1.
    np.testing.assert_allclose(_line(a_ny, "standard (Eq. 1)").get_xdata(), 4.0 * std.real)
    with pytest.raises(ParameterError, match="lambda 4"):
        plots.loop_gain_plot(f, std, can, 5.0, stability=s)
    with pytest.raises(ParameterError, match="one length"):
        plots.loop_gain_plot(f, std[:-1], can, 4.0)


# ----------------------------------------------------------------------------------------- Fig. 12


@pytest.fixture(scope="module")
def contact_trace():
    """Standard at its predicted limit and cancellation at three times it, one batch, 1 s."""
    from sysid.cancellation.filter_design import default_cancellation_filter
    from sysid.teleoperation.compensators import compensation_for
    from sysid.teleoperation.internal_loop import lambda_max
    from sysid.teleoperation.scenarios import ContactScenario
    from sysid.teleoperation.simulate import SimulationOptions, simulate
    from sysid.testbed import DEFAULT_TESTBED as tb

    fs = tb.loop.rate_hz
    ba, _ = default_cancellation_filter(tb)
    comps = [compensation_for("standard", fs), compensation_for("cancellation", fs, cancel_ba=ba)]
    limit = lambda_max(tb.master_model(), tb, compensation=comps[0]).lambda_max
    names = ("standard", "cancellation")
    return simulate(tb, lam=np.array([limit, 3 * limit]), compensation=comps, scenario=ContactScenario(duration_s=1.0),
                    rng=np.random.default_rng(1), options=SimulationOptions(names=names)), names


def test_contact_plot_labelled_panels_each_run_at_its_own_gain(contact_trace):
    tr, names = contact_trace
    assert tr.lam[1] == pytest.approx(3 * tr.lam[0])
    fig = plots.contact_plot(tr, names)
    assert len(fig.axes) == 3
    titles = [ax.get_title(loc="left") for ax in fig.axes]
    assert [t[:3] for t in titles] == ["(a)", "(b)", "(c)"]
    assert "standard" in titles[1] and "cancellation" in titles[2]
    assert fig.axes[0].get_ylabel().endswith("[mm]")
    assert all(ax.get_ylabel().endswith("[µm]") for ax in fig.axes[1:])
    assert all(ax.get_xlabel() == "time [s]" for ax in (fig.axes[0], fig.axes[2]))
    a_texts = _legend_texts(fig.axes[0])
    for i, nm in enumerate(names):
        assert f"{nm}, λ = {tr.lam[i]:.3g}" in a_texts
        assert f"{nm}, λ = {tr.lam[i]:.3g}" in _legend_texts(fig.axes[1 + i])
    # The hold panels show micrometres of the very data of panel (a).
    hold = _line(fig.axes[1], "standard")
    np.testing.assert_allclose(hold.get_ydata(), (tr["slave_position_m"][0][tr.time_s >= tr.hold_start_s]
                                                  - tr.wall_m) * 1e6)
    with pytest.raises(ParameterError, match="1 name"):
        plots.contact_plot(tr, names[:1])


# ----------------------------------------------------------------------------------------- gain sweep


@pytest.fixture(scope="module")
def study():
    """A small run-controller study: a sweep of three compensators (simulated), with a transparency and
    a delay sweep made up here (a plot draws what it is given)."""
    from sysid.cancellation.filter_design import default_cancellation_filter
    from sysid.teleoperation.controller_study import CancellationFilter, StudyRequest, run_study
    from sysid.teleoperation.gain_sweep import DelaySweep
    from sysid.teleoperation.scenarios import ContactScenario
    from sysid.teleoperation.transparency import Transparency
    from sysid.testbed import DEFAULT_TESTBED as tb

    ba, desc = default_cancellation_filter(tb)
    request = StudyRequest(compensators=("standard", "cancellation", "passivity"), sweep=(3.0, 6.0, 9.0),
                           scenario=ContactScenario(approach_speed_m_s=0.05, press_depth_m=0.005, duration_s=1.2),
                           measure_transparency=False)
    result = run_study(tb, request, cancellation=CancellationFilter(ba, desc))
    tp = {nm: Transparency(1e-3, 0.1 + 0.1 * i, 1e-4, 0.02 * (i + 1), 1.0 - 0.3 * i)
          for i, nm in enumerate(request.compensators)}
    delays = DelaySweep(delay_ms=(0.0, 5.0, 10.0), delay_samples=(0, 25, 50),
                        lambda_max={"standard": (5.0, 4.0, 2.0), "cancellation": (15.0, 4.0, 2.0),
                                    "passivity": (9.0, 9.0, 9.0)},
                        censored={"standard": (False,) * 3, "cancellation": (False,) * 3,
                                  "passivity": (False, True, True)},
                        predicted={"standard": (5.6, 4.3, 2.2), "cancellation": (28.9, 4.2, 2.1)})
    return replace(result, transparency=tp, delay_sweep=delays)


def test_sweep_plot_limits_failures_transparency_and_delays(study):
    fig = plots.sweep_plot(study)
    assert figure_problems(fig) == []  # no label over a bar or a line, legends beside (tests/figure_checks.py)
    a, b, c = fig.axes
    names = list(study.names)
    ticks = [" ".join(t.get_text().split()) for t in a.get_xticklabels()]
    assert [t.get_text().split("\n")[0] for t in a.get_xticklabels()] == names
    assert not a.texts  # every figure and failure is under its bars, where it covers none
    pred, sim = a.containers[0], a.containers[1]
    np.testing.assert_allclose([p.get_height() for p in pred][:2],
                               [study.predicted[n].lambda_max for n in names[:2]])
    assert pred[2].get_height() == 0  # passivity: no linear prediction ...
    assert "(no linear prediction)" in ticks[2]  # ... and its label says so
    np.testing.assert_allclose([p.get_height() for p in sim], [study.sweep.lambda_max[n] for n in names])
    texts = _legend_texts(a)
    assert "predicted (linear loop)" in texts and any(t.startswith("simulated") for t in texts)
    for nm, fl in study.sweep.failure.items():
        assert f"fails at λ {fl.lam:g}: {fl.mode}" in ticks[names.index(nm)], (nm, ticks)
    assert a.get_ylabel().endswith("[-]") and b.get_ylabel().endswith("[%]")
    assert "λ = 4" in b.get_title(loc="left") and len(_legend_texts(b)) == 3
    share = b.containers[1]  # felt high-frequency share, in percent
    np.testing.assert_allclose([p.get_height() for p in share],
                               [100 * study.transparency[n].felt_hf_share for n in names])
    # (c): one simulated line per compensator against the delay, a predicted one per linear compensator
    assert c.get_xlabel() == "communication delay each way [ms]"
    for nm in names:
        line = _line(c, f"{nm} (simulated)")
        np.testing.assert_array_equal(line.get_xdata(), study.delay_sweep.delay_ms)
        np.testing.assert_array_equal(line.get_ydata(), study.delay_sweep.lambda_max[nm])
    assert {f"{nm} (predicted)" for nm in names[:2]} <= set(_legend_texts(c))
    assert "passivity (predicted)" not in _legend_texts(c)


def test_sweep_plot_without_transparency_and_with_open_limits(study):
    from dataclasses import replace

    sweep = replace(study.sweep, lambda_max={**study.sweep.lambda_max, "standard": float("nan")},
                    censored={**study.sweep.censored, "cancellation": True})
    predicted = {**study.predicted, "cancellation": replace(study.predicted["cancellation"], lambda_max=np.inf)}
    fig = plots.sweep_plot(replace(study, sweep=sweep, predicted=predicted, transparency=None, delay_sweep=None))
    assert len(fig.axes) == 1 and figure_problems(fig) == []
    notes = " | ".join(" ".join(t.get_text().split()) for t in fig.axes[0].get_xticklabels())
    for words in ("none stable", "predicted: no limit", "stable to the sweep's end", "no linear prediction"):
        assert words in notes, (words, notes)
    with pytest.raises(ParameterError, match="no sweep"):
        plots.sweep_plot(replace(study, sweep=None))
    with pytest.raises(ParameterError, match="no delay sweep"):
        plots.delay_plot(replace(study, delay_sweep=None))
