"""``make demo``: the whole pipeline runs and its report states what the JSON files measured."""

import json

from cli import demo
from sysid.testbed import DEFAULT_TESTBED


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
        assert tb["user"]["stiffness"] == scale * DEFAULT_TESTBED.user.stiffness
        assert f"| x{scale:g} | {d['lambda_max']['standard']:.1f} | {d['lambda_max']['cancellation']:.1f}" in report
    assert "## Transparency" in report and "Warnings from verify" in report
    # Every verify's warnings are in the report, among them the plain fit's amplification near the
    # 38 Hz antiresonance (issue 12: the report said "none" while verify warned).
    for name, file in (("plain fit", "verify.json"), ("tuned to loop", "verify-tuned.json")):
        warnings = json.loads((tmp_path / file).read_text())["warnings"]
        for w in warnings:
            assert f"- {name}: {w}" in report
    assert any("amplifies the loop" in w for w in json.loads((tmp_path / "verify.json").read_text())["warnings"])
    # Each file records the command that made it, not the demo's own command line.
    for file, command_name in (("model.json", "fit"), ("verify.json", "verify"), ("filter.json", "export")):
        command = json.loads((tmp_path / file).read_text())["provenance"]["command"]
        assert command.startswith(f"teleid {command_name} {tmp_path}"), command
