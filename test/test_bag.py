"""walker_sim.bag: rosbag2-compatible MCAP writing, tolerant reading, recovery, plot_bag.

Bags are written from real CDR bytes (rosbags serializer) and read back with
two independent readers, rosbags and mcap + mcap_ros2.  No ROS graph here;
the cross-process recorder tests are in test_record_replay.py.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

import bag_msgs as bm
from walker_sim.bag import (BagExistsError, BagNotFoundError, BagReader, BagUnreadableError,
                            BagWriter, MessageDefinitionNotFoundError, UnknownTopicError,
                            message_definition, qos_profile, read_bag, recover_bag)
from walker_sim.bagplot import plot_bag

HERE = Path(__file__).resolve().parent
SHARE = Path(sys.prefix) / "share"
T0 = 1_700_000_000_000_000_000
SEP = "=" * 80 + "\n"
REQUIRED_KEYS = ["version", "storage_identifier", "duration", "starting_time", "message_count",
                 "topics_with_message_count", "compression_format", "compression_mode",
                 "relative_file_paths", "files", "custom_data", "ros_distro"]


def message_record_size(data: bytes) -> int:
    """Bytes of the MCAP message record of ``data``: opcode, length, channel, sequence, 2 times."""
    return 1 + 8 + 2 + 4 + 8 + 8 + len(data)


def msg_text(type_name: str) -> str:
    pkg, _, name = type_name.split("/")
    return (SHARE / pkg / "msg" / f"{name}.msg").read_text()


def expected_schema(root: str, deps: list) -> str:
    """rosbag2's layout, spelled out by hand: root text, then '=' * 80, 'MSG: pkg/Type', text."""
    out = msg_text(root)
    for dep in deps:
        pkg, name = dep.split("/")
        out += "\n" + SEP + f"MSG: {dep}\n" + msg_text(f"{pkg}/msg/{name}")
    return out


def write_sample_bag(bag_dir: Path, n: int = 600, chunk_size: int = 4096) -> dict:
    """A bag with the walker's kinds of messages; returns what was written per topic."""
    written = {"/hip_state": [], "/clock": [], "/markers": [], "/active_policy": []}
    with BagWriter(bag_dir, chunk_size=chunk_size) as w:
        hip = w.add_topic("/hip_state", bm.JOINT_STATE)
        clk = w.add_topic("/clock", bm.CLOCK)
        mk = w.add_topic("/markers", bm.MARKER_ARRAY)
        pol = w.add_topic("/active_policy", bm.STRING, [qos_profile(durability="transient_local",
                                                                    depth=1)])
        data = bm.string_cdr("v=2.5")
        w.write(pol, data, T0, T0 - 10)
        written["/active_policy"].append((data, T0, T0 - 10))
        for i in range(n):
            t = T0 + (i + 1) * 1_000_000
            for cid, topic, data in ((hip, "/hip_state", bm.joint_state_cdr(i)),
                                     (clk, "/clock", bm.clock_cdr(i))):
                w.write(cid, data, t, t - 500)
                written[topic].append((data, t, t - 500))
            if i % 33 == 0:
                data = bm.marker_array_cdr(t)
                w.write(mk, data, t + 1, t - 500)
                written["/markers"].append((data, t + 1, t - 500))
    return written


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    bag = tmp_path_factory.mktemp("bags") / "sample"
    return bag, write_sample_bag(bag)


# -- message definitions ------------------------------------------------------
def test_joint_state_schema_and_hash_match_rosbag2():
    d = message_definition("sensor_msgs/msg/JointState")
    assert d.encoding == "ros2msg"
    assert d.text == expected_schema("sensor_msgs/msg/JointState",
                                     ["std_msgs/Header", "builtin_interfaces/Time"])
    assert d.type_hash == bm.TS.hash_rihs01("sensor_msgs/msg/JointState")  # computed independently
    assert message_definition("sensor_msgs/JointState") == d     # short form


def test_marker_array_schema_is_depth_first_sorted_each_once():
    d = message_definition("visualization_msgs/msg/MarkerArray")
    # Marker's dependencies sorted; Pose brings Quaternion, CompressedImage brings Header -> Time
    deps = ["visualization_msgs/Marker", "builtin_interfaces/Duration", "geometry_msgs/Point",
            "geometry_msgs/Pose", "geometry_msgs/Quaternion", "geometry_msgs/Vector3",
            "sensor_msgs/CompressedImage", "std_msgs/Header", "builtin_interfaces/Time",
            "std_msgs/ColorRGBA", "visualization_msgs/MeshFile", "visualization_msgs/UVCoordinate"]
    assert d.text == expected_schema("visualization_msgs/msg/MarkerArray", deps)
    assert d.text.count("MSG: std_msgs/Header\n") == 1
    assert d.type_hash == bm.TS.hash_rihs01("visualization_msgs/msg/MarkerArray")


def test_schema_parser_handles_msg_syntax(tmp_path, monkeypatch):
    """Package-less names, arrays, bounded strings/arrays, constants, defaults, comments."""
    prefix = tmp_path / "prefix"
    msg = prefix / "share" / "walker_test_msgs" / "msg"
    msg.mkdir(parents=True)
    (prefix / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (prefix / "share" / "ament_index" / "resource_index" / "packages" / "walker_test_msgs").touch()
    foo = ("# Bar in a comment is no dependency\n"
           "int32 LIMIT=3\n"
           "string<=10 label\n"
           "Bar[] bars   # package-less, array\n"
           "Bar[<=2] few\n"
           "std_msgs/Header header\n"
           "builtin_interfaces/Time[3] stamps\n"
           "float64 gain 1.5\n")
    (msg / "Foo.msg").write_text(foo)
    (msg / "Bar.msg").write_text("uint8 a\n  Baz baz\n")
    (msg / "Baz.msg").write_text("string s\n")
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{prefix}{os.pathsep}{sys.prefix}")
    d = message_definition("walker_test_msgs/msg/Foo")
    expected = (foo + "\n" + SEP + "MSG: builtin_interfaces/Time\n"
                + msg_text("builtin_interfaces/msg/Time")
                + "\n" + SEP + "MSG: std_msgs/Header\n" + msg_text("std_msgs/msg/Header")
                + "\n" + SEP + "MSG: walker_test_msgs/Bar\n" + "uint8 a\n  Baz baz\n"
                + "\n" + SEP + "MSG: walker_test_msgs/Baz\n" + "string s\n")
    assert d.text == expected
    # no .json installed: rosbags hashes the parsed files
    ts = get_typestore(Stores.ROS2_JAZZY)
    for name, text in (("Foo", foo), ("Bar", "uint8 a\n  Baz baz\n"), ("Baz", "string s\n")):
        ts.register(get_types_from_msg(text, f"walker_test_msgs/msg/{name}"))
    assert d.type_hash == ts.hash_rihs01("walker_test_msgs/msg/Foo")
    with pytest.raises(MessageDefinitionNotFoundError, match="AMENT_PREFIX_PATH"):
        message_definition("walker_test_msgs/msg/Missing")
    with pytest.raises(ValueError, match="pkg/msg/Type"):
        message_definition("not a type")


def test_where_rosbags_differs_from_rosbag2_the_installed_files_win():
    """rosbags hashes a ``char`` field as IDL char (rosidl: uint8), and its generated text
    drops comments and sorts dependencies by field: the installed .json and .msg are used."""
    char = "std_msgs/msg/Char"
    installed = json.loads((SHARE / "std_msgs" / "msg" / "Char.json").read_text())
    assert bm.TS.hash_rihs01(char) != installed["type_hashes"][0]["hash_string"]
    assert message_definition(char).type_hash == installed["type_hashes"][0]["hash_string"]
    generated, _ = bm.TS.generate_msgdef(bm.MARKER_ARRAY, ros_version=2)
    assert generated != message_definition(bm.MARKER_ARRAY).text
    assert "#" not in generated and "#" in message_definition(bm.MARKER_ARRAY).text


# -- writing, read back by two independent readers ----------------------------
def test_metadata_yaml_has_every_rosbag2_key(sample):
    bag, written = sample
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert [k for k in REQUIRED_KEYS if k not in info] == []
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["ros_distro"] == "jazzy"
    assert info["relative_file_paths"] == ["sample_0.mcap"] and (bag / "sample_0.mcap").is_file()
    total = sum(len(v) for v in written.values())
    assert info["message_count"] == total == info["files"][0]["message_count"]
    times = [t for v in written.values() for _d, t, _p in v]
    assert info["starting_time"]["nanoseconds_since_epoch"] == min(times)
    assert info["duration"]["nanoseconds"] == max(times) - min(times)
    assert info["files"][0]["path"] == "sample_0.mcap"
    assert set(info["files"][0]) == {"path", "starting_time", "duration", "message_count"}
    for t in info["topics_with_message_count"]:
        md = t["topic_metadata"]
        assert set(md) == {"name", "type", "serialization_format", "offered_qos_profiles",
                           "type_description_hash"}
        assert md["serialization_format"] == "cdr"
        assert isinstance(md["offered_qos_profiles"], list)     # a YAML list in version 9
        assert md["type_description_hash"] == bm.TS.hash_rihs01(md["type"])
        assert t["message_count"] == len(written[md["name"]])
    pol = next(t for t in info["topics_with_message_count"]
               if t["topic_metadata"]["name"] == "/active_policy")
    assert pol["topic_metadata"]["offered_qos_profiles"][0]["durability"] == "transient_local"


def test_rosbags_reader_decodes_every_message(sample):
    bag, written = sample
    with Reader(bag) as r:
        assert r.message_count == sum(len(v) for v in written.values())
        conns = {c.topic: c for c in r.connections}
        assert {t: c.msgcount for t, c in conns.items()} == {t: len(v) for t, v in written.items()}
        assert conns["/hip_state"].msgtype == bm.JOINT_STATE
        assert conns["/markers"].digest == bm.TS.hash_rihs01(bm.MARKER_ARRAY)
        qos = conns["/active_policy"].ext.offered_qos_profiles
        assert qos[0].durability == QosDurability.TRANSIENT_LOCAL
        got = {t: [] for t in written}
        for c, t, raw in r.messages():
            got[c.topic].append((bytes(raw), t))
    for topic, rows in written.items():
        assert got[topic] == [(d, t) for d, t, _p in rows]
    js = bm.deserialize(got["/hip_state"][7][0], bm.JOINT_STATE)
    assert list(js.name) == ["stance", "hip"]
    assert js.position[0] == pytest.approx(7e-3) and js.header.stamp.nanosec == 7_000_000


def test_anyreader_uses_the_bag_schemas(sample):
    bag, written = sample
    with AnyReader([bag]) as r:
        counts, last = {}, {}
        for c, _t, raw in r.messages():
            counts[c.topic] = counts.get(c.topic, 0) + 1
            last[c.topic] = r.deserialize(raw, c.msgtype)
        schemas = {c.topic: c.msgdef.data for c in r.connections}
    assert counts == {t: len(v) for t, v in written.items()}
    assert last["/clock"].clock.nanosec == (len(written["/clock"]) - 1) * 1_000_000
    assert last["/markers"].markers[2].text == "leg 2"
    assert last["/active_policy"].data == "v=2.5"
    assert schemas["/markers"] == message_definition(bm.MARKER_ARRAY).text


def test_mcap_reader_validates_crcs_indexes_and_layout(sample):
    bag, written = sample
    path = bag / "sample_0.mcap"
    # every CRC (chunks, data section, summary) and the record framing
    records = list(StreamReader(str(path), validate_crcs=True, emit_chunks=True).records)
    kinds = [type(x).__name__ for x in records]
    assert kinds[0] == "Header" and records[0].profile == "ros2"
    assert kinds[-1] == "Footer" and records[-1].summary_start > 0
    assert "DataEnd" in kinds and records[kinds.index("DataEnd")].data_section_crc != 0
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        summary = reader.get_summary()
        assert summary.statistics.message_count == sum(len(v) for v in written.values())
        assert summary.statistics.chunk_count == len(summary.chunk_indexes) > 5
        for k, ci in enumerate(summary.chunk_indexes):
            assert ci.compression == "zstd" and ci.message_index_length > 0
            # the first chunk holds the Schema and Channel records too (added while it was open)
            definitions = sum(len(s.data) + 200 for s in summary.schemas.values())
            assert ci.uncompressed_size <= 4096 + (definitions if k == 0 else 0)
        for s in summary.schemas.values():
            assert s.encoding == "ros2msg" and s.data.decode() == message_definition(s.name).text
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            assert set(ch.metadata) == {"offered_qos_profiles", "topic_type_hash"}
            schema = summary.schemas[ch.schema_id]
            assert ch.metadata["topic_type_hash"] == bm.TS.hash_rihs01(schema.name)
            assert yaml.safe_load(ch.metadata["offered_qos_profiles"])[0]["reliability"] == "reliable"
        meta = list(reader.iter_metadata())
        assert [m.name for m in meta] == ["rosbag2"]
        stored = yaml.safe_load(meta[0].metadata["serialized_metadata"])
        on_disk = yaml.safe_load((bag / "metadata.yaml").read_text())
        assert stored == on_disk["rosbag2_bagfile_information"]
        got = {t: [] for t in written}
        for _s, ch, m, dec in reader.iter_decoded_messages(log_time_order=True):
            got[ch.topic].append((m.data, m.log_time, m.publish_time))
            if ch.topic == "/hip_state" and m.sequence == 5:
                assert list(dec.velocity) == pytest.approx([0.5005, 1.0])
    assert got == written


def test_chunks_reach_disk_as_they_fill(tmp_path):
    bag = tmp_path / "live"
    w = BagWriter(bag, chunk_size=2048)
    cid = w.add_topic("/hip_state", bm.JOINT_STATE)
    for i in range(100):
        w.write(cid, bm.joint_state_cdr(i), T0 + i, T0 + i)
    # the writer is still open: the file already holds every full chunk
    msgs, report = read_bag(bag)
    assert w.pending_messages > 0
    assert len(msgs) == 100 - w.pending_messages
    assert [m.data for m in msgs] == [bm.joint_state_cdr(i) for i in range(len(msgs))]
    assert not report.complete
    w.flush()
    assert w.pending_messages == 0 and len(read_bag(bag)[0]) == 100
    w.close()
    assert read_bag(bag)[1].ok


def test_message_larger_than_a_chunk_gets_its_own_indexed_chunk(tmp_path):
    bag = tmp_path / "big"
    big = bm.marker_array_cdr(T0, n=120)
    assert len(big) > 4 * 1024
    with BagWriter(bag, chunk_size=1024) as w:
        hip = w.add_topic("/hip_state", bm.JOINT_STATE)
        mk = w.add_topic("/markers", bm.MARKER_ARRAY)
        for i in range(30):
            w.write(hip, bm.joint_state_cdr(i), T0 + 2 * i)
            if i == 10:
                w.write(mk, big, T0 + 2 * i + 1)
    with open(bag / "big_0.mcap", "rb") as f:
        reader = make_reader(f)
        chunks = reader.get_summary().chunk_indexes
        assert all(c.message_index_length > 0 for c in chunks)     # rosbag2#2040
        assert any(c.uncompressed_size > 1024 and len(c.message_index_offsets) == 1 for c in chunks)
        times = [m.log_time for _s, _c, m in reader.iter_messages(log_time_order=True)]
    assert times == sorted(times) and len(times) == 31
    with Reader(bag) as r:
        assert [bytes(raw) for c, _t, raw in r.messages() if c.topic == "/markers"] == [big]


def test_write_many_ends_chunks_where_write_does(tmp_path):
    """write_many (the library called through starmap for the messages that fit) makes the
    same chunks, messages, sequences and metadata as one write() per message."""
    rng = np.random.default_rng(3)
    rows = []   # (topic, data, log, publish, sequence): sizes from 12 B to past the chunk size
    for i in range(900):
        topic = rng.choice(["/hip_state", "/clock", "/markers"], p=[0.6, 0.35, 0.05])
        data = {"/hip_state": bm.joint_state_cdr(i), "/clock": bm.clock_cdr(i),
                "/markers": bm.marker_array_cdr(T0, n=int(rng.integers(1, 40)))}[topic]
        pub = None if i % 7 == 0 else T0 + i * 1000 - 5
        seq = None if i % 5 == 0 else (1 << 32) + i if i % 11 == 0 else i
        rows.append((topic, data, T0 + i * 1000, pub, seq))
    layouts = []
    for mode in ("write", "write_many"):
        bag = tmp_path / mode
        with BagWriter(bag, chunk_size=2048) as w:
            ids = {t: w.add_topic(t, ty) for t, ty in (("/hip_state", bm.JOINT_STATE),
                                                       ("/clock", bm.CLOCK),
                                                       ("/markers", bm.MARKER_ARRAY))}
            k = 0
            while k < len(rows):   # runs of one topic, cut into batches of 1 to 60
                j = k + 1
                while j < len(rows) and rows[j][0] == rows[k][0] and j - k < rng.integers(1, 60):
                    j += 1
                if mode == "write":
                    for t, data, log, pub, seq in rows[k:j]:
                        w.write(ids[t], data, log, pub, seq)
                else:
                    w.write_many(rows[k][0], [r[1:] for r in rows[k:j]])
                k = j
        with open(bag / f"{mode}_0.mcap", "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            chunks = [(c.uncompressed_size, c.message_start_time, c.message_end_time,
                       sorted(c.message_index_offsets)) for c in reader.get_summary().chunk_indexes]
            msgs = [(c.topic, m.data, m.log_time, m.publish_time, m.sequence)
                    for _s, c, m in reader.iter_messages()]
        info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        layouts.append((chunks, msgs, info["message_count"], info["duration"]))
    assert layouts[0] == layouts[1]
    chunks, msgs = layouts[0][:2]
    assert len(chunks) > 20 and len(msgs) == len(rows)
    counts = {}
    for (topic, data, log, pub, seq), m in zip(rows, msgs):
        assert m[:4] == (topic, data, log, log if pub is None else pub)
        assert m[4] == (counts.get(topic, 0) if seq is None else seq & 0xFFFFFFFF)
        counts[topic] = counts.get(topic, 0) + 1


def test_writer_rejects_misuse(tmp_path):
    bag = tmp_path / "b"
    with BagWriter(bag) as w:
        w.add_topic("/a", bm.STRING)
        assert w.add_topic("/a", bm.STRING) == 1
        with pytest.raises(ValueError, match="was added as"):
            w.add_topic("/a", bm.CLOCK)
        with pytest.raises(UnknownTopicError, match="add_topic"):
            w.write("/nope", b"\x00\x01\x00\x00", 1)
    with pytest.raises(ValueError, match="closed"):
        w.write("/a", bm.string_cdr("x"), 1)
    with pytest.raises(BagExistsError, match="choose a new bag"):
        BagWriter(bag)
    with pytest.raises(ValueError, match="chunk_size"):
        BagWriter(tmp_path / "c", chunk_size=10)
    with pytest.raises(MessageDefinitionNotFoundError):
        with BagWriter(tmp_path / "d") as w2:
            w2.add_topic("/x", "no_such_pkg/msg/Nothing")
    with pytest.raises(BagNotFoundError, match="no bag at"):
        BagReader(tmp_path / "missing")


# -- SIGKILL ------------------------------------------------------------------
def _kill_writer(bag: Path, chunk_size: int, count: int, until: int = 0) -> int:
    """Run bag_kill_writer.py, SIGKILL it once it reports; returns the last count it printed
    (for COUNT > 0: the messages it wrote minus those still in its open chunk)."""
    proc = subprocess.Popen([sys.executable, str(HERE / "bag_kill_writer.py"), str(bag),
                             str(chunk_size), str(count)], stdout=subprocess.PIPE, text=True)
    try:
        reported = 0
        for line in proc.stdout:
            parts = line.split()
            reported = int(parts[1]) - (int(parts[3]) if len(parts) == 4 else 0)
            if count or reported >= until:
                break
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(timeout=20) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stdout.close()
    return reported


def _check_prefix(msgs, n):
    assert len(msgs) == n
    for i, m in enumerate(msgs):
        assert m.data == bm.joint_state_cdr(i % 1000) and m.log_time_ns == T0 + i * 1_000_000


def test_sigkill_loses_only_the_open_chunk_and_recovery_rebuilds(tmp_path):
    bag = tmp_path / "killed"
    chunk = 4096
    on_disk = _kill_writer(bag, chunk, 1000)     # 1000 written, the open chunk not
    record = message_record_size(bm.joint_state_cdr(0))
    assert 0 < 1000 - on_disk < chunk // record + 1  # the documented bound: one chunk
    assert not (bag / "metadata.yaml").exists()

    msgs, report = read_bag(bag)
    _check_prefix(msgs, on_disk)
    assert not report.complete and report.damage == []    # cut cleanly after the last chunk
    assert "killed" in report.describe()

    result = recover_bag(bag)
    assert result.repaired and result.messages == on_disk
    assert Path(result.damaged_path).name == "killed_0.mcap.damaged"
    assert Path(result.damaged_path).stat().st_size > 0        # the original bytes are kept
    with Reader(bag) as r:
        assert r.message_count == on_disk
        assert [bytes(raw) for _c, _t, raw in r.messages()] == [m.data for m in msgs]
    with open(bag / "killed_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        assert reader.get_summary().statistics.message_count == on_disk
        assert sum(1 for _ in reader.iter_decoded_messages()) == on_disk
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == on_disk and info["custom_data"]["dp_walker.recovered_from"]
    again = recover_bag(bag)                       # now complete: nothing to do
    assert not again.repaired and "nothing to recover" in again.describe()


def test_sigkill_mid_write_keeps_a_readable_prefix(tmp_path):
    """Killed mid-chunk while writing flat out, recovered, read back by rosbags and mcap."""
    bag = tmp_path / "midwrite"
    chunk = 4096
    reported = _kill_writer(bag, chunk, 0, until=3000)   # killed while writing flat out
    msgs, report = read_bag(bag)
    record = message_record_size(bm.joint_state_cdr(0))
    # every message it had reported, except at most the open chunk and one chunk being written
    assert len(msgs) >= reported - 2 * (chunk // record + 1)
    _check_prefix(msgs, len(msgs))
    assert not report.complete
    result = recover_bag(bag)
    assert result.messages == len(msgs)
    # the recovered bag, read back by both independent readers: the same prefix, byte for byte
    with Reader(bag) as r:
        assert r.message_count == len(msgs)
        assert [(bytes(raw), t) for _c, t, raw in r.messages()] == \
            [(m.data, m.log_time_ns) for m in msgs]
    with open(bag / "midwrite_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        assert reader.get_summary().statistics.message_count == len(msgs)
        assert [(m.data, m.log_time, m.publish_time) for _s, _c, m in reader.iter_messages()] == \
            [(m.data, m.log_time_ns, m.publish_time_ns) for m in msgs]


# -- truncated and bit-flipped bags ------------------------------------------
def _copy(sample, tmp_path, name="damaged") -> Path:
    src, _ = sample
    dst = tmp_path / name
    dst.mkdir()
    shutil.copy(src / "sample_0.mcap", dst / f"{name}_0.mcap")
    return dst


def _chunk_offsets(path: Path) -> list:
    with open(path, "rb") as f:
        return sorted((c.chunk_start_offset, c.chunk_length, c.message_index_offsets)
                      for c in make_reader(f).get_summary().chunk_indexes)


def test_truncated_bag_reads_up_to_the_cut(sample, tmp_path):
    bag = _copy(sample, tmp_path)
    path = bag / "damaged_0.mcap"
    chunks = _chunk_offsets(path)
    start, length, _ = chunks[len(chunks) // 2]
    with open(path, "r+b") as f:
        f.truncate(start + length // 2)          # cut in the middle of a chunk
    msgs, report = read_bag(bag)
    total = sum(len(v) for v in sample[1].values())
    assert 0 < len(msgs) < total
    assert not report.complete
    tail = [d for d in report.damage if d.what == "tail"]
    assert len(tail) == 1 and tail[0].offset == start and tail[0].start_ns is not None
    # no metadata.yaml, no summary: the count of the cut chunk is unknown, and said so
    assert report.expected_per_topic is None and report.lost_messages == 0
    assert "runs past the end of the file" in report.describe()
    assert "cannot be counted" in report.describe()
    # with the original metadata.yaml beside it the loss is counted exactly
    shutil.copy(sample[0] / "metadata.yaml", bag / "metadata.yaml")
    msgs2, report2 = read_bag(bag)
    assert report2.lost_messages == total - len(msgs2) > 0
    assert report2.lost_per_topic["/hip_state"] == \
        len(sample[1]["/hip_state"]) - report2.per_topic["/hip_state"]


def test_bit_flip_in_a_chunk_loses_that_chunk_only(sample, tmp_path):
    bag = _copy(sample, tmp_path)
    path = bag / "damaged_0.mcap"
    chunks = _chunk_offsets(path)
    start, length, index_offsets = chunks[3]
    data = bytearray(path.read_bytes())
    data[start + length // 2] ^= 0x10            # inside the compressed data
    path.write_bytes(bytes(data))
    with open(path, "rb") as f:                 # what that chunk held, from its message indexes
        lost = 0
        for off in index_offsets.values():
            lost += (int.from_bytes(data[off + 1:off + 9], "little") - 6) // 16
    msgs, report = read_bag(bag)
    total = sum(len(v) for v in sample[1].values())
    assert report.complete and report.damaged_chunks == 1
    assert len(msgs) == total - lost and report.lost_messages == lost > 0
    assert [d.what for d in report.damage] == ["chunk"] and report.damage[0].messages == lost
    assert "chunk at byte" in report.describe()
    # recovery writes a clean bag with what was readable and keeps the damaged file
    result = recover_bag(bag)
    assert result.repaired and result.messages == total - lost
    assert (bag / "damaged_0.mcap.damaged").read_bytes() == bytes(data)
    with Reader(bag) as r:
        assert r.message_count == total - lost
    with AnyReader([bag]) as r:
        assert sum(1 for _ in r.messages()) == total - lost


def test_bit_flip_in_a_record_length_resyncs_at_the_next_chunk(sample, tmp_path):
    bag = _copy(sample, tmp_path)
    path = bag / "damaged_0.mcap"
    chunks = _chunk_offsets(path)
    start = chunks[2][0]
    data = bytearray(path.read_bytes())
    data[start + 8] ^= 0x40                     # chunk length's top byte: framing is lost
    # and the summary too, so the reader cannot use the chunk index to jump
    data[-40] ^= 0x01
    path.write_bytes(bytes(data))
    msgs, report = read_bag(bag)
    assert not report.complete
    kinds = {d.what for d in report.damage}
    assert "record" in kinds and "summary" in kinds
    lost_range = next(d for d in report.damage if d.what == "record")
    assert lost_range.offset == start and lost_range.offset + lost_range.length == chunks[3][0]
    total = sum(len(v) for v in sample[1].values())
    assert total - 60 < len(msgs) < total        # one chunk (< 4 KiB of records) lost
    hip = [m.data for m in msgs if m.topic == "/hip_state"]
    expected = [d for d, _t, _p in sample[1]["/hip_state"]]
    assert hip[-1] == expected[-1] and hip[0] == expected[0]   # the tail after the damage is back


def test_garbage_is_unreadable_and_recovery_leaves_it_alone(tmp_path):
    bag = tmp_path / "junk"
    bag.mkdir()
    (bag / "junk_0.mcap").write_bytes(os.urandom(5000))
    msgs, report = read_bag(bag)
    assert msgs == [] and report.damage[0].what == "file"
    with pytest.raises(BagUnreadableError, match="nothing could be read"):
        recover_bag(bag)
    assert sorted(p.name for p in bag.iterdir()) == ["junk_0.mcap"]


def test_recover_only_writes_a_missing_metadata_yaml(sample, tmp_path):
    bag = _copy(sample, tmp_path, "nometa")
    before = (bag / "nometa_0.mcap").read_bytes()
    result = recover_bag(bag)
    assert result.repaired and result.damaged_path is None
    assert (bag / "nometa_0.mcap").read_bytes() == before
    with Reader(bag) as r:
        assert r.message_count == sum(len(v) for v in sample[1].values())


# -- plot_bag -------------------------------------------------------------------
def write_walk_bag(bag: Path, steps: int = 40, chunk_size: int = 1024) -> list:
    """A Fig. 6-like run in the layout of walker_sim.ros_msgs: per step a ``top`` and a
    ``step_command``, a status, ten hip_state; ``active_policy`` JSON at the two switches."""
    rows = []
    with BagWriter(bag, chunk_size=chunk_size) as w:
        top = w.add_topic("/w1/top", bm.JOINT_STATE)
        cmd = w.add_topic("/w1/step_command", bm.JOINT_STATE)
        st = w.add_topic("/w1/status", bm.DIAGNOSTIC_STATUS)
        pol = w.add_topic("/w1/active_policy", bm.STRING)
        hip = w.add_topic("/w1/hip_state", bm.JOINT_STATE)
        for k in range(steps):
            t_sim = int(0.45e9 * k)
            desired = 1.05 if k < steps // 2 else 0.6
            rate = desired + 0.5 * np.exp(-0.5 * (k % (steps // 2)))
            phi, tau = 0.4 + 0.1 * rate, 0.2 * (desired - rate)
            log = T0 + t_sim
            if k % (steps // 2) == 0:
                w.write(pol, bm.string_cdr(f'{{"top_pitch_rate": {desired}, "v": 2.5}}'), log)
            w.write(top, bm.serialize(bm.joint_state(t_sim, ["stance_pitch", "step_index"], [0.0, k],
                                                     [rate, 0.0]), bm.JOINT_STATE), log + 1)
            w.write(cmd, bm.serialize(bm.joint_state(
                t_sim, ["hip_pitch", "stance_pitch", "hip_roll", "torso_pitch", "step_index"],
                [phi, 0.0, 0.0, 0.0, k], [], [0.0, tau, 0.0, 0.0, 0.0]), bm.JOINT_STATE), log + 2)
            w.write(st, bm.status_cdr({"state": "walking", "top_pitch_rate": rate}), log + 3)
            for i in range(0, 450, 45):
                w.write(hip, bm.joint_state_cdr(i), log + 4 + i)
            rows.append((t_sim * 1e-9, rate, desired, phi, tau))
    return rows


def test_plot_bag_draws_fig6_and_summarizes(tmp_path):
    bag = tmp_path / "walk"
    rows = write_walk_bag(bag)
    out = tmp_path / "fig" / "fig6.png"
    s = plot_bag(bag, out, namespace="/w1")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    assert s["steps"] == s["commands"] == len(rows)
    assert s["counts"] == {"/w1/top": 40, "/w1/step_command": 40, "/w1/status": 40,
                           "/w1/active_policy": 2, "/w1/hip_state": 400}
    assert s["t_start_s"] == 0.0 and s["t_end_s"] == pytest.approx(rows[-1][0])
    assert s["desired_source"] == "/w1/active_policy top_pitch_rate"
    assert s["complete"] and s["lost_messages"] == 0 and s["warnings"] == []
    ser = s["series"]
    assert ser["top_time_s"] == pytest.approx([r[0] for r in rows])
    assert ser["top_pitch_rate"] == pytest.approx([r[1] for r in rows])
    assert ser["step_angle"] == pytest.approx([r[3] for r in rows])
    assert ser["ankle_torque"] == pytest.approx([r[4] for r in rows])
    # the policy switch is placed at the sim time of its receive time
    assert ser["desired_top_pitch_rate"] == [1.05, 0.6]
    assert ser["desired_time_s"] == pytest.approx([0.0, rows[20][0]], abs=1e-6)
    missing = plot_bag(bag, tmp_path / "other.png", namespace="/w2")   # nothing for that walker
    assert missing["steps"] == 0 and len(missing["warnings"]) == 3


def test_plot_bag_of_a_truncated_bag_uses_what_is_readable(tmp_path):
    bag = tmp_path / "walkcut"
    rows = write_walk_bag(bag)
    path = bag / "walkcut_0.mcap"
    with open(path, "r+b") as f:
        f.truncate(int(path.stat().st_size * 0.6))
    s = plot_bag(bag, tmp_path / "cut.png", namespace="w1")
    assert 0 < s["steps"] < len(rows)
    assert not s["complete"] and s["damage"] and s["unreadable_bytes"] > 0
    assert s["lost_per_topic"]["/w1/top"] == len(rows) - s["steps"]   # metadata.yaml counts
    assert s["t_end_s"] < rows[-1][0]
    assert (tmp_path / "cut.png").stat().st_size > 20_000
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + os.urandom(300))
    with pytest.raises(BagUnreadableError):
        plot_bag(junk, tmp_path / "junk.png")


def test_shipped_sample_bag_reads_complete():
    """bags/sample_planar (schemas and channels at top level, as the earlier writer put them)."""
    bag = HERE.parent / "bags" / "sample_planar"
    msgs, report = read_bag(bag)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert report.ok and len(msgs) == info["message_count"] > 60_000
    assert report.per_topic == {t["topic_metadata"]["name"]: t["message_count"]
                                for t in info["topics_with_message_count"]}
    assert BagReader(bag).topics()["/hip_state"].definition.text == \
        message_definition(bm.JOINT_STATE).text
