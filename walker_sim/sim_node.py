"""walker_sim: the 1 ms simulator core as a ROS 2 node.

A thin adapter over :class:`walker_sim.simulator.Simulator`: it reads its
parameters once, publishes the walker's state, answers ``~/reset``, and owns
the timing.  The simulation runs in its own thread; the main thread runs the
executor (the ``step_command`` subscription, the reset service and the
parameter services).  Everything that touches the simulator or publishes
holds one lock, so the callbacks and the loop never interleave.  The
decisions (the pacing deadlines, which command answers a TOP, the start gate,
the status texts, the markers) are the pure classes of
:mod:`walker_sim.sim_schedule`; the body's entry names come from its registry
line (:class:`walker_sim.walkers.RosFields`), what it can do (terrain,
standing) from its simulator hooks.

Timing (``real_time_factor``): paced (``> 0``), each 1 ms boundary published at its
absolute wall deadline, the tick leading to it computed ahead; or lockstep (``= 0``),
as fast as possible but waiting at each TOP for its step_command.  See
``docs/ros_interface.md`` for the timing, topics, parameters and services.
"""
from __future__ import annotations

import json
import sys
import math
import threading
import time
from functools import partial

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Vector3Stamped
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from . import perturbations as pert
from . import ros_msgs, walkers
from .ros_common import declare, qos_profile, run_node, subscribed_to_all
from .sim_schedule import LEVEL, STALE, Pacer, StartGate, TopAnswers, markers_for, status_message
from .simulator import TICK_NS, simulator_class, simulator_for
from .standing_table import StandTable, TorqueTable

_LEVEL = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR}

# The loop thread and the executor share the GIL: a short switch interval lets a
# step_command callback run within ~0.2 ms instead of up to the default 5 ms.
SWITCH_INTERVAL_S = 0.0002
PUSH_LIMIT = 10.0              # N s: larger pushes are refused as malformed
_RT_MARGIN_NS = 200_000        # wall time kept to finish a tick after waiting for a command


class ConfigError(Exception):
    """A parameter value the node cannot start with; the text says which and why."""


class SimNode(Node):
    """The walker simulator node; ``start()`` runs the loop thread, ``stop()`` ends it."""

    def __init__(self, *, node_name: str = "walker_sim", wall_clock=time.monotonic_ns, **kwargs):
        super().__init__(node_name, **kwargs)
        self.model = declare(self, "model", "planar", "walker model to simulate: planar (compass "
                             "gait), torso (with a torso) or roll (3D compass gait with roll)",
                             read_only=True, choices=walkers.bodies())
        if self.model not in walkers.bodies():
            raise ConfigError(f"model {self.model!r} is not supported; "
                              f"available: {', '.join(walkers.bodies())}")
        self.fields = walkers.ros_fields(self.model)       # the body's ROS entries
        self.hooks = simulator_class(self.model).hooks_class     # what the body can do
        p = self.hooks.params_type()
        self._declare(p)
        g = self.get_parameter
        self.perturbations = self._read_perturbations()
        p = self.perturbations.sim_params(p)      # model mismatch: the simulated walker
        self._rtf = g("real_time_factor").value
        self._lockstep_max = g("lockstep_max_factor").value
        self._initial_rate = g("initial_pitch_rate").value
        self._timeout_ns = int(g("command_timeout").value * 1e9)
        self._status_period_ns = int(round(1e9 / g("status_rate").value))
        marker_rate = g("marker_rate").value
        self._marker_period_ns = int(round(1e9 / marker_rate)) if marker_rate > 0 else 0
        self._wait_for = g("wait_for_subscribers").value
        self._initial = {n: g(n).value for n in self.fields.initial}   # TOP 0 beyond the rate
        terrain = self.perturbations.terrain
        self.sim = simulator_for(self.model, p, initial_pitch_rate=self._initial_rate,
                                 terrain=None if terrain.is_flat else terrain, **self._initial)
        self._push_phase = g("push_phase").value
        self._now = wall_clock

        self._pubs = tuple(self.create_publisher(msg_type, topic, qos_profile(topic)) for msg_type, topic in (
            (JointState, "hip_state"), (Clock, "/clock"), (JointState, "top"),
            (DiagnosticStatus, "status"), (MarkerArray, "markers"), (String, "perturbations")))
        (self._pub_hip, self._pub_clock, self._pub_top, self._pub_status, self._pub_markers,
         self._pub_pert) = self._pubs
        self.counts = {pub.topic_name: 0 for pub in self._pubs}
        # rclpy's topic_name takes the publisher's handle each time: 4 us a publish at 2 kHz
        self._topic_of = {pub: pub.topic_name for pub in self._pubs}
        self.create_subscription(JointState, "step_command", self._on_step_command,
                                 qos_profile("step_command"))
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_subscription(Vector3Stamped, "push", self._on_push, qos_profile("push"))
        self._pushes = 0                 # pushes applied
        if self.hooks.can_stand:
            # the 1 ms standing law, handed over by the controller (latched)
            # raw: the EventsExecutor's conversion of this nested message type to Python
            # failed now and then ("Unable to convert call argument"); bytes always arrive
            self.create_subscription(Float64MultiArray, "stand_law", self._on_stand_law,
                                     qos_profile("stand_law"), raw=True)
        self._stand_law = None
        self._start_requested = False
        # ranges, types and read_only are enforced by rclpy from the descriptors
        self.add_post_set_parameters_callback(self._apply_parameters)

        self._hip_cdr = ros_msgs.JointStateCdr(self.fields.hip_joints)
        self._top_msg = JointState()
        self._status_msg = DiagnosticStatus(name=self.get_fully_qualified_name(),
                                            hardware_id=f"dp_walker/{self.model}")
        self._markers = self._make_markers()

        self._cond = threading.Condition()
        self._stop = False
        self.failed = False              # the loop thread died (it logged why)
        self._thread: threading.Thread | None = None
        self._episode = 0
        self._base_ns = 0                # node sim time of the episode's t = 0
        self._last_boundary_ns = 0       # node sim time of the last published boundary
        self._pacer = Pacer()
        self._state = ""
        self._answers = TopAnswers()
        self._status_dirty = False
        self._status_wall_ns = 0
        self._next_status_ns = 0
        self._next_marker_ns = 0

    # -- parameters -------------------------------------------------------------
    def _declare(self, p) -> None:
        d = partial(declare, self)
        d("real_time_factor", 1.0, "sim seconds per wall second; 1.0 = paced to the wall clock, "
          "0.0 = lockstep, as fast as possible, waiting at each TOP for its command", 0.0, 100.0)
        d("lockstep_max_factor", 0.0, "lockstep only: the most sim seconds per wall second (0 = no "
          "limit); a limit keeps a recorder on a small machine from falling behind", 0.0, 1000.0)
        d("initial_pitch_rate", 0.0, "stance pitch rate (rad/s) at the first TOP after start and "
          "after each reset; 0 = start from standing", 0.0, p.max_pitch_rate)
        d("command_timeout", 1.0, "s of wall time to wait for the step_command answering a TOP "
          "(lockstep: then apply the last good command; paced: then warn)", 0.01, 60.0)
        ro = partial(d, read_only=True)
        ro("status_rate", 5.0, "Hz of sim time at which status is published (also on every "
           "change)", 0.1, 100.0)
        ro("marker_rate", 30.0, "Hz of sim time at which markers are published; 0 = none", 0.0, 100.0)
        ro("wait_for_subscribers", 0, "publish nothing until this many other nodes each subscribe "
           "to every topic the sim publishes (1: a recorder), so that they get every message", 0, 100)
        # perturbations: all read-only, recorded on `perturbations` (terrain: the walkers whose hooks take it)
        ro("seed", 0, "seed of the random terrain and of the TOP noise (independent streams)",
           0, 2**31 - 1)
        ro("terrain_amplitude", 0.0, "m: seeded random terrain, each step's foothold height change "
           "uniform in [-a, a]; 0 = flat ground (the paper); models planar, torso, torso-vertical and "
           "roll (the TOP stays over the stance foot, at its own height)", 0.0, 0.2)
        ro("top_noise", 0.0, "rad/s: std of the seeded Gaussian noise added to the TOP pitch rate "
           "published on top (what the controller sees)", 0.0, 1.0)
        ro("mass_scale", 1.0, "simulated mass / nominal, hip and torso masses alike (the "
           "controller keeps its tables)", 0.1, 10.0)
        ro("leg_length_scale", 1.0, "simulated leg length / nominal", 0.5, 2.0)
        ro("torque_limit_scale", 1.0, "simulated ankle-torque limit / nominal; commanded torques "
           "saturate at it", 0.0, 10.0)
        ro("push_phase", -1.0, "pushes stamped 0: -1 = at once; f in [0, 1) = when the stance "
           "angle reaches f of its touchdown angle in the coming step", -1.0, 0.999)
        # the walker with roll: its TOP 0 state besides the pitch rate
        d("initial_roll", 0.0, "model roll: stance roll (rad, + = hip right of the foot) at TOP 0 "
          "after start and each reset", -0.25, 0.25)
        d("initial_roll_rate", 0.0, "model roll: roll rate (rad/s) at TOP 0 after start and each "
          "reset", -0.5, 0.5)

    def _read_perturbations(self) -> pert.Perturbations:
        """The run's perturbations from the parameters; ConfigError if they cannot be used."""
        def g(name):
            return self.get_parameter(name).value
        if not self.fields.initial and (g("initial_roll") or g("initial_roll_rate")):
            raise ConfigError("initial_roll and initial_roll_rate are for model roll only")
        terrain = g("terrain_amplitude")
        if not self.hooks.terrain and terrain != 0.0:
            raise ConfigError(f"terrain_amplitude is not available for the {self.model} model: its "
                              f"touchdown guard assumes flat ground; leave it 0 or use model planar, torso, "
                              f"torso-vertical or roll")
        try:
            mismatch = pert.ModelMismatch(g("mass_scale"), g("leg_length_scale"),
                                          max(g("torque_limit_scale"), 1e-9))
            return pert.Perturbations.from_seed(int(g("seed")), terrain, g("top_noise"), mismatch)
        except ValueError as e:
            raise ConfigError(f"perturbation parameters: {e}") from None

    def _apply_parameters(self, params) -> None:
        with self._cond:
            for prm in params:
                if prm.name == "real_time_factor":
                    self._rtf = prm.value
                    self._pacer.restart()
                elif prm.name == "lockstep_max_factor":
                    self._lockstep_max = prm.value
                    self._pacer.restart()
                elif prm.name == "initial_pitch_rate":
                    self._initial_rate = prm.value
                elif prm.name in self._initial:
                    self._initial[prm.name] = prm.value
                elif prm.name == "command_timeout":
                    self._timeout_ns = int(prm.value * 1e9)
            self._cond.notify_all()

    # -- lifecycle ---------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="walker_sim_loop", daemon=True)
        self._thread.start()

    def stop(self, ack_timeout: float | None = None) -> None:
        """End the loop, publish a final status (state 'stopped') and let it be delivered.

        Waits until every reliable subscriber has acknowledged everything sent,
        at most ``ack_timeout`` s: by default 10 s when the node was told to
        wait for subscribers (a recorder must get everything), else 0.5 s.
        (Acknowledgements come with the publishers' heartbeats, every few seconds.)
        """
        if ack_timeout is None:
            ack_timeout = 10.0 if self._wait_for else 0.5
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        with self._cond:
            if not self._state:      # never started (waiting for a recorder): nothing to report
                return
            self._set_state("stopped")   # the totals
        self._await_acks(ack_timeout)

    # -- time -----------------------------------------------------------------------
    @property
    def sim_time_ns(self) -> int:
        return self._base_ns + self.sim.time_ns

    # -- callbacks (executor thread) ------------------------------------------------
    def _on_stand_law(self, data: bytes) -> None:
        from rclpy.serialization import deserialize_message
        try:
            msg = deserialize_message(data, Float64MultiArray)
        except Exception as e:  # noqa: BLE001 - any undecodable payload is refused the same way
            with self._cond:
                self._reject(f"stand_law ignored: undecodable ({e})")
            return
        dims = [(d.label, d.size, d.stride) for d in msg.layout.dim]
        hooks = self.sim.hooks
        try:
            limits = hooks.stand_limits()
            axes, tables, transform = ros_msgs.parse_stand_law(dims, msg.layout.data_offset, msg.data,
                                                               limits, hooks.stand_grid)
            law = (TorqueTable(axes[0], axes[1], tables[0], limits[0]) if len(tables) == 1
                   else StandTable(axes, tables, limits, transform))
        except (ros_msgs.MessageError, ValueError) as e:
            with self._cond:
                self._reject(f"stand_law ignored: {e}")
            return
        with self._cond:
            self._stand_law = law
        self.get_logger().info(f"standing law received: {' x '.join(str(a.size) for a in axes)} table"
                               + (f" of {len(tables)} actions" if len(tables) > 1 else ""))

    def _on_step_command(self, msg: JointState) -> None:
        if ros_msgs.is_start_command(msg.name, msg.position):
            with self._cond:
                if self.sim.mode != "stand" and self._state != "stopping":
                    return self._reject("start ignored: the walker is not standing")
                self._start_requested = True   # released at the first tick at rest
                self._cond.notify_all()
            return
        stamp_ns = ros_msgs.join_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)
        try:
            cmd = ros_msgs.parse_step_command(stamp_ns, msg.name, msg.position, msg.effort,
                                              model=self.model)
        except ros_msgs.MessageError as e:
            with self._cond:
                self._reject(f"malformed step_command ignored: {e}")
            return
        with self._cond:
            self._offer(cmd)

    def _offer(self, cmd: ros_msgs.StepCommand) -> None:
        """Apply a well-formed command if it answers the latest TOP (lock held)."""
        sim = self.sim
        why = self._answers.vet(cmd, sim.step, self._base_ns, sim.fallen, self.hooks.can_stand,
                                self._stand_law is not None)
        if why == STALE:      # harmless, so not a warning
            self.get_logger().debug(f"stale step_command for {cmd.stamp_ns * 1e-9:.6f} s ignored")
            return
        if why is not None:
            return self._reject(why)
        action = (cmd.step_angle, cmd.ankle_torque) + cmd.extras(self.fields.command_extras)
        if not self.perturbations.mismatch.is_nominal:
            # the simulated ankle saturates at its (scaled) limit instead of refusing
            action = pert.saturate_action(cmd.step_angle, cmd.ankle_torque, sim.params) + action[2:]
        try:
            if cmd.stand:
                sim.request_stop(action[0], action[1], self._stand_law, *action[2:])
            else:
                sim.set_action(*action)
        except ValueError as e:
            return self._reject(f"step_command ignored, last good command kept: {e}")
        # late: paced, the sim had moved on with the previous action
        self._answers.accept(action, self._now(), late=self.sim_time_ns != self._answers.top_ns)
        want = "stopping" if cmd.stand else "walking"
        if self._state != want:
            self._set_state(want)
        self._cond.notify_all()

    def _on_push(self, msg: Vector3Stamped) -> None:
        """A horizontal impulse on the hip: x N s (+ forward), y N s (+ right; model roll only);
        stamp = sim time to apply, 0 = soon."""
        v = msg.vector
        stamp_ns = ros_msgs.join_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)
        with self._cond:
            lateral = self.sim.lateral_pushes
            if not all(math.isfinite(c) for c in (v.x, v.y, v.z)) or v.z != 0.0 or \
                    (v.y != 0.0 and not lateral):
                want = "z = 0 (x forward, y right, N s)" if lateral else "y = z = 0 (x = impulse N s)"
                return self._reject(f"push ignored: vector must be finite with {want}, "
                                    f"got ({v.x}, {v.y}, {v.z})")
            if math.hypot(v.x, v.y) > PUSH_LIMIT:
                return self._reject(f"push ignored: |impulse| {math.hypot(v.x, v.y):g} N s is above "
                                    f"{PUSH_LIMIT} N s")
            if self.sim.fallen:
                return self._reject("push ignored: the walker has fallen; call ~/reset")
            try:
                when = ({"at_time": max((stamp_ns - self._base_ns) * 1e-9, self.sim.time)} if stamp_ns
                        else {"at_phase": self._push_phase} if self._push_phase >= 0.0
                        else {"at_time": self.sim.time})
                self.sim.schedule_push(v.x, lateral=v.y, **when)
            except ValueError as e:
                return self._reject(f"push ignored: {e}")
            self._cond.notify_all()

    def _publish_perturbations(self, event: dict | None = None) -> None:
        """The run's perturbation settings (at each TOP 0) or one applied push, as JSON."""
        body = {"kind": "config", "model": self.model, "episode": self._episode,
                **self.perturbations.to_dict()} if event is None else {"kind": "push", **event}
        self._pub_pert.publish(String(data=json.dumps(body, sort_keys=True)))
        self._count(self._pub_pert)

    def _reject(self, reason: str) -> None:
        self._answers.reject(reason)
        self._status_dirty = True
        self.get_logger().warning(reason, throttle_duration_sec=1.0)

    def _on_reset(self, request, response):
        with self._cond:
            try:
                self._begin_episode(reset=True)
            except ValueError as e:   # initial pitch rate outside the sim's range
                response.success, response.message = False, str(e)
                return response
            self._cond.notify_all()
            response.success = True
            response.message = (f"reset to TOP 0 at sim time {self.sim_time_ns * 1e-9:.3f} s, "
                                f"pitch rate {self._initial_rate} rad/s")
        self.get_logger().info(response.message)
        return response

    # -- publishing (lock held) -----------------------------------------------------
    def _count(self, pub) -> None:
        self.counts[self._topic_of[pub]] += 1

    def _publish_boundary(self) -> None:
        t = self.sim_time_ns
        self._last_boundary_ns = t
        self._pub_clock.publish(ros_msgs.clock_cdr(t))
        self._count(self._pub_clock)
        hip = self.sim.hip_state()
        torque = 0.0 if self.sim.fallen else self.sim.ankle_torque
        pos, vel, eff = ros_msgs.hip_state_values(hip, torque)
        self._pub_hip.publish(self._hip_cdr.pack(t, pos, vel, eff))
        self._count(self._pub_hip)
        if self._marker_period_ns and t >= self._next_marker_ns:
            self._next_marker_ns = t + self._marker_period_ns
            self._publish_markers(hip, t)
        if t >= self._next_status_ns:
            self._publish_status()

    def _publish_top(self) -> None:
        t = self.sim_time_ns
        self._answers.new_top(t, self._now())
        rate = self.sim.last_top_rate
        if self.perturbations.noise.sigma > 0.0:
            rate = self.perturbations.observe(self.sim.step, rate, self.sim.params.max_pitch_rate)
        top = self.hooks.top_name           # (angle, rate) at TOP of the body's third entry
        names, pos, vel = ros_msgs.top_values(self.sim.step, rate, getattr(self.sim, top)
                                              if top else None, self.fields.top_joints)
        m = self._top_msg
        m.header.stamp = _stamp(t)
        m.name, m.position, m.velocity = list(names), pos, vel
        self._pub_top.publish(m)
        self._count(self._pub_top)

    def _set_state(self, state: str) -> None:
        self._state = state
        self._publish_status()

    def _publish_status(self) -> None:
        sim = self.sim
        t = self.sim_time_ns
        self._next_status_ns = t + self._status_period_ns
        self._status_wall_ns = self._now()
        self._status_dirty = False
        self._count(self._pub_status)     # this message counts itself
        m = self._status_msg
        m.level = _LEVEL[LEVEL[self._state]]
        m.message = status_message(self._state, sim.fall_reason, sim.step)
        pairs = ros_msgs.status_values(
            self._state, sim.step, t, sim.fallen, sim.fall_reason, self.model, sim.last_top_rate,
            self.counts, extra={
                "real_time_factor": self._rtf,
                "step_angle": f"{sim.step_angle:.6f}", "ankle_torque": f"{sim.ankle_torque:.6f}",
                **self._answers.counters(), "pushes_applied": self._pushes,
                "mode": sim.mode, "stance_pitch": f"{sim.theta:.6f}",
                "stance_pitch_rate": f"{sim.omega:.6f}",
                **{key: f"{getattr(sim, attr):.6f}" for key, attr in self.fields.status_extras}})
        m.values = [KeyValue(key=k, value=v) for k, v in pairs]
        self._pub_status.publish(m)

    def _make_markers(self) -> MarkerArray:
        markers = []
        for i, ns, kind, rgb, scale, _ in markers_for("torso_pitch" in self.fields.hip_joints):
            mk = Marker(ns=ns, id=i, type=getattr(Marker, kind), action=Marker.ADD)
            mk.header.frame_id = "world"
            mk.pose.orientation.w = 1.0
            mk.scale.x = mk.scale.y = mk.scale.z = scale
            mk.color.r, mk.color.g, mk.color.b = rgb
            mk.color.a = 1.0
            markers.append(mk)
        return MarkerArray(markers=markers)

    def _publish_markers(self, hip, t: int) -> None:
        fig = ros_msgs.stick_figure(hip, self.sim.params.leg_length,
                                    torso_length=getattr(self.sim.params, "torso_length", 0.0))
        stamp = _stamp(t)
        for mk, spec in zip(self._markers.markers, markers_for(True)):
            mk.header.stamp = stamp
            if spec[5] == "hip":
                mk.pose.position.x, mk.pose.position.z = fig["hip"]
            else:
                mk.points = [Point(x=x, z=z) for x, z in fig[spec[5]]]
        self._pub_markers.publish(self._markers)
        self._count(self._pub_markers)

    # -- the simulation loop (its own thread) ------------------------------------------
    def _begin_episode(self, reset: bool) -> None:
        """Sim at TOP 0 (standing or initial_pitch_rate); publish its state (lock held)."""
        if reset:
            self.sim.reset(self._initial_rate, *self._initial.values())
            self._pushes = 0
            # keep node sim time monotonic: the new episode starts 1 ms after the last boundary
            self._base_ns = self._last_boundary_ns + TICK_NS
            self._episode += 1
        self._answers.last_good = None
        self._start_requested = False
        self._next_status_ns = self._base_ns      # status with the first boundary
        self._next_marker_ns = self._base_ns
        self._state = "standing"
        self._publish_perturbations()
        self._publish_top()
        self._publish_boundary()

    def _loop(self) -> None:
        try:
            if self._wait_for and not self._gate():
                return
            with self._cond:
                if self._stop:
                    return
                self._begin_episode(reset=False)
            if self._wait_for:
                self._confirm_start()
            while True:
                with self._cond:
                    if self._stop:
                        return
                    episode = self._episode
                    if not self._compute_tick():
                        continue
                    pace = self._rtf if self._rtf > 0.0 else self._lockstep_max
                    if pace > 0.0:
                        self._wait_until(self._deadline(self.sim_time_ns, pace))
                        if self._stop:
                            return
                    if episode == self._episode and self.sim.at_boundary:
                        self._publish_boundary()
        except Exception as e:  # never die silently: the main thread exits on this
            self.get_logger().fatal(f"simulation loop failed: {type(e).__name__}: {e}")
            self.failed = True
            raise

    def _compute_tick(self) -> bool:
        """Advance to the next 1 ms boundary, answering a TOP on the way (lock held).

        Returns False when nothing was advanced (paused or interrupted).
        """
        sim = self.sim
        lockstep = self._rtf <= 0.0
        if sim.fallen and lockstep:
            self._idle(0.2)               # paused until reset; keep status fresh
            return False
        while True:
            if sim.mode == "stand" and self._start_requested and sim.at_rest():
                self._start_requested = False
                sim.release_stand()
                self._publish_top()          # the standing state is the next TOP
                self._set_state("waiting")
            if sim.awaiting_action and not self._answers.answered and not sim.fallen:
                if not self._await_command(lockstep):
                    return False
            for ev in sim.advance():
                if ev.kind == "top":
                    self._publish_top()
                elif ev.kind == "stand":
                    self._set_state("balancing")
                elif ev.kind == "fall":
                    self.get_logger().error(
                        f"fall at step {ev.step}, sim time {self.sim_time_ns * 1e-9:.3f} s: "
                        f"{ev.reason}; stepping stops until ~/reset")
                    self._set_state("fallen")
            applied = sim.pushes_applied
            while self._pushes < len(applied):
                t, impulse, d_rate, lat, d_roll = applied[self._pushes]
                self._pushes += 1
                extra = {"lateral": lat, "roll_rate_change": d_roll} if sim.lateral_pushes else {}
                self._publish_perturbations({"time_ns": self._base_ns + int(round(t * 1e9)),
                                             "impulse": impulse, "pitch_rate_change": d_rate,
                                             "step": sim.step, "index": self._pushes, **extra})
                self._status_dirty = True
            if sim.at_boundary:
                return True

    def _await_command(self, lockstep: bool) -> bool:
        """Wait for the command answering the latest TOP (lock held, released while waiting).

        Lockstep: up to command_timeout, then apply the last good command (or,
        with none, keep waiting and warn).  Paced: only until the tick must be
        finished; the previous action stays in force.  Returns False if the
        wait was interrupted (stop, reset, mode change).
        """
        episode = self._episode
        ans = self._answers

        def missing():
            return f"no step_command for TOP {self.sim.step} within {self._timeout_ns * 1e-9:g} s"
        if not lockstep:
            waited = self._now() - ans.top_wall_ns
            if waited > self._timeout_ns and not ans.waiting_warned:
                ans.waiting_warned = True
                ans.timeouts += 1
                self.get_logger().warning(f"{missing()}; keeping the previous action")
                if self._state == "walking":
                    self._set_state("waiting")
            until = (self._deadline(self.sim_time_ns // TICK_NS * TICK_NS + TICK_NS, self._rtf)
                     - _RT_MARGIN_NS)
            while not ans.answered and not self._stop and episode == self._episode:
                left = until - self._now()
                if left <= 0:
                    break
                self._cond.wait(left * 1e-9)
            return not self._stop and episode == self._episode and self._rtf > 0.0
        deadline = ans.top_wall_ns + self._timeout_ns
        while not ans.answered:
            if self._stop or episode != self._episode or self._rtf > 0.0:
                return False
            left = deadline - self._now()
            if left <= 0:
                action = ans.time_out()
                if action is not None:
                    self.get_logger().warning(f"{missing()}; applying the last command")
                    self.sim.set_action(*action)
                    self._publish_status()
                    return True
                self.get_logger().warning(f"{missing()} and no previous command to apply; still "
                                          f"waiting", throttle_duration_sec=10.0)
                if self._state == "walking":
                    self._set_state("waiting")
                deadline = self._now() + self._timeout_ns
                continue
            self._idle(min(left * 1e-9, 0.2))
        return True

    def _idle(self, seconds: float) -> None:
        self._cond.wait(seconds)
        if self._status_dirty and self._now() - self._status_wall_ns > 200_000_000:
            self._publish_status()

    def _deadline(self, node_ns: int, factor: float) -> int:
        """Wall time (monotonic ns) at which boundary ``node_ns`` is due at ``factor`` x real time
        (more than 100 ms behind, the schedule restarts from now, with a warning when paced;
        in lockstep the waits at TOPs are expected)."""
        due, behind = self._pacer.deadline(self._now(), node_ns, factor)
        if behind and self._rtf > 0.0:
            self.get_logger().warning(f"paced loop {behind * 1e-6:.0f} ms behind the wall clock; "
                                      f"re-anchoring", throttle_duration_sec=5.0)
        return due

    def _wait_until(self, wall_ns: int) -> None:
        """Sleep to an absolute wall deadline, releasing the lock (woken early by stop)."""
        while not self._stop:
            left = wall_ns - self._now()
            if left <= 0:
                return
            self._cond.wait(left * 1e-9)
            if self._status_dirty and self._now() - self._status_wall_ns > 200_000_000:
                self._status_dirty = False    # the next boundary's status carries it
                self._next_status_ns = 0

    def _gate(self) -> bool:
        """Wait for ``wait_for_subscribers`` nodes on all the sim's topics; False if stopped first."""
        gate = StartGate(self._wait_for)
        while not self._stop:
            names = subscribed_to_all(self, self._pubs)
            decision = gate.poll(names, time.monotonic())
            if decision == "start":
                self.get_logger().info(f"{', '.join(names)} subscribe to every topic; starting")
                return True
            if decision == "log":
                self.get_logger().info(f"waiting for {self._wait_for} node(s) to subscribe to all "
                                       f"of {[pub.topic_name for pub in self._pubs]}")
            with self._cond:
                self._cond.wait(0.02)
        return False

    def _confirm_start(self, timeout: float = 10.0) -> None:
        """Hold the loop until the first messages are acknowledged.

        A subscription that matched this publisher only after a message went
        out never gets it (volatile), and seeing a subscription here does not
        mean it has matched this side yet: the acknowledgement does.  They
        come with the publisher's heartbeats, so this takes up to a few seconds.
        """
        t0 = time.monotonic()
        if self._await_acks(timeout):
            self.get_logger().info(f"first messages acknowledged after "
                                   f"{time.monotonic() - t0:.2f} s")
        else:
            self.get_logger().warning(f"first messages not acknowledged within {timeout:g} s; "
                                      f"a subscriber may have missed them")
        with self._cond:
            self._pacer.restart()          # paced: the schedule starts now

    def _await_acks(self, timeout: float) -> bool:
        """Wait (at most ``timeout`` s) until every reliable subscriber acknowledged everything."""
        deadline = time.monotonic() + timeout
        ok = True
        for pub in self._pubs:
            if not pub.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic()))):
                self.get_logger().debug(f"{pub.topic_name}: not acknowledged within {timeout} s")
                ok = False
        return ok


def _stamp(t_ns: int) -> Time:
    sec, nsec = ros_msgs.split_ns(t_ns)
    return Time(sec=sec, nanosec=nsec)


def _describe(e: Exception) -> str:
    if isinstance(e, InvalidParameterTypeException):
        return f"{e} (doubles need a decimal point, e.g. real_time_factor:=0.0)"
    return str(e)


def main(args=None) -> int:
    """Run the simulator node until SIGINT/SIGTERM; exit 0 after a clean stop."""
    # the flag, not rclpy's handlers: the node publishes its final status before shutdown
    return run_node(SimNode, "walker_sim", args=args, switch_interval=SWITCH_INTERVAL_S,
                    errors=(ConfigError, InvalidParameterValueException,
                            InvalidParameterTypeException), error_rc=2, describe=_describe)


if __name__ == "__main__":
    sys.exit(main())
