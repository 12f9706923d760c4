"""Physics of the compass gait with leg mass (walker_sim.models.leg_mass, docs/leg_mass_model.md)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from walker_sim.models import leg_mass as lm
from walker_sim.models import planar
from walker_sim.simulator import simulator_for

P = lm.LegMassParams()


def _sim(p=P, rate=1.0, swing=0.5, swing_rate=0.0):
    return simulator_for("leg_mass", p, initial_pitch_rate=rate, initial_swing_angle=swing,
                         initial_swing_rate=swing_rate)


@pytest.mark.parametrize("tau", [0.0, 0.4])
def test_energy_is_conserved_in_swing_with_the_servo_off(tau):
    p = lm.LegMassParams(hip_kp=0.0, leg_mass=0.2)
    sim = _sim(p, 1.2, 0.7, 1.0)         # both legs moving, the swing leg's own pendulum free
    sim.set_action(0.9, tau)
    e0 = lm.energy(*sim.y[:2], sim.omega, sim.alpha_rate, tau, p)
    drift = 0.0
    for _ in range(120):                 # 0.12 s of phase 1, before the swing foot lands
        assert not sim.advance() and sim.phase == 1
        drift = max(drift, abs(lm.energy(sim.theta, sim.alpha, sim.omega, sim.alpha_rate, tau, p) - e0))
    assert sim.theta > 0.1 and abs(sim.alpha - 0.7) > 0.03      # it really moved
    assert drift < 1e-9


def test_the_servo_is_a_pd_on_the_hip_angle_with_a_limit():
    assert lm.hip_torque(0.2, 0.0, 0.5, P) == pytest.approx(P.hip_kp * 0.3)
    assert lm.hip_torque(0.5, 1.0, 0.5, P) == pytest.approx(-P.hip_kd)
    assert lm.hip_torque(-1.0, 0.0, 0.9, P) == P.max_hip_torque
    assert P.hip_kd == pytest.approx(2.0 * math.sqrt(P.hip_kp * P.leg_mass * 0.25))   # critically damped
    assert lm.LegMassParams(leg_mass=0.001).hip_frequency == pytest.approx(10 * P.hip_frequency)
    with pytest.raises(ValueError, match="leg_mass"):
        lm.LegMassParams(leg_mass=0.0)


@pytest.mark.parametrize("state", [(0.25, 0.5, 1.3, 0.4), (0.3, 0.6, 0.8, -0.7), (0.12, 0.24, 2.1, 1.5)])
@pytest.mark.parametrize("m", [0.05, 0.2, 1.0])
def test_the_impact_conserves_both_angular_momenta(state, m):
    """About the new foot for the whole walker, about the hip for the trailing leg (Goswami et al. 1998)."""
    p = lm.LegMassParams(leg_mass=m)
    th, al, om, ar = state
    before = lm.point_masses(th, al, om, ar, p)
    foot = before[0][1] - p.leg_length * np.array([math.sin(th - al), math.cos(th - al)])
    assert lm.swing_foot_height(th, al, p) == pytest.approx(0.0, abs=1e-12) == foot[1]
    th_p, al_p, om_p, ar_p = lm.impact(th, al, om, ar, p)
    assert (th_p, al_p) == pytest.approx((th - al, -al))
    after = [(mass, r + foot, v) for mass, r, v in lm.point_masses(th_p, al_p, om_p, ar_p, p)]
    assert after[0][1] == pytest.approx(before[0][1], abs=1e-12)      # the hip does not jump
    assert after[2][1] == pytest.approx(before[1][1], abs=1e-12)      # the trailing leg is the old stance leg
    assert lm.angular_momentum(after, foot) == pytest.approx(lm.angular_momentum(before, foot), abs=1e-12)
    hip = before[0][1]
    assert lm.angular_momentum(after[2:], hip) == pytest.approx(lm.angular_momentum(before[1:2], hip), abs=1e-12)
    # the impact never adds energy
    assert lm.kinetic_energy(th_p, al_p, om_p, ar_p, p) <= lm.kinetic_energy(th, al, om, ar, p) + 1e-12


def test_the_impact_tends_to_the_planar_one():
    _, _, om_p, _ = lm.impact(0.3, 0.6, 1.1, 0.0, lm.LegMassParams(leg_mass=1e-9))
    assert om_p == pytest.approx(1.1 * math.cos(0.6), abs=1e-8)


def test_a_push_changes_the_angular_momentum_about_the_foot_by_its_moment():
    th, al, om, ar, J = 0.2, 0.4, 1.0, 0.5, 0.3
    d_om, d_ar = lm.push_velocity_change(th, al, J, P)
    before = lm.angular_momentum(lm.point_masses(th, al, om, ar, P), (0.0, 0.0))
    after = lm.point_masses(th, al, om + d_om, ar + d_ar, P)
    assert lm.angular_momentum(after, (0.0, 0.0)) - before == pytest.approx(J * math.cos(th), abs=1e-12)
    # the pin at the hip passes no impulsive torque: the swing mass's velocity changes along its leg only
    dv = after[2][2] - lm.point_masses(th, al, om, ar, P)[2][2]
    ts = th - al
    assert dv[0] * math.cos(ts) - dv[1] * math.sin(ts) == pytest.approx(0.0, abs=1e-12) and np.hypot(*dv) > 0.01


def test_step_map_and_the_1ms_simulator_agree():
    rng = np.random.default_rng(3)
    n = 30
    x = np.column_stack([rng.uniform(0.3, 2.0, n), rng.uniform(0.0, 0.9, n), rng.uniform(0.0, 3.0, n)])
    u = np.column_stack([rng.uniform(0.2, 0.85, n), rng.uniform(-1.0, 1.0, n)])
    r = lm.step_map(x[:, 0], x[:, 1], x[:, 2], u[:, 0], u[:, 1], P)
    checked = 0
    for i in range(n):
        sim = _sim(P, *x[i])
        sim.set_action(*u[i])
        ev = sim.run_to_top(max_time=P.max_step_time)
        if r.reason[i] == lm.OK:
            assert ev.kind == "top"
            assert (sim.last_top_rate, sim.last_top_swing[0]) == pytest.approx(
                (r.next_pitch_rate[i], r.next_swing_angle[i]), abs=1e-5)
            # the swing rate moves fast under the servo: Hermite read-off vs Newton on the RK4 steps
            assert sim.last_top_swing[1] == pytest.approx(r.next_swing_rate[i], abs=1e-3)
            assert sim.last_step_time == pytest.approx(r.step_time[i], abs=1e-6)
            checked += 1
        else:
            assert ev.kind == "fall" and ev.reason == lm.REASONS[r.reason[i]]
    assert checked >= 15


def test_float32_integration_stays_close_to_float64():
    rng = np.random.default_rng(4)
    n = 200
    args = (rng.uniform(0.3, 2.0, n), rng.uniform(0.0, 0.9, n), rng.uniform(0.0, 3.0, n),
            rng.uniform(0.2, 0.85, n), rng.uniform(-1.0, 1.0, n))
    a, b = lm.step_map(*args, P), lm.step_map(*args, P, dtype=np.float32)
    same = (a.reason == 0) & (b.reason == 0)
    assert np.mean(a.reason == b.reason) > 0.97 and same.sum() > 100
    assert np.max(np.abs(a.next_pitch_rate - b.next_pitch_rate)[same]) < 2e-3
    assert np.max(np.abs(a.step_time - b.step_time)[same]) < 2e-3


def test_light_legs_give_the_planar_step_map():
    p = lm.LegMassParams(leg_mass=0.001)
    phi, tau = np.array([0.3, 0.5, 0.7, 0.5]), np.array([0.0, 0.3, 1.0, -0.5])
    r = lm.step_map(1.0, phi, 0.0, phi, tau, p)      # the swing leg already at the step angle at TOP
    ref = planar.step_map(1.0, phi, tau, p.planar())
    assert np.all(r.reason == 0) and np.all(ref.reason == 0)
    assert np.max(np.abs(r.next_pitch_rate - ref.next_pitch_rate)) < 1e-3
    assert np.max(np.abs(r.step_time - ref.step_time)) < 1e-3
    assert np.max(np.abs(r.next_swing_angle - phi)) < 1e-3       # the servo tracks: at TOP the leg is at phi
    heavy = lm.step_map(1.0, phi, 0.0, phi, tau, lm.LegMassParams(leg_mass=0.2))
    assert np.max(np.abs(heavy.next_pitch_rate - ref.next_pitch_rate)) > 0.01


def test_swinging_the_leg_forward_from_rest_tips_the_walker_back():
    """L about the foot is I omega + m b (l - b) alpha': a forward swing from omega = 0 reverses the stance leg."""
    assert int(lm.step_map(0.0, 0.0, 0.0, 0.5, 1.0, P).reason) == lm.FELL_BACK
    r = lm.step_map(0.0, P.standing_swing_angle, 0.0, 0.5, 0.5, P)   # the standing posture: the leg held forward
    assert int(r.reason) == lm.OK and r.next_pitch_rate > 0.3
    sim = simulator_for("leg_mass", P)
    assert sim.alpha == P.standing_swing_angle and sim.last_top_swing == (P.standing_swing_angle, 0.0)


def test_the_swing_foot_scuffs_through_the_ground_until_it_is_ahead():
    """A swing leg behind at TOP passes the stance leg (its foot below the ground, ignored) and lands ahead."""
    sim = _sim(P, 1.0, -0.3, 0.0)
    sim.set_action(0.5, 0.0)
    lowest = np.inf
    while True:
        events = sim.advance()
        if any(e.kind == "touchdown" for e in events):
            break
        assert not sim.fallen
        lowest = min(lowest, float(lm.swing_foot_height(sim.theta, sim.alpha, P)))
    assert lowest < 0.0                     # it scuffed while passing the stance leg
    # the new foot is on the ground ahead, 2 l sin(theta-) from the old one (alpha- = 2 theta-), and the
    # legs have swapped: the new stance leg leans back by theta- (to within the rest of the 1 ms tick)
    assert sim.foot_x > 0.4 and sim.foot_z == 0.0
    assert sim.theta == pytest.approx(-math.asin(0.5 * sim.foot_x), abs=0.002) and sim.alpha < -0.4
    r = lm.step_map(1.0, -0.3, 0.0, 0.5, 0.0, P)
    ev = sim.run_to_top()
    assert ev.kind == "top" and sim.last_top_rate == pytest.approx(float(r.next_pitch_rate), abs=1e-7)


def test_the_hooks_report_the_swing_leg():
    sim = _sim(P, 1.0, 0.4, 0.2)
    sim.set_action(0.6, 0.1)
    for _ in range(50):
        sim.advance()
    hs = sim.hip_state()
    assert (hs.hip_pitch, hs.hip_pitch_rate) == (sim.alpha, sim.alpha_rate)
    assert hs.hip_x == pytest.approx(math.sin(sim.theta)) and hs.hip_z == pytest.approx(math.cos(sim.theta))
    assert sim.hip_torque == pytest.approx(float(lm.hip_torque(sim.alpha, sim.alpha_rate, 0.6, P)))
    d = sim.apply_push(0.2)
    assert d == pytest.approx(float(lm.push_velocity_change(sim.theta, sim.alpha, 0.2, P)[0]))
    with pytest.raises(ValueError):
        _sim(P, 1.0, 1.5)                      # outside the TOP state's swing range
