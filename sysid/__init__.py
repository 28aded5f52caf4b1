"""teleid's library: identify a haptic master and cancel the motion its force feedback induces.

The paper: K. J. Kuchenbecker and G. Niemeyer, "Canceling induced master motion in force-reflecting
teleoperation", ASME IMECE 2004. The package is layered; a module imports only from its own layer or
a lower one:

* base: ``errors``, ``checks``, ``models`` (Fig. 7), ``chain`` (the measurement chain's factors and
  the one response), ``attenuation`` (the averaged-H1 estimate of a cancellation's attenuation),
  ``coupled`` (an N-axis master), ``sampled`` (ZOH and Tustin, discrete filters), ``state_space``
  (discrete state-space systems, the N-axis ZOH), ``frequency_response``, ``trace``, ``testbed``,
  ``coupled_testbed`` (an N-axis testbed), ``waveforms``, ``simulated_rig``;
* ``io``: every file format (logs, MODEL.json, FILTER.json, the C header, ETFE, TRACE, testbeds);
* ``identification`` (Sec. 5: excitation, ETFE, the fits), ``multiaxis`` (a master with N coupled
  axes: its excitation, N x N response and coupled model) and ``teleoperation`` (Sec. 2-3, 6: the
  internal loop, the controller, the simulator, gain sweeps), which never import each other;
* ``cancellation`` (Sec. 4-6: the filter, verify, loop tuning);
* ``plots`` and ``pipeline`` (``teleid fit``'s work as library calls); the command line is the
  separate package ``cli``.
"""

__all__ = [
    "__version__",
    "attenuation",
    "cancellation",
    "chain",
    "checks",
    "coupled",
    "coupled_testbed",
    "errors",
    "frequency_response",
    "identification",
    "io",
    "models",
    "multiaxis",
    "pipeline",
    "plots",
    "sampled",
    "simulated_rig",
    "state_space",
    "teleoperation",
    "testbed",
    "trace",
    "waveforms",
]

__version__ = "0.1.0"
