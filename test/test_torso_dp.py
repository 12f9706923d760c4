"""Torso DP on a tiny grid: table layout, vertical slice, eq. (5), solver agreement, file format."""
import dataclasses

import numpy as np
import pytest

from walker_sim.models import torso
from walker_sim.models.torso import TorsoParams
from walker_dp_controller.dp.solver import SolverOptions, build_table, solve
from walker_dp_controller.policy import PolicyLibrary, load_policy
from walker_dp_controller.design import design_libraries, design_library
from walker_dp_controller.dp.refine import refine_policies
from walker_dp_controller.problems.torso import (TorsoGridSpec, TorsoProblem, build_torso_table, equilibria,
                                                 restrict_table, servo_tracking)

pytestmark = pytest.mark.slow

P = TorsoParams()
TINY = TorsoGridSpec(n_pitch_rates=7, torso_lo=-0.2, torso_hi=0.4, torso_state_step=0.2,
                     torso_target_step=0.2, step_angle_min=0.3, step_angle_max=0.9,
                     step_angle_step=0.1, torque_step=0.5)


@pytest.fixture(scope="module")
def table():
    return build_torso_table(P, TINY, dtype=np.float64)


def test_grid_spec_axes():
    g = TorsoGridSpec()
    phi, tau, psid = g.action_axes(P)
    assert phi[0] == pytest.approx(0.2) and phi[-1] == pytest.approx(0.96) and phi.size == 20
    assert phi[-1] < P.max_step_angle  # the axis never steps past its upper bound
    assert tau.size == 11 and psid.size == 8 and 0.0 in psid
    assert g.action_axes(P, vertical=True)[2].tolist() == [0.0]
    sg = g.state_grid(P)
    assert sg.shape == (121, 8) and sg.axes[1][0] == pytest.approx(-0.2)
    with pytest.raises(ValueError):
        build_torso_table(P, TorsoGridSpec(step_angle_max=1.2, n_pitch_rates=2))


def test_fast_table_matches_the_generic_builder(table):
    def step_fn(states, actions):
        r = torso.step_map(states[..., 0], states[..., 1], actions[..., 0], actions[..., 1],
                           actions[..., 2], P)
        return np.stack([r.next_pitch_rate, r.next_torso_angle], axis=-1), r.step_time, r.reason

    ref = build_table(step_fn, TINY.state_grid(P), table.action_names, TINY.action_axes(P), chunk=8)
    np.testing.assert_array_equal(table.actions, ref.actions)
    np.testing.assert_array_equal(table.reason, ref.reason)
    ok = ~table.failed
    assert ok.sum() > 0.3 * ok.size
    np.testing.assert_allclose(table.next_state[ok], ref.next_state[ok], atol=1e-12)
    np.testing.assert_allclose(table.step_time[ok], ref.step_time[ok], atol=1e-12)


def test_vertical_table_is_the_zero_target_slice(table):
    sub = restrict_table(table, 0.0)
    direct = build_torso_table(P, TINY, vertical=True, dtype=np.float64)
    np.testing.assert_array_equal(sub.actions, direct.actions)
    np.testing.assert_array_equal(sub.reason, direct.reason)
    np.testing.assert_allclose(sub.next_state[~sub.failed], direct.next_state[~direct.failed], atol=1e-12)
    with pytest.raises(ValueError):
        restrict_table(table, 0.1)


def test_cost_is_equation_5(table):
    prob = TorsoProblem(P, TINY)
    terms = prob.cost_terms(table)
    s, a = np.nonzero(~table.failed)
    s, a = s[0], a[0]
    phi, tau, psid = table.actions[a]
    T = table.step_time[s, a]
    c = 10 * tau ** 2 + (phi / T ** 2) ** 2 + 10 * (2 * np.sin(phi / 2) / T - 1.7) ** 2 + 100 * psid ** 2
    assert prob.cost(terms, 1.7)[s, a] == pytest.approx(c, rel=1e-12)


def test_policy_and_value_iteration_agree_on_the_torso_table(table):
    prob = TorsoProblem(P, TINY)
    cost = prob.cost(prob.cost_terms(table), 2.0)
    V1, p1, _ = solve(table, cost, SolverOptions(method="policy_iteration"))
    V2, p2, _ = solve(table, cost, SolverOptions(method="value_iteration", tol=1e-9))
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_allclose(V1, V2, rtol=1e-6)


def test_design_save_load_and_equilibrium_is_a_fixed_point(table, tmp_path):
    prob = TorsoProblem(P, TINY)
    pols, timings = design_library(prob, (1.0, 3.0), tmp_path, table=table)
    assert len(timings["solve_seconds"]) == 2
    lib = PolicyLibrary.load(tmp_path)
    assert lib.model == "torso" and len(lib.policies) == 2
    pol = load_policy(tmp_path / "v03.00.npz")
    assert pol.state_names == ("pitch_rate", "torso_angle")
    assert pol.action_names == ("step_angle", "ankle_torque", "torso_target")
    e = pol.equilibrium
    assert e["converged"]
    phi, tau, psid = pol.action(e["top_pitch_rate"], e["top_torso_state"])
    r = torso.step_map(e["top_pitch_rate"], e["top_torso_state"], phi, tau, psid, P)
    assert float(r.next_pitch_rate) == pytest.approx(e["top_pitch_rate"], abs=1e-6)
    assert float(r.next_torso_angle) == pytest.approx(e["top_torso_state"], abs=1e-6)
    # the batched solver and a second call agree
    again = equilibria([pol], P, guesses=[[e["top_pitch_rate"], e["top_torso_state"]]])[0]
    assert again["top_pitch_rate"] == pytest.approx(e["top_pitch_rate"], abs=1e-8)


def test_vertical_design_holds_the_torso_at_zero(table):
    prob = TorsoProblem(P, TINY, vertical=True)
    pols, _ = design_library(prob, (2.0,), table=table)
    assert pols[0].model == "torso-vertical"
    assert np.all(pols[0].actions["torso_target"] == 0.0)
    assert pols[0].equilibrium["torso_angle"] == 0.0


def test_both_sets_from_one_table_match_their_own_designs(table, tmp_path):
    """What `walker_dp solve --model torso --vertical-out DIR` does: torso-vertical on the torso table."""
    grid = dataclasses.replace(TINY, refine_levels=1)    # one refinement round shows the sharing as well as three
    probs = [TorsoProblem(P, grid), TorsoProblem(P, grid, vertical=True)]
    done, shared = design_libraries(probs, (2.0,), [tmp_path / "torso", tmp_path / "torso_vertical"], table=table)
    assert shared is table and done[1][1]["table_seconds"] == 0.0
    for prob, (pols, _), d in zip(probs, done, ("torso", "torso_vertical")):
        alone, _ = design_library(prob, (2.0,), table=table)
        np.testing.assert_array_equal(pols[0].value, alone[0].value)
        assert pols[0].equilibrium == alone[0].equilibrium
        assert PolicyLibrary.load(tmp_path / d).model == prob.model


def test_servo_tracking_report(table):
    rep = servo_tracking(table)
    assert rep["n"] == int((~table.failed).sum())
    assert 0 <= rep["angle_error_pct"]["50"] <= rep["angle_error_pct"]["100"]


def test_local_refinement_never_raises_the_cost_to_go(table):
    prob = TorsoProblem(P, TINY)
    cost = prob.cost(prob.cost_terms(table), 2.0)
    V0, p0, _ = solve(table, cost, SolverOptions())
    [(V1, acts, _)] = refine_policies(prob, table, [2.0], [(V0, p0)], dtype=np.float64)
    assert np.all(V1 <= V0 + 1e-9 * np.abs(V0))
    assert np.any(V1 < V0 - 1e-6)
    assert np.all((acts[:, 0] >= TINY.step_angle_min) & (acts[:, 0] <= TINY.step_angle_max))
    assert np.all(np.abs(acts[:, 1]) <= 1.0)
    assert np.all((acts[:, 2] >= TINY.torso_lo) & (acts[:, 2] <= TINY.torso_hi))


def test_refinement_with_a_short_list_of_table_actions_is_still_exact(table):
    prob = TorsoProblem(P, TINY)
    solved = [solve(table, prob.cost(prob.cost_terms(table), v), SolverOptions())[:2] for v in (1.0, 4.0)]
    full = refine_policies(prob, table, [1.0, 4.0], solved, dtype=np.float64, keep=10 ** 6)
    short = refine_policies(prob, table, [1.0, 4.0], solved, dtype=np.float64, keep=3)
    for (V1, a1, _), (V2, a2, _) in zip(full, short):
        np.testing.assert_allclose(V2, V1, rtol=1e-9)
        np.testing.assert_allclose(a2, a1)


def test_table_and_refinement_do_not_depend_on_the_worker_split():
    """Both cores: the table's groups and the refinement's velocities split over processes, same numbers."""
    one, two = (build_torso_table(P, TINY, workers=w) for w in (1, 2))
    for name in ("next_state", "step_time", "failed", "reason", "index", "weight", "torso_rate"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name), err_msg=name)
    prob = TorsoProblem(P, TINY)
    vs = [1.0, 2.5, 4.0]
    solved = [solve(one, prob.cost(prob.cost_terms(one), v), SolverOptions())[:2] for v in vs]
    serial = prob.refine(one, vs, solved, SolverOptions(), workers=1)
    forked = prob.refine(one, vs, solved, SolverOptions(), workers=2)
    for (V1, a1, i1), (V2, a2, i2) in zip(serial, forked):
        np.testing.assert_array_equal(V1, V2)
        np.testing.assert_array_equal(a1, a2)
        assert i1 == i2
