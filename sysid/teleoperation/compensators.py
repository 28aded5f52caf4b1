"""The compensators the teleoperator can run (paper Sec. 3 and Eq. 5) and their default tunings.

A :class:`Compensation` says what is added to the standard position-force loop; the names in
:data:`COMPENSATORS` (a contract: the CLI and the JSON use them) pick one with its default tuning
(:func:`compensation_for`). This module imports nothing heavy at import time, so the command line
can list the names in its help without loading numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

from sysid.errors import ParameterError

__all__ = ["COMPENSATORS", "LINEAR_COMPENSATORS", "STANDARD", "Compensation", "compensation_for", "butter_ba"]

COMPENSATORS = ("standard", "cancellation", "damping", "command_filter", "force_filter", "passivity",
                "cancellation+passivity")

# The compensators whose largest stable gain the linear loop predicts (the passivity controller is
# a time-varying damper: no transfer function describes it).
LINEAR_COMPENSATORS = COMPENSATORS[:5]


# Documented default tunings of the older stabilisers (paper Sec. 3), see compensation_for().
DEFAULT_DAMPING_NS_PER_M = 5.0


DEFAULT_COMMAND_CUTOFF_HZ = 60.0


DEFAULT_FORCE_CUTOFF_HZ = 60.0


DEFAULT_FILTER_ORDER = 2


@dataclass(frozen=True)
class Compensation:
    """What the controller adds to the standard loop. Filters are (b, a) in powers of z^-1.

    Attributes
    ----------
    cancel_ba : (b, a) or None
        G_hat(z), the exported cancellation filter [m/N] (Eq. 5); None: no cancellation.
    command_filter_ba : (b, a) or None
        K_mu(z), a filter on the slave's position command (Eq. 3); None: K_mu = 1.
    force_filter_ba : (b, a) or None
        K_lam(z), a filter on the fed-back force (Eq. 4); None: K_lam = 1.
    damping : float
        b_d [N s/m], local viscous feedback on the master from the encoder's backward difference
        (Eq. 2).
    passivity : bool
        The time-domain passivity controller at the master's force port (Hannaford and Ryu 2002):
        a damper that dissipates whatever energy the observer sees the loop put out
        (:mod:`sysid.teleoperation.controller`).

    Notes
    -----
    Nothing is checked here: :class:`sysid.teleoperation.controller.ControllerParams` normalises
    and checks the filters once, before a controller runs them.
    """

    cancel_ba: tuple | None = None
    command_filter_ba: tuple | None = None
    force_filter_ba: tuple | None = None
    damping: float = 0.0
    passivity: bool = False


STANDARD = Compensation()  # the standard loop: nothing added (Eq. 1)


def butter_ba(cutoff_hz: float, fs_hz: float, *, order: int = DEFAULT_FILTER_ORDER) -> tuple:
    """Butterworth low-pass (b, a) in powers of z^-1 (bilinear, prewarped at the cutoff)."""
    from scipy.signal import butter

    if not 0 < cutoff_hz < fs_hz / 2:
        raise ParameterError(f"{cutoff_hz=} Hz must be positive and below Nyquist ({fs_hz / 2} Hz)")
    if order < 1 or order > 8:
        raise ParameterError(f"filter {order=} must be 1 to 8")
    b, a = butter(order, cutoff_hz, fs=fs_hz)
    return (b, a)


def compensation_for(
    name: str,
    fs_hz: float,
    *,
    cancel_ba=None,
    damping_ns_per_m: float = DEFAULT_DAMPING_NS_PER_M,
    command_cutoff_hz: float = DEFAULT_COMMAND_CUTOFF_HZ,
    force_cutoff_hz: float = DEFAULT_FORCE_CUTOFF_HZ,
    filter_order: int = DEFAULT_FILTER_ORDER,
) -> Compensation:
    """The :class:`Compensation` of a named compensator, with its default tuning.

    Parameters
    ----------
    name : one of :data:`COMPENSATORS`
    fs_hz : float
        Loop rate (the filters are discretised at it).
    cancel_ba : (b, a)
        The cancellation filter G_hat(z) [m/N] (required for ``cancellation`` and
        ``cancellation+passivity``).
    damping_ns_per_m, command_cutoff_hz, force_cutoff_hz, filter_order
        Tunings of ``damping`` and of the two low-pass filters.

    Notes
    -----
    Default tunings (paper Sec. 3), chosen once on the bundled testbed with the linear loop of
    :mod:`sysid.teleoperation.internal_loop` and kept fixed (predicted limits there: standard 5.6):

    * ``damping`` (Eq. 2): b_d = 5 N s/m of local viscous feedback on the master, from the backward
      difference of the encoder: about the hand's own damping (6 N s/m), so the user feels the drag
      of a second hand; predicted limit 10.5 (more damping raises it further, and the drag with it).
    * ``command_filter`` (Eq. 3): K_mu a 2nd-order Butterworth low-pass at 60 Hz on the slave
      command; the cutoff maximises the predicted limit (11.7) over 5-150 Hz: a lower cutoff adds
      lag where the loop crosses near the hand and antiresonance band (at 20 Hz the limit falls to
      3.7, below the standard's), a higher one leaves the structural mode unattenuated.
    * ``force_filter`` (Eq. 4): K_lam the same 60 Hz low-pass on the fed-back force (in the linear
      loop K_lam and K_mu act alike; they differ in what they cost: tracking vs. feel).
    * ``passivity``: the standard loop with the time-domain passivity observer and controller at the
      master's force port (Hannaford and Ryu 2002); it has no tuning.
    * ``cancellation+passivity``: the cancellation filter, with the passivity controller behind it.
    """
    if name not in COMPENSATORS:
        raise ParameterError(f"compensator {name!r} is not one of {', '.join(COMPENSATORS)}")
    if name == "standard":
        return STANDARD
    if name == "passivity":
        return Compensation(passivity=True)
    if name in ("cancellation", "cancellation+passivity"):
        if cancel_ba is None:
            raise ParameterError(f"the {name} compensator needs a filter (cancel_ba)")
        import numpy as np  # here, not at the top: see the module docstring

        b, a = (np.asarray(v, dtype=float) for v in cancel_ba)
        return Compensation(cancel_ba=(b, a), passivity=name == "cancellation+passivity")
    if name == "damping":
        if not damping_ns_per_m > 0:
            raise ParameterError(f"{damping_ns_per_m=} N s/m must be positive")
        return Compensation(damping=float(damping_ns_per_m))
    if name == "command_filter":
        return Compensation(command_filter_ba=butter_ba(command_cutoff_hz, fs_hz, order=filter_order))
    return Compensation(force_filter_ba=butter_ba(force_cutoff_hz, fs_hz, order=filter_order))
