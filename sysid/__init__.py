"""teleid's library: identify a haptic master and cancel the motion its force feedback induces.

The paper: K. J. Kuchenbecker and G. Niemeyer, "Canceling induced master motion in force-reflecting
teleoperation", ASME IMECE 2004. The package is layered; a module imports only from its own layer or
a lower one:

* base: ``errors``, ``checks``, ``models`` (Fig. 7), ``coupled`` (an N-axis master), ``sampled`` (ZOH and
  Tustin, discrete filters), ``frequency_response``, ``trace``, ``testbed``, ``waveforms``, ``simulated_rig``;
* ``io``: every file format (logs, MODEL.json, FILTER.json, the C header, ETFE, TRACE, testbeds);
* ``identification`` (Sec. 5: excitation, ETFE, the fits) and ``teleoperation`` (Sec. 2-3, 6: the
  internal loop, the controller, the simulator, gain sweeps), which never import each other;
* ``cancellation`` (Sec. 4-6: the filter, verify, loop tuning);
* ``plots``; the command line is the separate package ``cli``.
"""

__all__ = [
    "__version__",
    "cancellation",
    "checks",
    "coupled",
    "errors",
    "frequency_response",
    "identification",
    "io",
    "models",
    "plots",
    "sampled",
    "simulated_rig",
    "teleoperation",
    "testbed",
    "trace",
    "waveforms",
]

__version__ = "0.1.0"
