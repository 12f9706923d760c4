"""BagWriter: a rosbag2-compatible MCAP bag directory, written chunk by chunk.

Layout of ``<bag_dir>/<bag_dir name>_0.mcap``::

    magic | Header(profile 'ros2')
    Schema, Channel                 top level, written (and on disk) when a topic is added
    Chunk(zstd) + MessageIndex*     one write() per chunk, as soon as the chunk is full
    ...
    Metadata('rosbag2')             serialized metadata.yaml, at close
    DataEnd(data CRC)
    summary: Schemas, Channels, Statistics, ChunkIndexes, MetadataIndex, SummaryOffsets
    Footer(summary CRC) | magic

The file is opened unbuffered, so every completed chunk is in the kernel the
moment it is full: after SIGKILL the ``.mcap`` is readable up to its last
complete chunk, and :func:`walker_sim.bag.recover_bag` restores summary and
``metadata.yaml``.  What is lost is the open chunk: less than ``chunk_size``
bytes of message records (plus the chunk being written if the kill lands
inside that one ``write``).  A message larger than ``chunk_size`` gets a chunk
of its own, still with its message index (rosbag2#2040).
"""
from __future__ import annotations

import os
import time
import zlib
from pathlib import Path

from . import mcap_records as rec
from .errors import BagExistsError, UnknownTopicError
from .metadata import (METADATA_FILE, bag_metadata, dump_qos_profiles, qos_profile,
                       serialize_metadata, write_metadata_yaml)
from .msgdefs import MessageDefinition, message_definition, normalize_type_name

DEFAULT_CHUNK_SIZE = 32 * 1024   # bytes of uncompressed message records per chunk
LIBRARY = "dp_walker walker_sim.bag"
_NO_TIME = (1 << 64) - 1


class _Topic:
    __slots__ = ("id", "name", "type_name", "definition", "qos", "count")

    def __init__(self, cid, name, type_name, definition, qos):
        self.id = cid
        self.name = name
        self.type_name = type_name
        self.definition = definition
        self.qos = qos
        self.count = 0


class BagWriter:
    """Write a rosbag2 (metadata version 9, storage ``mcap``) bag directory.

    Use as a context manager; ``close`` (or leaving the ``with`` block, also on
    an exception) finalizes the summary and ``metadata.yaml``::

        with BagWriter("bags/run1") as bag:
            cid = bag.add_topic("/hip_state", "sensor_msgs/msg/JointState")
            bag.write(cid, cdr_bytes, log_time_ns, publish_time_ns)

    Args:
        bag_dir: the bag directory; created if missing.  It must not already
            hold the target ``.mcap`` or a ``metadata.yaml``.
        chunk_size: bytes of uncompressed message records per chunk (>= 1024).
            A chunk goes to disk as soon as it is full; after SIGKILL at most
            the open chunk is lost.
        compression: ``"zstd"`` (default) or ``""`` for uncompressed chunks.
        compression_level: zstd level (1 fastest .. 19).
        custom_data: ``custom_data`` mapping (str -> str) of ``metadata.yaml``.
        file_name: the ``.mcap`` name recorded in the metadata (default
            ``<bag_dir name>_0.mcap``).
        write_path: where the bytes go, if not ``bag_dir/file_name`` (used by
            recovery to write next to the damaged file first).
        metadata_file: write ``metadata.yaml`` on close (default True).
    """

    def __init__(self, bag_dir, chunk_size: int = DEFAULT_CHUNK_SIZE, compression: str = "zstd", *,
                 compression_level: int = 3, custom_data: dict | None = None,
                 file_name: str | None = None, write_path=None, metadata_file: bool = True):
        if int(chunk_size) < 1024:
            raise ValueError(f"chunk_size must be >= 1024 bytes, got {chunk_size!r}")
        if compression == "none":
            compression = ""
        self._compress = rec.compressor(compression, compression_level)
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.custom_data = dict(custom_data or {})
        self.bag_dir = Path(bag_dir)
        self.file_name = file_name or f"{self.bag_dir.name}_0.mcap"
        self.mcap_path = Path(write_path) if write_path else self.bag_dir / self.file_name
        self._metadata_file = metadata_file
        if metadata_file and (self.bag_dir / METADATA_FILE).exists():
            raise BagExistsError(f"{self.bag_dir / METADATA_FILE} exists: choose a new bag "
                                 f"directory or move the old bag away")
        self.bag_dir.mkdir(parents=True, exist_ok=True)
        try:
            self._file = open(self.mcap_path, "xb", buffering=0)
        except FileExistsError:
            raise BagExistsError(f"{self.mcap_path} exists: choose a new bag directory "
                                 f"or move the old bag away") from None
        self._offset = 0
        self._data_crc = 0
        self._closed = False
        self.info: dict | None = None      # the metadata mapping, set by close()
        self._topics: dict = {}            # name -> _Topic
        self._by_key: dict = {}            # name or channel id -> _Topic
        self._schemas: dict = {}           # type name -> (schema id, encoded record)
        self._channel_records: list = []
        self._chunk_indexes: list = []
        self._start = _NO_TIME
        self._end = 0
        self._new_chunk()
        self._emit(rec.MAGIC + rec.encode_header("ros2", LIBRARY))

    # -- context manager ------------------------------------------------------
    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False

    # -- state ----------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self._topics.values())

    @property
    def counts(self) -> dict:
        """Messages written so far, per topic name."""
        return {t.name: t.count for t in self._topics.values()}

    @property
    def pending_messages(self) -> int:
        """Messages in the open chunk (not yet on disk)."""
        return self._chunk_messages

    @property
    def pending_since(self) -> float | None:
        """``time.monotonic()`` when the open chunk got its first message (None if empty)."""
        return self._chunk_since if self._chunk_messages else None

    def topic_id(self, name: str) -> int:
        return self._topics[name].id

    # -- writing --------------------------------------------------------------
    def add_topic(self, name: str, type_name: str, offered_qos_profiles=None, *,
                  definition: MessageDefinition | None = None) -> int:
        """Register a topic; returns its channel id (also accepted by :meth:`write`).

        ``offered_qos_profiles``: list of QoS dicts (see :mod:`.metadata`);
        default one reliable, volatile, keep_last(10) profile.  ``definition``
        overrides the schema lookup (recovery passes the recorded one).
        Adding a topic again with the same type returns the existing id.
        """
        self._check_open()
        if name in self._topics:
            t = self._topics[name]
            if t.type_name != normalize_type_name(type_name):
                raise ValueError(f"topic {name!r} was added as {t.type_name}, not {type_name}")
            return t.id
        definition = definition or message_definition(type_name)
        type_name = definition.type_name
        qos = list(offered_qos_profiles) if offered_qos_profiles is not None else [qos_profile()]
        out = b""
        if type_name not in self._schemas:
            sid = len(self._schemas) + 1
            schema = rec.encode_schema(sid, type_name, definition.encoding,
                                       definition.text.encode("utf-8"))
            self._schemas[type_name] = (sid, schema)
            out += schema
        cid = len(self._topics) + 1
        channel = rec.encode_channel(cid, self._schemas[type_name][0], name, "cdr", {
            "offered_qos_profiles": dump_qos_profiles(qos),
            "topic_type_hash": definition.type_hash,
        })
        self._channel_records.append(channel)
        topic = _Topic(cid, name, type_name, definition, qos)
        self._topics[name] = topic
        self._by_key[name] = topic
        self._by_key[cid] = topic
        self._emit(out + channel)
        return cid

    def write(self, topic, data, log_time_ns: int, publish_time_ns: int | None = None,
              sequence: int | None = None) -> None:
        """Append one CDR message.  ``topic``: name or id from :meth:`add_topic`.

        ``log_time_ns``: receive time; ``publish_time_ns``: source time
        (default: the receive time); both integer nanoseconds.
        """
        t = self._by_key.get(topic)
        if t is None:
            self._check_open()
            raise UnknownTopicError(f"topic {topic!r} was not added: call add_topic() first")
        n = len(data)
        size = rec.MESSAGE_HEADER.size + n
        if self._chunk_bytes and self._chunk_bytes + size > self.chunk_size:
            self._write_chunk()     # keep chunks below chunk_size
        if not self._chunk_messages:
            self._check_open()
            self._chunk_since = time.monotonic()
        if publish_time_ns is None:
            publish_time_ns = log_time_ns
        seq = t.count if sequence is None else sequence
        self._chunk_index.setdefault(t.id, []).append((log_time_ns, self._chunk_bytes))
        self._parts.append(rec.MESSAGE_HEADER.pack(rec.MESSAGE, rec.MESSAGE_FIXED + n, t.id,
                                                   seq & 0xFFFFFFFF, log_time_ns, publish_time_ns))
        self._parts.append(data)
        self._chunk_bytes += size
        self._chunk_messages += 1
        t.count += 1
        if log_time_ns < self._chunk_start:
            self._chunk_start = log_time_ns
        if log_time_ns > self._chunk_end:
            self._chunk_end = log_time_ns
        if self._chunk_bytes >= self.chunk_size:
            self._write_chunk()

    def flush(self) -> None:
        """Write the open chunk now (the recorder calls this when it gets old)."""
        self._check_open()
        self._write_chunk()

    def metadata(self) -> dict:
        """The ``rosbag2_bagfile_information`` mapping for what was written so far."""
        topics = [{"name": t.name, "type": t.type_name, "offered_qos_profiles": t.qos,
                   "type_description_hash": t.definition.type_hash, "message_count": t.count}
                  for t in self._topics.values()]
        return bag_metadata(relative_path=self.file_name, topics=topics,
                            start_ns=self._start if self._start != _NO_TIME else 0,
                            end_ns=self._end, custom_data=self.custom_data)

    def close(self) -> Path:
        """Write the last chunk, the summary, the footer and ``metadata.yaml``; idempotent."""
        if self._closed:
            return self.bag_dir
        try:
            self._write_chunk()
            self.info = self.metadata()
            meta_offset = self._offset
            meta = rec.encode_metadata("rosbag2", {"serialized_metadata": serialize_metadata(self.info),
                                                   "ROS_DISTRO": self.info["ros_distro"]})
            self._emit(meta)
            self._emit(rec.encode_data_end(self._data_crc))
            self._write_summary(meta_offset, len(meta))
            os.fsync(self._file.fileno())
        finally:
            self._closed = True
            self._file.close()
        if self._metadata_file:
            write_metadata_yaml(self.bag_dir, self.info)
        return self.bag_dir

    # -- internals ------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"bag {self.bag_dir} is closed")

    def _emit(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = self._file.write(view)
            view = view[n:]
        self._data_crc = zlib.crc32(data, self._data_crc)
        self._offset += len(data)

    def _new_chunk(self) -> None:
        self._parts: list = []
        self._chunk_index: dict = {}
        self._chunk_bytes = 0
        self._chunk_messages = 0
        self._chunk_start = _NO_TIME
        self._chunk_end = 0
        self._chunk_since = 0.0

    def _write_chunk(self) -> None:
        if not self._chunk_messages:
            return
        raw = b"".join(self._parts)
        compressed = self._compress(raw)
        start, end = self._chunk_start, self._chunk_end
        chunk = rec.encode_chunk(start, end, len(raw), zlib.crc32(raw), self.compression, compressed)
        chunk_offset = self._offset
        pos = chunk_offset + len(chunk)
        out = [chunk]
        index_offsets = {}
        for cid in sorted(self._chunk_index):
            entries = self._chunk_index[cid]
            entries.sort()
            index = rec.encode_message_index(cid, entries)
            index_offsets[cid] = pos
            pos += len(index)
            out.append(index)
        self._emit(b"".join(out))
        self._chunk_indexes.append(rec.encode_chunk_index(
            start, end, chunk_offset, len(chunk), index_offsets, pos - chunk_offset - len(chunk),
            self.compression, len(compressed), len(raw)))
        self._start = min(self._start, start)
        self._end = max(self._end, end)
        self._new_chunk()

    def _write_summary(self, meta_offset: int, meta_length: int) -> None:
        summary_start = self._offset
        groups = [
            (rec.SCHEMA, [s for _sid, s in self._schemas.values()]),
            (rec.CHANNEL, self._channel_records),
            (rec.STATISTICS, [rec.encode_statistics(
                self.message_count, len(self._schemas), len(self._topics), 1, len(self._chunk_indexes),
                self._start if self._start != _NO_TIME else 0, self._end,
                {t.id: t.count for t in self._topics.values()})]),
            (rec.CHUNK_INDEX, self._chunk_indexes),
            (rec.METADATA_INDEX, [rec.encode_metadata_index(meta_offset, meta_length, "rosbag2")]),
        ]
        body, offsets, pos = [], [], summary_start
        for opcode, records in groups:
            if not records:
                continue
            data = b"".join(records)
            offsets.append(rec.encode_summary_offset(opcode, pos, len(data)))
            body.append(data)
            pos += len(data)
        summary_offset_start = pos
        tail = (b"".join(body) + b"".join(offsets)
                + rec.footer_prefix(summary_start, summary_offset_start))
        crc = zlib.crc32(tail)
        data = tail + crc.to_bytes(4, "little") + rec.MAGIC
        view = memoryview(data)
        while view:
            view = view[self._file.write(view):]
        self._offset += len(data)
