"""Perturbations on the running sim node: pushes, terrain, model mismatch, TOP noise.

Real processes over DDS (ROS_DOMAIN_IDs 83-85, 88 and 89 belong to this file), lockstep,
watched from a probe node in this process; the bag is read back with rosbags.
"""
from __future__ import annotations

import json
import math

import pytest
from geometry_msgs.msg import Vector3Stamped
from rosbags.highlevel import AnyReader
from std_msgs.msg import String

from ros_procs import Proc, exe
from test_ros_nodes import LIB, Walker, controller_proc, ros, settled_within, sim_proc  # noqa: F401
from walker_sim.perturbations import Perturbations, ModelMismatch
from walker_sim.ros_common import qos_profile

# starts ROS processes: one test at a time, on one pytest-xdist worker (see the Makefile's test target)
pytestmark = pytest.mark.xdist_group("ros")


def events(box) -> list:
    return [json.loads(m.data) for m in box]


def first_top_after(w, push):
    """Index of the first TOP after the push (None until it has arrived)."""
    return next((i for i, t in enumerate(w.tops)
                 if t.header.stamp.sec * 10**9 + t.header.stamp.nanosec > push["time_ns"]), None)


def test_push_is_applied_recorded_and_recovered(ros, tmp_path):
    """A 0.3 N s forward push while walking at v = 2.5: the pitch rate jumps by J cos(theta)/(m l),
    the DP policy brings the walker back within 10 steps, and the bag holds the push request and
    the applied push with its time and size."""
    env, probe = ros(83)
    w = Walker(probe)
    pert = probe.collect(String, "perturbations", qos_profile("perturbations"))
    push_pub = probe.node.create_publisher(Vector3Stamped, "push", qos_profile("push"))
    pol = LIB.by_v(2.5)
    target = pol.equilibrium["top_pitch_rate"]
    bag = tmp_path / "bag"
    with Proc([exe("walker_record"), "--output", bag], env, tmp_path / "rec.log") as rec, \
            sim_proc(env, tmp_path, "real_time_factor:=0.0", "lockstep_max_factor:=5.0",
                     "wait_for_subscribers:=1") as sim, \
            controller_proc(env, tmp_path, f"initial_speed:={pol.equilibrium['forward_speed']!r}") as ctl:
        procs = [rec, sim, ctl]
        probe.wait_for(lambda: len(w.tops) >= 12 and push_pub.get_subscription_count() > 0, 60,
                       "walking, and the sim subscribed to push", procs)
        assert settled_within(w.rates(), 0, target)
        bad = Vector3Stamped()
        for x, y in ((float("nan"), 0.0), (0.2, 0.1), (50.0, 0.0)):   # malformed: refused, logged
            bad.vector.x, bad.vector.y = x, y
            push_pub.publish(bad)
        w.wait_status(lambda s: int(s["commands_rejected"]) >= 3, "three refused pushes", procs)
        assert "push ignored" in w.last_status()["last_rejection"]
        msg = Vector3Stamped()
        msg.vector.x = 0.3
        push_pub.publish(msg)
        probe.wait_for(lambda: any(e["kind"] == "push" for e in events(pert)), 20, "the push", procs)
        push = next(e for e in events(pert) if e["kind"] == "push")
        # |theta| <= phi/2 ~ 0.33 rad at v = 2.5: cos(theta) in [0.94, 1]
        assert push["impulse"] == 0.3 and 0.3 * 0.94 <= push["pitch_rate_change"] <= 0.3
        def first_top_after():
            return next((i for i, t in enumerate(w.tops) if
                         t.header.stamp.sec * 10**9 + t.header.stamp.nanosec > push["time_ns"]), None)
        probe.wait_for(lambda: first_top_after() is not None, 20, "a TOP after the push", procs)
        after = first_top_after()
        probe.wait_for(lambda: len(w.tops) >= after + 14, 60, "14 TOPs after the push", procs)
        assert abs(w.rates()[after] - target) > 0.03          # the push moved the walker
        assert settled_within(w.rates(), after, target)       # and the policy brought it back
        st = w.last_status()
        assert st["pushes_applied"] == "1" and st["fallen"] == "false"
        assert sim.stop() == 0 and ctl.stop() == 0
        assert rec.stop(timeout=60) == 0
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in ("/perturbations", "/push")]
        got = {"/perturbations": [], "/push": []}
        for c, _t, raw in reader.messages(connections=conns):
            got[c.topic].append(reader.deserialize(raw, c.msgtype))
    recorded = [json.loads(m.data) for m in got["/perturbations"]]
    assert recorded[0]["kind"] == "config" and recorded[0]["seed"] == 0
    assert [e for e in recorded if e["kind"] == "push"] == [push]
    # every request is in the bag, the refused ones too
    xs = [m.vector.x for m in got["/push"]]
    assert math.isnan(xs[0]) and xs[1:] == [0.2, 50.0, 0.3]


def perturbed_run(ros, tmp_path, domain: int, n_tops: int = 40) -> tuple:
    """Walk ``n_tops`` TOPs at v = 2.5 on seeded terrain with TOP noise and a heavier walker."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    env, probe = ros(domain)
    w = Walker(probe)
    pert = probe.collect(String, "perturbations", qos_profile("perturbations"))
    pol = LIB.by_v(2.5)
    params = ("real_time_factor:=0.0", "seed:=7", "terrain_amplitude:=0.01", "top_noise:=0.02",
              "mass_scale:=1.2", "torque_limit_scale:=0.8")
    with sim_proc(env, tmp_path, *params) as sim, \
            controller_proc(env, tmp_path, "wait_for_subscribers:=1",
                            f"initial_speed:={pol.equilibrium['forward_speed']!r}") as ctl:
        procs = [sim, ctl]
        probe.wait_for(lambda: len(w.tops) >= n_tops, 90, f"{n_tops} TOPs", procs)
        st = w.last_status()
        assert st["fallen"] == "false", st
        assert sim.stop() == 0 and ctl.stop() == 0
    return w, events(pert)


@pytest.mark.slow
def test_terrain_noise_and_mismatch_are_seeded_and_reproducible(ros, tmp_path):
    """Seeded perturbations: the walker keeps walking, the configuration is announced (and so
    recorded), the top the controller sees is the true TOP rate plus the seeded noise, and a second
    run with the same seed publishes exactly the same TOPs."""
    w1, pert1 = perturbed_run(ros, tmp_path / "a", 84)
    w2, pert2 = perturbed_run(ros, tmp_path / "b", 85)
    config = pert1[0]
    assert config["kind"] == "config"
    expected = Perturbations.from_seed(7, 0.01, 0.02, ModelMismatch(1.2, 1.0, 0.8))
    assert {k: config[k] for k in expected.to_dict()} == expected.to_dict()
    rates1, rates2 = w1.rates()[:40], w2.rates()[:40]
    assert rates1 == rates2                                  # bit-identical: seeded and lockstep
    assert pert1[0] == pert2[0]
    # the noise is there: TOP rates scatter around the equilibrium instead of settling exactly
    target = LIB.by_v(2.5).equilibrium["top_pitch_rate"]
    tail = rates1[15:40]
    assert max(abs(r - target) for r in tail) > 0.005
    assert all(abs(r - target) < 0.3 for r in tail)
    assert all(math.isfinite(r) for r in rates1)


@pytest.mark.slow
def test_torso_walker_push_noise_and_mismatch(ros, tmp_path):
    """model:=torso, 15 % heavier, TOP noise, pushes at mid-stance: a forward push speeds the walker
    up by the mass matrix's share, the torso policy brings it back, and nothing falls."""
    from walker_sim.models import torso
    env, probe = ros(88)
    w = Walker(probe)
    pert = probe.collect(String, "perturbations", qos_profile("perturbations"))
    push_pub = probe.node.create_publisher(Vector3Stamped, "push", qos_profile("push"))
    from walker_dp_controller.paths import default_policy_dir
    from walker_dp_controller.policy import PolicyLibrary
    pol = PolicyLibrary.load(default_policy_dir("torso")).by_v(2.5)
    target = pol.equilibrium["top_pitch_rate"]
    with sim_proc(env, tmp_path, "model:=torso", "real_time_factor:=0.0", "lockstep_max_factor:=5.0",
                  "seed:=3", "top_noise:=0.005", "mass_scale:=1.15", "push_phase:=0.5") as sim, \
            controller_proc(env, tmp_path, "model:=torso", "wait_for_subscribers:=1",
                            f"initial_speed:={pol.equilibrium['forward_speed']!r}") as ctl:
        procs = [sim, ctl]
        probe.wait_for(lambda: len(w.tops) >= 15 and push_pub.get_subscription_count() > 0, 60,
                       "walking, and the sim subscribed to push", procs)
        config = events(pert)[0]
        assert config["model"] == "torso" and config["mismatch"]["mass_scale"] == 1.15
        assert config["noise"]["sigma"] == 0.005
        bad = Vector3Stamped()
        bad.vector.x, bad.vector.y = 0.1, 0.1            # lateral: the torso walker is planar
        push_pub.publish(bad)
        w.wait_status(lambda s: int(s["commands_rejected"]) >= 1, "the lateral push refused", procs)
        assert "y right" not in w.last_status()["last_rejection"]
        assert "push ignored" in w.last_status()["last_rejection"]
        msg = Vector3Stamped()
        msg.vector.x = 0.15
        push_pub.publish(msg)
        probe.wait_for(lambda: any(e["kind"] == "push" for e in events(pert)), 20, "the push", procs)
        push = next(e for e in events(pert) if e["kind"] == "push")
        assert push["impulse"] == 0.15 and "lateral" not in push
        # more than the planar walker's J cos(theta) / (m l) = 0.13: the torso tips back
        d_top = float(torso.push_velocity_change(0.0, pol.equilibrium["torso_top_angle"], 0.15)[0])
        assert 0.5 * d_top < push["pitch_rate_change"] <= d_top * 1.01
        after = probe.wait_for(lambda: first_top_after(w, push), 20, "a TOP after the push", procs)
        probe.wait_for(lambda: len(w.tops) >= after + 20, 60, "20 TOPs after the push", procs)
        assert w.rates()[after] - w.rates()[after - 1] > 0.05    # the push sped the walker up
        tail = w.rates()[after + 12:after + 20]
        assert all(abs(r - target) < 0.06 for r in tail), (tail, target)   # back, within the noise
        st = w.last_status()
        assert st["fallen"] == "false" and st["pushes_applied"] == "1", st
        assert sim.stop() == 0 and ctl.stop() == 0


@pytest.mark.slow
def test_roll_walker_recovers_from_a_lateral_push(ros, tmp_path):
    """model:=roll walking at v = 2.5: a 0.1 N s push to the right at the TOP instant changes the
    roll rate by J / (m l), announced on perturbations; the policy places the feet to bring the
    roll back to upright without a fall."""
    from sensor_msgs.msg import JointState  # noqa: F401
    from ros_procs import joint
    env, probe = ros(89)
    w = Walker(probe)
    pert = probe.collect(String, "perturbations", qos_profile("perturbations"))
    push_pub = probe.node.create_publisher(Vector3Stamped, "push", qos_profile("push"))
    from walker_dp_controller.paths import default_policy_dir
    from walker_dp_controller.policy import PolicyLibrary
    pol = PolicyLibrary.load(default_policy_dir("roll")).by_v(2.5)
    with sim_proc(env, tmp_path, "model:=roll", "real_time_factor:=0.0", "lockstep_max_factor:=5.0",
                  "command_timeout:=10.0", "push_phase:=0.0") as sim, \
            controller_proc(env, tmp_path, "model:=roll", "wait_for_subscribers:=1",
                            f"initial_speed:={pol.equilibrium['forward_speed']!r}") as ctl:
        procs = [sim, ctl]
        probe.wait_for(lambda: len(w.tops) >= 12 and push_pub.get_subscription_count() > 0, 60,
                       "walking, and the sim subscribed to push", procs)
        msg = Vector3Stamped()
        msg.vector.y = 0.1
        push_pub.publish(msg)
        probe.wait_for(lambda: any(e["kind"] == "push" for e in events(pert)), 20, "the push", procs)
        push = next(e for e in events(pert) if e["kind"] == "push")
        assert push["impulse"] == 0.0 and push["lateral"] == 0.1
        assert push["pitch_rate_change"] == 0.0 and math.isclose(push["roll_rate_change"], 0.1)
        after = probe.wait_for(lambda: first_top_after(w, push), 20, "a TOP after the push", procs)
        probe.wait_for(lambda: len(w.tops) >= after + 30, 90, "30 TOPs after the push", procs)
        rolls = [joint(t, "stance_roll") for t in w.tops]
        rates = [joint(t, "stance_roll", "velocity") for t in w.tops]
        assert abs(rolls[after]) > 0.02 or abs(rates[after]) > 0.05      # the push moved it
        assert all(abs(r) < 0.02 and abs(rr) < 0.05 for r, rr in
                   zip(rolls[after + 20:after + 30], rates[after + 20:after + 30]))
        st = w.last_status()
        assert st["fallen"] == "false" and st["pushes_applied"] == "1", st
        assert sim.stop() == 0 and ctl.stop() == 0
