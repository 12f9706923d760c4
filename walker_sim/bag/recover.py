"""Recovery of a bag whose recorder was killed or whose file was damaged.

:func:`recover_bag` reads every readable record with the tolerant reader,
writes a new, complete ``.mcap`` (summary, chunk and message indexes, the
``rosbag2`` metadata record) next to the old one, and only then moves the old
file aside as ``<name>.mcap.damaged`` (and an old ``metadata.yaml`` as
``metadata.yaml.damaged``) and writes a fresh ``metadata.yaml``.  The original
bytes are never overwritten or deleted.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from .errors import BagUnreadableError, MessageDefinitionNotFoundError
from .metadata import METADATA_FILE, load_qos_profiles, write_metadata_yaml
from .msgdefs import MessageDefinition, message_definition
from .reader import BagReader, ReadReport, resolve_bag
from .writer import DEFAULT_CHUNK_SIZE, BagWriter


@dataclass
class RecoveryReport:
    """What :func:`recover_bag` did."""

    bag_dir: str
    mcap_path: str
    repaired: bool                       # a new .mcap and/or metadata.yaml was written
    damaged_path: str | None = None      # where the original .mcap now is
    metadata_damaged_path: str | None = None
    messages: int = 0                    # messages in the recovered bag
    per_topic: dict = field(default_factory=dict)
    read: ReadReport | None = None       # what the tolerant reader found

    @property
    def lost_per_topic(self) -> dict:
        return self.read.lost_per_topic if self.read else {}

    @property
    def lost_messages(self) -> int:
        return self.read.lost_messages if self.read else 0

    def describe(self) -> str:
        lines = []
        if not self.repaired:
            lines.append(f"{self.bag_dir}: bag is complete, nothing to recover")
        else:
            lines.append(f"{self.bag_dir}: recovered {self.messages} messages into {self.mcap_path}")
            if self.damaged_path:
                lines.append(f"original file kept as {self.damaged_path}")
            if self.metadata_damaged_path:
                lines.append(f"old metadata kept as {self.metadata_damaged_path}")
        lines += [f"  {t}: {n}" for t, n in sorted(self.per_topic.items())]
        if self.read is not None and not self.read.ok:
            lines.append(self.read.describe())
        return "\n".join(lines)

    def as_dict(self) -> dict:
        return {"bag_dir": self.bag_dir, "mcap_path": self.mcap_path, "repaired": self.repaired,
                "damaged_path": self.damaged_path, "messages": self.messages,
                "per_topic": dict(self.per_topic), "lost_per_topic": self.lost_per_topic,
                "read": self.read.as_dict() if self.read else None}


def _free_name(path: Path) -> Path:
    if not path.exists():
        return path
    k = 1
    while path.with_name(f"{path.name}.{k}").exists():
        k += 1
    return path.with_name(f"{path.name}.{k}")


def _definition(reader: BagReader, cid: int) -> tuple:
    ch = reader.channels[cid]
    sch = reader.schemas.get(ch.schema_id)
    type_hash = ch.metadata.get("topic_type_hash", "")
    if sch is not None:
        definition = MessageDefinition(sch.name, sch.encoding, sch.data.decode("utf-8", "replace"),
                                       type_hash)
    else:  # schema record lost: look the type up again
        type_name = reader._type_from_metadata(ch.topic)
        if not type_name:
            raise MessageDefinitionNotFoundError(f"the schema of {ch.topic} is lost")
        definition = message_definition(type_name)
    try:
        qos = load_qos_profiles(ch.metadata.get("offered_qos_profiles", ""))
    except Exception:
        qos = []
    return ch.topic, definition, qos


def recover_bag(bag, *, force: bool = False, chunk_size: int = DEFAULT_CHUNK_SIZE) -> RecoveryReport:
    """Rebuild the summary and ``metadata.yaml`` of ``bag`` (directory or ``.mcap``).

    Returns a :class:`RecoveryReport`.  A bag that is already complete and has
    its ``metadata.yaml`` is left alone unless ``force``.  Raises
    :class:`BagUnreadableError` (leaving every file untouched) when not a
    single topic or message can be read.
    """
    bag_dir, mcap = resolve_bag(bag)
    reader = BagReader(mcap)
    tmp = mcap.with_name(mcap.name + ".recovering")
    if tmp.exists():
        tmp.unlink()   # our own leftover from an interrupted recovery
    custom = dict((reader.metadata or {}).get("custom_data") or {})
    writer = BagWriter(bag_dir, chunk_size, file_name=mcap.name, write_path=tmp, metadata_file=False,
                       custom_data=custom)
    ids: dict = {}
    skipped = 0
    try:
        for cid, seq, log, pub, data, _name, _type in reader.raw_messages():
            new = ids.get(cid)
            if new is None:
                try:
                    name, definition, qos = _definition(reader, cid)
                except MessageDefinitionNotFoundError:
                    skipped += 1
                    continue
                new = ids[cid] = writer.add_topic(name, definition.type_name, qos,
                                                  definition=definition)
            writer.write(new, data, log, pub, seq)
        for cid in sorted(reader.channels):   # topics that kept no message
            if cid not in ids:
                try:
                    name, definition, qos = _definition(reader, cid)
                    writer.add_topic(name, definition.type_name, qos, definition=definition)
                except (MessageDefinitionNotFoundError, ValueError):
                    pass
        report = reader.report
        if skipped:
            report.messages -= skipped
        if not writer.counts and not reader.channels:
            raise BagUnreadableError(f"nothing could be read from {mcap} (every file left as it was):\n"
                                     + report.describe())
        writer.custom_data["dp_walker.recovered_from"] = f"{mcap.name}.damaged"
    except BaseException:
        writer.close()
        tmp.unlink(missing_ok=True)
        raise
    writer.close()
    out = RecoveryReport(str(bag_dir), str(mcap), repaired=True, messages=writer.message_count,
                         per_topic=writer.counts, read=report)
    if report.ok and not force:
        tmp.unlink()
        if reader.metadata is not None:
            out.repaired = False
            return out
        writer.info["custom_data"] = custom or None   # the file itself was fine
    else:
        damaged = _free_name(mcap.with_name(mcap.name + ".damaged"))
        os.rename(mcap, damaged)
        os.rename(tmp, mcap)
        out.damaged_path = str(damaged)
    old_meta = bag_dir / METADATA_FILE
    if old_meta.exists():
        moved = _free_name(old_meta.with_name(METADATA_FILE + ".damaged"))
        os.rename(old_meta, moved)
        out.metadata_damaged_path = str(moved)
    write_metadata_yaml(bag_dir, writer.info)
    return out
