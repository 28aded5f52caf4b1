"""Adapters from the benchmark to the in-process APIs it times (the simulator and the controller).

Each returns ``(callable, description)``: a zero-argument callable doing the timed work once, and a
short description of what it runs.
"""

from __future__ import annotations

CONTACT_LAMBDA = 5.0  # near the standard controller's limit: the cancellation loop is well inside its own


def cancel_ba(filter_path, testbed):
    """(b, a) of the cancellation filter: the exported FILTER.json if given, else the Tustin map of
    the reduced model read off the testbed's true master (what the simulator uses by default)."""
    if filter_path is not None:
        from sysid.io.filter_file import load_filter

        return load_filter(filter_path).ba, f"filter {filter_path.name}"
    from sysid.cancellation.filter_design import default_cancellation_filter

    return default_cancellation_filter(testbed)[0], "filter from the true master"


def _contact_setup(filter_path):
    """(the default testbed, the cancellation (b, a), its description)."""
    from sysid.testbed import DEFAULT_TESTBED

    return (DEFAULT_TESTBED, *cancel_ba(filter_path, DEFAULT_TESTBED))


def contact_simulation(filter_path):
    """One 3 s contact run (approach, strike, press, hold) on the default testbed: cancellation at
    lambda = 5, every trace signal recorded, noise on (the work of one ``--lambda`` run)."""
    import numpy as np

    from sysid.teleoperation.compensators import compensation_for
    from sysid.teleoperation.scenarios import ContactScenario
    from sysid.teleoperation.simulate import simulate

    tb, ba, what = _contact_setup(filter_path)
    comp = compensation_for("cancellation", tb.loop.rate_hz, cancel_ba=ba)
    scenario = ContactScenario(duration_s=3.0)

    def run():
        simulate(tb, lam=CONTACT_LAMBDA, compensation=comp, scenario=scenario, rng=np.random.default_rng(0))

    return run, f"sysid.teleoperation.simulate.simulate, cancellation, lambda {CONTACT_LAMBDA:g}, {what}"


def contact_batch(filter_path, n_runs: int = 40):
    """``n_runs`` 3 s contact runs in one batch (standard and cancellation over a range of gains), the
    way a sweep runs them: context for the single-run figure, per run."""
    import numpy as np

    from sysid.teleoperation.compensators import compensation_for
    from sysid.teleoperation.scenarios import ContactScenario
    from sysid.teleoperation.simulate import simulate

    tb, ba, what = _contact_setup(filter_path)
    half = n_runs // 2
    comps = ([compensation_for("standard", tb.loop.rate_hz)] * half
             + [compensation_for("cancellation", tb.loop.rate_hz, cancel_ba=ba)] * (n_runs - half))
    lam = np.concatenate([np.linspace(1, 8, half), np.linspace(1, 30, n_runs - half)])
    scenario = ContactScenario(duration_s=3.0)

    def run():
        simulate(tb, lam=lam, compensation=comps, scenario=scenario, rng=np.random.default_rng(0))

    return run, f"batch of {n_runs} (standard and cancellation, several gains), {what}"


def controller_stepper(filter_path, compensator: str = "cancellation"):
    """One ``Controller.step`` of a scalar controller with ``compensator`` on varying measurements."""
    import numpy as np

    from sysid.teleoperation.compensators import compensation_for
    from sysid.teleoperation.controller import Controller, Measurements
    from sysid.testbed import DEFAULT_TESTBED

    tb = DEFAULT_TESTBED
    ba, what = cancel_ba(filter_path, tb)
    comp = compensation_for(compensator, tb.loop.rate_hz, cancel_ba=ba)
    c = Controller.from_testbed(tb, lam=CONTACT_LAMBDA, compensation=comp)
    t = np.arange(4096) / tb.loop.rate_hz
    meas = [Measurements(float(a), float(b), float(f)) for a, b, f in
            zip(1e-3 * np.sin(2 * np.pi * 2 * t), 1e-3 * np.sin(2 * np.pi * 2 * t - 0.1),
                0.5 + 0.1 * np.sin(2 * np.pi * 30 * t), strict=True)]
    state = {"i": 0}

    def step():
        i = state["i"]
        c.step(meas[i & 4095])
        state["i"] = i + 1

    return step, f"Controller.step, {compensator}" + (f", {what}" if comp.cancel_ba is not None else "")
