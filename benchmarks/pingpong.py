"""The floor under the TOP -> step_command latency: a bare two-process rclpy round trip.

One process (``--echo``) answers every ``std_msgs/UInt64`` on ``ping`` with the
same message on ``pong``; the other publishes a ping every ``--period-ms``,
waits for its pong and takes the wall time between (``time.monotonic_ns``).
Both ends spin an ``EventsExecutor`` (as the sim and the controller do) with
reliable, volatile, keep-last-10 QoS (the ``step_command`` profile): no model,
no lookup, no message building beyond the one integer.  ``bench_ros.py``
prints it beside the sim's own latency; alone it prints p50/p99.

Usage: ``python benchmarks/pingpong.py [--count 2000] [--period-ms 5] [--domain-id 97]``.
A benchmark prints; it asserts nothing.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

import rclpy
from rclpy.context import Context
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt64

WARM_UP = 50
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)


def _node(name: str, domain_id: int):
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = Node(name, context=context)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    return context, node, executor


def echo(domain_id: int) -> int:
    context, node, executor = _node("pingpong_echo", domain_id)
    pub = node.create_publisher(UInt64, "pong", QOS)
    node.create_subscription(UInt64, "ping", pub.publish, QOS)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    try:
        while not stop:
            executor.spin_once(timeout_sec=0.05)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return 0


def round_trips(count: int = 2000, period_ms: float = 5.0, domain_id: int = 97) -> list:
    """Round-trip times in ms, one per ping (a ping without its pong within 1 s is left out)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    peer = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--echo",
                             "--domain-id", str(domain_id)], env=env)
    context, node, executor = _node("pingpong", domain_id)
    got = []
    node.create_subscription(UInt64, "pong", lambda m: got.append(m.data), QOS)
    pub = node.create_publisher(UInt64, "ping", QOS)
    out = []
    try:
        end = time.monotonic() + 30
        while (pub.get_subscription_count() == 0 or not node.count_publishers("pong")) \
                and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        for i in range(WARM_UP + count):     # the first WARM_UP warm the path up and are not kept
            t0 = time.monotonic_ns()
            pub.publish(UInt64(data=i))
            deadline = time.monotonic() + 1.0
            while (not got or got[-1] != i) and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.01)
            if got and got[-1] == i and i >= WARM_UP:
                out.append((time.monotonic_ns() - t0) * 1e-6)
            time.sleep(max(0.0, period_ms * 1e-3 - (time.monotonic_ns() - t0) * 1e-9))
    finally:
        peer.send_signal(signal.SIGTERM)
        try:
            peer.wait(10)
        except subprocess.TimeoutExpired:
            peer.kill()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--count", type=int, default=2000)
    ap.add_argument("--period-ms", type=float, default=5.0)
    ap.add_argument("--domain-id", type=int, default=97)
    ap.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.echo:
        return echo(args.domain_id)
    from bench_ros import pct       # the benchmarks' one percentile (bench_ros imports this module)
    rtt = round_trips(args.count, args.period_ms, args.domain_id)
    if not rtt:
        print("pingpong: no round trip completed", file=sys.stderr)
        return 1
    print(f"bare rclpy ping-pong round trip  p50 {pct(rtt, 50):.2f} ms  p99 {pct(rtt, 99):.2f} ms  "
          f"(n={len(rtt)} of {args.count}, EventsExecutor both ends)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
