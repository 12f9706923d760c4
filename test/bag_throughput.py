"""Measure walker_record's throughput (not a test; run it by hand).

    AMENT_PREFIX_PATH=$PWD/.venv .venv/bin/python test/bag_throughput.py [RATE ...]

For each RATE (messages per second, hip_state and /clock half each, default
10000 20000 30000 40000) this process publishes pre-serialized JointState and
Clock messages for --seconds, paced, while a walker_record subprocess records
them; it prints the rate reached and how many messages the bag lacks.
Publishers are reliable keep_last(--pub-depth): the simulator's hip_state and
/clock use depth 1000.  ``--tree DIR`` (repeatable) runs the recorder from
another source tree, e.g. an older revision, alternating with the others;
each line also gives the recorder's CPU time per message recorded.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bag_msgs import clock_cdr, joint_state_cdr  # noqa: E402
from ros_procs import Probe, Proc, exe, ros_env  # noqa: E402
from bag_ros import matched, stop  # noqa: E402


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure(rate: float, seconds: float, domain: int, pub_depth: int, workdir: Path,
            run: int = 0, tree: str = "") -> dict:
    import signal

    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from walker_sim.bag import read_bag

    bag = workdir / f"bag_{run}_{int(rate)}_{pub_depth}"
    qos = QoSProfile(depth=pub_depth, reliability=ReliabilityPolicy.RELIABLE)
    n = int(rate * seconds / 2)
    hips = [joint_state_cdr(i) for i in range(1000)]
    clks = [clock_cdr(i) for i in range(1000)]
    with Probe(domain, "bench_pub") as probe, \
            Proc([exe("walker_record"), "--output", bag, "--topics", "hip_state", "/clock",
                  "--ros-args", "-r", "__ns:=/bench"],
                 ros_env(domain, workdir, {"PYTHONPATH": tree} if tree else None),
                 workdir / f"rec_{run}.log") as rec:
        hip = probe.node.create_publisher(JointState, "/bench/hip_state", qos)
        clk = probe.node.create_publisher(Clock, "/clock", qos)
        probe.wait_for(lambda: matched(rec, "/bench/hip_state") and matched(rec, "/clock")
                       and hip.get_subscription_count() > 0 and clk.get_subscription_count() > 0,
                       30, "walker_record", procs=[rec])
        period = 2.0 / rate
        cpu0 = cpu_seconds(rec.popen.pid)
        t0 = time.perf_counter()
        for i in range(n):
            hip.publish(hips[i % 1000])
            clk.publish(clks[i % 1000])
            if i % 10 == 9 and (ahead := t0 + (i + 1) * period - time.perf_counter()) > 0:
                time.sleep(ahead)
        dt = time.perf_counter() - t0
        _quiet_wait(lambda: read_bag(bag)[1].messages >= 2 * n, 15)   # lost ones never come
        cpu = cpu_seconds(rec.popen.pid) - cpu0
        rc, _out = stop(rec, signal.SIGINT)
    _msgs, report = read_bag(bag)
    return {"target": rate, "published": 2 * n, "publish_rate": 2 * n / dt,
            "recorded": report.messages, "lost": 2 * n - report.messages, "rc": rc,
            "per_topic": report.per_topic,
            "cpu_us": cpu / max(1, report.messages) * 1e6}


def _quiet_wait(cond, timeout: float) -> bool:
    """Wait for ``cond`` up to ``timeout`` s; False if it never held (messages were lost)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.1)
    return False


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("rates", nargs="*", type=float, default=[10000, 20000, 30000, 40000])
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--pub-depth", type=int, default=1000)
    p.add_argument("--domain", type=int, default=59)
    p.add_argument("--tree", action="append", default=[], metavar="DIR",
                   help="run the recorder from this source tree (PYTHONPATH), e.g. an older "
                        "revision from 'git archive REV walker_sim | tar -x -C DIR'; repeat "
                        "to alternate (default: this checkout)")
    p.add_argument("--repeat", type=int, default=1, help="rounds over the rates and trees")
    a = p.parse_args()
    trees = a.tree or [""]
    with tempfile.TemporaryDirectory() as tmp:
        k = 0
        for _round in range(a.repeat):
            for rate in a.rates:
                for tree in trees:
                    k += 1
                    r = measure(rate, a.seconds, a.domain, a.pub_depth, Path(tmp), k, tree)
                    print(f"{tree or '.':>20} target {r['target']:6.0f} msg/s  published "
                          f"{r['published']:7d} at {r['publish_rate']:6.0f} msg/s  recorded "
                          f"{r['recorded']:7d}  lost {r['lost']:6d}  recorder CPU "
                          f"{r['cpu_us']:5.1f} us/msg  (exit {r['rc']})", flush=True)


if __name__ == "__main__":
    main()
