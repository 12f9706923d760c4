"""The walker_dp command line: JSON contracts and clear errors (run as real subprocesses)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXE = Path(sys.executable).with_name("walker_dp")


def run(*args, check=True):
    p = subprocess.run([str(EXE), *args], capture_output=True, text=True, timeout=120)
    if check:
        assert p.returncode == 0, p.stderr
    return p


def test_equilibria_json_keys_and_units():
    rows = json.loads(run("equilibria", "--model", "planar", "--json").stdout)
    assert len(rows) == 15
    for r in rows:
        assert set(r) == {"v", "top_pitch_rate", "step_angle", "ankle_torque", "step_time", "forward_speed"}
        assert 0 < r["top_pitch_rate"] < 3 and 0 < r["step_angle"] < 1 and abs(r["ankle_torque"]) <= 1
        assert r["forward_speed"] == pytest.approx(2 * __import__("math").sin(r["step_angle"] / 2) / r["step_time"])


def test_stepmap_json():
    out = json.loads(run("stepmap", "--model", "planar", "--state", "pitch_rate=1.0",
                         "--action", "step_angle=0.5", "ankle_torque=0.5", "--json").stdout)
    assert set(out) == {"next_state", "step_time", "fell", "reason"}
    assert out["fell"] is False and out["reason"] == "ok"
    assert 0.9 < out["next_state"]["pitch_rate"] < 1.2 and 0.3 < out["step_time"] < 0.6
    fell = json.loads(run("stepmap", "--state", "pitch_rate=0", "--action", "step_angle=0.5",
                          "ankle_torque=-0.5", "--json").stdout)
    assert fell["fell"] is True and fell["reason"] == "fell_back" and fell["next_state"]["pitch_rate"] is None


@pytest.mark.parametrize("args, message", [
    (("stepmap", "--state", "pitch=1", "--action", "step_angle=0.5", "ankle_torque=0"), "unknown state"),
    (("stepmap", "--state", "pitch_rate=nan", "--action", "step_angle=0.5", "ankle_torque=0"), "finite"),
    (("stepmap", "--state", "pitch_rate=1", "--action", "step_angle=0.5"), "missing action"),
    (("equilibria", "--model", "biped9000"), "not available"),
    (("simulate", "--schedule", "2.5,42"), "no policy with v = 42"),
    (("stepmap", "--state", "pitch_rate=1", "--action", "step_angle=0.5", "ankle_torque=0", "--param", "legs=3"),
     "unknown --param 'legs' for --model planar; its parameters: mass, leg_length"),
    (("stepmap", "--state", "pitch_rate=1", "--action", "step_angle=0.5", "ankle_torque=0", "--param", "mass"),
     "NAME=VALUE"),
    (("equilibria", "--param", "mass=inf"), "--param mass must be a finite float"),
])
def test_bad_input_exits_non_zero_with_a_message(args, message):
    p = run(*args, check=False)
    assert p.returncode == 2
    assert message in p.stderr


def test_corrupt_policy_directory_exits_non_zero_naming_the_file(tmp_path):
    from walker_dp_controller.paths import default_policy_dir
    import shutil
    d = tmp_path / "planar"
    shutil.copytree(default_policy_dir("planar"), d)
    f = d / "v02.50.npz"
    f.write_bytes(f.read_bytes()[:100])
    p = run("equilibria", "--policies", str(d), check=False)
    assert p.returncode == 1
    assert "v02.50.npz" in p.stderr and "re-run `walker_dp solve`" in p.stderr


@pytest.mark.slow
def test_param_sets_any_field_of_the_walkers_parameters(tmp_path):
    """--param NAME=VALUE on stepmap, solve and equilibria: light legs give the paper's planar step, a
    longer leg changes the step, a library solved with a parameter keeps it, equilibria recompute."""
    state, action = ("--state", "pitch_rate=1.2"), ("--action", "step_angle=0.4", "ankle_torque=0.1")
    flat = json.loads(run("stepmap", *state, *action, "--json").stdout)
    light = json.loads(run("stepmap", "--model", "leg_mass", "--state", "pitch_rate=1.2", "swing_angle=0",
                           "swing_rate=0", *action, "--param", "leg_mass=0.001", "--json").stdout)
    assert light["next_state"]["pitch_rate"] == pytest.approx(flat["next_state"]["pitch_rate"], abs=1e-3)
    assert light["step_time"] == pytest.approx(flat["step_time"], abs=1e-3)
    mars = json.loads(run("stepmap", *state, *action, "--param", "gravity=3.71", "--json").stdout)
    assert mars["next_state"]["pitch_rate"] > flat["next_state"]["pitch_rate"] + 0.01   # less lost to gravity
    out = tmp_path / "pol"
    run("solve", "--velocities", "1", "--states", "61", "--step-angle-step", "0.05", "--torque-step", "0.1",
        "--param", "leg_length=1.5", "--out", str(out), "--quiet")
    from walker_dp_controller.policy import PolicyLibrary
    assert PolicyLibrary.load(out).policies[0].metadata["params"]["leg_length"] == 1.5
    [stored] = json.loads(run("equilibria", "--policies", str(out), "--json").stdout)
    [again] = json.loads(run("equilibria", "--policies", str(out), "--param", "leg_length=1.5", "--json").stdout)
    [short] = json.loads(run("equilibria", "--policies", str(out), "--param", "leg_length=1.0", "--json").stdout)
    assert again["top_pitch_rate"] == pytest.approx(stored["top_pitch_rate"], abs=1e-9)
    assert abs(short["top_pitch_rate"] - stored["top_pitch_rate"]) > 0.01


def test_solve_writes_a_loadable_library(tmp_path):
    out = tmp_path / "pol"
    run("solve", "--model", "planar", "--velocities", "1,2.5", "--states", "61",
        "--step-angle-step", "0.05", "--torque-step", "0.1", "--out", str(out), "--quiet")
    rows = json.loads(run("equilibria", "--policies", str(out), "--json").stdout)
    assert [r["v"] for r in rows] == [1.0, 2.5]


def test_simulate_prints_the_settle_table():
    p = run("simulate", "--model", "planar", "--schedule", "2.5,1", "--hold", "4", "--json")
    out = json.loads(p.stdout)
    assert out["fell"] is False and len(out["segments"]) == 2
    assert all(s["steps_to_settle"] is not None for s in out["segments"])


@pytest.mark.slow
def test_plot_writes_the_figures(tmp_path):
    run("plot", "--model", "planar", "--out", str(tmp_path), "--schedule", "2.5,1", "--hold", "3")
    for name in ("fig3_step_angle.png", "fig4_ankle_torque.png", "fig5_return_maps.png",
                 "fig6_velocity_switching.png", "fig6_settle_table.md"):
        f = tmp_path / name
        assert f.is_file() and f.stat().st_size > 100
        if name.endswith(".png"):
            assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_plot_of_a_walker_without_figures_of_its_own_writes_the_generic_ones(tmp_path):
    """leg_mass names analysis.equilibria: its equilibria against v and the schedule on its 1 ms simulator."""
    p = run("plot", "--model", "leg_mass", "--out", str(tmp_path), "--schedule", "2.5,1", "--hold", "3")
    for name in ("leg_mass_equilibria.png", "leg_mass_schedule.png", "leg_mass_settle_table.md"):
        f = tmp_path / name
        assert f.is_file() and f.stat().st_size > 100
        if name.endswith(".png"):
            assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "steps to settle" in p.stdout and p.stdout.count("\n| ") >= 2


@pytest.mark.parametrize("model", ["torso", "torso-vertical"])
def test_torso_equilibria_json_keeps_the_planar_keys_and_adds_the_torso_angle(model):
    rows = json.loads(run("equilibria", "--model", model, "--json").stdout)
    assert len(rows) >= 15
    for r in rows:
        assert set(r) == {"v", "top_pitch_rate", "step_angle", "ankle_torque", "step_time",
                          "forward_speed", "torso_angle"}
    if model == "torso-vertical":
        assert all(r["torso_angle"] == 0.0 for r in rows)


@pytest.mark.slow
def test_torso_stepmap_json():
    out = json.loads(run("stepmap", "--model", "torso", "--state", "pitch_rate=1.0", "torso_angle=0.05",
                         "--action", "step_angle=0.6", "ankle_torque=0.5", "torso_target=0.1",
                         "--json").stdout)
    assert set(out) == {"next_state", "step_time", "fell", "reason"}
    assert set(out["next_state"]) == {"pitch_rate", "torso_angle", "torso_rate"}
    assert out["fell"] is False and 0.9 < out["next_state"]["pitch_rate"] < 1.3
    assert abs(out["next_state"]["torso_angle"] - 0.1) < 0.02   # the servo reached its target
    p = run("stepmap", "--model", "torso", "--state", "pitch_rate=1.0", "--action", "step_angle=0.6",
            "ankle_torque=0.5", "torso_target=0.1", check=False)
    assert p.returncode == 2 and "torso_angle" in p.stderr


@pytest.mark.slow
def test_torso_simulate_json_adds_the_torso_columns():
    out = json.loads(run("simulate", "--model", "torso", "--schedule", "5,1", "--hold", "3", "--json").stdout)
    assert out["fell"] is False and len(out["segments"]) == 2
    tops = out["tops"]
    assert {"time", "pitch_rate", "desired_pitch_rate", "step_angle", "ankle_torque",
            "torso_target", "torso_angle"} == set(tops)
    assert len(tops["torso_target"]) == len(tops["time"]) > 3


@pytest.mark.parametrize("args, message", [
    (("simulate", "--model", "roll"), "not available for --model roll"),
    (("claims", "--model", "planar"), "claims covers the roll walker"),
    (("solve", "--model", "planar", "--out", "/nonexistent/x", "--vertical-out", "/nonexistent/y"), "--model torso"),
])
def test_commands_a_walker_lacks_are_refused_with_a_message(args, message):
    p = run(*args, check=False)
    assert p.returncode == 2 and message in p.stderr


def test_model_help_lists_every_registered_walker():
    from walker_sim import walkers
    text = run("equilibria", "--help").stdout
    for name in walkers.names():
        assert name in text
