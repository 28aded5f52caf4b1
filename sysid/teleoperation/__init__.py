"""The teleoperator at hard contact (paper Sec. 2-3 and 6): the controller, the simulated loop, its analysis.

The linear loop (``internal_loop``), the compensators and their controller (``compensators``,
``controller``, ``elementwise``), the simulated plant and its one tick loop (``plant``,
``scenarios``, ``simulate``), the stability criterion and the sweeps of stable gains
(``criterion``, ``gain_sweep``, and the search between a grid's gains, ``limit_search``), what a
stabiliser costs (``transparency``), run-controller's study (``controller_study``), the testbed of
a fitted device (``device_testbed``), and the N-axis loop: its plant, simulation, generalised
Nyquist prediction and study (``coupled_plant``, ``coupled_loop``, ``coupled_nyquist``,
``coupled_study``).
"""

__all__ = [
    "compensators",
    "controller",
    "controller_study",
    "coupled_loop",
    "coupled_nyquist",
    "coupled_plant",
    "coupled_study",
    "criterion",
    "device_testbed",
    "elementwise",
    "gain_sweep",
    "internal_loop",
    "limit_search",
    "plant",
    "scenarios",
    "simulate",
    "transparency",
]
