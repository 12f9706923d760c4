"""The coarse-to-fine action search (dp.refine) against the exhaustive search, on small grids of two walkers.

The search starts from the exhaustive solution on a coarse action grid and
refines one level (step / 2), so every action it can pick lies on the grid
with half the step: the exhaustive search over that fine grid is the answer
it is measured against, state by state, with the search settings the
walker ships (``refine_rounds``, ``refine_starts``).
"""
import dataclasses

import numpy as np
import pytest

from walker_sim.models import roll
from walker_sim.models.roll import RollParams
from walker_dp_controller.dp.refine import StepCache, local_minima_starts, offsets, refine_policies
from walker_dp_controller.dp.solver import solve
from walker_dp_controller.problems.roll import RollGridSpec, RollProblem
from walker_dp_controller.problems.torso import TorsoGridSpec, TorsoProblem

ROLL = RollGridSpec(n_pitch_rates=11, roll_step=0.125, roll_rate_step=0.25, step_angle_min=0.2,
                    step_angle_max=0.8, step_angle_step=0.1, step_roll_step=0.25, torque_step=0.5)
TORSO = TorsoGridSpec(n_pitch_rates=7, torso_lo=-0.2, torso_hi=0.4, torso_state_step=0.2,
                      torso_target_step=0.2, step_angle_min=0.3, step_angle_max=0.9,
                      step_angle_step=0.1, torque_step=0.5)
FINER = {"roll": dict(step_angle_step=0.05, step_roll_step=0.125, torque_step=0.25),
         "torso": dict(step_angle_step=0.05, torque_step=0.25, torso_target_step=0.1)}
SHIPPED = {"roll": RollGridSpec(), "torso": TorsoGridSpec()}


def _problems(name):
    grid, cls = (ROLL, RollProblem) if name == "roll" else (TORSO, TorsoProblem)
    shipped = SHIPPED[name]
    grid = dataclasses.replace(grid, refine_rounds=shipped.refine_rounds, refine_starts=shipped.refine_starts)
    return cls(grid=grid), cls(grid=dataclasses.replace(grid, **FINER[name]))


@pytest.fixture(scope="module", params=["roll", "torso"])
def searched(request):
    """Per v: (coarse exhaustive V, coarse-to-fine V and actions, fine exhaustive V and actions)."""
    coarse, fine = _problems(request.param)
    tab, ftab = coarse.build_table(), fine.build_table()
    out = []
    for v in (0.75, 2.0):
        V0, p0, _ = solve(tab, coarse.cost(coarse.cost_terms(tab), v))
        [(V1, a1, info)] = refine_policies(coarse, tab, [v], [(V0, p0)], levels=1)
        Vf, pf, _ = solve(ftab, fine.cost(fine.cost_terms(ftab), v))
        out.append((V0, V1, a1, Vf, ftab.actions[pf], info))
    return request.param, out


def test_search_is_never_worse_than_the_coarse_grid_and_finds_the_fine_grids_action(searched):
    name, runs = searched
    for V0, V1, a1, Vf, af, info in runs:
        walk = Vf < 1e6                          # states from which the fine policy walks
        assert np.all(V1 <= V0 + 1e-9 * np.abs(V0))
        assert np.any(V1 < V0 - 1e-6)
        same = np.all(np.abs(a1 - af) < 1e-9, axis=1)[walk]
        gap = ((V1 - Vf) / np.abs(Vf))[walk]
        # measured (2026-12-25): the same action at 88-100 % of the states, the median
        # relative cost-to-go gap below 1e-4; the largest gaps (up to 4 %) sit at a few states
        # whose fine optimum is not near a local minimum of the coarse grid
        assert same.mean() >= 0.85, (name, same.mean())
        assert np.median(gap) <= 2e-4, (name, np.median(gap))
        assert np.quantile(gap, 0.9) <= 1e-2, (name, np.quantile(gap, 0.9))
        assert info["refine_candidates"] > 0


def test_local_minima_starts_ranks_the_separate_minima():
    # two action axes, 4 x 3: local minima at (0, 0), q = 1, and (3, 2), q = 2; (1, 0) and (3, 1)
    # are lower than (3, 2) but each has a lower neighbour
    q = np.array([[1.0, 3, 5, 1.5, 4, 6, 7, 8, 3.5, 9, 2.5, 2.0]])
    assert local_minima_starts(q, (4, 3), 2).tolist() == [[0, 11]]
    assert local_minima_starts(q, (4, 3), 3).tolist() == [[0, 11, 0]]     # fewer minima: the best again


def test_offsets_hold_the_actions_whose_step_is_zero():
    o = offsets([0.1, 0.0, 0.2])
    assert o.shape == (9, 3) and np.all(o[0] == 0) and np.all(o[:, 1] == 0)


def test_roll_step_map_reads_each_groups_own_hip_angles_as_one_by_one():
    """The local search's candidates share phase 1 per (state, torque) with their own (step angle, step roll)."""
    p = RollParams()
    rng = np.random.default_rng(4)
    n = 40
    st = np.stack([rng.uniform(0.4, 2.0, n), rng.uniform(-0.2, 0.2, n), rng.uniform(-0.4, 0.4, n)], 1)
    u = np.stack([rng.uniform(0.3, 0.8, n), rng.uniform(-0.3, 0.3, n), rng.uniform(-0.8, 0.8, n)], 1)
    c = np.clip(u[:, None, :] + offsets([0.05, 0.05, 0.25]) * 0.5, [0.2, -0.5, -1.0], [0.9, 0.5, 1.0])
    x = np.broadcast_to(st[:, None, :], c.shape)
    grouped = roll.step_map(*np.moveaxis(x, -1, 0), *np.moveaxis(c, -1, 0), p)
    keys = np.stack([x[..., 0].ravel(), x[..., 1].ravel(), x[..., 2].ravel(), c[..., 2].ravel()], 1)
    alone = roll._diag_groups(keys, c[..., 0].ravel(), c[..., 1].ravel(), p, np.float64, 200_000)
    np.testing.assert_array_equal(grouped.reason.ravel(), alone[4])
    assert np.mean(alone[4] == 0) > 0.5
    for a, b in zip(grouped[:4], alone[:4]):
        np.testing.assert_array_equal(a.ravel(), b)


def test_step_cache_returns_the_step_maps_results_and_evaluates_each_pair_once():
    coarse, _ = _problems("torso")
    states = coarse.grid.state_grid(coarse.params).points()
    step, lo, hi = (np.asarray(a, dtype=float) for a in coarse.local_search())
    cache = StepCache(coarse, states, step, lo, hi, 2, np.float32)
    rng = np.random.default_rng(1)
    n = 300
    si = rng.integers(0, states.shape[0], n)
    lattice = [np.arange(lo[d], hi[d] + 1e-9, step[d] / 4) for d in range(3)]
    acts = np.stack([rng.choice(a, n) for a in lattice], axis=1)
    acts[-1, 0] = lo[0] + step[0] / 3                      # off the lattice: evaluated, not cached
    first = cache.steps(si[:200], acts[:200])
    again = cache.steps(si, acts)                          # 100 new, 200 known, one off the lattice again
    direct = coarse.candidate_steps(states[si], acts)
    for a, b, c in zip(first, again, direct):
        np.testing.assert_array_equal(a, c[:200])
        np.testing.assert_array_equal(b, c)
    distinct = np.unique(np.column_stack([si[:-1], acts[:-1]]), axis=0).shape[0]
    assert cache.evaluated == distinct + 1 < 200 + n            # the first 200 once, not twice
