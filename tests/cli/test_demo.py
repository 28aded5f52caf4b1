"""``make demo``: the whole pipeline runs and its report states what the JSON files measured."""

import json
import re
from pathlib import Path

import pytest

import sysid.plots
from cli import demo
from sysid.testbed import DEFAULT_TESTBED
from tests.figure_checks import figure_problems

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FIGURES = ("excitation.png", "fig9-record.png", "fig10-fit.png", "fig11-cancellation.png", "fig12-contact.png",
           "sweep.png", "sweep-delay.png")


def _axes_texts(fig) -> list[dict]:
    """Per axes of ``fig``: its x and y labels, its titles and its legend's entries (None: no legend)."""
    out = []
    for a in fig.axes:
        legend = a.get_legend()
        out.append({"xlabel": a.get_xlabel(), "ylabel": a.get_ylabel(),
                    "title": " ".join(a.get_title(loc) for loc in ("left", "center", "right")).strip(),
                    "legend": None if legend is None else [" ".join(t.get_text().split())
                                                           for t in legend.get_texts()]})
    return out


def _record_figures(monkeypatch) -> dict[str, list[dict]]:
    """file name -> :func:`_axes_texts` of each figure the commands save (a PNG's pixels carry no labels)."""
    saved = {}
    save = sysid.plots.save

    def recording_save(fig, path):
        saved[Path(path).name] = _axes_texts(fig)
        problems[Path(path).name] = figure_problems(fig)
        save(fig, path)

    problems = saved["problems"] = {}

    monkeypatch.setattr(sysid.plots, "save", recording_save)
    return saved


def _check_figures(out: Path, saved: dict[str, list[dict]]) -> None:
    """The demo's figures exist, are PNGs, carry the axes labels and legends they should, and show
    their content (no label over a bar, a labelled line or another label: tests/figure_checks.py)."""
    problems = saved.pop("problems")
    assert sorted(saved) == sorted(FIGURES)  # the plain sweep and the delay sweep draw their figures
    assert problems == {name: [] for name in FIGURES}
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 10_000, name
    for name, axes in saved.items():
        assert all(a["ylabel"] for a in axes), (name, axes)
        assert axes[-1]["xlabel"], name  # the bottom panel names the shared x axis

    model = json.loads((out / "model.json").read_text())
    ver = json.loads((out / "verify.json").read_text())["attenuation"]

    mag, phase, coh = saved["fig10-fit.png"]
    assert mag["ylabel"] == "magnitude |Xm/Ff| [m/N]" and "Fig. 10" in mag["title"]
    assert phase["ylabel"] == "phase of Xm/Ff [deg]" and coh["ylabel"] == "coherence [-]"
    assert coh["xlabel"] == "frequency [Hz]"
    assert all(a["legend"] for a in (mag, phase, coh))
    for entry in ("ETFE (unsmoothed)", "full model", "reduced (cancellation) model"):
        assert entry in mag["legend"], mag["legend"]
    for label, key in (("full-model fit band", "full"), ("reduced-model fit band", "reduced")):
        lo, hi = model[key]["band_hz"]
        assert any(e.startswith(f"{label} {lo:.3g}-{hi:.4g} Hz") for e in mag["legend"]), mag["legend"]
    assert "full model" in phase["legend"] and "coherence" in coh["legend"]

    fig11 = saved["fig11-cancellation.png"]
    assert len(fig11) == 4  # with --loop: the loop gain and its phase below Fig. 11's two panels
    response, attenuation, loop_gain, loop_phase = fig11
    assert response["ylabel"] == "|Xm/Ff| [m/N]" and "Fig. 11" in response["title"]
    assert attenuation["ylabel"].startswith("attenuation |Gf| / |Gf - Ĝf|")
    assert loop_gain["ylabel"].startswith("loop gain") and loop_phase["ylabel"].startswith("phase of")
    assert loop_phase["xlabel"] == "frequency [Hz]"
    lo, hi = ver["band_hz"]
    for panel in (response, attenuation):
        entries = [" ".join(e.split()) for e in panel["legend"]]  # long entries are wrapped
        assert any(e.startswith(f"band of interest {lo:.3g}-{hi:.4g} Hz") for e in entries), entries
        assert f"structural mode {ver['structural_hz']:.4g} Hz" in entries, entries
    assert {"data: raw position", "data: with cancellation", "full model"} <= set(response["legend"])
    assert all(a["legend"] for a in fig11)

    overview, *holds = saved["fig12-contact.png"]
    assert [h["title"].split(",")[0] for h in holds] == ["(b) standard", "(c) cancellation"]
    assert overview["ylabel"] == "slave position - wall [mm]" and "Fig. 12" in overview["title"]
    assert all(h["ylabel"] == "position - wall [µm]" for h in holds)
    assert overview["xlabel"] == holds[-1]["xlabel"] == "time [s]"
    # the paper's comparison: the standard at its limit (floor of the predicted 5.6), cancellation at 3x
    for name, lam in (("standard", 5), ("cancellation", 15)):
        assert f"{name}, λ = {lam}" in overview["legend"], overview["legend"]
    for panel, (name, lam) in zip(holds, (("standard", 5), ("cancellation", 15)), strict=True):
        assert panel["legend"] == [f"{name}, λ = {lam}", "wall (above: in contact)"], panel["legend"]

    (force, position) = saved["fig9-record.png"]
    assert force["ylabel"] == "force Ff [N]" and position["ylabel"] == "motor position xm [mm]"
    assert saved["excitation.png"][0]["xlabel"] == "time [s]"


@pytest.mark.slow
def test_demo_writes_the_figures_and_a_report_that_follows_the_measurements(tmp_path, capsys, monkeypatch):
    saved = _record_figures(monkeypatch)
    demo.main(str(tmp_path))
    _check_figures(tmp_path, saved)
    report = (tmp_path / "report.md").read_text()
    sweep = json.loads((tmp_path / "sweep.json").read_text())
    for comp, lam in sweep["lambda_max"].items():
        if sweep["lambda_max_censored"][comp]:
            row = f"| {comp} (plain fit) | {lam:.1f}+ | "
        else:
            pred = sweep["predicted_lambda_max"][comp]
            row = (f"| {comp} (plain fit) | {lam:.1f} | {'-' if pred is None else f'{pred:.1f}'} | "
                   f"{sweep['failure'][comp]['mode']}")
        assert row in report, row
    delay = json.loads((tmp_path / "sweep-delay.json").read_text())
    for comp, rows in delay["lambda_max_vs_delay"].items():
        assert f"| {comp} | " in report.split("communication delay")[1], comp
        assert len(rows) == len(delay["delay_sweep"]["delays_ms"]) == 5
    assert "## The price at contact" in report
    for comp, fig in sweep["transparency_at_lambda_max"].items():
        assert f"| {fig['lambda']:g} | {fig['force_error_rms']:.0%} |" in report, comp
    for scale in demo.GRIP_STIFFNESS_SCALES:
        d = json.loads((tmp_path / f"sweep-tuned-grip-x{scale:g}.json").read_text())
        tb = json.loads((tmp_path / f"testbed-grip-x{scale:g}.json").read_text())
        assert tb["user"]["stiffness"] == scale * DEFAULT_TESTBED.user.stiffness
        assert f"| x{scale:g} | {d['lambda_max']['standard']:.1f} | {d['lambda_max']['cancellation']:.1f}" in report
    assert "## Transparency" in report and "Warnings from verify" in report
    # The README's tables are this demo's: tools/readme.py writes the same from this report.json as from
    # the one it recorded (README.md itself is checked against the recorded one, tests/test_readme.py).
    from tools import readme

    fresh = readme.sections({"demo": json.loads((tmp_path / "report.json").read_text())})
    recorded = readme.sections(readme.load_inputs())
    for key in ("limits", "grips", "stabilisers", "delays", "pipeline"):
        assert fresh[key] == recorded[key], f"the README's {key} table differs from today's demo: " \
                                            "run python tools/readme.py record-demo demo-out"
    undated = lambda text: re.sub(r"Measured \S+ with", "Measured with", text)  # noqa: E731
    assert undated(fresh["results"]) == undated(recorded["results"])
    # Every verify's warnings are in the report, among them the plain fit's amplification near the
    # 38 Hz antiresonance.
    for name, file in (("plain fit", "verify.json"), ("tuned to loop", "verify-tuned.json")):
        warnings = json.loads((tmp_path / file).read_text())["warnings"]
        for w in warnings:
            assert f"- {name}: {w}" in report
    assert any("amplifies the loop" in w for w in json.loads((tmp_path / "verify.json").read_text())["warnings"])
    # Each file records the command that made it, not the demo's own command line.
    for file, command_name in (("model.json", "fit"), ("verify.json", "verify"), ("filter.json", "export")):
        command = json.loads((tmp_path / file).read_text())["provenance"]["command"]
        assert command.startswith(f"teleid {command_name} {tmp_path}"), command
