"""``walker_dp solve --refine AXIS=K``: every walker's grid spec refines each axis of its step-map contract."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from walker_sim import walkers
from walker_dp_controller.problems import get_problem
from walker_dp_controller.problems.base import refine_grid
from walker_dp_controller.problems.roll import COARSE_GRID, RollProblem

EXE = Path(sys.executable).with_name("walker_dp")


def run(*args):
    return subprocess.run([str(EXE), *args], capture_output=True, text=True, timeout=120)


def _axes(problem):
    """Every state and action axis of a problem's grid, by name."""
    sg = problem.grid.state_grid(problem.params)
    acts = problem.grid.action_axes(problem.params, *((problem.vertical,) if hasattr(problem, "vertical") else ()))
    return dict(zip(problem.state_names + problem.action_names, list(sg.axes) + list(acts)))


@pytest.mark.parametrize("name", walkers.names())
def test_the_grid_names_the_step_map_contract(name):
    w, pr = walkers.get(name), get_problem(name)
    assert tuple(pr.grid.axis_fields) == w.state_names + w.action_names
    held = {"torso-vertical": {"torso_target"}}.get(name, set())
    assert set(pr.refinable_axes()) == set(w.state_names + w.action_names) - held


@pytest.mark.parametrize("name", walkers.names())
def test_each_axis_refined_k_times_keeps_its_nodes(name):
    pr = get_problem(name)
    before = _axes(pr)
    for axis in pr.refinable_axes():
        for k in (2, 3):
            after = _axes(pr.refined([(axis, k)]))
            for other, a in before.items():
                b = after[other]
                if other != axis:
                    np.testing.assert_array_equal(a, b)
                    continue
                # k times the spacing, every old node still a node, the range at most one old cell wider
                np.testing.assert_allclose(np.diff(b), np.diff(a).min() / k, atol=1e-9)
                assert np.all(np.min(np.abs(b[None, :] - a[:, None]), axis=1) < 1e-9), (axis, k)
                h = np.diff(a).min()
                assert a[0] - h < b[0] <= a[0] and a[-1] <= b[-1] < a[-1] + h


def test_refinements_compose_and_one_is_the_identity():
    pr = RollProblem(grid=COARSE_GRID)
    assert pr.refined([("roll", 1)]).grid == COARSE_GRID
    twice = pr.refined([("step_roll", 2), ("step_roll", 2)]).grid
    assert twice == pr.refined([("step_roll", 4)]).grid
    assert twice.step_roll_step == pytest.approx(COARSE_GRID.step_roll_step / 4)


def test_bad_refinements_are_refused_naming_the_axes():
    pr = get_problem("torso-vertical")
    with pytest.raises(ValueError, match="refinable axes: pitch_rate, torso_angle, step_angle, ankle_torque$"):
        pr.refined([("torso_target", 2)])
    with pytest.raises(ValueError, match=">= 1"):
        refine_grid(pr.grid, "pitch_rate", 0)


@pytest.mark.parametrize("args, message", [
    (("--model", "roll", "--refine", "pitch=2"), "unknown axis 'pitch' for roll; refinable axes: pitch_rate, roll, "
                                                 "roll_rate, step_angle, step_roll, ankle_torque"),
    (("--model", "torso", "--refine", "step_angle=0"), "integer K >= 1"),
    (("--model", "planar", "--refine", "step_angle"), "AXIS=K"),
    (("--model", "leg_mass", "--refine", "swing_rate=1.5"), "swing_angle, swing_rate"),
])
def test_cli_refuses_bad_refine_with_the_valid_names(tmp_path, args, message):
    p = run("solve", *args, "--out", str(tmp_path / "x"), "--quiet")
    assert p.returncode == 2
    assert message in p.stderr
    assert not (tmp_path / "x").exists()


def test_cli_solve_with_refine_writes_the_finer_library(tmp_path):
    out = tmp_path / "pol"
    p = run("solve", "--model", "planar", "--velocities", "1", "--states", "11", "--step-angle-step", "0.1",
            "--torque-step", "0.5", "--refine", "pitch_rate=3", "--refine", "step_angle=2", "--out", str(out),
            "--quiet")
    assert p.returncode == 0, p.stderr
    index = json.loads((out / "index.json").read_text())
    meta = index["policies"][0]["metadata"]
    assert np.load(out / index["policies"][0]["file"])["axis_pitch_rate"].size == 31
    assert meta["grid"]["n_states"] == 31 and meta["grid"]["step_angle_step"] == pytest.approx(0.05)
    assert meta["grid"]["torque_step"] == 0.5
