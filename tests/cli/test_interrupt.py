"""All or nothing: a command's outputs land together or not at all; Ctrl-C (SIGINT) before they
landed ends it with one line and exit status 130, leaving none of them; after they landed it exits 0
with every output complete."""

import os
import signal
import subprocess
import sys
import time

import pytest
from click.testing import CliRunner

from cli.main import cli
from tests.conftest import ROOT

MESSAGE = "Interrupted: no output was written."


def test_an_interrupt_during_the_plot_leaves_none_of_the_outputs(tmp_path, monkeypatch):
    """Ctrl-C arriving while the figure is drawn, after the HDF5 file and the CSV table are written:
    none of the three outputs exists afterwards, no temporary file either, and a re-run is not
    refused. (Every command runs in the same all-or-nothing block; excite writes the three kinds of
    output fit does, an HDF5 file, a text file and a figure, in a fraction of its time.)"""
    import sysid.plots

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sysid.plots, "save", interrupted)
    outs = [tmp_path / "sweep.h5", tmp_path / "sweep.csv", tmp_path / "sweep.png"]
    args = ["excite", "-o", str(outs[0]), "--csv", str(outs[1]), "--plot", str(outs[2])]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 130, res.output
    assert res.stderr.strip().splitlines()[-1] == MESSAGE
    assert not any(p.exists() for p in outs) and list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    assert all(p.exists() for p in outs)


def test_an_error_after_the_first_output_leaves_none(tmp_path, monkeypatch):
    import sysid.plots
    from sysid.errors import NumericalError

    def failing(*args, **kwargs):
        raise NumericalError("a plot that cannot be drawn")

    monkeypatch.setattr(sysid.plots, "save", failing)
    outs = [tmp_path / "sweep.h5", tmp_path / "sweep.csv", tmp_path / "sweep.png"]
    res = CliRunner().invoke(cli, ["excite", "-o", str(outs[0]), "--csv", str(outs[1]), "--plot", str(outs[2])])
    assert res.exit_code == 1 and "a plot that cannot be drawn" in res.output
    assert not any(p.exists() for p in outs)


def _interrupt_when_working(args, cwd, label):
    """Start ``teleid ARGS``, send SIGINT once its spinner says the long step has started."""
    env = dict(os.environ, TELEID_PROGRESS="1")
    # A child started from a background job inherits SIGINT ignored, and Python then leaves it ignored
    # (no KeyboardInterrupt): restore the default, as a terminal's foreground job has it.
    proc = subprocess.Popen([sys.executable, "-c", "from cli.main import cli; cli()", *args], cwd=cwd, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    seen = ""
    deadline = time.monotonic() + 120
    os.set_blocking(proc.stderr.fileno(), False)
    while label not in seen:
        assert proc.poll() is None, f"the command ended before its long step: {seen}"
        assert time.monotonic() < deadline, seen
        chunk = proc.stderr.read()
        seen += (chunk or b"").decode(errors="replace")
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=120)
    os.set_blocking(proc.stderr.fileno(), True)
    return proc.returncode, seen + proc.stderr.read().decode(errors="replace")


@pytest.mark.parametrize("command", [pytest.param("record", marks=pytest.mark.slow), "excite"])
def test_sigint_exits_130_and_leaves_no_output(tmp_path, command):
    sweep = tmp_path / "long.h5"
    if command == "record":
        from sysid.identification.excitation import SweepDesign, swept_sine
        from sysid.io.excitation_file import write_excitation

        write_excitation(sweep, swept_sine(SweepDesign(duration_s=300.0)))
        outs = [tmp_path / "log.h5", tmp_path / "fig9.png"]
        args, label = ["record", "-e", str(sweep), "-o", str(outs[0]), "--plot", str(outs[1])], "simulating"
    else:
        outs = [tmp_path / "x.h5", tmp_path / "x.csv"]
        args, label = ["excite", "-o", str(outs[0]), "--csv", str(outs[1]), "--duration", "600"], "writing"
    code, stderr = _interrupt_when_working(args, ROOT, label)
    assert code == 130, stderr
    assert stderr.rstrip().endswith(MESSAGE)
    assert not any(p.exists() for p in outs), [p.name for p in tmp_path.iterdir()]
    assert sorted(p.name for p in tmp_path.iterdir()) == ([sweep.name] if command == "record" else [])



@pytest.mark.slow
def test_sigint_during_the_fit_exits_130_and_leaves_no_model_etfe_or_figure(tmp_path):
    """Ctrl-C while ``fit -o --etfe-out --plot`` runs. A 60 s log fitted with ``--loop``
    keeps the fit's spinner up for seconds (the bundled logs fit in about one, before it shows)."""
    teleid = [sys.executable, "-c", "from cli.main import cli; cli()"]
    sweep, log = tmp_path / "long.h5", tmp_path / "log.h5"
    subprocess.run([*teleid, "excite", "-o", str(sweep), "--duration", "60"], cwd=ROOT, check=True,
                   capture_output=True)
    subprocess.run([*teleid, "record", "-e", str(sweep), "-o", str(log)], cwd=ROOT, check=True, capture_output=True)
    outs = [tmp_path / "m.json", tmp_path / "e.h5", tmp_path / "f.png"]
    args = ["fit", str(log), "--loop", "default", "-o", str(outs[0]), "--etfe-out", str(outs[1]),
            "--plot", str(outs[2])]
    code, stderr = _interrupt_when_working(args, ROOT, "fitting the models")
    assert code == 130, stderr
    assert stderr.rstrip().endswith(MESSAGE)
    assert not any(p.exists() for p in outs), [p.name for p in tmp_path.iterdir()]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([sweep.name, log.name])

# When the interrupt arrives, as a share of a whole run of the same command measured just before.
FIT_FRACTIONS = (0.5, 0.65, 0.8, 0.9, 0.98)


def _complete(paths) -> bool:
    """Every output of ``fit -o --etfe-out --plot`` whole: the JSON parses, the HDF5 file opens with
    its datasets, the PNG ends with its IEND chunk."""
    import json

    import h5py

    model, etfe, png = paths
    json.loads(model.read_text())
    with h5py.File(etfe, "r") as h5:
        assert h5["f_hz"].shape == h5["response"].shape
    return png.read_bytes().endswith(b"IEND\xaeB`\x82")


@pytest.mark.slow
def test_sigint_at_50_to_98_percent_of_a_fit_leaves_all_outputs_or_none(tmp_path):
    """Real SIGINTs sent to ``teleid fit LOG -o --etfe-out --plot`` at several shares of its measured
    run time: each run either exits 130 with the message and leaves nothing (no temporary file
    either), or exits 0 with every output complete (the interrupt came after they landed)."""
    teleid = [sys.executable, "-c", "from cli.main import cli; cli()"]

    def start(d):
        outs = [d / "m.json", d / "e.h5", d / "f.png"]
        args = ["fit", str(ROOT / "data" / "paper-testbed.h5"), "-o", str(outs[0]), "--etfe-out", str(outs[1]),
                "--plot", str(outs[2])]
        proc = subprocess.Popen([*teleid, *args], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        return proc, outs

    whole = tmp_path / "whole"
    whole.mkdir()
    t0 = time.monotonic()
    proc, outs = start(whole)
    _, err = proc.communicate(timeout=300)
    run_s = time.monotonic() - t0
    assert proc.returncode == 0 and _complete(outs), err.decode()
    outcomes = []
    for share in FIT_FRACTIONS:
        d = tmp_path / f"at-{share:g}"
        d.mkdir()
        proc, outs = start(d)
        time.sleep(share * run_s)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=300)
        stderr, left = err.decode(), sorted(p.name for p in d.iterdir())
        if proc.returncode == 130:
            assert stderr.rstrip().endswith(MESSAGE), stderr
            assert left == [], (share, left)
        else:
            assert proc.returncode == 0, (share, proc.returncode, stderr)
            assert left == sorted(p.name for p in outs) and _complete(outs), (share, left)
        outcomes.append((share, proc.returncode))
    print(f"fit run {run_s:.2f} s; SIGINT at share -> exit status: {outcomes}")


def test_the_spinner_shows_only_for_long_steps(monkeypatch, capsys):
    from cli.common import working

    monkeypatch.setenv("TELEID_PROGRESS", "1")
    with working("quick", delay_s=0.5):
        pass
    assert capsys.readouterr().err == ""
    with working("slow step", delay_s=0.05, interval_s=0.02):
        time.sleep(0.3)
    err = capsys.readouterr().err
    assert "slow step" in err and err.endswith("\r")
    monkeypatch.delenv("TELEID_PROGRESS")
    with working("not a terminal", delay_s=0.0, interval_s=0.01):
        time.sleep(0.05)
    assert capsys.readouterr().err == ""
