"""Tolerant reading of a rosbag2 MCAP bag that may be truncated or corrupt.

``mcap.stream_reader.StreamReader`` reads the data section one record at a
time, in file order (receive order); what is done with damage is described in
docs/recording.md ("Damaged bags").  Nothing here raises on damage.
"""
from __future__ import annotations

import mmap
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import FOOTER_SIZE, MAGIC_SIZE, SeekingReader
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, MessageIndex, Schema
from mcap.stream_reader import StreamReader, breakup_chunk, read_magic

from .errors import BagNotFoundError
from .metadata import load_qos_profiles, read_metadata_yaml
from .msgdefs import MessageDefinition

# what reading a damaged stretch can raise (zstd, CRC, struct, utf-8 and framing errors)
DAMAGE_ERRORS = (McapError, ValueError, struct.error, zstandard.ZstdError, EOFError, OSError,
                 StopIteration)


class BagMessage(NamedTuple):
    """One message as recorded: CDR bytes with their two timestamps."""

    topic: str
    type_name: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


class TopicInfo(NamedTuple):
    name: str
    type_name: str
    channel_id: int
    offered_qos_profiles: list
    type_hash: str
    definition: MessageDefinition | None   # the recorded schema (None if its record is lost)


@dataclass
class Damage:
    """One unreadable stretch of the file."""

    offset: int
    length: int
    what: str               # 'chunk', 'record', 'tail', 'file', 'summary', 'messages'
    reason: str
    start_ns: int | None = None   # log-time range of the lost messages, when known
    end_ns: int | None = None
    messages: int | None = None   # how many messages it held, when known

    def describe(self) -> str:
        out = f"{self.what} at byte {self.offset} ({self.length} bytes): {self.reason}"
        if self.messages is not None:
            out += f"; {self.messages} messages"
        if self.start_ns is not None and self.end_ns is not None:
            out += f", log time {self.start_ns * 1e-9:.3f}..{self.end_ns * 1e-9:.3f} s"
        return out


@dataclass
class ReadReport:
    """What a read found and what it lost."""

    path: str
    complete: bool = False          # footer and summary intact
    messages: int = 0
    per_topic: dict = field(default_factory=dict)
    chunks: int = 0
    damaged_chunks: int = 0
    damage: list = field(default_factory=list)
    expected_per_topic: dict | None = None   # from the summary or metadata.yaml
    lost_in_damage: dict = field(default_factory=dict)  # per topic, from damaged chunks' indexes
    first_log_ns: int | None = None
    last_log_ns: int | None = None

    @property
    def ok(self) -> bool:
        return self.complete and not self.damage and not any(self.lost_per_topic.values())

    @property
    def unreadable_bytes(self) -> int:
        return sum(d.length for d in self.damage if d.what != "messages")

    @property
    def lost_per_topic(self) -> dict:
        """Messages known to be lost, per topic (from the expected counts or the indexes)."""
        if self.expected_per_topic is None:
            return dict(self.lost_in_damage)
        return {t: max(0, n - self.per_topic.get(t, 0)) for t, n in self.expected_per_topic.items()}

    @property
    def lost_messages(self) -> int:
        return sum(self.lost_per_topic.values())

    def describe(self) -> str:
        """A few lines for people: counts, and what was lost."""
        lines = [f"{self.path}: {self.messages} messages readable in {self.chunks} chunks"]
        if self.first_log_ns is not None:
            lines[0] += (f", log time {self.first_log_ns * 1e-9:.3f}..{self.last_log_ns * 1e-9:.3f} s"
                         f" ({(self.last_log_ns - self.first_log_ns) * 1e-9:.3f} s)")
        if self.ok:
            return "\n".join(lines + ["bag is complete: nothing lost"])
        if not self.complete:
            lines.append("no valid summary/footer: the recorder did not finish this file "
                         "(killed?) or its end is damaged")
        lines += ["lost: " + d.describe() for d in self.damage]
        if lost := {t: n for t, n in self.lost_per_topic.items() if n}:
            src = "expected counts" if self.expected_per_topic is not None else "damaged chunks' indexes"
            lines.append(f"lost messages ({src}): "
                         + ", ".join(f"{t}: {n}" for t, n in sorted(lost.items())))
        if self.expected_per_topic is None and not self.complete:
            lines.append("messages the recorder had not yet written (its last open chunk) "
                         "cannot be counted from the file")
        return "\n".join(lines)


def resolve_bag(bag) -> tuple:
    """(bag_dir, mcap_path) for a bag directory or an ``.mcap`` file; BagNotFoundError if neither."""
    path = Path(bag)
    if path.is_file():
        return path.parent, path
    if not path.is_dir():
        raise BagNotFoundError(f"no bag at {path}: give a bag directory or an .mcap file")
    names = [Path(p).name for p in (read_metadata_yaml(path) or {}).get("relative_file_paths") or []]
    for p in [path / n for n in names + [f"{path.name}_0.mcap"]] + sorted(path.glob("*.mcap")):
        if p.is_file():
            return path, p
    raise BagNotFoundError(f"{path} holds no .mcap file: give a bag directory written by "
                           f"walker_record (it holds <name>_0.mcap) or an .mcap file")


def _record_at(f, pos: int, size: int) -> tuple:
    """(record, offset after it) of the record at ``pos`` of a file of ``size`` bytes;
    raises one of DAMAGE_ERRORS."""
    f.seek(pos)
    reader = StreamReader(f, skip_magic=True, emit_chunks=True, record_size_limit=size - pos)
    return next(reader.records), f.tell()


class BagReader:
    """Read a possibly damaged bag (directory or ``.mcap``), reporting what was lost.

    ``topics()`` lists the topics, ``messages()`` yields :class:`BagMessage`
    in file order and fills :attr:`report` as it goes.
    """

    def __init__(self, bag):
        self.bag_dir, self.mcap_path = resolve_bag(bag)
        self.metadata = read_metadata_yaml(self.bag_dir)
        try:   # metadata.yaml's entry per topic name (its type and count)
            self._listed = {t["topic_metadata"]["name"]: t
                            for t in self.metadata["topics_with_message_count"] or []}
        except (KeyError, TypeError):
            self._listed = {}
        self.report = ReadReport(str(self.mcap_path))
        self.schemas: dict = {}        # id -> mcap.records.Schema
        self.channels: dict = {}       # id -> mcap.records.Channel
        self._summary = None           # mcap Summary, when its CRC holds

    def topics(self) -> dict:
        """name -> :class:`TopicInfo` (schema and channel records found anywhere readable)."""
        if not self.channels:
            self.report = ReadReport(str(self.mcap_path))
            with open(self.mcap_path, "rb") as f:
                self._read_summary(f, self.report)
            for _ in () if self.channels else self.raw_messages():   # else they are in the chunks
                pass
        return {ch.topic: self.topic_info(cid) for cid, ch in sorted(self.channels.items())}

    def topic_info(self, cid: int) -> TopicInfo:
        """What the bag records of channel ``cid``: its schema (else the type ``metadata.yaml``
        gives the topic, with ``definition`` None) and the publishers' QoS."""
        ch = self.channels[cid]
        sch = self.schemas.get(ch.schema_id)
        type_hash = ch.metadata.get("topic_type_hash", "")
        try:
            definition = sch and MessageDefinition(sch.name, sch.encoding, sch.data.decode(), type_hash)
        except UnicodeDecodeError:
            definition = None
        try:
            qos = load_qos_profiles(ch.metadata.get("offered_qos_profiles", ""))
        except Exception:   # yaml errors of a damaged record
            qos = []
        type_name = sch.name if sch is not None else \
            self._listed.get(ch.topic, {}).get("topic_metadata", {}).get("type", "")
        return TopicInfo(ch.topic, type_name, cid, qos, type_hash, definition)

    def messages(self, topics=None):
        """Yield :class:`BagMessage` for ``topics`` (names; default all) in file order."""
        for _cid, _seq, log, pub, data, info in self.raw_messages(topics):
            yield BagMessage(info.name, info.type_name, data, log, pub)

    def raw_messages(self, topics=None):
        """Like :meth:`messages`, as (channel_id, sequence, log_time_ns, publish_time_ns, data,
        :class:`TopicInfo`) tuples (recovery keeps sequence numbers)."""
        wanted = None if topics is None else set(topics)
        report = self.report = ReadReport(str(self.mcap_path))
        per_topic, orphans, infos = report.per_topic, {}, {}
        for cid, seq, log, pub, data in self._scan(report):
            if (info := infos.get(cid)) is None:
                if cid not in self.channels:
                    orphans[cid] = orphans.get(cid, 0) + 1
                    continue
                info = infos[cid] = self.topic_info(cid)
            per_topic[info.name] = per_topic.get(info.name, 0) + 1
            report.messages += 1
            report.first_log_ns = log if report.first_log_ns is None else min(report.first_log_ns, log)
            report.last_log_ns = log if report.last_log_ns is None else max(report.last_log_ns, log)
            if wanted is None or info.name in wanted:
                yield cid, seq, log, pub, data, info
        report.damage += [Damage(0, 0, "messages", f"channel {cid} has no readable channel record, "
                                 "its messages cannot be attributed", messages=n)
                          for cid, n in orphans.items()]
        if self._summary is not None and self._summary.statistics is not None:
            report.expected_per_topic = {
                self.channels[c].topic: n
                for c, n in self._summary.statistics.channel_message_counts.items()
                if c in self.channels}
        elif self._listed:
            try:
                report.expected_per_topic = {name: int(t["message_count"])
                                             for name, t in self._listed.items()}
            except (KeyError, TypeError, ValueError):
                pass
        for name in report.expected_per_topic or {}:
            per_topic.setdefault(name, 0)

    def _read_summary(self, f, report: ReadReport) -> None:
        """Read footer and summary if intact (the summary CRC checked: the library does not)."""
        size = self.mcap_path.stat().st_size
        footer_at = size - FOOTER_SIZE - MAGIC_SIZE
        try:   # the footer, then the closing magic
            f.seek(footer_at)
            footer, = StreamReader(f, skip_magic=True, record_size_limit=FOOTER_SIZE).records
            start = footer.summary_start
        except (AttributeError, *DAMAGE_ERRORS):
            return            # not finished (killed?) or its end is damaged
        try:
            if start and not MAGIC_SIZE <= start <= footer_at:
                raise McapError(f"summary offset {start} lies outside the file")
            f.seek(start)
            if start and footer.summary_crc and footer.summary_crc != \
                    zlib.crc32(f.read(footer_at + FOOTER_SIZE - 4 - start)):
                raise McapError("summary CRC mismatch")
            f.seek(0)
            self._summary = SeekingReader(f).get_summary() if start else None
        except DAMAGE_ERRORS as exc:
            report.damage.append(Damage(start, max(0, size - start), "summary",
                                        f"{exc}: summary ignored"))
            return
        if self._summary is not None:
            self.schemas.update(self._summary.schemas)
            self.channels.update(self._summary.channels)
        report.complete = True

    def _scan(self, report: ReadReport):
        """Yield (channel id, sequence, log time, publish time, data) of every readable
        message in file order, recording schemas, channels and damage on the way."""
        with open(self.mcap_path, "rb") as f:
            limit = self.mcap_path.stat().st_size
            try:
                read_magic(ReadDataStream(f))
            except DAMAGE_ERRORS:
                report.damage.append(Damage(0, limit, "file", "not an MCAP file (bad or missing magic)"))
                return
            self._read_summary(f, report)
            pos, bad_chunk = MAGIC_SIZE, None   # the damaged chunk the next message indexes belong to
            while pos < limit:   # a file cut right after a record ends here without damage
                try:
                    record, end = _record_at(f, pos, limit)
                except DAMAGE_ERRORS as exc:
                    report.damage.append(dmg := _damaged_record(f, pos, limit, exc))
                    pos = dmg.offset + dmg.length
                    continue
                if isinstance(record, (DataEnd, Footer)):
                    return
                records = [record]
                if isinstance(record, Chunk):   # opened with its CRC checked, or skipped
                    try:
                        records, bad_chunk = breakup_chunk(record, validate_crc=True), None
                        report.chunks += 1
                    except DAMAGE_ERRORS as exc:
                        records, bad_chunk = [], Damage(pos, end - pos, "chunk", str(exc),
                                                        record.message_start_time,
                                                        record.message_end_time)
                        report.damage.append(bad_chunk)
                        report.damaged_chunks += 1
                elif isinstance(record, MessageIndex) and bad_chunk and record.records:
                    bad_chunk.messages = (bad_chunk.messages or 0) + len(record.records)
                    if (ch := self.channels.get(record.channel_id)) is not None:
                        report.lost_in_damage[ch.topic] = \
                            report.lost_in_damage.get(ch.topic, 0) + len(record.records)
                for r in records:
                    if isinstance(r, Message):
                        yield r.channel_id, r.sequence, r.log_time, r.publish_time, r.data
                    elif isinstance(r, (Schema, Channel)):
                        (self.schemas if isinstance(r, Schema) else self.channels)[r.id] = r
                pos = end


def _damaged_record(f, pos: int, limit: int, exc) -> Damage:
    """The unreadable stretch from ``pos`` to the next chunk that checks (or to ``limit``)."""
    nxt = _next_good_chunk(f, pos + 1, limit)
    dmg = Damage(pos, (limit if nxt is None else nxt) - pos, "tail" if nxt is None else "record",
                 f"unreadable record framing ({exc})")
    head = ReadDataStream(f)
    f.seek(pos)
    try:   # what the record's header still says: opcode, length and a chunk's time range
        op, length = head.read1(), head.read8()
        if pos + head.count + length > limit:
            dmg.reason = f"record (opcode 0x{op:02x}) of {length} bytes runs past the end of the file"
        if op == Opcode.CHUNK and (start := head.read8()) <= (stop := head.read8()):
            dmg.start_ns, dmg.end_ns = start, stop
            dmg.reason += " (a chunk: the one being written when the file was cut?)"
    except DAMAGE_ERRORS:
        if head.count < 9:
            dmg.reason = "file ends inside a record header"
    return dmg


def _next_good_chunk(f, pos: int, limit: int) -> int | None:
    """Offset of the next chunk at or after ``pos`` that decompresses with a good CRC."""
    with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        while (pos := mm.find(bytes([Opcode.CHUNK]), pos, limit)) >= 0:
            try:
                chunk, _end = _record_at(f, pos, limit)
                if isinstance(chunk, Chunk) and chunk.uncompressed_crc \
                        and chunk.message_start_time <= chunk.message_end_time:
                    breakup_chunk(chunk, validate_crc=True)
                    return pos
            except DAMAGE_ERRORS:
                pass
            pos += 1
    return None


def read_bag(bag, topics=None) -> tuple:
    """All readable messages of ``bag`` and the :class:`ReadReport` (convenience)."""
    reader = BagReader(bag)
    return list(reader.messages(topics)), reader.report
