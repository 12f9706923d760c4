"""The walker with a torso on the real nodes: walker_sim and walker_dp_controller, model:=torso.

Separate processes over DDS, lockstep, watched from a probe node in this
process (ROS_DOMAIN_IDs 78-79 and 40-42 belong to this file).  The torso policies look
up (TOP pitch rate, TOP torso angle), so the test also checks that ``top``
carries the torso angle, that ``hip_state`` carries the torso entry every
millisecond, and that each ``step_command`` carries the policy's torso target.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from ros_procs import deserialize_all, raw_stamp_ns, Proc, exe, joint, ros_env, stamp_ns
from test_ros_nodes import Walker, answered_tops, controller_proc, ros, settled_within, sim_proc, switch_top  # noqa: F401
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary
from walker_sim import walkers
from walker_sim.ros_common import qos_profile

# starts ROS processes: one test at a time, on one pytest-xdist worker (see the Makefile's test target)
pytestmark = [pytest.mark.xdist_group("ros"), pytest.mark.slow]

TORSO = PolicyLibrary.load(default_policy_dir("torso"))
VERTICAL = PolicyLibrary.load(default_policy_dir("torso-vertical"))


def torso_switch_top(w: Walker, policy, after: int) -> int | None:
    """Index of the first TOP (from ``after``) answered with ``policy``'s actions at (pitch rate, torso angle)."""
    return switch_top(w, policy, after, lambda top: (joint(top, "stance_pitch", "velocity"), joint(top, "torso_pitch")))


def test_torso_walker_reaches_commanded_speeds_across_processes(ros, tmp_path):
    """From standing to v = 2.5, then v = 10 (the torso leans 0.43 rad): settled within 10 steps."""
    env, probe = ros(78)
    w = Walker(probe)
    # raw: deserialising 1 kHz in the probe's executor would starve its other subscriptions
    raw_hips, hip_sub = probe.collect_raw(JointState, "hip_state", qos_profile("hip_state"))
    first, fast = TORSO.by_v(2.5), TORSO.by_v(10.0)
    # a long command timeout: lockstep then waits for every answer, however loaded the machine
    with sim_proc(env, tmp_path, "model:=torso", "real_time_factor:=0.0",
                  "lockstep_max_factor:=5.0", "command_timeout:=10.0") as sim:
        probe.wait_for(lambda: w.tops, 30, "TOP 0", [sim])
        with controller_proc(env, tmp_path, "model:=torso", "wait_for_subscribers:=1",
                             f"initial_speed:={first.equilibrium['forward_speed']!r}") as ctl:
            procs = [sim, ctl]
            probe.wait_for(lambda: w.cmd_vel.get_subscription_count() > 0, 30, "controller", procs)
            probe.wait_for(lambda: len(w.tops) >= 14, 60, "14 TOPs from standing", procs)
            # the 1 kHz hip_state reaches the probe later than top: wait until it is past TOP 8
            probe.wait_for(lambda: raw_hips and raw_stamp_ns(raw_hips[-1]) > stamp_ns(w.tops[8]), 60,
                           "hip_state past TOP 8", procs)
            probe.node.destroy_subscription(hip_sub)
            assert w.rates()[0] == 0.0
            assert settled_within(w.rates(), 0, first.equilibrium["top_pitch_rate"])
            seen = len(w.tops)
            w.send_speed(fast.equilibrium["forward_speed"])
            probe.wait_for(lambda: torso_switch_top(w, fast, seen) is not None, 30,
                           "the switch to v=10", procs)
            s = torso_switch_top(w, fast, seen)
            probe.wait_for(lambda: len(w.tops) >= s + 14, 60, "14 TOPs after the switch", procs)
            target = fast.equilibrium["top_pitch_rate"]
            assert settled_within(w.rates(), s, target), \
                f"TOP rates {w.rates()[s:s + 14]} vs {target:.3f}"
            probe.wait_for(lambda: json.loads(w.active[-1].data)["v"] == 10.0, 10,
                           "active_policy v=10", procs)
            msg = json.loads(w.active[-1].data)
            assert msg["model"] == "torso"
            assert math.isclose(msg["torso_angle"], fast.equilibrium["torso_angle"])
            st = w.last_status()
            assert st["state"] == "walking" and st["commands_rejected"] == "0"
            assert st["model"] == "torso" and "torso_target" in st
            assert sim.stop() == 0 and ctl.stop() == 0
    # every command answers its TOP with the table's actions at (pitch rate, torso angle)
    answered = answered_tops(w, ctl)
    for i, top, c in answered:
        assert list(top.name) == list(walkers.ros_fields("torso").top_joints)
        assert int(joint(c, "step_index")) == int(joint(top, "step_index")) == i
        pol = first if i < s else fast
        want = pol.action(joint(top, "stance_pitch", "velocity"), joint(top, "torso_pitch"))
        assert math.isclose(joint(c, "torso_pitch"), want[2], abs_tol=1e-12)
    # the settled torso angle at TOP leans forward as the policy says (servo error < 0.01 rad)
    final = w.tops[-1]
    assert abs(joint(final, "torso_pitch") - fast.equilibrium["torso_angle"]) < 0.01
    # hip_state: the torso entry every 1 ms (the probe may lag the lockstep sim, so
    # only what it got so far is checked); the servo leans the torso to the v = 2.5 target
    hips = deserialize_all(raw_hips, JointState)
    assert len(hips) > 1000
    assert list(hips[-1].name) == list(walkers.ros_fields("torso").hip_joints)
    assert all(len(m.position) == len(m.velocity) == len(m.effort) == 5 for m in hips)
    stamps = [stamp_ns(m) for m in hips]
    assert all(b - a == 1_000_000 for a, b in zip(stamps, stamps[1:]))
    lean = [joint(m, "torso_pitch") for m in hips]
    assert max(lean) > first.equilibrium["torso_angle"] - 0.01
    assert any(abs(joint(m, "torso_pitch", "effort")) > 0.01 for m in hips)   # the servo's torque


def test_torso_held_vertical_commands_a_vertical_torso(ros, tmp_path):
    """model:=torso-vertical drives the same sim with every torso target 0; torso models are dp only."""
    env, probe = ros(79)
    w = Walker(probe)
    pol = VERTICAL.by_v(5.0)
    with sim_proc(env, tmp_path, "model:=torso", "real_time_factor:=0.0") as sim:
        probe.wait_for(lambda: w.tops, 30, "TOP 0", [sim])
        with controller_proc(env, tmp_path, "model:=torso-vertical", "wait_for_subscribers:=1",
                             f"initial_speed:={pol.equilibrium['forward_speed']!r}") as ctl:
            procs = [sim, ctl]
            probe.wait_for(lambda: len(w.tops) >= 14, 60, "14 TOPs from standing", procs)
            assert settled_within(w.rates(), 0, pol.equilibrium["top_pitch_rate"])
            assert sim.stop() == 0 and ctl.stop() == 0
    assert w.cmds and all(joint(c, "torso_pitch") == 0.0 for c in w.cmds)
    assert all(abs(joint(t, "torso_pitch")) < 0.01 for t in w.tops)
    # the blend with a linear law: refused at start with the reason, for this walker too
    with Proc([exe("walker_dp_controller"), "--ros-args", "-p", "model:=torso", "-p",
               "controller_type:=lqr", "-p", "speed_mode:=blend"], ros_env(79, tmp_path),
              tmp_path / "lqr.log") as bad:
        assert bad.wait_exit(30) == 1
    assert "cannot start" in bad.output() and "only available with controller_type 'dp'" in bad.output()


#: The controller types and the speed blend on every walker: (parameters, commanded speed of a library).
LAW_CASES = [
    (("speed_mode:=blend",), lambda lib: 0.5 * (lib.by_v(2.5).equilibrium["forward_speed"]
                                                + lib.by_v(3.0).equilibrium["forward_speed"])),
    (("controller_type:=lqr",), lambda lib: lib.by_v(2.5).equilibrium["forward_speed"]),
    (("controller_type:=gain_scheduled",), lambda lib: lib.by_v(2.5).equilibrium["forward_speed"]),
]


def walk_with_law(ros, tmp_path, domain: int, model: str, params, speed: float, sim_params=(), tops: int = 20):
    """Sim and controller (``params``) at ``speed``, lockstep, for ``tops`` TOPs from standing (the
    DP tables) or from 0.8 times the equilibrium TOP pitch rate (the linear laws: the torso walker's
    gain-scheduled laws fall back from standing, see ``walker_dp compare --model torso``).

    Checks that the TOP rates settle on the law's equilibrium (LawFactory's, what the node
    builds) and that active_policy says so; returns (law, active_policy body, the hip's
    forward speed over the last 8 steps, from hip_state at the TOP stamps, the TOPs).
    """
    from walker_dp_controller.control_laws import LawFactory
    from walker_dp_controller.ros_msgs import choose_policy
    lib = PolicyLibrary.load(default_policy_dir(model))
    kind = next((p.split(":=")[1] for p in params if p.startswith("controller_type")), "dp")
    mode = "blend" if "speed_mode:=blend" in params else "nearest"
    law = LawFactory(lib, kind, mode).law_for(choose_policy(lib, speed).index, speed)
    target = law.equilibrium["top_pitch_rate"]
    if kind != "dp":     # a linear law is a law near its equilibrium: it starts walking at 0.8 x*
        sim_params = tuple(sim_params) + (f"initial_pitch_rate:={0.8 * target!r}",)
    env, probe = ros(domain, events=True)     # it must keep up with the 1 kHz hip_state
    w = Walker(probe)
    raw_hips, hip_sub = probe.collect_raw(JointState, "hip_state", qos_profile("hip_state"))
    with sim_proc(env, tmp_path, f"model:={walkers.body_of(model)}", "real_time_factor:=0.0",
                  "lockstep_max_factor:=5.0", "command_timeout:=10.0", *sim_params) as sim:
        probe.wait_for(lambda: w.tops, 30, "TOP 0", [sim])
        with controller_proc(env, tmp_path, f"model:={model}", "wait_for_subscribers:=1",
                             f"initial_speed:={speed!r}", *params) as ctl:
            procs = [sim, ctl]
            probe.wait_for(lambda: len(w.tops) >= tops, 180, f"{tops} TOPs from standing", procs)
            # the 1 kHz hip_state reaches the probe later than top, the more so on a loaded machine
            probe.wait_for(lambda: raw_hips and raw_stamp_ns(raw_hips[-1]) >= stamp_ns(w.tops[tops - 1]), 180,
                           f"hip_state up to TOP {tops - 1}", procs)
            probe.node.destroy_subscription(hip_sub)
            st = w.last_status()
            assert st["fallen"] == "false" and st["commands_rejected"] == "0", st
            assert sim.stop() == 0 and ctl.stop() == 0
    assert settled_within(w.rates(), 0, target, steps=12), (w.rates(), target)
    body = json.loads(w.active[-1].data)
    assert body["model"] == model and math.isclose(body["top_pitch_rate"], target)
    hips = deserialize_all(raw_hips, JointState)
    stamps = np.array([stamp_ns(m) for m in hips])
    # the hip at the TOPs of the last 8 steps that the probe has a hip_state within 1 ms of (a probe
    # lagging the lockstep sim by more than the topic's depth misses some: keep-last)
    near = []
    for i in range(tops - 9, tops):
        t = stamp_ns(w.tops[i])
        j = int(np.argmin(np.abs(stamps - t)))
        if abs(int(stamps[j]) - t) <= 1_000_000:
            near.append(j)
    assert len(near) >= 2 and stamps[near[-1]] - stamps[near[0]] > 1e9, (len(near), len(hips))
    ia, ib = near[0], near[-1]
    measured = (joint(hips[ib], "hip_x") - joint(hips[ia], "hip_x")) / ((stamps[ib] - stamps[ia]) * 1e-9)
    return law, body, measured, w.tops[:tops]


def check_law_walk(law, body, measured, speed, mode):
    """The blend tracks the commanded speed itself; a linear law walks at its policy's speed."""
    want = speed if mode == "blend" else law.equilibrium["forward_speed"]
    assert measured == pytest.approx(want, rel=0.03), (measured, want)
    if mode == "blend":
        assert body["forward_speed"] == pytest.approx(speed, rel=0.03)
        assert 0 < law.law.weight < 1


@pytest.mark.parametrize("domain, case", [(40, LAW_CASES[0]), (41, LAW_CASES[1]), (42, LAW_CASES[2])])
def test_torso_controller_types_and_speed_blend_across_processes(ros, tmp_path, domain, case):
    """model:=torso with speed_mode blend, controller_type lqr and gain_scheduled: settled on the
    law's equilibrium, at the commanded speed (blend) or the policy's (linear laws), within 3 %."""
    params, speed_of = case
    speed = speed_of(TORSO)
    law, body, measured, tops = walk_with_law(ros, tmp_path, domain, "torso", params, speed)
    check_law_walk(law, body, measured, speed, "blend" if "blend" in params[0] else "nearest")
    # the law's torso target leans the torso: the TOP torso angle settles on the equilibrium's
    assert abs(joint(tops[-1], "torso_pitch") - law.equilibrium["torso_angle"]) < 0.01


def test_demo_with_the_torso_walker(tmp_path):
    """walker_demo --model torso --fast: recorder, controller and sim; every segment settles; the
    bag (read back with rosbags) holds the torso angle at each TOP and the torso targets."""
    import subprocess

    from rosbags.highlevel import AnyReader
    env = ros_env(80, tmp_path / "ros_log")
    argv = [exe("walker_demo"), "--model", "torso", "--fast", "--schedule", "2.5,10,1", "--hold", "6",
            "--domain-id", "80", "--name", "torso", "--bags-dir", str(tmp_path / "bags"),
            "--summary", str(tmp_path / "summary.json"), "--log-dir", str(tmp_path / "logs")]
    proc = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    for seg in summary["segments"]:
        assert seg["complete"] and seg["settled"] and seg["steps_to_settle"] <= 10, seg
        assert abs(seg["final_top_rate"] - seg["desired_top_rate"]) <= 0.03, seg
    assert summary["bag_complete"] is True
    bag = tmp_path / "bags" / "torso"
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in ("/top", "/step_command")]
        tops, targets = [], []
        for c, _t, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, c.msgtype)
            if c.topic == "/top":
                tops.append(dict(zip(m.name, m.position))["torso_pitch"])
            else:
                targets.append(dict(zip(m.name, m.position))["torso_pitch"])
    assert len(tops) == summary["tops"] and len(targets) >= len(tops) - 1
    v10 = TORSO.by_v(10.0).equilibrium["torso_angle"]
    assert max(targets) >= v10 - 0.01 and max(tops) >= v10 - 0.02     # leaning forward at v = 10
    assert (tmp_path / "bags" / "torso" / "fig6.png").stat().st_size > 10_000
