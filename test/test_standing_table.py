"""The standing law's 1 ms table lookup (walker_sim, below the controller's standing DP)."""
import numpy as np
import pytest

from walker_sim.standing_table import TorqueTable


def test_bilinear_inside_edges_outside_and_saturated():
    th, om = np.linspace(-0.5, 0.5, 3), np.linspace(-1.0, 1.0, 5)
    table = th[:, None] * 2.0 + om[None, :] * 0.5          # bilinear: reproduced exactly
    law = TorqueTable(th, om, table, max_torque=0.8)
    assert law.shape == (3, 5)
    assert law(0.1, 0.3) == pytest.approx(0.35)
    assert law(0.1, -10.0) == pytest.approx(0.2 - 0.5)     # omega outside: the edge
    assert law(0.5, 1.0) == pytest.approx(0.8)             # 1.5 saturates at the limit
    assert law(-9.0, -9.0) == pytest.approx(-0.8)


def test_needs_a_uniform_grid():
    with pytest.raises(ValueError, match="uniform"):
        TorqueTable([0.0, 0.1, 0.3], [0.0, 1.0], np.zeros((3, 2)), 1.0)


def test_the_standing_law_is_this_lookup():
    from walker_dp_controller.standing import load_standing_law
    law = load_standing_law()
    th, om = law.table.state_axes
    same = TorqueTable(th, om, law.table.actions["ankle_torque"], law.params.max_ankle_torque)
    rng = np.random.default_rng(1)
    for x, w in rng.uniform([-0.6, -2.0], [0.6, 3.0], (200, 2)):
        assert law(x, w) == same(x, w)
