"""The leg-mass walker's DP problem, its light-leg limit, the CLI by name and the shipped policies."""
from __future__ import annotations

import json

import numpy as np
import pytest

from walker_sim.models import leg_mass as lm
from walker_dp_controller import cli
from walker_dp_controller.closed_loop import FIG6_SCHEDULE, run_schedule, settle_table
from walker_dp_controller.design import design_library
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary
from walker_dp_controller.problems import get_problem
from walker_dp_controller.problems import leg_mass as lp
from walker_dp_controller.problems.base import PAPER_VELOCITIES
from walker_dp_controller.problems.planar import PAPER_PLANAR_EQUILIBRIA

PAPER = dict(zip(PAPER_VELOCITIES, PAPER_PLANAR_EQUILIBRIA))
# two swing-state points per axis are enough for light legs (the swing state barely matters); the
# pitch-rate and action resolution are what the planar walker needs to land within 0.03 rad/s
LIGHT_GRID = lp.LegMassGridSpec(n_pitch_rates=31, swing_angle_min=0.3, swing_angle_max=0.9, swing_angle_step=0.6,
                                swing_rate_min=0.0, swing_rate_max=1.0, swing_rate_step=1.0,
                                step_angle_min=0.4, step_angle_max=0.65, step_angle_step=0.025, torque_step=0.125)
TINY_GRID = lp.LegMassGridSpec(n_pitch_rates=6, swing_angle_min=0.3, swing_angle_max=0.9, swing_angle_step=0.3,
                               swing_rate_min=0.0, swing_rate_max=1.0, swing_rate_step=1.0,
                               step_angle_min=0.3, step_angle_max=0.7, step_angle_step=0.2, torque_step=0.5)


def _json(capsys, argv):
    assert cli.main(argv) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.slow
def test_light_legs_recover_the_papers_planar_equilibria():
    """leg_mass = 1 g: the equilibria at v = 1, 2.5, 5 within 0.03 rad/s of the paper's Section III table."""
    pols, _ = design_library(lp.LegMassProblem(params=lm.LegMassParams(leg_mass=0.001), grid=LIGHT_GRID),
                             [1.0, 2.5, 5.0])
    for pol in pols:
        e = pol.equilibrium
        assert e["converged"] and e["stable"]
        assert abs(e["top_pitch_rate"] - PAPER[pol.v]) < 0.03, (pol.v, e["top_pitch_rate"])
        assert abs(e["swing_angle"] - e["step_angle"]) < 2e-3      # the servo has tracked by TOP


@pytest.mark.slow
def test_the_table_is_the_step_map_and_the_workers_do_not_change_it():
    p = lm.LegMassParams()
    one, two = (lp.build_leg_mass_table(p, TINY_GRID, workers=w) for w in (1, 2))
    assert np.array_equal(one.reason, two.reason)
    assert np.allclose(one.next_state, two.next_state, equal_nan=True)
    assert np.allclose(one.hip_work, two.hip_work, equal_nan=True)
    s, a = 20, 5
    x, u = one.state_grid.points()[s], one.actions[a]
    r = lm.step_map(*x, *u, p, dtype=np.float32)
    assert one.reason[s, a] == r.reason and one.step_time[s, a] == pytest.approx(float(r.step_time))
    assert one.failed.any() and (~one.failed).sum() > 0.5 * one.failed.size
    with pytest.raises(ValueError, match="action grid"):
        lp.build_leg_mass_table(p, lp.LegMassGridSpec(step_angle_min=0.0))


def test_problem_metadata_and_names():
    prob = get_problem("leg_mass")
    assert prob.state_names == ("pitch_rate", "swing_angle", "swing_rate")
    assert prob.action_names == ("step_angle", "ankle_torque")
    assert prob.weights_dict() == {"torque": 10.0, "swing": 1.0, "velocity": 10.0}   # eq. (3), unchanged
    with pytest.raises(ValueError):
        lp.problem("planar")


def test_walker_dp_stepmap_by_name(capsys):
    out = _json(capsys, ["stepmap", "--model", "leg_mass", "--state", "pitch_rate=1.0", "swing_angle=0.5",
                         "swing_rate=0.0", "--action", "step_angle=0.5", "ankle_torque=0.3", "--json"])
    assert set(out) == {"next_state", "step_time", "fell", "reason"}
    assert set(out["next_state"]) == {"pitch_rate", "swing_angle", "swing_rate"}
    r = lm.step_map(1.0, 0.5, 0.0, 0.5, 0.3)
    assert out["next_state"]["pitch_rate"] == pytest.approx(float(r.next_pitch_rate))
    assert out["step_time"] == pytest.approx(float(r.step_time)) and out["reason"] == "ok"
    assert cli.main(["stepmap", "--model", "leg_mass", "--state", "pitch_rate=1.0", "swing_angle=2.0",
                     "swing_rate=0.0", "--action", "step_angle=0.5", "ankle_torque=0.3"]) == 2
    capsys.readouterr()


def test_shipped_policies_load_and_walk_the_fig6_schedule(capsys):
    lib = PolicyLibrary.load(default_policy_dir("leg_mass"))
    assert sorted(p.v for p in lib.policies) == list(PAPER_VELOCITIES)
    assert all(p.model == "leg_mass" and p.metadata["params"]["leg_mass"] == 0.1 for p in lib.policies)
    rows = _json(capsys, ["equilibria", "--model", "leg_mass", "--json"])
    assert [r["v"] for r in rows] == list(PAPER_VELOCITIES)
    assert all(r["stable"] and r["hip_work_per_m"] > 0.0 and 0.0 < r["top_pitch_rate"] < 3.0 for r in rows)
    speeds = [r["forward_speed"] for r in rows]
    assert speeds[-1] > speeds[0] + 0.5
    assert cli.main(["equilibria", "--model", "leg_mass"]) == 0
    assert "hip J/m" in capsys.readouterr().out
    run = run_schedule(lib, FIG6_SCHEDULE)
    assert not run.fell
    settle = settle_table(run)
    assert all(r["steps_to_settle"] is not None for r in settle)
