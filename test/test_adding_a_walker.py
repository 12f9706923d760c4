"""docs/architecture.md, "Adding a walker": a model file, a problem file and a registry line.

A walker ``toy`` is registered at run time with its own model module and
problem module (written into a temporary folder, so no package file knows
its name); the generic tools then work on it by its name alone: the 1 ms
simulator, ``walker_dp stepmap``, ``solve`` and ``equilibria``, and the
policy folder.  The toy walker is the planar walker's physics under another
name, so its numbers must equal the planar walker's.
"""
from __future__ import annotations

import json
import sys
import textwrap

import pytest

from walker_sim import walkers
from walker_sim.simulator import simulator_class, simulator_for
from walker_dp_controller import cli
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.problems import get_problem

MODEL = '''
    """The toy walker: the planar walker's dynamics and step map under its own name."""
    from walker_sim.models.planar import *  # noqa: F401,F403
    from walker_sim.models import planar as _planar


    class ToyHooks(_planar.HOOKS):
        title = "the toy walker"


    HOOKS = ToyHooks
'''
PROBLEM = '''
    """The toy walker's DP problem: the planar problem module's hooks, its own name."""
    from walker_dp_controller.problems.planar import *  # noqa: F401,F403
    from walker_dp_controller.problems import planar as _planar


    def problem(name="toy", **kwargs):
        return _planar.PlanarProblem(model=name, **kwargs)
'''


@pytest.fixture
def toy(tmp_path, monkeypatch):
    (tmp_path / "toy_model.py").write_text(textwrap.dedent(MODEL))
    (tmp_path / "toy_problem.py").write_text(textwrap.dedent(PROBLEM))
    monkeypatch.syspath_prepend(str(tmp_path))
    planar = walkers.get("planar")
    # the registry line a contributor adds
    monkeypatch.setitem(walkers.WALKERS, "toy", walkers.Walker(
        "toy", "toy", "toy_model", "toy_problem", planar.state_names, planar.action_names, "toy",
        "the planar walker under another name (test)"))
    yield tmp_path
    for name in ("toy_model", "toy_problem"):
        sys.modules.pop(name, None)


def _json(capsys, argv):
    assert cli.main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_the_registry_lists_the_new_walker(toy):
    assert "toy" in walkers.names() and "toy" in walkers.bodies()
    assert default_policy_dir("toy").name == "toy"
    assert get_problem("toy").model == "toy"


def test_the_one_simulator_core_runs_it_from_its_hooks(toy):
    cls = simulator_class("toy")
    assert cls.hooks_class.title == "the toy walker"
    toy_sim, planar_sim = simulator_for("toy", initial_pitch_rate=1.0), simulator_for(
        "planar", initial_pitch_rate=1.0)
    for sim in (toy_sim, planar_sim):
        sim.set_action(0.5, 0.2)
        ev = sim.run_to_top()
        assert ev is not None and ev.kind == "top"
    assert toy_sim.omega == planar_sim.omega and toy_sim.time == planar_sim.time


def test_walker_dp_stepmap_solve_and_equilibria_dispatch_by_name(toy, capsys):
    step = ["stepmap", "--state", "pitch_rate=1.0", "--action", "step_angle=0.5", "ankle_torque=0.2",
            "--json"]
    assert _json(capsys, step[:1] + ["--model", "toy"] + step[1:]) == \
        _json(capsys, step[:1] + ["--model", "planar"] + step[1:])
    out = toy / "policies_toy"
    grid = ["--states", "31", "--step-angle-step", "0.05", "--torque-step", "0.25", "--velocities", "1,2",
            "--quiet"]
    assert cli.main(["solve", "--model", "toy", "--out", str(out), *grid]) == 0
    assert "2 toy policies" in capsys.readouterr().out
    assert sorted(p.name for p in out.glob("*.npz")) and (out / "index.json").is_file()
    rows = _json(capsys, ["equilibria", "--model", "toy", "--policies", str(out), "--json"])
    assert [r["v"] for r in rows] == [1.0, 2.0]
    assert all(0.0 < r["top_pitch_rate"] < 3.0 and r["forward_speed"] > 0.0 for r in rows)
    # the same grid solved for the planar walker gives the same equilibria
    ref = toy / "policies_planar"
    assert cli.main(["solve", "--model", "planar", "--out", str(ref), *grid]) == 0
    capsys.readouterr()
    assert _json(capsys, ["equilibria", "--model", "planar", "--policies", str(ref), "--json"]) == rows
