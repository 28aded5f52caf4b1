"""Identifying the master from its logs (paper Sec. 5): the excitation, the ETFE (with ``leakage`` and
``periodic``), the bins a fit uses, one fit of one structure (``fit``), its starts, the table of
structures and its choice rule, the held-out prediction, and the full and reduced fits that
``identify`` runs. Import from the modules.
"""

__all__ = ["band", "bins", "etfe", "excitation", "fit", "full_fit", "heldout", "identify", "intersample", "leakage",
           "least_squares", "peaks", "periodic", "reduced_fit", "starts", "table", "uncertainty", "verdicts"]
