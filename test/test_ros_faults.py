"""Faults on the running stack: the controller killed and restarted mid-walk; cmd_vel bursts.

Real processes over DDS (ROS_DOMAIN_IDs 81-82 belong to this file), watched
from a probe node in this process; the bag is read back with rosbags.
"""
from __future__ import annotations

import math
import signal

import pytest
from rosbags.highlevel import AnyReader

from ros_procs import Proc, exe, joint, stamp_ns
from test_ros_nodes import LIB, Walker, controller_proc, ros, settled_within, sim_proc, switch_top  # noqa: F401
from walker_sim.ros_msgs import parse_counts

# starts ROS processes: one test at a time, on one pytest-xdist worker (see the Makefile's test target)
pytestmark = pytest.mark.xdist_group("ros")


@pytest.mark.slow
def test_controller_killed_and_restarted_mid_walk(ros, tmp_path):
    """SIGKILL the controller while walking: the lockstep sim applies the last good command at
    each TOP after command_timeout and keeps walking; a new controller takes over at the next
    TOP and the walker settles on its policy; the recorder records every message throughout."""
    env, probe = ros(81)
    w = Walker(probe)
    bag = tmp_path / "bag"
    first, second = LIB.by_v(2.5), LIB.by_v(1.0)
    speed = lambda pol: f"initial_speed:={pol.equilibrium['forward_speed']!r}"  # noqa: E731
    with Proc([exe("walker_record"), "--output", bag], env, tmp_path / "rec.log") as rec, \
            sim_proc(env, tmp_path, "real_time_factor:=0.0", "lockstep_max_factor:=5.0",
                     "command_timeout:=0.3", "wait_for_subscribers:=1") as sim:
        probe.wait_for(lambda: w.tops, 60, "TOP 0 (after the recorder subscribed)", [rec, sim])
        ctl = controller_proc(env, tmp_path, speed(first), "wait_for_subscribers:=1", log="ctl1.log")
        procs = [rec, sim, ctl]
        probe.wait_for(lambda: len(w.tops) >= 15, 60, "15 TOPs with the first controller", procs)
        assert settled_within(w.rates(), 0, first.equilibrium["top_pitch_rate"])
        ctl.popen.send_signal(signal.SIGKILL)
        assert ctl.wait_exit(10) == -signal.SIGKILL
        killed_at = len(w.tops)
        st = w.wait_status(lambda s: int(s["command_timeouts"]) >= 3, "three command timeouts",
                           [rec, sim], timeout=30)
        assert st["fallen"] == "false"
        # the last good command holds the walker near the first policy's equilibrium
        probe.wait_for(lambda: len(w.tops) >= killed_at + 3, 10, "TOPs without a controller", [sim])
        assert all(abs(r - first.equilibrium["top_pitch_rate"]) < 0.03 for r in w.rates()[killed_at:])
        timeouts = int(st["command_timeouts"])
        with controller_proc(env, tmp_path, speed(second), log="ctl2.log") as ctl2:
            procs = [rec, sim, ctl2]
            seen = len(w.tops)
            probe.wait_for(lambda: switch_top(w, second, seen) is not None, 30,
                           "the new controller's first answer", procs)
            s = switch_top(w, second, seen)
            # while it started (loading its tables) the sim went on timing out at each TOP
            joined = int(w.last_status()["command_timeouts"])
            assert joined >= timeouts
            probe.wait_for(lambda: len(w.tops) >= s + 14, 60, "14 TOPs with the new controller", procs)
            assert settled_within(w.rates(), s, second.equilibrium["top_pitch_rate"])
            st = w.last_status()
            assert st["fallen"] == "false" and st["state"] == "walking"
            # from its first answer on, every TOP was answered in time
            assert int(st["command_timeouts"]) <= joined + 1
            assert sim.stop() == 0
            final = w.wait_status(lambda s: s["state"] == "stopped", "the final status", [rec])
            assert ctl2.stop() == 0
        assert rec.stop(timeout=60) == 0
    published = parse_counts(final.items())
    assert published and all(n > 0 for n in published.values())
    counts = {}
    with AnyReader([bag]) as reader:
        for c in reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        cmds = [reader.deserialize(raw, c.msgtype) for c, _t, raw in
                reader.messages(connections=[c for c in reader.connections if c.topic == "/step_command"])]
    for topic, n in published.items():
        assert counts.get(topic) == n, f"{topic}: {counts.get(topic)} in the bag, {n} published"
    # the bag holds both controllers' commands: the first policy's, then the second's
    angles = [joint(c, "hip_pitch") for c in cmds]
    assert any(math.isclose(a, first.equilibrium["step_angle"], abs_tol=0.02) for a in angles)
    assert any(math.isclose(a, second.equilibrium["step_angle"], abs_tol=0.02) for a in angles)


def test_cmd_vel_burst_at_10_khz(ros, tmp_path):
    """10 000 cmd_vel in about a second (speeds, NaN, inf, huge, negative): the controller stays
    up, answers every TOP, and ends on the last finite command's policy."""
    from geometry_msgs.msg import Twist
    import json
    import time
    env, probe = ros(82)
    w = Walker(probe)
    target = LIB.by_v(5.0)
    values = [0.3, float("nan"), 1e9, -2.0, float("inf"), 1.2, -float("inf"), 0.9]
    with sim_proc(env, tmp_path, "real_time_factor:=0.0", "lockstep_max_factor:=5.0") as sim, \
            controller_proc(env, tmp_path) as ctl:
        procs = [sim, ctl]
        probe.wait_for(lambda: w.cmd_vel.get_subscription_count() > 0 and len(w.tops) >= 3, 60,
                       "walking", procs)
        n0 = len(w.tops)
        m = Twist()
        t0 = time.monotonic()
        for i in range(10_000):
            m.linear.x = values[i % len(values)]
            w.cmd_vel.publish(m)
            while time.monotonic() < t0 + (i + 1) * 1e-4:    # ~10 kHz
                pass
        m.linear.x = target.equilibrium["forward_speed"]
        w.cmd_vel.publish(m)
        probe.wait_for(lambda: w.active and json.loads(w.active[-1].data)["v"] == target.v, 30,
                       "the last command's policy", procs)
        # The switch TOP is the first one answered with the target's actions.  Counting
        # TOPs when active_policy arrives is not enough: the probe did not spin during
        # the burst, and takes the queued TOPs one per wait, the active_policy among them.
        probe.wait_for(lambda: switch_top(w, target, n0) is not None, 30,
                       f"the switch to v={target.v}", procs)
        s = switch_top(w, target, n0)
        probe.wait_for(lambda: len(w.tops) >= s + 14, 60, "14 TOPs after the switch", procs)
        rates = w.rates()
        assert settled_within(rates, s, target.equilibrium["top_pitch_rate"]), \
            f"TOP rates from the switch at {s}: {[round(r, 3) for r in rates[s:]]}"
        assert ctl.alive() and sim.alive()
        st = w.last_status()
        assert st["fallen"] == "false" and st["commands_rejected"] == "0"
        assert sim.stop() == 0 and ctl.stop() == 0
    log = ctl.output()
    assert "not finite" in log and "above the fastest" in log and "backwards" in log
    # throttled: the 3750 bad values of the burst gave a handful of lines, not thousands
    assert log.count("WARN") < 100
    stamps = [stamp_ns(c) for c in w.cmds]
    assert len(stamps) == len(set(stamps))       # still one command per TOP
