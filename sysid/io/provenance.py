"""What every file teleid writes records about how it was made."""

from __future__ import annotations

import datetime as _dt

from sysid import __version__

__all__ = ["provenance"]


def provenance(command: str, **extra) -> dict:
    """Attributes recording who made a file and how."""
    d = {
        "tool_version": __version__,
        "command": command,
        "created": _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat(),
    }
    d.update({k: v for k, v in extra.items() if v is not None})
    return d

