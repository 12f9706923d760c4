"""Benchmark of the ROS layer: pacing, lockstep speed, message loss, command latency, CPU.

Runs the real executables (``walker_sim``, ``walker_dp_controller`` and, if
it is installed, ``walker_record``) on their own ROS domain and prints one
compact table:

* paced (real_time_factor 1.0): ``hip_state`` rate and period p50/p99/max
  over ``--seconds`` (from the publisher's source timestamps: the sim's
  pacing; and from the receive timestamps of a subscriber in this process);
* lockstep (real_time_factor 0.0): achieved real-time factor over
  ``--lockstep-seconds`` with the recorder running, and messages lost
  (published, from the sim's final status counts, minus recorded, read back
  from the bag with rosbags); without a recorder, a raw subscriber here
  stands in for it and losses are counted from its sequence numbers;
* TOP-to-step_command latency as the sim measures it (wall time from
  publishing a TOP to the command arriving in the sim's callback), p50/p99;
* the same round seen from outside, hop by hop: raw subscriptions here to
  ``top`` and ``step_command`` take the RMW's source (publish) and receive
  timestamps of both, matched by the header stamp the command copies from
  its TOP: TOP publish -> received here, TOP publish -> command published
  (transport plus the controller), command publish -> received here, and TOP
  publish -> command received here; the sim's total minus the controller's
  part is the command's way back into the sim (medians, not paired);
* beside them, the bare two-process rclpy ping-pong (``pingpong.py``,
  EventsExecutor both ends): the floor under any round trip;
* CPU of each process over each window, in % of one core.

Usage: ``python benchmarks/bench_ros.py [--seconds 60] [--lockstep-seconds 20]``.
A benchmark prints; it asserts nothing.
"""
from __future__ import annotations

import argparse
import datetime
import importlib.util
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "test"))
from ros_procs import Proc, exe, raw_stamp_ns, ros_env  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import pingpong  # noqa: E402

from walker_sim.ros_msgs import parse_counts  # noqa: E402
from walker_sim.ros_common import qos_profile  # noqa: E402

CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


class CpuMeter:
    def __init__(self, procs: dict):
        self.procs = procs
        self.t0 = time.monotonic()
        self.c0 = {k: cpu_seconds(p.popen.pid) for k, p in procs.items()}

    def percent(self) -> dict:
        dt = time.monotonic() - self.t0
        return {k: 100.0 * (cpu_seconds(p.popen.pid) - self.c0[k]) / dt for k, p in self.procs.items()}


def pct(values, q):
    s = sorted(values)
    if not s:
        return float("nan")
    return s[min(len(s) - 1, int(round(q / 100.0 * (len(s) - 1))))]


class HopProbe:
    """Outside timestamps of each TOP -> step_command round (see the module docstring)."""

    def __init__(self, node):
        self.tops: dict = {}    # header stamp ns -> (source ns, received ns)
        self.cmds: dict = {}
        for topic, store in (("top", self.tops), ("step_command", self.cmds)):
            node.create_subscription(JointState, topic, self._taker(store), qos_profile(topic),
                                     raw=True)

    @staticmethod
    def _taker(store):
        def on(data, info):
            store.setdefault(raw_stamp_ns(data), (info["source_timestamp"], info["received_timestamp"]))
        return on

    def clear(self):
        self.tops.clear()
        self.cmds.clear()

    def hops(self) -> dict:
        """name -> ms per round, for the rounds whose TOP and command were both seen."""
        pairs = [(self.tops[k], c) for k, c in self.cmds.items() if k in self.tops]
        return {"TOP publish -> received outside": [(t[1] - t[0]) * 1e-6 for t, _c in pairs],
                "TOP publish -> command published": [(c[0] - t[0]) * 1e-6 for t, c in pairs],
                "command publish -> received outside": [(c[1] - c[0]) * 1e-6 for _t, c in pairs],
                "TOP publish -> command received outside": [(c[1] - t[0]) * 1e-6 for t, c in pairs]}


class Bench:
    def __init__(self, domain_id: int):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node("bench", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.status: list = []          # (wall monotonic s, values dict)
        self.node.create_subscription(DiagnosticStatus, "status", self._on_status,
                                      qos_profile("status", depth=100))

    def _on_status(self, msg):
        self.status.append((time.monotonic(), {kv.key: kv.value for kv in msg.values}))

    def spin_until(self, predicate, timeout: float, procs=()):
        end = time.monotonic() + timeout
        while not predicate():
            for p in procs:
                if not p.alive():
                    raise RuntimeError(f"{p.argv[0]} exited:\n{p.output()[-2000:]}")
            if time.monotonic() > end:
                raise RuntimeError("timed out")
            self.executor.spin_once(timeout_sec=0.01)

    def spin_for(self, seconds: float):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def walking(self):
        return self.status and self.status[-1][1].get("state") == "walking"

    def applied(self) -> int:
        return int(self.status[-1][1].get("commands_applied", 0)) if self.status else 0

    def latencies(self, after: int) -> list:
        """ms from TOP to command, one per command applied after the first ``after``."""
        seen, out = set(), []
        for _t, v in self.status:
            n = int(v.get("commands_applied", 0))
            lat = int(v.get("command_latency_us", -1))
            if n > after and n not in seen and lat >= 0:
                seen.add(n)
                out.append(lat / 1000.0)
        return out

    def close(self):
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def paced(args, env, tmp: Path) -> dict:
    bench = Bench(args.domain_id)
    recv, src, stamps = [], [], []

    def on_hip(data, info):
        recv.append(info["received_timestamp"])
        src.append(info["source_timestamp"])
        stamps.append(raw_stamp_ns(data))
    bench.node.create_subscription(JointState, "hip_state", on_hip, qos_profile("hip_state"),
                                   raw=True)
    probe = HopProbe(bench.node)
    sim = Proc([exe("walker_sim")], env, tmp / "paced_sim.log")
    ctl = Proc([exe("walker_dp_controller"), "--ros-args", "-p", "initial_speed:=1.137"],
               env, tmp / "paced_ctl.log")
    try:
        bench.spin_until(bench.walking, 30, [sim, ctl])
        recv.clear()
        src.clear()
        stamps.clear()
        probe.clear()
        n0 = bench.applied()
        late0 = int(bench.status[-1][1]["commands_late"])
        cpu = CpuMeter({"walker_sim": sim, "walker_dp_controller": ctl})
        bench.spin_for(args.seconds)
        cpu_pct = cpu.percent()
        lat = bench.latencies(n0)
        rtf = (stamps[-1] - stamps[0]) / (src[-1] - src[0])
        late = int(bench.status[-1][1]["commands_late"]) - late0
    finally:
        sim.stop()
        ctl.stop()
        bench.close()

    def stats(ts):
        periods = [(b - a) * 1e-6 for a, b in zip(ts, ts[1:])]
        rate = (len(ts) - 1) / ((ts[-1] - ts[0]) * 1e-9)
        return rate, pct(periods, 50), pct(periods, 99), max(periods)
    return {"source": stats(src), "received": stats(recv), "n": len(recv), "cpu": cpu_pct,
            "latency": lat, "late": late, "rtf": rtf, "hops": probe.hops()}


def lockstep(args, env, tmp: Path) -> dict:
    have_recorder = not args.no_record and importlib.util.find_spec("walker_sim.record_node") is not None
    bench = Bench(args.domain_id)
    procs = {}
    received = {"n": 0, "last_seq": None, "gaps": 0}
    bag = tmp / "bench_bag"
    if have_recorder:
        procs["walker_record"] = Proc([exe("walker_record"), "--output", bag], env, tmp / "rec.log")
    else:
        def on_hip(data, info):
            received["n"] += 1
            seq = info["publication_sequence_number"]
            if received["last_seq"] is not None and seq != received["last_seq"] + 1:
                received["gaps"] += seq - received["last_seq"] - 1
            received["last_seq"] = seq
        bench.node.create_subscription(JointState, "hip_state", on_hip, qos_profile("hip_state"),
                                       raw=True)
    procs["walker_sim"] = Proc([exe("walker_sim"), "--ros-args", "-p", "real_time_factor:=0.0",
                                "-p", f"lockstep_max_factor:={args.max_factor!r}",
                                "-p", f"wait_for_subscribers:={1 if have_recorder else 0}"],
                               env, tmp / "lock_sim.log")
    procs["walker_dp_controller"] = Proc([exe("walker_dp_controller"), "--ros-args", "-p",
                                          "initial_speed:=1.137"], env, tmp / "lock_ctl.log")
    probe = HopProbe(bench.node)
    result = {"recorder": have_recorder}
    try:
        bench.spin_until(bench.walking, 60, list(procs.values()))
        probe.clear()
        cpu = CpuMeter(procs)
        t0, s0 = bench.status[-1][0], float(bench.status[-1][1]["sim_time"])
        n0 = bench.applied()
        bench.spin_for(args.lockstep_seconds)
        t1, s1 = bench.status[-1][0], float(bench.status[-1][1]["sim_time"])
        result["rtf"] = (s1 - s0) / (t1 - t0)
        result["cpu"] = cpu.percent()
        result["latency"] = bench.latencies(n0)
        result["hops"] = probe.hops()
        procs["walker_sim"].stop()
        procs["walker_dp_controller"].stop()
        bench.spin_until(lambda: bench.status[-1][1].get("state") == "stopped", 10)
        published = parse_counts(bench.status[-1][1].items())
        result["published"] = published
        if have_recorder:
            rc = procs["walker_record"].stop(timeout=60)
            result["recorder_rc"] = rc
            result["recorded"] = count_bag(bag)
        else:
            bench.spin_for(1.0)
            result["recorded"] = {"/hip_state": received["n"]}
            result["seq_gaps"] = received["gaps"]
    finally:
        for p in procs.values():
            if p.alive():
                p.stop()
        bench.close()
    return result


def count_bag(bag: Path) -> dict:
    from rosbags.rosbag2 import Reader
    counts: dict = {}
    with Reader(bag) as reader:
        for conn, _t, _raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    return counts


def hop_rows(mode: str, hops: dict, sim_total: list, rows: list) -> None:
    """The outside hops of ``mode``'s rounds, then the sim's total minus the controller's part."""
    for name, ms in hops.items():
        rows.append((f"{mode} {name}", f"p50 {pct(ms, 50):.2f} ms", f"p99 {pct(ms, 99):.2f} ms  (n={len(ms)})"))
    ctl = hops["TOP publish -> command published"]
    if ctl and sim_total:
        rows.append((f"{mode} command publish -> in sim (sim total - above)",
                     f"p50 {pct(sim_total, 50) - pct(ctl, 50):.2f} ms", "difference of medians"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0,
                    help="s of wall time to measure the paced hip_state rate (default 60)")
    ap.add_argument("--lockstep-seconds", type=float, default=20.0,
                    help="s of wall time to run lockstep (default 20)")
    ap.add_argument("--domain-id", type=int, default=90, help="ROS_DOMAIN_ID to use (default 90)")
    ap.add_argument("--max-factor", type=float, default=0.0,
                    help="lockstep_max_factor of the sim in the lockstep run (default 0: no cap)")
    ap.add_argument("--pingpong", type=int, default=2000, metavar="N",
                    help="round trips of the bare rclpy ping-pong baseline (default 2000; 0: skip)")
    ap.add_argument("--no-record", action="store_true",
                    help="lockstep without walker_record even if it is installed")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench_ros_") as d:
        tmp = Path(d)
        env = ros_env(args.domain_id, tmp)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        os.environ.setdefault("ROS_LOG_DIR", str(tmp))
        rtt = pingpong.round_trips(args.pingpong, domain_id=args.domain_id) if args.pingpong else []
        p = paced(args, env, tmp)
        lk = lockstep(args, env, tmp)
    print(f"\nbench_ros  {datetime.date.today()}  {platform.node()}  "
          f"{os.cpu_count()} CPUs  Python {platform.python_version()}")
    rows = []
    for label, key in (("publisher (source stamps)", "source"), ("subscriber (receive stamps)", "received")):
        rate, p50, p99, mx = p[key]
        rows.append((f"paced hip_state, {label}", f"{rate:.2f} Hz",
                     f"period p50 {p50:.3f} / p99 {p99:.3f} / max {mx:.2f} ms"))
    rows.append(("paced: messages in window", str(p["n"]), f"{args.seconds:g} s"))
    rows.append(("paced real-time factor", f"{p['rtf']:.4f}",
                 "sim time (header stamps) over publish time (source stamps)"))
    lat = p["latency"]
    rows.append(("paced TOP -> command in sim", f"p50 {pct(lat, 50):.2f} ms",
                 f"p99 {pct(lat, 99):.2f} ms  (n={len(lat)}, {p['late']} applied after the TOP's tick)"))
    hop_rows("paced", p["hops"], lat, rows)
    rows.append(("paced CPU", ", ".join(f"{k} {v:.0f}%" for k, v in p["cpu"].items()), ""))
    who = "with walker_record" if lk["recorder"] else "raw subscriber stands in for the recorder"
    if args.max_factor:
        who += f", capped at {args.max_factor:g}x"
    rows.append(("lockstep real-time factor", f"{lk['rtf']:.1f}x", who))
    for topic, n in sorted(lk["published"].items()):
        got = lk["recorded"].get(topic)
        if got is not None:
            rows.append((f"lockstep {topic}", f"published {n}", f"recorded {got}, lost {n - got}"))
    if "seq_gaps" in lk:
        rows.append(("lockstep sequence gaps", str(lk["seq_gaps"]), ""))
    lat = lk["latency"]
    rows.append(("lockstep TOP -> command in sim", f"p50 {pct(lat, 50):.2f} ms",
                 f"p99 {pct(lat, 99):.2f} ms  (n={len(lat)})"))
    hop_rows("lockstep", lk["hops"], lat, rows)
    rows.append(("lockstep CPU", ", ".join(f"{k} {v:.0f}%" for k, v in lk["cpu"].items()), ""))
    if rtt:
        rows.append(("bare rclpy ping-pong round trip", f"p50 {pct(rtt, 50):.2f} ms",
                     f"p99 {pct(rtt, 99):.2f} ms  (n={len(rtt)}, EventsExecutor both ends, same run)"))
    w = max(len(r[0]) for r in rows)
    w2 = max(len(r[1]) for r in rows)
    for a, b, c in rows:
        print(f"{a:<{w}}  {b:<{w2}}  {c}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
