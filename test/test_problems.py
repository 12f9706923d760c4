"""The problem interface: every registered walker's problem module has the hooks the tools use."""
import numpy as np
import pytest

from walker_sim import walkers
from walker_dp_controller import closed_loop
from walker_dp_controller.dp import costs
from walker_dp_controller.dp.grid import Grid
from walker_dp_controller.dp.solver import TransitionTable
from walker_dp_controller.problems import base, get_problem
from walker_dp_controller.problems.planar import PlanarProblem
from walker_dp_controller.problems import module_of

HOOKS = ("problem", "VELOCITIES", "STATE_NAMES", "ACTION_NAMES", "stepmap_json", "equilibrium_row",
         "format_equilibria", "ANALYSIS")


@pytest.mark.parametrize("name", walkers.names())
def test_every_walker_module_has_the_hooks(name):
    mod = module_of(name)
    for hook in HOOKS:
        assert hasattr(mod, hook), (name, hook)
    prob = get_problem(name)
    assert isinstance(prob, base.Problem) and prob.model == name
    assert tuple(prob.state_names) == walkers.get(name).state_names == tuple(mod.STATE_NAMES)
    assert set(prob.action_names) == set(walkers.get(name).action_names) == set(mod.ACTION_NAMES)
    meta = prob.metadata(__import__("walker_dp_controller.dp.solver", fromlist=["SolverOptions"]).SolverOptions())
    assert {"params", "weights", "discount", "grid", "fail_cost"} <= set(meta)
    assert ("torso" in meta["weights"]) == ("torso_target" in prob.action_names)


@pytest.mark.parametrize("name", walkers.names())
def test_stepmap_json_contract_for_every_walker(name):
    mod = module_of(name)
    state = {n: 0.0 for n in mod.STATE_NAMES} | {"pitch_rate": 1.0}
    action = {n: 0.0 for n in mod.ACTION_NAMES} | {"step_angle": 0.5, "ankle_torque": 0.3}
    out = mod.stepmap_json(state, action)
    assert set(out) == {"next_state", "step_time", "fell", "reason"}
    assert out["reason"] == "ok" and out["fell"] is False
    assert set(mod.STATE_NAMES) <= set(out["next_state"])
    assert 0.5 < out["next_state"]["pitch_rate"] < 1.5 and 0.2 < out["step_time"] < 1.0


def test_unknown_names_are_refused():
    with pytest.raises(ValueError):
        get_problem("biped9000")
    with pytest.raises(ValueError):
        module_of("torso").problem("planar")


def test_axes_never_step_past_their_bounds():
    a = base.axis(0.2, 0.98, 0.04)
    assert a[0] == 0.2 and a[-1] <= 0.98 and a.size == 20
    s = base.sym_axis(0.25, 0.125)
    assert s.tolist() == [-0.25, -0.125, 0.0, 0.125, 0.25]


def test_clip_actions_keeps_the_simulators_limits():
    p = walkers.get("roll").model_module().RollParams()
    phi, tau, roll = base.clip_actions(("step_angle", "ankle_torque", "step_roll"), (1.5, -1 - 1e-16, 0.7), p)
    assert 0 < phi < p.max_step_angle and tau == -p.max_ankle_torque and roll == p.max_step_roll
    arr = base.clip_actions(("ankle_torque",), (np.array([-3.0, 0.2, 3.0]),), p)[0]
    assert arr.tolist() == [-p.max_ankle_torque, 0.2, p.max_ankle_torque]
    with pytest.raises(KeyError):
        base.action_limits("jump_height", p)


def _table(action_names, actions, step_time):
    g = Grid([np.array([0.0, 1.0])])
    S, A = step_time.shape
    return TransitionTable(g, action_names, tuple(np.unique(actions[:, i]) for i in range(actions.shape[1])),
                           actions, np.zeros((S, A, 1)), step_time, np.zeros((S, A), bool), np.zeros((S, A), np.int8))


def test_the_shared_cost_is_equation_3_for_the_planar_walker():
    prob = PlanarProblem()
    actions = np.array([[0.3, -0.5], [0.6, 0.5], [0.9, 1.0]])
    T = np.array([[0.4, 0.5, 0.6], [0.7, 0.8, 0.9]])
    c = prob.cost(prob.cost_terms(_table(prob.action_names, actions, T)), 2.0)
    ref = costs.planar_cost(actions[None, :, 0], actions[None, :, 1], T, 2.0)
    np.testing.assert_allclose(c, ref, rtol=1e-14)
    direct = prob.cost_from_actions({"step_angle": actions[:, 0], "ankle_torque": actions[:, 1]}, T[0], 2.0)
    np.testing.assert_allclose(direct, ref[0], rtol=1e-14)


def test_the_roll_cost_adds_the_lateral_swing_of_equation_4():
    prob = get_problem("roll")
    actions = np.array([[0.5, 0.2, 0.3], [0.5, 0.0, 0.3]])   # (step_angle, step_roll, ankle_torque)
    T = np.array([[0.5, 0.5]])
    c = prob.cost(prob.cost_terms(_table(prob.action_names, actions, T)), 1.0)
    assert c[0, 0] - c[0, 1] == pytest.approx((0.2 / 0.5 ** 2) ** 2, rel=1e-12)


def test_closed_loop_hooks_come_from_the_registry():
    assert closed_loop.loop_of("planar") is module_of("planar").CLOSED_LOOP
    assert closed_loop.loop_of("torso-vertical") is closed_loop.loop_of("torso")
    with pytest.raises(ValueError, match="not available"):
        closed_loop.loop_of("roll")
