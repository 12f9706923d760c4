"""Physics of the walker with a torso: invariants, impact, zero-torso limit, step map vs simulator."""
import math
from dataclasses import replace

import numpy as np
import pytest

from walker_sim.models import planar, torso
from walker_sim.models.torso import TorsoParams, step_groups, step_map
from walker_sim.simulator import TorsoSimulator

P = TorsoParams()


def test_paper_parameters():
    assert (P.hip_mass, P.torso_mass, P.torso_length, P.leg_length, P.gravity, P.dt) == \
        (0.5, 0.5, 0.5, 1.0, 9.81, 0.001)
    assert (P.torso_kp, P.torso_kd) == (190.0, 20.0)
    assert P.total_mass == 1.0


def _cartesian(theta, psi, omega, nu, foot=(0.0, 0.0), p=P):
    """Positions and velocities of the hip and torso masses, rotating about ``foot``."""
    l, r = p.leg_length, p.torso_length
    hip = np.array([foot[0] + l * math.sin(theta), l * math.cos(theta)])
    vh = l * omega * np.array([math.cos(theta), -math.sin(theta)])
    tor = hip + r * np.array([math.sin(psi), math.cos(psi)])
    vt = vh + r * nu * np.array([math.cos(psi), -math.sin(psi)])
    return hip, vh, tor, vt


def _cross(a, b):
    # + for forward (clockwise in x-forward, z-up) rotation, the sign of theta
    return -(a[0] * b[1] - a[1] * b[0])


def test_equations_of_motion_match_cartesian_newton():
    """theta'', psi'' satisfy Newton's laws written for each point mass."""
    rng = np.random.default_rng(0)
    for _ in range(20):
        th, ps = rng.uniform(-0.5, 0.5), rng.uniform(-0.6, 0.6)
        om, nu = rng.uniform(-2, 3), rng.uniform(-3, 3)
        tau, psid = rng.uniform(-1, 1), rng.uniform(-0.5, 0.5)
        a, b = torso.stance_acceleration(th, ps, om, nu, tau, psid, P)
        u = torso.hip_torque(ps, nu, psid, P)
        l, r, mt, mh, g = P.leg_length, P.torso_length, P.torso_mass, P.hip_mass, P.gravity
        et, ep = np.array([math.sin(th), math.cos(th)]), np.array([math.sin(ps), math.cos(ps)])
        nt, npp = np.array([math.cos(th), -math.sin(th)]), np.array([math.cos(ps), -math.sin(ps)])
        acc_h = l * a * nt - l * om ** 2 * et
        acc_t = acc_h + r * b * npp - r * nu ** 2 * ep
        # torso about the hip: r x (m_t (acc_t - g)) = u (moment on the torso)
        grav = np.array([0.0, -g])
        lhs_t = _cross(r * ep, mt * (acc_t - grav))
        assert lhs_t == pytest.approx(u, abs=1e-9)
        # whole walker about the foot: sum r x m (acc - g) = tau
        lhs = _cross(l * et, mh * (acc_h - grav)) + _cross(l * et + r * ep, mt * (acc_t - grav))
        assert lhs == pytest.approx(tau, abs=1e-9)


def test_energy_conserved_in_stance_with_all_torques_zero():
    p = replace(P, torso_kp=0.0, torso_kd=0.0)
    sim = TorsoSimulator(p, initial_pitch_rate=1.0, initial_torso_angle=0.1)
    sim.set_action(0.95, 0.0, 0.0)
    e0 = torso.energy(sim.theta, sim.psi, sim.omega, sim.nu, 0.0, p)
    n = 0
    while sim.phase == 1 and n < 150:
        sim.advance()
        n += 1
        if sim.phase == 1:
            assert torso.energy(sim.theta, sim.psi, sim.omega, sim.nu, 0.0, p) == pytest.approx(e0, abs=1e-9)
    assert n >= 100


def test_servo_and_ankle_work_enter_the_energy():
    """dE/dt = u (psi' - theta') with E including the ankle torque potential -tau theta."""
    p = replace(P, dt=1e-4)  # fine ticks: the servo transient lasts a few ms
    sim = TorsoSimulator(p, initial_pitch_rate=1.5, initial_torso_angle=0.0)
    sim.set_action(0.95, 0.6, 0.1)
    e0 = torso.energy(sim.theta, sim.psi, sim.omega, sim.nu, 0.6, p)
    work, prev = 0.0, sim.hip_torque * (sim.nu - sim.omega)
    for _ in range(1500):
        sim.advance()
        now = sim.hip_torque * (sim.nu - sim.omega)
        work += 0.5 * (prev + now) * p.dt
        prev = now
    assert sim.phase == 1 and not sim.fallen
    e1 = torso.energy(sim.theta, sim.psi, sim.omega, sim.nu, 0.6, p)
    assert abs(work) > 0.02
    assert e1 - e0 == pytest.approx(work, rel=2e-3)


def _impact_cases(n=200, seed=1):
    rng = np.random.default_rng(seed)
    return zip(rng.uniform(0.05, 0.99, n), rng.uniform(0.0, 3.0, n), rng.uniform(-0.7, 0.7, n),
               rng.uniform(-3.0, 3.0, n))


def test_impact_conserves_momentum_about_new_foot_and_torso_about_hip():
    for phi, om, ps, nu in _impact_cases():
        th = phi / 2
        th_p, om_p, ps_p, nu_p = torso.impact(th, om, ps, nu, phi, P)
        assert th_p == pytest.approx(-phi / 2) and ps_p == ps
        new_foot = np.array([2 * P.leg_length * math.sin(th), 0.0])
        hip, vh, tor, vt = _cartesian(th, ps, om, nu)
        hip2, vh2, tor2, vt2 = _cartesian(th_p, ps_p, om_p, nu_p, foot=new_foot)
        np.testing.assert_allclose(hip, hip2, atol=1e-12)
        h_before = (P.hip_mass * _cross(hip - new_foot, vh) + P.torso_mass * _cross(tor - new_foot, vt))
        h_after = (P.hip_mass * _cross(hip2 - new_foot, vh2) + P.torso_mass * _cross(tor2 - new_foot, vt2))
        assert h_after == pytest.approx(h_before, abs=1e-12)
        assert _cross(tor - hip, vt) == pytest.approx(_cross(tor2 - hip2, vt2), abs=1e-12)
        # and the model's own expressions agree
        assert torso.angular_momentum_about_foot(th_p, ps, om_p, nu_p, P) == pytest.approx(h_before, abs=1e-12)
        assert torso.torso_momentum_about_hip(th_p, ps, om_p, nu_p, P) == pytest.approx(
            torso.torso_momentum_about_hip(th, ps, om, nu, P), abs=1e-12)


def test_impact_matches_a_plastic_impulse_solve_and_never_adds_energy():
    """Independent check: impulse along the new leg, hip velocity along it zeroed."""
    for phi, om, ps, nu in _impact_cases(seed=2):
        th = phi / 2
        _, vh, _, _ = _cartesian(th, ps, om, nu)
        # generalised coordinates (x_h, z_h, psi): kinetic-energy matrix
        mt, r, M = P.torso_mass, P.torso_length, P.total_mass
        Mq = np.array([[M, 0, mt * r * math.cos(ps)],
                       [0, M, -mt * r * math.sin(ps)],
                       [mt * r * math.cos(ps), -mt * r * math.sin(ps), mt * r * r]])
        e_leg = np.array([math.sin(-th), math.cos(-th)])  # new foot -> hip
        J = np.array([e_leg[0], e_leg[1], 0.0])
        qd = np.array([vh[0], vh[1], nu])
        K = np.block([[Mq, -J[:, None]], [J[None, :], np.zeros((1, 1))]])
        sol = np.linalg.solve(K, np.concatenate([Mq @ qd, [0.0]]))
        qd_p, impulse = sol[:3], sol[3]
        _, om_p, _, nu_p = torso.impact(th, om, ps, nu, phi, P)
        v_expect = P.leg_length * om_p * np.array([math.cos(-th), -math.sin(-th)])
        np.testing.assert_allclose(qd_p[:2], v_expect, atol=1e-12)
        assert qd_p[2] == pytest.approx(nu_p, abs=1e-12)
        assert impulse >= -1e-12 or om < 1e-9  # the ground pushes
        ke0 = torso.kinetic_energy(th, ps, om, nu, P)
        ke1 = torso.kinetic_energy(-th, ps, om_p, nu_p, P)
        assert ke1 <= ke0 + 1e-12


def test_zero_torso_mass_reduces_to_the_planar_walker():
    pz = TorsoParams(hip_mass=1.0, torso_mass=0.0)
    assert pz.degenerate
    rng = np.random.default_rng(4)
    n = 300
    w, phi, tau = rng.uniform(0, 3, n), rng.uniform(0.02, 0.98, n), rng.uniform(-1, 1, n)
    psi, psid = rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n)
    r = step_map(w, psi, phi, tau, psid, pz)
    rp = planar.step_map(w, phi, tau, pz.planar())
    np.testing.assert_array_equal(r.reason, rp.reason)
    ok = ~r.fell
    assert ok.sum() > 150
    np.testing.assert_allclose(r.next_pitch_rate[ok], rp.next_pitch_rate[ok], atol=1e-9)
    np.testing.assert_allclose(r.step_time[ok], rp.step_time[ok], atol=1e-4)
    for phi1, om in [(0.3, 1.0), (0.9, 2.0)]:
        assert torso.impact(phi1 / 2, om, 0.2, 0.0, phi1, pz)[1] == pytest.approx(om * math.cos(phi1))
    # and the full formula with m_t = 0 but r > 0 gives the same ratio
    pm = TorsoParams(hip_mass=1.0, torso_mass=1e-300)
    assert torso.impact(0.2, 1.0, 0.3, 0.0, 0.4, pm)[1] == pytest.approx(math.cos(0.4))


def _random_inputs(n, seed):
    rng = np.random.default_rng(seed)
    return (rng.uniform(0.0, 3.0, n), rng.uniform(-0.3, 0.6, n), rng.uniform(0.1, 0.98, n),
            rng.uniform(-1.0, 1.0, n), rng.uniform(-0.3, 0.6, n))


def test_step_map_and_1ms_simulator_agree_on_random_valid_inputs():
    w, psi, phi, tau, psid = _random_inputs(120, 5)
    r = step_map(w, psi, phi, tau, psid)
    ok = np.nonzero(~r.fell)[0]
    assert ok.size > 60
    dts, dws, dps = [], [], []
    for i in ok:
        sim = TorsoSimulator(P, initial_pitch_rate=w[i], initial_torso_angle=psi[i])
        sim.set_action(phi[i], tau[i], psid[i])
        ev = sim.run_to_top(max_time=10.0)
        assert ev is not None and ev.kind == "top", (i, ev)
        dts.append(abs(ev.time - r.step_time[i]))
        dws.append(abs(ev.pitch_rate - r.next_pitch_rate[i]))
        dps.append(abs(sim.psi - r.next_torso_angle[i]) + abs(sim.nu - r.next_torso_rate[i]))
    assert max(dts) <= 0.002
    assert max(dws) <= 0.005
    assert max(dps) <= 0.005


def test_step_map_and_simulator_agree_on_failures():
    cases = [(0.0, 0.0, 0.5, -0.5, 0.0, "fell_back"), (0.2, 0.0, 0.9, 0.0, 0.0, "no_top"),
             (2.99, 0.0, 0.1, 1.0, 0.0, "too_fast")]
    for w, psi, phi, tau, psid, reason in cases:
        r = step_map(w, psi, phi, tau, psid)
        assert torso.REASONS[int(r.reason)] == reason
        sim = TorsoSimulator(P, initial_pitch_rate=w, initial_torso_angle=psi)
        sim.set_action(phi, tau, psid)
        ev = sim.run_to_top(max_time=10.0)
        assert ev is not None and ev.kind == "fall" and ev.reason == reason


def test_an_unservoed_torso_falls_over():
    p = replace(P, torso_kp=0.0, torso_kd=0.0)
    r = step_map(1.0, 0.3, 0.3, 0.0, 0.0, p)
    assert torso.REASONS[int(r.reason)] == "torso_fell"
    sim = TorsoSimulator(p, initial_pitch_rate=1.0, initial_torso_angle=0.3)
    sim.set_action(0.3, 0.0, 0.0)
    ev = sim.run_to_top(max_time=10.0)
    assert ev.kind == "fall" and ev.reason == "torso_fell"


@pytest.mark.slow
def test_shared_phase_one_equals_separate_steps_and_float32_is_close():
    w, psi, phi, tau, psid = _random_inputs(40, 6)
    phis = np.array([0.3, 0.45, 0.6, 0.75, 0.9])
    g = step_groups(w, psi, tau, psid, phis)
    for j, ph in enumerate(phis):
        s = step_map(w, psi, ph, tau, psid)
        np.testing.assert_array_equal(g.reason[:, j], s.reason)
        ok = ~s.fell
        np.testing.assert_allclose(g.next_pitch_rate[ok, j], s.next_pitch_rate[ok], atol=1e-12)
    g32 = step_groups(w, psi, tau, psid, phis, dtype=np.float32)
    both = (g.reason == 0) & (g32.reason == 0)
    assert both.sum() > 0.9 * (g.reason == 0).sum()
    assert np.max(np.abs(g32.next_pitch_rate - g.next_pitch_rate)[both]) < 1e-3
    assert np.max(np.abs(g32.next_torso_angle - g.next_torso_angle)[both]) < 1e-3
    assert np.max(np.abs(g32.step_time - g.step_time)[both]) < 2e-3


def test_invalid_inputs_are_flagged():
    r = step_map(np.array([np.nan, 1.0, 1.0, 1.0, -0.1, 1.0]), 0.0,
                 np.array([0.5, 0.0, 1.0, 0.5, 0.5, 0.5]),
                 np.array([0.0, 0.0, 0.0, 1.5, 0.0, 0.0]),
                 np.array([0.0, 0.0, 0.0, 0.0, 0.0, 2.0]))
    assert list(r.reason) == [torso.INVALID] * 6
    assert np.all(np.isnan(r.next_pitch_rate))


def test_simulator_rejects_bad_actions_and_stays_on_the_1ms_grid():
    sim = TorsoSimulator(P)
    sim.set_action(0.5, 0.5, 0.1)
    # from standing, leaning forward kicks the stance leg backward: it falls
    assert torso.REASONS[int(step_map(0.0, 0.0, 0.5, 0.5, 0.1).reason)] == "fell_back"
    for bad in [(1.2, 0.0, 0.0), (0.5, 2.0, 0.0), (0.5, 0.0, 1.5), (0.5, 0.0, float("nan"))]:
        with pytest.raises(ValueError):
            sim.set_action(*bad)
    assert (sim.step_angle, sim.ankle_torque, sim.torso_target) == (0.5, 0.5, 0.1)
    sim.set_action(0.5, 0.5, 0.0)
    boundaries = []
    while sim.step < 4 and not sim.fallen:
        sim.advance()
        if sim.awaiting_action:
            sim.set_action(0.5, 0.5, 0.05)
        if sim.at_boundary:
            boundaries.append(sim.time_ns)
    assert not sim.fallen
    assert np.all(np.diff(boundaries) == 1_000_000)
    hs = sim.hip_state()
    assert hs.torso_pitch == sim.psi and math.isfinite(hs.hip_torque)
