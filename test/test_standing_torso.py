"""Stopping and standing of the walker with a torso: the 4-D 1 ms standing law (docs/torso_model.md)."""
import numpy as np
import pytest

from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary
from walker_dp_controller.problems.torso import TorsoStandingSpec, standing_modes
from walker_dp_controller.standing import (REST_TOL, load_standing_law, run_walk_stop_stand, stopping_search,
                                           stopping_step, stopping_value)
from walker_sim import ros_msgs
from walker_sim.models.torso import TorsoParams
from walker_sim.simulator import TorsoSimulator
from walker_sim.standing_table import StandTable


@pytest.fixture(scope="module")
def lib():
    return PolicyLibrary.load(default_policy_dir("torso"))


@pytest.fixture(scope="module")
def law():
    return load_standing_law(body="torso")


def _top(policy):
    eq = policy.equilibrium
    return eq["top_pitch_rate"], eq["torso_top_angle"], eq["torso_top_rate"]


def test_shipped_law_is_the_specs_grid_small_enough_to_ship(law):
    spec = TorsoStandingSpec()
    assert law.spec == spec and law.table.model == "torso_stand"
    for a, b in zip(law.table.state_axes, spec.grid_axes(TorsoParams())):
        np.testing.assert_allclose(a, b)
    np.testing.assert_allclose(law.transform, standing_modes()[1], atol=1e-9)
    assert law.table.metadata["solver"]["method"].startswith("policy_iteration")
    size = sum(f.stat().st_size for f in default_policy_dir("torso_stand").iterdir())
    assert size < 20e6


def test_modes_about_upright_one_unstable_pendulum_mode_and_the_servo():
    w, T = standing_modes()
    assert w[0] > 0 and np.all(w[1:] < 0)                    # only the pendulum mode grows
    assert w[0] == pytest.approx(np.sqrt(9.81 / 1.25), rel=0.01)  # about the 1.25 m centre of mass
    assert np.linalg.cond(T) < 1e3


def test_law_respects_its_limits_and_holds_upright(law):
    rng = np.random.default_rng(0)
    for x in rng.uniform([-0.5, -1.5, -0.5, -3.0], [0.5, 2.0, 0.5, 3.0], (300, 4)):
        tau, psid = law(*x)
        assert abs(tau) <= 1.0 and abs(psid) <= 1.0
    assert law.contains(0.0, 0.0, 0.0, 0.0)
    assert law.value(0.0, 0.0, 0.0, 0.0) < 0.02 * law.fail_cost
    # along the unstable mode: a small capture coordinate is held, a large one is not
    assert law.contains(0.02, 0.0, 0.0, 0.0) and not law.contains(0.0, 1.2, 0.0, 0.0)


@pytest.mark.parametrize("v", [0.5, 2.5, 5.0, 10.0])
def test_a_stopping_step_lands_in_the_basin_from_each_speed(lib, law, v):
    st = stopping_step(_top(lib.by_v(v)), law)
    assert st is not None
    phi, tau, psid, value = st
    assert 0.0 < phi < 1.0 and abs(tau) <= 1.0 and abs(psid) <= 1.0 and value < 0.1 * law.fail_cost
    assert stopping_value([_top(lib.by_v(v))], [st[:-1]], law)[0] < 0.1 * law.fail_cost   # it lands there


def test_shipped_stopping_table_is_the_search_at_its_nodes(law):
    table = law.stopping
    assert table is not None and table.state_names == ("pitch_rate", "torso_angle", "torso_rate")
    for a, b in zip(table.state_axes, TorsoStandingSpec().stopping_axes(TorsoParams())):
        np.testing.assert_allclose(a, b)
    assert table.metadata["standing_law_sha256"] == law.table.metadata["content_sha256"]
    points = table.grid.points()
    value = table.value.reshape(-1)
    rng = np.random.default_rng(4)
    nodes = np.concatenate([rng.choice(np.nonzero(value < 100)[0], 3, replace=False),
                            rng.choice(np.nonzero(value >= 100)[0], 1)])
    actions, best = stopping_search(points[nodes], law)
    for k, (i, a, v) in enumerate(zip(nodes, actions, best)):
        if k < 3:
            assert v == pytest.approx(value[i], rel=1e-12)
            assert tuple(a) == tuple(table.actions[n].reshape(-1)[i] for n in table.action_names)
        else:
            assert not np.isfinite(v) and value[i] == law.fail_cost


def test_the_stopping_tables_steps_land_in_the_basin_near_the_search(law):
    """Between the nodes: a seeded sample of walking TOP states, the table's step against the search's."""
    tops = np.random.default_rng(5).uniform([0.3, -0.1, -0.05], [2.1, 0.4, 0.0], (10, 3))
    steps = [stopping_step(x, law) for x in tops]
    assert all(st is not None for st in steps)
    _, best = stopping_search(tops, law)
    value = stopping_value(tops, [st[:-1] for st in steps], law)
    assert np.all(value < 0.1 * law.fail_cost) and np.all(value <= best + 1.0)


def test_stands_5_s_after_the_stopping_step_then_walks_again(lib, law):
    target = lib.by_v(1.0)
    r = run_walk_stop_stand(lib.by_v(5.0), law, resume_policy=target, slow_policy=lib.policies[0],
                            walk_for=2.0, stand_for=5.0, walk_again=6.0)
    assert not r.fell, r.fall_reason
    assert r.rest_time - r.stop_time <= 5.0
    standing = (r.t >= r.rest_time) & (r.t < r.resume_time)
    assert r.t[standing][-1] - r.t[standing][0] >= 4.99
    assert np.all(np.abs(r.theta[standing]) < REST_TOL) and np.all(np.abs(r.omega[standing]) < REST_TOL)
    assert np.all(np.abs(r.extra[standing]) < REST_TOL)        # the torso too: psi and nu
    after = [x for (t, x, _d) in r.tops if t > r.resume_time]
    assert len(after) >= 5
    assert abs(after[-1] - target.equilibrium["top_pitch_rate"]) < 0.05


def test_stopping_from_a_slow_and_a_fast_speed_rests_within_5_s(lib, law):
    for v in (0.5, 10.0):
        r = run_walk_stop_stand(lib.by_v(v), law, slow_policy=lib.policies[0], walk_for=1.5, stand_for=0.2,
                                record_every=10)
        assert not r.fell, (v, r.fall_reason)
        assert r.rest_time - r.stop_time <= 5.0, v


def test_torso_simulator_takes_the_stopping_steps_torso_target(law):
    sim = TorsoSimulator(None, 1.0)
    sim.request_stop(0.4, -0.5, law, -0.1)
    assert sim.mode == "stopping" and sim.torso_target == -0.1
    while sim.mode != "stand":
        sim.advance()
    sim.advance()
    tau, psid = law(sim.theta, sim.omega, sim.psi, sim.nu)
    assert sim.torso_target == pytest.approx(psid, abs=0.05)


def test_stand_law_message_round_trip_4d(law):
    t = law.table
    dims, off, data = ros_msgs.stand_law_values(t.state_axes, [t.actions[n].reshape(-1) for n in law.spec.action_names],
                                                law.spec.grid_names, law.transform)
    assert dims[-1][:2] == ("action", 2) and off == 8 + 16
    axes, tables, T = ros_msgs.parse_stand_law(dims, off, data, (1.0, 1.0), law.spec.grid_names)
    same = StandTable(axes, tables, (1.0, 1.0), T)
    rng = np.random.default_rng(2)
    for x in rng.uniform([-0.3, -0.5, -0.3, -2.0], [0.3, 1.5, 0.3, 2.0], (50, 4)):
        assert same(*x) == pytest.approx(law(*x), abs=1e-12)
    with pytest.raises(ros_msgs.MessageError, match="layout"):
        ros_msgs.parse_stand_law(dims, off, data, (1.0,), ("stance_pitch", "stance_pitch_rate"))
    with pytest.raises(ros_msgs.MessageError, match="values"):
        ros_msgs.parse_stand_law(dims, off, data[:-1], (1.0, 1.0), law.spec.grid_names)


def test_planar_stand_law_message_keeps_its_layout():
    dims, off, data = ros_msgs.stand_law_values([[0.0, 1.0], [0.0, 1.0, 2.0]], [[0.1] * 6])
    assert dims == [("stance_pitch", 2, 6), ("stance_pitch_rate", 3, 3)] and off == 4
    assert data[:4] == [0.0, 1.0, 0.0, 2.0]
    axes, tables, T = ros_msgs.parse_stand_law(dims, off, data)
    assert T is None and len(tables) == 1 and tables[0].shape == (2, 3)


def test_leaving_stand_makes_the_standing_state_the_top(law):
    """The TOP after standing carries the torso's state now (not the last walking TOP's lean)."""
    sim = TorsoSimulator(None, 1.0, 0.2)
    st = stopping_step((1.0, 0.2, 0.0), law)
    sim.request_stop(st[0], st[1], law, st[2])
    while sim.time < 3.0:
        sim.advance()
    assert sim.mode == "stand" and sim.at_rest() and not sim.fallen
    sim.release_stand()
    assert sim.last_top_torso == (sim.psi, sim.nu) and abs(sim.last_top_torso[0]) < REST_TOL


def test_solve_stand_names_the_walkers_that_stand(capsys):
    from walker_dp_controller.cli import main
    with pytest.raises(SystemExit) as e:
        main(["solve-stand", "--model", "roll", "--out", "unused"])
    assert e.value.code != 0 and "invalid choice: 'roll'" in capsys.readouterr().err
