"""The walker_sim and walker_dp_controller executables across processes.

Each test starts the real executables from the venv with its own
ROS_DOMAIN_ID (60-69 belong to this file), localhost discovery and logs in
its tmp dir, and watches them from a probe node in this process.  Every wait
is on a condition with a timeout.  Most runs are lockstep
(real_time_factor 0.0), so the sim's progress is decided by the commands and
not by the machine's speed.
"""
from __future__ import annotations

import json
import math
import shutil
import subprocess

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Twist
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ros_procs import Probe, Proc, exe, joint, ros_env, stamp_ns, status_values
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary
from walker_sim import ros_msgs as wire
from walker_sim.ros_common import qos_profile

# starts ROS processes: one test at a time, on one pytest-xdist worker (see the Makefile's test target)
pytestmark = pytest.mark.xdist_group("ros")

TOL = 0.03          # rad/s
LIB = PolicyLibrary.load(default_policy_dir("planar"))


# -- the pure translation helpers (no processes) ------------------------------------------
def test_preserialised_hip_state_and_clock_are_exact_cdr():
    """The bytes published every 1 ms are what rosbags (and so rosbag2) would serialise."""
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    cdr = wire.JointStateCdr(wire.HIP_STATE_JOINTS)
    raw = cdr.pack(12_345_000_000, (0.1, 0.2, 0.3, 0.9), (1.0, 2.0, 1.1, -0.1), (0.5, 0, 0, 0))
    msg = ts.deserialize_cdr(raw, "sensor_msgs/msg/JointState")
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 345_000_000)
    assert msg.name == list(wire.HIP_STATE_JOINTS) and list(msg.velocity) == [1.0, 2.0, 1.1, -0.1]
    assert ts.serialize_cdr(msg, "sensor_msgs/msg/JointState") == raw
    clock = wire.clock_cdr(7_000_000)
    assert ts.serialize_cdr(ts.deserialize_cdr(clock, "rosgraph_msgs/msg/Clock"),
                            "rosgraph_msgs/msg/Clock") == clock


def test_step_command_parsing():
    names, pos, eff = wire.step_command_values(0.5, -0.25, 7)
    cmd = wire.parse_step_command(99, names, pos, eff)
    assert (cmd.stamp_ns, cmd.step_angle, cmd.ankle_torque, cmd.step_index) == (99, 0.5, -0.25, 7)
    with pytest.raises(wire.MessageError, match="no stance_pitch effort"):
        wire.parse_step_command(0, ["hip_pitch"], [0.5], [])
    with pytest.raises(wire.MessageError, match="duplicate"):
        wire.parse_step_command(0, ["hip_pitch", "hip_pitch"], [0.5, 0.5], [0.0, 0.0])
    with pytest.raises(wire.MessageError, match="whole number"):
        wire.parse_step_command(0, names, [0.5, 0, 0, 0, 1.5], eff)
    top = wire.parse_top(5, *wire.top_values(3, 1.25))
    assert (top.stamp_ns, top.step, top.pitch_rate) == (5, 3, 1.25)


def test_shutdown_flag_and_topic_qos():
    import os
    import signal

    from rclpy.qos import DurabilityPolicy

    from walker_sim.ros_common import ShutdownFlag
    old = signal.getsignal(signal.SIGUSR1)
    try:
        flag = ShutdownFlag().install((signal.SIGUSR1,))
        assert not flag.is_set()
        os.kill(os.getpid(), signal.SIGUSR1)
        assert flag.wait(5.0) and flag.signum == signal.SIGUSR1
    finally:
        signal.signal(signal.SIGUSR1, old)
    assert qos_profile("top").durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos_profile("top", depth=1).depth == 1 and qos_profile("hip_state").depth == 20000


def test_wire_layouts_are_the_registry_fields():
    from walker_sim import walkers
    from walker_sim.simulator import simulator_class
    assert wire.HIP_STATE_JOINTS == walkers.ros_fields("planar").hip_joints
    assert wire.TOP_JOINTS == walkers.get("planar").ros.top_joints
    for body in walkers.bodies():
        f = walkers.ros_fields(body)
        assert f.hip_joints[:4] == wire.HIP_STATE_JOINTS and f.top_joints[:2] == wire.TOP_JOINTS
        assert set(f.command_extras) <= set(wire.STEP_COMMAND_JOINTS)
        assert bool(simulator_class(body).hooks_class.top_name) == (len(f.top_joints) == 3)
    assert walkers.get("torso-vertical").ros == walkers.ros_fields("torso")


def test_speed_commands_choose_the_nearest_policy():
    from walker_dp_controller.ros_msgs import active_policy_json, choose_policy
    lo, hi = LIB.speed_range
    with pytest.raises(ValueError, match="not finite"):
        choose_policy(LIB, math.nan)
    c = choose_policy(LIB, 1e308)
    assert c.index == len(LIB.policies) - 1 and c.used_speed == hi and "above" in c.warning
    c = choose_policy(LIB, -2.0)
    assert c.index == 0 and c.used_speed == lo and "backwards" in c.warning
    p = LIB.by_v(5.0)
    c = choose_policy(LIB, p.equilibrium["forward_speed"] + 0.001)
    assert c.policy is p and not c.warning
    body = json.loads(active_policy_json(c.policy, c.index, c.commanded_speed))
    assert {"v", "forward_speed", "top_pitch_rate", "commanded_speed"} <= set(body)
    assert body["top_pitch_rate"] == p.equilibrium["top_pitch_rate"]


class Walker:
    """A probe watching one walker: TOPs, commands, status, active policy."""

    def __init__(self, probe: Probe, ns: str = ""):
        self.probe = probe
        self.ns = ns
        self.tops = probe.collect(JointState, f"{ns}/top", qos_profile("top"))
        self.cmds = probe.collect(JointState, f"{ns}/step_command", qos_profile("step_command", 1000))
        self.status = probe.collect(DiagnosticStatus, f"{ns}/status", qos_profile("status"))
        self.active = probe.collect(String, f"{ns}/active_policy", qos_profile("active_policy"))
        self.cmd_vel = probe.node.create_publisher(Twist, f"{ns}/cmd_vel", qos_profile("cmd_vel"))
        self.step_pub = probe.node.create_publisher(JointState, f"{ns}/step_command",
                                                    qos_profile("step_command"))

    def rates(self) -> list:
        return [joint(m, "stance_pitch", "velocity") for m in self.tops]

    def last_status(self) -> dict:
        return status_values(self.status[-1]) if self.status else {}

    def wait_status(self, pred, what, procs, timeout=20.0) -> dict:
        self.probe.wait_for(lambda: self.status and pred(self.last_status()), timeout, what, procs)
        return self.last_status()

    def send_speed(self, speed: float) -> None:
        m = Twist()
        m.linear.x = speed
        self.cmd_vel.publish(m)

    def command(self, top, names, position, effort) -> None:
        m = JointState()
        m.header.stamp = top.header.stamp
        m.name, m.position, m.effort = list(names), list(position), list(effort)
        self.step_pub.publish(m)

    def good(self, top, step_angle=0.5, torque=0.4) -> None:
        names, pos, eff = wire.step_command_values(step_angle, torque, int(joint(top, "step_index")))
        self.command(top, names, pos, eff)


@pytest.fixture
def ros(tmp_path, monkeypatch):
    """Factory of (env, probe) for one domain; probes and processes are cleaned up."""
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path / "ros_log"))
    made = []

    def make(domain: int, events: bool = False):
        probe = Probe(domain, events=events)
        made.append(probe)
        return ros_env(domain, tmp_path / "ros_log"), probe
    yield make
    for p in made:
        p.close()


def sim_proc(env, tmp_path, *params, ns=None):
    argv = [exe("walker_sim"), "--ros-args"]
    for p in params:
        argv += ["-p", p]
    if ns:
        argv += ["-r", f"__ns:={ns}"]
    return Proc(argv, env, tmp_path / "walker_sim.log")


def controller_proc(env, tmp_path, *params, ns=None, log="walker_dp_controller.log"):
    argv = [exe("walker_dp_controller"), "--ros-args"]
    for p in params:
        argv += ["-p", p]
    if ns:
        argv += ["-r", f"__ns:={ns}"]
    return Proc(argv, env, tmp_path / log)


def switch_top(w: Walker, policy, after: int, state=lambda top: (joint(top, "stance_pitch", "velocity"),),
               previous=None):
    """Index of the first TOP (from ``after``) answered with ``policy``'s step angle and torque at
    that TOP's ``state(top)`` (default: the planar walker's pitch rate).

    A TOP whose command has not reached the probe yet ends the search (None: not known yet), unless
    a later TOP's command has arrived: step_command is one ordered stream, so that one never will
    (a controller that was down).  With ``previous`` (the policy switched from), a TOP at which both
    policies give the same actions says nothing and is passed over: the index returned is the first
    TOP that only ``policy`` answers that way, and every TOP before it is ``previous``'s answer."""
    by_stamp = {stamp_ns(c): c for c in w.cmds}
    newest = max(by_stamp, default=-1)
    for i in range(after, len(w.tops)):
        c = by_stamp.get(stamp_ns(w.tops[i]))
        if c is None:
            if stamp_ns(w.tops[i]) > newest:
                return None
            continue
        phi, tau = policy.action(*state(w.tops[i]))[:2]
        if previous is not None and all(math.isclose(a, b, abs_tol=1e-12) for a, b in
                                        zip(previous.action(*state(w.tops[i]))[:2], (phi, tau))):
            continue
        if math.isclose(joint(c, "hip_pitch"), phi, abs_tol=1e-12) and \
                math.isclose(joint(c, "stance_pitch", "effort"), tau, abs_tol=1e-12):
            return i
    return None


def answered_tops(w: Walker, ctl) -> list:
    """(index, TOP, its command) for every TOP, after waiting until every TOP but the last has its
    command (the probe may still hold commands in its queue when the processes stop; the last
    one may still be on its way).  Fails with the unanswered indices and the controller's log."""
    try:
        w.probe.wait_for(lambda: {stamp_ns(t) for t in w.tops[:-1]} <= {stamp_ns(c) for c in w.cmds},
                         10, "the commands of every TOP but the last")
    except AssertionError:
        have = {stamp_ns(c) for c in w.cmds}
        raise AssertionError(([i for i, t in enumerate(w.tops) if stamp_ns(t) not in have],
                              len(w.tops), len(w.cmds), ctl.output()[-1500:]))
    cmd_of = {stamp_ns(c): c for c in w.cmds}
    return [(i, top, cmd_of[stamp_ns(top)]) for i, top in enumerate(w.tops) if stamp_ns(top) in cmd_of]


def settled_within(rates, start: int, target: float, steps: int = 10, hold: int = 3) -> bool:
    """The TOP rate is within TOL of ``target`` from some TOP <= start + steps for ``hold`` TOPs more."""
    for j in range(start, start + steps + 1):
        window = rates[j:j + hold + 1]
        if len(window) == hold + 1 and all(abs(r - target) <= TOL for r in window):
            return True
    return False


def test_lockstep_reaches_commanded_speeds(ros, tmp_path):
    """From standing, then after each cmd_vel, TOP velocity within 0.03 rad/s in 10 steps."""
    env, probe = ros(60)
    w = Walker(probe)
    first, *rest = [LIB.by_v(v) for v in (2.5, 0.75, 5.0, 1.0)]
    with sim_proc(env, tmp_path, "real_time_factor:=0.0") as sim:
        # lockstep waits at TOP 0 for a controller; the probe sees every TOP and command
        # because it is connected first and the controller waits for it (its "recorder")
        probe.wait_for(lambda: w.tops, 30, "TOP 0", [sim])
        with controller_proc(env, tmp_path, "wait_for_subscribers:=1",
                             f"initial_speed:={first.equilibrium['forward_speed']!r}") as ctl:
            procs = [sim, ctl]
            probe.wait_for(lambda: w.cmd_vel.get_subscription_count() > 0, 30, "controller", procs)
            probe.wait_for(lambda: len(w.tops) >= 14, 60, "14 TOPs from standing", procs)
            assert w.rates()[0] == 0.0                       # started from standing
            assert settled_within(w.rates(), 0, first.equilibrium["top_pitch_rate"])
            for pol in rest:
                seen = len(w.tops)
                w.send_speed(pol.equilibrium["forward_speed"])
                probe.wait_for(lambda: switch_top(w, pol, seen) is not None, 30,
                               f"the switch to v={pol.v}", procs)
                s = switch_top(w, pol, seen)
                probe.wait_for(lambda: len(w.tops) >= s + 14, 60, "14 TOPs after the switch", procs)
                target = pol.equilibrium["top_pitch_rate"]
                assert settled_within(w.rates(), s, target), \
                    f"v={pol.v}: TOP rates {w.rates()[s:s + 14]} vs {target:.3f}"
                msg = json.loads(w.active[-1].data)
                assert msg["v"] == pol.v and math.isclose(msg["top_pitch_rate"], target)
                assert math.isclose(msg["commanded_speed"], pol.equilibrium["forward_speed"])
            st = w.last_status()
            assert st["state"] == "walking" and st["commands_rejected"] == "0"
            assert sim.stop() == 0 and ctl.stop() == 0
    # one command per TOP, stamped with the TOP's stamp and carrying its step index
    probe.wait_for(lambda: {stamp_ns(c) for c in w.cmds} <= {stamp_ns(t) for t in w.tops}, 10,
                   "every command's TOP")
    tops = {stamp_ns(t): int(joint(t, "step_index")) for t in w.tops}
    stamps = [stamp_ns(c) for c in w.cmds]
    assert len(stamps) == len(set(stamps)) >= len(tops) - 1
    assert all(tops[stamp_ns(c)] == int(joint(c, "step_index")) for c in w.cmds)
    assert sorted(tops.values()) == list(range(len(tops)))


def test_bad_cmd_vel_is_ignored_or_clamped(ros, tmp_path):
    """NaN and inf are ignored, huge and negative speeds clamped; the controller carries on."""
    env, probe = ros(61)
    w = Walker(probe)
    lo, hi = LIB.policies[0], LIB.policies[-1]
    with sim_proc(env, tmp_path, "real_time_factor:=0.0", "lockstep_max_factor:=20.0") as sim, \
            controller_proc(env, tmp_path, "initial_speed:=1.0", "wait_for_subscribers:=1") as ctl:
        procs = [sim, ctl]
        probe.wait_for(lambda: w.active and w.cmd_vel.get_subscription_count() > 0, 30,
                       "the controller", procs)
        n_before = len(w.active)
        for bad in (math.nan, math.inf, -math.inf):
            w.send_speed(bad)
        probe.wait_for(lambda: "not finite" in ctl.output(), 10, "the warning", procs)
        w.send_speed(1e308)
        probe.wait_for(lambda: json.loads(w.active[-1].data)["index"] == len(LIB.policies) - 1,
                       10, "the clamp to the fastest policy", procs)
        # NaN and inf changed nothing: the one new active_policy is the huge speed's
        assert len(w.active) == n_before + 1
        assert json.loads(w.active[-1].data)["commanded_speed"] == 1e308
        assert "above the fastest policy" in ctl.output()
        w.send_speed(-1.0)
        probe.wait_for(lambda: json.loads(w.active[-1].data)["index"] == 0, 10,
                       "the clamp to the slowest policy", procs)
        assert json.loads(w.active[-1].data)["v"] == lo.v
        # still walking, on the slowest policy
        s = len(w.tops)
        probe.wait_for(lambda: len(w.tops) >= s + 14, 60, "TOPs on the slowest policy", procs)
        assert settled_within(w.rates(), s, lo.equilibrium["top_pitch_rate"])
        assert hi.v == json.loads(w.active[-2].data)["v"]
        assert ctl.alive() and sim.alive()
        assert ctl.stop() == 0 and sim.stop() == 0


def test_malformed_step_commands_are_ignored(ros, tmp_path):
    """Bad commands: warned, counted on status, ignored; the last good command stays in force."""
    env, probe = ros(62)
    w = Walker(probe)
    with sim_proc(env, tmp_path, "real_time_factor:=0.0", "command_timeout:=0.3") as sim:
        procs = [sim]
        probe.wait_for(lambda: w.tops and w.status, 30, "TOP 0", procs)
        top0 = w.tops[-1]
        n = wire.STEP_COMMAND_JOINTS
        bad = [
            (("stance_pitch",), (0.0,), (0.4,), "no hip_pitch"),
            (n, (math.nan, 0, 0, 0, 0), (0, 0.4, 0, 0, 0), "not finite"),
            (n, (0.5, 0, 0, 0), (0, 0.4, 0, 0, 0), "entries"),
            (n, (1.5, 0, 0, 0, 0), (0, 0.4, 0, 0, 0), "step_angle must be in"),
            (n, (0.5, 0, 0, 0, 0), (0, 5.0, 0, 0, 0), "ankle_torque must be in"),
            (n, (0.5, 0, 0.2, 0, 0), (0, 0.4, 0, 0, 0), "hip_roll"),
            (n, (0.5, 0, 0, 0, 7), (0, 0.4, 0, 0, 0), "step_index 7"),
        ]
        for i, (names, pos, eff, reason) in enumerate(bad, start=1):
            w.command(top0, names, pos, eff)
            st = w.wait_status(lambda s, i=i: int(s["commands_rejected"]) >= i,
                               f"rejection {i} ({reason})", procs)
            assert reason in st["last_rejection"], st["last_rejection"]
        # an unknown stamp
        m = JointState(name=list(n), position=[0.5, 0, 0, 0, 0], effort=[0, 0.4, 0, 0, 0])
        m.header.stamp.sec = 12345
        w.step_pub.publish(m)
        st = w.wait_status(lambda s: int(s["commands_rejected"]) >= len(bad) + 1, "stamp", procs)
        assert "answers no TOP" in st["last_rejection"]
        # lockstep: nothing was applied, so the sim still waits at TOP 0
        assert len(w.tops) == 1 and st["step"] == "0" and st["state"] == "standing"
        # a good command starts the walk
        w.good(top0, 0.5, 0.4)
        probe.wait_for(lambda: len(w.tops) >= 2, 20, "TOP 1", procs)
        top1 = w.tops[1]
        assert joint(top1, "step_index") == 1.0 and stamp_ns(top1) > stamp_ns(top0)
        # a bad answer to TOP 1 is ignored; after command_timeout the last good one applies
        w.command(top1, n, (0.5, 0, 0, 0, 1), (0, math.inf, 0, 0, 0))
        probe.wait_for(lambda: len(w.tops) >= 3, 20, "TOP 2 after the timeout", procs)
        st = w.wait_status(lambda s: int(s["command_timeouts"]) >= 1, "the timeout", procs)
        assert st["step_angle"] == "0.500000" and st["ankle_torque"] == "0.400000"
        assert "applying the last command" in sim.output()
        assert "malformed step_command ignored" in sim.output()
        assert sim.alive()
        assert sim.stop() == 0


def test_fall_is_reported_and_reset_recovers(ros, tmp_path):
    """A negative torque from standing falls back: status ERROR; ~/reset stands it up again.

    Runs in a namespace, so the remapping of every name is checked too.
    """
    env, probe = ros(63)
    w = Walker(probe, ns="/w1")
    with sim_proc(env, tmp_path, "real_time_factor:=0.0", ns="/w1") as sim:
        procs = [sim]
        probe.wait_for(lambda: w.tops and w.status, 30, "TOP 0 on /w1/top", procs)
        top0 = w.tops[-1]
        w.good(top0, 0.3, -0.5)
        st = w.wait_status(lambda s: s["fallen"] == "true", "the fall", procs)
        assert st["state"] == "fallen" and st["fall_reason"] == "fell_back"
        assert w.status[-1].level == DiagnosticStatus.ERROR
        assert "fell_back" in w.status[-1].message
        # no stepping while fallen: a command is refused
        w.good(top0)
        st = w.wait_status(lambda s: int(s["commands_rejected"]) >= 1, "the refusal", procs)
        assert "fallen" in st["last_rejection"] and len(w.tops) == 1
        res = probe.call(Trigger, "/w1/walker_sim/reset", Trigger.Request())
        assert res.success, res.message
        st = w.wait_status(lambda s: s["state"] == "standing", "standing after reset", procs)
        assert st["fallen"] == "false" and st["step"] == "0"
        assert w.status[-1].level == DiagnosticStatus.WARN
        probe.wait_for(lambda: len(w.tops) >= 2, 10, "the new TOP 0", procs)
        new0 = w.tops[-1]
        assert joint(new0, "step_index") == 0.0 and joint(new0, "stance_pitch", "velocity") == 0.0
        assert stamp_ns(new0) > stamp_ns(top0)            # sim time stays monotonic
        w.good(new0, 0.5, 0.4)
        probe.wait_for(lambda: len(w.tops) >= 3, 20, "walking again", procs)
        st = w.wait_status(lambda s: s["state"] == "walking", "walking", procs)
        assert st["fallen"] == "false"
        assert sim.stop() == 0
        assert w.wait_status(lambda s: s["state"] == "stopped", "the final status", [])


def test_runtime_parameters_are_checked(ros, tmp_path):
    """Out-of-range or read-only parameter sets are rejected; valid ones take effect."""
    env, probe = ros(64)
    w = Walker(probe)
    with sim_proc(env, tmp_path) as sim, controller_proc(env, tmp_path) as ctl:
        procs = [sim, ctl]
        w.wait_status(lambda s: "real_time_factor" in s, "status", procs)
        for name, value in (("real_time_factor", 500.0), ("real_time_factor", -1.0),
                            ("initial_pitch_rate", 5.0), ("command_timeout", 0.0),
                            ("model", "torso"), ("marker_rate", 10.0),
                            ("real_time_factor", "fast")):
            (res,) = probe.set_parameters("/walker_sim", {name: value})
            assert not res.successful, f"{name}={value!r} was accepted"
        (res,) = probe.set_parameters("/walker_dp_controller", {"policy_dir": "/elsewhere"})
        assert not res.successful
        (res,) = probe.set_parameters("/walker_dp_controller", {"initial_speed": 2.0})
        assert not res.successful
        (res,) = probe.set_parameters("/walker_sim", {"real_time_factor": 2.0})
        assert res.successful, res.reason
        w.wait_status(lambda s: s["real_time_factor"] == "2.0", "the new factor on status", procs)
        assert sim.alive() and ctl.alive()
        assert sim.stop() == 0 and ctl.stop() == 0


def test_bad_start_parameters_exit_with_a_message(tmp_path):
    """A bad policy_dir, a corrupt policy file or an out-of-range parameter: non-zero exit."""
    env = ros_env(65, tmp_path)
    with controller_proc(env, tmp_path, f"policy_dir:={tmp_path / 'nowhere'}") as ctl:
        assert ctl.wait_exit(30) == 1
    assert "cannot start" in ctl.output() and "no policy index" in ctl.output()

    broken = tmp_path / "broken"
    shutil.copytree(default_policy_dir("planar"), broken)
    victim = sorted(broken.glob("*.npz"))[3]
    victim.write_bytes(victim.read_bytes()[:200])
    with controller_proc(env, tmp_path, f"policy_dir:={broken}", log="ctl2.log") as ctl:
        assert ctl.wait_exit(30) == 1
    assert victim.name in ctl.output() and "SHA-256" in ctl.output()

    with Proc([exe("walker_sim"), "--ros-args", "-p", "initial_pitch_rate:=5.0"], env,
              tmp_path / "sim.log") as sim:
        assert sim.wait_exit(30) == 2
    assert "cannot start" in sim.output() and "initial_pitch_rate" in sim.output()
    with Proc([exe("walker_sim"), "--ros-args", "-p", "real_time_factor:=0"], env,
              tmp_path / "sim2.log") as sim:
        assert sim.wait_exit(30) == 2
    assert "decimal point" in sim.output()


def test_real_time_publishes_hip_state_and_clock(ros, tmp_path):
    """Paced mode: hip_state and /clock every 1 ms of sim time, stamps = sim time, from standing."""
    env, probe = ros(66)
    from rosgraph_msgs.msg import Clock
    hips = probe.collect(JointState, "hip_state", qos_profile("hip_state"))
    clocks = probe.collect(Clock, "/clock", qos_profile("/clock"))
    w = Walker(probe)
    with sim_proc(env, tmp_path) as sim, controller_proc(env, tmp_path) as ctl:
        procs = [sim, ctl]
        probe.wait_for(lambda: len(w.tops) >= 3, 30, "three TOPs in real time", procs)
        # the probe takes the 1 kHz stream in order: under load it lags behind the TOPs, so wait
        # until the hip states it has taken show the walk (the hip ahead of the first foot)
        probe.wait_for(lambda: len(hips) >= 500 and len(clocks) >= 500 and joint(hips[-1], "hip_x") > 0.0,
                       30, "500 messages, the last with the hip ahead of the first foot", procs)
    h = hips[-400:]
    stamps = [stamp_ns(m) for m in h]
    assert all(b - a == 1_000_000 for a, b in zip(stamps, stamps[1:]))
    assert list(h[-1].name) == list(wire.HIP_STATE_JOINTS)
    assert all(len(m.position) == len(m.velocity) == len(m.effort) == 4 for m in h)
    # the hip rides on a 1 m leg, at most half a radian from vertical
    assert all(math.cos(0.5) < joint(m, "hip_z") <= 1.0 for m in h)
    assert joint(h[-1], "hip_x") > 0.0
    c = [m.clock.sec * 1_000_000_000 + m.clock.nanosec for m in clocks[-400:]]
    assert all(b - a == 1_000_000 for a, b in zip(c, c[1:]))


@pytest.mark.parametrize("domain, params, speed_of", [
    (72, ("controller_type:=gain_scheduled",), lambda lib: lib.by_v(2.5).equilibrium["forward_speed"]),
    pytest.param(73, ("controller_type:=lqr",), lambda lib: lib.by_v(2.5).equilibrium["forward_speed"],
                 marks=pytest.mark.slow),
    pytest.param(74, ("speed_mode:=blend",), lambda lib: 0.5 * (lib.by_v(2.5).equilibrium["forward_speed"]
                                                               + lib.by_v(3.0).equilibrium["forward_speed"]),
                 marks=pytest.mark.slow),
])
def test_controller_types_and_speed_blending_reach_the_command(ros, tmp_path, domain, params, speed_of):
    """controller_type / speed_mode across processes: the walker settles where the law says."""
    from walker_dp_controller.control_laws import LawFactory
    from walker_dp_controller.ros_msgs import choose_policy
    env, probe = ros(domain)
    w = Walker(probe)
    speed = speed_of(LIB)
    kind = params[0].split(":=")[1] if params[0].startswith("controller_type") else "dp"
    mode = "blend" if "speed_mode:=blend" in params else "nearest"
    law = LawFactory(LIB, kind, mode).law_for(choose_policy(LIB, speed).index, speed)
    target = law.equilibrium["top_pitch_rate"]
    with sim_proc(env, tmp_path, "real_time_factor:=0.0") as sim:
        probe.wait_for(lambda: w.tops, 30, "TOP 0", [sim])
        with controller_proc(env, tmp_path, "wait_for_subscribers:=1", f"initial_speed:={speed!r}",
                             *params) as ctl:
            procs = [sim, ctl]
            probe.wait_for(lambda: len(w.tops) >= 16, 60, "16 TOPs from standing", procs)
            assert settled_within(w.rates(), 0, target, steps=12), (w.rates(), target)
            body = json.loads(w.active[-1].data)
            assert math.isclose(body["top_pitch_rate"], target)
            if mode == "blend":   # tracks the commanded speed itself, not the nearest policy's
                assert body["forward_speed"] == pytest.approx(speed, rel=0.03)
                assert not any(math.isclose(body["forward_speed"], s) for s in LIB.speeds)
                # a new speed while walking: its blend is solved beside the TOP answers, which go
                # on with the law in force until it is ready (no TOP goes unanswered)
                other = 0.5 * (LIB.by_v(1.0).equilibrium["forward_speed"] + LIB.by_v(1.5).equilibrium["forward_speed"])
                seen = len(w.tops)
                w.send_speed(other)
                probe.wait_for(lambda: json.loads(w.active[-1].data)["commanded_speed"] == other, 60,
                               "active_policy of the new blend", procs)
                assert json.loads(w.active[-1].data)["forward_speed"] == pytest.approx(other, rel=0.03)
                probe.wait_for(lambda: len(w.tops) >= seen + 4, 60, "4 TOPs after the new speed", procs)
                probe.wait_for(lambda: {stamp_ns(t) for t in w.tops[:-1]} <= {stamp_ns(c) for c in w.cmds},
                               30, "a command for every TOP but the last", procs)
            assert sim.stop() == 0 and ctl.stop() == 0


def test_blend_needs_the_dp_tables(tmp_path):
    """speed_mode:=blend with a linear law is a configuration error: exit 1 with a message."""
    env = ros_env(75, tmp_path / "ros_log")
    p = subprocess.run([exe("walker_dp_controller"), "--ros-args", "-p", "controller_type:=lqr",
                        "-p", "speed_mode:=blend"], env=env, capture_output=True, text=True, timeout=60)
    assert p.returncode == 1
    assert "only available with controller_type 'dp'" in p.stdout + p.stderr


@pytest.mark.slow
def test_walk_stop_stand_walk_across_processes(ros, tmp_path):
    """cmd_vel 0 stops the walker (one stopping step, then the 1 ms standing law that the
    controller hands over on stand_law), it stands 60 s of sim time, and walks again."""
    env, probe = ros(76)
    w = Walker(probe)
    fast, target = LIB.by_v(10.0), LIB.by_v(2.5)
    with sim_proc(env, tmp_path, "real_time_factor:=0.0", "status_rate:=20.0") as sim:
        probe.wait_for(lambda: w.tops, 30, "TOP 0", [sim])
        with controller_proc(env, tmp_path, "wait_for_subscribers:=1",
                             f"initial_speed:={fast.equilibrium['forward_speed']!r}") as ctl:
            procs = [sim, ctl]
            probe.wait_for(lambda: len(w.tops) >= 15, 60, "15 TOPs at v = 10", procs)
            w.send_speed(0.0)
            st = w.wait_status(lambda s: s.get("state") == "balancing", "the standing law", procs, 30)
            stop_top = stamp_ns(w.tops[-1]) * 1e-9        # the TOP that got the stopping step
            n_tops = len(w.tops)

            def at_rest(s):
                return (s.get("state") == "balancing" and abs(float(s["stance_pitch"])) < 0.02
                        and abs(float(s["stance_pitch_rate"])) < 0.02)
            st = w.wait_status(at_rest, "at rest", procs, 30)
            rest_t = float(st["sim_time"])
            assert rest_t - stop_top <= 5.0                 # at rest within 5 s of the stop
            st = w.wait_status(lambda s: float(s["sim_time"]) >= rest_t + 60.0, "60 s standing",
                               procs, 120)
            standing = [status_values(m) for m in w.status]
            standing = [s for s in standing if rest_t <= float(s["sim_time"]) <= rest_t + 60.0]
            assert len(standing) > 1000 and all(at_rest(s) for s in standing)
            assert len(w.tops) == n_tops                    # no TOPs while standing
            w.send_speed(target.equilibrium["forward_speed"])
            probe.wait_for(lambda: len(w.tops) >= n_tops + 14, 60, "14 TOPs walking again", procs)
            assert settled_within(w.rates(), n_tops, target.equilibrium["top_pitch_rate"])
            assert w.last_status()["fallen"] == "false"
            assert sim.stop() == 0 and ctl.stop() == 0


@pytest.mark.slow
def test_stops_from_every_library_speed_across_processes(ros, tmp_path):
    """For each of the 15 policies in turn: walk from standing, cmd_vel 0, at rest within 5 s."""
    env, probe = ros(77)
    w = Walker(probe)

    def at_rest(s):
        return (s.get("state") == "balancing" and abs(float(s["stance_pitch"])) < 0.02
                and abs(float(s["stance_pitch_rate"])) < 0.02)

    with sim_proc(env, tmp_path, "real_time_factor:=0.0", "status_rate:=20.0") as sim:
        probe.wait_for(lambda: w.tops, 30, "TOP 0", [sim])
        first = LIB.policies[0]
        with controller_proc(env, tmp_path, "wait_for_subscribers:=1",
                             f"initial_speed:={first.equilibrium['forward_speed']!r}") as ctl:
            procs = [sim, ctl]
            for k, pol in enumerate(LIB.policies):
                n = len(w.tops)
                if k:
                    w.send_speed(pol.equilibrium["forward_speed"])   # start from standing
                probe.wait_for(lambda: len(w.tops) >= n + 8, 60, f"8 TOPs at v={pol.v}", procs)
                w.send_speed(0.0)
                w.wait_status(lambda s: s.get("state") == "balancing", f"stop from v={pol.v}", procs, 30)
                stop_t = stamp_ns(w.tops[-1]) * 1e-9
                st = w.wait_status(at_rest, f"at rest after v={pol.v}", procs, 30)
                assert float(st["sim_time"]) - stop_t <= 5.0, pol.v
                assert st["fallen"] == "false"
            assert sim.stop() == 0 and ctl.stop() == 0
