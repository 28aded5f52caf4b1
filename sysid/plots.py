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


def excitation_plot(exc):
    """The excitation force against time."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3))
    ax.plot(exc.time_s, exc.force_n, lw=0.5)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("force [N]")
    ax.set_title("Excitation")
    fig.tight_layout()
    return fig


def record_plot(time_s, force_n, position_m):
    """The paper's Fig. 9: swept-sine force input and the motor position response against time."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    a1.plot(time_s, force_n, lw=0.5)
    a1.set_ylabel("force Ff [N]")
    a1.set_title("Swept sine input and master response (paper Fig. 9)")
    a2.plot(time_s, np.asarray(position_m) * 1e3, lw=0.7, color="C1")
    a2.set_ylabel("motor position xm [mm]")
    a2.set_xlabel("time [s]")
    fig.tight_layout()
    return fig
