"""teleid's library: identify a haptic master and cancel the motion its force feedback induces.

The modules follow the pipeline: ``excitation`` -> ``testbed``/``logs`` -> ``etfe`` (with
``leakage`` and ``periodic``) -> ``fit`` -> ``verify`` -> ``discretize``/``export`` ->
``controller``/``simulate``. ``loop`` holds the
linear analysis of the teleoperator's internal loop (paper Eq. 1 and Eq. 6) that several stages use.
"""

__version__ = "0.1.0"
