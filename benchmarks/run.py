"""``make bench``: the performance figures, each with its target and whether it holds, as one table.

Run as ``.venv/bin/python benchmarks/run.py [--quick] [--out DIR]``. Every command is timed as a whole
process (``subprocess``), the way a user meets it, with the wall time from ``time.perf_counter`` and the
child's own CPU time and peak resident set size from ``os.wait4``'s resource usage. Inputs are made
with teleid itself (``teleid excite`` + ``teleid record``) and cached in ``bench-out/`` (gitignored), so
only the first run pays for the 30-minute recording.

A figure whose command does not exist yet prints "not available" instead of failing. The machine is
shared (2 cores) and other work only ever adds time, so a timed figure is the fastest of several runs
(interleaved with its comparison, so a burst of load hits both sides alike), with the median and the
child's CPU time in the notes; the two ``--help`` figures are medians. The header
prints the load average.

Figures
-------
* ``teleid --help``, ``teleid fit --help``: median wall time of ``HELP_RUNS`` runs, target <= 0.3 s.
* ``teleid fit`` on 3 CSV trials of the paper protocol vs ``benchmarks/baseline_fit.py`` (the plain
  numpy/scipy script): fastest of ``FIT_RUNS`` interleaved runs each; target ratio <= 0.5; both
  results' resonance errors against ``DEFAULT_TESTBED.master_model().resonances_hz()``.
* ``teleid fit`` on 30-minute, 5 kHz, 3-trial HDF5 logs, one a single 1800 s log sweep 200 -> 0.1 Hz
  (``teleid excite --duration 1800`` + ``teleid record``), one the paper's 3 s sweep repeated 600
  times (periodic): wall time <= 8 s, peak RSS <= 1.5 GB each.
* ``teleid fit`` on a rig-size log, 3 trials x 4 s at 40 kHz of a linear chirp 0.5-1000 Hz
  recorded on ``data/testbed-realistic.json`` (velocity sensor, 1.2 ms latency, 400 Hz drive pole),
  and on an accelerometer rig's log, 5 trials x 5 s at 5 kHz of random binary drive recorded on
  ``benchmarks/accelerometer-rig.json`` (a 250 Hz two-mass master held by a hand, an 800 Hz drive
  pole, 2.5 ms of latency, an accelerometer wired with reversed polarity, AC-coupled at 20 Hz and
  rolled off at 300 Hz), each against ``benchmarks/plain_rig_fit.py`` (the plain scipy script: CSV
  read, Welch H1, one least-squares fit of one mode with a delay) on the same CSV trials, the two
  interleaved, fastest of ``RIG_RUNS`` each: target ratio <= ``RIG_RATIO_TARGET`` (1.5). A ratio
  to a reference timed in the same minutes does not move with the machine's speed, which an
  absolute time in seconds did (this 2-core machine's speed varies by up to 1.9x over a day).
* ``teleid run-controller --sweep 1:40:1`` over the five compensators: <= 15 s.
* One 3 s contact simulation through :mod:`sysid.teleoperation.simulate`: >= 50x faster than real time.
* The Python controller's ``step``: median <= 20 us per call; the C header from ``teleid export
  --c-header`` compiled with ``cc -O2``: ns per step over a million steps.
* The coupled (N = 3) C header from ``teleid export`` of an N-axis MODEL.json (the 3-axis-strong
  testbed's structural model, without and with a 1.2 ms latency on every axis), ``cc -O2``: its step
  (3 forces in, 3 predicted positions out) <= 1 us.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

DEFAULT_OUT = ROOT / "bench-out"
BASELINE = Path(__file__).resolve().parent / "baseline_fit.py"
PLAIN_RIG_FIT = Path(__file__).resolve().parent / "plain_rig_fit.py"

HELP_RUNS = 7
FIT_RUNS = 5
SWEEP_RUNS = 2
HELP_TARGET_S = 0.3
FIT_RATIO_TARGET = 0.5
LONG_TARGET_S = 8.0
LONG_RSS_TARGET_B = 1.5e9
SWEEP_TARGET_S = 15.0
REALTIME_TARGET = 50.0
STEP_TARGET_US = 20.0
C_STEPS = 1_000_000
COUPLED_STEP_TARGET_NS = 1000.0
LONG_DURATION_S = 1800.0
RIG_RATIO_TARGET = 1.5
ACCEL_TESTBED = Path(__file__).resolve().parent / "accelerometer-rig.json"
RIG_RUNS = 5
TIMEOUT_S = 300.0

NA = "not available"


# ------------------------------------------------------------------------------------------ data


@dataclass(frozen=True)
class Figure:
    """One row of the table: what was measured, the target, and whether it holds (None: no target
    or not measured)."""

    name: str
    measured: str
    target: str = "-"
    holds: bool | None = None
    note: str = ""


@dataclass(frozen=True)
class Run:
    """A finished child process: wall time [s], its CPU time (user + sys) [s], peak RSS [bytes]."""

    cmd: tuple[str, ...]
    returncode: int
    wall_s: float
    cpu_s: float
    max_rss_b: int
    stdout: str
    stderr: str

    @property
    def ok(self) -> bool:
        return self.returncode == 0

    def failure(self) -> str:
        text = (self.stderr.strip() or self.stdout.strip()).splitlines()
        return f"exit {self.returncode}: {text[-1][:160] if text else ''}"


def teleid_cmd() -> list[str]:
    """The ``teleid`` console script of the running interpreter's environment."""
    script = Path(sys.executable).parent / "teleid"
    if script.exists():
        return [str(script)]
    return [sys.executable, "-c", "from cli.main import cli; cli()"]


# Runs the measured command and reports its resource usage on the file descriptor it is given. The measured
# command must not be spawned by this (possibly large) process: on Linux a vfork'd child inherits the
# parent's peak RSS at exec (exec folds the old address space's high-water mark into the new
# process's ru_maxrss), so a 40 MB command started from an 800 MB pytest process reported 800 MB.
# This launcher is a fresh interpreter of ~10 MB, so what it reports is the command's own peak.
_LAUNCHER = """
import os, sys, time
t0 = time.perf_counter()
fd, cmd = int(sys.argv[1]), sys.argv[2:]
pid = os.posix_spawnp(cmd[0], cmd, os.environ)
_, status, ru = os.wait4(pid, 0)
wall = time.perf_counter() - t0
os.write(fd, f"{wall!r} {ru.ru_utime + ru.ru_stime!r} {ru.ru_maxrss}".encode())
code = os.waitstatus_to_exitcode(status)
sys.exit(code if code >= 0 else 128 - code)
"""


def run_timed(cmd, *, cwd=None, timeout_s: float = TIMEOUT_S) -> Run:
    """Run ``cmd`` as a child process; return its wall time, CPU time and peak RSS.

    The command is started by a small launcher process (``_LAUNCHER``) that times it and reads its
    resource usage with ``os.wait4`` (ru_maxrss in KiB on Linux): the usage of that one command,
    unlike ``RUSAGE_CHILDREN`` (the maximum over every child so far), and not inflated by this
    process's own peak memory. A timeout kills the launcher's whole process group.
    """
    import signal

    cmd = [str(c) for c in cmd]
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err, tempfile.TemporaryFile() as usage:
        fd = usage.fileno()
        proc = subprocess.Popen([sys.executable, "-S", "-c", _LAUNCHER, str(fd), *cmd], stdout=out, stderr=err,
                                stdin=subprocess.DEVNULL, cwd=cwd, pass_fds=(fd,), start_new_session=True)
        timer = threading.Timer(timeout_s, lambda: os.killpg(proc.pid, signal.SIGKILL))
        timer.start()
        try:
            proc.wait()
        finally:
            timer.cancel()
        for f in (out, err, usage):
            f.seek(0)
        stdout = out.read().decode(errors="replace")
        stderr = err.read().decode(errors="replace")
        fields = usage.read().decode().split()
    returncode = proc.returncode
    if len(fields) == 3:
        wall, cpu, rss_kib = float(fields[0]), float(fields[1]), int(fields[2])
        if returncode > 128:  # the launcher's 128 + signal: the command was killed
            returncode = 128 - returncode
    else:  # the launcher itself was killed (timeout) before the command ended
        wall, cpu, rss_kib = float(timeout_s), float("nan"), 0
        returncode = -signal.SIGKILL
    if returncode < 0:
        stderr += f"\nkilled by signal {-returncode} (timeout {timeout_s:g} s?)"
    return Run(tuple(cmd), returncode, wall, cpu, rss_kib * 1024, stdout, stderr)


def command_available(name: str) -> bool:
    """True when ``teleid NAME --help`` succeeds (the command's module has landed)."""
    return run_timed([*teleid_cmd(), name, "--help"], timeout_s=60).ok


def paper_log(out: Path, *, duration_s: float = 3.0, name: str = "paper", seed: int = 1) -> Path:
    """3 trials of the paper protocol on the default testbed, made with ``teleid excite`` and
    ``teleid record`` (cached: reused when present)."""
    log = out / f"{name}.h5"
    if log.exists():
        return log
    sweep = out / f"{name}-sweep.h5"
    tele = teleid_cmd()
    for cmd in (
        [*tele, "excite", "--duration", str(duration_s), "-o", sweep, "--force"],
        [*tele, "record", "-e", sweep, "-o", log, "--trials", "3", "--seed", str(seed), "--force"],
    ):
        r = run_timed(cmd, timeout_s=600)
        if not r.ok:
            raise RuntimeError(f"making {log}: {' '.join(r.cmd)}: {r.failure()}")
    return log


def csv_trials(log: Path, out: Path) -> list[Path]:
    """One ``time,force,position`` CSV per trial of ``log`` (sysid.io.logs.write_csv_trial), cached."""
    import numpy as np

    from sysid.io.logs import read_log, write_csv_trial

    rec = read_log([log])
    paths = []
    for i, trial in enumerate(rec.trials):
        path = out / f"{log.stem}-trial{i + 1}.csv"
        if not path.exists():
            t = np.arange(len(trial.force)) / rec.sample_rate_hz
            write_csv_trial(path, t, trial.force, trial.output, output_kind=rec.output_kind)
        paths.append(path)
    return paths


def truth_hz() -> list[float]:
    from sysid.testbed import DEFAULT_TESTBED

    return DEFAULT_TESTBED.master_model().resonances_hz()


def resonance_errors(found_hz, truth) -> str:
    """'bio +0.3 %, struct -1.2 %' (relative errors of the full model's two resonances)."""
    found = sorted(float(f) for f in (found_hz or []))
    if len(found) != len(truth):
        return f"{len(found)} resonances {', '.join(f'{f:.1f}' for f in found)} Hz (truth has {len(truth)})"
    parts = [f"{label} {f:.2f} Hz ({100 * (f - t) / t:+.1f} %)" for label, f, t in zip(("bio", "struct"), found, truth)]
    return ", ".join(parts)


def parameter_errors(params) -> str:
    """'worst parameter motor_mass +75 %' against the testbed's true full model."""
    from sysid.testbed import DEFAULT_TESTBED

    truth = DEFAULT_TESTBED.master_model().parameters()
    try:
        errs = {k: (float(params[k]) - v) / v for k, v in truth.items()}
    except (KeyError, TypeError, ValueError):
        return "parameters missing"
    worst = max(errs, key=lambda k: abs(errs[k]))
    return f"worst parameter {worst} {100 * errs[worst]:+.1f} %"


def median(values) -> float:
    return float(statistics.median(values))


def spread(runs: list[Run]) -> str:
    """'fastest of 5, median 2.31 s, CPU 2.02 s' for the note of a best-of-N figure."""
    return (f"fastest of {len(runs)}, median {median(r.wall_s for r in runs):.2f} s, "
            f"CPU {min(r.cpu_s for r in runs):.2f} s")


# --------------------------------------------------------------------------------------- figures


def compiled() -> str:
    """Byte-compile teleid's sources before anything is timed, as any Python does on a command's
    first run: where the environment forbids writing the cache (PYTHONDONTWRITEBYTECODE, set on
    some CI images and sandboxes), every timed process would otherwise compile its 40 modules again
    (0.15-0.2 s of a fit), which no user's second run pays."""
    import compileall

    ok = all(compileall.compile_dir(ROOT / d, quiet=1) for d in ("sysid", "cli"))
    flag = " (PYTHONDONTWRITEBYTECODE is set here)" if os.environ.get("PYTHONDONTWRITEBYTECODE") else ""
    return f"bytecode of sysid/ and cli/ compiled first{flag}" + ("" if ok else ": compileall reported errors")


def fig_help() -> list[Figure]:
    rows = []
    tele = teleid_cmd()
    for args in (["--help"], ["fit", "--help"]):
        label = "teleid " + " ".join(args)
        run_timed([*tele, *args])  # warm the byte-code cache
        runs = [run_timed([*tele, *args]) for _ in range(HELP_RUNS)]
        if not all(r.ok for r in runs):
            rows.append(Figure(label, NA, f"<= {HELP_TARGET_S} s", None, runs[0].failure()))
            continue
        t = median(r.wall_s for r in runs)
        rows.append(Figure(label, f"{t:.3f} s", f"<= {HELP_TARGET_S} s", t <= HELP_TARGET_S,
                           f"median of {HELP_RUNS}; min {min(r.wall_s for r in runs):.3f} s"))
    return rows


def fit_command(inputs, model: Path, extra=()) -> list[str]:
    return [*teleid_cmd(), "fit", *map(str, inputs), "-o", str(model), "--force", *extra]


def fig_fit_vs_baseline(out: Path, csvs: list[Path], *, fit_ok: bool,
                        runs: int = FIT_RUNS) -> tuple[list[Figure], Path | None]:
    truth = truth_hz()
    base_json = out / "baseline-model.json"
    model_json = out / "paper-model.json"
    base_cmd = [sys.executable, str(BASELINE), *map(str, csvs), "-o", str(base_json)]
    fit_cmd = fit_command(csvs, model_json)
    base_runs, fit_runs = [], []
    for i in range(runs + 1):  # the first round warms caches and is not counted
        b = run_timed(base_cmd)
        if not b.ok:
            raise RuntimeError(f"baseline failed: {b.failure()}")
        f = run_timed(fit_cmd) if fit_ok else None
        if i:
            base_runs.append(b)
            if f is not None:
                fit_runs.append(f)
    tb = min(r.wall_s for r in base_runs)
    base = json.loads(base_json.read_text())
    rows = [Figure("baseline_fit.py, 3 CSV trials", f"{tb:.2f} s", "-", None, spread(base_runs))]
    model_path = None
    if not fit_ok:
        rows.insert(0, Figure("teleid fit, 3 CSV trials", NA, f"<= {FIT_RATIO_TARGET} x baseline", None,
                              "cli/fit.py not there"))
    elif not all(r.ok for r in fit_runs):
        bad = next(r for r in fit_runs if not r.ok)
        rows.insert(0, Figure("teleid fit, 3 CSV trials", "failed", f"<= {FIT_RATIO_TARGET} x baseline", False,
                              bad.failure()))
    else:
        tf = min(r.wall_s for r in fit_runs)
        ratio = tf / tb
        rows.insert(0, Figure("teleid fit, 3 CSV trials", f"{tf:.2f} s", "-", None, spread(fit_runs)))
        cpu_ratio = min(r.cpu_s for r in fit_runs) / min(r.cpu_s for r in base_runs)
        med_ratio = median(r.wall_s for r in fit_runs) / median(r.wall_s for r in base_runs)
        rows.append(Figure("fit / baseline time ratio", f"{ratio:.2f}", f"<= {FIT_RATIO_TARGET}",
                           ratio <= FIT_RATIO_TARGET,
                           f"fastest wall times; ratio of medians {med_ratio:.2f}, of CPU times {cpu_ratio:.2f}"))
        model = json.loads(model_json.read_text())
        full = model.get("full") or {}
        rows.append(Figure("teleid fit resonance errors", resonance_errors(full.get("resonances_hz"), truth), "-", None,
                           f"{parameter_errors(full.get('parameters'))}; "
                           f"reduced {(model.get('reduced') or {}).get('resonance_hz', float('nan')):.2f} Hz"))
        model_path = model_json
    rows += import_floor(runs)
    rows.append(Figure("baseline resonance errors", resonance_errors(base["full"]["resonances_hz"], truth), "-", None,
                       f"{parameter_errors(base['full']['parameters'])}; "
                       f"reduced {base['reduced']['resonance_hz']:.2f} Hz"))
    return rows, model_path


def repeated_sweep_log(out: Path) -> Path:
    """30 minutes of the paper's 3 s sweep played back to back (600 periods), 3 trials, one HDF5 log,
    made with sysid.simulated_rig.simulate_master and sysid.io.logs.write_log (cached)."""
    log = out / "long-30min-repeated.h5"
    if log.exists():
        return log
    import numpy as np

    from sysid.identification.excitation import SweepDesign, swept_sine
    from sysid.io.logs import write_log
    from sysid.io.provenance import provenance
    from sysid.simulated_rig import simulate_master
    from sysid.testbed import DEFAULT_TESTBED

    exc = swept_sine(SweepDesign())
    repeats = round(LONG_DURATION_S / SweepDesign().duration_s)
    rng = np.random.default_rng(3)
    trials = {}
    for i in range(3):  # one trial at a time keeps the generator's memory to one record
        force = np.tile(exc.force_n, repeats)
        trials[f"trial-{i + 1:03d}"] = (force, simulate_master(DEFAULT_TESTBED, force, exc.sample_rate_hz, rng=rng))
    write_log(log, trials, sample_rate_hz=exc.sample_rate_hz,
              attrs=provenance("benchmarks/run.py", note=f"paper sweep repeated {repeats} times"))
    return log


def import_floor(runs: int) -> list[Figure]:
    """What a process pays before any work: importing numpy + scipy.optimize, with and without
    scipy.signal (the baseline needs both; a fit that avoids scipy.signal saves the difference)."""
    rows = []
    for mods in ("numpy, scipy.optimize", "numpy, scipy.optimize, scipy.signal"):
        rs = [run_timed([sys.executable, "-c", f"import {mods}"]) for _ in range(runs)]
        rows.append(Figure(f"  import floor: {mods}", f"{min(r.wall_s for r in rs):.2f} s", "-", None,
                           "python -c 'import ...'; " + spread(rs)))
    return rows


def fig_long(out: Path, *, fit_ok: bool) -> list[Figure]:
    """``teleid fit`` on two 30-minute logs: one 1800 s log sweep (teleid excite + record) and the
    paper's 3 s sweep repeated 600 times (a periodic excitation, averaged per period)."""
    rows = []
    cases = (
        ("log sweep 200->0.1 Hz over 1800 s", "log sweep",
         lambda: paper_log(out, duration_s=LONG_DURATION_S, name="long-30min")),
        ("paper sweep x 600 (periodic)", "sweep x 600", lambda: repeated_sweep_log(out)),
    )
    for what, short, make in cases:
        label_t = f"teleid fit, 30 min x 3 trials HDF5: {what}"
        label_m = f"  peak RSS of that fit ({short})"
        if not fit_ok:
            rows += [Figure(label_t, NA, f"<= {LONG_TARGET_S:g} s"), Figure(label_m, NA, "<= 1.5 GB")]
            continue
        log = make()
        r = run_timed(fit_command([log], out / f"{log.stem}-model.json"))
        rss = Figure(label_m, f"{r.max_rss_b / 1e9:.2f} GB", "<= 1.5 GB", r.max_rss_b <= LONG_RSS_TARGET_B,
                     f"the log's arrays: 3 x 2 x 9e6 float64 = {3 * 2 * 9e6 * 8 / 1e9:.2f} GB")
        if not r.ok:
            rows += [Figure(label_t, "failed", f"<= {LONG_TARGET_S:g} s", False,
                            f"after {r.wall_s:.1f} s: {r.failure()}"), rss]
            continue
        model = json.loads((out / f"{log.stem}-model.json").read_text())
        res = resonance_errors((model.get("full") or {}).get("resonances_hz"), truth_hz())
        rows += [Figure(label_t, f"{r.wall_s:.2f} s", f"<= {LONG_TARGET_S:g} s", r.wall_s <= LONG_TARGET_S,
                        f"CPU {r.cpu_s:.2f} s; {res}"), rss]
    return rows


def rig_log(out: Path) -> Path:
    """The rig-size log: ``teleid excite`` (linear chirp 0.5-1000 Hz, 4 s at 40 kHz) played on the
    realistic testbed by ``teleid record`` (3 trials), cached."""
    log = out / "rig-40khz.h5"
    if log.exists():
        return log
    exc = out / "rig-40khz-excitation.h5"
    for cmd in ([*teleid_cmd(), "excite", "-o", exc, "--rate", "40000", "--duration", "4", "--shape", "linear",
                 "--f-start", "0.5", "--f-stop", "1000", "--force"],
                [*teleid_cmd(), "record", "-e", exc, "-o", log, "--testbed", ROOT / "data" / "testbed-realistic.json",
                 "--trials", "3", "--seed", "1", "--force"]):
        r = run_timed(cmd)
        if not r.ok:
            raise RuntimeError(f"making the rig log: {r.failure()}")
    return log


def fit_against_plain(label: str, log: Path, out: Path, describe) -> list[Figure]:
    """``teleid fit`` and ``benchmarks/plain_rig_fit.py`` on the same CSV trials of ``log``
    (:func:`csv_trials`), interleaved, RIG_RUNS counted rounds after a warm-up round: the ratio of
    the fastest times against RIG_RATIO_TARGET, with ``describe`` (the written model's reduced
    section -> words) and the plain script's result in the notes."""
    target = f"<= {RIG_RATIO_TARGET:g} x plain"
    csvs = csv_trials(log, out)
    model, plain_json = out / f"{log.stem}-model.json", out / f"{log.stem}-plain.json"
    fit_cmd = fit_command(csvs, model)
    plain_cmd = [sys.executable, str(PLAIN_RIG_FIT), *map(str, csvs), "-o", str(plain_json)]
    fits, plains = [], []
    for i in range(RIG_RUNS + 1):  # the first round warms caches and is not counted
        p, f = run_timed(plain_cmd), run_timed(fit_cmd)
        if i:
            plains.append(p)
            fits.append(f)
    bad = [r for r in plains + fits if not r.ok]
    if bad:
        return [Figure(label, "failed", target, False, bad[0].failure())]
    tf, tp = min(r.wall_s for r in fits), min(r.wall_s for r in plains)
    ratio = tf / tp
    red = json.loads(model.read_text()).get("reduced") or {}
    ref = json.loads(plain_json.read_text())
    cpu = min(r.cpu_s for r in fits) / min(r.cpu_s for r in plains)
    return [Figure(label, f"{tf:.2f} s vs {tp:.2f} s = {ratio:.2f} x", target, ratio <= RIG_RATIO_TARGET,
                   f"teleid {spread(fits)}; plain {spread(plains)}; CPU ratio {cpu:.2f}; teleid: {describe(red)}; "
                   f"plain: {ref['resonance_hz']:.1f} Hz, delay {1e3 * ref['delay_s']:.3f} ms")]


def fig_rig(out: Path, *, fit_ok: bool) -> list[Figure]:
    """``teleid fit`` on the rig-size log against the plain script, whole processes."""
    label = "teleid fit / plain script, rig-size log: 3 x 4 s at 40 kHz, velocity, 1.2 ms"
    if not fit_ok:
        return [Figure(label, NA, f"<= {RIG_RATIO_TARGET:g} x plain")]
    return fit_against_plain(label, rig_log(out), out, lambda red: (
        f"delay {1e3 * (red.get('delay_s') or float('nan')):.3f} ms (1.2), drive pole "
        f"{red.get('drive_pole_hz') or float('nan'):.0f} Hz (400), verdict "
        f"{(red.get('quality') or {}).get('verdict')}"))


def accel_log(out: Path) -> Path:
    """The accelerometer rig's log: ``teleid excite`` (random binary, a new sign every sample, 5 s at
    5 kHz) played on ``benchmarks/accelerometer-rig.json`` by ``teleid record`` (5 trials), cached."""
    log = out / "accelerometer-5khz.h5"
    if log.exists():
        return log
    exc = out / "accelerometer-5khz-excitation.h5"
    for cmd in ([*teleid_cmd(), "excite", "-o", exc, "--rate", "5000", "--duration", "5", "--shape", "binary",
                 "--f-start", "1", "--f-stop", "2000", "--hold", "1", "--force"],
                [*teleid_cmd(), "record", "-e", exc, "-o", log, "--testbed", ACCEL_TESTBED, "--trials", "5",
                 "--seed", "1", "--force"]):
        r = run_timed(cmd)
        if not r.ok:
            raise RuntimeError(f"making the accelerometer log: {r.failure()}")
    return log


def fig_accel(out: Path, *, fit_ok: bool) -> list[Figure]:
    """``teleid fit`` on the accelerometer rig's log against the plain script, whole processes."""
    label = "teleid fit / plain script, accelerometer rig: 5 x 5 s at 5 kHz, polarity -1, 2.5 ms"
    if not fit_ok:
        return [Figure(label, NA, f"<= {RIG_RATIO_TARGET:g} x plain")]
    return fit_against_plain(label, accel_log(out), out, lambda red: (
        f"polarity {red.get('polarity')} (-1), delay {1e3 * (red.get('delay_s') or float('nan')):.2f} ms (2.5), "
        f"resonance {red.get('resonance_hz') or float('nan'):.1f} Hz (250), verdict "
        f"{(red.get('quality') or {}).get('verdict')}"))


def filter_file(out: Path, model: Path | None) -> tuple[Path | None, Path | None, str]:
    """FILTER.json and C header from ``teleid export`` of ``model`` (teleid fit's output), or, when
    the fit is not available, of a hand-made MODEL.json holding the baseline's reduced model."""
    note = ""
    if model is None:
        from sysid.io.model_file import model_dict
        from sysid.models import ReducedModel

        base = json.loads((out / "baseline-model.json").read_text())
        p = base["reduced"]["parameters"]
        model = out / "baseline-reduced-model.json"
        model.write_text(json.dumps(model_dict(None, ReducedModel(p["mass"], p["damping"], p["stiffness"]),
                                               sample_rate_hz=5000.0)))
        note = "model: the baseline's reduced fit (teleid fit not available)"
    filt, header = out / "filter.json", out / "cancel.h"
    r = run_timed([*teleid_cmd(), "export", model, "-o", filt, "--c-header", header, "--prefix", "teleid_cancel",
                   "--force"])
    if not r.ok:
        return None, None, f"teleid export: {r.failure()}"
    return filt, header, note


def fig_sweep(out: Path, filt: Path | None) -> list[Figure]:
    """``run-controller --sweep 1:40:1`` over the paper's five compensators, and over all seven."""
    from sysid.teleoperation.compensators import COMPENSATORS, LINEAR_COMPENSATORS

    rows = []
    for names in (LINEAR_COMPENSATORS, COMPENSATORS):
        rows += _sweep_row(out, filt, names)
    return rows


def _sweep_row(out: Path, filt: Path | None, names) -> list[Figure]:
    label = f"teleid run-controller --sweep 1:40:1, {len(names)} compensators"
    target = f"<= {SWEEP_TARGET_S:g} s"
    if not command_available("run-controller"):
        return [Figure(label, NA, target, None, "cli/run_controller.py not there")]
    cmd = [*teleid_cmd(), "run-controller", "--sweep", "1:40:1", "--compensators", ",".join(names),
           "--json", out / "sweep.json", "--force"]
    if filt is not None:
        cmd += ["--filter", filt]
    runs = [run_timed(cmd, timeout_s=TIMEOUT_S) for _ in range(SWEEP_RUNS)]
    bad = [r for r in runs if not r.ok]
    if bad:
        return [Figure(label, "failed", target, False, bad[0].failure())]
    r = min(runs, key=lambda r: r.wall_s)
    note = spread(runs)
    try:
        lam = json.loads((out / "sweep.json").read_text()).get("lambda_max", {})
        note += "; lambda_max " + ", ".join(f"{k} {v:g}" for k, v in lam.items() if isinstance(v, (int, float)))
    except (OSError, ValueError, AttributeError):
        pass
    return [Figure(label, f"{r.wall_s:.2f} s", target, r.wall_s <= SWEEP_TARGET_S, note)]


def _api():
    """benchmarks/api.py, whether this file runs as a script (benchmarks/ on sys.path) or a module."""
    try:
        from benchmarks import api
    except ImportError:
        import api  # run as a script: benchmarks/ is sys.path[0]
    return api


def _timed_in_process(run, reps: int) -> tuple[list[float], list[float]]:
    """Wall and CPU times [s] of ``reps`` calls of ``run()``, after one warm-up call (imports,
    first-call set-up)."""
    run()
    times, cpu = [], []
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.process_time()
        run()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return times, cpu


def fig_contact(filt: Path | None) -> list[Figure]:
    """One 3 s contact simulation in this process, through sysid.teleoperation.simulate's API."""
    label, target = "3 s contact simulation, speed vs real time", f">= {REALTIME_TARGET:g} x"
    api = _api()
    sim = api.contact_simulation(filt)
    if sim is None:
        return [Figure(label, NA, target, None, "sysid/teleoperation/simulate.py not there (or no known entry point)")]
    run, what = sim
    times, cpu = _timed_in_process(run, 5)
    t = min(times)
    speed = 3.0 / t
    return [Figure(label, f"{speed:.1f} x ({1e3 * t:.0f} ms)", target, speed >= REALTIME_TARGET,
                   f"fastest of 5, median {1e3 * median(times):.0f} ms, CPU {1e3 * min(cpu):.0f} ms = "
                   f"{1e6 * min(cpu) / 15000:.1f} us per 5 kHz tick; {what}")]


def fig_contact_batch(filt: Path | None) -> list[Figure]:
    """Context for the single-run figure: the same 3 s run inside a batch, per run."""
    api = _api()
    made = api.contact_batch(filt)
    if made is None:
        return []
    run, what = made
    times, cpu = _timed_in_process(run, 3)
    n = 40
    t = min(times)
    return [Figure("  the same run in a batch of 40, per run", f"{3.0 * n / t:.0f} x ({1e3 * t / n:.0f} ms)", "-", None,
                   f"fastest of 3, CPU {1e3 * min(cpu):.0f} ms for {n} runs; {what}")]


def fig_step(filt: Path | None) -> list[Figure]:
    """The Python controller's step, one row per compensator."""
    from sysid.teleoperation.compensators import COMPENSATORS

    api = _api()
    rows = []
    for name in COMPENSATORS:
        label, target = f"Python controller step, {name}", f"<= {STEP_TARGET_US:g} us"
        step, what = api.controller_stepper(filt, name)
        n, reps = 2000, 15
        per = []
        for _ in range(reps):
            t0 = time.perf_counter()
            for _ in range(n):
                step()
            per.append((time.perf_counter() - t0) / n)
        us = 1e6 * median(per)
        rows.append(Figure(label, f"{us:.1f} us", target, us <= STEP_TARGET_US,
                           f"median over {reps} blocks of {n} calls; {what}"))
    return rows


C_DRIVER = r"""
#include <stdio.h>
#include <time.h>
#include "cancel.h"

int main(void)
{
    enum { N = %d, REPS = 7 };
    static double force[1024];
    volatile double sink = 0.0;
    double best = 1e30;
    unsigned s = 12345u;
    for (int i = 0; i < 1024; ++i) {
        s = 1664525u * s + 1013904223u;
        force[i] = ((double)(s >> 8) / 16777216.0 - 0.5) * 2.0;
    }
    for (int r = 0; r < REPS; ++r) {
        teleid_cancel_t f;
        struct timespec t0, t1;
        double acc = 0.0;
        teleid_cancel_init(&f);
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (long k = 0; k < N; ++k) {
            acc += teleid_cancel_step(&f, force[k & 1023]);
        }
        clock_gettime(CLOCK_MONOTONIC, &t1);
        sink += acc;
        double ns = ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / N;
        if (ns < best) best = ns;
    }
    printf("%%.3f\n", best);
    return sink == 12345.678 ? 1 : 0;
}
"""


def fig_c_filter(header: Path | None, note: str) -> list[Figure]:
    label = "exported C filter step (cc -O2)"
    cc = shutil.which("cc")
    if header is None or cc is None:
        return [Figure(label, NA, "print ns", None, note or "no C compiler")]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        shutil.copy(header, tmp / "cancel.h")
        (tmp / "driver.c").write_text(C_DRIVER % C_STEPS)
        build = run_timed([cc, "-O2", "-std=c99", "-D_POSIX_C_SOURCE=199309L", "-o", tmp / "driver", tmp / "driver.c"])
        if not build.ok:
            return [Figure(label, "failed", "print ns", None, "cc: " + build.failure())]
        r = run_timed([tmp / "driver"])
    if not r.ok:
        return [Figure(label, "failed", "print ns", None, r.failure())]
    ns = float(r.stdout.strip())
    return [Figure(label, f"{ns:.2f} ns", "print ns", None,
                   f"best of 7 x {C_STEPS:,} steps, data-dependent input; {note}".rstrip("; "))]


COUPLED_C_DRIVER = r"""
#include <stdio.h>
#include <time.h>
#include "cancel3.h"

int main(void)
{
    enum { N = %d, REPS = 7 };
    static double force[1024][3];
    volatile double sink = 0.0;
    double best = 1e30;
    unsigned s = 12345u;
    for (int i = 0; i < 1024; ++i) {
        for (int j = 0; j < 3; ++j) {
            s = 1664525u * s + 1013904223u;
            force[i][j] = ((double)(s >> 8) / 16777216.0 - 0.5) * 2.0;
        }
    }
    for (int r = 0; r < REPS; ++r) {
        cancel3_t f;
        struct timespec t0, t1;
        double acc = 0.0, x_hat[3];
        cancel3_init(&f);
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (long k = 0; k < N; ++k) {
            cancel3_step(&f, force[k & 1023], x_hat);
            acc += x_hat[0] + x_hat[1] + x_hat[2];
        }
        clock_gettime(CLOCK_MONOTONIC, &t1);
        sink += acc;
        double ns = ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / N;
        if (ns < best) best = ns;
    }
    printf("%%.3f\n", best);
    return sink == 12345.678 ? 1 : 0;
}
"""


def coupled_header(out: Path, delay_s: float) -> tuple[Path | None, str]:
    """The C header ``teleid export`` writes of an N-axis MODEL.json: the 3-axis-strong testbed's
    structural model with ``delay_s`` on every axis; (header, its state count) or (None, why not)."""
    from sysid.cancellation.coupled_filter import structural_model
    from sysid.coupled_testbed import BUNDLED_COUPLED_TESTBEDS
    from sysid.io.model_file import coupled_model_dict

    tb = BUNDLED_COUPLED_TESTBEDS["3-axis-strong"]
    model = out / f"coupled-model-{delay_s * 1e3:g}ms.json"
    d = coupled_model_dict(structural_model(tb.master_model(), 3), sample_rate_hz=tb.loop.rate_hz,
                           delays_s=[delay_s] * 3, verdict="good")
    model.write_text(json.dumps(d))
    header = out / f"cancel3-{delay_s * 1e3:g}ms.h"
    r = run_timed([*teleid_cmd(), "export", model, "-o", out / f"coupled-filter-{delay_s * 1e3:g}ms.json",
                   "--c-header", header, "--prefix", "cancel3", "--force"])
    if not r.ok:
        return None, f"teleid export: {r.failure()}"
    states = json.loads((out / f"coupled-filter-{delay_s * 1e3:g}ms.json").read_text())["state_space"]["A"]
    return header, f"{len(states)} states"


def fig_coupled_c_filter(out: Path, delays_s=(0.0, 0.0012)) -> list[Figure]:
    """The coupled C header's step for N = 3, compiled as fig_c_filter compiles the one-axis header,
    one row per latency on every axis."""
    rows = []
    cc = shutil.which("cc")
    target = f"<= {COUPLED_STEP_TARGET_NS / 1e3:g} us"
    for delay_s in delays_s:
        label = f"coupled C filter step, N = 3, {delay_s * 1e3:g} ms latency per axis (cc -O2)"
        header, what = coupled_header(out, delay_s)
        if header is None or cc is None:
            rows.append(Figure(label, NA, target, None, what if header is None else "no C compiler"))
            continue
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            shutil.copy(header, tmp / "cancel3.h")
            (tmp / "driver.c").write_text(COUPLED_C_DRIVER % C_STEPS)
            build = run_timed([cc, "-O2", "-std=c99", "-D_POSIX_C_SOURCE=199309L", "-o", tmp / "driver",
                               tmp / "driver.c"])
            r = run_timed([tmp / "driver"]) if build.ok else build
        if not r.ok:
            rows.append(Figure(label, "failed", target, None, r.failure()))
            continue
        ns = float(r.stdout.strip())
        rows.append(Figure(label, f"{ns:.1f} ns", target, ns <= COUPLED_STEP_TARGET_NS,
                           f"best of 7 x {C_STEPS:,} steps, data-dependent input; {what}"))
    return rows


# ----------------------------------------------------------------------------------------- table


def table(rows: list[Figure]) -> str:
    mark = {True: "yes", False: "NO", None: "-"}
    head = ("Figure", "Measured", "Target", "Holds", "Notes")
    body = [(r.name, r.measured, r.target, mark[r.holds], r.note) for r in rows]
    widths = [max(len(x[i]) for x in [head, *body]) for i in range(4)]
    lines = []
    for i, row in enumerate([head, *body]):
        lines.append(" | ".join(c.ljust(w) for c, w in zip(row[:4], widths)) + " | " + row[4])
        if i == 0:
            lines.append("-+-".join("-" * w for w in widths) + "-+-" + "-" * 5)
    return "\n".join(lines)


def machine() -> str:
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    return (f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} CPUs, load average {load}, "
            f"Python {sys.version.split()[0]}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="teleid benchmark suite")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="cache and output folder (default bench-out/)")
    ap.add_argument("--skip-long", action="store_true", help="leave out the 30-minute recording")
    args = ap.parse_args(argv)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    print(f"teleid benchmarks: {machine()}", flush=True)

    rows: list[Figure] = []
    print(f"  {compiled()}", flush=True)

    def section(title, fn, *a, **k):
        print(f"  {title} ...", flush=True)
        t0 = time.perf_counter()
        result = fn(*a, **k)
        print(f"    ({time.perf_counter() - t0:.1f} s)", flush=True)
        return result

    rows += section("help", fig_help)
    fit_ok = command_available("fit")
    log = section("paper log", paper_log, out)
    csvs = csv_trials(log, out)
    fit_rows, model = section("fit vs baseline", fig_fit_vs_baseline, out, csvs, fit_ok=fit_ok)
    rows += fit_rows
    rows += section("rig-size log", fig_rig, out, fit_ok=fit_ok)
    rows += section("accelerometer rig", fig_accel, out, fit_ok=fit_ok)
    if not args.skip_long:
        rows += section("30-minute recording", fig_long, out, fit_ok=fit_ok)
    filt, header, note = section("export", filter_file, out, model)
    rows += section("run-controller sweep", fig_sweep, out, filt)
    rows += section("contact simulation", fig_contact, filt)
    rows += section("contact simulation, batch", fig_contact_batch, filt)
    rows += section("controller step", fig_step, filt)
    rows += section("C filter", fig_c_filter, header, note)
    rows += section("coupled C filter", fig_coupled_c_filter, out)

    text = table(rows)
    print()
    print(text)
    (out / "bench.json").write_text(json.dumps({"machine": machine(), "figures": [asdict(r) for r in rows]}, indent=2))
    (out / "bench.txt").write_text(f"{machine()}\n\n{text}\n")
    missed = [r.name.strip() for r in rows if r.holds is False]
    missing = [r.name.strip() for r in rows if r.measured == NA]
    print(f"\n{len(missed)} target(s) missed" + (": " + "; ".join(missed) if missed else "")
          + (f"; not available: {'; '.join(missing)}" if missing else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
