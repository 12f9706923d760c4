"""Perturbations of the planar walker: terrain, pushes, model mismatch and TOP noise (pure core)."""
import json
import math

import numpy as np
import pytest

from walker_sim import perturbations as pert
from walker_sim.models import planar
from walker_sim.models.planar import PlanarParams
from walker_sim.perturbations import ModelMismatch, Perturbations, Push, Terrain, TopNoise
from walker_sim.simulator import RollSimulator, Simulator, TorsoSimulator, rk4

P = PlanarParams()


# --- terrain, noise, mismatch: data --------------------------------------------------

def test_terrain_profiles_hold_and_repeat():
    assert [Terrain.flat().height(k) for k in range(4)] == [0.0] * 4
    hold = Terrain.profile([0.01, -0.02])
    assert [hold.height(k) for k in range(5)] == [0.0, 0.01, -0.02, -0.02, -0.02]
    rep = Terrain.profile([0.01, -0.02], mode="repeat")
    assert [rep.height(k) for k in range(6)] == [0.0, 0.01, -0.02, 0.01, -0.02, 0.01]
    assert rep.height_change(0) == 0.01 and rep.height_change(1) == pytest.approx(-0.03)


def test_random_terrain_is_seeded_bounded_and_random_access():
    a = 0.03
    t = Terrain.random(a, seed=7)
    dh = t.height_changes(1000)
    assert np.all(np.abs(dh) <= a) and dh.std() > 0.5 * a / math.sqrt(3)  # uniform in [-a, a]
    late_first = Terrain.random(a, seed=7)
    assert late_first.height(999) == pytest.approx(t.height(999), abs=1e-15)
    np.testing.assert_allclose(Terrain.random(a, seed=7).height_changes(1000), dh, atol=1e-15)
    assert not np.allclose(Terrain.random(a, seed=8).height_changes(50), dh[:50])
    # a larger amplitude scales the same ground
    np.testing.assert_allclose(Terrain.random(2 * a, seed=7).height_changes(100), 2 * dh[:100], atol=1e-14)
    hts = Terrain.random(a, seed=7, mode="heights")
    h = np.array([hts.height(k) for k in range(1, 500)])
    assert np.all(np.abs(h) <= a) and np.abs(np.diff(h)).max() > a


@pytest.mark.parametrize("bad", [
    lambda: Terrain.random(-0.01), lambda: Terrain.random(float("nan")), lambda: Terrain.profile([]),
    lambda: Terrain.profile([0.1], mode="bounce"), lambda: Terrain.random(0.01, seed=-1),
    lambda: Terrain("hills"), lambda: TopNoise(-1.0), lambda: TopNoise(0.1, seed=1.5),
    lambda: ModelMismatch(mass_scale=0.0), lambda: ModelMismatch(leg_length_scale=float("inf")),
    lambda: Push(float("nan"), at_time=1.0), lambda: Push(0.1), lambda: Push(0.1, at_time=1.0, at_phase=0.5),
    lambda: Push(0.1, at_phase=1.0), lambda: Terrain.from_dict({"kind": "flat", "slope": 1}),
])
def test_bad_perturbations_are_refused(bad):
    with pytest.raises(ValueError):
        bad()


def test_top_noise_is_deterministic_per_step_and_has_its_sigma():
    n = TopNoise(0.1, seed=3)
    forward = [n.sample(k) for k in range(600)]
    other = TopNoise(0.1, seed=3)
    backward = [other.sample(k) for k in reversed(range(600))][::-1]
    assert forward == backward
    s = TopNoise(0.1, seed=3).samples(5000)
    assert abs(s.std() - 0.1) < 0.005 and abs(s.mean()) < 0.005
    assert TopNoise(0.0, seed=3).sample(10) == 0.0
    obs = [TopNoise(5.0, seed=3).observe(k, 1.0, 0.0, 3.0) for k in range(100)]
    assert min(obs) == 0.0 and max(obs) == 3.0  # clipped to the state range


def test_mismatch_scales_the_simulated_walker_only():
    m = ModelMismatch(mass_scale=1.5, leg_length_scale=0.8, torque_limit_scale=0.5)
    q = m.apply(P)
    assert (q.mass, q.leg_length, q.max_ankle_torque) == (1.5, 0.8, 0.5)
    assert q.inertia == pytest.approx(1.5 * 0.64)
    assert (q.gravity, q.dt, q.max_pitch_rate) == (P.gravity, P.dt, P.max_pitch_rate)
    assert pert.saturate_action(0.4, -1.0, q) == (0.4, -0.5)
    with pytest.raises(TypeError):
        m.apply(TorsoSimulator())           # parameters, not a simulator


def test_perturbations_round_trip_through_json():
    pz = Perturbations(11, Terrain.random(0.02, 11), TopNoise(0.05, 11), ModelMismatch(1.2, 1.0, 0.8),
                       (Push(0.3, at_time=2.5), Push(-0.2, at_phase=0.25)))
    back = Perturbations.from_dict(json.loads(json.dumps(pz.to_dict())))
    assert back == pz and back.to_dict() == pz.to_dict()
    assert Perturbations.from_dict(Perturbations().to_dict()).is_nominal
    seeded = Perturbations.from_seed(4, terrain_amplitude=0.01, noise_sigma=0.02)
    assert seeded.terrain == Terrain.random(0.01, 4) and seeded.noise == TopNoise(0.02, 4)
    with pytest.raises(ValueError):
        Perturbations.from_dict({"seed": 1, "wind": 3})


# --- the perturbed step map -----------------------------------------------------------

def test_unperturbed_map_equals_the_paper_step_map():
    rng = np.random.default_rng(0)
    w, phi, tau = rng.uniform(0, 3, 5000), rng.uniform(0.01, 0.99, 5000), rng.uniform(-1, 1, 5000)
    w[:50] = 0.0
    a = planar.step_map(w, phi, tau, with_time=False)
    b = pert.perturbed_step_map(w, phi, tau)
    np.testing.assert_array_equal(a.reason, b.reason)
    np.testing.assert_allclose(a.next_pitch_rate, b.next_pitch_rate, rtol=0, atol=1e-13)
    assert np.isnan(b.next_pitch_rate[a.fell]).all()


def test_touchdown_angle_geometry():
    phi = 0.5
    assert pert.touchdown_angle(phi, 0.0) == 0.25
    for dh in (0.03, -0.03, 0.1, -0.1):
        th = float(pert.touchdown_angle(phi, dh))
        # the swing foot is at the foothold's height at touchdown
        assert math.cos(th) - math.cos(phi - th) == pytest.approx(dh, abs=1e-14)
        assert 0.0 < th < phi and (th < phi / 2) == (dh > 0)
    c = pert.clearance(phi)
    assert np.isnan(pert.touchdown_angle(phi, c)) and np.isnan(pert.touchdown_angle(phi, -c))
    assert pert.touchdown_angle_scalar(phi, c + 1e-9, 1.0)[1] == pert.TRIPPED
    assert pert.touchdown_angle_scalar(phi, -c - 1e-9, 1.0)[1] == pert.MISSED_FOOTHOLD


def test_a_step_up_costs_the_potential_energy_it_climbs():
    # no torque: the TOP kinetic energy drops by the impact loss and by m g dh
    w, phi, dh = 1.2, 0.5, 0.02
    r = pert.perturbed_step_map(w, phi, 0.0, height_change=dh)
    th = float(r.touchdown_angle)
    w_minus2 = w ** 2 + 2 * P.gravity * (1 - math.cos(th))
    loss = 0.5 * w_minus2 * math.sin(phi) ** 2
    assert 0.5 * float(r.next_pitch_rate) ** 2 == pytest.approx(0.5 * w ** 2 - loss - P.gravity * dh, abs=1e-12)


# --- the simulator: terrain ------------------------------------------------------------

def _walk(sim, actions, n_tops):
    log = []
    sim.set_action(*actions(sim.omega))
    while len(log) < n_tops:
        ev = sim.run_to_top()
        if ev is None or ev.kind == "fall":
            log.append(("fall", sim.fall_reason, sim.time))
            break
        h = sim.hip_state()
        log.append((ev.time, ev.pitch_rate, h.hip_x, h.hip_z, h.foot_x, h.foot_z))
        sim.set_action(*actions(ev.pitch_rate))
    return log


def _law(x):
    return 0.3 + 0.15 * x, float(np.clip(0.8 * (1.05 - x), -1, 1))


def test_flat_terrain_gives_identical_results_to_no_terrain():
    a = _walk(Simulator(P, 0.4), _law, 15)
    b = _walk(Simulator(P, 0.4, terrain=Terrain.flat()), _law, 15)
    c = _walk(Simulator(P, 0.4, terrain=Terrain.profile([0.0])), _law, 15)
    assert a == b == c and len(a) == 15


@pytest.mark.parametrize("dh", [0.02, -0.02, 0.06, -0.06])
def test_step_up_and_down_invariants_in_the_simulator(dh):
    phi, w0 = 0.6, 1.6
    sim = Simulator(P, w0, terrain=Terrain.profile([dh]))
    sim.set_action(phi, 0.0)
    e0 = 0.5 * P.inertia * w0 ** 2 + P.mass * P.gravity * P.leg_length  # world energy, foot 0 at z = 0
    td = []
    while not td:
        td = [ev for ev in sim.advance() if ev.kind == "touchdown"]
    w_plus = td[0].pitch_rate  # the touchdown event carries omega just after the impact
    th_td = float(pert.touchdown_angle(phi, dh))
    th_plus = th_td - phi
    assert sim.foot_z == dh
    assert sim.foot_x == pytest.approx(math.sin(th_td) + math.sin(phi - th_td), abs=1e-12)
    # the hip did not jump: the old leg at th_td and the new leg at th_td - phi meet at the hip
    assert sim.foot_x + math.sin(th_plus) == pytest.approx(math.sin(th_td), abs=1e-12)
    assert sim.foot_z + math.cos(th_plus) == pytest.approx(math.cos(th_td), abs=1e-12)
    # angular momentum of the point mass about the new foot is conserved by the impact
    w_minus = math.sqrt(w0 ** 2 + 2 * P.gravity * (1 - math.cos(th_td)))
    r = np.array([math.sin(th_plus), math.cos(th_plus)])
    v_minus = w_minus * np.array([math.cos(th_td), -math.sin(th_td)])
    v_plus = w_plus * np.array([math.cos(th_plus), -math.sin(th_plus)])
    assert r[0] * v_plus[1] - r[1] * v_plus[0] == pytest.approx(r[0] * v_minus[1] - r[1] * v_minus[0], abs=1e-9)
    h = sim.hip_state()  # later in the same tick, in phase 2
    assert h.hip_z == pytest.approx(dh + math.cos(sim.theta), abs=1e-12)
    # world energy after = before - the impact loss, and it is conserved to the next TOP (no torque)
    loss = 0.5 * P.inertia * w_minus ** 2 * math.sin(phi) ** 2
    ev = sim.run_to_top()
    assert ev.kind == "top"
    e1 = 0.5 * P.inertia * ev.pitch_rate ** 2 + P.mass * P.gravity * (sim.foot_z + P.leg_length)
    assert e1 == pytest.approx(e0 - loss, abs=1e-8)
    assert sim.hip_state().hip_z == pytest.approx(dh + P.leg_length)
    assert ev.pitch_rate == pytest.approx(float(pert.perturbed_step_map(w0, phi, 0.0, height_change=dh)
                                                .next_pitch_rate), abs=1e-9)


@pytest.mark.parametrize("dh, reason", [(0.05, "tripped"), (-0.05, "missed_foothold")])
def test_footholds_out_of_reach_are_falls(dh, reason):
    phi = 0.3  # clearance l (1 - cos 0.3) = 44.7 mm
    sim = Simulator(P, 1.0, terrain=Terrain.profile([dh]))
    sim.set_action(phi, 0.0)
    ev = sim.run_to_top()
    assert ev.kind == "fall" and sim.fallen and sim.fall_reason == reason
    assert pert.REASONS[int(pert.perturbed_step_map(1.0, phi, 0.0, height_change=dh).reason)] == reason
    # a walker standing still at TOP does not trip before it moves
    still = Simulator(P, 0.0, terrain=Terrain.profile([dh]))
    for _ in range(20):
        still.advance()
    assert not still.fallen


def test_simulator_and_perturbed_map_agree_on_random_perturbed_steps():
    rng = np.random.default_rng(5)
    n_fell = 0
    for _ in range(80):
        x, phi, tau = rng.uniform(0.2, 2.2), rng.uniform(0.15, 0.85), rng.uniform(-1, 1)
        dh, J, f = rng.uniform(-0.06, 0.06), rng.uniform(-0.4, 0.4), rng.uniform(0.0, 0.95)
        mm = ModelMismatch(rng.uniform(0.7, 1.4), rng.uniform(0.8, 1.2), rng.uniform(0.5, 1.0))
        q = mm.apply(P)
        r = pert.perturbed_step_map(x, phi, tau, P, dh, J, f, q.mass, q.leg_length, q.max_ankle_torque)
        sim = Simulator(q, x, terrain=Terrain.profile([dh]))
        sim.set_action(*pert.saturate_action(phi, tau, q))
        sim.schedule_push(J, at_phase=f)
        ev = sim.run_to_top()
        if r.fell:
            n_fell += 1
            assert ev.kind == "fall" and sim.fall_reason == pert.REASONS[int(r.reason)]
        else:
            assert ev.kind == "top" and ev.pitch_rate == pytest.approx(float(r.next_pitch_rate), abs=1e-9)
            assert sim.pending_pushes == 0 and len(sim.pushes_applied) == 1
    assert 5 < n_fell < 75  # both outcomes exercised


# --- the simulator: pushes ----------------------------------------------------------------

def test_apply_push_changes_the_angular_momentum_about_the_stance_foot():
    q = ModelMismatch(mass_scale=2.0, leg_length_scale=1.5).apply(P)
    sim = Simulator(q, 1.0)
    assert sim.apply_push(0.6) == pytest.approx(0.6 / (2.0 * 1.5))
    assert sim.omega == pytest.approx(1.2)
    sim.set_action(0.8, 0.0)
    for _ in range(100):
        sim.advance()
    th, om = sim.theta, sim.omega
    d = sim.apply_push(-0.3)
    assert d == pytest.approx(-0.3 * math.cos(th) / 3.0) and sim.omega == pytest.approx(om + d)
    # L = m l^2 omega changes by the impulse's moment l cos(theta) J
    assert q.mass * q.leg_length ** 2 * d == pytest.approx(q.leg_length * math.cos(th) * -0.3)


def test_a_push_at_an_exact_time_inside_a_tick():
    sim = Simulator(P, 1.0)
    sim.set_action(0.5, 0.2)
    t_push = 0.0734567
    sim.schedule_push(0.25, at_time=t_push)
    ref = Simulator(P, 1.0)
    ref.set_action(0.5, 0.2)
    ev = sim.run_to_top()
    assert sim.pushes_applied[0][0] == pytest.approx(t_push, abs=1e-12)
    ev_ref = ref.run_to_top()
    assert ev.pitch_rate != ev_ref.pitch_rate
    # same as the phase push at the angle reached at t_push
    probe = Simulator(P, 1.0)
    probe.set_action(0.5, 0.2)
    while probe.time + probe.params.dt <= t_push:
        probe.advance()
    th_p = rk4(probe.hooks.accel(0.2, 0.5, None), probe.y, t_push - probe.time)[0]
    r = pert.perturbed_step_map(1.0, 0.5, 0.2, push=0.25, push_phase=th_p / 0.25)
    assert ev.pitch_rate == pytest.approx(float(r.next_pitch_rate), abs=1e-9)


def test_phase_push_fires_in_the_current_or_next_step():
    sim = Simulator(P, 1.0)
    sim.set_action(0.5, 0.0)
    for _ in range(200):  # past theta = 0.1 of 0.25
        sim.advance()
    assert sim.phase == 1 and sim.theta > 0.1
    sim.schedule_push(0.1, at_phase=0.2)  # already passed in this step: next step
    ev = sim.run_to_top()
    assert ev.kind == "top" and sim.pending_pushes == 1 and not sim.pushes_applied
    sim.set_action(0.5, 0.0)
    x = ev.pitch_rate
    ev = sim.run_to_top()
    assert sim.pending_pushes == 0 and len(sim.pushes_applied) == 1
    r = pert.perturbed_step_map(x, 0.5, 0.0, push=0.1, push_phase=0.2)
    assert ev.pitch_rate == pytest.approx(float(r.next_pitch_rate), abs=1e-9)


def test_a_hard_backward_push_is_a_fall_back():
    sim = Simulator(P, 0.8)
    sim.set_action(0.5, 0.0)
    sim.schedule_push(-1.0, at_phase=0.5)
    assert sim.run_to_top().kind == "fall" and sim.fall_reason == "fell_back"


def test_push_scheduling_errors_and_scope():
    sim = Simulator(P, 1.0)
    sim.set_action(0.5, 0.0)
    for _ in range(10):
        sim.advance()
    with pytest.raises(ValueError):
        sim.schedule_push(0.1, at_time=0.001)  # in the past
    with pytest.raises(ValueError):
        sim.schedule_push(0.1)
    with pytest.raises(ValueError):
        sim.apply_push(float("inf"))
    with pytest.raises(ValueError, match="planar"):
        TorsoSimulator().apply_push(0.1, lateral=0.1)     # no lateral dynamics
    with pytest.raises(ValueError, match="planar"):
        sim.schedule_push(0.0, at_phase=0.5, lateral=0.2)
    with pytest.raises(ValueError):
        RollSimulator().schedule_push(0.0, at_phase=0.5, lateral=float("nan"))
    with pytest.raises(ValueError):
        Simulator(P, 1.0, terrain=[0.0, 0.1])


def test_a_push_while_standing_at_rest_is_applied_at_its_time():
    sim = Simulator(P, 0.0)
    sim.schedule_push(0.5, at_time=0.0105)
    for _ in range(10):
        sim.advance()
    assert sim.omega == 0.0 and sim.theta == 0.0
    sim.advance()
    assert sim.pushes_applied[0][0] == pytest.approx(0.0105) and sim.omega > 0.49 and sim.theta > 0


def test_make_simulator_applies_the_whole_bundle():
    pz = Perturbations(2, Terrain.profile([0.01]), TopNoise(0.0, 2), ModelMismatch(mass_scale=1.3),
                       (Push(0.2, at_phase=0.5),))
    sim = pz.make_simulator(P, 1.0)
    assert sim.params.mass == 1.3 and sim.pending_pushes == 1 and sim.terrain == Terrain.profile([0.01])
    sim.set_action(0.5, 0.3)
    ev = sim.run_to_top()
    r = pert.perturbed_step_map(1.0, 0.5, 0.3, P, 0.01, 0.2, 0.5, mass=1.3)
    assert ev.pitch_rate == pytest.approx(float(r.next_pitch_rate), abs=1e-9)


# --- pushes on the walker with a torso and the walker with roll -----------------

def _torso_at_equilibrium(v=2.5):
    from walker_dp_controller.paths import default_policy_dir
    from walker_dp_controller.policy import PolicyLibrary
    pol = PolicyLibrary.load(default_policy_dir("torso")).by_v(v)
    w0, psi0 = pol.equilibrium["top_pitch_rate"], pol.equilibrium["torso_top_angle"]
    a = pol.lookup((w0, psi0))
    return w0, psi0, (float(a["step_angle"]), float(a["ankle_torque"]), float(a["torso_target"]))


def test_torso_push_at_top_is_the_step_map_from_the_pushed_state():
    """A push at phase 0 on the 1 ms TorsoSimulator lands on the vectorised map's next TOP
    started from (omega + d omega, psi, d nu): one model for the sim and the robustness loop."""
    from walker_sim.models import torso
    w0, psi0, act = _torso_at_equilibrium()
    for J in (0.2, -0.15):
        sim = TorsoSimulator(initial_pitch_rate=w0, initial_torso_angle=psi0)
        sim.set_action(*act)
        sim.schedule_push(J, at_phase=0.0)
        ev = sim.run_to_top()
        d_omega, d_nu = torso.push_velocity_change(0.0, psi0, J)
        r = torso.step_map(w0 + d_omega, psi0, *act, torso_rate=d_nu)
        assert ev.kind == "top" and sim.pushes_applied[0][:3] == (0.0, J, pytest.approx(float(d_omega)))
        assert ev.pitch_rate == pytest.approx(float(r.next_pitch_rate), abs=1e-6)
        assert sim.psi == pytest.approx(float(r.next_torso_angle), abs=1e-6)
        assert sim.nu == pytest.approx(float(r.next_torso_rate), abs=1e-6)


def test_torso_push_changes_the_momentum_about_the_foot_by_l_cos_theta_j_and_not_the_torsos():
    from walker_sim.models import torso
    from walker_sim.models.torso import TorsoParams
    p = TorsoParams()
    th, psi, om, nu, J = 0.17, 0.3, 0.9, -0.2, 0.35
    d_omega, d_nu = torso.push_velocity_change(th, psi, J, p)
    dL = (torso.angular_momentum_about_foot(th, psi, om + d_omega, nu + d_nu, p)
          - torso.angular_momentum_about_foot(th, psi, om, nu, p))
    dLt = (torso.torso_momentum_about_hip(th, psi, om + d_omega, nu + d_nu, p)
           - torso.torso_momentum_about_hip(th, psi, om, nu, p))
    assert dL == pytest.approx(p.leg_length * math.cos(th) * J, rel=1e-12)
    assert abs(dLt) < 1e-12 and d_nu < 0.0          # the torso lags: it tips back
    # without torso inertia it is the planar walker's J cos(theta) / (m l)
    flat = TorsoParams(torso_mass=0.0)
    assert torso.push_velocity_change(th, psi, J, flat)[0] == pytest.approx(J * math.cos(th) / 0.5)


def test_torso_mid_stance_push_fires_at_its_phase_and_slows_the_walker():
    w0, psi0, act = _torso_at_equilibrium()
    base = TorsoSimulator(initial_pitch_rate=w0, initial_torso_angle=psi0)
    base.set_action(*act)
    nominal = base.run_to_top().pitch_rate
    sim = TorsoSimulator(initial_pitch_rate=w0, initial_torso_angle=psi0)
    sim.set_action(*act)
    sim.schedule_push(-0.2, at_phase=0.5)
    ev = sim.run_to_top()
    (t, J, d, lat, d_roll), = sim.pushes_applied
    # applied when theta reached half of phi/2, inside a tick (not on the 1 ms grid)
    assert ev.kind == "top" and J == -0.2 and d < 0.0 and lat == 0.0 and d_roll == 0.0
    assert t % 0.001 > 1e-9 and ev.pitch_rate < nominal - 0.1


def test_roll_lateral_push_at_top_is_the_step_map_from_the_pushed_state():
    from walker_dp_controller.paths import default_policy_dir
    from walker_dp_controller.policy import PolicyLibrary
    from walker_sim.models import roll
    pol = PolicyLibrary.load(default_policy_dir("roll")).by_v(2.0)
    w = pol.equilibrium["top_pitch_rate"]
    a = pol.lookup((w, 0.0, 0.0))
    act = (float(a["step_angle"]), float(a["ankle_torque"]), float(a["step_roll"]))
    for Jx, Jy in ((0.0, 0.1), (0.05, -0.08)):
        sim = RollSimulator(initial_pitch_rate=w)
        sim.set_action(*act)
        sim.schedule_push(Jx, at_phase=0.0, lateral=Jy)
        ev = sim.run_to_top()
        d_omega, d_rho = roll.push_velocity_change(0.0, 0.0, Jx, Jy)
        assert sim.pushes_applied[0][1:] == (Jx, pytest.approx(float(d_omega)), Jy, pytest.approx(float(d_rho)))
        r = roll.step_map(w + d_omega, 0.0, d_rho, act[0], act[2], act[1])
        assert ev.kind == "top" and ev.pitch_rate == pytest.approx(float(r.next_pitch_rate), abs=1e-6)
        assert sim.last_top_roll[0] == pytest.approx(float(r.next_roll), abs=1e-6)
        assert sim.last_top_roll[1] == pytest.approx(float(r.next_roll_rate), abs=1e-6)


def test_roll_push_changes_the_hip_velocity_by_the_impulse_across_the_leg():
    from walker_sim.models import roll
    from walker_sim.models.roll import RollParams
    p = RollParams(mass=2.0, leg_length=0.8)
    th, ph, Jx, Jy = 0.21, -0.12, 0.3, 0.25
    d_omega, d_rho = roll.push_velocity_change(th, ph, Jx, Jy, p)
    dv = roll.hip_velocity(th, ph, d_omega, d_rho, p)
    e = roll.leg_vector(th, ph)
    J = np.array([Jx, Jy, 0.0])
    assert np.allclose(dv, (J - (J @ e) * e) / p.mass, atol=1e-12)


def test_model_mismatch_scales_every_walkers_parameters():
    from walker_sim.models.roll import RollParams
    from walker_sim.models.torso import TorsoParams
    m = ModelMismatch(1.5, 0.9, 0.5)
    t = m.apply(TorsoParams())
    assert (t.hip_mass, t.torso_mass, t.leg_length, t.max_ankle_torque) == (0.75, 0.75, 0.9, 0.5)
    assert t.torso_length == TorsoParams().torso_length
    r = m.apply(RollParams())
    assert (r.mass, r.leg_length, r.max_ankle_torque) == (1.5, 0.9, 0.5)
    with pytest.raises(TypeError):
        m.apply({"mass": 1.0})


@pytest.mark.parametrize("make", [TorsoSimulator, RollSimulator])
def test_a_push_while_the_other_walkers_stand_at_rest_is_applied_at_its_time(make):
    """Balanced at TOP with a push pending: nothing moves (no fall) until the push, which is
    applied at its time inside the tick; then the walker walks off the pushed rate."""
    sim = make()
    sim.schedule_push(0.5, at_time=0.0105)
    events = []
    for _ in range(10):
        events += sim.advance()
    assert not events and not sim.fallen and sim.omega == 0.0 and sim.theta == 0.0
    assert sim.pending_pushes == 1
    sim.advance()
    assert not sim.fallen and sim.pending_pushes == 0
    assert sim.pushes_applied[0][0] == pytest.approx(0.0105) and sim.omega > 0.4 and sim.theta > 0


@pytest.mark.parametrize("make", [TorsoSimulator, RollSimulator])
def test_a_phase_push_pending_at_rest_waits_without_falling(make):
    sim = make()
    sim.schedule_push(0.5, at_phase=0.5)
    for _ in range(50):
        assert sim.advance() == []
    assert not sim.fallen and sim.pending_pushes == 1 and sim.theta == 0.0
