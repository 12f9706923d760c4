"""walker_replay: publish a bag's messages back on their topics with the recorded timing.

The recorded CDR bytes are published as they are (``publisher.publish(bytes)``),
on the recorded (absolute) topic names, with publishers made from the recorded
type names and the QoS the original publishers offered (reliability and
durability; depth ``--depth``).  Messages go out in file order, which is the
order the recorder received them, spaced by their receive times divided by
``--rate``.

A truncated or corrupt bag is replayed as far as it is readable; what was lost
is printed.  Exit status: 0 if something was published, 1 if nothing could be
read, 2 for bad arguments.

Usage::

    walker_replay BAG [--rate FACTOR] [--topics NAME ...] [--no-clock]
                  [--wait-subscribers S] [--depth N]
"""
from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time

import rclpy
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from walker_sim.bag import BagError, BagReader
from walker_sim.record_node import check_options, message_class

CLOCK_TOPIC = "/clock"
# Reliable repairs of a sample lost on the way need it still in the history, and acks can take
# the 3 s heartbeat period: keep a few seconds of a 1 kHz topic at 2x (or a short bag whole).
DEFAULT_DEPTH = 10_000


def select_topics(available, wanted, no_clock: bool) -> list:
    """Recorded topic names to replay.  A wanted name without a leading '/' also matches
    any recorded name ending in '/<name>' (so 'hip_state' finds '/w1/hip_state').
    Raises ValueError naming the available topics if a wanted name matches nothing."""
    names = list(available)
    if wanted:
        chosen = []
        for w in wanted:
            hits = [n for n in names if n == w or (not w.startswith("/") and n.endswith("/" + w))]
            if not hits:
                raise ValueError(f"topic {w!r} is not in the bag; it has: {', '.join(names) or 'none'}")
            chosen += [h for h in hits if h not in chosen]
        names = chosen
    if no_clock:
        names = [n for n in names if n != CLOCK_TOPIC]
    return names


def publisher_qos(offered: list, depth: int) -> QoSProfile:
    """Reliable / transient local if the recorded publishers all offered it."""
    reliable = not offered or all(q.get("reliability") == "reliable" for q in offered)
    latched = bool(offered) and all(q.get("durability") == "transient_local" for q in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def wait_for_subscribers(publishers: dict, timeout_s: float) -> list:
    """Wait until every publisher has a subscriber; returns the topics still without one."""
    deadline = time.monotonic() + timeout_s
    while True:
        missing = [t for t, p in publishers.items() if p.get_subscription_count() == 0]
        if not missing or time.monotonic() >= deadline:
            return missing
        time.sleep(0.01)


def wait_for_acks(publishers, timeout_s: float) -> None:
    """Let reliable subscribers acknowledge the last messages before the publishers go away.

    Acks can take one heartbeat period (3 s in Fast DDS), so all publishers wait
    at once, in threads, rather than one after the other.
    """
    threads = [threading.Thread(target=p.wait_for_all_acked, args=(Duration(seconds=timeout_s),),
                                daemon=True) for p in publishers]
    for t in threads:
        t.start()
    try:
        for t in threads:
            t.join()
    except KeyboardInterrupt:
        pass


def replay(reader: BagReader, publishers: dict, rate: float = 1.0) -> dict:
    """Publish the bag's messages on ``publishers`` (topic -> Publisher); returns counts.

    Stops early on SIGINT/SIGTERM (KeyboardInterrupt).
    """
    counts = {t: 0 for t in publishers}
    t_bag0 = None
    t_wall0 = 0.0
    try:
        for msg in reader.messages(list(publishers)):
            if t_bag0 is None:
                t_bag0, t_wall0 = msg.log_time_ns, time.monotonic()
            delay = t_wall0 + (msg.log_time_ns - t_bag0) * 1e-9 / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            publishers[msg.topic].publish(msg.data)
            counts[msg.topic] += 1
    except KeyboardInterrupt:
        pass
    return counts


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="walker_replay",
        description="Publish a bag's messages (recorded CDR bytes) back on their topics with the "
                    "recorded timing. A damaged bag is replayed as far as it is readable.")
    p.add_argument("bag", metavar="BAG", help="bag directory (or .mcap file) written by walker_record")
    p.add_argument("--rate", type=float, default=1.0, metavar="FACTOR",
                   help="playback speed, > 0: 2 plays twice as fast (default 1.0)")
    p.add_argument("--topics", nargs="+", metavar="NAME",
                   help="only these recorded topics ('hip_state' also matches '/w1/hip_state')")
    p.add_argument("--no-clock", action="store_true",
                   help=f"do not publish the recorded {CLOCK_TOPIC} (e.g. when a simulator "
                        "already publishes one)")
    p.add_argument("--wait-subscribers", type=float, default=0.0, metavar="S",
                   help="before playing, wait up to S seconds until every topic has a subscriber "
                        "(default 0: start at once)")
    p.add_argument("--depth", type=int, default=DEFAULT_DEPTH, metavar="N",
                   help=f"publisher history depth, >= 1 (default {DEFAULT_DEPTH})")
    return p


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def main(args=None) -> int:
    argv = list(sys.argv if args is None else args)
    parser = build_parser()
    opts = parser.parse_args(remove_ros_args(argv)[1:])
    check_options(parser, opts, [("--rate", math.isfinite(opts.rate) and opts.rate > 0,
                                  "a number > 0"),
                                 ("--depth", opts.depth >= 1, ">= 1"),
                                 ("--wait-subscribers", opts.wait_subscribers >= 0, ">= 0 s")])
    try:
        reader = BagReader(opts.bag)
        topics = reader.topics()
    except BagError as exc:
        parser.error(str(exc))
    except OSError as exc:
        parser.error(f"cannot read {opts.bag}: {exc}")
    if not topics:
        print(f"walker_replay: nothing could be read from {opts.bag}:\n{reader.report.describe()}",
              file=sys.stderr)
        return 1
    try:
        names = select_topics(topics, opts.topics, opts.no_clock)
    except ValueError as exc:
        parser.error(str(exc))

    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, _raise_interrupt)
    signal.signal(signal.SIGTERM, _raise_interrupt)
    node = rclpy.create_node("walker_replay")
    try:
        publishers = {}
        for name in names:
            info = topics[name]
            try:
                publishers[name] = node.create_publisher(
                    message_class(info.type_name), name, publisher_qos(info.offered_qos_profiles,
                                                                       opts.depth))
            except ValueError as exc:
                print(f"walker_replay: skipping {name}: {exc}", file=sys.stderr)
        if opts.wait_subscribers > 0:
            try:
                missing = wait_for_subscribers(publishers, opts.wait_subscribers)
            except KeyboardInterrupt:
                return 1
            if missing:
                print(f"walker_replay: no subscriber after {opts.wait_subscribers} s on "
                      f"{', '.join(missing)}; playing anyway", file=sys.stderr)
        counts = replay(reader, publishers, opts.rate)
        wait_for_acks(publishers.values(), 5.0)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    total = sum(counts.values())
    print(f"walker_replay: published {total} messages from {opts.bag}")
    for name, n in counts.items():
        print(f"  {name}: {n}")
    report = reader.report
    if not report.ok:
        print(report.describe(), file=sys.stderr if total == 0 else sys.stdout)
    if total == 0:
        print(f"walker_replay: nothing could be replayed from {opts.bag}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
