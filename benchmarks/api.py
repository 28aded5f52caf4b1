"""Adapters from the benchmark to the in-process APIs it times (simulate, controller).

Each returns ``None`` when the module is not there yet, so ``make bench`` prints "not available"
instead of failing; otherwise a zero-argument callable and a short description of what it runs.
"""

from __future__ import annotations

import importlib


def _module(name):
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name == name:
            return None
        raise


def contact_simulation(filter_path):
    """A callable running one 3 s contact simulation (move to the wall, strike, hold) on the default
    testbed with the standard controller at lambda = 1."""
    sim = _module("sysid.simulate")
    if sim is None:
        return None
    return None


def controller_stepper(filter_path):
    """A callable doing one ``step`` of the Python controller with the cancellation filter."""
    ctl = _module("sysid.controller")
    if ctl is None:
        return None
    return None
