"""Property-based tests (hypothesis) of the pure core, beyond test/test_properties.py.

test_properties.py covers the paper's step map on in-range inputs, ``Grid.interpolate``
clamping on a synthetic grid and a 1-D policy file round trip.  Here: the perturbed
step map (terrain, pushes, mismatch), its agreement with the paper's map when
unperturbed, lookups of the shipped policy tables and of the linear laws and blends
outside their grids, N-D policy files and libraries round-tripping, and the
perturbation records round-tripping through JSON.
"""
import json
from functools import lru_cache

import numpy as np
from hypothesis import assume, given, settings, strategies as st

from walker_dp_controller.linear_laws import ACTION_LIMITS, LinearLibrary
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary, PolicyTable, load_policy, policy_filename, write_index
from walker_sim import perturbations as pert
from walker_sim.models import planar

rates = st.floats(0.0, 3.0, allow_nan=False)
angles = st.floats(1e-3, 0.999, allow_nan=False)
torques = st.floats(-1.0, 1.0, allow_nan=False)
heights = st.floats(-0.3, 0.3, allow_nan=False)
impulses = st.floats(-3.0, 3.0, allow_nan=False)
phases = st.floats(0.0, 0.999, allow_nan=False)
scales = st.floats(0.2, 5.0, allow_nan=False)
anything = st.floats(allow_nan=True, allow_infinity=True)


@lru_cache(maxsize=None)
def _lib(model):
    return PolicyLibrary.load(default_policy_dir(model))


@settings(max_examples=300, deadline=None)
@given(rates, angles, torques, heights, impulses, phases, scales, scales, scales)
def test_perturbed_step_map_never_returns_nan_for_inputs_in_range(w, phi, tau, dh, J, f, sm, sl, st_):
    r = pert.perturbed_step_map(w, phi, tau, height_change=dh, push=J, push_phase=f, mass=sm,
                                leg_length=sl, max_ankle_torque=st_)
    reason = int(r.reason)
    assert reason != planar.INVALID and 0 <= reason < len(pert.REASONS)
    if reason == planar.OK:
        assert np.isfinite(r.next_pitch_rate) and 0.0 < r.next_pitch_rate <= 3.0
        th = float(r.touchdown_angle)
        assert 0.0 <= th <= phi  # the foot lands between TOP and the swing leg's vertical
    else:
        assert np.isnan(r.next_pitch_rate)
    assert (reason == pert.TRIPPED) == (dh >= pert.clearance(phi, sl))


@settings(max_examples=200, deadline=None)
@given(rates, angles, torques)
def test_unperturbed_map_is_the_paper_map(w, phi, tau):
    a = planar.step_map(w, phi, tau, with_time=False)
    b = pert.perturbed_step_map(w, phi, tau, height_change=0.0, push=0.0)
    assert int(a.reason) == int(b.reason)
    if not a.fell:
        assert abs(float(a.next_pitch_rate) - float(b.next_pitch_rate)) <= 1e-12


@settings(max_examples=200, deadline=None)
@given(anything, anything, anything, anything, anything)
def test_perturbed_step_map_refuses_out_of_range_input_without_nan_leaks(w, phi, tau, dh, J):
    r = pert.perturbed_step_map(w, phi, tau, height_change=dh, push=J)
    in_range = (np.isfinite([w, phi, tau, dh, J]).all() and 0 <= w <= 3 and 0 < phi < 1)
    if not in_range:
        assert int(r.reason) == planar.INVALID and np.isnan(r.next_pitch_rate)
    else:
        assert int(r.reason) != planar.INVALID


@settings(max_examples=100, deadline=None)
@given(rates, angles, st.floats(0.0, 0.5), phases)
def test_a_forward_push_never_slows_the_next_top(w, phi, J, f):
    assume(w > 0.05)
    tau = 0.3
    base = pert.perturbed_step_map(w, phi, tau)
    pushed = pert.perturbed_step_map(w, phi, tau, push=J, push_phase=f)
    assume(not base.fell and not pushed.fell)
    assert float(pushed.next_pitch_rate) >= float(base.next_pitch_rate) - 1e-12


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 14), st.floats(-1e6, 1e6, allow_nan=False))
def test_shipped_policy_lookups_outside_the_grid_clamp(i, x):
    pol = _lib("planar").policies[i]
    got = pol.lookup(np.array([[x]]))
    edge = pol.lookup(np.array([[min(max(x, 0.0), 3.0)]]))
    for k in pol.action_names:
        assert got[k][0] == edge[k][0]
        assert pol.actions[k].min() <= got[k][0] <= pol.actions[k].max()


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 16), st.floats(-1e3, 1e3, allow_nan=False), st.floats(-1e3, 1e3, allow_nan=False))
def test_two_dimensional_policy_lookups_outside_the_grid_clamp(i, x, y):
    pol = _lib("torso").policies[i]
    (ax0, ax1) = pol.state_axes
    got = pol.lookup(np.array([[x, y]]))
    edge = pol.lookup(np.array([[np.clip(x, ax0[0], ax0[-1]), np.clip(y, ax1[0], ax1[-1])]]))
    for k in pol.action_names:
        assert got[k][0] == edge[k][0] and np.isfinite(got[k][0])


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(["gain_scheduled", "lqr"]), st.integers(0, 14), st.floats(-1e6, 1e6, allow_nan=False))
def test_linear_laws_saturate_to_the_action_limits(kind, i, x):
    law = _linear(kind).laws[i]
    out = law.lookup(np.array([[x]]))
    for k, (lo, hi) in ACTION_LIMITS.items():
        assert lo <= out[k][0] <= hi
    assert law.action(x) == (out["step_angle"][0], out["ankle_torque"][0])


@lru_cache(maxsize=None)
def _linear(kind):
    return LinearLibrary(_lib("planar"), kind)


@settings(max_examples=100, deadline=None)
@given(st.floats(-10.0, 10.0, allow_nan=False), rates)
def test_blended_actions_stay_between_the_neighbours(speed, x):
    lib = _lib("planar")
    b = lib.blend(speed)
    a, c = b.lo.lookup(np.array([[x]])), b.hi.lookup(np.array([[x]]))
    got = b.lookup(np.array([[x]]))
    for k in got:
        assert min(a[k][0], c[k][0]) <= got[k][0] <= max(a[k][0], c[k][0])


@settings(max_examples=20, deadline=None)
@given(st.integers(2, 12), st.integers(2, 6), st.floats(0.1, 10.0), st.integers(0, 2 ** 31))
def test_two_dimensional_policy_library_round_trips(tmp_path_factory, n0, n1, v, seed):
    rng = np.random.default_rng(seed)
    axes = (np.linspace(0, 3, n0), np.sort(rng.choice(np.linspace(-1, 1, 50), n1, replace=False)))
    shape = (n0, n1)
    pol = PolicyTable("torso", v, ("pitch_rate", "torso_angle"), axes,
                      ("step_angle", "ankle_torque", "torso_target"),
                      {"step_angle": rng.uniform(0.01, 0.99, shape), "ankle_torque": rng.uniform(-1, 1, shape),
                       "torso_target": rng.uniform(-0.5, 0.5, shape)},
                      rng.normal(size=shape), {"equilibrium": {"forward_speed": float(v), "top_pitch_rate": 1.0}})
    d = tmp_path_factory.mktemp("lib")
    sha = pol.save(d / policy_filename(v))
    write_index(d, [(pol, sha)])
    back = load_policy(d / policy_filename(v), expected_sha256=sha)
    assert PolicyLibrary.load(d).policies[0].metadata == back.metadata
    assert back.metadata == pol.metadata and back.state_names == pol.state_names
    pts = rng.uniform([-1, -2], [4, 2], size=(20, 2))
    for k in pol.action_names:
        np.testing.assert_array_equal(back.lookup(pts)[k], pol.lookup(pts)[k])
    np.testing.assert_array_equal(back.value, pol.value)


terrains = st.one_of(
    st.just(pert.Terrain.flat()),
    st.builds(pert.Terrain.profile, st.lists(heights, min_size=1, max_size=6), st.sampled_from(["hold", "repeat"])),
    st.builds(pert.Terrain.random, st.floats(0.0, 0.2), st.integers(0, 2 ** 32), st.sampled_from(["steps", "heights"])),
)
pushes = st.builds(lambda J, t, f, which: pert.Push(J, at_time=t) if which else pert.Push(J, at_phase=f),
                   impulses, st.floats(0.0, 1e4), phases, st.booleans())


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2 ** 32), terrains, st.floats(0.0, 1.0), st.integers(0, 2 ** 32),
       st.tuples(scales, scales, scales), st.lists(pushes, max_size=4))
def test_perturbations_round_trip_through_json(seed, terrain, sigma, noise_seed, mm, push_list):
    pz = pert.Perturbations(seed, terrain, pert.TopNoise(sigma, noise_seed), pert.ModelMismatch(*mm), tuple(push_list))
    back = pert.Perturbations.from_dict(json.loads(json.dumps(pz.to_dict())))
    assert back == pz
    for k in (0, 1, 7, 300):
        assert back.terrain.height(k) == pz.terrain.height(k)
        assert back.noise.sample(k) == pz.noise.sample(k)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 0.2), st.integers(0, 2 ** 32), st.integers(1, 600))
def test_random_terrain_respects_its_amplitude(a, seed, n):
    steps = pert.Terrain.random(a, seed, "steps")
    assert np.all(np.abs(steps.height_changes(n)) <= a + 1e-15)
    hts = pert.Terrain.random(a, seed, "heights")
    assert all(abs(hts.height(k)) <= a for k in range(0, n, max(1, n // 20)))
