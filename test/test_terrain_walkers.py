"""Seeded rough ground for the torso and roll walkers: the touchdown guard and impact on a foothold dh above
or below the stance foot, the fall reasons, and the robustness report's terrain section (offline)."""
import math
from dataclasses import replace

import numpy as np
import pytest

from walker_dp_controller.analysis.robustness import core
from walker_dp_controller.analysis.robustness import roll as rr
from walker_dp_controller.analysis.robustness import torso as rt
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary
from walker_sim import perturbations as pert
from walker_sim.models import planar, roll, torso
from walker_sim.simulator import RollSimulator, Simulator, TorsoSimulator

TP, RP = torso.TorsoParams(), roll.RollParams()


def _record_impacts(sim) -> list:
    """Wrap the hooks' impact: each call appends (pre-impact state y, post state, new foot, old foot)."""
    seen, inner = [], sim.hooks.impact

    def impact(s, y, td):
        old = (s.foot_x, s.foot_y, s.foot_z)
        y_plus, foot = inner(s, y, td)
        seen.append((tuple(y), y_plus, foot, old))
        return y_plus, foot
    sim.hooks.impact = impact
    return seen


def _walk(sim, actions, n_steps):
    """Take ``n_steps`` steps, answering each TOP with ``actions``; the TOP events and the trace of states."""
    tops, trace = [], []
    for _ in range(n_steps):
        sim.set_action(*actions)
        while True:
            evs = sim.advance()
            trace.append((sim.time_ns, sim.y, sim.phase))
            tops += [(e.kind, e.time, e.pitch_rate, e.reason) for e in evs]
            if sim.awaiting_action or sim.fallen:
                break
        if sim.fallen:
            break
    return tops, trace


@pytest.mark.parametrize("cls, act", [(TorsoSimulator, (0.55, 0.1, 0.1)), (RollSimulator, (0.55, 0.1, 0.05))])
def test_flat_foothold_terrain_is_flat_ground(cls, act):
    """dh = 0 at every step (a terrain object, not None): the same states and events as flat ground."""
    flat = cls(None, 1.2)
    level = cls(None, 1.2, terrain=pert.Terrain.profile([0.0]))
    a, b = _walk(flat, act, 4), _walk(level, act, 4)
    assert len(a[0]) >= 5 and a == b                       # bit for bit: touchdowns, TOPs (and a fall, if any)
    assert level.foot_z == 0.0 and level.foot_x == pytest.approx(flat.foot_x, abs=1e-12)


@pytest.mark.parametrize("dh", [0.03, -0.04])
def test_torso_lands_at_the_geometric_touchdown_angle(dh):
    sim = TorsoSimulator(TP, 1.2, terrain=pert.Terrain.profile([dh]))
    seen = _record_impacts(sim)
    phi = 0.55
    sim.set_action(phi, 0.1, 0.1)
    ev = sim.run_to_top(5.0)
    assert ev.kind == "top" and len(seen) == 1
    y, y_plus, foot, _ = seen[0]
    th_td = planar.touchdown_angle(phi, dh)
    assert y[0] == th_td                                   # the guard is exactly theta = theta_td
    assert th_td == pytest.approx(phi / 2 - math.asin(dh / (2 * math.sin(phi / 2))), abs=1e-15)
    assert (th_td > phi / 2) == (dh < 0)                   # a lower foothold is met later
    assert y_plus[0] == pytest.approx(th_td - phi, abs=1e-15)
    # the swing foot (hip minus the swing leg) is at the new foot, dh above the old one
    hx, hz = math.sin(y[0]), math.cos(y[0])
    assert foot[0] == pytest.approx(hx + math.sin(phi - y[0]), abs=1e-12)
    assert foot[2] == dh and hz - math.cos(phi - y[0]) == pytest.approx(dh, abs=1e-12)
    hs = sim.hip_state()
    assert hs.foot_z == dh and hs.hip_z == pytest.approx(dh + math.cos(sim.theta), abs=1e-12)   # TOP over the new foot


@pytest.mark.parametrize("dh", [0.03, -0.04])
def test_roll_lands_on_the_foothold(dh):
    """The roll guard G = dh / l: the swing foot is at the foothold height, at zero roll the planar angle."""
    sim = RollSimulator(RP, 1.2, 0.05, -0.1, terrain=pert.Terrain.profile([dh]))
    seen = _record_impacts(sim)
    sim.set_action(0.55, 0.1, 0.08)
    ev = sim.run_to_top(5.0)
    assert ev.kind == "top"
    y, y_plus, foot, old = seen[0]
    g = roll.touchdown_guard(y[0], y[1], 0.55, 0.08)
    assert g == pytest.approx(dh, abs=1e-10)
    hip = np.array(old) + np.asarray(roll.leg_vector(y[0], y[1]))
    new_leg = np.asarray(roll.leg_vector(y_plus[0], y_plus[1]))
    np.testing.assert_allclose(hip - new_leg, foot, atol=1e-10)   # the new foot is the swing foot, dh up
    assert foot[2] == dh
    # zero roll: the roll walker's touchdown is the planar geometry's
    flat = RollSimulator(RP, 1.2, terrain=pert.Terrain.profile([dh]))
    seen0 = _record_impacts(flat)
    flat.set_action(0.55, 0.1, 0.0)
    flat.run_to_top(5.0)
    assert seen0[0][0][0] == pytest.approx(planar.touchdown_angle(0.55, dh), abs=1e-10)
    assert seen0[0][0][1] == 0.0


def _torso_momenta(theta, psi, omega, nu, foot, p=TP):
    """Cartesian angular momentum of the walker about ``foot`` (x, z) and of the torso about the hip."""
    l, r = p.leg_length, p.torso_length
    hip = np.array([l * math.sin(theta), l * math.cos(theta)])
    vh = l * omega * np.array([math.cos(theta), -math.sin(theta)])
    top = hip + r * np.array([math.sin(psi), math.cos(psi)])
    vt = vh + r * nu * np.array([math.cos(psi), -math.sin(psi)])

    def L(pos, v, m):  # + forward: z vx - x vz
        d = pos - foot
        return m * (d[1] * v[0] - d[0] * v[1])
    ke = 0.5 * p.hip_mass * vh @ vh + 0.5 * p.torso_mass * vt @ vt
    return L(hip, vh, p.hip_mass) + L(top, vt, p.torso_mass), L(top, vt, p.torso_mass) - L(hip, vt, p.torso_mass), ke


@pytest.mark.parametrize("dh", [0.0, 0.05, -0.06])
def test_torso_impact_at_the_touchdown_pitch_conserves_its_momenta(dh):
    phi, psi, omega, nu = 0.6, 0.15, 1.3, -0.4
    th = planar.touchdown_angle(phi, dh)
    th_p, om_p, ps_p, nu_p = torso.impact(th, omega, psi, nu, phi, TP)
    new_foot = np.array([math.sin(th) + math.sin(phi - th), dh])      # the swing foot (legs of 1 m)
    L0, T0, E0 = _torso_momenta(th, psi, omega, nu, new_foot)
    # after: the same hip and torso positions, now over the new foot
    hip = np.array([math.sin(th), math.cos(th)])
    assert hip == pytest.approx(new_foot + np.array([math.sin(th_p), math.cos(th_p)]), abs=1e-12)
    L1, T1, E1 = _torso_momenta(th_p, ps_p, om_p, nu_p, np.zeros(2))
    L1b, _, _ = _torso_momenta(th_p, ps_p, om_p, nu_p, new_foot - hip + np.array([math.sin(th_p), math.cos(th_p)]))
    assert L1 == pytest.approx(L0, abs=1e-12) and L1b == pytest.approx(L0, abs=1e-12)
    assert T1 == pytest.approx(T0, abs=1e-12)
    assert 0.0 < E1 < E0                                           # an inelastic impact loses energy
    assert ps_p == psi and th_p == th - phi


def test_roll_impact_on_a_foothold_conserves_angular_momentum_about_the_new_foot():
    sim = RollSimulator(RP, 1.1, -0.05, 0.2, terrain=pert.Terrain.profile([-0.03]))
    seen = _record_impacts(sim)
    sim.set_action(0.5, 0.0, -0.1)
    sim.run_to_top(5.0)
    y, y_plus, foot, old = seen[0]
    hip = np.array(old) + np.asarray(roll.leg_vector(y[0], y[1]))
    v0 = np.asarray(roll.hip_velocity(y[0], y[1], y[2], y[3]))
    v1 = np.asarray(roll.hip_velocity(y_plus[0], y_plus[1], y_plus[2], y_plus[3]))
    np.testing.assert_allclose(roll.angular_momentum_about(foot, hip, v1), roll.angular_momentum_about(foot, hip, v0),
                               atol=1e-12)
    assert v1 @ v1 < v0 @ v0


@pytest.mark.parametrize("cls, act", [(Simulator, (0.5, 0.0)), (TorsoSimulator, (0.5, 0.0, 0.0)),
                                      (RollSimulator, (0.5, 0.0, 0.0))])
def test_footholds_out_of_reach_are_falls(cls, act):
    c = planar.clearance(0.5)
    up = cls(None, 1.0, terrain=pert.Terrain.profile([c + 0.01]))
    up.set_action(*act)
    assert up.run_to_top(5.0).kind == "fall" and up.fall_reason == "tripped" and up.step == 0
    down = cls(None, 1.0, terrain=pert.Terrain.profile([-0.6]))
    down.set_action(*act)
    assert down.run_to_top(5.0).kind == "fall" and down.fall_reason == "missed_foothold"
    assert down.fall_reason in down.hooks.reasons and up.fall_reason in up.hooks.reasons
    if cls is RollSimulator:       # the roll walker's guard runs on to max_touchdown_pitch
        assert down.theta > RP.max_touchdown_pitch
        # just below the planar reach -c it lands, with the new leg past vertical: its own reason
        low = RollSimulator(RP, 1.0, terrain=pert.Terrain.profile([-(c + 0.02)]))
        low.set_action(*act)
        assert low.run_to_top(5.0).kind == "fall" and low.fall_reason == "landed_past_top" and low.theta > 0
        high = RollSimulator(RP, 1.0, terrain=pert.Terrain.profile([-(c - 0.01)]))
        high.set_action(*act)
        assert high.run_to_top(5.0).kind == "top" and high.foot_z == -(c - 0.01)
    else:
        assert down.step == 0 and down.theta == 0.0 and down.omega == 1.0   # the planar geometry: a fall at its TOP


def test_flat_roll_scuff_keeps_its_reason():
    """On flat ground a step that cannot land stays no_touchdown (tripped / missed_foothold need a foothold)."""
    for terrain in (None, pert.Terrain.profile([0.0])):
        sim = RollSimulator(RP, 1.0, terrain=terrain)
        sim.set_action(0.05, 0.0, 0.5)       # a large step roll: the foot never comes down to the ground
        assert sim.run_to_top(5.0).kind == "fall" and sim.fall_reason == "no_touchdown"


@pytest.fixture(scope="module")
def torso_pol():
    return PolicyLibrary.load(default_policy_dir("torso")).by_v(0.5)


def _x0(pol):
    """The stored equilibrium TOP state (omega, psi, nu) of a torso policy."""
    return np.array([pol.equilibrium[k] for k in ("top_pitch_rate", "torso_top_angle", "torso_top_rate")])


def test_terrain_walk_counts_steps_and_stops_after_a_fall(torso_pol):
    walk = lambda terrain, n: rt.walk_terrain(torso_pol, _x0(torso_pol), terrain, n)   # noqa: E731
    tw = core.terrain_walk(walk, (0.02, 0.003, 0.05), seeds=2, n_steps=4)
    assert tw.amplitudes == (0.003, 0.02, 0.05)
    assert tw.steps[0] == 4 and tw.steps[1] < 4 and tw.steps[2] is None and tw.walked == 0.003
    assert tw.reasons[1] in torso.REASONS[1:] and tw.cell(2) == "-" and tw.cell(0) == "4"
    # a cell is one seed's run: the same run on the simulator
    k = min(walk(pert.Terrain.random(0.02, s), 4)[0] for s in range(2))
    assert tw.cell(1) == f"{k}; {tw.reasons[1]}"


def test_robustness_reports_have_the_terrain_section(torso_pol):
    spec = replace(rt.Spec.quick(), terrain_amplitudes=(0.003, 0.02), terrain_seeds=1, terrain_steps=4)
    xs = _x0(torso_pol)[None]
    res = [rt.PolicyResult(v=torso_pol.v, forward_speed=0.5)]
    rt.terrain_walks([torso_pol], xs, res, spec)
    rep = core.Report()
    rep.terrain(res, "Seeded random terrain (1 ms simulator)")
    text = rep.text()
    assert "## Seeded random terrain (1 ms simulator)" in text and "| a = 3 mm | a = 20 mm | walked (mm) |" in text
    assert "uniform in [-a, a] m; seed 0), for 4 steps" in text
    assert f"| 0.5 | 0.500 | 4 | {res[0].terrain_walk.cell(1)} | 3 |" in text
    # the roll walker's section, from the same scaffold
    law = PolicyLibrary.load(default_policy_dir("roll")).by_v(3.0)
    rres = [rr.PolicyResult(v=3.0, forward_speed=1.0)]
    rres[0].x_star = float(law.equilibrium["top_pitch_rate"])
    rr.terrain_walks([law], rres, replace(rr.Spec.quick(), terrain_amplitudes=(0.01,), terrain_seeds=1,
                                          terrain_steps=4))
    assert rres[0].terrain_walk.steps == (4,) and rres[0].terrain_walk.walked == 0.01
    assert rr.walk_terrain(law, rres[0].x_star, pert.Terrain.random(0.01, 0), 4) == (4, "")
    rep = core.Report()
    rep.terrain(rres)
    assert "| 3 | 1.000 | 4 | >= 10 |" in rep.text()          # every amplitude run walked: the scan's end
    none = replace(rt.Spec.quick(), terrain_amplitudes=())
    empty = [rt.PolicyResult(v=1.0, forward_speed=1.0)]
    rt.terrain_walks([torso_pol], xs, empty, none)
    assert empty[0].terrain_walk is None


@pytest.mark.parametrize("cls", [Simulator, TorsoSimulator, RollSimulator])
def test_a_terrain_must_be_a_terrain(cls):
    for bad in ([0.0, 0.1], object()):
        with pytest.raises(TypeError, match="must be a walker_sim.perturbations.Terrain"):
            cls(None, 1.0, terrain=bad)
        with pytest.raises(ValueError):            # the planar walker's earlier error class, kept
            cls(None, 1.0, terrain=bad)
    assert cls(None, 1.0, terrain=pert.Terrain.random(0.01, 3)).hooks.terrain
