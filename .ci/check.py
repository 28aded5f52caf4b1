"""Checks of CI's end-to-end run: each subcommand exits 1 with a message when a result is wrong."""

import json
import sys

import numpy as np


def same_log(a, b):
    from sysid.logs import read_log

    ra, rb = read_log(a), read_log(b)
    assert ra.n_trials == rb.n_trials, "trial count differs"
    for ta, tb in zip(ra.trials, rb.trials):
        np.testing.assert_array_equal(ta.output, tb.output, err_msg=f"{ta.name} differs")
    print(f"ok: {b} reproduces {a} exactly")


def main(argv):
    cmd, *args = argv
    {"same-log": same_log}[cmd](*args)


if __name__ == "__main__":
    try:
        main(sys.argv[1:])
    except AssertionError as exc:
        print(f"CI check failed: {exc}", file=sys.stderr)
        sys.exit(1)
