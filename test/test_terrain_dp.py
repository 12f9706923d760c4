"""The terrain-aware DP: a stochastic transition over the next foothold's height (the paper's future work).

Small grids only: the stochastic table with K = 1 and the sample 0 is the deterministic table
bit for bit; with K samples its Bellman update is the mean over the K one-sample tables; the
step time on terrain is the 1 ms simulator's; the CLI writes the design into the metadata and
refuses bad values; the shipped planar_terrain set carries its design and is loadable.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from walker_dp_controller.design import design_library
from walker_dp_controller.dp.solver import (SolverOptions, _masked_cost, build_table, evaluate_policy,
                                            midpoint_uniform, q_values, solve)
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary
from walker_dp_controller.problems.base import TerrainDesign
from walker_dp_controller.problems.planar import PlanarGridSpec, PlanarProblem
from walker_sim import perturbations as pert
from walker_sim.simulator import Simulator

SMALL = PlanarGridSpec(n_states=41, step_angle_step=0.05, torque_step=0.25)
OPTS = SolverOptions()


@pytest.fixture(scope="module")
def flat():
    pr = PlanarProblem(grid=SMALL)
    return pr, pr.build_table()


@pytest.fixture(scope="module")
def shipped():
    flat = PolicyLibrary.load(default_policy_dir("planar"))
    return flat, PolicyLibrary.load(default_policy_dir("planar").parent / "planar_terrain")


def test_one_sample_at_zero_is_the_deterministic_table_bit_for_bit(flat):
    pr, det = flat
    one = PlanarProblem(grid=SMALL, terrain=TerrainDesign(0.0, 1))
    sto = one.build_table()
    assert sto.stochastic and not det.stochastic and sto.index.shape == det.index.shape
    assert np.array_equal(sto.index, det.index) and np.array_equal(sto.weight, det.weight)
    assert np.array_equal(sto.failed, det.failed)
    assert np.array_equal(sto.next_state[:, :, 0], det.next_state, equal_nan=True)
    assert np.array_equal(sto.step_time[..., 0], det.step_time, equal_nan=True)
    for v in (0.5, 2.0, 8.0):
        Vd, pd, _ = solve(det, pr.cost(pr.cost_terms(det), v), OPTS)
        Vs, ps, _ = solve(sto, one.cost(one.cost_terms(sto), v), OPTS)
        assert np.array_equal(Vd, Vs) and np.array_equal(pd, ps)


def test_the_bellman_update_is_the_mean_over_the_one_sample_tables(flat):
    pr, _ = flat
    design = TerrainDesign(0.03, 4)
    dh, q = design.disturbances()
    assert np.allclose(dh, [-0.0225, -0.0075, 0.0075, 0.0225]) and np.allclose(q, 0.25)
    sto_pr = PlanarProblem(grid=SMALL, terrain=design)
    sto = sto_pr.build_table()
    assert sto.index.shape[-1] == 4 * 2                   # K * 2**ndim stencil entries
    singles = [build_table(sto_pr.terrain_step, sto.state_grid, sto.action_names, sto.action_axes,
                           disturbances=([d], [1.0])) for d in dh]
    # some (state, action) pairs fall on some samples only: the fall probability is fractional there
    assert np.any((sto.fail_prob > 0) & (sto.fail_prob < 1))
    assert np.allclose(sto.fail_prob, np.mean([s.failed for s in singles], axis=0))
    V = np.random.default_rng(3).uniform(0, 50, sto.n_states)
    v = 1.5
    q_sto = q_values(sto, _masked_cost(sto, sto_pr.cost(sto_pr.cost_terms(sto), v), OPTS.fail_cost), V, OPTS)
    q_each = [q_values(s, _masked_cost(s, sto_pr.cost(sto_pr.cost_terms(s), v), OPTS.fail_cost), V, OPTS)
              for s in singles]
    assert np.allclose(q_sto, np.mean(q_each, axis=0), rtol=1e-12, atol=1e-6)
    # a policy's evaluation is one sparse solve and satisfies its Bellman equation
    c = _masked_cost(sto, sto_pr.cost(sto_pr.cost_terms(sto), v), OPTS.fail_cost)
    Vs, pi, _ = solve(sto, sto_pr.cost(sto_pr.cost_terms(sto), v), OPTS)
    rows = np.arange(sto.n_states)
    assert np.allclose(evaluate_policy(sto, c, pi, OPTS), q_values(sto, c, Vs, OPTS)[rows, pi], rtol=1e-9)


def test_value_and_policy_iteration_agree_on_a_stochastic_table():
    pr = PlanarProblem(grid=SMALL, terrain=TerrainDesign(0.02, 3))
    table = pr.build_table()
    cost = pr.cost(pr.cost_terms(table), 2.0)
    Vp, pp, _ = solve(table, cost, SolverOptions())
    Vv, pv, _ = solve(table, cost, SolverOptions(method="value_iteration", tol=1e-10))
    assert np.array_equal(pp, pv) and np.allclose(Vp, Vv, rtol=1e-7)


def test_rough_ground_makes_the_policy_keep_more_energy_in_reserve(flat):
    """At a slow speed a step up the TOP energy cannot climb is a fall: the terrain design walks faster."""
    pr, det = flat
    sto_pr = PlanarProblem(grid=SMALL, terrain=TerrainDesign(0.02, 5))
    sto = sto_pr.build_table()
    v = 0.75
    _, pd, _ = solve(det, pr.cost(pr.cost_terms(det), v), OPTS)
    _, ps, _ = solve(sto, sto_pr.cost(sto_pr.cost_terms(sto), v), OPTS)
    rows = np.arange(sto.n_states)
    assert np.all(sto.fail_prob[rows, ps][5:] <= sto.fail_prob[rows, pd][5:])
    assert np.mean(sto.fail_prob[rows, ps]) < np.mean(sto.fail_prob[rows, pd])


def test_step_time_on_terrain_is_the_simulators():
    for dh, phi, tau, w0 in ((0.02, 0.5, 0.3, 1.0), (-0.03, 0.6, -0.2, 1.2), (0.0, 0.4, 0.1, 0.0)):
        sim = Simulator(pert.PlanarParams(), w0, terrain=pert.Terrain.profile([dh]))
        sim.set_action(phi, tau)
        ev = sim.run_to_top()
        r = pert.perturbed_step_map(w0, phi, tau, height_change=dh, with_time=True)
        assert ev.kind == "top"
        assert float(r.step_time) == pytest.approx(ev.time, abs=2e-3)   # the 1 ms tick
        assert float(r.next_pitch_rate) == pytest.approx(ev.pitch_rate, abs=1e-6)
    assert math.isnan(float(pert.perturbed_step_map(1.0, 0.5, 0.0, push=0.1, with_time=True).step_time))
    assert pert.perturbed_step_map(1.0, 0.5, 0.0).step_time is None


def test_bad_designs_are_refused():
    for a, k in ((-0.01, 3), (math.nan, 3), (math.inf, 3), (0.01, 0), (0.01, 1.5)):
        with pytest.raises(ValueError):
            TerrainDesign(a, k)
    with pytest.raises(ValueError, match="disturbances"):
        build_table(lambda x, u, d: None, SMALL.state_grid(pert.PlanarParams()), ("a", "b"),
                    SMALL.action_axes(pert.PlanarParams()), disturbances=([0.0, 1.0], [0.5, 0.6]))
    s, w = midpoint_uniform(0.01, 3)
    assert np.allclose(s, [-2 / 300, 0.0, 2 / 300]) and np.isclose(w.sum(), 1.0)


def test_design_metadata_records_the_terrain(tmp_path):
    pr = PlanarProblem(grid=SMALL, terrain=TerrainDesign(0.01, 3))
    pols, _ = design_library(pr, [1.5], tmp_path)
    lib = PolicyLibrary.load(tmp_path)
    assert lib.policies[0].metadata["terrain_design"] == {
        "amplitude": 0.01, "samples": 3, "distribution": "uniform", "mode": "steps", "quadrature": "midpoint"}
    flat_pols, _ = design_library(PlanarProblem(grid=SMALL), [1.5])
    assert "terrain_design" not in flat_pols[0].metadata


def walker_dp(*args):
    return subprocess.run([sys.executable, "-m", "walker_dp_controller.cli", *args],
                          capture_output=True, text=True, timeout=120)


GRID = ("--states", "21", "--step-angle-step", "0.1", "--torque-step", "0.5")


def test_cli_solve_with_terrain_writes_the_design(tmp_path):
    r = walker_dp("solve", "--terrain-amplitude", "0.015", "--terrain-samples", "3", *GRID,
                  "--velocities", "1.5,3", "--out", str(tmp_path), "--quiet")
    assert r.returncode == 0, r.stderr
    index = json.loads((tmp_path / "index.json").read_text())
    assert [p["metadata"]["terrain_design"]["amplitude"] for p in index["policies"]] == [0.015, 0.015]
    assert {p["metadata"]["terrain_design"]["samples"] for p in index["policies"]} == {3}


@pytest.mark.parametrize("args, message", [
    (("--terrain-amplitude", "-0.01"), "finite height >= 0 m"),
    (("--terrain-amplitude", "nan"), "finite height >= 0 m"),
    (("--terrain-amplitude", "0.01", "--terrain-samples", "0"), "integer >= 1"),
    (("--terrain-samples", "3"), "goes with --terrain-amplitude"),
    (("--model", "torso", "--terrain-amplitude", "0.01"), "planar only"),
])
def test_cli_refuses_bad_terrain_values(tmp_path, args, message):
    r = walker_dp("solve", *args, *GRID, "--out", str(tmp_path / "out"), "--quiet")
    assert r.returncode != 0 and message in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


def test_shipped_terrain_set_carries_its_design():
    lib = PolicyLibrary.load(default_policy_dir("planar").parent / "planar_terrain")
    assert len(lib.policies) == 15 and {p.model for p in lib.policies} == {"planar"}
    designs = {json.dumps(p.metadata["terrain_design"], sort_keys=True) for p in lib.policies}
    assert len(designs) == 1
    d = lib.policies[0].metadata["terrain_design"]
    assert 0.015 <= d["amplitude"] <= 0.03 and d["samples"] >= 5
    # equilibria: fixed points, or (as the flat set's v = 1.5) a tiny 2-cycle of the discretised law
    assert all(p.equilibrium["stable"] or p.equilibrium["limit_cycle_amplitude"] < 0.015 for p in lib.policies)


def test_terrain_set_walks_every_library_speed_and_settles_fig6_on_flat_ground(shipped):
    from walker_dp_controller.analysis import terrain_design as td
    from walker_dp_controller.closed_loop import run_schedule, settle_table
    flat, terrain = shipped
    for pol in terrain.policies:
        assert td.steps_before_fall(pol, 0.0, 0, steps=40) == 40, pol.v
    rows = {name: settle_table(run_schedule(lib)) for name, lib in (("flat", flat), ("terrain", terrain))}
    assert not run_schedule(terrain).fell
    for f, t in zip(rows["flat"], rows["terrain"]):
        assert t["steps_to_settle"] is not None and t["steps_to_settle"] <= f["steps_to_settle"] + 2, (f, t)


# --- the analysis: flat vs terrain-aware, and the side-by-side robustness report ----------------

def test_terrain_design_keeps_more_energy_at_slow_speeds(shipped):
    from walker_dp_controller.analysis import terrain_design as td
    flat, terrain = shipped
    rows = td.strategy_rows(flat, terrain)
    f, t = rows[0]                                        # v = 0.5
    assert t["x_star"] > f["x_star"] + 0.2 and t["up_step"] > 4 * f["up_step"]
    assert t["energy_climb"] == pytest.approx(t["x_star"] ** 2 / (2 * 9.81))
    # the up-step limit is a real limit of the exact step map
    phi, tau = t["step_angle"], t["ankle_torque"]
    assert not pert.perturbed_step_map(t["x_star"], phi, tau, height_change=t["up_step"] - 1e-4).fell
    assert pert.perturbed_step_map(t["x_star"], phi, tau, height_change=t["up_step"] + 1e-4).fell
    # the fast designs hardly change (within 0.02 m/s)
    assert all(abs(f["speed"] - t["speed"]) < 0.02 for f, t in rows[5:])


def test_terrain_design_walks_further_offline(shipped):
    from walker_dp_controller.analysis import terrain_design as td
    flat, terrain = shipped
    walks = td.walk_table({"flat": flat, "terrain": terrain}, 0.855, amplitudes=(0.028,), seeds=(1,), steps=40)
    assert walks["flat"][0.028] == [18] and walks["terrain"][0.028] == [40]


def test_cli_terrain_design_refuses_a_flat_second_set():
    r = walker_dp("terrain-design", "--compare-policies", str(default_policy_dir("planar")), "--out", "x.md")
    assert r.returncode != 0 and "same set" in r.stderr
    r = walker_dp("terrain-design", "--speed", "-1", "--out", "x.md")
    assert r.returncode != 0 and "--speed" in r.stderr


@pytest.mark.slow
def test_robustness_reports_two_sets_side_by_side(tmp_path):
    flat_dir, terrain_dir = tmp_path / "flat", tmp_path / "rough"
    design_library(PlanarProblem(grid=SMALL), [3.0], flat_dir)
    design_library(PlanarProblem(grid=SMALL, terrain=TerrainDesign(0.02, 3)), [3.0], terrain_dir)
    out = tmp_path / "rep" / "r.md"
    r = walker_dp("robustness", "--model", "planar", "--controllers", "dp", "--policies", str(flat_dir),
                  "--compare-policies", str(terrain_dir), "--quick", "--quiet", "--out", str(out))
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    assert "`dp@flat`" in text and "`dp@rough`" in text and "of the set `rough`" in text and "side by side" in text
    assert "| dp@flat (mm; fails by) | dp@rough (mm; fails by) |" in text
    assert (tmp_path / "rep" / "figures" / "robustness_rough_terrain.png").exists()
    assert "figures/robustness_rough_terrain.png" in text
    r = walker_dp("robustness", "--model", "planar", "--policies", str(flat_dir), "--compare-policies",
                  str(flat_dir), "--quick", "--out", str(out))
    assert r.returncode != 0 and "same set" in r.stderr
