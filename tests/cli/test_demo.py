"""``make demo``: the whole pipeline runs and its report states what the JSON files measured."""

import json

from cli import demo


def test_demo_writes_the_figures_and_a_report_that_follows_the_measurements(tmp_path, capsys):
    demo.main(str(tmp_path))
    for fig in ("fig9-record.png", "fig10-fit.png", "fig11-cancellation.png", "fig12-contact.png"):
        assert (tmp_path / fig).stat().st_size > 10_000, fig
    report = (tmp_path / "report.md").read_text()
    sweep = json.loads((tmp_path / "sweep.json").read_text())
    for comp, lam in sweep["lambda_max"].items():
        fail = sweep["failure"][comp]
        row = f"| {comp} (plain fit) | {lam:.1f} | {sweep['predicted_lambda_max'][comp]:.1f} | {fail['mode']}"
        assert row in report, row
    for scale in demo.GRIP_STIFFNESS_SCALES:
        d = json.loads((tmp_path / f"sweep-tuned-grip-x{scale:g}.json").read_text())
        tb = json.loads((tmp_path / f"testbed-grip-x{scale:g}.json").read_text())
        assert tb["user"]["stiffness"] == scale * json.loads(demo.TESTBED.read_text())["user"]["stiffness"]
        assert f"| x{scale:g} | {d['lambda_max']['standard']:.1f} | {d['lambda_max']['cancellation']:.1f}" in report
    assert "## Transparency" in report and "Warnings from verify" in report
