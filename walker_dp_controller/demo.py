"""walker_demo: the paper's Fig. 6 run on the real ROS 2 nodes, recorded to a bag.

Starts ``walker_record``, ``walker_dp_controller`` and ``walker_sim`` as
separate processes (the executables next to this one), waits until they have
found each other, then walks from standing through a ``cmd_vel`` schedule:
the speeds of the policies designed with v = 2.5, 1, 5, 0.75, 10, 2.5 m/s,
each held 5 s of sim time.  Each cmd_vel is the equilibrium forward speed of
that policy, from the library.  At the end it prints one row per segment,
stops everything (SIGINT, wait, then SIGTERM, SIGKILL), checks that the bag
holds every message the sim published, and draws the figure from the bag.

A switch is meant to take effect at the first TOP at or after the segment's
start: the demo sends the cmd_vel one step ahead, when the step that ends
past the boundary has been commanded (its end predicted with the model's
step map), so that the switch TOP does not depend on process timing.  Should
it still reach the controller late, the commands show where the new policy
took over, and the table counts from there.

The analysis (:func:`analyse`, :func:`find_switches`, :func:`format_table`)
is pure; :func:`walk` owns the processes and the ROS node.  ``walker_demo --help``
lists the options.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

from walker_sim import walkers

# the paper's schedule; the TOP pitch rate band (rad/s) around the policy's equilibrium
from .closed_loop import FIG6_SCHEDULE as PAPER_SCHEDULE, SETTLE_TOL as SETTLE_TOLERANCE, steps_to_settle

_PREDICT_WITHIN_S = 4.0      # s: predict a step's end only this close to a switch (no step is longer)


# -- the analysis (pure) ---------------------------------------------------------------
@dataclass
class Step:
    """One TOP and the command that answered it."""

    stamp_ns: int
    pitch_rate: float                 # rad/s at this TOP
    step_angle: float | None = None   # rad, commanded at this TOP
    ankle_torque: float | None = None
    state: tuple = ()                 # the Poincare state the policies look up; () = (pitch_rate,)
    initial: tuple = ()               # the body's TOP state beyond the pitch rate, as its simulator
                                      # takes it (torso angle and rate; roll and roll rate; swing leg)
    more_actions: dict = field(default_factory=dict)   # commanded beyond these two, by name

    def __post_init__(self):
        self.state = self.state or (self.pitch_rate,)

    @property
    def actions(self) -> dict:
        """The commanded actions by name (the policies' action names)."""
        return {"step_angle": self.step_angle, "ankle_torque": self.ankle_torque, **self.more_actions}


@dataclass
class Segment:
    start_s: float                    # sim time the segment starts
    v: float                          # m/s, the policy's design velocity
    speed: float                      # m/s, commanded (the policy's equilibrium speed)
    desired_rate: float               # rad/s, the policy's equilibrium TOP pitch rate
    switch_top: int | None = None     # index of the first TOP answered by this segment's policy
    result: dict = field(default_factory=dict)
    policy: object = field(default=None, repr=False)   # the PolicyTable (to find the switch)


def find_switches(segments: list, steps: list) -> None:
    """Set each segment's ``switch_top`` to the first TOP its policy answered.

    A segment's speed is sent one step ahead, but on a busy machine it can
    reach the controller a step or two late: the commands themselves say
    which TOP got the new policy's actions (the policy's table at that TOP's
    pitch rate).  Segments without a policy keep the planned ``switch_top``.
    """
    for i, seg in enumerate(segments[1:], start=1):
        if seg.policy is None or seg.switch_top is None or seg.policy is segments[i - 1].policy:
            continue
        k = first_answered_by(seg.policy, steps, seg.switch_top)
        if k is not None:
            seg.switch_top = k


def first_answered_by(policy, steps: list, start: int) -> int | None:
    """Index of the first TOP from ``start`` whose command is ``policy``'s action, or None."""
    for k in range(start, len(steps)):     # never earlier: the speed was sent for ``start``
        st = steps[k]
        if st.step_angle is None:
            continue
        want = dict(zip(policy.action_names, policy.action(*st.state)))
        got = st.actions
        if all(math.isclose(want[n], got[n], abs_tol=1e-9) for n in want):
            return k
    return None


def analyse(segments: list, steps: list, leg_length: float,
            tolerance: float = SETTLE_TOLERANCE) -> list:
    """Fill each segment's ``result`` from the TOPs and commands of the run; returns ``segments``.

    The TOPs that result from a segment's commands are ``switch_top + 1 ..
    next switch_top``.  ``steps_to_settle`` counts the TOPs after the switch
    until the TOP pitch rate stays within ``tolerance`` of the policy's
    equilibrium (0 if it is there at the switch TOP, None if it never does);
    ``mean_speed`` is the distance walked over the settled steps (step length
    ``2 l sin(phi / 2)``) divided by their time, or over all the segment's
    steps if it never settles.
    """
    for i, seg in enumerate(segments):
        s = seg.switch_top
        e = segments[i + 1].switch_top if i + 1 < len(segments) else len(steps) - 1
        if s is None or e is None or e <= s or e >= len(steps):
            seg.result = {"complete": False}
            continue
        rates = [steps[k].pitch_rate for k in range(s, e + 1)]
        n = steps_to_settle(rates, seg.desired_rate, tolerance)   # 1 + the first TOP that stays settled
        first = min(s + (n - 1 if n else 0), e - 1)               # at least one step to average over
        dist = sum(2 * leg_length * math.sin(st.step_angle / 2) for st in steps[first:e]
                   if st.step_angle is not None)
        span = (steps[e].stamp_ns - steps[first].stamp_ns) * 1e-9
        seg.result = {
            "complete": True,
            "steps": e - s,
            "steps_to_settle": None if n is None else n - 1,
            "final_top_rate": rates[-1],
            "mean_top_rate": sum(rates[first - s:]) / len(rates[first - s:]),
            "mean_speed": dist / span if span > 0 else float("nan"),
            "settled": n is not None,
        }
    return segments


def format_table(segments: list) -> str:
    head = ("| t (s) | policy v (m/s) | commanded speed (m/s) | desired TOP rate (rad/s) | "
            "final TOP rate (rad/s) | steps to settle | mean speed, settled part (m/s) |")
    rows = [head, "|---:|---:|---:|---:|---:|---:|---:|"]
    for seg in segments:
        r = seg.result
        results = ("-", "-", "-") if not r.get("complete") else (
            f"{r['final_top_rate']:.3f}", str(r["steps_to_settle"]) if r["settled"] else "not settled",
            f"{r['mean_speed']:.3f}")
        rows.append(f"| {seg.start_s:g} | {seg.v:g} | {seg.speed:.3f} | {seg.desired_rate:.3f} | "
                    + " | ".join(results) + " |")
    return "\n".join(rows)


# -- processes -------------------------------------------------------------------------
def find_executable(name: str) -> str:
    """An executable of this package: next to this one, next to sys.executable, or on PATH."""
    me = [Path(sys.argv[0]).parent, Path(sys.argv[0]).resolve().parent] if sys.argv and sys.argv[0] else []
    dirs = [*me[:1], Path(sys.executable).parent, *me[1:], os.environ.get("PATH", os.defpath)]
    found = shutil.which(name, path=os.pathsep.join(map(str, dirs)))
    if found:
        return found
    raise FileNotFoundError(f"executable {name!r} not found next to {sys.argv[0]}, next to "
                            f"{sys.executable} or on PATH; run `make venv` (or source the "
                            f"colcon install)")


def stop_process(popen, timeout: float = 10.0, on_timeout=None) -> int:
    """Stop a child as a user would: SIGINT, then SIGTERM, then SIGKILL, waiting
    ``timeout`` s after each; ``on_timeout(signal)`` is told of each escalation.
    Returns the exit code (negative: killed by that signal)."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if popen.poll() is not None:
            break
        popen.send_signal(sig)
        try:
            popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            if on_timeout is not None:
                on_timeout(sig)
    return popen.wait()


class Child:
    """The package's executable ``name`` run with ``args`` as a child process in its own session
    (a terminal's Ctrl-C reaches only the demo, which stops the children in order), its output
    in a log file."""

    def __init__(self, name: str, args: list, env: dict, log_dir: Path):
        self.name = name
        self.log_path = log_dir / f"{name}.log"
        argv = [find_executable(name), *map(str, args)]
        self._log = open(self.log_path, "wb")
        self.popen = subprocess.Popen(argv, env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                      start_new_session=True)

    def alive(self) -> bool:
        return self.popen.poll() is None

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, wait; then SIGTERM, wait; then SIGKILL.  Returns the exit code."""
        rc = stop_process(self.popen, timeout, on_timeout=lambda sig: print(
            f"walker_demo: {self.name} did not stop on {sig.name}", file=sys.stderr))
        self._log.close()
        return rc

    def tail(self, n: int = 2000) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")[-n:]


class DemoError(Exception):
    """The run could not be completed; the text says why."""


# -- the run ---------------------------------------------------------------------------
class Run:
    """The demo's own node: publishes cmd_vel, watches top, step_command and status."""

    def __init__(self, segments, hold: float, leg_length: float, context, model: str = "planar"):
        from diagnostic_msgs.msg import DiagnosticStatus
        from geometry_msgs.msg import Twist
        from rclpy.experimental import EventsExecutor
        from rclpy.node import Node
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        from walker_sim import ros_msgs as wire
        from walker_sim.ros_common import qos_profile

        walker = walkers.get(model)
        self._wire, self._Twist = wire, Twist
        self.sim_model = walker.body
        self._state_names = walker.state_names
        self._extra_entries = walker.ros.command_extras     # step_command entries of these actions:
        self._extra_actions = tuple(n for n in walker.action_names
                                    if n not in ("step_angle", "ankle_torque"))
        self._step_time = _step_time_predictor(self.sim_model, leg_length)
        self.segments = segments
        self.hold = hold
        self.node = Node("walker_demo", context=context)
        self.executor = EventsExecutor(context=context)
        self.executor.add_node(self.node)
        self.cmd_vel = self.node.create_publisher(Twist, "cmd_vel", qos_profile("cmd_vel"))
        self.node.create_subscription(JointState, "top", self._on_top, qos_profile("top"))
        self.node.create_subscription(JointState, "step_command", self._on_cmd,
                                      qos_profile("step_command", depth=100))
        self.node.create_subscription(DiagnosticStatus, "status", self._on_status,
                                      qos_profile("status"))
        # with step_command, this makes the demo one of the nodes the controller waits for
        self.active_policy = []
        self.node.create_subscription(String, "active_policy", self.active_policy.append,
                                      qos_profile("active_policy"))
        self.steps: list = []            # Step per TOP, in order
        self._by_stamp: dict = {}        # stamp -> index in steps
        self._pending_cmds: dict = {}    # stamp -> _command's arguments before its TOP arrived
        self.status: dict = {}
        self.next_segment = 1
        self.end_s = hold * len(segments)
        self.origin_s = None             # sim time the walk started (first command applied)
        self.last_progress = time.monotonic()

    # callbacks
    def _on_top(self, msg):
        w = self._wire
        try:
            top = w.parse_top(w.join_ns(msg.header.stamp.sec, msg.header.stamp.nanosec),
                              msg.name, msg.position, msg.velocity)
            state = tuple(top.state(self._state_names))
        except w.MessageError:
            return
        if top.stamp_ns in self._by_stamp:
            return
        if top.step == 0 and self.steps:
            raise DemoError("the simulator was reset during the run")
        self._by_stamp[top.stamp_ns] = len(self.steps)
        initial = (top.torso_angle, top.torso_rate, top.roll, top.roll_rate,   # those it carries
                   top.swing_angle, top.swing_rate)
        self.steps.append(Step(top.stamp_ns, top.pitch_rate, state=state,
                               initial=tuple(x for x in initial if x is not None)))
        self.last_progress = time.monotonic()
        index = len(self.steps) - 1
        if index == 0:
            self.segments[0].switch_top = 0
        # fallback: the switch was not sent ahead (e.g. a command was missed); the
        # controller may then answer this TOP with either policy
        t = top.stamp_ns * 1e-9
        while self.origin_s is not None and self.next_segment < len(self.segments) \
                and t >= self._start_of(self.next_segment):
            self._send_segment(self.next_segment, index)
        if top.stamp_ns in self._pending_cmds:
            self._command(top.stamp_ns, *self._pending_cmds.pop(top.stamp_ns))

    def _on_cmd(self, msg):
        w = self._wire
        try:
            cmd = w.parse_step_command(w.join_ns(msg.header.stamp.sec, msg.header.stamp.nanosec),
                                       msg.name, msg.position, msg.effort, model=self.sim_model)
        except w.MessageError:
            return
        args = (cmd.step_angle, cmd.ankle_torque,
                dict(zip(self._extra_actions, cmd.extras(self._extra_entries))))
        if cmd.stamp_ns in self._by_stamp:
            self._command(cmd.stamp_ns, *args)
        else:
            self._pending_cmds[cmd.stamp_ns] = args

    def _command(self, stamp_ns, step_angle, torque, more_actions):
        index = self._by_stamp[stamp_ns]
        st = self.steps[index]
        st.step_angle, st.ankle_torque, st.more_actions = step_angle, torque, more_actions
        # send the next segment's speed one step ahead if this step ends past its start:
        # the controller then answers the next TOP with the new policy
        if self.origin_s is not None and self.next_segment < len(self.segments) \
                and index == len(self.steps) - 1 \
                and self._start_of(self.next_segment) - stamp_ns * 1e-9 < _PREDICT_WITHIN_S:
            t_step = self._step_time(st)
            if t_step is not None and stamp_ns * 1e-9 + t_step >= self._start_of(self.next_segment):
                self._send_segment(self.next_segment, index + 1)

    def _on_status(self, msg):
        self.status = {kv.key: kv.value for kv in msg.values}
        if self.origin_s is None and self.status.get("state") == "walking":
            # paced, the walker stands from TOP 0 until the controller's first answer:
            # the schedule counts from there (in lockstep that is TOP 0 itself)
            self.origin_s = float(self.status["sim_time"])

    def _start_of(self, i: int) -> float:
        """Sim time (s) at which segment i starts."""
        return (self.origin_s or 0.0) + self.segments[i].start_s

    # actions
    def send_speed(self, speed: float):
        m = self._Twist()
        m.linear.x = float(speed)
        self.cmd_vel.publish(m)

    def _send_segment(self, i: int, switch_top: int):
        """Command segment ``i``'s speed; its policy answers TOP ``switch_top`` on."""
        self.send_speed(self.segments[i].speed)
        self.segments[i].switch_top = switch_top
        self.next_segment = i + 1

    def spin_until(self, predicate, timeout: float, what: str, children=()):
        end = time.monotonic() + timeout
        while not predicate():
            for c in children:
                if not c.alive():
                    raise DemoError(f"{c.name} exited with {c.popen.returncode} while waiting for "
                                    f"{what}; its output:\n{c.tail()}")
            if time.monotonic() > end:
                raise DemoError(f"timed out after {timeout:g} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.05)

    def finished(self) -> bool:
        if self.status.get("fallen") == "true":
            raise DemoError(f"the walker fell ({self.status.get('fall_reason')}) at step "
                            f"{self.status.get('step')}")
        if not (self.origin_s is not None and self.steps
                and self.steps[-1].stamp_ns * 1e-9 >= self.origin_s + self.end_s):
            return False
        # A demo starved of CPU sees TOPs late and so sends the last speed late: the
        # controller then switches well after the segment's start.  That segment still
        # gets its hold from where its policy took over, so it is walked, not cut off.
        last, prev = self.segments[-1], self.segments[-2] if len(self.segments) > 1 else None
        if prev is None or last.policy is None or last.policy is prev.policy or last.switch_top is None:
            return True
        k = first_answered_by(last.policy, self.steps, min(last.switch_top, len(self.steps) - 1))
        return k is not None and \
            self.steps[-1].stamp_ns - self.steps[k].stamp_ns >= int(round(self.hold * 1e9))


def _step_time_predictor(sim_model: str, leg_length: float):
    """``f(step) -> step time (s) or None if it falls``: the model's step map for a commanded Step.

    Planar: the closed-form step map (the demo must answer within the step).  The other
    bodies: one step of the model's 1 ms simulator (their vectorised step maps cost ~0.1 s a call).
    """
    if sim_model == "planar":
        from walker_sim.models.planar import PlanarParams, step_map
        pp = PlanarParams(leg_length=leg_length)

        def planar_time(st):
            r = step_map(st.pitch_rate, st.step_angle, st.ankle_torque, pp)
            return None if r.fell[()] else float(r.step_time)
        return planar_time
    from walker_sim.simulator import simulator_class
    sim_class = simulator_class(sim_model)
    params = sim_class.hooks_class.params_type(leg_length=leg_length)

    def step_time(st):
        try:
            sim = sim_class(params, st.pitch_rate, *st.initial)
            sim.set_action(st.step_angle, st.ankle_torque, *st.more_actions.values())
        except ValueError:       # outside the simulator's ranges: no prediction
            return None
        ev = sim.run_to_top(_PREDICT_WITHIN_S)
        return ev.time if ev is not None and ev.kind == "top" else None
    return step_time


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="walker_demo",
        description="Fig. 6 on the ROS 2 nodes: walk from standing through a speed schedule, "
                    "record a bag, print a table per segment and draw the figure from the bag.")
    p.add_argument("--fast", action="store_true",
                   help="lockstep: the sim runs as fast as the controller answers (capped by "
                        "--max-factor) instead of in real time (default: real time, about 30 s)")
    p.add_argument("--model", default="planar", choices=walkers.names(),
                   help="policy set (default planar): " + "; ".join(
                       f"{w.name}: {w.summary}, on walker_sim model:={w.body}" for w in walkers.WALKERS.values()))
    p.add_argument("--schedule", default=",".join(f"{v:g}" for v in PAPER_SCHEDULE),
                   help="comma-separated design velocities v (m/s) of the policies to switch "
                        "through (default: the paper's 2.5,1,5,0.75,10,2.5)")
    p.add_argument("--hold", type=float, default=None,
                   help="s of sim time each speed is held, > 0 (default 5 for planar as in Fig. 6, "
                        "8 for the torso sets as in Fig. 9)")
    p.add_argument("--initial-roll", type=float, default=0.1,
                   help="--model roll: stance roll at TOP 0, rad in [-0.25, 0.25] (default 0.1)")
    p.add_argument("--initial-roll-rate", type=float, default=0.0,
                   help="--model roll: roll rate at TOP 0, rad/s in [-0.5, 0.5] (default 0)")
    p.add_argument("--name", help="run name (default demo_<model>_YYYYmmdd-HHMMSS)")
    p.add_argument("--bags-dir", default="bags", help="folder of the bag (default bags)")
    p.add_argument("--figure", help="PNG to draw from the bag (default <bag>/fig6.png)")
    p.add_argument("--summary", help="also write the table and bag check as JSON to this file")
    p.add_argument("--log-dir", help="folder for the processes' output (default log/demo/<name>)")
    p.add_argument("--domain-id", type=int,
                   help="ROS_DOMAIN_ID for the demo and its processes, 0..101 "
                        "(default: the environment's)")
    p.add_argument("--no-record", action="store_true", help="run without walker_record (no bag, "
                                                            "no figure)")
    p.add_argument("--max-factor", type=float, default=10.0,
                   help="with --fast: the most sim seconds per wall second, 0 = no limit "
                        "(default 10, which a recorder on a 2-core machine keeps up with)")
    return p


def plan(library, schedule, hold: float) -> list:
    """One Segment per design velocity: its policy's equilibrium speed and TOP pitch rate.

    Raises KeyError (with the library's velocities) for a v without a policy.
    """
    policies = [library.by_v(v) for v in schedule]
    return [Segment(i * hold, v, float(pol.equilibrium["forward_speed"]),
                    float(pol.equilibrium["top_pitch_rate"]), policy=pol)
            for i, (v, pol) in enumerate(zip(schedule, policies))]


def stop_all(children: dict, run: "Run") -> dict:
    """Stop the sim (its final status carries the totals), the controller, then the recorder."""
    codes = {}
    for key in ("walker_sim", "walker_dp_controller", "walker_record"):
        if key not in children:
            continue
        if key == "walker_record":   # the sim's final status must reach the recorder before it stops
            with contextlib.suppress(DemoError, KeyboardInterrupt):
                run.spin_until(lambda: run.status.get("state") == "stopped", 5.0, "the final status")
        try:
            codes[key] = children[key].stop(timeout=60.0 if key == "walker_record" else 10.0)
        except KeyboardInterrupt:      # a second Ctrl-C: still stop the rest
            codes[key] = children[key].stop(timeout=1.0)
    return codes


def walk(args, segments, leg_length: float, env: dict, bag_dir: Path, log_dir: Path):
    """Start the processes, walk the schedule, stop everything.

    Returns (run, exit codes, error text or None, wall seconds, children).
    """
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context, domain_id=args.domain_id)
    run = Run(segments, args.hold, leg_length, context, args.model)
    record = not args.no_record
    children: dict = {}
    error = None
    wall0 = time.monotonic()
    try:
        ros_sim = ["--ros-args", "-p", f"model:={walkers.body_of(args.model)}"]
        for name in walkers.get(args.model).ros.initial:   # the roll walker's TOP 0 roll state
            ros_sim += ["-p", f"{name}:={getattr(args, name)!r}"]
        ros = ["--ros-args", "-p", f"model:={args.model}"]
        watchers = 2 if record else 1    # the recorder and this node
        if record:
            children["walker_record"] = Child("walker_record", ["--output", bag_dir], env, log_dir)
        # The sim publishes nothing until the recorder subscribes to all its topics, and
        # the controller nothing until the recorder and this node subscribe to its own;
        # both wait for the first messages to be acknowledged.  The walk starts with the
        # controller's first answer, so the recorder and this node see every message.
        pace = ["-p", "real_time_factor:=0.0", "-p", f"lockstep_max_factor:={args.max_factor!r}"] \
            if args.fast else ["-p", "real_time_factor:=1.0"]
        children["walker_sim"] = Child(
            "walker_sim", [*ros_sim, *pace, "-p", f"wait_for_subscribers:={int(record)}"], env, log_dir)
        children["walker_dp_controller"] = Child(
            "walker_dp_controller", [*ros, "-p", f"initial_speed:={segments[0].speed!r}",
                                     "-p", f"wait_for_subscribers:={watchers}"], env, log_dir)
        run.spin_until(lambda: run.cmd_vel.get_subscription_count() >= watchers, 60,
                       "the controller and recorder to subscribe to cmd_vel",
                       list(children.values()))
        run.send_speed(segments[0].speed)
        run.spin_until(lambda: run.origin_s is not None, 60, "the walk to start",
                       list(children.values()))
        print(f"walker_demo: walking ({time.monotonic() - wall0:.1f} s after start)", flush=True)
        run.last_progress = time.monotonic()
        while not run.finished():
            run.spin_until(lambda: run.finished() or time.monotonic() - run.last_progress > 10.0,
                           run.end_s * 3 + 120, f"sim time {run.end_s:g} s",
                           list(children.values()))
            if not run.finished():
                raise DemoError("no TOP for 10 s of wall time: the walk stalled")
    except (DemoError, FileNotFoundError) as e:
        error = str(e)
    except KeyboardInterrupt:
        error = "interrupted"
    finally:
        codes = stop_all(children, run)
        run.node.destroy_node()
        rclpy.try_shutdown(context=context)
    return run, codes, error, time.monotonic() - wall0, children


def check_bag(bag_dir: Path, figure: Path, published: dict) -> dict:
    """Draw the figure from the bag and compare its counts with the sim's final ones."""
    from walker_sim.bagplot import plot_bag
    fig = plot_bag(bag_dir, figure)
    counts = fig["counts"]
    missing = {t: (n, counts.get(t, 0)) for t, n in published.items() if counts.get(t, 0) != n}
    return {"figure": fig["png"], "bag_counts": counts, "missing": missing,
            "bag_complete": bool(published) and not missing}


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        schedule = [float(x) for x in args.schedule.split(",") if x.strip()]
    except ValueError:
        parser.error(f"--schedule must be comma-separated numbers, got {args.schedule!r}")
    if not schedule or not all(math.isfinite(v) for v in schedule):
        parser.error("--schedule needs at least one finite velocity")
    if not (math.isfinite(args.initial_roll) and abs(args.initial_roll) <= 0.25
            and math.isfinite(args.initial_roll_rate) and abs(args.initial_roll_rate) <= 0.5):
        parser.error("--initial-roll must be in [-0.25, 0.25] rad and --initial-roll-rate in "
                     "[-0.5, 0.5] rad/s")
    if args.hold is None:
        args.hold = 8.0 if args.model.startswith("torso") else 5.0
    if not (math.isfinite(args.hold) and args.hold > 0):
        parser.error(f"--hold must be > 0 s, got {args.hold}")
    if args.domain_id is not None and not 0 <= args.domain_id <= 101:
        parser.error(f"--domain-id must be in 0..101, got {args.domain_id}")
    if not (math.isfinite(args.max_factor) and args.max_factor >= 0):
        parser.error(f"--max-factor must be >= 0, got {args.max_factor}")

    from walker_dp_controller.paths import default_policy_dir
    from walker_dp_controller.policy import PolicyFileError, PolicyLibrary
    from walker_sim.ros_msgs import parse_counts
    try:
        library = PolicyLibrary.load(default_policy_dir(args.model))
    except PolicyFileError as e:
        print(f"walker_demo: cannot load the policies: {e}", file=sys.stderr)
        return 1
    try:
        segments = plan(library, schedule, args.hold)
    except KeyError as e:
        parser.error(str(e.args[0]))
    leg_length = float(library.policies[0].metadata.get("params", {}).get("leg_length", 1.0))

    name = args.name or f"demo_{args.model}_{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    record = not args.no_record
    bag_dir = Path(args.bags_dir) / name
    if record and bag_dir.exists():
        print(f"walker_demo: {bag_dir} exists; choose another --name", file=sys.stderr)
        return 2
    figure = Path(args.figure) if args.figure else bag_dir / "fig6.png"
    log_dir = Path(args.log_dir) if args.log_dir else Path("log") / "demo" / name
    log_dir.mkdir(parents=True, exist_ok=True)
    bag_dir.parent.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    if args.domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(args.domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("PYTHONUNBUFFERED", "1")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = env["ROS_AUTOMATIC_DISCOVERY_RANGE"]

    print(f"walker_demo: {args.model}, {'lockstep' if args.fast else 'real time'}, policies v = "
          f"{', '.join(f'{v:g}' for v in schedule)} m/s, {args.hold:g} s each"
          + (f"; bag {bag_dir}" if record else "; not recording"), flush=True)
    run, codes, error, wall, children = walk(args, segments, leg_length, env, bag_dir, log_dir)
    if run.origin_s:
        print(f"walker_demo: the walk started at sim time {run.origin_s:.3f} s (standing before "
              f"the controller's first answer); the segment times count from there")

    rc = 130 if error == "interrupted" else (1 if error else 0)
    planned = [seg.switch_top for seg in segments]
    find_switches(segments, run.steps)
    late = [f"t = {seg.start_s:g} s by {seg.switch_top - p} step(s)" for seg, p in zip(segments, planned)
            if p is not None and seg.switch_top is not None and seg.switch_top != p]
    if late:
        print(f"walker_demo: switches that reached the controller late: {', '.join(late)} "
              f"(counted from the TOP that got the new policy)")
    results = analyse(segments, run.steps, leg_length)
    sim_s = run.steps[-1].stamp_ns * 1e-9 if run.steps else 0.0
    print("\n" + format_table(results))
    print(f"\n{len(run.steps)} TOPs, {sim_s:.1f} s of sim time in {wall:.1f} s of wall time")
    for key, code in codes.items():
        if code != 0:
            print(f"walker_demo: {key} exited with {code}; output in {children[key].log_path}",
                  file=sys.stderr)
            rc = rc or 1
    published = parse_counts(run.status.items()) if run.status.get("state") == "stopped" else {}
    summary = {"segments": [{"start_s": s.start_s, "v": s.v, "commanded_speed": s.speed,
                             "desired_top_rate": s.desired_rate, "switch_top": s.switch_top,
                             **s.result} for s in results],
               "tops": len(run.steps), "sim_time_s": sim_s, "wall_time_s": wall,
               "exit_codes": codes, "error": error, "bag": str(bag_dir) if record else None,
               "published": published, "bag_counts": {}, "bag_complete": None, "figure": None}
    if record and bag_dir.exists() and codes.get("walker_record") == 0:
        try:
            checked = check_bag(bag_dir, figure, published)
        except ImportError as e:
            print(f"walker_demo: no figure ({e})", file=sys.stderr)
        except Exception as e:  # the bag is there; say why no figure came of it
            print(f"walker_demo: could not read the bag or draw the figure from {bag_dir}: "
                  f"{type(e).__name__}: {e}", file=sys.stderr)
            rc = rc or 1
        else:
            missing = checked.pop("missing")
            summary.update(checked)
            total = sum(checked["bag_counts"].values())
            if not published:
                print(f"bag {bag_dir}: {total} messages (the sim's final counts did not arrive)")
            elif missing:
                print(f"bag {bag_dir}: {total} messages, but NOT every sim message: "
                      + ", ".join(f"{t} {got}/{n}" for t, (n, got) in missing.items()))
                rc = rc or 1
            else:
                print(f"bag {bag_dir}: {total} messages, every message the sim published ("
                      + ", ".join(f"{t} {n}" for t, n in sorted(published.items())) + ")")
            print(f"figure {checked['figure']}")
    if args.summary:
        Path(args.summary).write_text(json.dumps(summary, indent=2) + "\n")
    if error:
        print(f"walker_demo: {error}; process output in {log_dir}", file=sys.stderr)
    return rc


if __name__ == "__main__":
    sys.exit(main())
