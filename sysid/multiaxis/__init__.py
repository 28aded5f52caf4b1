"""A master with N coupled axes: its excitation (``excitation``), its N x N response from the logs
(``mimo_response``), and the coupled model M s^2 + B s + K fitted to it (``coupled_fit``); the
coupled filter, its verification and its loop are in :mod:`sysid.cancellation` and
:mod:`sysid.teleoperation`. Import from the modules.
"""

__all__ = ["coupled_fit", "excitation", "mimo_response"]
