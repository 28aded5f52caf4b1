"""The file formats written on the fixtures, normalised for comparison across refactors.

``python -m tests.golden.outputs`` rewrites the files in this folder from the current code; the test
``tests/test_formats_unchanged.py`` runs the same commands and compares. Only what legitimately varies
between runs is normalised away: the creation time, the command line and the temporary directory's
name.
"""

from __future__ import annotations

import json
import re
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = Path(__file__).resolve().parent
DATA = ROOT / "data"

# name -> the teleid arguments that write it ({out} is the output directory, {data} data/)
COMMANDS = [
    ("model.json", ["fit", "{data}/paper-testbed.h5", "-o", "{out}/model.json"]),
    ("model-backlash.json", ["fit", "{data}/backlash.h5", "-o", "{out}/model-backlash.json"]),
    ("model-tuned.json", ["fit", "{data}/paper-testbed.h5", "-o", "{out}/model-tuned.json",
                          "--loop", "{data}/testbed.json"]),
    ("filter.json", ["export", "{out}/model.json", "-o", "{out}/filter.json",
                     "--c-header", "{out}/teleid_cancel.h"]),
    ("verify.json", ["verify", "{out}/model.json", "{data}/paper-testbed.h5", "--loop", "{data}/testbed.json",
                     "--json", "{out}/verify.json"]),
    ("sweep.json", ["run-controller", "--testbed", "{data}/testbed.json", "--filter", "{out}/filter.json",
                    "--sweep", "2:30:2", "--json", "{out}/sweep.json"]),
]
FILES = ["model.json", "model-backlash.json", "model-tuned.json", "filter.json", "teleid_cancel.h",
         "verify.json", "sweep.json"]


def run_all(out: Path) -> None:
    from click.testing import CliRunner

    from cli.main import cli

    runner = CliRunner()
    for _, args in COMMANDS:
        argv = [a.format(out=out, data=DATA) for a in args]
        res = runner.invoke(cli, argv, catch_exceptions=False)
        if res.exit_code != 0:
            raise RuntimeError(f"teleid {' '.join(argv)} exited {res.exit_code}: {res.output}")


def _scrub(obj, out: Path):
    if isinstance(obj, dict):
        return {k: ("<varies>" if k in ("created", "command", "model_created") else _scrub(v, out))
                for k, v in obj.items()}
    if isinstance(obj, list):
        return [_scrub(v, out) for v in obj]
    if isinstance(obj, str):
        return obj.replace(str(out), "<out>").replace(str(DATA), "<data>")
    return obj


def normalised(out: Path, name: str):
    """The file as a JSON value (JSON files) or a list of lines (the C header)."""
    text = (out / name).read_text()
    if name.endswith(".json"):
        return _scrub(json.loads(text), out)
    lines = []
    for line in text.splitlines():
        if re.match(r" \* (created|command|model_created): ", line):
            line = line.split(":")[0] + ": <varies>"
        lines.append(line.replace(str(out), "<out>").replace(str(DATA), "<data>"))
    return lines


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        run_all(out)
        for name in FILES:
            value = normalised(out, name)
            (GOLDEN / (name + ".golden.json")).write_text(json.dumps(value, indent=1, sort_keys=True) + "\n")
    print(f"wrote {len(FILES)} golden files to {GOLDEN}", file=sys.stderr)


if __name__ == "__main__":
    main()
