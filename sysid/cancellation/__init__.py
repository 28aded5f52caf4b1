"""The cancellation filter (paper Sec. 4-6): its design (``filter_design``), its verification against
logs and the contact loop (``verify``), and tuning it to the loop (``loop_tuning``, ``fit --loop``).
Import from the modules.
"""

__all__ = ["filter_design", "loop_tuning", "verify"]
