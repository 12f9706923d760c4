"""Gain-scheduled linear laws and LQR on the linearised return map (paper Section VI)."""
import numpy as np
import pytest

from walker_dp_controller.closed_loop import run_schedule, settle_table
from walker_dp_controller.analysis.compare import _iterate, laws_for
from walker_dp_controller.linear_laws import LinearLibrary, fit_gain_scheduled, lqr_law
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary
from walker_sim.models import planar


@pytest.fixture(scope="module")
def lib():
    return PolicyLibrary.load(default_policy_dir("planar"))


@pytest.mark.parametrize("make", [fit_gain_scheduled, lqr_law])
def test_linear_laws_keep_the_dp_equilibrium_and_are_locally_stable(lib, make):
    for p in lib.policies:
        law = make(p)
        x = p.equilibrium["top_pitch_rate"]
        assert law.action(x) == pytest.approx((p.equilibrium["step_angle"], p.equilibrium["ankle_torque"]))
        h = 1e-3
        f = [float(planar.step_map(xx, *law.action(xx)).next_pitch_rate) for xx in (x - h, x + h)]
        slope = (f[1] - f[0]) / (2 * h)
        assert abs(slope) < 1.0, (p.v, slope)
        xs, fell = _iterate(law, x + 0.05, 80)
        assert not fell and abs(xs[-1] - x) < 0.03


def test_gain_scheduled_laws_walk_the_fig6_schedule(lib):
    run = run_schedule(laws_for(lib, "gain_scheduled"))
    assert not run.fell
    assert all(r["steps_to_settle"] is not None and r["steps_to_settle"] <= 15 for r in settle_table(run))


def test_saturation_limits_are_respected(lib):
    law = LinearLibrary(lib, "lqr").by_v(10.0)
    for x in np.linspace(0, 3, 31):
        phi, tau = law.action(x)
        assert 0 < phi < 1 and -1 <= tau <= 1


def test_unknown_law_is_refused(lib):
    with pytest.raises(ValueError, match="unknown linear law"):
        LinearLibrary(lib, "pid")
