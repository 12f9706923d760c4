"""Robustness metrics and report of the 3D walker with roll (walker_dp_controller.analysis.robustness.roll)."""
import dataclasses

import numpy as np
import pytest

from walker_dp_controller.analysis.robustness import roll as rr
from walker_dp_controller.cli_support import load_library
from walker_dp_controller.problems.roll import policy_actions, run_roll
from walker_sim import perturbations as pert
from walker_sim.models import roll

pytestmark = pytest.mark.slow

QUICK = rr.RollRobustnessSpec.quick()
P = roll.RollParams()


def _res(span):
    return span / (QUICK.scan - 1) / (QUICK.refine - 1)


@pytest.fixture(scope="module")
def lib():
    return load_library("roll")


@pytest.fixture(scope="module")
def results(lib):
    """The quick protocol on one policy (each metric's properties hold for every policy; the whole
    library is the report's, `make robustness`)."""
    return {v: rr.evaluate_policy(lib.by_v(v), QUICK) for v in (5.0,)}


def test_push_velocity_change_is_the_impulse_across_the_leg():
    p = roll.RollParams(mass=1.7, leg_length=1.3)
    th, ph, J = 0.31, -0.17, np.array([0.8, -0.45, 0.0])
    dw, dr = roll.push_velocity_change(th, ph, J[0], J[1], p)
    e = roll.leg_vector(th, ph)
    expected = (J - J.dot(e) * e) / p.mass
    dv = roll.hip_velocity(th, ph, 0.4 + dw, -0.2 + dr, p) - roll.hip_velocity(th, ph, 0.4, -0.2, p)
    np.testing.assert_allclose(dv, expected, atol=1e-12)
    assert abs(dv.dot(e)) < 1e-12 and np.linalg.norm(dv) > 0.3
    # at TOP and upright: 1 N s is 1/(m l) rad/s of pitch or roll rate
    np.testing.assert_allclose(roll.push_velocity_change(0.0, 0.0, 0.5, 0.25, p),
                               (0.5 / 2.21, 0.25 / 2.21), atol=1e-12)


def test_rollout_is_the_1ms_simulator_closed_loop(lib):
    pol = lib.by_v(1.0)
    w = pol.equilibrium["top_pitch_rate"]
    run = run_roll(pol, w, 0.1, -0.2, 8)
    r = rr.rollout(pol, [[w, 0.1, -0.2]], 8)
    assert r.alive[0] and not run.fell
    np.testing.assert_allclose(r.states[0], np.column_stack([run.pitch_rate, run.roll, run.roll_rate])[:9], atol=1e-6)
    np.testing.assert_allclose(r.final[0], [run.pitch_rate[8], run.roll[8], run.roll_rate[8]], atol=1e-6)


def test_mismatch_scaling_equals_the_mismatched_params(lib):
    pol = lib.by_v(3.0)
    rng = np.random.default_rng(3)
    n = 8
    x = np.column_stack([rng.uniform(0.8, 1.6, n), rng.uniform(-0.15, 0.15, n), rng.uniform(-0.3, 0.3, n)])
    s, r, tau = policy_actions(pol, x, P)
    tau = tau + 0.2              # some commands beyond the scaled limit
    for m, l, t in ((1.4, 1.3, 0.6), (0.7, 0.8, 1.0)):
        sp = pert.ModelMismatch(m, l, t).apply(P)
        ref = roll.step_map(x[:, 0], x[:, 1], x[:, 2], s, r, np.clip(tau, -t, t), sp)
        nx, why = rr.mismatched_step(x, s, r, tau, P, m, l, t)
        np.testing.assert_array_equal(why, ref.reason)
        ok = why == roll.OK
        assert ok.sum() >= 6
        np.testing.assert_allclose(nx[ok], np.column_stack([ref.next_pitch_rate, ref.next_roll,
                                                            ref.next_roll_rate])[ok], atol=1e-6)
    # nominal scales: exactly the nominal step map
    ref = roll.step_map(x[:, 0], x[:, 1], x[:, 2], s, r, np.clip(tau, -1, 1), P)
    nx, _ = rr.mismatched_step(x, s, r, tau)
    np.testing.assert_array_equal(nx[:, 0], ref.next_pitch_rate)


@pytest.mark.parametrize("v", [5.0])
def test_equilibrium_is_in_its_basin(results, v):
    r = results[v]
    assert r.at_equilibrium and 0.0 <= r.cycle < QUICK.tol_pitch_rate
    i, j = r.basin_rolls.index(0.0), r.basin_roll_rates.index(0.0)
    assert r.basin_map[i][j]
    assert 0.0 < r.basin_fraction <= 1.0 and 0.0 < r.pitch_basin_fraction <= 1.0
    k = int(np.argmin(np.abs(np.array(r.basin_pitch_rates) - r.x_star)))
    assert r.basin_pitch_mask[k]


@pytest.mark.parametrize("v", [5.0])
def test_push_thresholds_are_the_edge_of_recovery(lib, results, v):
    r = results[v]
    for th, hi in ((r.push_forward, QUICK.push_max), (r.push_backward, QUICK.push_max),
                   (r.push_lateral, QUICK.lateral_max)):
        assert 0.0 < th.value < hi and np.isfinite(th.value) and th.fail is not None
    # backward: a push that stops the walker at TOP cannot be recovered
    assert r.push_backward.value < r.x_star
    lat = r.push_lateral
    assert 0.0 < lat.fail - lat.value <= _res(QUICK.lateral_max) + 1e-12
    pol = lib.by_v(v)
    J = np.concatenate([np.linspace(0.0, lat.value, 6), [lat.fail]])
    out = rr.rollout(pol, np.tile([r.x_star, 0.0, 0.0], (J.size, 1)), QUICK.steps,
                     push=np.column_stack([np.zeros(J.size), J]))
    ok = rr.recovered(out, r.x_star, QUICK)
    assert ok[:-1].all() and not ok[-1]          # every smaller push recovers, the first larger one fails
    ok_fail, why = rr.push_outcome(pol, r.x_star, 0.0, lat.fail, QUICK)
    assert not ok_fail and (why or "not_recovered") == lat.fails_by


def test_left_push_is_the_mirror_of_the_right_push(lib, results):
    pol, r = lib.by_v(5.0), results[5.0]
    left, _ = rr.thresholds(pol, r.x_star, QUICK, names=("push_lateral_left",))
    assert abs(left["push_lateral_left"].value - r.push_lateral.value) <= _res(QUICK.lateral_max) + 1e-12
    J = 0.8 * r.push_lateral.value
    out = rr.rollout(pol, np.tile([r.x_star, 0.0, 0.0], (2, 1)), 6, push=np.array([[0.0, J], [0.0, -J]]))
    assert out.alive.all() and abs(out.states[0, 1, 0] - r.x_star) > 1e-4   # the push did something
    np.testing.assert_allclose(out.states[1], out.states[0] * [1, -1, -1], atol=1e-9)


@pytest.mark.parametrize("v", [5.0])
def test_mismatch_ranges_contain_nominal(results, v):
    r = results[v]
    assert r.mass[0] < 1.0 < r.mass[1] and r.leg_length[0] < 1.0 < r.leg_length[1]
    assert 0.0 < r.torque_limit.value < 1.0
    assert r.noise.value > 0.0 and r.roll_noise.value > 0.0


def test_sim_check_agrees_on_the_lateral_threshold(lib, results):
    pol, r = lib.by_v(5.0), results[5.0]
    checks = rr.sim_checks(pol, r.x_star, {"forward": 0.0, "backward": 0.0, "lateral": r.push_lateral.value}, QUICK)
    assert len(checks) == 2
    assert [c[1] for c in checks] == [True, False]     # 0.97x recovers, 1.03x fails on the step map
    assert all(c[1] == c[2] for c in checks), checks


def test_report_and_figures(results, tmp_path):
    rows = [dataclasses.replace(results[5.0], v=3.0), results[5.0]]
    text = rr.format_report(rows, QUICK, 12.0, "walker_dp robustness --model roll --quick")
    for s in ("# Robustness of the 3D walker with roll", "## Findings", "flat ground", "## Basin of attraction",
              "## Largest push recovered", "## TOP noise tolerated", "## Model mismatch tolerated"):
        assert s in text
    assert f"{rows[0].push_lateral.value:.3f}; {rows[0].push_lateral.fails_by}" in text
    assert f"{min(r.push_lateral.value for r in rows):.3f} (v = " in text
    assert "Cross-check" not in text                   # no sim checks in these results
    # a policy ending on a cycle around x* is named, and left out of the push and noise spans
    cyc = dataclasses.replace(rows[0], v=0.25, cycle=0.05, push_lateral=rr.Threshold(0.0, 0.02, "no_top"))
    text2 = rr.format_report([cyc] + rows, QUICK, 1.0, "x")
    assert "v = 0.25 (+-0.050 rad/s" in text2 and "recovered over the 2 policies that settle on x* (N s)" in text2
    assert f"lateral {min(r.push_lateral.value for r in rows):.3f} (v = " in text2 and "0.000 (v = 0.25)" not in text2
    files = rr.write_figures(rows, QUICK, tmp_path)
    assert [f.name for f in files] == ["robustness_roll_push.png", "robustness_roll_basin.png"]
    assert all(f.read_bytes()[:4] == b"\x89PNG" for f in files)
    assert rr.RollRobustnessSpec.quick().to_dict()["steps"] == QUICK.steps
