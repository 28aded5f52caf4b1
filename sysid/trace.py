"""A batch of closed-loop runs of the teleoperator: the simulator's output, the TRACE file's content."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TRACE_SIGNALS", "TRACE_UNITS", "Trace"]

TRACE_SIGNALS = (
    "master_position_m",
    "handle_position_m",
    "slave_position_m",
    "slave_command_m",
    "sensed_force_n",
    "feedback_force_n",
    "contact_force_n",
    "hand_force_n",
    "cancel_estimate_m",
    "intended_position_m",
    "master_command_n",
    "passivity_energy_j",
    "passivity_damping_ns_per_m",
)


# Each signal's unit, as its name's suffix says.
TRACE_UNITS = {s: "m" if s.endswith("_m") else "N" if s.endswith("_n") else "J" if s.endswith("_j") else "N s/m"
               for s in TRACE_SIGNALS}


@dataclass(frozen=True)
class Trace:
    """A batch of closed-loop runs: time [s] and, per signal, an array (batch, n_ticks).

    ``master_position_m``/``slave_position_m`` are the true positions at kT (the controller saw them
    quantised); ``sensed_force_n`` is the force sensor reading, ``feedback_force_n`` the master
    force actually applied over [kT, (k+1)T) (behind a testbed's drive chain: the command the drive
    receives, plus the actuator noise), ``contact_force_n`` the true wall force,
    ``hand_force_n`` the force of the hand on the handle (what the user feels), ``intended_position_m``
    the hand's anchor in slave coordinates, ``master_command_n`` the controller's master force
    command Ff_cmd[k] (before the hardware's delay line and DAC), ``passivity_energy_j`` and
    ``passivity_damping_ns_per_m`` the passivity observer's energy and the passivity controller's
    added damping (:mod:`sysid.teleoperation.controller`). ``dissipated_j`` is, per run, the energy the
    passivity controller dissipated over the run. ``hold_start_s`` is the contact scenario's (the
    latest of them when the runs have several scenarios; 0 for tracking only).
    """

    time_s: np.ndarray
    signals: dict
    lam: np.ndarray
    names: tuple
    fault: np.ndarray
    fault_tick: np.ndarray
    saturated_ticks: np.ndarray
    dissipated_j: np.ndarray
    wall_m: float
    hold_start_s: float
    rate_hz: float
    force_limit_n: float  # the master motor's saturation (testbed.command_limit())

    def __getitem__(self, key: str) -> np.ndarray:
        return self.signals[key]

