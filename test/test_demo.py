"""walker_demo --fast end to end, and its analysis on hand-made runs.

The demo runs once per module (ROS_DOMAIN_ID 71) in a tmp dir: recorder,
controller and simulator as separate processes, the paper's schedule in
lockstep.  The bag is read back with rosbags, independently of the recorder
and of the demo's own accounting.
"""
from __future__ import annotations

import json
import math
import subprocess

import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from ros_procs import exe, ros_env
from walker_dp_controller.demo import (PAPER_SCHEDULE, Segment, Step, analyse, find_switches,
                                       first_answered_by, format_table, plan)
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary

# starts ROS processes: one test at a time, on one pytest-xdist worker (see the Makefile's test target)
pytestmark = pytest.mark.xdist_group("ros")

SETTLE_STEPS = 12          # the slowest switch (to v = 10) takes 11 TOPs


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("demo")
    env = ros_env(71, tmp / "ros_log")
    argv = [exe("walker_demo"), "--fast", "--domain-id", "71", "--name", "run",
            "--bags-dir", str(tmp / "bags"), "--summary", str(tmp / "summary.json"),
            "--log-dir", str(tmp / "logs")]
    proc = subprocess.run(argv, cwd=tmp, env=env, capture_output=True, text=True, timeout=240)
    summary = json.loads((tmp / "summary.json").read_text()) \
        if (tmp / "summary.json").exists() else {}
    return proc, summary, tmp


def test_demo_walks_the_schedule(demo):
    proc, summary, tmp = demo
    assert proc.returncode == 0, proc.stdout + proc.stderr
    segs = summary["segments"]
    assert [s["v"] for s in segs] == list(PAPER_SCHEDULE)
    assert summary["error"] is None
    assert summary["sim_time_s"] >= 5.0 * len(PAPER_SCHEDULE)
    assert all(code == 0 for code in summary["exit_codes"].values()), summary["exit_codes"]
    for s in segs:
        assert s["complete"] and s["settled"], s
        assert s["steps_to_settle"] <= SETTLE_STEPS, s
        assert abs(s["final_top_rate"] - s["desired_top_rate"]) <= 0.03, s
        assert abs(s["mean_speed"] - s["commanded_speed"]) <= 0.05, s
    # from standing: the first segment needs a few steps, a switch to the same speed none
    assert segs[0]["steps_to_settle"] >= 2
    assert "| t (s) |" in proc.stdout and "steps to settle" in proc.stdout


def test_demo_bag_holds_every_sim_message(demo):
    proc, summary, tmp = demo
    assert proc.returncode == 0, proc.stdout + proc.stderr
    bag = tmp / "bags" / "run"
    ts = get_typestore(Stores.ROS2_JAZZY)
    counts, last_status = {}, None
    with Reader(bag) as reader:
        for conn, _t, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/status":
                last_status = ts.deserialize_cdr(raw, conn.msgtype)
    assert last_status is not None
    values = {kv.key: kv.value for kv in last_status.values}
    assert values["state"] == "stopped"               # the sim's final status is in the bag
    published = {k[len("count:"):]: int(v) for k, v in values.items() if k.startswith("count:")}
    assert set(published) == {"/hip_state", "/clock", "/top", "/status", "/markers", "/perturbations"}
    assert {t: counts.get(t, 0) for t in published} == published
    assert published["/hip_state"] >= 30_000           # 30 s of sim time at 1 kHz
    assert counts["/step_command"] == published["/top"]  # one answer per TOP
    assert counts["/cmd_vel"] >= len(PAPER_SCHEDULE)
    assert summary["bag_complete"] is True
    png = tmp / "bags" / "run" / "fig6.png"
    assert png.stat().st_size > 10_000
    assert summary["figure"] == str(png)


def test_demo_bag_reads_back_with_the_mcap_library(demo):
    """A second independent reader: mcap's, with its ROS 2 decoder, on the same bag."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    _proc, _summary, tmp = demo
    mcap_file = tmp / "bags" / "run" / "run_0.mcap"
    counts, rates = {}, []
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes      # finalized, indexed
        for _schema, channel, _message, msg in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/top":
                rates.append(msg.velocity[list(msg.name).index("stance_pitch")])
    assert counts["/hip_state"] >= 30_000 and counts["/top"] == len(rates) > 50
    assert rates[0] == 0.0 and max(rates) > 1.7    # from standing up to the v = 10 policy


def _steps(rates, phi=0.5, dt=0.5):
    return [Step(int(i * dt * 1e9), r, phi, 0.3) for i, r in enumerate(rates)]


def test_analyse_counts_steps_to_settle_and_speed():
    seg = [Segment(0.0, 2.5, 1.0, 1.0, switch_top=0), Segment(2.0, 1.0, 0.6, 0.5, switch_top=4)]
    steps = _steps([0.0, 0.7, 0.98, 1.01, 1.0, 0.7, 0.52, 0.5, 0.49])
    a, b = analyse(seg, steps, leg_length=1.0)
    assert a.result["steps_to_settle"] == 2 and a.result["settled"]
    assert b.result["steps_to_settle"] == 2 and b.result["final_top_rate"] == 0.49
    # step length 2 sin(0.25) every 0.5 s
    assert math.isclose(a.result["mean_speed"], 2 * math.sin(0.25) / 0.5)
    assert "| 2 | 1 | 0.600 | 0.500 | 0.490 | 2 |" in format_table([a, b])


def test_analyse_reports_a_segment_that_never_settles():
    seg = [Segment(0.0, 2.5, 1.0, 1.0, switch_top=0)]
    (a,) = analyse(seg, _steps([0.0, 0.5, 0.8, 0.9, 0.95]), leg_length=1.0)
    assert not a.result["settled"] and a.result["steps_to_settle"] is None
    assert "not settled" in format_table([a])
    (b,) = analyse([Segment(0.0, 2.5, 1.0, 1.0)], _steps([0.0]), leg_length=1.0)
    assert b.result == {"complete": False}


def test_a_late_switch_is_found_from_the_commands():
    """The switch TOP is the first one answered with the new policy's actions."""
    lib = PolicyLibrary.load(default_policy_dir("planar"))
    a, b = plan(lib, [2.5, 1.0], 5.0)
    rates = [0.0, 0.85, 0.99, 1.04, 1.05, 1.05, 0.9, 0.7]
    steps = [Step(i * 500_000_000, r) for i, r in enumerate(rates)]
    for k, st in enumerate(steps):
        st.step_angle, st.ankle_torque = (a.policy if k < 6 else b.policy).action(st.pitch_rate)
    a.switch_top, b.switch_top = 0, 4          # sent for TOP 4, reached the controller at TOP 6
    find_switches([a, b], steps)
    assert (a.switch_top, b.switch_top) == (0, 6)
    # the demo's end of run waits for the last policy's own hold: none of its commands yet
    assert first_answered_by(b.policy, steps[:6], 4) is None
    assert first_answered_by(b.policy, steps, 4) == 6
