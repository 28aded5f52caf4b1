"""A fitted MODEL.json with its ``quality.verdict`` set by hand, for tests of what comes after the fit.

``teleid export`` refuses a reduced model whose verdict is not ``good``; the tests of the export, the
verify and the controller check those commands, not the fit's verdict, so they mark the fit's models
(whatever the fit wrote) with the verdict they need.
"""

import json
from pathlib import Path


def with_verdict(path: Path, verdict: str = "good") -> Path:
    """Set ``quality.verdict`` of both model sections of the MODEL.json at ``path``; return ``path``."""
    d = json.loads(Path(path).read_text())
    for key in ("full", "reduced"):
        if isinstance(d.get(key), dict):
            quality = d[key].get("quality") or {}
            quality.update(verdict=verdict, reason=quality.get("reason") or "set by the test")
            d[key]["quality"] = quality
    Path(path).write_text(json.dumps(d))
    return Path(path)
