"""The README's generated sections: written from the code and from measured runs, never by hand.

README.md marks each generated section with a pair of comments::

    <!-- generated: KEY -->
    ...
    <!-- end generated: KEY -->

and this script rewrites what lies between them:

* ``synopsis COMMAND``: the command's synopsis, from click's own parameters (every option, its
  default or metavar, its choices; the required ones without brackets);
* ``pipeline``: the table of the pipeline's steps, the very commands ``make demo`` runs
  (:func:`cli.demo.steps`);
* ``results``, ``limits``, ``grips``, ``stabilisers``, ``delays``: the demo's figures, from its
  ``report.json`` (:func:`cli.demo.report_data`);
* ``timings``: the measured times of ``make test``, ``make test-slow``, ``.ci/run`` and
  ``make demo``.

The demo's figures and the times are this script's recorded inputs, ``tools/readme-inputs.json``,
written by measuring (the test compares README.md with what :func:`render` makes of the committed
inputs and the current code, so neither can drift):

    python tools/readme.py measure         # runs .ci/run and make demo, records both, rewrites README.md
    python tools/readme.py record-demo DIR # records a demo's report.json (no timings), rewrites README.md
    python tools/readme.py update          # rewrites README.md from the recorded inputs and the code
    python tools/readme.py check           # exit 1 when README.md differs from what update would write

Not part of the package (``pyproject.toml`` ships ``sysid`` and ``cli``).
"""

from __future__ import annotations

import datetime
import json
import os
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import click

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
INPUTS = Path(__file__).resolve().parent / "readme-inputs.json"

_SECTION = re.compile(r"(<!-- generated: (?P<key>[^>]+?) -->\n)(?P<body>.*?)(<!-- end generated: (?P=key) -->)",
                      re.DOTALL)

WIDTH = 110  # a synopsis line's width


# ----------------------------------------------------------------------------------------- synopses


def _option_token(opt: click.Option, ctx: click.Context) -> str:
    names = sorted(opt.opts, key=len)
    name = names[0] if names[0].startswith("-") and not names[0].startswith("--") else names[-1]
    if opt.is_flag and opt.secondary_opts:
        return f"{opt.opts[-1]} | {opt.secondary_opts[-1]}"
    if opt.is_flag:
        return name
    if isinstance(opt.type, click.Choice):
        value = "|".join(str(c) for c in opt.type.choices)
    elif opt.metavar is None and opt.default is not None and not isinstance(opt.default, (tuple, list)):
        value = f"{opt.default:g}" if isinstance(opt.default, float) else str(opt.default)
    else:
        value = opt.make_metavar(ctx)
    return f"{name} {value}"


def synopsis(name: str) -> str:
    """``teleid NAME ...``: the arguments and required options, then every other option in the command's
    order (its choices, default or metavar), wrapped at :data:`WIDTH`; hidden options (an old spelling
    kept working) are left out."""
    from cli.main import cli

    cmd = cli.get_command(click.Context(cli), name)
    ctx = click.Context(cmd, info_name=name)
    required, optional = [], []
    for p in cmd.params:
        if isinstance(p, click.Argument):
            required.append(p.make_metavar(ctx))
        elif isinstance(p, click.Option) and not p.hidden and "--help" not in p.opts:
            token = _option_token(p, ctx)
            (required if p.required else optional).append(token if p.required else f"[{token}]")
    tokens = required + optional  # what must be given first, then every option in the command's order
    head = f"teleid {name} "
    lines = textwrap.wrap(" ".join(tokens), WIDTH - len(head), break_long_words=False, break_on_hyphens=False)
    # a wrapped line never splits an option from its value
    return "\n".join((head if i == 0 else " " * len(head)) + line for i, line in enumerate(_rejoin(tokens, lines)))


def _rejoin(tokens: list[str], lines: list[str]) -> list[str]:
    """Lines of whole tokens (textwrap may break inside ``[--band LO HI]``)."""
    out, line = [], ""
    width = max(len(x) for x in lines) if lines else WIDTH
    for token in tokens:
        if line and len(line) + 1 + len(token) > width:
            out.append(line)
            line = token
        else:
            line = f"{line} {token}" if line else token
    if line:
        out.append(line)
    return out


# ----------------------------------------------------------------------------------------- tables


def _num(v, spec: str = ".3g") -> str:
    return "-" if v is None else format(v, spec)


def _lam(limit: dict, spec: str = ".3g") -> str:
    """A simulated limit, bisected to 2 % (three digits): ``16.2``, ``40+`` (stable to the sweep's top),
    ``-`` (none stable)."""
    v = limit["simulated"]
    return "-" if v is None else f"{v:{spec}}{'+' if limit['censored'] else ''}"


def _pct(v) -> str:
    return "-" if v is None else f"{v:.0%}"


def _ms(seconds) -> str:
    return "-" if seconds is None else f"{1e3 * seconds:.2g} ms"


def pipeline_table() -> str:
    from cli.demo import steps

    rows = ["| step | command | paper |", "| --- | --- | --- |"]
    for step in steps():
        if step.readme:
            rows.append(f"| {step.what} | `teleid {' '.join(step.args)}` | {step.paper} |")
    return "\n".join(rows)


def stabilisers_table(demo: dict) -> str:
    s, lam = demo["stabilisers"], demo["transparency_lambda"]
    names = list(s)
    head = "| | " + " | ".join(n.replace("_", " ") for n in names) + " |"
    rows = [head, "| --- |" + " --- |" * len(names)]

    def row(label, cell):
        rows.append(f"| {label} | " + " | ".join(cell(s[n]) for n in names) + " |")

    row("largest stable λ, no delay (predicted)", lambda d: f"{_lam(d)} ({_num(d['predicted'], '.3g')})")
    row("the next gain fails by", lambda d: d["fails_by"] or f"(stable to {d['sweep_top']:g})")
    row(f"force error at λ = {lam:g} / at its largest λ",
        lambda d: f"{_pct(d['force_error_at_lambda'])} / {_pct(d['force_error_at_max'])}")
    row("settling at its largest λ [s]", lambda d: _num(d["settling_at_max_s"], ".2f"))
    row("dissipated at its largest λ [J]", lambda d: _num(d["dissipated_at_max_j"], ".2g"))
    row(f"tracking error at λ = {lam:g} (lag)", lambda d: f"{_pct(d['tracking_error'])} ({_ms(d['tracking_lag_s'])})")
    row(f"high-frequency force displayed at λ = {lam:g}", lambda d: _num(d["displayed_hf_share"], ".2f"))
    return "\n".join(rows)


def delays_table(demo: dict) -> str:
    d = demo["delays"]
    delays = d["delays_ms"]
    rows = [f"Largest stable λ with a communication delay each way ({d['duration_s']:g} s runs; prediction in "
            f"brackets; +: stable to the sweep's top, {d['top']:g}):", "",
            "| | " + " | ".join(f"{x:g} ms" for x in delays) + " |", "| --- |" + " --- |" * len(delays)]
    for comp, values in d["lambda_max"].items():
        pred = {x: p for x, p in d["predicted"].get(comp, [])}
        cells = []
        for (x, lam), censored in zip(values, d["censored"][comp]):
            cell = "-" if lam is None else f"{lam:.1f}{'+' if censored else ''}"
            if x in pred:
                cell += f" ({_num(pred[x], '.3g')})"
            cells.append(cell)
        rows.append(f"| {comp} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def limits_table(demo: dict) -> str:
    lim = demo["limits"]
    names = list(lim)
    rows = ["| | " + " | ".join(names) + " |", "| --- |" + " --- |" * len(names)]
    rows.append("| predicted (linear loop) | " + " | ".join(_num(lim[n]["predicted"]) for n in names) + " |")
    rows.append("| simulated, one-sided wall | " + " | ".join(_lam(lim[n]) for n in names) + " |")
    rows.append("| simulated, two-sided wall | " + " | ".join(_lam(lim[n]["two_sided"]) for n in names) + " |")
    rows.append("| the next gain fails by (one-sided) | "
                + " | ".join(lim[n]["fails_by"] or f"(stable to {lim[n]['sweep_top']:g})" for n in names) + " |")
    return "\n".join(rows)


def grips_table(demo: dict) -> str:
    g = demo["grips"]
    rows = ["| hand stiffness | standard, simulated | tuned cancellation, simulated (predicted) "
            "| the next gain fails by |", "| --- | --- | --- | --- |"]
    for scale, d in g.items():
        c = d["cancellation"]
        rows.append(f"| ×{scale} | {_lam(d['standard'])} | {_lam(c)} ({_num(c['predicted'])}) | "
                    f"{c['fails_by'] or '(stable over the sweep)'} |")
    return "\n".join(rows)


def results_text(demo: dict) -> str:
    i, v = demo["identification"], demo["verify"]
    modes = ", ".join(f"{f:.4g} Hz ({t:.4g})" for f, t in zip(i["resonances_hz"], i["truth_resonances_hz"]))
    plain, tuned = v["plain"]["attenuation"], v["tuned"]["attenuation"]
    lo, hi = i["reduced_band_hz"]
    jlo, jhi = i["judged_band_hz"]
    blo, bhi = plain["band_hz"]
    verdicts = ", ".join(i["verdicts"])
    lines = [
        f"Measured {demo['created']} with `make demo` (the paper's protocol on `data/testbed.json`; the demo's own "
        f"report, `demo-out/report.md`, is regenerated on every run). The verdicts (full model, reduced model, "
        f"reduced model tuned for the loop): {verdicts}.",
        "",
        f"- **Identification** (truth in brackets): resonances {modes}; every mass and stiffness within "
        f"{100 * i['mass_stiffness_error']:.2g} %, the dampings within {100 * i['damping_error']:.2g} %.",
        f"- **Cancellation** (plain fit, reduced model fitted over {lo:.3g}-{hi:.4g} Hz and judged around the mode, "
        f"{jlo:.3g}-{jhi:.3g} Hz): the data-based attenuation at the structural mode is {plain['data_at_mode']:.2g} "
        f"(model-based {plain['model_at_mode']:.2g}; the paper's filter: a factor of three). `verify --loop` judges "
        f"the band where the loop lives ({blo:.2g}-{bhi:.2g} Hz), and warns there (every warning of both fits is in "
        "the demo's report):",
    ]
    lines += [f"  - plain fit: {w}" for w in v["plain"]["warnings"]]
    lines += [f"  - tuned for the loop: {w}" for w in v["tuned"]["warnings"]]
    if plain.get("data_median") is not None and tuned.get("data_median") is not None:
        lines.append(f"  Over that band the median data-based attenuation is {plain['data_median']:.2g} (plain fit) "
                     f"and {tuned['data_median']:.2g} (tuned).")
    return "\n".join(lines)


def timings_text(timings: dict) -> str:
    def t(key):
        rec = timings.get(key)
        return "not measured" if rec is None else f"{rec['s']:.0f} s"

    dates = sorted({rec["measured"] for rec in timings.values()})
    when = dates[-1] if len(dates) == 1 else f"{dates[0]} to {dates[-1]}" if dates else "never"
    loads = sorted({rec["load"] for rec in timings.values() if rec.get("load") is not None})
    load = (f", the machine's 5-minute load average {loads[0]:g}" if len(loads) == 1 else
            f", the machine's 5-minute load average {loads[0]:g}-{loads[-1]:g}" if loads else "")
    return (f"`make test` (the fast tier, both cores) took {t('make test')}, `make test-slow` {t('make test-slow')}, "
            f"`.ci/run` {t('.ci/run')} (each stage's time is printed) and `make demo` {t('make demo')} on this "
            f"shared 2-core machine (measured {when} by `python tools/readme.py measure`{load}; other sessions' "
            "work on the same cores lengthens them).")


# ----------------------------------------------------------------------------------------- README


def sections(inputs: dict) -> dict[str, str]:
    """Every generated section's text, by key."""
    from cli.main import COMMANDS

    out = {f"synopsis {name}": f"```\n{synopsis(name)}\n```" for name in COMMANDS}
    out["pipeline"] = pipeline_table()
    demo = inputs.get("demo")
    if demo is not None:
        out.update({"results": results_text(demo), "limits": limits_table(demo), "grips": grips_table(demo),
                    "stabilisers": stabilisers_table(demo), "delays": delays_table(demo)})
    out["timings"] = timings_text(inputs.get("timings", {}))
    return out


def render(text: str, inputs: dict) -> str:
    """``text`` (a README) with every generated section rewritten; an unknown key is an error."""
    made = sections(inputs)

    def replace(m):
        key = m.group("key")
        if key not in made:
            raise SystemExit(f"README.md: generated section {key!r} is not one tools/readme.py writes")
        return f"{m.group(1)}{made[key]}\n{m.group(4)}"

    return _SECTION.sub(replace, text)


def load_inputs() -> dict:
    return json.loads(INPUTS.read_text()) if INPUTS.exists() else {}


def _save(inputs: dict) -> None:
    INPUTS.write_text(json.dumps(inputs, indent=1) + "\n")  # in the report's order: the tables' columns
    README.write_text(render(README.read_text(), inputs))


def _today() -> str:
    return datetime.datetime.now(datetime.UTC).date().isoformat()


def _measure_ci(inputs: dict) -> None:
    """Run .ci/run, echoing it, and record the stage times it prints ("== make test: 95 s")."""
    proc = subprocess.Popen([str(ROOT / ".ci" / "run")], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    assert proc.stdout is not None
    found = {}
    for line in proc.stdout:
        sys.stdout.write(line)
        m = re.match(r"== (make test|make test-slow|\.ci/run): (\d+) s", line)
        if m:
            found[m.group(1)] = int(m.group(2))
    if proc.wait() != 0:
        raise SystemExit(f".ci/run failed (exit {proc.returncode}): nothing recorded")
    load = round(os.getloadavg()[1], 1)  # the 5-minute load average as .ci/run ends: the machine is shared
    for key, seconds in found.items():
        inputs.setdefault("timings", {})[key] = {"s": seconds, "measured": _today(), "load": load}


def _measure_demo(inputs: dict) -> None:
    t0 = time.perf_counter()
    subprocess.run(["make", "demo"], cwd=ROOT, check=True)
    inputs.setdefault("timings", {})["make demo"] = {"s": round(time.perf_counter() - t0), "measured": _today(),
                                                     "load": round(os.getloadavg()[1], 1)}
    inputs["demo"] = json.loads((ROOT / "demo-out" / "report.json").read_text())


def main(argv: list[str]) -> int:
    command = argv[0] if argv else "check"
    inputs = load_inputs()
    if command == "check":
        if README.read_text() != render(README.read_text(), inputs):
            print("README.md differs from what tools/readme.py writes: run python tools/readme.py update")
            return 1
        return 0
    if command == "record-demo":
        inputs["demo"] = json.loads((Path(argv[1]) / "report.json").read_text())
    elif command == "measure":
        _measure_ci(inputs)
        _measure_demo(inputs)
    elif command != "update":
        print(__doc__)
        return 2
    _save(inputs)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main(sys.argv[1:]))
