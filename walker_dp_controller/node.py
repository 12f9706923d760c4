"""walker_dp_controller: answers every TOP with the active DP policy's actions.

A thin adapter over :class:`walker_dp_controller.policy.PolicyLibrary`:

* ``top`` (sensor_msgs/JointState, one per TOP) -> exactly one
  ``step_command`` stamped with the TOP's stamp and carrying its step index,
  from the active policy's tables interpolated at the TOP pitch rate;
* ``cmd_vel`` (geometry_msgs/Twist, ``linear.x`` m/s) -> switch to the policy
  whose equilibrium forward speed is closest, announced on ``active_policy``
  (std_msgs/String JSON, latched).

The library is loaded once at start (``policy_dir``; a bad file is a clear
error and a non-zero exit).  The walk / stop / stand modes are the pure
:class:`walker_dp_controller.modes.ModeMachine`; this node declares the
parameters, converts the messages and owns the executor.  See
``docs/ros_interface.md``.
"""
from __future__ import annotations

import math
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from functools import partial

from geometry_msgs.msg import Twist
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from walker_sim import ros_msgs as wire
from walker_sim import walkers
from walker_sim.ros_common import declare, qos_profile, run_node, subscribed_to_all
from walker_sim.simulator import simulator_class

from .control_laws import CONTROLLER_TYPES, SPEED_MODES, LawFactory
from .modes import ModeMachine
from .paths import default_policy_dir
from .policy import PolicyFileError, PolicyLibrary
from .ros_msgs import active_policy_json, choose_policy



class ConfigError(Exception):
    """A parameter value the node cannot start with; the text says which and why."""


class DpControllerNode(Node):
    """The DP controller node; ``library`` may be injected (tests), else loaded from policy_dir."""

    def __init__(self, library: PolicyLibrary | None = None, *,
                 node_name: str = "walker_dp_controller", **kwargs):
        super().__init__(node_name, **kwargs)
        param = partial(declare, self, read_only=True)     # every parameter is structural
        self.model = param("model", "planar", "policy set: planar, torso (torso angle used), "
                           "torso-vertical (torso held vertical; both drive walker_sim "
                           "model:=torso) or roll (3D, with roll)", choices=walkers.names())
        policy_dir = param("policy_dir", "", "directory with index.json and the policy files; "
                           "empty = the shipped policies of the model")
        initial_speed = param("initial_speed", 1.0, "m/s forward speed whose policy is active "
                              "until the first cmd_vel (nearest equilibrium speed; clamped to the "
                              "library's range)", 0.0, 10.0)
        kind = param("controller_type", "dp", "dp = the DP tables; gain_scheduled = linear laws "
                     "fitted to them around each equilibrium; lqr = LQR on the linearised return "
                     "map", choices=CONTROLLER_TYPES)
        mode = param("speed_mode", "nearest", "nearest = the policy whose equilibrium speed is "
                     "closest; blend = mix the two bracketing policies to track any speed in range "
                     "(dp only)", choices=SPEED_MODES)
        stand_dir = param("stand_policy_dir", "", "directory of the 1 ms standing law (cmd_vel 0 "
                          "= stop and stand); empty = the shipped policies/planar_stand (planar) or "
                          "policies/torso_stand (torso, torso-vertical)")
        self._wait_for = param("wait_for_subscribers", 0, "publish nothing (TOPs wait) until this "
                               "many other nodes each subscribe to both step_command and "
                               "active_policy (a recorder, a monitor), so that they get every "
                               "command", 0, 100)
        if self.model not in walkers.WALKERS:
            raise ConfigError(f"model {self.model!r} is not supported; "
                              f"available: {', '.join(walkers.names())}")
        if library is None:
            policy_dir = policy_dir or str(default_policy_dir(self.model))
            library = PolicyLibrary.load(policy_dir)
            self.get_logger().info(f"loaded {len(library.policies)} {library.model} policies from "
                                   f"{policy_dir}; speeds {library.speed_range[0]:.3f}.."
                                   f"{library.speed_range[1]:.3f} m/s")
        if library.model != self.model:
            raise ConfigError(f"the policies are for model {library.model!r}, not {self.model!r}")
        self.library = library
        self._state_names = tuple(library.policies[0].state_names)
        try:
            self._laws = LawFactory(library, kind, mode)    # every walker: its own problem's laws
        except ValueError as e:
            raise ConfigError(str(e)) from None
        self.get_logger().info(f"controller_type {kind}, speed_mode {mode}")

        self._stand = None               # the standing law: only a body that can stand (planar, torso)
        body = walkers.body_of(self.model)
        if simulator_class(body).hooks_class.can_stand:
            from .standing import load_standing_law
            self._stand = load_standing_law(stand_dir or None, body=body)   # PolicyFileError: refused at start
            if self._stand.stopping is None:
                self.get_logger().warning("no stopping table beside the standing law: each stopping step is "
                                          "searched at its TOP (0.4 to 3 s for the torso walker, too slow for "
                                          "real time); `walker_dp solve-stand` writes the table")
            else:
                shape = " x ".join(str(a.size) for a in self._stand.stopping.state_axes)
                self.get_logger().info(f"stopping steps from a table of {shape} TOP states")
        self.modes = ModeMachine(can_stand=self._stand is not None)
        if self._stand is None:
            self.get_logger().info(f"model {self.model}: {ModeMachine.CANNOT_STAND}")
        self._pub_cmd = self.create_publisher(JointState, "step_command", qos_profile("step_command"))
        if self._stand is not None:
            self._pub_stand = self.create_publisher(Float64MultiArray, "stand_law",
                                                    qos_profile("stand_law"))
            self._publish_stand_law()
        self._pub_active = self.create_publisher(String, "active_policy", qos_profile("active_policy"))
        # depth 1: a late joiner takes the newest of top's latched history
        self.create_subscription(JointState, "top", self._on_top, qos_profile("top", depth=1))
        self.create_subscription(Twist, "cmd_vel", self._on_cmd_vel, qos_profile("cmd_vel"))

        self._cmd = JointState()
        self._warned: dict = {}          # warning kind -> wall time it was last logged
        self._last_top_ns = None
        self._held_top = None            # the latest TOP while waiting for subscribers
        self._index = -1
        self._policy = None
        self._commanded = None
        # a blend's equilibrium takes a Newton solve on the step map (about 1 s for the 2-D and 3-D
        # walkers): it is solved on a worker thread while TOPs keep the law in force
        self._solver = ThreadPoolExecutor(1, "blend") if mode == "blend" else None
        self._switches = 0               # the latest cmd_vel's number: an older solve is dropped
        self._lock = threading.Lock()
        self._open = self._wait_for == 0
        self._switch(float(initial_speed))
        if not self._open:
            self._gate_timer = self.create_timer(0.02, self._check_gate)

    def _check_gate(self) -> None:
        names = subscribed_to_all(self, (self._pub_cmd, self._pub_active))
        if len(names) < self._wait_for:
            return
        self._gate_timer.cancel()
        self._publish_active()
        # Seeing a subscription here does not mean it has matched this side yet, and a
        # volatile one would miss what was sent before: its acknowledgement of
        # active_policy says it has (acknowledgements come with heartbeats: seconds).
        t0 = time.monotonic()
        acked = self._pub_active.wait_for_all_acked(Duration(seconds=10.0))
        self.get_logger().info(
            f"{', '.join(names)} subscribe to step_command and active_policy; "
            + (f"acknowledged after {time.monotonic() - t0:.2f} s" if acked else
               "not acknowledged within 10 s, they may miss the first commands") + "; starting")
        self._open = True
        if self._held_top is not None:
            self._on_top(self._held_top)

    # -- callbacks ------------------------------------------------------------------
    def _on_top(self, msg: JointState) -> None:
        if not self._open:
            self._held_top = msg
            return
        stamp_ns = wire.join_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)
        try:
            top = wire.parse_top(stamp_ns, msg.name, msg.position, msg.velocity)
        except wire.MessageError as e:
            self.get_logger().warning(f"malformed top ignored: {e}", throttle_duration_sec=1.0)
            return
        if top.stamp_ns == self._last_top_ns:
            return                          # the same TOP again: it has its one answer
        try:
            state = top.state(self._state_names)
        except wire.MessageError as e:
            self.get_logger().warning(f"top ignored: {e}", throttle_duration_sec=1.0)
            return
        self._last_top_ns = top.stamp_ns
        stand = None
        if self.modes.wants_stopping_step:
            from .standing import stopping_step
            start = top.state(self._stand.spec.top_names)    # the law's own TOP state, by name
            t0 = time.perf_counter()
            stand = stopping_step(start, self._stand)
            chose_ms = (time.perf_counter() - t0) * 1e3
        answer = self.modes.on_top(stand is not None)
        if answer == "stand":
            target = stand[2] if len(stand) > 3 else 0.0
            names, pos, eff = wire.step_command_values(stand[0], stand[1], top.step, target)
            names, pos, eff = list(names) + ["stand"], pos + [1.0], eff + [0.0]
            self.get_logger().info(f"stopping step at TOP {top.step} ({top.pitch_rate:.3f} rad/s): "
                                   f"step angle {stand[0]:.2f} rad, torque {stand[1]:+.2f} N m"
                                   + (f", torso target {target:+.2f} rad" if len(stand) > 3 else "")
                                   + f" (chosen in {chose_ms:.2f} ms); then standing")
        else:
            # walking, or stopping but no single step reaches the standing basin: walk slowest
            law = self._laws.law_for(0, self.library.speed_range[0]) if answer == "slowest" \
                else self._policy
            acts = law.lookup(state)
            names, pos, eff = wire.step_command_values(
                float(acts["step_angle"]), float(acts["ankle_torque"]), top.step,
                float(acts.get("torso_target", 0.0)), float(acts.get("step_roll", 0.0)))
        m = self._cmd
        m.header.stamp = msg.header.stamp
        m.name, m.position, m.effort = list(names), pos, eff
        self._pub_cmd.publish(m)

    def _on_cmd_vel(self, msg: Twist) -> None:
        speed = msg.linear.x
        act = self.modes.on_speed(speed)     # REP 103 twist of zero: stop and stand
        if act.stop:
            self.get_logger().info("cmd_vel 0: stopping at the next TOP, then standing")
        if act.cannot_stand:
            self.get_logger().warning(f"cmd_vel 0: model {self.model}: {ModeMachine.CANNOT_STAND}",
                                      throttle_duration_sec=1.0)
        if act.start:
            names, pos, eff = wire.start_command_values()
            m = JointState(name=names, position=pos, effort=eff)
            m.header.stamp = self.get_clock().now().to_msg()
            self._pub_cmd.publish(m)
            self.get_logger().info(f"cmd_vel {speed:g} m/s: start walking from standing")
        if act.switch:
            self._switch(speed)

    def _publish_stand_law(self) -> None:
        law = self._stand
        table = law.table
        dims, offset, data = wire.stand_law_values(
            table.state_axes, [table.actions[n].reshape(-1) for n in law.spec.action_names],
            law.spec.grid_names, law.transform)
        m = Float64MultiArray()
        m.layout.dim = [MultiArrayDimension(label=n, size=int(sz), stride=int(st)) for n, sz, st in dims]
        m.layout.data_offset = offset
        m.data = data
        self._pub_stand.publish(m)

    def _switch(self, speed: float) -> None:
        try:
            choice = choose_policy(self.library, speed)
        except ValueError as e:
            self._warn("not_finite", f"cmd_vel ignored: {e}; keeping the policy v={self._policy.v:g}")
            return
        if choice.warning:
            # throttled per kind of clamp, so that one kind does not hide another
            self._warn(choice.warning_kind, choice.warning)
        if (choice.index, choice.commanded_speed) == (self._index, self._commanded):
            return
        if choice.index != self._index:
            eq = choice.policy.equilibrium
            self.get_logger().info(
                f"policy v={choice.policy.v:g}: equilibrium {eq['forward_speed']:.3f} m/s, "
                f"TOP pitch rate {eq['top_pitch_rate']:.3f} rad/s (commanded {speed:g} m/s)")
        self._index, self._commanded = choice.index, choice.commanded_speed
        if self._solver is None or self._policy is None:    # instant, or the first law (at start)
            self._use(self._laws.law_for(choice.index, choice.used_speed), choice.index, choice.commanded_speed)
            return
        with self._lock:
            self._switches += 1
            number = self._switches
        job = self._solver.submit(self._laws.law_for, choice.index, choice.used_speed)
        job.add_done_callback(partial(self._blend_solved, number, choice.index, choice.commanded_speed))

    def _blend_solved(self, number: int, index: int, commanded, job) -> None:
        """A blend solved on the worker thread: in force from the next TOP, unless a newer cmd_vel came."""
        try:
            law = job.result()
        except Exception as e:  # noqa: BLE001 - a failed solve keeps the law in force, said once
            self.get_logger().error(f"blend for cmd_vel {commanded} m/s failed ({e}); keeping the "
                                    f"policy v={self._policy.v:g}")
            return
        with self._lock:
            if number == self._switches:
                self._use(law, index, commanded)

    def _use(self, law, index: int, commanded) -> None:
        self._policy = law
        if self._open:
            self._pub_active.publish(String(data=active_policy_json(law, index, commanded)))

    def _warn(self, kind: str, text: str, period_s: float = 1.0) -> None:
        """A warning, at most once per ``period_s`` (wall) for each ``kind``."""
        now = time.monotonic()
        if now - self._warned.get(kind, -math.inf) >= period_s:
            self._warned[kind] = now
            self.get_logger().warning(text)

    def _publish_active(self) -> None:
        self._pub_active.publish(String(data=active_policy_json(self._policy, self._index,
                                                                self._commanded)))

    def destroy_node(self) -> None:
        if self._solver is not None:
            self._solver.shutdown(wait=False, cancel_futures=True)
        super().destroy_node()


def main(args=None) -> int:
    """Run the controller until SIGINT/SIGTERM; exit 1 if the policies cannot be loaded."""
    return run_node(DpControllerNode, "walker_dp_controller", args=args, error_rc=1,
                    errors=(PolicyFileError, ConfigError, InvalidParameterValueException,
                            InvalidParameterTypeException))


if __name__ == "__main__":
    sys.exit(main())
