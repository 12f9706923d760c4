"""Soak benchmark: long lockstep walking with random speed commands, recorded (not in ``make bench``).

Runs ``walker_record``, ``walker_sim`` (lockstep, capped at ``--max-factor``
times real time) and ``walker_dp_controller`` on their own ROS domain for
``--minutes`` of wall time.  A seeded random schedule sends a ``cmd_vel``
every 2-10 s of sim time: a speed drawn uniformly from the library's range.
At the end it prints

* falls and process exits (there should be none);
* messages lost: the sim's published counts (its final status) minus the
  messages in the bag, counted by scanning every record of the MCAP file with
  the ``mcap`` reader (independent of the recorder's own summary);
* resident memory (VmRSS) of each node, sampled every minute: start, end,
  the largest step between samples, the growth per minute after the first
  minute and the samples;
* the sim time walked, TOPs and speed commands.

Usage: ``python benchmarks/bench_soak.py [--minutes 30] [--max-factor 3] [--seed 1]``
(``make soak``).  A benchmark prints; it asserts nothing.
"""
from __future__ import annotations

import argparse
import datetime
import platform
import random
import sys
import tempfile
import time
from pathlib import Path

from geometry_msgs.msg import Twist
from sensor_msgs.msg import JointState

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "test"))
from bench_ros import Bench  # noqa: E402
from ros_procs import Proc, exe, ros_env  # noqa: E402

from walker_dp_controller.paths import default_policy_dir  # noqa: E402
from walker_dp_controller.policy import PolicyLibrary  # noqa: E402
from walker_sim.ros_msgs import parse_counts  # noqa: E402
from walker_sim.ros_common import qos_profile  # noqa: E402


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def count_mcap(bag: Path) -> tuple:
    """(messages per topic, by reading every message record of the bag's MCAP files; chunks,
    from their summaries)."""
    from mcap.reader import make_reader
    counts: dict = {}
    chunks = 0
    for f in sorted(bag.glob("*.mcap")):
        with open(f, "rb") as fh:
            reader = make_reader(fh)
            for _schema, channel, _msg in reader.iter_messages():
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
            summary = reader.get_summary()
            chunks += summary.statistics.chunk_count if summary and summary.statistics else 0
    return counts, chunks


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=30.0, help="wall minutes to walk (default 30)")
    ap.add_argument("--max-factor", type=float, default=3.0,
                    help="lockstep_max_factor of the sim (default 3)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the speed schedule (default 1)")
    ap.add_argument("--domain-id", type=int, default=91, help="ROS_DOMAIN_ID (default 91)")
    ap.add_argument("--keep", help="keep the bag in this folder (default: a temporary one)")
    args = ap.parse_args(argv)

    lib = PolicyLibrary.load(default_policy_dir("planar"))
    lo, hi = lib.speed_range
    rng = random.Random(args.seed)
    tmp = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="soak_"))
    tmp.mkdir(parents=True, exist_ok=True)
    env = ros_env(args.domain_id, tmp / "ros_log")
    bag = tmp / "soak_bag"
    bench = Bench(args.domain_id)
    tops = []
    bench.node.create_subscription(JointState, "top", lambda m: tops.append(m), qos_profile("top"))
    cmd_vel = bench.node.create_publisher(Twist, "cmd_vel", qos_profile("cmd_vel"))
    procs = {
        "walker_record": Proc([exe("walker_record"), "--output", bag], env, tmp / "rec.log"),
        "walker_sim": Proc([exe("walker_sim"), "--ros-args", "-p", "real_time_factor:=0.0",
                            "-p", f"lockstep_max_factor:={args.max_factor!r}",
                            "-p", "wait_for_subscribers:=1"], env, tmp / "sim.log"),
        "walker_dp_controller": Proc([exe("walker_dp_controller"), "--ros-args", "-p",
                                      "initial_speed:=1.0"], env, tmp / "ctl.log"),
    }
    rss = {k: [] for k in procs}
    commands = 0
    fell = False
    exits = {}
    try:
        bench.spin_until(bench.walking, 120, list(procs.values()))
        t_end = time.monotonic() + 60.0 * args.minutes
        next_cmd = float(bench.status[-1][1]["sim_time"]) + rng.uniform(2.0, 10.0)
        next_rss = 0.0
        while time.monotonic() < t_end:
            bench.spin_for(0.2)
            now = time.monotonic()
            for k, p in procs.items():
                if not p.alive():
                    exits[k] = p.returncode
            if exits:
                break
            st = bench.status[-1][1]
            if st.get("fallen") == "true":
                fell = True
                break
            if now >= next_rss:
                next_rss = now + 60.0
                for k, p in procs.items():
                    rss[k].append(rss_mib(p.popen.pid))
            if float(st["sim_time"]) >= next_cmd:
                m = Twist()
                m.linear.x = rng.uniform(lo, hi)
                cmd_vel.publish(m)
                commands += 1
                next_cmd = float(st["sim_time"]) + rng.uniform(2.0, 10.0)
        for k, p in procs.items():
            if p.alive():
                rss[k].append(rss_mib(p.popen.pid))
        sim_time = float(bench.status[-1][1]["sim_time"])
        procs["walker_sim"].stop()
        bench.spin_until(lambda: bench.status[-1][1].get("state") == "stopped", 30)
        published = parse_counts(bench.status[-1][1].items())
        procs["walker_dp_controller"].stop()
        rec_rc = procs["walker_record"].stop(timeout=120)
        t0 = time.monotonic()
        recorded, chunks = count_mcap(bag)
        scan_s = time.monotonic() - t0
    finally:
        for p in procs.values():
            if p.alive():
                p.stop()
        bench.close()

    print(f"soak: {datetime.date.today()}, {platform.node()}, {args.minutes:g} min wall, "
          f"lockstep capped at {args.max_factor:g}x, seed {args.seed}")
    print(f"sim time walked       {sim_time:.0f} s ({sim_time / 60.0:.1f} min); "
          f"{len(tops)} TOPs seen; {commands} speed commands")
    print(f"falls                 {'YES' if fell else 'none'}; process exits during the run: "
          f"{exits or 'none'}; recorder exit {rec_rc}")
    lost = {t: n - recorded.get(t, 0) for t, n in published.items()}
    total = sum(published.values())
    print(f"messages              {total} published, {sum(recorded.values())} in the bag "
          f"in {chunks} chunks (scanned in {scan_s:.0f} s); lost per topic: {lost}")
    for k, series in rss.items():
        if series:
            steps = [b - a for a, b in zip(series, series[1:])]
            # growth per minute after the first minute (start-up), the last sample at the end
            rate = (series[-1] - series[1]) / (len(series) - 2) if len(series) > 2 else 0.0
            print(f"RSS {k:22s} start {series[0]:7.1f} MiB, end {series[-1]:7.1f} MiB, "
                  f"largest 1-min step {max(steps, default=0.0):+.1f} MiB, "
                  f"{rate:+.2f} MiB/min after the first minute ({len(series)} samples: "
                  + " ".join(f"{v:.1f}" for v in series) + ")")
    return 0


if __name__ == "__main__":
    sys.exit(main())
