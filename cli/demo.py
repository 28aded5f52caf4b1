"""``make demo``: the whole pipeline on the bundled simulated testbed, with plots and a report.

Runs, in one process, exactly the commands a user would type (they are printed as they run, and
each file records its own as provenance):
excite -> record -> fit (plain, and tuned to the loop) -> verify -> export -> run-controller
(Fig. 12 at one gain, the sweep of stable limits, and the sweep against the communication delay),
then writes ``report.md`` with the tables of limits, of the delay sweep and of the price at contact,
and links to the four paper figures.

Usage: ``python -m cli.demo OUTDIR``
"""

from __future__ import annotations

import json
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from cli.main import cli

GRIP_STIFFNESS_SCALES = (0.5, 2.0)

# The delay sweep: the gains (fine, for the low limits a delayed loop keeps), the delays each way [ms],
# and runs long enough to see a delayed loop's slow growth near its limit.
DELAY_COMPENSATORS = "standard,cancellation,passivity,cancellation+passivity"
DELAY_GAINS, DELAYS_MS, DELAY_DURATION_S = "0.5:25:0.5", "0:20:5", "6"

# The linear compensators, on the wall that also pulls (the linear plant the predicted limits assume).
BILATERAL_COMPENSATORS = "standard,cancellation,damping,command_filter,force_filter"


def _grip_testbed(out: Path, scale: float) -> Path:
    """The bundled testbed with the hand's stiffness scaled (the user changed grip), written to ``out``."""
    from sysid.testbed import DEFAULT_TESTBED

    d = DEFAULT_TESTBED.to_dict()
    d["user"]["stiffness"] *= scale
    d["name"] = f"{d.get('name', 'default')}-grip-x{scale:g}"
    path = out / f"testbed-grip-x{scale:g}.json"
    path.write_text(json.dumps(d, indent=2) + "\n")
    return path


def run(args: list[str]) -> None:
    print("$ teleid " + " ".join(shlex.quote(a) for a in args), flush=True)
    t0 = time.perf_counter()
    try:
        code = cli.main(args=args, prog_name="teleid", standalone_mode=False)
    except SystemExit as exc:  # click's ctx.exit inside a command
        code = exc.code
    if code not in (0, None):
        raise SystemExit(f"demo step failed (exit {code}): teleid {' '.join(args)}")
    print(f"  ({time.perf_counter() - t0:.1f} s)\n", flush=True)


@dataclass(frozen=True)
class Step:
    """One command of the demo: its arguments (file names relative to the output folder), what it
    does and the paper's section; ``readme``: one of the README's pipeline rows (tools/readme.py)."""

    args: tuple[str, ...]
    what: str = ""
    paper: str = ""
    readme: bool = False


# The outputs a step names, by the extensions the commands write (joined to the output folder).
_OUTPUT_SUFFIXES = (".h5", ".csv", ".png", ".json", ".h")


def steps() -> list[Step]:
    """The demo's commands, in order, as a user types them in the output folder."""
    tb = "default"  # the bundled testbed by name (data/testbed.json), as a user types it anywhere
    grips = [Step(("run-controller", "--testbed", f"testbed-grip-x{scale:g}.json", "--filter", "filter-tuned.json",
                   "--compensators", "standard,cancellation", "--sweep", "1:100:1", "--json",
                   f"sweep-tuned-grip-x{scale:g}.json")) for scale in GRIP_STIFFNESS_SCALES]
    return [
        Step(("excite", "-o", "sweep.h5", "--csv", "sweep.csv", "--plot", "excitation.png"),
             "design the excitation", "Sec. 5: 3 s swept sine, 200 -> 0.1 Hz, 5 kHz", True),
        Step(("record", "-e", "sweep.h5", "-o", "log.h5", "--seed", "1", "--plot", "fig9-record.png"),
             "play it on the device (or on the simulated testbed)", "Fig. 9", True),
        Step(("fit", "log.h5", "-o", "model.json", "--etfe-out", "etfe.h5", "--plot", "fig10-fit.png"),
             "ETFE and model fits", "Sec. 5, Fig. 7, 10, Eq. 7", True),
        Step(("fit", "log.h5", "-o", "model-tuned.json", "--loop", tb),
             "the reduced model tuned for the contact loop", "Eq. 6", True),
        Step(("verify", "model.json", "log.h5", "--loop", tb, "-o", "verify.json", "--plot", "fig11-cancellation.png"),
             "attenuation of the internal loop", "Fig. 11, Eq. 6", True),
        Step(("verify", "model-tuned.json", "log.h5", "--loop", tb, "-o", "verify-tuned.json")),
        Step(("export", "model.json", "-o", "filter.json", "--c-header", "teleid_cancel.h"),
             "the cancellation filter for a real-time loop", "Sec. 6 (Tustin)", True),
        Step(("export", "model-tuned.json", "-o", "filter-tuned.json", "--c-header", "teleid_cancel_tuned.h")),
        Step(("testbed", "model.json", "-o", "testbed-fitted.json", "--loop", tb),
             "a simulated testbed of your own device", "Fig. 7a", True),
        # Fig. 12 as the paper compares: the standard controller at its limit, cancellation at three
        # times that (run-controller's default gains without --lambda)
        Step(("run-controller", "--testbed", tb, "--filter", "filter.json", "--compensators", "standard,cancellation",
              "--trace", "trace.h5", "--plot", "fig12-contact.png"),
             "the teleoperator at hard contact (the paper's gains)", "Sec. 6, Fig. 12", True),
        Step(("run-controller", "--testbed", tb, "--filter", "filter.json", "--sweep", "1:40:1", "--json", "sweep.json",
              "--plot", "sweep.png"), "the gain each stabiliser keeps at hard contact", "Sec. 2-3, 6", True),
        Step(("run-controller", "--testbed", tb, "--filter", "filter.json", "--compensators", DELAY_COMPENSATORS,
              "--sweep", DELAY_GAINS, "--delay-sweep", DELAYS_MS, "--duration", DELAY_DURATION_S,
              "--json", "sweep-delay.json", "--plot", "sweep-delay.png"),
             "the gain each stabiliser keeps over a network", "Sec. 2 (communication delay)", True),
        Step(("run-controller", "--testbed", tb, "--filter", "filter-tuned.json", "--compensators",
              "standard,cancellation", "--sweep", "1:200:2", "--json", "sweep-tuned.json")),
        # the linear plant of the predicted limits: a wall that also pulls
        Step(("run-controller", "--wall", "bilateral", "--testbed", tb, "--filter", "filter.json", "--compensators",
              BILATERAL_COMPENSATORS, "--sweep", "1:40:1", "--no-price", "--json", "sweep-bilateral.json")),
        Step(("run-controller", "--wall", "bilateral", "--testbed", tb, "--filter", "filter-tuned.json",
              "--compensators", "cancellation", "--sweep", "1:200:2", "--no-price",
              "--json", "sweep-tuned-bilateral.json")),
        *grips,  # the tuned filter with the hand half and twice as stiff
    ]


def _in(out: Path, args) -> list[str]:
    """A step's arguments with its file names in ``out``."""
    return [str(out / a) if a.endswith(_OUTPUT_SUFFIXES) and "/" not in a else a for a in args]


def main(outdir: str) -> None:
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for scale in GRIP_STIFFNESS_SCALES:
        _grip_testbed(out, scale)
    for step in steps():
        run([*_in(out, step.args), "--force"])
    report = write_report(out, duration_s=time.perf_counter() - t0)
    print(f"demo outputs are in {out.resolve()}/ (report: {report})")


def _study(path: Path) -> dict:
    """A run-controller results file, checked (:func:`sysid.io.study_file.read_study`)."""
    from sysid.io.study_file import read_study

    return read_study(path)


def _load(path: Path) -> dict:
    return json.loads(path.read_text())


def write_report(out: Path, duration_s: float | None = None) -> Path:
    """``report.md`` (the tables below) and ``report.json`` (:func:`report_data`: the same figures,
    which tools/readme.py writes into the README); returns the path of report.md."""
    (out / "report.json").write_text(json.dumps(report_data(out, duration_s), indent=1) + "\n")
    model = _load(out / "model.json")
    tuned = _load(out / "model-tuned.json")
    ver = _load(out / "verify.json")
    ver_t = _load(out / "verify-tuned.json")
    sweep = _study(out / "sweep.json")
    sweep_t = _study(out / "sweep-tuned.json")
    full = model["full"]
    red, red_t = model["reduced"], tuned["reduced"]
    lines = [
        "# teleid demo report",
        "",
        "Pipeline on the bundled simulated testbed (`data/testbed.json`), the paper's protocol:",
        "3 s swept sine 200 -> 0.1 Hz at 5 kHz, 3 trials.",
        "",
        "## Identification (paper Sec. 5)",
        "",
        f"- full model resonances: {', '.join(f'{r:.2f} Hz' for r in full['resonances_hz'])}",
        "- full model parameters: " + ", ".join(f"{k} = {v:.4g}" for k, v in full["parameters"].items()),
        "- reduced model (plain fit): " + ", ".join(f"{k} = {v:.4g}" for k, v in red["parameters"].items())
        + f"; resonance {red['resonance_hz']:.1f} Hz, band {red['band_hz'][0]:.0f}-{red['band_hz'][1]:.0f} Hz",
        "- reduced model (tuned to the loop): " + ", ".join(f"{k} = {v:.4g}" for k, v in red_t["parameters"].items())
        + f"; resonance {red_t['resonance_hz']:.1f} Hz",
        "",
        "## Attenuation of the internal loop (paper Fig. 11)",
        "",
        "| model | band [Hz] | at the mode: data | model | data min | data median | model median |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, v in (("plain fit", ver), ("tuned to loop", ver_t)):
        a = v["attenuation"]
        lines.append(f"| {name} | {a['band_hz'][0]:.3g}-{a['band_hz'][1]:.3g} | {a['data_at_mode']:.2f} | "
                     f"{a['model_at_mode']:.2f} | {a['data_min']:.2f} | {a['data_median']:.2f} | "
                     f"{a['model_median']:.2f} |")
        st = v.get("stability")
        if st:
            lines.append(f"|   stability ({name}) | λ_max {st['lambda_max_standard']:.2f} -> "
                         f"{st['lambda_max_cancellation']:.2f} | ratio {st['ratio']:.2f} | | | | |")
    lines += ["", "## Largest stable force-feedback gain λ at hard contact (µ = 1; paper Sec. 6)", "",
              f"Criterion: {sweep.get('criterion', '')}", "",
              "| compensator | simulated λ_max | predicted λ_max (linear loop) | the next gain fails by |",
              "| --- | --- | --- | --- |"]

    def how(d: dict, comp: str) -> str:
        f = d.get("failure", {}).get(comp)
        if not f:
            return "(stable over the sweep)"
        at = f" at {f['frequency_hz']:.0f} Hz" if f.get("frequency_hz") is not None else ""
        return f"{f['mode']}{at}"

    for comp, lam in sweep["lambda_max"].items():
        censored = "+" if sweep["lambda_max_censored"].get(comp) else ""
        predicted = _fmt(sweep["predicted_lambda_max"].get(comp))
        lines.append(f"| {comp} (plain fit) | {_fmt(lam)}{censored} | {predicted} | {how(sweep, comp)} |")
    if "cancellation" in sweep_t["lambda_max"]:
        lines.append(f"| cancellation (tuned to the loop) | {_fmt(sweep_t['lambda_max']['cancellation'])} | "
                     f"{_fmt(sweep_t['predicted_lambda_max'].get('cancellation'))} | {how(sweep_t, 'cancellation')} |")
    lines += ["", "A failure near the predicted crossing frequency (tens of hertz) is the linear loop's instability;",
              "contact lost at a few hertz is the unilateral wall's make-and-break bounce, which the linear loop",
              "does not model (see `sysid/teleoperation/criterion.py`). + : stable over the whole sweep. The",
              "passivity compensators have no linear prediction (-)."]
    lines += _delay_lines(out) + _price_lines(sweep)
    grips = [(scale, out / f"sweep-tuned-grip-x{scale:g}.json") for scale in GRIP_STIFFNESS_SCALES]
    if all(p.exists() for _, p in grips):
        lines += ["", "### The tuned filter when the user changes grip", "",
                  "The same filter (tuned for the nominal hand) on the testbed with the hand's stiffness scaled:", "",
                  "| hand stiffness | standard simulated | tuned cancellation simulated (x standard) | "
                  "predicted | the next gain fails by |", "| --- | --- | --- | --- | --- |"]
        for scale, p in [(1.0, out / "sweep-tuned.json"), *grips]:
            d = _study(p)
            std, can = d["lambda_max"].get("standard"), d["lambda_max"].get("cancellation")
            ratio = f" ({can / std:.1f}x)" if std and can else ""
            lines.append(f"| x{scale:g} | {_fmt(std)} | {_fmt(can)}{ratio} | "
                         f"{_fmt(d['predicted_lambda_max'].get('cancellation'))} | {how(d, 'cancellation')} |")
    if "transparency" in sweep:
        lines += ["", "## Transparency: the price of each stabiliser at a common λ", "",
                  "Free-space 2 Hz tracking (rms error as a share of the motion, and lag), and the share of the",
                  "slave's contact-force energy above 20 Hz that the controller displays and that the hand feels.", "",
                  "| compensator | tracking rms error | lag [ms] | HF force displayed | HF force felt |",
                  "| --- | --- | --- | --- | --- |"]
        for comp, t in sweep["transparency"].items():
            if not isinstance(t, dict):
                continue
            lines.append(f"| {comp} | {t['tracking_rms_error_ratio']:.1%} | {1e3 * t['tracking_lag_s']:.2f} | "
                         f"{t['displayed_hf_share']:.2f} | {t['felt_hf_share']:.1%} |")
    lines += ["", "## Figures", "",
              "- Fig. 9, swept sine input and master response: `fig9-record.png`",
              "- Fig. 10, ETFE with the full and the reduced model: `fig10-fit.png`",
              "- Fig. 11, raw and cancelled response: `fig11-cancellation.png`",
              "- Fig. 12, slave position at hard contact with and without cancellation: `fig12-contact.png`",
              "- the stable gain of every stabiliser, predicted beside simulated, and its transparency: `sweep.png`",
              "", "Warnings from verify (every verify the demo runs, over its whole band):", ""]
    for name, v in (("plain fit", ver), ("tuned to loop", ver_t)):
        lines += [f"- {name}: {w}" for w in v.get("warnings", [])] or [f"- {name}: none"]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _limit(d: dict, comp: str) -> dict:
    """A compensator's sweep figures: the simulated limit (and whether the sweep's top censors it), the
    prediction and how its first unstable gain failed."""
    f = d.get("failure", {}).get(comp)
    how = None if not f else f["mode"] + (f", {f['frequency_hz']:.0f} Hz" if f.get("frequency_hz") is not None else "")
    return {"simulated": d["lambda_max"].get(comp), "censored": bool(d["lambda_max_censored"].get(comp)),
            "predicted": d["predicted_lambda_max"].get(comp), "fails_by": how, "sweep_top": d["sweep"]["hi"]}


def _stabilisers(sweep: dict) -> dict:
    """Per compensator of the plain sweep: its limit and the price it pays (README "Choosing a stabiliser")."""
    out = {}
    for comp in sweep["lambda_max"]:
        at_lam = sweep.get("transparency_contact", {}).get(comp) or {}
        at_max = sweep.get("transparency_at_lambda_max", {}).get(comp) or {}
        t = sweep.get("transparency", {}).get(comp) or {}
        out[comp] = {**_limit(sweep, comp), "force_error_at_lambda": at_lam.get("force_error_rms"),
                     "force_error_at_max": at_max.get("force_error_rms"), "settling_at_max_s": at_max.get("settling_s"),
                     "dissipated_at_max_j": at_max.get("dissipated_j"),
                     "tracking_error": t.get("tracking_rms_error_ratio"), "tracking_lag_s": t.get("tracking_lag_s"),
                     "displayed_hf_share": t.get("displayed_hf_share")}
    return out


def _identification(out: Path) -> dict:
    """The fit against the testbed's truth: resonances and the parameters' worst relative errors."""
    from sysid.testbed import DEFAULT_TESTBED

    truth = DEFAULT_TESTBED.master_model()
    model, tuned = _load(out / "model.json"), _load(out / "model-tuned.json")
    full = model["full"]
    errors = {k: abs(v / truth.parameters()[k] - 1) for k, v in full["parameters"].items()}
    return {"resonances_hz": full["resonances_hz"], "truth_resonances_hz": list(truth.resonances_hz()),
            "mass_stiffness_error": max(v for k, v in errors.items() if "damping" not in k),
            "damping_error": max(v for k, v in errors.items() if "damping" in k),
            "verdicts": [model["full"]["quality"]["verdict"], model["reduced"]["quality"]["verdict"],
                         tuned["reduced"]["quality"]["verdict"]],
            "reduced_band_hz": model["reduced"]["band_hz"], "judged_band_hz": model["reduced"]["heldout"]["band_hz"]}


def report_data(out: Path, duration_s: float | None = None) -> dict:
    """The demo's figures as data (``report.json``): what tools/readme.py writes into the README."""
    import datetime

    sweep, tuned, bilateral, tuned_bilateral = (_study(out / f"{n}.json") for n in (
        "sweep", "sweep-tuned", "sweep-bilateral", "sweep-tuned-bilateral"))
    ver, ver_t = _load(out / "verify.json"), _load(out / "verify-tuned.json")
    limits = {}
    for name, one, two, comp in (("standard", sweep, bilateral, "standard"),
                                 ("cancellation (plain fit)", sweep, bilateral, "cancellation"),
                                 ("cancellation (`fit --loop`)", tuned, tuned_bilateral, "cancellation"),
                                 ("damping", sweep, bilateral, "damping"),
                                 ("command filter", sweep, bilateral, "command_filter"),
                                 ("force filter", sweep, bilateral, "force_filter")):
        limits[name] = {**_limit(one, comp), "two_sided": _limit(two, comp)}
    delay = _study(out / "sweep-delay.json")
    grip_files = [(1.0, out / "sweep-tuned.json")] + [(scale, out / f"sweep-tuned-grip-x{scale:g}.json")
                                                      for scale in GRIP_STIFFNESS_SCALES]
    grips = {f"{scale:g}": {comp: _limit(_study(path), comp) for comp in ("standard", "cancellation")}
             for scale, path in grip_files}
    return {
        "schema": "teleid-demo-report", "schema_version": 1,
        "created": datetime.datetime.now(datetime.UTC).date().isoformat(),
        "duration_s": duration_s,
        "commands": [" ".join(shlex.quote(a) for a in ("teleid", *step.args)) for step in steps()],
        "identification": _identification(out),
        "verify": {name: {"attenuation": v["attenuation"], "stability": v.get("stability"),
                          "warnings": v.get("warnings", [])} for name, v in (("plain", ver), ("tuned", ver_t))},
        "limits": limits,
        "stabilisers": _stabilisers(sweep),
        "transparency_lambda": sweep.get("transparency_lambda"),
        "delays": {"delays_ms": delay["delay_sweep"]["delays_ms"], "duration_s": delay["scenario"]["duration_s"],
                   "top": delay["sweep"]["hi"], "lambda_max": delay["lambda_max_vs_delay"],
                   "censored": delay["lambda_max_vs_delay_censored"],
                   "predicted": delay["predicted_lambda_max_vs_delay"]},
        "grips": grips,
    }


def _delay_lines(out: Path) -> list[str]:
    """The report's table of the largest stable gain against the communication delay."""
    path = out / "sweep-delay.json"
    if not path.exists():
        return []
    d = _study(path)
    delays = d["delay_sweep"]["delays_ms"]
    lines = ["", "## Largest stable gain with a communication delay (one-sided wall)", "",
             f"Each way between master and slave; runs of {d['scenario']['duration_s']:g} s, gains "
             f"{d['sweep']['lo']:g} to {d['sweep']['hi']:g} in steps of {d['sweep']['step']:g}; simulated, with "
             "the linear loop's prediction in brackets (+: stable to the sweep's top). Plot: `sweep-delay.png`.", "",
             "| compensator | " + " | ".join(f"{x:g} ms" for x in delays) + " |",
             "| --- |" + " --- |" * len(delays)]
    for comp, rows in d["lambda_max_vs_delay"].items():
        pred = {x: p for x, p in d["predicted_lambda_max_vs_delay"].get(comp, [])}
        cens = d["lambda_max_vs_delay_censored"][comp]
        cells = [f"{_fmt(lam)}{'+' if c else ''}" + (f" ({_fmt(pred[x])})" if x in pred else "")
                 for (x, lam), c in zip(rows, cens)]
        lines.append(f"| {comp} | " + " | ".join(cells) + " |")
    return lines


def _price_lines(sweep: dict) -> list[str]:
    """The report's table of what each compensator costs at contact, at the common gain and at its limit."""
    if "transparency_contact" not in sweep:
        return []
    lam = sweep["transparency_lambda"]
    lines = ["", "## The price at contact: what the hand feels against what the slave touches", "",
             "While the hand presses: the rms error of the hand's force against λ times the contact force, relative",
             "to it (0: what the slave touches, scaled; 1: nothing); the settling of the contact force after the",
             "hand's path stops; the energy the passivity controller dissipated over the 2 s run.", "",
             f"| compensator | at λ = {lam:g}: force error | settling [s] | dissipated [J] | at its largest stable "
             "λ: λ | force error | settling [s] | dissipated [J] |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]

    def cells(f):
        if f is None:
            return ["-"] * 3
        return [_pct(f["force_error_rms"]), _fmt(f["settling_s"], ".2f"), _fmt(f["dissipated_j"], ".3g")]

    at_max = sweep.get("transparency_at_lambda_max", {})
    for comp, f in sweep["transparency_contact"].items():
        g = at_max.get(comp)
        lines.append(f"| {comp} | " + " | ".join(cells(f) + [_fmt(None if g is None else g["lambda"], "g")]
                                                    + cells(g)) + " |")
    return lines


def _pct(v) -> str:
    return "-" if v is None else f"{v:.0%}"


def _fmt(v, spec: str = ".1f") -> str:
    if v is None:
        return "-"
    if isinstance(v, (int, float)):
        return format(v, spec)
    return str(v)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "demo-out")
