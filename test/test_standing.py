"""Stopping and standing on the time-resolved state (beyond the paper, its Section VI gap)."""
import shutil

import numpy as np
import pytest

from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyFileError, PolicyLibrary
from walker_dp_controller.standing import (REST_TOL, STOP_DIR, load_standing_law, run_walk_stop_stand,
                                           stopping_search, stopping_step, stopping_value)
from walker_sim.simulator import Simulator


@pytest.fixture(scope="module")
def lib():
    return PolicyLibrary.load(default_policy_dir("planar"))


@pytest.fixture(scope="module")
def law():
    return load_standing_law()


@pytest.mark.slow
def test_solve_stand_writes_the_shipped_standing_law_and_stopping_table(tmp_path, capsys):
    from walker_dp_controller.cli import main
    assert main(["solve-stand", "--out", str(tmp_path)]) == 0
    assert "stopping table (301 TOP states" in capsys.readouterr().out
    shipped, fresh = load_standing_law(), load_standing_law(tmp_path)
    np.testing.assert_array_equal(fresh.table.actions["ankle_torque"], shipped.table.actions["ankle_torque"])
    for name in shipped.stopping.action_names:
        np.testing.assert_array_equal(fresh.stopping.actions[name], shipped.stopping.actions[name])
    np.testing.assert_allclose(fresh.stopping.value, shipped.stopping.value, rtol=1e-8, atol=1e-9)  # the LU's last bits


def test_standing_law_respects_the_torque_limit(law):
    rng = np.random.default_rng(0)
    for th, om in rng.uniform([-0.5, -1.5], [0.5, 2.5], (500, 2)):
        assert -1.0 <= law(th, om) <= 1.0


def test_capture_band_matches_the_linear_pendulum_bound(law):
    # linearised, |theta + omega / w0| < tau_max / (m g l) is capturable at theta = 0
    w0 = np.sqrt(9.81)
    assert law.contains(0.0, 0.8 * w0 / 9.81)
    assert not law.contains(0.0, 1.3 * w0 / 9.81)


@pytest.mark.parametrize("v", [0.5, 1.0, 2.5, 5.0, 10.0])
def test_a_stopping_step_exists_from_each_equilibrium(lib, law, v):
    top = lib.by_v(v).equilibrium["top_pitch_rate"]
    st = stopping_step(top, law)
    assert st is not None and np.isfinite(stopping_value([top], [st[:-1]], law)[0])


def test_the_stopping_tables_steps_land_as_well_as_the_search(law):
    rates = np.random.default_rng(3).uniform(0.05, 2.0, 100)
    steps = [stopping_step(x, law) for x in rates]
    assert all(st is not None for st in steps)
    _, best = stopping_search(rates[:, None], law)
    value = stopping_value(rates[:, None], [st[:-1] for st in steps], law)
    assert np.all(np.isfinite(value)) and np.all(value <= best + 0.05)
    assert np.allclose([st[-1] for st in steps], value, atol=0.1)      # the table's value is the landing's


def test_without_a_stopping_table_the_step_is_searched(tmp_path, law):
    for name in ("index.json", "v00.00.npz"):
        shutil.copy(default_policy_dir("planar_stand") / name, tmp_path / name)
    bare = load_standing_law(tmp_path)
    assert bare.stopping is None
    actions, value = stopping_search([[1.0]], law)
    assert stopping_step(1.0, bare) == pytest.approx(tuple(actions[0]) + (value[0],))
    shutil.copytree(default_policy_dir("torso_stand") / STOP_DIR, tmp_path / STOP_DIR)
    with pytest.raises(PolicyFileError, match="not a stopping table of model 'planar'"):
        load_standing_law(tmp_path)


def test_from_every_library_speed_the_walker_comes_to_rest_within_5_s(lib, law):
    for p in lib.policies:
        r = run_walk_stop_stand(p, law, slow_policy=lib.policies[0], walk_for=4.0, stand_for=1.0,
                                record_every=5)
        assert not r.fell, (p.v, r.fall_reason)
        assert r.rest_time - r.stop_time <= 5.0, p.v


def test_stands_for_60_s_then_walks_again_and_reaches_the_command(lib, law):
    target = lib.by_v(2.5)
    r = run_walk_stop_stand(lib.by_v(10.0), law, resume_policy=target, slow_policy=lib.policies[0],
                            stand_for=60.0, walk_again=8.0, record_every=1)
    assert not r.fell
    standing = (r.t >= r.rest_time) & (r.t < r.resume_time)
    assert r.t[standing][-1] - r.t[standing][0] >= 59.9
    assert np.all(np.abs(r.theta[standing]) < REST_TOL) and np.all(np.abs(r.omega[standing]) < REST_TOL)
    after = [x for (t, x, _d) in r.tops if t > r.resume_time]
    assert len(after) >= 10
    settle = next(i for i in range(len(after)) if all(abs(y - target.equilibrium["top_pitch_rate"]) <= 0.03
                                                      for y in after[i:]))
    assert settle <= 10


def test_stand_mode_loses_balance_when_pushed_out_of_the_basin(law):
    sim = Simulator()
    sim.request_stop(0.5, 0.5, law)
    while sim.mode != "stand":
        sim.advance()
    sim.omega += 3.0  # a large push forward
    for _ in range(3000):
        sim.advance()
    assert sim.fallen and sim.fall_reason == "lost_balance"


def test_resume_walking_needs_stand_mode():
    with pytest.raises(ValueError, match="needs mode 'stand'"):
        Simulator().resume_walking(0.5, 0.5)
