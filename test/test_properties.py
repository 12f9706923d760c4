"""Property-based tests of the pure core (hypothesis)."""
import numpy as np
from hypothesis import given, settings, strategies as st

from walker_dp_controller.dp.grid import Grid
from walker_dp_controller.policy import PolicyTable, load_policy
from walker_sim.models import planar

rates = st.floats(0.0, 3.0, allow_nan=False)
angles = st.floats(1e-3, 0.999, allow_nan=False)
torques = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(rates, angles, torques)
def test_step_map_never_returns_nan_for_inputs_in_range(w, phi, tau):
    r = planar.step_map(w, phi, tau)
    reason = int(r.reason)
    assert reason in (planar.OK, planar.FELL_BACK, planar.NO_TOP, planar.TOO_FAST)
    if reason == planar.OK:
        assert np.isfinite(r.next_pitch_rate) and 0 < r.next_pitch_rate <= 3.0
        assert np.isfinite(r.step_time) and r.step_time > 0


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=2, max_size=2))
def test_lookups_outside_the_grid_clamp(point):
    g = Grid.uniform([(0, 3), (-0.25, 0.25)], [7, 5])
    table = np.random.default_rng(0).normal(size=g.size)
    clamped = [min(max(point[0], 0.0), 3.0), min(max(point[1], -0.25), 0.25)]
    assert np.isclose(g.interpolate(table, [point]), g.interpolate(table, [clamped]))
    assert table.min() - 1e-12 <= g.interpolate(table, [point])[0] <= table.max() + 1e-12


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 40), st.floats(0.1, 10.0), st.integers(0, 2 ** 31))
def test_policy_file_round_trips(tmp_path_factory, n, v, seed):
    rng = np.random.default_rng(seed)
    axis = np.sort(rng.uniform(0, 3, n))
    axis = np.unique(axis)
    if axis.size < 2:
        axis = np.array([0.0, 3.0])
    pol = PolicyTable("planar", v, ("pitch_rate",), (axis,), ("step_angle", "ankle_torque"),
                      {"step_angle": rng.uniform(0.01, 0.99, axis.size),
                       "ankle_torque": rng.uniform(-1, 1, axis.size)},
                      rng.normal(size=axis.size), {"equilibrium": {"forward_speed": 1.0}})
    path = tmp_path_factory.mktemp("p") / "p.npz"
    sha = pol.save(path)
    back = load_policy(path, expected_sha256=sha)
    assert back.v == v
    np.testing.assert_array_equal(back.state_axes[0], axis)
    for k in pol.actions:
        np.testing.assert_array_equal(back.actions[k], pol.actions[k])
