"""The cancellation filter (paper Sec. 4-6): its design (``filter_design``), its verification against
logs and the contact loop (``verify``), tuning it to the loop (``loop_tuning``, ``fit --loop``), and
where it amplifies the fitted device outside the band it was judged on (``amplification``). Import
from the modules.
"""

__all__ = ["amplification", "filter_design", "loop_tuning", "verify"]
