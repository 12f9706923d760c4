"""The paper's Section III table: coarse grid in the suite, full resolution via the shipped policies."""
import numpy as np
import pytest

from walker_dp_controller.design import design_library
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary
from walker_dp_controller.problems.planar import (PAPER_PLANAR_EQUILIBRIA, PAPER_VELOCITIES, PlanarGridSpec,
                                           PlanarProblem)

PAPER = np.array(PAPER_PLANAR_EQUILIBRIA)
COARSE_TOL = 0.04  # rad/s on a 151-state, 0.02 rad, 0.1 N m grid (measured max 0.020)
SHIPPED_TOL = 0.03  # rad/s, the acceptance bar (measured max 0.013)


def equilibria(pols):
    return np.array([p.equilibrium["top_pitch_rate"] for p in sorted(pols, key=lambda p: p.v)])


def test_paper_table_on_a_coarse_grid():
    problem = PlanarProblem(grid=PlanarGridSpec(n_states=151, step_angle_step=0.02, torque_step=0.1))
    pols, _ = design_library(problem, PAPER_VELOCITIES)
    err = equilibria(pols) - PAPER
    assert np.max(np.abs(err)) <= COARSE_TOL, err


@pytest.fixture(scope="module")
def shipped():
    return sorted(PolicyLibrary.load(default_policy_dir("planar")).policies, key=lambda p: p.v)


def test_shipped_policies_match_the_paper_table(shipped):
    assert [p.v for p in shipped] == list(PAPER_VELOCITIES)
    err = equilibria(shipped) - PAPER
    assert np.max(np.abs(err)) <= SHIPPED_TOL, err


def test_equilibrium_step_angle_rises_then_falls(shipped):
    phi = np.array([p.equilibrium["step_angle"] for p in shipped])
    k = int(np.argmax(phi))
    assert 0 < k < len(phi) - 1
    assert np.all(np.diff(phi[: k + 1]) > 0) and np.all(np.diff(phi[k:]) < 0)


def test_equilibrium_ankle_torque_rises_until_it_saturates(shipped):
    tau = np.array([p.equilibrium["ankle_torque"] for p in shipped])
    assert np.all(np.diff(tau) >= -1e-12)
    assert tau[0] < 0.5 and tau[-1] == pytest.approx(1.0)
    sat = np.nonzero(np.isclose(tau, 1.0))[0]
    assert np.all(np.diff(sat) == 1) and sat[-1] == len(tau) - 1


def test_equilibria_are_fixed_points_of_the_return_map(shipped):
    from walker_dp_controller.problems.planar import planar_return_map
    for p in shipped:
        x = p.equilibrium["top_pitch_rate"]
        r, _ = planar_return_map(p, np.array([x]))
        assert float(r.next_pitch_rate[0]) == pytest.approx(x, abs=1e-6)


def test_shipped_policies_are_reproduced_by_a_fresh_solve(shipped):
    """The shipped tables are what `walker_dp solve` writes today, at their own resolution."""
    g = shipped[0].metadata["grid"]
    problem = PlanarProblem(grid=PlanarGridSpec(**g))
    pols, _ = design_library(problem, [2.5, 10.0])
    for new in pols:
        old = next(p for p in shipped if p.v == new.v)
        for k in new.actions:
            np.testing.assert_array_equal(new.actions[k], old.actions[k])
