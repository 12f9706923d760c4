"""Tolerant reading of a rosbag2 MCAP bag that may be truncated or corrupt.

:class:`BagReader` walks the data section record by record, in file order
(the order in which the recorder received the messages):

* a chunk whose compressed data, size or CRC is wrong is skipped, and the
  message indexes that follow it say how many messages it held;
* where the record framing itself is broken (a damaged length, a file cut in
  the middle of a record) it looks for the next chunk that decompresses with
  a matching CRC and carries on from there;
* a valid footer and summary, or ``metadata.yaml``, give the expected number
  of messages per topic, so the report can say exactly what was lost.

Nothing here raises on damage: it is recorded in :class:`ReadReport`.
"""
from __future__ import annotations

import mmap
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from . import mcap_records as rec
from .errors import BagNotFoundError, RecordError
from .metadata import METADATA_FILE, load_qos_profiles, read_metadata_yaml
from .msgdefs import MessageDefinition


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
    file_size: int = 0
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
    readable_until: int = 0         # end offset of the last record that could be read
    finished: bool = False          # the whole file has been walked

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
            lines.append("bag is complete: nothing lost")
            return "\n".join(lines)
        if not self.complete:
            lines.append("no valid summary/footer: the recorder did not finish this file "
                         "(killed?) or its end is damaged")
        for d in self.damage:
            lines.append("lost: " + d.describe())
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

    def as_dict(self) -> dict:
        return {
            "path": self.path, "complete": self.complete, "messages": self.messages,
            "per_topic": dict(self.per_topic), "chunks": self.chunks,
            "damaged_chunks": self.damaged_chunks, "unreadable_bytes": self.unreadable_bytes,
            "lost_per_topic": self.lost_per_topic, "lost_messages": self.lost_messages,
            "damage": [d.describe() for d in self.damage],
            "first_log_ns": self.first_log_ns, "last_log_ns": self.last_log_ns,
        }


def resolve_bag(bag) -> tuple:
    """(bag_dir, mcap_path) for a bag directory or an ``.mcap`` file; BagNotFoundError if neither."""
    path = Path(bag)
    if path.is_file():
        return path.parent, path
    if path.is_dir():
        info = read_metadata_yaml(path)
        names = []
        if info:
            names += [Path(p).name for p in info.get("relative_file_paths", []) or []]
        names.append(f"{path.name}_0.mcap")
        for name in names:
            if (path / name).is_file():
                return path, path / name
        found = sorted(path.glob("*.mcap"))
        if found:
            return path, found[0]
        raise BagNotFoundError(f"{path} holds no .mcap file: give a bag directory written by "
                               f"walker_record (it holds <name>_0.mcap) or an .mcap file")
    raise BagNotFoundError(f"no bag at {path}: give a bag directory or an .mcap file")


class BagReader:
    """Read a possibly damaged bag (directory or ``.mcap``), reporting what was lost.

    ``topics()`` lists the topics, ``messages()`` yields :class:`BagMessage`
    in file order and fills :attr:`report` as it goes.
    """

    def __init__(self, bag):
        self.bag_dir, self.mcap_path = resolve_bag(bag)
        self.metadata = read_metadata_yaml(self.bag_dir) \
            if (self.bag_dir / METADATA_FILE).exists() else None
        self.report = ReadReport(path=str(self.mcap_path))
        self.report.metadata_yaml = self.metadata is not None
        self.schemas: dict = {}
        self.channels: dict = {}
        self._statistics = None        # from an intact summary
        self._topics: dict | None = None

    # -- public ---------------------------------------------------------------
    def topics(self) -> dict:
        """name -> :class:`TopicInfo` (schema and channel records found anywhere readable)."""
        if self._topics is None:
            self.report = ReadReport(path=str(self.mcap_path), metadata_yaml=self.metadata is not None)
            with _Scan(self, decode_chunks=False, report=self.report) as scan:
                for _ in scan.run():
                    pass
                if scan.saw_chunks and not self.channels:  # channels only inside chunks
                    with _Scan(self, decode_chunks=True) as scan2:
                        for _ in scan2.run():
                            pass
            self._topics = self._topic_table()
        return dict(self._topics)

    def messages(self, topics=None):
        """Yield :class:`BagMessage` for ``topics`` (names; default all) in file order."""
        for _cid, _seq, log, pub, data, name, type_name in self._iter(topics):
            yield BagMessage(name, type_name, data, log, pub)

    def raw_messages(self, topics=None):
        """Like :meth:`messages`, as (channel_id, sequence, log_time_ns, publish_time_ns, data,
        topic, type_name) tuples (recovery keeps channel ids and sequence numbers)."""
        return self._iter(topics)

    def _iter(self, topics):
        wanted = None if topics is None else set(topics)
        report = self.report = ReadReport(path=str(self.mcap_path),
                                          metadata_yaml=self.metadata is not None)
        per_topic = report.per_topic
        orphans: dict = {}
        names: dict = {}
        with _Scan(self, decode_chunks=True, report=report) as scan:
            for cid, seq, log, pub, data in scan.run():
                topic = names.get(cid)
                if topic is None:
                    ch = self.channels.get(cid)
                    if ch is None:
                        orphans[cid] = orphans.get(cid, 0) + 1
                        continue
                    sch = self.schemas.get(ch.schema_id)
                    topic = names[cid] = (ch.topic, sch.name if sch else
                                          self._type_from_metadata(ch.topic))
                name, type_name = topic
                per_topic[name] = per_topic.get(name, 0) + 1
                report.messages += 1
                if report.first_log_ns is None or log < report.first_log_ns:
                    report.first_log_ns = log
                if report.last_log_ns is None or log > report.last_log_ns:
                    report.last_log_ns = log
                if wanted is None or name in wanted:
                    yield cid, seq, log, pub, data, name, type_name
        for cid, n in orphans.items():
            report.damage.append(Damage(0, 0, "messages", f"channel {cid} has no readable "
                                        "channel record, its messages cannot be attributed",
                                        messages=n))
        self._topics = self._topic_table()
        report.expected_per_topic = self._expected_counts()
        for name in (report.expected_per_topic or {}):
            per_topic.setdefault(name, 0)
        report.finished = True

    # -- internals ------------------------------------------------------------
    def _topic_table(self) -> dict:
        out = {}
        for cid in sorted(self.channels):
            ch = self.channels[cid]
            sch = self.schemas.get(ch.schema_id)
            type_hash = ch.metadata.get("topic_type_hash", "")
            definition = None
            if sch is not None:
                try:
                    definition = MessageDefinition(sch.name, sch.encoding, sch.data.decode("utf-8"),
                                                   type_hash)
                except UnicodeDecodeError:
                    definition = None
            type_name = sch.name if sch is not None else self._type_from_metadata(ch.topic)
            try:
                qos = load_qos_profiles(ch.metadata.get("offered_qos_profiles", ""))
            except Exception:
                qos = []
            out[ch.topic] = TopicInfo(ch.topic, type_name, cid, qos, type_hash, definition)
        return out

    def _type_from_metadata(self, topic: str) -> str:
        for t in (self.metadata or {}).get("topics_with_message_count", []) or []:
            md = t.get("topic_metadata", {})
            if md.get("name") == topic:
                return md.get("type", "")
        return ""

    def _expected_counts(self) -> dict | None:
        stats = self._statistics
        if stats is not None:
            return {self.channels[c].topic: n for c, n in stats.channel_counts.items()
                    if c in self.channels}
        if self.metadata:
            try:
                return {t["topic_metadata"]["name"]: int(t["message_count"])
                        for t in self.metadata.get("topics_with_message_count", []) or []}
            except (KeyError, TypeError, ValueError):
                return None
        return None


class _Scan:
    """One pass over the file (a context manager holding the mmap)."""

    def __init__(self, reader: BagReader, decode_chunks: bool, report: ReadReport | None = None):
        self.reader = reader
        self.decode_chunks = decode_chunks
        self.report = report or ReadReport(path=str(reader.mcap_path))
        self.saw_chunks = False
        self._file = None
        self.mm = None

    def __enter__(self):
        self._file = open(self.reader.mcap_path, "rb")
        size = Path(self.reader.mcap_path).stat().st_size
        self.report.file_size = size
        self.mm = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ) if size else b""
        return self

    def __exit__(self, *exc):
        if isinstance(self.mm, mmap.mmap):
            try:
                self.mm.close()
            except BufferError:   # a consumer stopped early and still holds a view: GC closes it
                pass
        self._file.close()
        return False

    # -- summary --------------------------------------------------------------
    def _read_summary(self) -> int | None:
        """Parse footer + summary; returns where the data section ends, or None."""
        mm, size, r = self.mm, len(self.mm), self.reader
        if size < 8 + 9 + 4 + rec.FOOTER_BYTES + 8 or mm[size - 8:] != rec.MAGIC:
            return None
        fpos = size - 8 - rec.FOOTER_BYTES
        op, length = rec.RECORD_HEADER.unpack_from(mm, fpos)
        if op != rec.FOOTER or length != 20:
            return None
        summary_start, _offsets, crc = rec.decode_footer(mm[fpos + 9:fpos + 29])
        if summary_start == 0:
            self.report.complete = True   # finished, but written without a summary
            return fpos
        if not 8 <= summary_start <= fpos:
            return None
        if crc and zlib.crc32(mm[summary_start:fpos + 25]) != crc:
            self.report.damage.append(Damage(summary_start, size - summary_start, "summary",
                                             "summary CRC mismatch: summary ignored"))
            return None
        schemas, channels, chunk_offsets, stats = {}, {}, [], None
        try:
            for op, body in rec.iter_chunk_records(mm[summary_start:fpos]):
                if op == rec.SCHEMA:
                    s = rec.decode_schema(body)
                    schemas[s.id] = s
                elif op == rec.CHANNEL:
                    c = rec.decode_channel(body)
                    channels[c.id] = c
                elif op == rec.STATISTICS:
                    stats = rec.decode_statistics(body)
                elif op == rec.CHUNK_INDEX:
                    chunk_offsets.append(struct.unpack_from("<Q", body, 16)[0])
        except (RecordError, struct.error) as exc:
            self.report.damage.append(Damage(summary_start, fpos - summary_start, "summary",
                                             f"summary unreadable ({exc}): ignored"))
            return None
        for sid, s in schemas.items():
            r.schemas.setdefault(sid, s)
        for cid, c in channels.items():
            r.channels.setdefault(cid, c)
        r._statistics = stats
        self.chunk_offsets = sorted(chunk_offsets)
        self.report.complete = True
        return summary_start

    # -- data section ---------------------------------------------------------
    def run(self):
        mm, report, r = self.mm, self.report, self.reader
        size = len(mm)
        self.chunk_offsets = []
        if size < 8 or mm[:8] != rec.MAGIC:
            report.damage.append(Damage(0, size, "file", "not an MCAP file (bad or missing magic)"))
            return
        limit = self._read_summary()
        if limit is None:
            limit = size
        pos = 8
        report.readable_until = 8
        bad_chunk: Damage | None = None   # the damaged chunk the next message indexes belong to
        while pos < limit:
            if limit - pos < 9:
                report.damage.append(Damage(pos, limit - pos, "tail",
                                            "file ends inside a record header"))
                break
            op, length = rec.RECORD_HEADER.unpack_from(mm, pos)
            end = pos + 9 + length
            if (op not in rec.KNOWN_OPCODES and op < 0x80) or end > limit:
                nxt = self._resync(pos + 1, limit)
                what = "tail" if nxt is None else "record"
                reason = (f"record (opcode 0x{op:02x}) of {length} bytes runs past the end of the file"
                          if end > limit and op in rec.KNOWN_OPCODES
                          else f"unreadable record framing (opcode 0x{op:02x})")
                dmg = Damage(pos, (nxt if nxt is not None else limit) - pos, what, reason)
                if op == rec.CHUNK and limit - pos >= 9 + rec.CHUNK_FIXED:
                    start, stop = struct.unpack_from("<QQ", mm, pos + 9)
                    if start <= stop:
                        dmg.start_ns, dmg.end_ns = start, stop
                        dmg.reason += " (a chunk: the one being written when the file was cut?)"
                report.damage.append(dmg)
                if nxt is None:
                    break
                pos, bad_chunk = nxt, None
                continue
            body = memoryview(mm)[pos + 9:end]
            try:
                if op == rec.CHUNK:
                    self.saw_chunks = True
                    bad_chunk = None
                    if self.decode_chunks:
                        msgs, dmg = self._chunk(pos, body)
                        if dmg is not None:
                            bad_chunk = dmg
                            report.damage.append(dmg)
                            report.damaged_chunks += 1
                        else:
                            report.chunks += 1
                            yield from msgs
                elif op == rec.MESSAGE_INDEX:
                    if bad_chunk is not None:
                        cid, entries = rec.decode_message_index(body)
                        bad_chunk.messages = (bad_chunk.messages or 0) + len(entries)
                        ch = r.channels.get(cid)
                        if ch is not None and entries:
                            report.lost_in_damage[ch.topic] = \
                                report.lost_in_damage.get(ch.topic, 0) + len(entries)
                elif op == rec.MESSAGE:
                    yield rec.decode_message(body)
                elif op == rec.SCHEMA:
                    s = rec.decode_schema(body)
                    r.schemas[s.id] = s
                elif op == rec.CHANNEL:
                    c = rec.decode_channel(body)
                    r.channels[c.id] = c
                elif op in (rec.DATA_END, rec.FOOTER):
                    report.readable_until = end
                    break
            except (RecordError, struct.error) as exc:
                report.damage.append(Damage(pos, end - pos, "record",
                                            f"opcode 0x{op:02x} unreadable: {exc}"))
            pos = end
            report.readable_until = end

    def _chunk(self, pos: int, body) -> tuple:
        """(messages, None) for a good chunk, ([], Damage) for a bad one."""
        start = stop = None
        try:
            h = rec.decode_chunk_header(body)
            if h.start_ns <= h.end_ns:
                start, stop = h.start_ns, h.end_ns
            data = rec.decompress(h.compression, body[h.data_offset:h.data_offset + h.compressed_size],
                                  h.uncompressed_size)
            rec.check_crc(data, h.crc)
            msgs = []
            for op, inner in rec.iter_chunk_records(data):
                if op == rec.MESSAGE:
                    msgs.append(rec.decode_message(inner))
                elif op == rec.SCHEMA:
                    s = rec.decode_schema(inner)
                    self.reader.schemas[s.id] = s
                elif op == rec.CHANNEL:
                    c = rec.decode_channel(inner)
                    self.reader.channels[c.id] = c
            return msgs, None
        except (RecordError, struct.error) as exc:
            return [], Damage(pos, 9 + len(body), "chunk", str(exc), start, stop)

    def _valid_chunk_at(self, pos: int, limit: int) -> bool:
        mm = self.mm
        if pos + 9 + rec.CHUNK_FIXED + 12 > limit or mm[pos] != rec.CHUNK:
            return False
        (length,) = struct.unpack_from("<Q", mm, pos + 1)
        if length < rec.CHUNK_FIXED + 12 or pos + 9 + length > limit:
            return False
        body = memoryview(mm)[pos + 9:pos + 9 + length]
        try:
            h = rec.decode_chunk_header(body)
            if h.crc == 0 or h.start_ns > h.end_ns:
                return False
            data = rec.decompress(h.compression, body[h.data_offset:], h.uncompressed_size)
            rec.check_crc(data, h.crc)
        except (RecordError, struct.error):
            return False
        return True

    def _resync(self, pos: int, limit: int) -> int | None:
        """Offset of the next chunk at or after ``pos`` that decompresses with a good CRC."""
        for off in self.chunk_offsets:   # known from an intact summary
            if off >= pos and self._valid_chunk_at(off, limit):
                return off
        mm = self.mm
        while True:
            pos = mm.find(bytes([rec.CHUNK]), pos, limit)
            if pos < 0:
                return None
            if self._valid_chunk_at(pos, limit):
                return pos
            pos += 1


def read_bag(bag, topics=None) -> tuple:
    """All readable messages of ``bag`` and the :class:`ReadReport` (convenience)."""
    reader = BagReader(bag)
    msgs = list(reader.messages(topics))
    return msgs, reader.report
