"""Physics of the planar walker: invariants, closed forms, and step map vs 1 ms simulator."""
import math

import numpy as np
import pytest

from walker_sim.models import planar
from walker_sim.models.planar import PlanarParams, step_map
from walker_sim.simulator import Simulator

P = PlanarParams()


def test_paper_parameters():
    assert (P.mass, P.leg_length, P.inertia, P.gravity, P.dt) == (1.0, 1.0, 1.0, 9.81, 0.001)


def test_energy_conserved_in_stance_with_zero_torque():
    sim = Simulator(P, initial_pitch_rate=1.2)
    sim.set_action(0.9, 0.0)  # long step: stays in phase 1 for many ticks
    e0 = planar.energy(sim.theta, sim.omega, 0.0, P)
    n = 0
    while sim.phase == 1:
        sim.advance()
        if sim.phase == 1:
            n += 1
            assert planar.energy(sim.theta, sim.omega, 0.0, P) == pytest.approx(e0, abs=1e-9)
    assert n > 100


def test_torque_work_enters_energy():
    sim = Simulator(P, initial_pitch_rate=0.5)
    sim.set_action(0.9, 0.7)
    e0 = planar.energy(sim.theta, sim.omega, 0.7, P)
    for _ in range(150):
        sim.advance()
    assert sim.phase == 1
    assert planar.energy(sim.theta, sim.omega, 0.7, P) == pytest.approx(e0, abs=1e-9)


@pytest.mark.parametrize("phi", [0.1, 0.4, 0.7, 0.95])
@pytest.mark.parametrize("omega", [0.3, 1.0, 2.5])
def test_impact_conserves_angular_momentum_about_new_foot(phi, omega):
    l, m = P.leg_length, P.mass
    th = phi / 2
    # hip before impact, relative to the old foot at the origin, and its velocity
    hip = np.array([l * math.sin(th), l * math.cos(th)])
    v_minus = l * omega * np.array([math.cos(th), -math.sin(th)])
    new_foot = np.array([2 * l * math.sin(th), 0.0])
    th_p, om_p = planar.impact(th, omega, phi)
    assert th_p == pytest.approx(-phi / 2)
    v_plus = l * om_p * np.array([math.cos(th_p), -math.sin(th_p)])
    r = hip - new_foot

    def cross(a, b):
        return a[0] * b[1] - a[1] * b[0]

    assert m * cross(r, v_plus) == pytest.approx(m * cross(r, v_minus), rel=1e-12)
    # the impact never adds energy
    assert 0.5 * om_p ** 2 <= 0.5 * omega ** 2


def test_zero_torque_step_matches_closed_form():
    w0, phi = 1.3, 0.5
    a = phi / 2
    k = 2 * P.mass * P.gravity * P.leg_length / P.inertia
    w_minus_sq = w0 ** 2 + k * (1 - math.cos(a))
    w2 = math.sqrt(w_minus_sq * math.cos(phi) ** 2 - k * (1 - math.cos(a)))
    r = step_map(w0, phi, 0.0)
    assert not r.fell
    assert float(r.next_pitch_rate) == pytest.approx(w2, rel=1e-12)


def test_step_map_and_1ms_simulator_agree_on_random_valid_inputs():
    rng = np.random.default_rng(1)
    n = 400
    w = rng.uniform(0.0, 3.0, n)
    phi = rng.uniform(0.02, 0.98, n)
    tau = rng.uniform(-1.0, 1.0, n)
    r = step_map(w, phi, tau)
    ok = np.nonzero(~r.fell)[0]
    assert ok.size > 200
    dts, dvs = [], []
    for i in ok:
        sim = Simulator(P, initial_pitch_rate=w[i])
        sim.set_action(phi[i], tau[i])
        ev = sim.run_to_top(max_time=20.0)
        assert ev is not None and ev.kind == "top", (w[i], phi[i], tau[i], ev)
        dts.append(abs(ev.time - r.step_time[i]))
        dvs.append(abs(ev.pitch_rate - r.next_pitch_rate[i]))
    assert max(dts) <= 0.002
    assert max(dvs) <= 0.005


def test_step_map_and_simulator_agree_on_failures():
    cases = [(0.0, 0.5, -0.5, "fell_back"), (0.2, 0.9, 0.0, "no_top"), (2.99, 0.05, 1.0, "too_fast")]
    for w, phi, tau, reason in cases:
        r = step_map(w, phi, tau)
        assert planar.REASONS[int(r.reason)] == reason
        sim = Simulator(P, initial_pitch_rate=w)
        sim.set_action(phi, tau)
        ev = sim.run_to_top(max_time=20.0)
        assert ev is not None and ev.kind == "fall" and ev.reason == reason


def test_invalid_inputs_are_flagged_not_nan_crashes():
    r = step_map(np.array([np.nan, 1.0, 1.0, 1.0, -0.1, 3.5]),
                 np.array([0.5, 0.0, 1.0, 0.5, 0.5, 0.5]),
                 np.array([0.0, 0.0, 0.0, 1.5, 0.0, 0.0]))
    assert list(r.reason) == [planar.INVALID] * 6
    assert np.all(np.isnan(r.next_pitch_rate))


def test_valid_steps_have_finite_results():
    w, phi, tau = np.meshgrid(np.linspace(0, 3, 31), np.linspace(0.01, 0.99, 25),
                              np.linspace(-1, 1, 21), indexing="ij")
    r = step_map(w, phi, tau)
    ok = ~r.fell
    assert ok.any()
    assert np.all(np.isfinite(r.next_pitch_rate[ok])) and np.all(r.step_time[ok] > 0)
    assert np.all((r.next_pitch_rate[ok] >= 0) & (r.next_pitch_rate[ok] <= 3.0))


def test_standing_start_needs_forward_torque():
    assert planar.REASONS[int(step_map(0.0, 0.5, 0.0).reason)] == "fell_back"
    r = step_map(0.0, 0.5, 0.5)
    assert not r.fell and float(r.next_pitch_rate) > 0


def test_simulator_rejects_out_of_range_actions_and_keeps_the_last_good_one():
    sim = Simulator(P)
    sim.set_action(0.5, 0.3)
    for bad in [(1.2, 0.0), (0.5, 2.0), (float("nan"), 0.0), (0.0, 0.0)]:
        with pytest.raises(ValueError):
            sim.set_action(*bad)
    assert (sim.step_angle, sim.ankle_torque) == (0.5, 0.3)


def test_simulator_ticks_stay_on_the_1ms_grid_across_events():
    sim = Simulator(P)
    sim.set_action(0.5, 0.6)
    boundaries = []
    while sim.step < 3:
        sim.advance()
        if sim.awaiting_action:
            sim.set_action(0.5, 0.6)
        if sim.at_boundary:
            boundaries.append(sim.time_ns)
    assert all(b % 1_000_000 == 0 for b in boundaries)
    assert np.all(np.diff(boundaries) == 1_000_000)
