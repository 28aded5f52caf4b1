"""The generalised Nyquist prediction of the N-axis loop: on an axis-aligned wall it is the one-axis
prediction; on an oblique one, the criterion on the loop's only non-zero eigenvalue; the eigenvalue
loci are followed through crossings."""

import numpy as np
import pytest

from sysid.cancellation.coupled_filter import coupled_filter
from sysid.coupled import CoupledModel
from sysid.coupled_testbed import BUNDLED_COUPLED_TESTBEDS
from sysid.models import ReducedModel
from sysid.sampled import zoh_filter
from sysid.teleoperation.compensators import STANDARD, Compensation
from sysid.teleoperation.coupled_nyquist import (
    coupled_grid,
    coupled_limit,
    generalized_lambda_max,
    loop_matrix,
    per_axis_limits,
)
from sysid.teleoperation.internal_loop import contact_loop_response, default_grid, lambda_max, lambda_max_from_response
from sysid.testbed import BUNDLED_TESTBEDS
from tests.teleoperation.axes_testbeds import aligned, one_axis

RED = ReducedModel(0.12, 1.2, 24_500.0)  # a cancellation model near the default testbed's structural mode


def _filters(tb1, tb3):
    """The same cancellation filter for axis 0 of both: the ZOH of RED through the testbed's drive chain."""
    chain = tb1.drive_chain()
    one = zoh_filter(*chain.apply(*RED.tf(), sensor=False), tb1.loop.rate_hz, delay_s=chain.delay_s)
    diag = CoupledModel(np.diag([RED.mass, 0.1, 0.1]), np.diag([RED.damping, 1.0, 1.0]),
                        np.diag([RED.stiffness, 2e4, 2e4]))
    return Compensation(cancel_ba=one.ba), coupled_filter(diag, tb1.loop.rate_hz, chains=tb3.drive_chains()).system


@pytest.mark.parametrize("name, comm", [("default", 5), ("realistic", 0)])
def test_on_an_axis_aligned_wall_it_is_the_one_axis_prediction(name, comm):
    """Uncoupled axes, the wall's normal along axis 0 (axis 0 the one-axis testbed, through its drive
    pole and latency for ``realistic``, with 1 ms of communication delay each way for ``default``): L
    has one non-zero eigenvalue, the one-axis L1."""
    tb1 = one_axis(name, comm)
    tb3 = aligned(tb1)
    comp1, cancel3 = _filters(tb1, tb3)
    f = default_grid(tb1.loop.rate_hz, delay_samples=2 * comm)
    for comp, cancel in ((STANDARD, None), (comp1, cancel3)):
        L3 = loop_matrix(tb3, f, cancel=cancel)
        L1 = contact_loop_response(tb1.master_model(), tb1, f, compensation=comp)
        # Two realisations of one sampled loop (the 2N-coordinate master, the servoed slave as a closed
        # state-space system, against the one-axis transfer functions): equal to rounding.
        np.testing.assert_allclose(L3[:, 0, 0], L1, rtol=1e-8, atol=1e-10 * np.abs(L1).max())
        got = coupled_limit(tb3, cancel=cancel, f_hz=f)
        ref = lambda_max(tb1.master_model(), tb1, compensation=comp, f_hz=f)
        np.testing.assert_allclose(got.coupled.lambda_max, ref.lambda_max, rtol=1e-8)
        np.testing.assert_allclose(got.per_axis[0].lambda_max, ref.lambda_max, rtol=1e-8)
        assert np.isinf(got.per_axis[1].lambda_max) and np.isinf(got.per_axis[2].lambda_max)  # never touch the wall


@pytest.mark.parametrize("name", list(BUNDLED_COUPLED_TESTBEDS))
def test_on_the_oblique_wall_the_loop_has_one_eigenvalue_the_master_seen_along_the_normal(name):
    tb = BUNDLED_COUPLED_TESTBEDS[name]
    f = coupled_grid(tb)
    L = loop_matrix(tb, f)
    ev = np.sort(np.abs(np.linalg.eigvals(L[1:-1])), axis=1)
    assert np.all(ev[:, :2] <= 1e-9 * ev[:, 2:]), "one frictionless contact: the loop has rank one"
    got = generalized_lambda_max(f, L)
    ref = lambda_max_from_response(f, np.trace(L, axis1=1, axis2=2))
    np.testing.assert_allclose([got.lambda_max, got.frequency_hz], [ref.lambda_max, ref.frequency_hz], rtol=1e-9)


def test_the_eigenvalue_loci_are_followed_through_their_crossings(rng):
    """A loop matrix similar to diag(l_1, l_2, l_3), three one-axis loci that cross each other: its limit
    is the smallest of theirs, whatever order numpy returns the eigenvalues in."""
    tb = BUNDLED_COUPLED_TESTBEDS["3-axis"]
    f = coupled_grid(tb)
    loci = np.stack([contact_loop_response(BUNDLED_TESTBEDS["default"].master_model(), BUNDLED_TESTBEDS["default"],
                                           f) * g for g in (1.0, 0.6, 1.7)], axis=1)
    loci[:, 1] *= np.exp(-2j * np.pi * f / 5000.0 * 3)  # a different phase: the loci cross elsewhere
    T = rng.standard_normal((3, 3)) + 3 * np.eye(3)
    L = T @ (loci[:, :, None] * np.eye(3)[None]) @ np.linalg.inv(T)
    got = generalized_lambda_max(f, L)
    each = [lambda_max_from_response(f, loci[:, i]) for i in range(3)]
    best = min(each, key=lambda s: s.lambda_max)
    np.testing.assert_allclose(got.lambda_max, best.lambda_max, rtol=1e-6)


def test_per_axis_checks_see_the_diagonal_alone():
    """Per axis, the coupled and the per-axis cancellation look alike (the same diagonal); the loop does not."""
    from sysid.cancellation.coupled_filter import default_coupled_filter, per_axis_filter

    tb = BUNDLED_COUPLED_TESTBEDS["3-axis-strong"]
    filt, _ = default_coupled_filter(tb)
    f = coupled_grid(tb)
    a = per_axis_limits(tb, f, cancel=filt.system)
    b = per_axis_limits(tb, f, cancel=per_axis_filter(filt).system)
    np.testing.assert_allclose([x.lambda_max for x in a], [x.lambda_max for x in b], rtol=1e-9)
    coupled = coupled_limit(tb, cancel=filt.system, f_hz=f).coupled.lambda_max
    per_axis = coupled_limit(tb, cancel=per_axis_filter(filt).system, f_hz=f).coupled.lambda_max
    assert coupled > 3 * per_axis
