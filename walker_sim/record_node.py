"""walker_record: record the walker's topics into a rosbag2 MCAP bag.

Subscriptions are raw (``raw=True``): the CDR bytes go into the bag exactly
as they came off the wire.  ``log_time`` is the receive time and
``publish_time`` the source timestamp of each message (both from the RMW).

Receiving is the bottleneck in rclpy, so the node does not use an executor:
one wait set holds every subscription, and each time it wakes the recorder
takes *all* waiting messages of every ready subscription (``take_message``
in a loop) and hands each subscription's batch to
:class:`walker_sim.bag.BagWriter` in one ``write_many`` call.  (The
``EventsExecutor`` is faster than the SingleThreadedExecutor, but on Jazzy it
cannot deliver the message info that holds the two timestamps.)

SIGINT and SIGTERM (``ros_common.init``: they only set a flag) stop the loop;
the recorder then takes what is still queued, finalizes the bag (summary +
``metadata.yaml``) and prints a count per topic.  After SIGKILL,
``walker_record --recover BAG`` rebuilds the bag.

Usage::

    walker_record [--output DIR] [--topics NAME[:TYPE] ...] [--chunk-size BYTES]
                  [--flush-interval S] [--depth N] [--duration S]
                  [--ros-args -r __ns:=/w1]
    walker_record --recover BAG
"""
from __future__ import annotations

import argparse
import importlib
import sys
import time
from datetime import datetime
from pathlib import Path

import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from walker_sim.bag import (DEFAULT_CHUNK_SIZE, BagError, BagUnreadableError, BagWriter,
                            normalize_type_name, recover_bag)
from walker_sim.bag.metadata import INFINITE
from walker_sim import ros_common
from walker_sim.ros_msgs import TOPIC_QOS

# relative names, so that ``--ros-args -r __ns:=/w1`` records /w1/...
DEFAULT_TOPICS = {
    "hip_state": "sensor_msgs/msg/JointState",          # 1 kHz of sim time
    "top": "sensor_msgs/msg/JointState",                # one per step, transient local
    "step_command": "sensor_msgs/msg/JointState",       # one per step
    "status": "diagnostic_msgs/msg/DiagnosticStatus",   # transient local
    "cmd_vel": "geometry_msgs/msg/Twist",
    "active_policy": "std_msgs/msg/String",             # transient local
    "markers": "visualization_msgs/msg/MarkerArray",    # ~30 Hz
    "stand_law": "std_msgs/msg/Float64MultiArray",      # once, transient local (the standing law)
    "perturbations": "std_msgs/msg/String",             # JSON, transient local: seeds, pushes applied
    "push": "geometry_msgs/msg/Vector3Stamped",         # pushes requested (N s)
    "/clock": "rosgraph_msgs/msg/Clock",                # 1 kHz of sim time
}
# the topics whose publishers keep their last messages for late subscribers (the project's
# QoS table): subscribing transient local too records those published before the recorder
TRANSIENT_LOCAL_TOPICS = frozenset(t for t, (_depth, latched) in TOPIC_QOS.items() if latched)
DEFAULT_DEPTH = 10_000          # reader history: 1 s of hip_state at 10x real time
DEFAULT_FLUSH_INTERVAL = 0.25   # s of wall time a message may wait in the open chunk
DISCOVERY_PERIOD = 0.5          # s between graph queries for topics of unknown type
MATCH_PERIOD = 0.1              # s between checks of each subscription's publisher count
WAIT_TIMEOUT_NS = 50_000_000    # wait-set timeout: how quickly a signal is noticed


def message_class(type_name: str):
    """The Python message class of ``pkg/msg/Type`` (ValueError if not importable)."""
    pkg, ns, name = normalize_type_name(type_name).split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.{ns}"), name)
    except (ImportError, AttributeError):
        raise ValueError(f"message type {type_name!r} is not installed: install the package "
                         f"{pkg!r} in this environment") from None


def qos_to_dict(qos) -> dict:
    """rclpy QoSProfile -> the version-9 dict of :mod:`walker_sim.bag.metadata`."""
    def duration(d):
        ns = d.nanoseconds
        if ns >= (1 << 63) - 1:
            return dict(INFINITE)
        sec, nsec = divmod(ns, 1_000_000_000)
        return {"sec": sec, "nsec": nsec}

    return {
        "history": qos.history.name.lower(),
        "depth": int(qos.depth),
        "reliability": qos.reliability.name.lower(),
        "durability": qos.durability.name.lower(),
        "deadline": duration(qos.deadline),
        "lifespan": duration(qos.lifespan),
        "liveliness": qos.liveliness.name.lower(),
        "liveliness_lease_duration": duration(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


def check_options(parser: argparse.ArgumentParser, opts, checks) -> None:
    """``parser.error`` (exit 2) for the first ``(flag, ok, requirement)`` that is not ok."""
    for flag, ok, requirement in checks:
        if not ok:
            value = getattr(opts, flag.lstrip("-").replace("-", "_"))
            parser.error(f"{flag} must be {requirement}, got {value}")


def parse_topic_spec(spec: str) -> tuple:
    """'name' or 'name:pkg/msg/Type' -> (name, type or None)."""
    name, sep, type_name = spec.partition(":")
    if not name:
        raise ValueError(f"empty topic name in {spec!r}")
    if sep:
        normalize_type_name(type_name)   # ValueError with a clear message
        return name, type_name
    return name, DEFAULT_TOPICS.get(name)


class _Entry:
    """One recorded topic."""

    __slots__ = ("name", "type_name", "sub", "msg_type", "qos", "cid", "count", "publishers")

    def __init__(self, name, type_name, sub, msg_type, qos):
        self.name = name            # resolved (absolute) topic name
        self.type_name = type_name
        self.sub = sub
        self.msg_type = msg_type
        self.qos = qos              # the subscription's QoS profile
        self.cid = None             # channel id, set when the first message arrives
        self.count = 0
        self.publishers = 0         # matched publishers, as last logged


class Recorder(Node):
    """Raw subscriptions drained into a :class:`BagWriter` (no executor)."""

    def __init__(self, writer: BagWriter | None, topics, *, depth: int = DEFAULT_DEPTH,
                 flush_interval: float = DEFAULT_FLUSH_INTERVAL, node_name: str = "walker_record"):
        super().__init__(node_name)
        self.writer = writer
        self.depth = int(depth)
        self.flush_interval = float(flush_interval)
        self.entries: list = []
        self.pending: dict = {}      # resolved name -> given name, type not known yet
        self._wait_set = None
        self._next_discovery = 0.0
        self._next_match_check = 0.0
        for name, type_name in topics:
            if type_name:
                self._subscribe(name, type_name, self._default_qos(name))
            else:
                self.pending[self.resolve_topic_name(name)] = name

    # -- subscriptions --------------------------------------------------------
    def _default_qos(self, name: str) -> QoSProfile:
        tl = name in TRANSIENT_LOCAL_TOPICS or name.rsplit("/", 1)[-1] in TRANSIENT_LOCAL_TOPICS
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.depth,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL if tl
                          else DurabilityPolicy.VOLATILE)

    def _subscribe(self, name: str, type_name: str, qos) -> None:
        msg_type = message_class(type_name)
        sub = self.create_subscription(msg_type, name, lambda *_: None, qos, raw=True)
        self.entries.append(_Entry(sub.topic_name, normalize_type_name(type_name), sub, msg_type,
                                   qos))
        self._wait_set = None   # rebuild with the new subscription

    def _discover(self) -> None:
        """Subscribe to topics of unknown type once a publisher shows up (QoS adapted)."""
        if not self.pending:
            return
        known = dict(self.get_topic_names_and_types())
        for resolved in list(self.pending):
            types = known.get(resolved)
            if not types:
                continue
            infos = self.get_publishers_info_by_topic(resolved)
            reliable = bool(infos) and all(
                i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
            latched = bool(infos) and all(
                i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=self.depth,
                reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
            del self.pending[resolved]
            try:
                self._subscribe(resolved, types[0], qos)
                self.get_logger().info(f"recording {resolved} ({types[0]})")
            except ValueError as exc:
                self.get_logger().error(str(exc))

    def _open_channel(self, e: _Entry) -> int:
        """Add the topic to the bag with the QoS its publishers offer (rosbag2 does the same)."""
        infos = self.get_publishers_info_by_topic(e.name)
        offered = [qos_to_dict(i.qos_profile) for i in infos] or [qos_to_dict(e.qos)]
        e.cid = self.writer.add_topic(e.name, e.type_name, offered)
        return e.cid

    def _log_matches(self) -> None:
        """Log when a subscription gains or loses publishers: from then on nothing they
        publish is missed (a message sent before both sides matched can be)."""
        for e in self.entries:
            n = e.sub.get_publisher_count()
            if n != e.publishers:
                e.publishers = n
                self.get_logger().info(f"{e.name}: {n} publisher{'s' if n != 1 else ''}")

    # -- receiving ------------------------------------------------------------
    def drain(self, e: _Entry, limit: int = 100_000) -> int:
        """Take every queued message of one subscription into the bag."""
        take = e.sub.handle.take_message
        msg_type = e.msg_type
        rows = []
        append = rows.append
        with e.sub.handle:
            for _ in range(limit):
                got = take(msg_type, True)
                if got is None:
                    break
                data, info = got
                append((data, info["received_timestamp"], info["source_timestamp"],
                        info["publication_sequence_number"]))
        if rows:
            self.writer.write_many(e.cid if e.cid is not None else self._open_channel(e), rows)
            e.count += len(rows)
        return len(rows)

    def spin_once(self, timeout_ns: int = WAIT_TIMEOUT_NS) -> int:
        """Wait for messages (at most ``timeout_ns``) and record all that are queued."""
        now = time.monotonic()
        if self.pending and now >= self._next_discovery:
            self._next_discovery = now + DISCOVERY_PERIOD
            self._discover()
        if now >= self._next_match_check:
            self._next_match_check = now + MATCH_PERIOD
            self._log_matches()
        since = self.writer.pending_since
        if since is not None and now - since >= self.flush_interval:
            self.writer.flush()
        if not self.entries:
            time.sleep(timeout_ns * 1e-9)
            return 0
        if self._wait_set is None:
            self._wait_set = _rclpy.WaitSet(len(self.entries), 0, 0, 0, 0, 0,
                                            self.context.handle)
        ws = self._wait_set
        with self.context.handle:
            ws.clear_entities()
            for e in self.entries:
                ws.add_subscription(e.sub.handle)
            ws.wait(timeout_ns)
            ready = set(ws.get_ready_entities("subscription"))
        n = 0
        for e in self.entries:
            if e.sub.handle.pointer in ready:
                n += self.drain(e)
        return n

    def drain_all(self) -> int:
        return sum(self.drain(e) for e in self.entries)

    def counts(self) -> dict:
        return {e.name: e.count for e in self.entries}


def default_bag_dir(namespace: str = "/") -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    ns = namespace.strip("/").replace("/", "_")
    return Path("bags") / (f"walker_{ns}_{stamp}" if ns else f"walker_{stamp}")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="walker_record",
        description="Record the walker's topics (raw CDR) into a rosbag2 MCAP bag directory. "
                    "Stop with Ctrl-C (SIGINT) or SIGTERM; after SIGKILL run "
                    "'walker_record --recover BAG'.",
        epilog="ROS arguments go after --ros-args, e.g. --ros-args -r __ns:=/w1 "
               "(then hip_state is recorded as /w1/hip_state).")
    p.add_argument("-o", "--output", metavar="DIR",
                   help="bag directory to create (default: bags/walker_[<ns>_]YYYYmmdd-HHMMSS)")
    p.add_argument("--topics", nargs="+", metavar="NAME[:TYPE]",
                   help="topics to record instead of the defaults (" + " ".join(DEFAULT_TOPICS)
                        + "); a name outside the defaults needs ':pkg/msg/Type' or is "
                          "subscribed when a publisher appears")
    p.add_argument("--chunk-size", type=int, default=DEFAULT_CHUNK_SIZE, metavar="BYTES",
                   help=f"uncompressed bytes per MCAP chunk, >= 1024 (default {DEFAULT_CHUNK_SIZE}); "
                        "after SIGKILL at most about one chunk is lost")
    p.add_argument("--flush-interval", type=float, default=DEFAULT_FLUSH_INTERVAL, metavar="S",
                   help="write the open chunk once its oldest message is this old, seconds of "
                        f"wall time, > 0 (default {DEFAULT_FLUSH_INTERVAL})")
    p.add_argument("--depth", type=int, default=DEFAULT_DEPTH, metavar="N",
                   help=f"subscription history depth, >= 1 (default {DEFAULT_DEPTH})")
    p.add_argument("--duration", type=float, default=0.0, metavar="S",
                   help="stop after this many seconds of wall time (default 0: until a signal)")
    p.add_argument("--recover", metavar="BAG",
                   help="do not record: rebuild summary and metadata.yaml of BAG (a bag directory "
                        "or .mcap) after the recorder was killed; the damaged file is kept as "
                        "*.mcap.damaged")
    return p


def _recover(bag: str) -> int:
    try:
        report = recover_bag(bag)
    except BagUnreadableError as exc:
        print(f"walker_record: {exc}", file=sys.stderr)
        return 1
    except BagError as exc:
        print(f"walker_record: {exc}", file=sys.stderr)
        return 2
    print(report.describe())
    return 0 if report.messages or not report.repaired else 1


def main(args=None) -> int:
    argv = list(sys.argv if args is None else args)
    parser = build_parser()
    opts = parser.parse_args(remove_ros_args(argv)[1:])
    if opts.recover:
        return _recover(opts.recover)
    check_options(parser, opts, [("--chunk-size", opts.chunk_size >= 1024, ">= 1024 bytes"),
                                 ("--flush-interval", opts.flush_interval > 0, "> 0 s"),
                                 ("--depth", opts.depth >= 1, ">= 1"),
                                 ("--duration", opts.duration >= 0, ">= 0 s")])
    try:
        topics = [parse_topic_spec(s) for s in (opts.topics or DEFAULT_TOPICS)]
        for _name, type_name in topics:
            if type_name:
                message_class(type_name)
    except ValueError as exc:
        parser.error(str(exc))

    stop = ros_common.init(argv)   # SIGINT/SIGTERM set the flag
    node = writer = None
    try:
        # subscribe first (nothing is taken before spinning), then name the bag after the namespace
        node = Recorder(None, topics, depth=opts.depth, flush_interval=opts.flush_interval)
        bag_dir = Path(opts.output) if opts.output else default_bag_dir(node.get_namespace())
        try:
            writer = node.writer = BagWriter(bag_dir, chunk_size=opts.chunk_size)
        except BagError as exc:
            print(f"walker_record: {exc}", file=sys.stderr)
            return 2
        print(f"walker_record: recording {', '.join(e.name for e in node.entries)}"
              + (f" (waiting for {', '.join(node.pending)})" if node.pending else "")
              + f" to {bag_dir}", flush=True)
        deadline = time.monotonic() + opts.duration if opts.duration else None
        while not stop.is_set() and rclpy.ok():
            node.spin_once()
            if deadline is not None and time.monotonic() >= deadline:
                break
        node.drain_all()   # what arrived before the signal
    finally:
        if writer is not None:
            writer.close()
        if node is not None and writer is not None:
            counts = node.counts()
            print(f"walker_record: wrote {sum(counts.values())} messages to {writer.bag_dir}")
            for name, n in counts.items():
                print(f"  {name}: {n}")
            sys.stdout.flush()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
