"""walker_record and walker_replay as real processes, against rclpy nodes in this process.

Each test has its own ROS_DOMAIN_ID (40-59 belong to these tests), discovery
is limited to localhost, logs go to tmp_path (helpers: ``ros_procs``).
Every wait is on a condition with a timeout, never a fixed sleep.
"""
from __future__ import annotations

import shutil
import signal
import subprocess
import time

import pytest
import yaml
from builtin_interfaces.msg import Time
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Reader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

import bag_msgs as bm
from bag_ros import matched, stop
from ros_procs import Probe, Proc, exe, ros_env
from walker_sim.bag import read_bag

# starts ROS processes: one test at a time, on one pytest-xdist worker (see the Makefile's test target)
pytestmark = pytest.mark.xdist_group("ros")

N = 2000                      # hip_state and /clock messages each: 2 s of a 1 kHz sim
DEEP = QoSProfile(depth=N + 10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
DOMAINS = {"record": 40, "replay": 41, "kill": 42, "cli": 43, "midchunk": 44}


def run(args, env, timeout=60) -> subprocess.CompletedProcess:
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Record, with walker_record in namespace /t1, what this process publishes."""
    tmp = tmp_path_factory.mktemp("record")
    bag = tmp / "run1"
    domain = DOMAINS["record"]
    hip_bytes = [bm.joint_state_cdr(i) for i in range(N)]
    clocks = [(i // 1000, (i % 1000) * 1_000_000) for i in range(N)]
    with Probe(domain, "record_test_pub") as probe:
        pol = probe.node.create_publisher(String, "/t1/active_policy", LATCHED)
        pol.publish(String(data="policy v=1.0"))       # before the recorder exists: latched
        hip = probe.node.create_publisher(JointState, "/t1/hip_state", DEEP)
        clk = probe.node.create_publisher(Clock, "/clock", DEEP)
        with Proc([exe("walker_record"), "--output", bag, "--ros-args", "-r", "__ns:=/t1"],
                  ros_env(domain, tmp), tmp / "walker_record.log") as proc:
            probe.wait_for(lambda: all(matched(proc, t) for t in ("/t1/hip_state", "/clock",
                                                                  "/t1/active_policy"))
                           and min(p.get_subscription_count() for p in (hip, clk, pol)) > 0, 30,
                           "walker_record and this process to match", procs=[proc])
            t_start = time.time_ns()
            t0 = time.perf_counter()
            for i in range(N):   # paced like a sim at 10x real time: 20 000 msg/s
                hip.publish(hip_bytes[i])                 # pre-serialized CDR
                clk.publish(Clock(clock=Time(sec=clocks[i][0], nanosec=clocks[i][1])))
                if i % 10 == 9 and (ahead := t0 + (i + 1) * 1e-4 - time.perf_counter()) > 0:
                    time.sleep(ahead)
            pol.publish(String(data="policy v=2.5"))      # depth 2: v=1.0 stays latched too
            # all received: the flush interval (0.25 s) puts the last chunk on disk
            probe.wait_for(lambda: bag.exists() and read_bag(bag)[1].messages == 2 * N + 2, 30,
                           "walker_record to receive everything", procs=[proc])
            t_end = time.time_ns()
            rc, out = stop(proc, signal.SIGINT)
    return {"bag": bag, "rc": rc, "out": out, "hip": hip_bytes, "clocks": clocks,
            "t_start": t_start, "t_end": t_end}


def test_recorder_records_every_message(recorded):
    r = recorded
    assert r["rc"] == 0, r["out"]
    for line in (f"/t1/hip_state: {N}", f"/clock: {N}", "/t1/active_policy: 2", "/t1/markers: 0"):
        assert f"  {line}\n" in r["out"]
    with Reader(r["bag"]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert {t: c.msgcount for t, c in conns.items()} == \
            {"/t1/hip_state": N, "/clock": N, "/t1/active_policy": 2}
        got = {t: [] for t in conns}
        for c, t, raw in reader.messages():
            got[c.topic].append((bytes(raw), t))
    assert [d for d, _t in got["/t1/hip_state"]] == r["hip"]          # byte for byte, in order
    stamps = [bm.deserialize(d, bm.CLOCK).clock for d, _t in got["/clock"]]
    assert [(s.sec, s.nanosec) for s in stamps] == r["clocks"]
    assert [bm.deserialize(d, bm.STRING).data for d, _t in got["/t1/active_policy"]] == \
        ["policy v=1.0", "policy v=2.5"]
    with open(r["bag"] / "run1_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        n = 0
        for _s, _ch, m, dec in reader.iter_decoded_messages(topics=["/t1/hip_state"]):
            assert m.publish_time <= m.log_time          # source time, then receive time
            assert r["t_start"] <= m.publish_time and m.log_time <= r["t_end"]
            assert dec.position[0] == pytest.approx(1e-3 * n)
            n += 1
        assert n == N
    info = yaml.safe_load((r["bag"] / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    offered = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"][0]
               for t in info["topics_with_message_count"]}
    # what the publishers offered
    assert offered["/t1/active_policy"]["durability"] == "transient_local"
    assert offered["/t1/hip_state"]["reliability"] == "reliable"
    assert info["message_count"] == 2 * N + 2


def test_replay_republishes_identical_bytes(recorded, tmp_path):
    msgs, report = read_bag(recorded["bag"])
    assert report.ok
    expected = {}
    for m in msgs:
        expected.setdefault(m.topic, []).append(m.data)
    domain = DOMAINS["replay"]
    got = {t: [] for t in expected}
    types = {"/t1/hip_state": JointState, "/clock": Clock, "/t1/active_policy": String}
    with Probe(domain, "replay_test_sub") as probe, \
            Proc([exe("walker_replay"), recorded["bag"], "--wait-subscribers", "30"],
                 ros_env(domain, tmp_path), tmp_path / "walker_replay.log") as proc:
        # subscribe once this process knows the replay's publishers: the subscriptions match
        # them as they are made, before the replay (waiting for them) starts publishing
        probe.wait_for(lambda: all(probe.node.count_publishers(t) > 0 for t in expected), 30,
                       "walker_replay's publishers", procs=[proc])
        for topic in expected:
            qos = LATCHED if topic.endswith("active_policy") else DEEP
            probe.node.create_subscription(
                types[topic], topic, lambda data, t=topic: got[t].append(data),
                QoSProfile(depth=N + 10, reliability=qos.reliability, durability=qos.durability),
                raw=True)
        probe.wait_for(lambda: all(len(got[t]) >= len(v) for t, v in expected.items()), 60,
                       "the replayed messages")
        rc = proc.wait_exit(30)
        out = proc.output()
    assert rc == 0, out
    assert f"published {2 * N + 2} messages" in out
    assert got == expected                               # byte-identical, in order
    assert got["/t1/hip_state"] == recorded["hip"]


def test_sigterm_finalizes_and_sigkill_is_recovered(tmp_path):
    domain = DOMAINS["kill"]
    env = ros_env(domain, tmp_path)
    payloads = [bm.joint_state_cdr(i) for i in range(300)]
    words = ["one", "two", "three"]
    with Probe(domain, "kill_test_pub") as probe:
        for name, sig in (("killed", signal.SIGKILL), ("termed", signal.SIGTERM)):
            bag = tmp_path / name
            hip = probe.node.create_publisher(JointState, f"/{name}/hip_state", DEEP)
            expected = len(payloads)
            # 'chatter' is not a default topic: its type is taken from the graph once it shows up
            with Proc([exe("walker_record"), "-o", bag, "--topics", "hip_state", "chatter",
                       "--flush-interval", "0.1", "--ros-args", "-r", f"__ns:=/{name}"], env,
                      tmp_path / f"{name}.log") as proc:
                probe.wait_for(lambda: matched(proc, f"/{name}/hip_state")
                               and hip.get_subscription_count() > 0, 30, "walker_record to match",
                               procs=[proc])
                if sig == signal.SIGTERM:
                    chat = probe.node.create_publisher(String, f"/{name}/chatter", DEEP)
                    probe.wait_for(lambda: matched(proc, f"/{name}/chatter")
                                   and chat.get_subscription_count() > 0, 30,
                                   "walker_record to discover chatter", procs=[proc])
                    for w in words:
                        chat.publish(String(data=w))
                    expected += len(words)
                for p in payloads:
                    hip.publish(p)
                # the flush interval puts them on disk although the chunk is not full
                probe.wait_for(lambda: (bag / f"{name}_0.mcap").exists()
                               and read_bag(bag)[1].messages == expected, 30, "the chunk on disk",
                               procs=[proc])
                rc, out = stop(proc, sig)
            if sig == signal.SIGKILL:
                assert rc == -signal.SIGKILL and not (bag / "metadata.yaml").exists()
                res = run([exe("walker_record"), "--recover", str(bag)], env)
                assert res.returncode == 0, res.stderr
                assert f"recovered {len(payloads)} messages" in res.stdout
                assert (bag / f"{name}_0.mcap.damaged").exists()
            else:
                assert rc == 0, out
                assert f"  /{name}/hip_state: {len(payloads)}\n" in out
                assert f"  /{name}/chatter: {len(words)}\n" in out
            with Reader(bag) as reader:
                topics = {c.topic: c.msgtype for c in reader.connections}
                got = [(c.topic, bytes(raw)) for c, _t, raw in reader.messages()]
            assert [d for t, d in got if t.endswith("hip_state")] == payloads
            if sig == signal.SIGTERM:
                assert topics[f"/{name}/chatter"] == bm.STRING
                assert [bm.deserialize(d, bm.STRING).data for t, d in got if t.endswith("chatter")] \
                    == words


def test_recorder_killed_mid_chunk_is_recovered_and_read_by_both_readers(tmp_path):
    """walker_record holds a half-full chunk (no flush interval reached) when SIGKILL lands:
    that chunk is all that is lost; --recover rebuilds the bag, and rosbags and mcap
    (every CRC checked) both read back the same prefix, byte for byte."""
    domain = DOMAINS["midchunk"]
    env = ros_env(domain, tmp_path)
    bag = tmp_path / "mid"
    chunk, n = 4096, 1000
    payloads = [bm.joint_state_cdr(i) for i in range(n)]
    per_chunk = chunk // (31 + len(payloads[0]))     # message records of 31 B + data
    with Probe(domain, "midchunk_test_pub") as probe:
        hip = probe.node.create_publisher(JointState, "/mid/hip_state", DEEP)
        with Proc([exe("walker_record"), "-o", bag, "--topics", "hip_state", "--chunk-size",
                   str(chunk), "--flush-interval", "600", "--ros-args", "-r", "__ns:=/mid"], env,
                  tmp_path / "mid.log") as proc:
            probe.wait_for(lambda: matched(proc, "/mid/hip_state")
                           and hip.get_subscription_count() > 0, 30, "walker_record to match",
                           procs=[proc])
            for p in payloads:
                hip.publish(p)
            # every message in the recorder's reader (acknowledged); then it takes them: no
            # chunk filled for 1.5 s means they are all in its open chunk
            assert hip.wait_for_all_acked(Duration(seconds=30))
            last = {"n": -1, "since": 0.0}

            def settled() -> bool:
                got = read_bag(bag)[1].messages if (bag / "mid_0.mcap").exists() else 0
                if got != last["n"]:
                    last.update(n=got, since=time.monotonic())
                return got > 0 and time.monotonic() - last["since"] > 1.5
            probe.wait_for(settled, 60, "the recorder to take every message", procs=[proc])
            rc, _out = stop(proc, signal.SIGKILL)
    assert rc == -signal.SIGKILL and not (bag / "metadata.yaml").exists()
    msgs, report = read_bag(bag)
    on_disk = len(msgs)
    assert 0 < n - on_disk <= per_chunk          # killed mid-chunk: at most that chunk is lost
    assert [m.data for m in msgs] == payloads[:on_disk]
    assert not report.complete and report.damage == []
    res = run([exe("walker_record"), "--recover", str(bag)], env)
    assert res.returncode == 0, res.stderr
    assert f"recovered {on_disk} messages" in res.stdout
    with Reader(bag) as r:
        assert r.message_count == on_disk
        by_rosbags = [(bytes(raw), t) for _c, t, raw in r.messages()]
    with open(bag / "mid_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        assert reader.get_summary().statistics.message_count == on_disk
        by_mcap = [(m.data, m.log_time) for _s, _c, m in reader.iter_messages()]
    assert by_rosbags == by_mcap == [(m.data, m.log_time_ns) for m in msgs]


def test_replay_and_record_command_lines(recorded, tmp_path):
    env = ros_env(DOMAINS["cli"], tmp_path)
    # a truncated bag: replays what is readable, says what was lost, exit 0
    cut = tmp_path / "cut"
    cut.mkdir()
    src = recorded["bag"] / "run1_0.mcap"
    (cut / "cut_0.mcap").write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    res = run([exe("walker_replay"), str(cut), "--rate", "50", "--no-clock"], env)
    assert res.returncode == 0, res.stderr
    published = int(res.stdout.split("published ")[1].split()[0])
    assert 0 < published < N + 2
    assert "  /t1/hip_state: " in res.stdout and "  /clock: " not in res.stdout   # --no-clock
    assert "no valid summary" in res.stdout and "lost:" in res.stdout
    # nothing readable: exit 1 and why
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "junk_0.mcap").write_bytes(b"not an mcap file" * 100)
    res = run([exe("walker_replay"), str(junk)], env)
    assert res.returncode == 1 and "nothing could be read" in res.stderr
    # bad arguments: exit 2 and what to do
    for args, text in (([str(tmp_path / "nope")], "no bag at"),
                       ([str(recorded["bag"]), "--rate", "0"], "--rate must be a number > 0"),
                       ([str(recorded["bag"]), "--topics", "odom"], "is not in the bag; it has:")):
        res = run([exe("walker_replay"), *args], env)
        assert res.returncode == 2 and text in res.stderr, res.stderr
    res = run([exe("walker_record"), "--chunk-size", "10"], env)
    assert res.returncode == 2 and "--chunk-size must be >= 1024" in res.stderr
    taken = tmp_path / "taken"
    shutil.copytree(recorded["bag"], taken)
    res = run([exe("walker_record"), "-o", str(taken), "--duration", "0.1"], env)
    assert res.returncode == 2 and "choose a new bag directory" in res.stderr
