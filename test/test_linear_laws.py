"""Gain-scheduled linear laws and LQR on the linearised return map (paper Section VI)."""
import numpy as np
import pytest

from walker_dp_controller.closed_loop import run_schedule, settle_table
from walker_dp_controller.analysis.compare import _iterate, laws_for
from walker_dp_controller.linear_laws import LinearLibrary, fit_gain_scheduled, lqr_law
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary
from walker_sim.models import planar


@pytest.fixture(scope="module")
def lib():
    return PolicyLibrary.load(default_policy_dir("planar"))


@pytest.mark.parametrize("make", [fit_gain_scheduled, lqr_law])
def test_linear_laws_keep_the_dp_equilibrium_and_are_locally_stable(lib, make):
    for p in lib.policies:
        law = make(p)
        x = p.equilibrium["top_pitch_rate"]
        assert law.action(x) == pytest.approx((p.equilibrium["step_angle"], p.equilibrium["ankle_torque"]))
        h = 1e-3
        f = [float(planar.step_map(xx, *law.action(xx)).next_pitch_rate) for xx in (x - h, x + h)]
        slope = (f[1] - f[0]) / (2 * h)
        assert abs(slope) < 1.0, (p.v, slope)
        xs, fell = _iterate(law, x + 0.05, 80)
        assert not fell and abs(xs[-1] - x) < 0.03


def test_gain_scheduled_laws_walk_the_fig6_schedule(lib):
    run = run_schedule(laws_for(lib, "gain_scheduled"))
    assert not run.fell
    assert all(r["steps_to_settle"] is not None and r["steps_to_settle"] <= 15 for r in settle_table(run))


def test_saturation_limits_are_respected(lib):
    law = LinearLibrary(lib, "lqr").by_v(10.0)
    for x in np.linspace(0, 3, 31):
        phi, tau = law.action(x)
        assert 0 < phi < 1 and -1 <= tau <= 1


def test_unknown_law_is_refused(lib):
    with pytest.raises(ValueError, match="unknown linear law"):
        LinearLibrary(lib, "pid")


@pytest.fixture(scope="module")
def libs():
    return {m: PolicyLibrary.load(default_policy_dir(m)) for m in ("torso", "torso-vertical", "roll", "leg_mass")}


@pytest.mark.slow
@pytest.mark.parametrize("model", ["torso", "torso-vertical", "roll", "leg_mass"])
def test_linear_laws_of_every_walker_keep_the_equilibrium_and_are_stable(libs, model):
    """K is actions x states; the law acts like the table at the equilibrium; the closed loop of the
    walker's own step map is contracting there and returns from a perturbed TOP state.  Both law
    kinds at v = 1 and 5 go through the step map together (one batch per step)."""
    from walker_dp_controller.analysis.compare import rollout
    from walker_dp_controller.problems import get_problem
    prob = get_problem(model)
    cases = [(make, libs[model].by_v(v)) for make in (fit_gain_scheduled, lqr_law) for v in (1.0, 5.0)]
    laws, stars, pts, acts = [], [], [], []
    h = 1e-4
    for make, pol in cases:
        law = make(pol, problem=prob)
        x, u = prob.fixed_point(pol.equilibrium)
        assert law.K.shape == (len(prob.action_names), len(prob.state_names))
        assert law.action(*x) == pytest.approx(pol.action(*x), abs=1e-6)
        assert law.action(*x) == pytest.approx(tuple(u), abs=1e-6)
        if model == "torso-vertical":     # the held torso target
            assert np.all(law.K[2] == 0.0) and law.action(*(x + 0.1))[2] == 0.0
        n = len(x)
        p = [x + h * e for e in np.eye(n)] + [x - h * e for e in np.eye(n)]
        pts += p
        acts += [law.action(*q) for q in p]
        laws.append(law)
        stars.append(x)
    nxt, _, fell = prob.return_step(np.array(pts), np.array(acts))
    assert not fell.any()
    for k, (make, pol) in enumerate(cases):
        blk = nxt[2 * n * k: 2 * n * (k + 1)]
        J = ((blk[:n] - blk[n:]) / (2 * h)).T
        assert np.max(np.abs(np.linalg.eigvals(J))) < 1.0, (make.__name__, pol.v, J)
    starts = [x + np.r_[0.05, np.full(n - 1, 0.02)] for x in stars]
    traj, fell = rollout(prob, laws, starts, 12)
    assert not fell.any()
    for k, (make, pol) in enumerate(cases):
        assert abs(traj[-1, k, 0] - stars[k][0]) < 0.03, (make.__name__, pol.v, traj[-5:, k, 0])


def test_roll_laws_place_the_foot_towards_the_fall(libs):
    """The walker with roll: a roll (rate) to the right puts the swing foot to the right (dK > 0)."""
    for make in (fit_gain_scheduled, lqr_law):
        law = make(libs["roll"].by_v(2.5))
        assert law.K[1, 1] > 0 and law.K[1, 2] > 0
        assert np.all(np.abs(law.K[[0, 2], 1:]) < 1e-6)      # no pitch response to roll (mirror symmetry)


@pytest.mark.slow
@pytest.mark.parametrize("model", ["torso", "roll", "leg_mass"])
def test_compare_covers_every_walker_and_controller_type(libs, model):
    """walker_dp compare's scenarios on a two-policy library of the walker (coarse basin, short runs)."""
    from walker_dp_controller.analysis.compare import compare, format_comparison
    sub = PolicyLibrary([libs[model].by_v(1.0), libs[model].by_v(2.5)])
    out = compare(sub, schedule=(2.5, 1.0), hold=6.0, basin_grid=np.array([0.6, 1.0, 2.0]), basin_steps=10,
                  sse_steps=10)
    assert list(out) == ["dp", "gain_scheduled", "lqr"]
    dp = out["dp"]      # the tables walk the schedule from standing; a linear law may fall (reported)
    assert not dp["fell"] and all(s is not None for s in dp["settle"]) and np.isfinite(dp["cost"]), dp
    for kind, r in out.items():
        assert r["fell"] == (not np.isfinite(r["cost"])) and len(r["settle"]) == 2
        assert r["steady_state_error_max"] < 0.03, (kind, r)
        assert 0 < r["basin_fraction_min"] <= r["basin_fraction_mean"] <= 1
    assert format_comparison(out).count("\n") == 4
