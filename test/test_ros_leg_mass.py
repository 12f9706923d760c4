"""The walker with leg mass on the real nodes: walker_sim and walker_dp_controller, model:=leg_mass.

Separate processes over DDS, lockstep, watched from a probe node in this
process (ROS_DOMAIN_ID 94 belongs to this file).  The policies look up the
3-D TOP state (pitch rate, swing angle, swing rate), so the test also checks
that ``top`` carries the swing leg, that ``hip_state`` carries the hip servo's
torque, and that each ``step_command`` is the table's action at that state.
"""
from __future__ import annotations

import json
import math

import pytest
from sensor_msgs.msg import JointState

from ros_procs import deserialize_all, joint
from test_ros_nodes import Walker, answered_tops, controller_proc, ros, settled_within, sim_proc, switch_top  # noqa: F401
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary
from walker_sim import walkers
from walker_sim.ros_common import qos_profile

# starts ROS processes: one test at a time, on one pytest-xdist worker (see the Makefile's test target)
pytestmark = [pytest.mark.xdist_group("ros"), pytest.mark.slow]

MODEL = "leg_mass"
LIB = PolicyLibrary.load(default_policy_dir(MODEL))
FIELDS = walkers.ros_fields(MODEL)


def top_state(top) -> tuple:
    return (joint(top, "stance_pitch", "velocity"), joint(top, "hip_pitch"), joint(top, "hip_pitch", "velocity"))


def test_leg_mass_walker_settles_on_commanded_speeds_across_processes(ros, tmp_path):
    """From standing to v = 2.5, then v = 5: each settles on its equilibrium within 15 steps."""
    env, probe = ros(94, events=True)     # it keeps up with the 1 kHz hip_state it collects
    w = Walker(probe)
    raw_hips, hip_sub = probe.collect_raw(JointState, "hip_state", qos_profile("hip_state"))
    first, second = LIB.by_v(2.5), LIB.by_v(5.0)
    with sim_proc(env, tmp_path, f"model:={MODEL}", "real_time_factor:=0.0",
                  "lockstep_max_factor:=5.0", "command_timeout:=10.0") as sim:
        probe.wait_for(lambda: w.tops, 30, "TOP 0", [sim])
        with controller_proc(env, tmp_path, f"model:={MODEL}",
                             f"initial_speed:={first.equilibrium['forward_speed']!r}") as ctl:
            procs = [sim, ctl]
            probe.wait_for(lambda: w.cmd_vel.get_subscription_count() > 0, 30, "controller", procs)
            probe.wait_for(lambda: len(w.tops) >= 19, 90, "19 TOPs from standing", procs)
            assert settled_within(w.rates(), 0, first.equilibrium["top_pitch_rate"], steps=15), \
                f"TOP rates {w.rates()[:19]} vs {first.equilibrium['top_pitch_rate']:.3f}"
            seen = len(w.tops)
            w.send_speed(second.equilibrium["forward_speed"])
            # a controller slower than the probe may take the speed before it answers TOP seen - 1
            probe.wait_for(lambda: switch_top(w, second, seen - 1, top_state, first) is not None, 30,
                           "the switch to v=5", procs)
            s = switch_top(w, second, seen - 1, top_state, first)
            probe.wait_for(lambda: len(w.tops) >= s + 19, 90, "19 TOPs after the switch", procs)
            target = second.equilibrium["top_pitch_rate"]
            assert settled_within(w.rates(), s, target, steps=15), \
                f"TOP rates {w.rates()[s:s + 19]} vs {target:.3f}"
            probe.wait_for(lambda: w.active and json.loads(w.active[-1].data)["v"] == 5.0, 10,
                           "active_policy v=5", procs)
            assert json.loads(w.active[-1].data)["model"] == MODEL
            st = w.last_status()
            assert st["state"] == "walking" and st["commands_rejected"] == "0" and st["model"] == MODEL
            probe.node.destroy_subscription(hip_sub)
            assert sim.stop() == 0 and ctl.stop() == 0
    # every answered TOP got the table's actions at its 3-D state (swing leg from the top message)
    answered = answered_tops(w, ctl)
    for i, top, c in answered:
        assert list(top.name) == list(FIELDS.top_joints)
        pol = first if i < s else second
        want = pol.action(*top_state(top))
        assert math.isclose(joint(c, "hip_pitch"), want[0], abs_tol=1e-12)
        assert math.isclose(joint(c, "stance_pitch", "effort"), want[1], abs_tol=1e-12)
    # the swing leg at TOP is near the equilibrium's, and the hip servo works every millisecond
    eq = second.equilibrium
    final = w.tops[-1]
    assert abs(joint(final, "hip_pitch") - eq["swing_angle"]) < 0.03
    hips = deserialize_all(raw_hips, JointState)
    assert len(hips) > 1000 and list(hips[-1].name) == list(FIELDS.hip_joints)
    assert any(abs(joint(m, "hip_pitch", "effort")) > 0.1 for m in hips)
