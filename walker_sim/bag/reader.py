"""Tolerant reading of a rosbag2 MCAP bag that may be truncated or corrupt.

``mcap.stream_reader.StreamReader`` reads the data section in file order
(receive order) and raises where the file is cut or its framing is broken.
Chunks are opened one at a time (``breakup_chunk`` with CRC check): a chunk
that does not decompress or check is skipped and the message indexes after it
count its messages; past broken framing the reader goes on from the next chunk
that checks.  An intact summary (or ``metadata.yaml``) gives the expected
counts per topic, so :class:`ReadReport` says what was lost.  Nothing here
raises on damage.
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
from .metadata import METADATA_FILE, load_qos_profiles, read_metadata_yaml
from .msgdefs import MessageDefinition

# what reading a damaged stretch can raise (zstd, CRC, struct, utf-8 and framing errors)
DAMAGE_ERRORS = (McapError, ValueError, struct.error, zstandard.ZstdError, EOFError, OSError)
_OPCODES = frozenset(int(op) for op in Opcode)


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
    metadata_yaml: bool = False     # a readable metadata.yaml sits beside the file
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
        if self.expected_per_topic is not None:
            return {t: max(0, n - self.per_topic.get(t, 0))
                    for t, n in self.expected_per_topic.items()}
        return dict(self.lost_in_damage)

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
        lost = {t: n for t, n in self.lost_per_topic.items() if n}
        if lost:
            src = ("expected counts" if self.expected_per_topic is not None
                   else "damaged chunks' indexes")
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
    info = read_metadata_yaml(path) or {}
    names = [Path(p).name for p in info.get("relative_file_paths", []) or []]
    for p in [path / n for n in names + [f"{path.name}_0.mcap"]] + sorted(path.glob("*.mcap")):
        if p.is_file():
            return path, p
    raise BagNotFoundError(f"{path} holds no .mcap file: give a bag directory written by "
                           f"walker_record (it holds <name>_0.mcap) or an .mcap file")


class BagReader:
    """Read a possibly damaged bag (directory or ``.mcap``), reporting what was lost.

    ``topics()`` lists the topics, ``messages()`` yields :class:`BagMessage`
    in file order and fills :attr:`report` as it goes.
    """

    def __init__(self, bag):
        self.bag_dir, self.mcap_path = resolve_bag(bag)
        self.metadata = read_metadata_yaml(self.bag_dir)
        self.report = self._new_report()
        self.schemas: dict = {}        # id -> mcap.records.Schema
        self.channels: dict = {}       # id -> mcap.records.Channel
        self._summary = None           # mcap Summary, when its CRC holds

    def _new_report(self) -> ReadReport:
        return ReadReport(path=str(self.mcap_path), metadata_yaml=self.metadata is not None)

    def topics(self) -> dict:
        """name -> :class:`TopicInfo` (schema and channel records found anywhere readable)."""
        if not self.channels:
            self.report = self._new_report()
            with open(self.mcap_path, "rb") as f:
                self._read_summary(f, self.mcap_path.stat().st_size, self.report)
            if not self.channels:      # no summary: the channels are in the chunks
                for _ in self.raw_messages():
                    pass
        return {ch.topic: TopicInfo(ch.topic, self._type_of(ch), cid, self.qos_of(ch),
                                    ch.metadata.get("topic_type_hash", ""), self.definition_of(ch))
                for cid, ch in sorted(self.channels.items())}

    def definition_of(self, channel) -> MessageDefinition | None:
        """The recorded schema of a channel (None if its record is lost or unreadable)."""
        sch = self.schemas.get(channel.schema_id)
        try:
            return sch and MessageDefinition(sch.name, sch.encoding, sch.data.decode(),
                                             channel.metadata.get("topic_type_hash", ""))
        except UnicodeDecodeError:
            return None

    @staticmethod
    def qos_of(channel) -> list:
        try:
            return load_qos_profiles(channel.metadata.get("offered_qos_profiles", ""))
        except Exception:   # yaml errors of a damaged record
            return []

    def messages(self, topics=None):
        """Yield :class:`BagMessage` for ``topics`` (names; default all) in file order."""
        for _cid, _seq, log, pub, data, name, type_name in self.raw_messages(topics):
            yield BagMessage(name, type_name, data, log, pub)

    def raw_messages(self, topics=None):
        """Like :meth:`messages`, as (channel_id, sequence, log_time_ns, publish_time_ns, data,
        topic, type_name) tuples (recovery keeps sequence numbers)."""
        wanted = None if topics is None else set(topics)
        report = self.report = self._new_report()
        per_topic, orphans, names = report.per_topic, {}, {}
        for cid, seq, log, pub, data in self._scan(report):
            if cid not in names:
                ch = self.channels.get(cid)
                if ch is None:
                    orphans[cid] = orphans.get(cid, 0) + 1
                    continue
                names[cid] = (ch.topic, self._type_of(ch))
            name, type_name = names[cid]
            per_topic[name] = per_topic.get(name, 0) + 1
            report.messages += 1
            report.first_log_ns = log if report.first_log_ns is None else min(report.first_log_ns, log)
            report.last_log_ns = log if report.last_log_ns is None else max(report.last_log_ns, log)
            if wanted is None or name in wanted:
                yield cid, seq, log, pub, data, name, type_name
        report.damage += [Damage(0, 0, "messages", f"channel {cid} has no readable channel record, "
                                 "its messages cannot be attributed", messages=n)
                          for cid, n in orphans.items()]
        report.expected_per_topic = self._expected_counts()
        for name in report.expected_per_topic or {}:
            per_topic.setdefault(name, 0)

    def type_from_metadata(self, topic: str) -> str:
        """The type ``metadata.yaml`` gives ``topic`` ('' if it does not)."""
        for t in (self.metadata or {}).get("topics_with_message_count", []) or []:
            if t.get("topic_metadata", {}).get("name") == topic:
                return t["topic_metadata"].get("type", "")
        return ""

    def _type_of(self, channel) -> str:
        sch = self.schemas.get(channel.schema_id)
        return sch.name if sch is not None else self.type_from_metadata(channel.topic)

    def _expected_counts(self) -> dict | None:
        if self._summary is not None and self._summary.statistics is not None:
            return {self.channels[c].topic: n
                    for c, n in self._summary.statistics.channel_message_counts.items()
                    if c in self.channels}
        try:
            return {t["topic_metadata"]["name"]: int(t["message_count"])
                    for t in self.metadata["topics_with_message_count"] or []}
        except (KeyError, TypeError, ValueError):
            return None

    def _read_summary(self, f, size: int, report: ReadReport) -> int:
        """Read footer and summary if intact; returns where the data section ends."""
        footer_at = size - FOOTER_SIZE - MAGIC_SIZE
        try:
            f.seek(footer_at)
            footer = next(StreamReader(f, skip_magic=True, record_size_limit=FOOTER_SIZE).records)
            read_magic(ReadDataStream(f))
        except (StopIteration, *DAMAGE_ERRORS):
            return size
        if not isinstance(footer, Footer) or not (footer.summary_start == 0
                                                  or MAGIC_SIZE <= footer.summary_start <= footer_at):
            return size
        if footer.summary_start == 0:      # finished, but written without a summary
            report.complete = True
            return footer_at
        f.seek(footer.summary_start)
        covered = f.read(footer_at + FOOTER_SIZE - 4 - footer.summary_start)  # up to the CRC
        if footer.summary_crc and zlib.crc32(covered) != footer.summary_crc:
            report.damage.append(Damage(footer.summary_start, size - footer.summary_start, "summary",
                                        "summary CRC mismatch: summary ignored"))
            return size
        try:
            f.seek(0)
            self._summary = SeekingReader(f).get_summary()
        except DAMAGE_ERRORS as exc:
            report.damage.append(Damage(footer.summary_start, footer_at - footer.summary_start,
                                        "summary", f"summary unreadable ({exc}): ignored"))
            return size
        for sid, s in self._summary.schemas.items():
            self.schemas.setdefault(sid, s)
        for cid, c in self._summary.channels.items():
            self.channels.setdefault(cid, c)
        report.complete = True
        return footer.summary_start

    def _scan(self, report: ReadReport):
        """Yield (channel id, sequence, log time, publish time, data) of every readable
        message in file order, recording schemas, channels and damage on the way."""
        size = self.mcap_path.stat().st_size
        with open(self.mcap_path, "rb") as f:
            try:
                read_magic(ReadDataStream(f))
            except DAMAGE_ERRORS:
                report.damage.append(Damage(0, size, "file",
                                            "not an MCAP file (bad or missing magic)"))
                return
            pos, limit = MAGIC_SIZE, self._read_summary(f, size, report)
            while pos is not None and pos < limit:
                bad_chunk = None   # the damaged chunk the next message indexes belong to
                f.seek(pos)
                try:
                    for record in StreamReader(f, skip_magic=True, emit_chunks=True,
                                               record_size_limit=limit - pos).records:
                        end = f.tell()
                        if end > limit:
                            raise EOFError("record runs past the data section")
                        if isinstance(record, (DataEnd, Footer)):
                            return
                        records = [record]
                        if isinstance(record, Chunk):
                            bad_chunk, records = self._open_chunk(record, pos, end, report)
                        elif isinstance(record, MessageIndex) and bad_chunk and record.records:
                            bad_chunk.messages = (bad_chunk.messages or 0) + len(record.records)
                            ch = self.channels.get(record.channel_id)
                            if ch is not None:
                                report.lost_in_damage[ch.topic] = \
                                    report.lost_in_damage.get(ch.topic, 0) + len(record.records)
                        for r in records:
                            if isinstance(r, Message):
                                yield r.channel_id, r.sequence, r.log_time, r.publish_time, r.data
                            elif isinstance(r, Schema):
                                self.schemas[r.id] = r
                            elif isinstance(r, Channel):
                                self.channels[r.id] = r
                        pos = end
                    return
                except DAMAGE_ERRORS as exc:
                    if pos < size:   # else the file ends after its last complete record
                        pos = self._damaged_record(f, pos, limit, exc, report)
                    else:
                        return

    @staticmethod
    def _open_chunk(chunk, pos: int, end: int, report: ReadReport) -> tuple:
        """(None, records) of a good chunk, (Damage, []) of one that does not decompress or check."""
        try:
            records = breakup_chunk(chunk, validate_crc=True)
        except DAMAGE_ERRORS as exc:
            dmg = Damage(pos, end - pos, "chunk", str(exc), chunk.message_start_time,
                         chunk.message_end_time)
            report.damage.append(dmg)
            report.damaged_chunks += 1
            return dmg, []
        report.chunks += 1
        return None, records

    def _damaged_record(self, f, pos: int, limit: int, exc, report: ReadReport) -> int | None:
        """Record the stretch from ``pos`` to the next good chunk; returns that chunk's offset."""
        head = ReadDataStream(f)
        f.seek(pos)
        try:
            op, length = head.read1(), head.read8()
        except DAMAGE_ERRORS:
            report.damage.append(Damage(pos, limit - pos, "tail", "file ends inside a record header"))
            return None
        nxt = self._resync(f, pos + 1, limit)
        dmg = Damage(pos, (limit if nxt is None else nxt) - pos, "tail" if nxt is None else "record",
                     f"unreadable record framing (opcode 0x{op:02x}: {exc})")
        if op in _OPCODES and pos + head.count + length > limit:
            dmg.reason = f"record (opcode 0x{op:02x}) of {length} bytes runs past the end of the file"
        if op == Opcode.CHUNK:
            try:
                start, stop = head.read8(), head.read8()
                if start <= stop:
                    dmg.start_ns, dmg.end_ns = start, stop
                    dmg.reason += " (a chunk: the one being written when the file was cut?)"
            except DAMAGE_ERRORS:
                pass
        report.damage.append(dmg)
        return nxt

    def _resync(self, f, pos: int, limit: int) -> int | None:
        """Offset of the next chunk at or after ``pos`` that decompresses with a good CRC."""
        def good_chunk_at(off: int) -> bool:
            try:
                f.seek(off)
                chunk = next(StreamReader(f, skip_magic=True, emit_chunks=True,
                                          record_size_limit=limit - off).records)
                return (isinstance(chunk, Chunk) and f.tell() <= limit and chunk.uncompressed_crc != 0
                        and chunk.message_start_time <= chunk.message_end_time
                        and breakup_chunk(chunk, validate_crc=True) is not None)
            except (StopIteration, *DAMAGE_ERRORS):
                return False

        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            while (pos := mm.find(bytes([Opcode.CHUNK]), pos, limit)) >= 0:
                if good_chunk_at(pos):
                    return pos
                pos += 1
        return None


def read_bag(bag, topics=None) -> tuple:
    """All readable messages of ``bag`` and the :class:`ReadReport` (convenience)."""
    reader = BagReader(bag)
    msgs = list(reader.messages(topics))
    return msgs, reader.report
