"""The cancellation filter (paper Sec. 4-6): its design (``filter_design``), its verification against
logs and the contact loop (``verify``; ``coupled_verify`` for an N-axis model), tuning it to the loop
(``loop_tuning``, ``fit --loop``), where it amplifies the fitted device outside the band it was judged
on (``amplification``), and the coupled filter of an N-axis master (``coupled_filter``). Import from
the modules.
"""

__all__ = ["amplification", "coupled_filter", "coupled_verify", "filter_design", "loop_tuning", "verify"]
