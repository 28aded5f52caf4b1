"""The N-axis contact simulation: on an axis-aligned wall with uncoupled axes it is the one-axis
simulation; on the oblique wall its linear plant (a wall that also pulls) agrees with the generalised
Nyquist prediction; it refuses what it cannot run."""

import numpy as np
import pytest

from sysid.cancellation.coupled_filter import coupled_filter, default_coupled_filter
from sysid.coupled import CoupledModel
from sysid.coupled_testbed import BUNDLED_COUPLED_TESTBEDS
from sysid.errors import ParameterError
from sysid.models import ReducedModel
from sysid.sampled import zoh_filter
from sysid.teleoperation.compensators import STANDARD, Compensation
from sysid.teleoperation.coupled_loop import AxesCompensation, AxesOptions, simulate_axes
from sysid.teleoperation.coupled_nyquist import coupled_limit
from sysid.teleoperation.criterion import contact_stable
from sysid.teleoperation.scenarios import ContactScenario
from sysid.teleoperation.simulate import simulate
from tests.teleoperation.axes_testbeds import aligned, one_axis

STRIKE = ContactScenario(approach_speed_m_s=0.05, press_depth_m=0.005, duration_s=1.2)


@pytest.mark.parametrize("name, comm", [("default", 5), ("realistic", 0)])
def test_on_an_axis_aligned_wall_it_is_the_one_axis_simulation(name, comm):
    """Axis 0 is the one-axis testbed (with its drive pole and latency for ``realistic``, 1 ms of
    communication delay each way for ``default``), the wall's normal along it: the slave's position and
    the contact force are the one-axis simulation's, run by run, with and without cancellation (the
    same filter on axis 0), through the strike and the press."""
    tb1 = one_axis(name, comm).ideal()
    tb3 = aligned(one_axis(name, comm)).ideal()
    red = ReducedModel(0.12, 1.2, 24_500.0)
    chain = tb1.drive_chain()
    one = zoh_filter(*chain.apply(*red.tf(), sensor=False), 5000.0, delay_s=chain.delay_s)
    model = CoupledModel(np.diag([red.mass, 0.1, 0.1]), np.diag([red.damping, 1.0, 1.0]),
                         np.diag([red.stiffness, 2e4, 2e4]))
    cancel = coupled_filter(model, 5000.0, chains=tb3.drive_chains()).system
    lam = [3.0, 2.0, 4.0]  # runs that keep the contact: a bouncing run is chaotic, rounding grows in it
    tr1 = simulate(tb1, lam=np.array(lam), compensation=[STANDARD] + [Compensation(cancel_ba=one.ba)] * 2,
                   scenario=STRIKE)
    tr3 = simulate_axes(tb3, lam=lam, compensation=[AxesCompensation(), AxesCompensation(cancel),
                                                   AxesCompensation(cancel)], scenario=STRIKE)
    # The same exact ZOH steps and controller law; the N-axis plant multiplies 2N-coordinate matrices
    # with zero coupling where the one-axis one multiplies its own: equal to the rounding of a run.
    scale = np.abs(tr1["slave_position_m"] - tb1.environment.position).max()
    np.testing.assert_allclose(tr3.normal_position_m, tr1["slave_position_m"], rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(tr3.contact_force_n, tr1["contact_force_n"], rtol=0,
                               atol=1e-9 * np.abs(tr1["contact_force_n"]).max())
    np.testing.assert_allclose(tr3.slave_position_m[:, :, 1:], 0.0, atol=1e-15)  # the others stay at rest


def test_the_linear_plant_is_stable_below_the_generalised_nyquist_limit_and_not_above():
    """On a wall that also pulls (the prediction's plant) the coupled loop's impact decays at 0.85 times
    the predicted limit and grows at 1.15 times it, for the standard loop and the coupled cancellation
    (3 s runs: near the limit the growth is slow, and 2 s runs call 1.1 times the limit stable)."""
    tb = BUNDLED_COUPLED_TESTBEDS["3-axis-strong"]
    filt, _ = default_coupled_filter(tb)
    runs, lams = [], []
    for cancel in (None, filt.system):
        limit = coupled_limit(tb, cancel=cancel).coupled.lambda_max
        runs += [AxesCompensation(cancel)] * 2
        lams += [0.85 * limit, 1.15 * limit]
    strike = ContactScenario(start_gap_m=1e-6, approach_speed_m_s=0.03, press_depth_m=0.005, duration_s=3.0)
    tr = simulate_axes(tb, lam=lams, compensation=runs, scenario=strike, rng=np.random.default_rng(1),
                       options=AxesOptions(bilateral=True))
    stable = contact_stable(tr.normal_trace()).stable
    assert stable.tolist() == [True, False, True, False]


def test_what_it_cannot_run_is_refused():
    tb = BUNDLED_COUPLED_TESTBEDS["3-axis"]
    with pytest.raises(ParameterError, match="needs an rng"):
        simulate_axes(tb, lam=1.0, compensation=AxesCompensation(), scenario=STRIKE)
    one_axis = coupled_filter(CoupledModel([[0.1]], [[1.0]], [[2e4]]), 5000.0).system
    with pytest.raises(ParameterError, match="1 inputs"):
        simulate_axes(tb.ideal(), lam=1.0, compensation=AxesCompensation(one_axis), scenario=STRIKE)
    with pytest.raises(ParameterError, match="one each or one per run"):
        simulate_axes(tb.ideal(), lam=[1.0, 2.0], compensation=[AxesCompensation()] * 3, scenario=STRIKE)
