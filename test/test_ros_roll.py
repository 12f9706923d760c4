"""The 3D walker with roll on the real nodes: walker_sim and walker_dp_controller, model:=roll.

Separate processes over DDS, lockstep, watched from a probe node in this
process (ROS_DOMAIN_IDs 86-87 and 43-45 belong to this file).  The roll policies look
up (TOP pitch rate, roll, roll rate), so ``top`` must carry the roll state and
each ``step_command`` the lateral foot placement in ``hip_roll``.
"""
from __future__ import annotations

import math

import pytest
from sensor_msgs.msg import JointState

from ros_procs import deserialize_all, raw_stamp_ns, joint, stamp_ns
from test_ros_nodes import Walker, controller_proc, ros, settled_within, sim_proc  # noqa: F401
from test_ros_torso import LAW_CASES, check_law_walk, walk_with_law
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary
from walker_sim import walkers
from walker_sim.ros_common import qos_profile

# starts ROS processes: one test at a time, on one pytest-xdist worker (see the Makefile's test target)
pytestmark = [pytest.mark.xdist_group("ros"), pytest.mark.slow]

ROLL = PolicyLibrary.load(default_policy_dir("roll"))


def test_roll_walker_walks_50_steps_from_a_roll_perturbation(ros, tmp_path):
    """From standing with roll 0.15 rad and roll rate -0.3 rad/s: 50 steps without a fall, roll
    bounded and back near 0, the pitch rate at the policy's equilibrium, and every command the
    table's actions at its TOP's (pitch rate, roll, roll rate)."""
    env, probe = ros(86)
    w = Walker(probe)
    # raw: deserialising 1 kHz in the probe's executor would starve its other subscriptions
    raw_hips, hip_sub = probe.collect_raw(JointState, "hip_state", qos_profile("hip_state"))
    pol = ROLL.by_v(2.5)
    with sim_proc(env, tmp_path, "model:=roll", "real_time_factor:=0.0", "lockstep_max_factor:=5.0",
                  "command_timeout:=10.0", "initial_roll:=0.15", "initial_roll_rate:=-0.3") as sim:
        probe.wait_for(lambda: w.tops, 30, "TOP 0", [sim])
        with controller_proc(env, tmp_path, "model:=roll", "wait_for_subscribers:=1",
                             f"initial_speed:={pol.equilibrium['forward_speed']!r}") as ctl:
            procs = [sim, ctl]
            probe.wait_for(lambda: len(w.tops) >= 6, 60, "5 steps", procs)
            probe.wait_for(lambda: raw_hips and raw_stamp_ns(raw_hips[-1]) > stamp_ns(w.tops[5]), 60,
                           "hip_state past TOP 5", procs)
            probe.node.destroy_subscription(hip_sub)
            probe.wait_for(lambda: len(w.tops) >= 51, 120, "50 steps", procs)
            st = w.last_status()
            assert st["fallen"] == "false" and st["model"] == "roll", st
            assert st["commands_rejected"] == "0" and st["command_timeouts"] == "0"
            assert sim.stop() == 0 and ctl.stop() == 0
    tops = w.tops[:51]
    assert all(list(t.name) == list(walkers.ros_fields("roll").top_joints) for t in tops)
    rolls = [joint(t, "stance_roll") for t in tops]
    rates = [joint(t, "stance_roll", "velocity") for t in tops]
    assert rolls[0] == 0.15 and rates[0] == -0.3
    assert max(abs(r) for r in rolls) <= 0.25
    assert all(abs(r) < 0.02 and abs(rr) < 0.05 for r, rr in zip(rolls[-10:], rates[-10:]))
    assert settled_within(w.rates(), 0, pol.equilibrium["top_pitch_rate"], steps=20)
    cmd_of = {stamp_ns(c): c for c in w.cmds}
    answered = [(t, cmd_of[stamp_ns(t)]) for t in tops[:50] if stamp_ns(t) in cmd_of]
    assert len(answered) == 50           # every TOP of the 50 steps was answered
    for t, c in answered:
        want = dict(zip(pol.action_names, pol.action(joint(t, "stance_pitch", "velocity"),
                                                     joint(t, "stance_roll"),
                                                     joint(t, "stance_roll", "velocity"))))
        assert math.isclose(joint(c, "hip_roll"), want["step_roll"], abs_tol=1e-12)
        assert math.isclose(joint(c, "hip_pitch"), want["step_angle"], abs_tol=1e-12)
    # the first step places the foot to the side the walker is falling to
    assert joint(answered[0][1], "hip_roll") > 0.0
    # hip_state carries the roll entries every 1 ms; the hip moves sideways
    hips = deserialize_all(raw_hips, JointState)
    assert list(hips[-1].name) == list(walkers.ros_fields("roll").hip_joints)
    stamps = [stamp_ns(m) for m in hips]
    assert all(b - a == 1_000_000 for a, b in zip(stamps, stamps[1:]))
    assert max(abs(joint(m, "hip_y")) for m in hips) > 0.01


def test_demo_with_the_roll_walker(tmp_path):
    """walker_demo --model roll --fast: starts with a roll perturbation, every segment settles in
    pitch, the roll returns to 0, and the bag (read back with rosbags) holds roll and placement."""
    import json
    import subprocess

    from rosbags.highlevel import AnyReader

    from ros_procs import exe, ros_env
    env = ros_env(87, tmp_path / "ros_log")
    argv = [exe("walker_demo"), "--model", "roll", "--fast", "--schedule", "2.5,5", "--hold", "5",
            "--initial-roll", "-0.12", "--domain-id", "87", "--name", "roll",
            "--bags-dir", str(tmp_path / "bags"), "--summary", str(tmp_path / "summary.json"),
            "--log-dir", str(tmp_path / "logs")]
    proc = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    for seg in summary["segments"]:
        assert seg["complete"] and seg["settled"], seg
    assert summary["bag_complete"] is True
    with AnyReader([tmp_path / "bags" / "roll"]) as reader:
        conns = [c for c in reader.connections if c.topic in ("/top", "/step_command")]
        rolls, placements = [], []
        for c, _t, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, c.msgtype)
            if c.topic == "/top":
                rolls.append(dict(zip(m.name, m.position))["stance_roll"])
            else:
                placements.append(dict(zip(m.name, m.position))["hip_roll"])
    assert rolls[0] == -0.12 and abs(rolls[-1]) < 0.02
    assert placements[0] < 0.0            # the first foot goes to the left, where it falls


@pytest.mark.parametrize("domain, case", [(43, LAW_CASES[0]), (44, LAW_CASES[1]), (45, LAW_CASES[2])])
def test_roll_controller_types_and_speed_blend_across_processes(ros, tmp_path, domain, case):
    """model:=roll from a roll of 0.05 rad with speed_mode blend, controller_type lqr and
    gain_scheduled: the roll returns to 0, and the pitch settles on the law's equilibrium, at the
    commanded speed (blend) or the policy's (linear laws), within 3 %."""
    params, speed_of = case
    speed = speed_of(ROLL)
    law, body, measured, tops = walk_with_law(ros, tmp_path, domain, "roll", params, speed,
                                              sim_params=("initial_roll:=0.05",))
    check_law_walk(law, body, measured, speed, "blend" if "blend" in params[0] else "nearest")
    rolls = [joint(t, "stance_roll") for t in tops]
    assert rolls[0] == 0.05 and max(abs(r) for r in rolls) <= 0.25
    assert all(abs(r) < 0.02 for r in rolls[-5:]), rolls
