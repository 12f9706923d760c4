"""DP of the 3D walker with roll: fast table == plain table, symmetry, files, CLI, shipped library."""
import json
import subprocess
import sys

import numpy as np
import pytest

from walker_dp_controller.analysis import roll as ar
from walker_dp_controller.design import design_library, save_library
from walker_dp_controller.problems import roll as rp
from walker_dp_controller.dp.solver import SolverOptions, _masked_cost, q_values, solve
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary

TINY = rp.RollGridSpec(n_pitch_rates=4, roll_step=0.25, roll_rate_step=0.5, step_angle_min=0.4,
                       step_angle_max=0.6, step_angle_step=0.2, step_roll_step=0.25, torque_step=0.5)
SMALL = rp.RollGridSpec(n_pitch_rates=7, roll_step=0.125, roll_rate_step=0.25, step_angle_min=0.3,
                        step_angle_max=0.7, step_angle_step=0.2, step_roll_step=0.25, torque_step=0.5)
SHIPPED = default_policy_dir("roll")
needs_shipped = pytest.mark.skipif(not (SHIPPED / "index.json").is_file(), reason="no shipped roll policies")


@pytest.fixture(scope="module")
def tiny_tables():
    fast = rp.build_roll_table(grid=TINY, dtype=np.float64, workers=1)
    plain = rp.build_roll_table_plain(grid=TINY)
    return fast, plain


@pytest.mark.slow
def test_fast_table_matches_plain_integration(tiny_tables):
    fast, plain = tiny_tables
    assert fast.n_states == 4 * 3 * 3 and fast.n_actions == 2 * 5 * 5
    assert np.array_equal(fast.failed, plain.failed)
    assert np.array_equal(fast.reason == 0, plain.reason == 0)
    assert np.array_equal(fast.left_box, plain.left_box)
    ok = fast.reason == 0                      # physically a step (inside the box or not)
    assert ok.sum() > 0.3 * ok.size and (~fast.failed).sum() > 100
    assert np.max(np.abs(fast.next_state - plain.next_state)[ok]) < 1e-6
    assert np.max(np.abs(fast.step_time - plain.step_time)[ok]) < 1e-6
    # only about half the pairs were integrated (mirror symmetry)
    assert fast.integrated_pairs < 0.6 * fast.n_states * fast.n_actions


@pytest.mark.slow
@pytest.mark.parametrize("v", [1.0, 2.5, 5.0])
def test_fast_path_gives_the_plain_policy(tiny_tables, v):
    fast, plain = tiny_tables
    pr = rp.RollProblem(grid=TINY)
    opts = SolverOptions()
    V1, p1, _ = solve(fast, pr.cost(pr.cost_terms(fast), v), opts)
    V2, p2, _ = solve(plain, pr.cost(pr.cost_terms(plain), v), opts)
    q = q_values(fast, _masked_cost(fast, pr.cost(pr.cost_terms(fast), v)), V1, opts)
    rows = np.arange(fast.n_states)
    differ = np.nonzero(p1 != p2)[0]
    # any difference is an exact tie (e.g. a state where every action falls)
    gap = q[differ, p2[differ]] - q[differ, p1[differ]]
    assert np.all(np.abs(gap) <= 1e-9 * np.maximum(1.0, np.abs(q[differ, p1[differ]])))
    walk = q[rows, p1] < opts.fail_cost
    assert walk.sum() > 10
    np.testing.assert_allclose(V1[walk], V2[walk], rtol=1e-5)


def test_mirror_shortcut_is_exact():
    a = rp.build_roll_table(grid=TINY, dtype=np.float64, workers=1, use_mirror=True)
    b = rp.build_roll_table(grid=TINY, dtype=np.float64, workers=1, use_mirror=False)
    assert np.array_equal(a.failed, b.failed)
    ok = ~a.failed
    assert np.max(np.abs(a.next_state - b.next_state)[ok]) < 1e-12


@pytest.fixture(scope="module")
def small_library():
    table = rp.build_roll_table(grid=SMALL, workers=1)
    return design_library(rp.RollProblem(grid=SMALL), (2.0,), table=table, workers=1)


def test_policy_is_mirror_odd_and_files_round_trip(small_library, tmp_path):
    pols, tm = small_library
    pol = pols[0]
    assert pol.model == "roll" and pol.state_names == ("pitch_rate", "roll", "roll_rate")
    sr = pol.actions["step_roll"]
    walk = pol.value < 1e6
    # the table is mirror symmetric, so the law is odd in (roll, roll rate), except where the
    # state is its own mirror image (roll = rate = 0) and +-step_roll tie exactly
    walk[:, sr.shape[1] // 2, sr.shape[2] // 2] = False
    assert walk.sum() > 100
    np.testing.assert_allclose(sr[walk], -sr[:, ::-1, ::-1][walk], atol=1e-12)
    save_library(pols, tmp_path)
    lib = PolicyLibrary.load(tmp_path)
    back = lib.policies[0]
    x = [0.9, 0.05, -0.1]
    assert back.lookup(x)["step_roll"] == pytest.approx(pol.lookup(x)["step_roll"])
    e = back.equilibrium
    for k in ("top_pitch_rate", "step_angle", "ankle_torque", "step_time", "forward_speed", "step_roll"):
        assert np.isfinite(e[k])
    assert tm["profile"]["phase2_trajectories"] > 0


def test_cli_stepmap_json():
    out = subprocess.run([sys.executable, "-m", "walker_dp_controller.cli", "stepmap", "--model", "roll",
                          "--state", "pitch_rate=0.9", "roll=0.1", "roll_rate=0.2", "--action", "step_angle=0.5",
                          "step_roll=0.15", "ankle_torque=0.3", "--json"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert set(d) == {"next_state", "step_time", "fell", "reason"}
    assert set(d["next_state"]) == {"pitch_rate", "roll", "roll_rate"}
    assert d["reason"] == "ok" and not d["fell"]
    bad = subprocess.run([sys.executable, "-m", "walker_dp_controller.cli", "stepmap", "--model", "roll",
                          "--state", "pitch_rate=0.9", "roll=0.4", "roll_rate=0", "--action", "step_angle=0.5",
                          "step_roll=0", "ankle_torque=0"], capture_output=True, text=True)
    assert bad.returncode != 0 and "roll" in bad.stderr


@needs_shipped
def test_shipped_library_equilibria_and_cli():
    lib = PolicyLibrary.load(SHIPPED)
    assert len(lib.policies) == 15
    out = subprocess.run([sys.executable, "-m", "walker_dp_controller.cli", "equilibria", "--model", "roll",
                          "--json"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)
    for r in rows:
        assert {"v", "top_pitch_rate", "step_angle", "ankle_torque", "step_time", "forward_speed",
                "step_roll"} <= set(r)
    rates = [r["top_pitch_rate"] for r in rows]
    assert np.all(np.diff(rates) > -0.02)          # faster with v, as for the planar walker
    assert all(abs(r["step_roll"]) < 1e-6 for r in rows)


@needs_shipped
def test_shipped_policy_recovers_from_a_roll_perturbation():
    lib = PolicyLibrary.load(SHIPPED)
    pol = ar.fig7_policy(lib)
    w = pol.equilibrium["top_pitch_rate"]
    run = rp.run_roll(pol, w, 0.1, 0.2, n_steps=50)
    assert not run.fell
    assert run.roll.size == 51
    assert np.max(np.abs(run.roll)) <= 0.25
    assert np.all(np.abs(run.roll[-5:]) < 0.02)
    assert abs(run.pitch_rate[-1] - w) < 0.05


@needs_shipped
def test_shipped_library_shows_the_papers_claims():
    from walker_sim.models.roll import RollParams
    lib = PolicyLibrary.load(SHIPPED)
    pol = ar.fig7_policy(lib)
    fit = ar.plane_fit(pol, ar.FIG7_PITCH_RATE)
    assert fit["r2"] > 0.9                          # Fig. 7: nearly linear in roll and roll rate
    assert fit["k_roll"] > 0 and fit["k_rate"] > 0   # the foot goes to the side the hip leans and moves
    # the zero-placement line runs along the no-effort direction, alpha = sqrt(m g l / I), not m g l / I
    a = RollParams().alpha
    assert abs(fit["k_roll"] / fit["k_rate"] - a) < 0.2 * a
    g = ar.gain_vs_pitch_rate(pol, [0.4, 0.6, 1.2, 1.6])
    k = g["k_rate"]
    assert k[0] > k[1] > k[2] and k[2] >= k[3] - 1e-9  # Fig. 8: the gain rises below 1 rad/s


@needs_shipped
def test_cli_claims_without_the_recovery_set():
    out = subprocess.run([sys.executable, "-m", "walker_dp_controller.cli", "claims", "--model", "roll",
                          "--no-recovery"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert "recovery" not in d and d["fig7_plane_fit"]["r2"] > 0.9
    assert d["alpha_sqrt"] == pytest.approx(d["alpha"]["candidates"]["sqrt(m*l*g/I)"]["alpha"])
