"""Adapters from the benchmark to the in-process APIs it times (sysid.simulate, sysid.controller).

Each returns ``None`` when the module is not there yet, so ``make bench`` prints "not available"
instead of failing; otherwise ``(callable, description)``: a zero-argument callable doing the timed
work once, and a short description of what it runs.
"""

from __future__ import annotations

import importlib

CONTACT_LAMBDA = 5.0  # near the standard controller's limit: the cancellation loop is well inside its own


def _module(name):
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name == name:
            return None
        raise


def cancel_ba(filter_path, testbed):
    """(b, a) of the cancellation filter: the exported FILTER.json if given, else the Tustin map of
    the reduced model read off the testbed's true master (what the simulator uses by default)."""
    if filter_path is not None:
        from sysid.export import load_filter

        tf = load_filter(filter_path).as_tf()
        return (tf.b, tf.a), f"filter {filter_path.name}"
    from sysid.sweep import reduced_from_truth, tustin_ba

    return tustin_ba(reduced_from_truth(testbed.master_model()), testbed.loop.rate_hz), "filter from the true master"


def _contact_setup(filter_path):
    """(sysid.simulate, sysid.controller, the default testbed, cancellation (b, a), its description),
    or None while the simulator is not there."""
    sim = _module("sysid.simulate")
    ctl = _module("sysid.controller")
    if sim is None or ctl is None or not hasattr(sim, "simulate"):
        return None
    from sysid.testbed import DEFAULT_TESTBED

    return (sim, ctl, DEFAULT_TESTBED, *cancel_ba(filter_path, DEFAULT_TESTBED))


def contact_simulation(filter_path):
    """One 3 s contact run (approach, strike, press, hold) on the default testbed: cancellation at
    lambda = 5, every trace signal recorded, noise on (the work of one ``--lambda`` run)."""
    setup = _contact_setup(filter_path)
    if setup is None:
        return None
    import numpy as np

    sim, ctl, tb, ba, what = setup
    comp = ctl.compensation_for("cancellation", tb.loop.rate_hz, cancel_ba=ba)
    scenario = sim.ContactScenario(duration_s=3.0)

    def run():
        sim.simulate(tb, lam=CONTACT_LAMBDA, compensation=comp, scenario=scenario, rng=np.random.default_rng(0))

    return run, f"sysid.simulate.simulate, cancellation, lambda {CONTACT_LAMBDA:g}, {what}"


def contact_batch(filter_path, n_runs: int = 40):
    """``n_runs`` 3 s contact runs in one batch (standard and cancellation over a range of gains), the
    way a sweep runs them: context for the single-run figure, per run."""
    setup = _contact_setup(filter_path)
    if setup is None:
        return None
    import numpy as np

    sim, ctl, tb, ba, what = setup
    half = n_runs // 2
    comps = ([ctl.compensation_for("standard", tb.loop.rate_hz)] * half
             + [ctl.compensation_for("cancellation", tb.loop.rate_hz, cancel_ba=ba)] * (n_runs - half))
    lam = np.concatenate([np.linspace(1, 8, half), np.linspace(1, 30, n_runs - half)])
    scenario = sim.ContactScenario(duration_s=3.0)

    def run():
        sim.simulate(tb, lam=lam, compensation=comps, scenario=scenario, rng=np.random.default_rng(0))

    return run, f"batch of {n_runs} (standard and cancellation, several gains), {what}"


def controller_stepper(filter_path):
    """One ``Controller.step`` of a scalar cancellation controller on varying measurements."""
    ctl = _module("sysid.controller")
    if ctl is None or not hasattr(ctl, "Controller"):
        return None
    import numpy as np

    from sysid.testbed import DEFAULT_TESTBED

    tb = DEFAULT_TESTBED
    ba, what = cancel_ba(filter_path, tb)
    comp = ctl.compensation_for("cancellation", tb.loop.rate_hz, cancel_ba=ba)
    c = ctl.Controller.from_testbed(tb, lam=CONTACT_LAMBDA, compensation=comp)
    t = np.arange(4096) / tb.loop.rate_hz
    meas = [ctl.Measurements(float(a), float(b), float(f)) for a, b, f in
            zip(1e-3 * np.sin(2 * np.pi * 2 * t), 1e-3 * np.sin(2 * np.pi * 2 * t - 0.1), 0.5 + 0.1 * np.sin(2 * np.pi * 30 * t))]
    state = {"i": 0}

    def step():
        i = state["i"]
        c.step(meas[i & 4095])
        state["i"] = i + 1

    return step, f"Controller.step, cancellation, {what}"
