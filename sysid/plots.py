"""All plotting lives here (the one module that imports matplotlib).

Functions take result objects or arrays, never compute identification results themselves, and return
the figure; the CLI saves it. Axes carry units; Bode plots use log frequency.
"""

from __future__ import annotations

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path) -> None:
    """Save a figure atomically (no half-written PNG if interrupted) and close it."""
    from .files import atomic_path

    plt = _plt()
    with atomic_path(path, force=True) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
