"""Invariants of the 3D walker with roll (walker_sim.models.roll) and its 1 ms simulator."""
import math

import numpy as np
import pytest

from walker_sim.models import planar, roll
from walker_sim.models.roll import RollParams
from walker_sim.simulator import RollSimulator, simulator_for

P = RollParams()


def _integrate(y, tau, seconds):
    th, ph, om, rh = (np.array([v]) for v in y)
    ath, aph = roll.stance_acceleration(th, ph, om, rh, tau, P)
    out = []
    for _ in range(int(seconds / P.dt)):
        th, ph, om, rh, ath, aph = roll._rk4(th, ph, om, rh, ath, aph, tau, P.dt, P)
        out.append((th[0], ph[0], om[0], rh[0]))
    return np.array(out)


@pytest.mark.parametrize("tau", [0.0, 0.6, -0.4])
def test_energy_conserved_along_stance(tau):
    y0 = (-0.2, 0.15, 1.1, -0.3)
    traj = _integrate(y0, tau, 0.4)
    e0 = roll.energy(*[np.array(v) for v in (y0[0], y0[1], y0[2], y0[3])], tau, P)
    e = roll.energy(traj[:, 0], traj[:, 1], traj[:, 2], traj[:, 3], tau, P)
    assert np.max(np.abs(e - e0)) < 1e-9
    assert np.ptp(traj[:, 1]) > 0.02          # the roll really moved


def test_reduces_to_planar_at_zero_roll():
    w, s, t = np.meshgrid([0.0, 0.3, 0.9, 1.6, 2.4], [0.2, 0.45, 0.8], [-0.6, 0.0, 0.5, 1.0], indexing="ij")
    r = roll.step_map(w, 0.0, 0.0, s, 0.0, t)
    q = planar.step_map(w, s, t)
    assert np.array_equal(r.reason, q.reason)
    ok = q.reason == 0
    assert ok.sum() > 20
    np.testing.assert_allclose(r.next_pitch_rate[ok], q.next_pitch_rate[ok], atol=1e-9)
    np.testing.assert_allclose(r.step_time[ok], q.step_time[ok], atol=1e-9)
    assert np.all(r.next_roll[ok] == 0.0) and np.all(r.next_roll_rate[ok] == 0.0)


def test_impact_conserves_angular_momentum_about_new_foot():
    rng = np.random.default_rng(3)
    for _ in range(20):
        th, ph = rng.uniform(0.1, 0.4), rng.uniform(-0.3, 0.3)
        om, rh = rng.uniform(0.3, 2.0), rng.uniform(-0.8, 0.8)
        s, r = rng.uniform(0.2, 0.9), rng.uniform(-0.5, 0.5)
        thp, php, omp, rhp = roll.impact(th, ph, om, rh, s, r, P)
        hip = roll.leg_vector(th, ph)                 # old foot at the origin
        new_foot = hip - roll.leg_vector(thp, php)
        v_minus = roll.hip_velocity(th, ph, om, rh, P)
        v_plus = roll.hip_velocity(thp, php, omp, rhp, P)
        np.testing.assert_allclose(roll.angular_momentum_about(new_foot, hip, v_minus, P),
                                   roll.angular_momentum_about(new_foot, hip, v_plus, P), atol=1e-12)
        # the component along the new leg is gone, nothing else changed
        u = roll.leg_vector(thp, php)
        assert abs(np.dot(v_plus, u)) < 1e-12
        np.testing.assert_allclose(v_minus - np.dot(v_minus, u) * u, v_plus, atol=1e-12)


def test_touchdown_guard_is_swing_foot_height():
    # at the guard's zero the new foot (from the new stance angles) is on the ground
    th, s, r, ph = 0.2, 0.5, 0.3, 0.1
    # find the touchdown pitch for these hip angles by bisection on the guard
    lo, hi = 0.0, 0.7
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if roll.touchdown_guard(mid, ph, s, r) > 0:
            lo = mid
        else:
            hi = mid
    th = lo
    thp, php = roll.swing_leg_angles(th, ph, s, r)
    hip = roll.leg_vector(th, ph)
    foot = hip - roll.leg_vector(thp, php)
    assert abs(foot[2]) < 1e-12
    assert foot[1] > hip[1]                      # + step roll puts the foot to the right of the hip
    assert roll.touchdown_guard(0.5 * s, 0.0, s, 0.0) == pytest.approx(0.0, abs=1e-15)  # planar phi/2


def test_mirror_symmetry_of_the_step_map():
    a = roll.step_map(0.9, 0.12, -0.3, 0.55, 0.2, 0.4)
    b = roll.step_map(0.9, -0.12, 0.3, 0.55, -0.2, 0.4)
    assert a.reason == 0
    assert a.next_pitch_rate == pytest.approx(b.next_pitch_rate, abs=1e-12)
    assert a.next_roll == pytest.approx(-b.next_roll, abs=1e-12)
    assert a.next_roll_rate == pytest.approx(-b.next_roll_rate, abs=1e-12)
    assert a.step_time == pytest.approx(b.step_time, abs=1e-12)


def test_lateral_placement_catches_the_roll():
    # hip drifting right: placing the foot further right brings the next TOP roll back toward 0
    base = roll.step_map(0.9, 0.1, 0.3, 0.5, 0.0, 0.3)
    caught = roll.step_map(0.9, 0.1, 0.3, 0.5, 0.3, 0.3)
    assert abs(caught.next_roll) < abs(base.next_roll)
    assert base.next_roll > 0


def test_alpha_is_the_square_root():
    from walker_dp_controller.analysis.roll import alpha_check
    assert P.alpha == pytest.approx(math.sqrt(9.81))
    chk = alpha_check(P)["candidates"]
    right, printed = chk["sqrt(m*l*g/I)"], chk["m*l*g/I (as printed)"]
    assert right["min_abs_roll"] < 0.01 * 0.05 or right["final_roll"] < 0.05   # returns toward vertical
    assert not right["crossed_vertical"] or right["min_abs_roll"] < 1e-3
    assert printed["crossed_vertical"]            # 9.81 overshoots through vertical and falls the other way


def test_failure_reasons():
    # swing foot below the ground at TOP: small step angle, foot placed toward the lean
    r = roll.step_map(0.9, 0.2, 0.0, 0.05, 0.2, 0.0)
    assert roll.REASONS[int(r.reason)] == "no_touchdown"
    r = roll.step_map(0.0, 0.0, 0.0, 0.5, 0.0, -0.5)
    assert roll.REASONS[int(r.reason)] == "fell_back"
    r = roll.step_map(0.9, 0.6, 0.0, 0.5, 0.0, 0.0)
    assert roll.REASONS[int(r.reason)] == "invalid"
    # a big outward roll rate at a slow pitch rate: falls sideways
    r = roll.step_map(0.2, 0.25, 0.5, 0.3, -0.5, 0.2)
    assert roll.REASONS[int(r.reason)] == "fell_sideways"


def test_landing_past_vertical_is_a_failure_in_both():
    """A large step roll that lands the swing foot only after the hip has passed over it.

    Right after the impact the new stance leg is already past vertical (theta+ = +0.14 rad), so
    no TOP happens on that leg: the step map and the 1 ms simulator both call it a failure with
    its own reason, instead of a TOP at the touchdown instant.
    """
    x, a = (1.897, 0.048, -0.080), (0.193, 0.376, 0.439)
    r = roll.step_map(*x, *a)
    assert roll.REASONS[int(r.reason)] == "landed_past_top"
    assert np.isnan(r.next_pitch_rate) and np.isnan(r.step_time)
    sim = simulator_for("roll")
    sim.reset(*x)
    sim.set_action(a[0], a[2], a[1])
    kinds = []
    while not sim.fallen and sim.time < 1.0:
        kinds += [e.kind for e in sim.advance()]
        assert "top" not in kinds
    assert kinds == ["touchdown", "fall"] and sim.fall_reason == "landed_past_top"
    assert sim.theta > 0.1            # the hip stays where the impact put it, past the new foot
    # the same step with a small step roll lands behind the hip as usual, in both
    ok = roll.step_map(*x, a[0], 0.05, a[2])
    assert int(ok.reason) == roll.OK
    # a seeded sample of large step rolls: step map and simulator agree on which land past vertical
    rng = np.random.default_rng(3)
    agree = n_past = 0
    for _ in range(12):
        xs = (rng.uniform(1.2, 2.2), rng.uniform(-0.1, 0.1), rng.uniform(-0.2, 0.2))
        acts = (rng.uniform(0.15, 0.3), rng.choice([-1, 1]) * rng.uniform(0.3, 0.45), rng.uniform(-0.5, 0.5))
        code = roll.REASONS[int(roll.step_map(*xs, *acts).reason)]
        sim.reset(*xs)
        sim.set_action(acts[0], acts[2], acts[1])
        ev = sim.run_to_top(5.0)
        got = sim.fall_reason if sim.fallen else "ok"
        agree += got == code
        n_past += code == "landed_past_top"
    assert agree == 12 and n_past >= 1


def test_simulator_matches_step_map():
    rng = np.random.default_rng(7)
    n_ok = 0
    for _ in range(6):
        x = (rng.uniform(0.3, 1.8), rng.uniform(-0.2, 0.2), rng.uniform(-0.4, 0.4))
        a = (rng.uniform(0.3, 0.7), rng.uniform(-0.3, 0.3), rng.uniform(-0.5, 0.8))
        r = roll.step_map(*x, *a)
        sim = RollSimulator(P, *x)
        sim.set_action(a[0], a[2], a[1])
        ev = sim.run_to_top(5.0)
        if r.reason != 0:
            assert ev is None or ev.kind == "fall"
            continue
        n_ok += 1
        assert ev.kind == "top"
        assert sim.last_top_rate == pytest.approx(float(r.next_pitch_rate), abs=1e-6)
        assert sim.last_top_roll[0] == pytest.approx(float(r.next_roll), abs=1e-6)
        assert sim.last_top_roll[1] == pytest.approx(float(r.next_roll_rate), abs=1e-6)
        assert sim.last_step_time == pytest.approx(float(r.step_time), abs=1e-6)
    assert n_ok >= 3


def test_float32_close_to_float64():
    w, ph, rh = np.meshgrid([0.5, 1.0, 1.5], [-0.2, 0.0, 0.1], [-0.4, 0.3], indexing="ij")
    r64 = roll.step_groups(w.ravel(), ph.ravel(), rh.ravel(), 0.3, [0.3, 0.5, 0.7], [-0.3, 0.0, 0.2], P)
    r32 = roll.step_groups(w.ravel(), ph.ravel(), rh.ravel(), 0.3, [0.3, 0.5, 0.7], [-0.3, 0.0, 0.2], P,
                           dtype=np.float32)
    ok = (r64.reason == 0) & (r32.reason == 0)
    assert ok.sum() > 50
    for a, b in zip(r64[:4], r32[:4]):
        assert np.max(np.abs(a[ok] - b[ok])) < 2e-3


def test_simulator_contract_and_conventions():
    sim = RollSimulator(P, 0.9, 0.1, 0.0)
    hs = sim.hip_state()
    assert hs.hip_y > hs.foot_y                    # + roll: hip right of the stance foot
    assert hs.stance_roll == 0.1 and sim.last_top_roll == (0.1, 0.0)
    with pytest.raises(ValueError):
        sim.set_action(0.5, 0.0, 0.7)
    with pytest.raises(ValueError):
        sim.set_action(1.2, 0.0, 0.0)
    with pytest.raises(ValueError):
        sim.reset(0.9, 0.3, 0.0)
    sim.set_action(0.5, 0.3, 0.2)
    kinds = []
    while not sim.awaiting_action or not kinds:
        kinds += [e.kind for e in sim.advance()]
        if sim.fallen:
            break
    assert kinds == ["touchdown", "top"]
    assert sim.stance_side == "left" and sim.step == 1
    assert sim.time_ns > 0 and not sim.fallen
