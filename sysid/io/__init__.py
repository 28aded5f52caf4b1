"""Every file format teleid reads or writes: one module per format holds its reader, its writer and its
schema constant (logs, with ``matlab``, ``recording``, ``hdf5`` and ``axis_log`` for N axes;
``excitation_file``, ``model_file``, ``filter_file``, ``filter_mat``, ``c_header``, ``etfe_file``,
``trace_file``, ``study_file``, ``testbed_file``, ``sensor_file``; for N axes ``coupled_filter_file``,
``coupled_c_header``, ``coupled_testbed_file``, ``axes_study_file``), beside ``atomic`` (safe writes),
``provenance`` and ``units`` (the units files carry, checked where they meet, and the force constant
that converts a current or a voltage to newtons). Import from the modules.
"""

__all__ = [
    "atomic",
    "axes_study_file",
    "axis_log",
    "c_header",
    "coupled_c_header",
    "coupled_filter_file",
    "coupled_testbed_file",
    "csv_table",
    "etfe_file",
    "excitation_file",
    "filter_file",
    "filter_mat",
    "hdf5",
    "logs",
    "matlab",
    "model_file",
    "provenance",
    "recording",
    "saturation",
    "sensor_file",
    "study_file",
    "testbed_file",
    "trace_file",
    "units",
]
