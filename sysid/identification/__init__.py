"""Identifying the master from its logs (paper Sec. 5): the excitation, the ETFE (with ``leakage`` and
``periodic``), the bins and weights a fit uses, the sampled models, the least squares, and the full
and reduced fits. Import from the modules.
"""

__all__ = [
    "band",
    "bins",
    "chain_fit",
    "coupled_fit",
    "delay_start",
    "etfe",
    "excitation",
    "fitted",
    "full_fit",
    "heldout",
    "identify",
    "intersample",
    "leakage",
    "least_squares",
    "mimo_response",
    "peaks",
    "periodic",
    "reduced_fit",
    "sampled_models",
    "structure_search",
    "uncertainty",
    "verdicts",
]
