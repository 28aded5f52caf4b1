"""Leakage removal (sysid.identification.leakage); its effect on the ETFE is tested in test_etfe.py and, for long
records and the closed-form spectra, in test_long_records.py."""

import numpy as np

from sysid.identification.leakage import remove_line


def test_remove_line():
    x = np.array([[1.0, 5.0, 2.0, 4.0]])
    y = remove_line(x)
    assert y[0, 0] == 0 and y[0, -1] == 0
