"""The DP solver on problems with known answers, and PI == VI on the planar walker."""
import numpy as np
import pytest

from walker_dp_controller.dp.grid import Grid
from walker_dp_controller.dp.solver import (SolverOptions, build_table, policy_iteration, solve,
                                            value_iteration)
from walker_dp_controller.problems.planar import PlanarGridSpec, PlanarProblem


def min_time_table(n=10, fractional=False):
    """1-D minimum time to the origin: x in [-n, n], move by u in {-1, 0, 1} (or halves)."""
    grid = Grid([np.arange(-n, n + 1, dtype=float)])
    moves = np.array([-1.0, -0.5, 0.0, 0.5, 1.0]) if fractional else np.array([-1.0, 0.0, 1.0])

    def step(states, actions):
        x = states[..., 0]
        nx = np.clip(x + actions[..., 0], -n, n)
        nx = np.where(x == 0, 0.0, nx)  # the origin is absorbing
        return nx[..., None], np.ones_like(x), np.zeros(x.shape, dtype=np.int8)

    table = build_table(step, grid, ("move",), (moves,))
    cost = np.where(np.abs(grid.points()[:, 0])[:, None] > 0, 1.0, 0.0) * np.ones(table.failed.shape)
    return grid, table, cost


def test_value_iteration_finds_cost_to_go_abs_x_without_discount():
    grid, table, cost = min_time_table()
    V, policy, _ = value_iteration(table, cost, SolverOptions(discount=1.0, tol=1e-12, max_iter=100))
    x = grid.points()[:, 0]
    np.testing.assert_allclose(V, np.abs(x))
    moves = table.actions[policy, 0]
    assert np.all(moves[x > 0] == -1) and np.all(moves[x < 0] == 1)


@pytest.mark.parametrize("method", ["value_iteration", "policy_iteration"])
def test_discounted_cost_to_go_is_geometric(method):
    gamma = 0.9
    grid, table, cost = min_time_table()
    V, _, _ = solve(table, cost, SolverOptions(discount=gamma, tol=1e-13, method=method))
    k = np.abs(grid.points()[:, 0])
    np.testing.assert_allclose(V, (1 - gamma ** k) / (1 - gamma), atol=1e-9)


def test_interpolated_half_steps_give_the_same_cost_to_go():
    # half-cell moves land between grid points: multilinear lookups must still
    # make the full move optimal and the value |x|
    grid, table, cost = min_time_table(fractional=True)
    V, _, _ = value_iteration(table, cost, SolverOptions(discount=1.0, tol=1e-12, max_iter=200))
    np.testing.assert_allclose(V, np.abs(grid.points()[:, 0]), atol=1e-9)


def test_failures_are_never_chosen_when_an_alternative_exists():
    grid = Grid([np.linspace(0, 1, 11)])

    def step(states, actions):
        x, u = states[..., 0], actions[..., 0]
        reason = np.where(u > 0.5, 1, 0).astype(np.int8)  # the cheap action falls
        return x[..., None], np.ones_like(x), reason

    table = build_table(step, grid, ("u",), (np.array([0.0, 1.0]),))
    cost = np.where(table.actions[None, :, 0] > 0.5, 0.0, 100.0) * np.ones(table.failed.shape)
    for method in ("value_iteration", "policy_iteration"):
        _, policy, _ = solve(table, cost, SolverOptions(method=method, tol=1e-6))
        assert np.all(table.actions[policy, 0] == 0.0)


@pytest.fixture(scope="module")
def coarse_planar():
    problem = PlanarProblem(grid=PlanarGridSpec(n_states=61, step_angle_step=0.05, torque_step=0.1))
    table = problem.build_table()
    return problem, table, problem.cost_terms(table)


@pytest.mark.parametrize("v", [0.75, 2.5, 10.0])
def test_policy_iteration_gives_the_same_policy_as_value_iteration(coarse_planar, v):
    problem, table, terms = coarse_planar
    cost = problem.cost(terms, v)
    V_vi, pol_vi, sweeps = value_iteration(table, cost, SolverOptions(tol=1e-10))
    V_pi, pol_pi, iters = policy_iteration(table, cost, SolverOptions())
    assert sweeps > 100 > iters
    np.testing.assert_array_equal(pol_vi, pol_pi)
    np.testing.assert_allclose(V_vi, V_pi, rtol=1e-7)


def test_unknown_method_is_refused(coarse_planar):
    problem, table, terms = coarse_planar
    with pytest.raises(ValueError, match="unknown DP method"):
        solve(table, problem.cost(terms, 1.0), SolverOptions(method="magic"))


def _square(context, job):
    return context * job * job


def _fork_map_in(queue):
    from walker_dp_controller.dp import parallel
    queue.put((parallel.default_workers(), parallel.fork_map(_square, [1, 2, 3], context=2, workers=2)))


def test_fork_map_runs_in_process_inside_a_daemonic_worker():
    """A sweep cell runs in a Dask worker (a daemonic process, which may not fork): fork_map there runs
    its jobs in that process with the same results, and the default worker count is 1."""
    import multiprocessing as mp
    from walker_dp_controller.dp import parallel
    assert parallel.fork_map(_square, [1, 2, 3], context=2, workers=2) == [2, 8, 18]
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_fork_map_in, args=(q,), daemon=True)
    p.start()
    got = q.get(timeout=60)
    p.join(60)
    assert got == (1, [2, 8, 18]) and p.exitcode == 0
