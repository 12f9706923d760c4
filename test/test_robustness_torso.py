"""Robustness metrics of the walker with a torso (walker_dp_controller.analysis.robustness.torso)."""
import math
from dataclasses import replace

import numpy as np
import pytest

from walker_dp_controller.analysis.robustness import torso as rt
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary
from walker_sim import perturbations as pert
from walker_sim.models import torso
from walker_sim.models.torso import TorsoParams
from walker_sim.simulator import TorsoSimulator

pytestmark = pytest.mark.slow

QUICK = rt.TorsoRobustnessSpec.quick()
P = TorsoParams()


@pytest.fixture(scope="module")
def pols():
    lib = PolicyLibrary.load(default_policy_dir("torso"))
    return [lib.by_v(1.0), lib.by_v(5.0)]


@pytest.fixture(scope="module")
def results(pols):
    return rt.evaluate_library(PolicyLibrary(pols), QUICK)


@pytest.mark.parametrize("params", [P, TorsoParams(hip_mass=0.7, torso_mass=0.3, torso_length=0.4, leg_length=1.2)])
def test_push_velocity_change_conserves_the_right_momenta(params):
    th, ps = np.meshgrid(np.linspace(-0.4, 0.4, 5), np.linspace(-0.6, 0.6, 5))
    om, nu, J = 0.8, -0.3, 0.37
    d_om, d_nu = torso.push_velocity_change(th, ps, J, params)
    H0 = torso.angular_momentum_about_foot(th, ps, om, nu, params)
    H1 = torso.angular_momentum_about_foot(th, ps, om + d_om, nu + d_nu, params)
    np.testing.assert_allclose(H1 - H0, params.leg_length * np.cos(th) * J, rtol=1e-12, atol=1e-14)
    # the impulse passes through the hip joint: the torso's momentum about the hip is unchanged
    T0 = torso.torso_momentum_about_hip(th, ps, om, nu, params)
    T1 = torso.torso_momentum_about_hip(th, ps, om + d_om, nu + d_nu, params)
    np.testing.assert_allclose(T1, T0, atol=1e-13)
    assert np.all(d_om > 0) and np.all(d_nu < 0)          # a forward push tips the torso back


def test_push_velocity_change_is_what_the_simulator_applies():
    sim = TorsoSimulator(P, 0.9, 0.2, -0.1)
    sim.set_action(0.5, 0.1, 0.2)
    d = sim.apply_push(0.4)
    d_om, d_nu = torso.push_velocity_change(0.0, 0.2, 0.4, P)
    assert d == pytest.approx(d_om, abs=1e-14)
    assert sim.omega == pytest.approx(0.9 + d_om, abs=1e-14) and sim.nu == pytest.approx(-0.1 + d_nu, abs=1e-14)


def test_rollout_is_the_carried_rate_loop_of_the_step_map(pols):
    pol = pols[0]
    x = np.array([0.9, 0.1, 0.0])
    noise = np.array([0.05, -0.1, 0.2])
    r = rt.rollout([pol], [0], [x], 3, noise=noise[None, :])
    for k in range(3):
        a = pol.lookup(np.array([[np.clip(x[0] + noise[k], 0, 3), x[1]]]))
        s = torso.step_map(x[0], x[1], a["step_angle"][0], a["ankle_torque"][0], a["torso_target"][0], P,
                           torso_rate=x[2])
        x = np.array([s.next_pitch_rate, s.next_torso_angle, s.next_torso_rate], dtype=float)
        assert r.rates[0, k + 1] == pytest.approx(x[0], abs=1e-12)
    np.testing.assert_allclose(r.final[0], x, atol=1e-12)
    assert r.alive[0] and x[2] != 0.0                     # the torso rate at TOP is carried, not dropped


def test_rollout_agrees_with_the_1ms_simulator(pols):
    pol = pols[1]
    x0 = np.array([1.2, 0.0, 0.05])
    tops, why = rt.simulate_push(pol, x0, 0.0, 6)
    r = rt.rollout([pol], [0], [x0], 6)
    assert why == "" and r.alive[0]
    np.testing.assert_allclose(tops[:, 0], r.rates[0], atol=1e-6)
    np.testing.assert_allclose(tops[-1, 1], r.final[0, 1], atol=1e-6)


def test_equilibrium_is_a_fixed_point_in_its_own_basin(pols, results):
    xs = np.array([r.x_star for r in results])
    one = rt.rollout(pols, [0, 1], xs, 1)
    np.testing.assert_allclose(one.final, xs, atol=1e-9)
    dp = np.array([[*r.x_star_dp, 0.0] for r in results])    # the DP's equilibrium, torso rate dropped
    r = rt.rollout(pols, [0, 1, 0, 1], np.concatenate([xs, dp]), QUICK.steps)
    assert rt.converged(r, np.concatenate([xs, xs]), QUICK).all()
    for r in results:                                         # the stored equilibrium is near the carried one
        assert abs(r.x_star[0] - r.x_star_dp[0]) < 0.02 and abs(r.x_star[1] - r.x_star_dp[1]) < 0.01


def test_basin_fraction_and_mask(pols, results):
    for pol, r in zip(pols, results):
        assert 0.0 < r.basin_fraction <= 1.0
        assert r.basin_mask.shape == (QUICK.basin_rates, QUICK.basin_torso)
        assert r.basin_count == r.basin_mask.sum()
        assert r.basin_fraction == pytest.approx(r.basin_count / r.basin_mask.size)
        grid = rt.basin_grid(pol, QUICK)
        assert grid[:, 1].min() == pytest.approx(-0.2) and grid[:, 1].max() == pytest.approx(0.5)
    # recompute some grid points one by one (including the failing ones): the mask says the same
    pol, r = pols[0], results[0]
    grid = rt.basin_grid(pol, QUICK)
    pick = [0, grid.shape[0] // 2, grid.shape[0] - 1] + list(np.nonzero(~r.basin_mask.ravel())[0][:2])
    rr = rt.rollout([pol], np.zeros(len(pick), int), grid[pick], QUICK.steps)
    xs = np.tile(r.x_star, (len(pick), 1))
    np.testing.assert_array_equal(rt.converged(rr, xs, QUICK), r.basin_mask.ravel()[pick])


def _sim_step(pol, x, J, phase=0.5):
    """One step of the 1 ms simulator from TOP state x under the policy's action, pushed by J at ``phase``."""
    sim = TorsoSimulator(P, *x)
    sim.set_action(*(float(a[0]) for a in rt.actions([pol], [0], [x[0]], [x[1]])))
    sim.schedule_push(J, at_phase=phase)
    return sim.run_to_top(10.0), sim


def test_pushed_step_is_the_1ms_simulators(pols, results):
    pol, x = pols[0], results[0].x_star
    Js = [0.0, 0.7, -0.2, -1.0, 3.5]              # none, recovered forward/backward, reversed, lift-off
    r = rt.rollout([pol] * 5, [0] * 5, np.tile(x, (5, 1)), 1, push=Js)
    assert QUICK.push_phase == 0.5
    for k, J in enumerate(Js[1:], 1):
        ev, sim = _sim_step(pol, x, J)
        assert sim.pushes_applied and sim.pushes_applied[0][1] == J
        if ev.kind == "top":
            assert r.alive[k] and ev.pitch_rate != pytest.approx(x[0], abs=1e-3)
            np.testing.assert_array_equal(r.final[k], [ev.pitch_rate, sim.psi, sim.nu])
            assert (sim.psi, sim.nu) == sim.last_top_torso
        else:
            assert not r.alive[k] and torso.REASONS[r.reason[k]] == sim.fall_reason and r.fell_at[k] == 0
    assert [torso.REASONS[c] for c in r.reason] == ["ok", "ok", "ok", "fell_back", "too_fast"]
    np.testing.assert_allclose(r.final[0], x, atol=1e-9)  # no push: the step map, at its fixed point
    # the pushed step on the simulator, then the step map, is the simulator's closed loop for every step
    for J in (0.7, -0.2):
        tops, why = rt.simulate_push(pol, x, J, 8)
        rr = rt.rollout([pol], [0], [x], 8, push=[J])
        assert why == "" and rr.alive[0] and tops.shape[0] == 9
        np.testing.assert_allclose(tops[:, 0], rr.rates[0], atol=1e-6)
    # the push acts mid-stance at theta = phase * phi / 2, the action committed at TOP
    theta, omega = rt.rate_after_push(pol, x, 0.7)
    phi = float(rt.actions([pol], [0], [x[0]], [x[1]])[0][0])
    assert theta == pytest.approx(0.25 * phi, abs=1e-9) and omega > x[0] + 0.7


def test_push_phase_zero_is_the_top_instant_push(pols, results):
    pol, res = pols[1], results[1]
    x = res.x_star
    lift, rev = rt.push_bounds(res)
    Js = np.array([0.5 * lift, 1.05 * lift, -0.5 * rev, -1.05 * rev])
    r = rt.rollout([pol], np.zeros(4, int), np.tile(x, (4, 1)), 1, push=Js, push_phase=0.0)
    a = pol.lookup(np.array([[x[0], x[1]]]))
    d_om, d_nu = torso.push_velocity_change(0.0, x[1], Js[[0, 2]], P)
    s = torso.step_map(x[0] + d_om, x[1], a["step_angle"][0], a["ankle_torque"][0], a["torso_target"][0], P,
                       torso_rate=x[2] + d_nu)
    np.testing.assert_allclose(r.final[[0, 2]], np.stack([s.next_pitch_rate, s.next_torso_angle,
                                                          s.next_torso_rate], axis=1), atol=1e-12)
    # pushed out of the TOP range [0, 3] rad/s at TOP: a fall at once
    assert [torso.REASONS[c] for c in r.reason] == ["ok", "too_fast", "ok", "fell_back"]


def test_push_thresholds_are_sharp(pols, results):
    owner, x0, push, expect, why = [], [], [], [], []
    for i, r in enumerate(results):
        for J, fail, sgn, by in ((r.push_forward, r.push_forward_fail, 1, r.push_forward_fails_by),
                                 (r.push_backward, r.push_backward_fail, -1, r.push_backward_fails_by)):
            assert 0.0 < J < QUICK.push_max and math.isfinite(fail) and J < fail
            assert fail - J == pytest.approx(QUICK.push_max / (QUICK.scan - 1) / (QUICK.refine - 1))
            for j, ok in ((J, True), (0.5 * J, True), (fail, False)):     # recovered below, not just above
                owner.append(i), x0.append(r.x_star), push.append(sgn * j), expect.append(ok), why.append(by)
        # mid-stance, far beyond the TOP-instant bounds (lift-off / reversing push at TOP)
        lift, rev = rt.push_bounds(r)
        assert r.push_forward > lift and r.push_backward > rev
    x0 = np.array(x0)
    rr = rt.rollout(pols, owner, x0, QUICK.steps, push=push)
    np.testing.assert_array_equal(rt.converged(rr, x0, QUICK), expect)
    for k in np.nonzero(~np.array(expect))[0]:                         # fails-by: the failing run's fall
        assert why[k] == f"{torso.REASONS[rr.reason[k]]}, step {rr.fell_at[k]}"
    for k in np.nonzero(expect)[0][::2]:                               # the next TOP rate after the limit push
        r = results[owner[k]]
        assert rr.rates[k, 1] == pytest.approx((r.push_forward_top if push[k] > 0 else r.push_backward_top)[0])
    assert results[1].push_backward > results[0].push_backward   # faster walking resists a backward push better


def test_mismatch_ranges_contain_one_and_their_ends_walk(pols, results):
    xs = np.array([r.x_star for r in results])
    for r in results:
        assert r.mass[0] <= 1.0 <= r.mass[1] and r.leg_length[0] <= 1.0 <= r.leg_length[1]
        assert 0.0 <= r.torque_limit < 1.0
    # the heavier and the shorter-legged walker at the ends found walk (held speed)
    for key, s in (("mass_scale", [r.mass[1] for r in results]),
                   ("leg_length_scale", [r.leg_length[0] for r in results])):
        for v in set(s):
            i = [k for k, x in enumerate(s) if x == v]
            sim = pert.ModelMismatch(**{key: v}).apply(P)
            assert rt.held(rt.rollout(pols, i, xs[i], QUICK.steps, sim), xs[i], QUICK).all(), (key, v)
    # a per-trajectory torque limit is the ModelMismatch torque-limit scale, and a smaller one fails
    s = 0.5 * (results[0].torque_limit + results[1].torque_limit) + 0.05
    a = rt.rollout(pols, [0, 1], xs, 3, torque_limit=[s, s])
    b = rt.rollout(pols, [0, 1], xs, 3, pert.ModelMismatch(torque_limit_scale=s).apply(P))
    np.testing.assert_array_equal(a.rates, b.rates)
    low = [max(r.torque_limit - 0.1, 0.0) for r in results]
    assert not rt.held(rt.rollout(pols, [0, 1], xs, QUICK.steps, torque_limit=low), xs, QUICK).any()


def test_noise_threshold(pols, results):
    for r in results:
        assert 0.0 < r.noise <= QUICK.noise_max
    base = np.array([pert.TopNoise(1.0, s).samples(QUICK.steps) for s in range(QUICK.seeds)])
    pol, r = pols[0], results[0]
    if r.noise < QUICK.noise_max:
        n = QUICK.seeds
        ok = rt.rollout([pol], np.zeros(n, int), np.tile(r.x_star, (n, 1)), QUICK.steps, noise=r.noise * base)
        assert ok.alive.all()


def test_sim_check_agrees_on_the_push_thresholds(pols, results):
    spec = rt.TorsoRobustnessSpec.quick()
    checks = rt.sim_checks(pols[0], results[0], spec)
    assert len(checks) == 4
    assert [c[1] for c in checks] == [True, False, True, False]   # each threshold recovers, the next push fails
    assert all(c[1] == c[2] for c in checks), checks


def test_report_and_figures(results, tmp_path):
    results = [replace(r, sim_checks=[("forward threshold", True, True), ("forward first failing", False, False)])
               for r in results]
    text = rt.format_report(results, QUICK, 12.3, "walker_dp robustness --model torso --quick")
    assert "## Findings" in text and "terrain is not covered" in text.lower() and "nan" not in text
    assert "**4 of 4**" in text and "at_phase=0.5" in text and "phase 0.5 of the first step" in text
    top = rt.format_report(results, replace(QUICK, push_phase=0.0), 1.0, "x")     # the TOP-instant push's table
    assert "lift-off / reversing push (N s)" in top and "at_phase=0)" in top and "nan" not in top
    for r in results:
        assert f"| {r.v:g} | {r.forward_speed:.3f} |" in text
    assert len(rt.findings(results, QUICK)) >= 5
    files = rt.write_figures(results, QUICK, tmp_path)
    assert [f.name for f in files] == ["robustness_torso_push.png", "robustness_torso_basin.png"]
    assert all(f.read_bytes()[:4] == b"\x89PNG" for f in files)
    assert rt.TorsoRobustnessSpec().to_dict()["steps"] == 30
