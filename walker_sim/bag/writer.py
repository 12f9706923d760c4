"""BagWriter: a rosbag2 bag directory, its ``.mcap`` written by ``mcap.writer.Writer``.

The library writes the Header (profile ``ros2``), zstd chunks with their
message indexes, the ``rosbag2`` metadata record, DataEnd and the summary.
This class ends each chunk (``Writer.flush()``, which also flushes the file,
so a finished chunk is in the kernel at once): before a message that would
take it past ``chunk_size`` (a larger message gets an indexed chunk of its
own, rosbag2#2040), when it is full, or on :meth:`flush`.  After SIGKILL the
file is readable up to its last finished chunk; :func:`recover_bag` does the rest.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.records import Channel, Message, Schema
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from .errors import BagExistsError, UnknownTopicError
from .metadata import (METADATA_FILE, ROS_DISTRO, bag_metadata, dump_qos_profiles, qos_profile,
                       serialize_metadata, write_metadata_yaml)
from .msgdefs import MessageDefinition, message_definition, normalize_type_name

DEFAULT_CHUNK_SIZE = 128 * 1024  # bytes of uncompressed records per chunk (docs/recording.md)
LIBRARY = f"dp_walker walker_sim.bag ({LIBRARY_IDENTIFIER})"
_NO_TIME = (1 << 64) - 1


def record_size(record) -> int:
    """Bytes of one MCAP record as the library writes it (opcode and length included)."""
    builder = RecordBuilder()
    record.write(builder)
    return builder.count


MESSAGE_OVERHEAD = record_size(Message(channel_id=0, log_time=0, data=b"", publish_time=0,
                                       sequence=0))


@dataclass(eq=False)
class _Topic:
    id: int
    name: str
    definition: MessageDefinition
    qos: list
    count: int = 0


class BagWriter:
    """Write a rosbag2 (metadata version 9, storage ``mcap``) bag directory::

        with BagWriter("bags/run1") as bag:   # close() finalizes summary and metadata.yaml
            cid = bag.add_topic("/hip_state", "sensor_msgs/msg/JointState")
            bag.write(cid, cdr_bytes, log_time_ns, publish_time_ns)

    ``chunk_size``: uncompressed bytes per chunk (>= 1024); after SIGKILL at
    most the open chunk is lost (chunks are zstd-compressed).
    ``custom_data``: str -> str mapping for ``metadata.yaml``.  ``file_name``
    (default ``<bag_dir name>_0.mcap``), ``write_path`` (where the bytes go
    instead, for recovery) and ``metadata_file`` (write ``metadata.yaml`` on close).
    The bag directory must not already hold the ``.mcap`` or a ``metadata.yaml``.
    """

    def __init__(self, bag_dir, chunk_size: int = DEFAULT_CHUNK_SIZE, *,
                 custom_data: dict | None = None, file_name: str | None = None, write_path=None,
                 metadata_file: bool = True):
        if int(chunk_size) < 1024:
            raise ValueError(f"chunk_size must be >= 1024 bytes, got {chunk_size!r}")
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
            self._file = open(self.mcap_path, "xb")
        except FileExistsError:
            raise BagExistsError(f"{self.mcap_path} exists: choose a new bag directory "
                                 f"or move the old bag away") from None
        # the library never ends a chunk by itself: write() and flush() do
        self._mcap = Writer(self._file, chunk_size=1 << 62, compression=CompressionType.ZSTD,
                            enable_data_crcs=True)
        self._add = self._mcap.add_message
        self._mcap.start(profile="ros2", library=LIBRARY)
        self._file.flush()
        self._closed = False
        self.info: dict | None = None      # the metadata mapping, set by close()
        self._topics: dict = {}            # name -> _Topic
        self._by_key: dict = {}            # name or channel id -> _Topic
        self._schemas: dict = {}           # type name -> schema id
        self._start, self._end = _NO_TIME, 0
        self._chunk_bytes = 0              # uncompressed bytes in the open chunk
        self._pending = 0                  # messages in the open chunk
        self._pending_since = 0.0

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False

    @property
    def counts(self) -> dict:
        """Messages written so far, per topic name."""
        return {t.name: t.count for t in self._topics.values()}

    @property
    def pending_messages(self) -> int:
        """Messages in the open chunk (not yet on disk)."""
        return self._pending

    @property
    def pending_since(self) -> float | None:
        """``time.monotonic()`` when the open chunk got its first message (None if empty)."""
        return self._pending_since if self._pending else None

    def add_topic(self, name: str, type_name: str, offered_qos_profiles=None, *,
                  definition: MessageDefinition | None = None) -> int:
        """Register a topic (again: the same id); returns its channel id.

        ``offered_qos_profiles``: QoS dicts (:mod:`.metadata`; default one
        reliable, volatile, keep_last(10)); ``definition`` overrides the lookup.
        """
        self._check_open()
        if name in self._topics:
            t = self._topics[name]
            if t.definition.type_name != normalize_type_name(type_name):
                raise ValueError(f"topic {name!r} was added as {t.definition.type_name}, "
                                 f"not {type_name}")
            return t.id
        d = definition or message_definition(type_name)
        qos = list(offered_qos_profiles) if offered_qos_profiles is not None else [qos_profile()]
        if d.type_name not in self._schemas:
            data = d.text.encode("utf-8")
            sid = self._schemas[d.type_name] = self._mcap.register_schema(d.type_name, d.encoding,
                                                                          data)
            self._chunk_bytes += record_size(Schema(id=sid, name=d.type_name, encoding=d.encoding,
                                                    data=data))
        meta = {"offered_qos_profiles": dump_qos_profiles(qos), "topic_type_hash": d.type_hash}
        cid = self._mcap.register_channel(name, "cdr", self._schemas[d.type_name], meta)
        self._chunk_bytes += record_size(Channel(id=cid, topic=name, message_encoding="cdr",
                                                 schema_id=self._schemas[d.type_name], metadata=meta))
        self._topics[name] = self._by_key[name] = self._by_key[cid] = _Topic(cid, name, d, qos)
        return cid

    def write(self, topic, data, log_time_ns: int, publish_time_ns: int | None = None,
              sequence: int | None = None) -> None:
        """Append one CDR message to ``topic`` (name or id).  Times in integer ns:
        receive time, source time (default: the receive time); ``sequence``
        default: a count per topic."""
        self.write_many(topic, ((data, log_time_ns, publish_time_ns, sequence),))

    def write_many(self, topic, rows) -> None:
        """Append messages of one topic: ``rows`` of (data, log_time_ns, publish_time_ns,
        sequence) as :meth:`write` takes them (the recorder's path: one call per batch)."""
        t = self._by_key.get(topic)
        if t is None:
            self._check_open()
            raise UnknownTopicError(f"topic {topic!r} was not added: call add_topic() first")
        add, cid, limit, count = self._add, t.id, self.chunk_size, t.count
        start, end = self._start, self._end
        try:
            for data, log, pub, seq in rows:
                size = MESSAGE_OVERHEAD + len(data)
                if self._pending and self._chunk_bytes + size > limit:
                    self._write_chunk()     # keep chunks below chunk_size
                if not self._pending:
                    self._check_open()
                    self._pending_since = time.monotonic()
                add(cid, log, data, log if pub is None else pub,
                    (count if seq is None else seq) & 0xFFFFFFFF)
                count += 1
                self._pending += 1
                self._chunk_bytes += size
                if log < start:
                    start = log
                if log > end:
                    end = log
                if self._chunk_bytes >= limit:
                    self._write_chunk()
        finally:
            t.count, self._start, self._end = count, start, end

    def flush(self) -> None:
        """Write the open chunk now (the recorder calls this when it gets old)."""
        self._check_open()
        self._write_chunk()

    def metadata(self) -> dict:
        """The ``rosbag2_bagfile_information`` mapping for what was written so far."""
        return bag_metadata(relative_path=self.file_name, start_ns=self._start, end_ns=self._end,
                            topics=[(t.name, t.definition, t.qos, t.count)
                                    for t in self._topics.values()], custom_data=self.custom_data)

    def close(self) -> Path:
        """Write the last chunk, the summary, the footer and ``metadata.yaml``; idempotent."""
        if self._closed:
            return self.bag_dir
        try:
            self._write_chunk()
            self.info = self.metadata()
            self._mcap.add_metadata("rosbag2", {"serialized_metadata": serialize_metadata(self.info),
                                                "ROS_DISTRO": ROS_DISTRO})
            self._mcap.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._closed = True
            self._file.close()
        if self._metadata_file:
            write_metadata_yaml(self.bag_dir, self.info)
        return self.bag_dir

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"bag {self.bag_dir} is closed")

    def _write_chunk(self) -> None:
        if self._pending:
            self._mcap.flush()      # the chunk and its message indexes, then the file's buffer
            self._pending = self._chunk_bytes = 0
